# Fig. 4 of Li & Jiang (2018): one orbit of each type E1-E6 at alpha = 0.456.
# The paper prints (e) as {I4, I3, I1, I7}, which eq. 18 rules out; see docs/paper-discrepancies.md.
problem: fig4
title: "Fig. 4: the velocity in E1-E6 (alpha = 0.456)"
orbits:
  - {name: a, title: "(a) E1", eps: 0.8, alpha: 0.456, phi: pi}
  - {name: b, title: "(b) E2", eps: 0.8, alpha: 0.456, phi: 0}
  - {name: c, title: "(c) E3", eps: 0.8, alpha: 0.456, phi: 2*pi/3}
  - {name: d, title: "(d) E4", eps: 0.6, alpha: 0.456, phi: 2*pi/3}
  - {name: e, title: "(e) E5", eps: 0.6, alpha: 0.456, phi: 5*pi/3}
  - {name: f, title: "(f) E6", eps: 0.2, alpha: 0.456, phi: 2*pi/3}
