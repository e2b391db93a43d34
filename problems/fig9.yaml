# Fig. 9 of Li & Jiang (2018): progression x(t) forward, backward and with zero drift.
problem: fig9
title: "Fig. 9: progression of the vibration-driven system"
orbits:
  - {name: a, title: "(a) forward", eps: 0.5, alpha: 0.456, phi: pi/2, periods: 5}
  - {name: b, title: "(b) backward", eps: 0.5, alpha: 0.456, phi: 3*pi/2, periods: 5}
  - {name: c, title: "(c) zero drift", eps: 0.4271, alpha: 0.456, phi: 1.1121, periods: 5}
