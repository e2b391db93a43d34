# Fig. 3 of Li & Jiang (2018): sliding-bifurcation curves in (phi, eps) at alpha = 0.456,
# found automatically: orbit types on a 16x10 grid, a curve seeded in every bracket
# between neighbours of different type, and a check on a 32x20 grid that every type
# change lies on a computed curve. The names are the paper's where it gives them (cs1
# through the Fig. 2 point); the others follow docs/examples/fig3-seeded.yaml.
problem: fig3
title: "Fig. 3: sliding bifurcations"
fixed: {alpha: 0.456}
plane:
  x: {name: phi, min: 0, max: 2*pi}
  y: {name: eps, min: 0.001, max: 0.999}
collocation: {ntst: 6, ncol: 5}
# Newton corrector (IPOPT when it fails): the same points, a third of the time per step
atlas: {h0: 0.005, h_max: 0.02, max_steps: 600, corrector: newton}
discover:
  grid: [16, 10]
  verify: [32, 20]
  names:                           # a point on each curve
    cs1: [2*pi/3, 0.7179754]       # E4 | E3, above the Fig. 2 point
    cs2: [5*pi/3, 0.7179754]       # E5 | E3, its mirror
    cs3: [2*pi/3, 0.3677]          # E6 | E4
    cs4: [5*pi/3, 0.3677]          # E6 | E5
    ad1: [pi, 0.6868]              # E1 | E3
    ad2: [0, 0.6868]               # E2 | E3
