# Fig. 7 of Li & Jiang (2018): sliding bifurcations in (phi, alpha) for eps = 0.4, 0.6, 0.8.
problem: fig7
title: "Fig. 7: sliding bifurcations in (phi, alpha)"
fixed: {}
panels:
  - {name: a, title: "(a)", fixed: {eps: 0.4}}
  - {name: b, title: "(b)", fixed: {eps: 0.6}}
  - {name: c, title: "(c)", fixed: {eps: 0.8}}
plane:
  x: {name: phi, min: 0, max: 2*pi}
  y: {name: alpha, min: 0, max: 1}
collocation: {ntst: 6, ncol: 5}
# Newton corrector (IPOPT when it fails): the same points, a third of the time per step
atlas: {h0: 0.005, h_max: 0.02, max_steps: 600, corrector: newton}
discover: {grid: [16, 10], verify: [32, 20]}
