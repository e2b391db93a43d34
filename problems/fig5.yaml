# Fig. 5 of Li & Jiang (2018): sliding bifurcations in (phi, eps) for alpha = 0.2, 0.45, 0.7,
# discovered as in fig3.yaml.
problem: fig5
title: "Fig. 5: sliding bifurcations in (phi, eps)"
fixed: {}
panels:
  - {name: a, title: "(a)", fixed: {alpha: 0.2}}
  - {name: b, title: "(b)", fixed: {alpha: 0.45}}
  - {name: c, title: "(c)", fixed: {alpha: 0.7}}
plane:
  x: {name: phi, min: 0, max: 2*pi}
  y: {name: eps, min: 0.001, max: 0.999}
collocation: {ntst: 6, ncol: 5}
# Newton corrector (IPOPT when it fails): the same points, a third of the time per step
atlas: {h0: 0.005, h_max: 0.02, max_steps: 600, corrector: newton}
discover: {grid: [16, 10], verify: [32, 20]}
