# Fig. 6 of Li & Jiang (2018): sliding bifurcations in (eps, alpha) for phi = pi/3, 2pi/3, 4pi/3.
problem: fig6
title: "Fig. 6: sliding bifurcations in (eps, alpha)"
fixed: {}
panels:
  - {name: a, title: "(a)", fixed: {phi: pi/3}}
  - {name: b, title: "(b)", fixed: {phi: 2*pi/3}}
  - {name: c, title: "(c)", fixed: {phi: 4*pi/3}}
plane:
  x: {name: eps, min: 0.001, max: 0.999}
  y: {name: alpha, min: 0, max: 1}
collocation: {ntst: 6, ncol: 5}
# Newton corrector (IPOPT when it fails): the same points, a third of the time per step
atlas: {h0: 0.005, h_max: 0.02, max_steps: 600, corrector: newton}
discover: {grid: [12, 10], verify: [24, 20]}
