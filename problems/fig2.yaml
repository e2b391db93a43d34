# Fig. 2 of Li & Jiang (2018): the periodic orbit at eps = 0.6, alpha = 0.456, phi = 2pi/3.
problem: fig2
title: "Fig. 2: periodic solution, signature {I1, I3, I4, I5}"
orbits:
  - {name: fig2, eps: 0.6, alpha: 0.456, phi: 2*pi/3}
