# Fig. 10 of Li & Jiang (2018): zero mean velocity in (phi, alpha) at eps = 0.6, discovered
# from the sign of the mean velocity on a grid.
problem: fig10
title: "Fig. 10: zero drift"
fixed: {eps: 0.6}
plane:
  x: {name: phi, min: 0, max: 2*pi}
  y: {name: alpha, min: 0, max: 1}
collocation: {ntst: 6, ncol: 5}
# Newton corrector (IPOPT when it fails): the same points, a third of the time per step
atlas: {h0: 0.005, h_max: 0.02, max_steps: 600, corrector: newton}
discover: {grid: [16, 10], verify: [32, 20], kind: zero_drift}
