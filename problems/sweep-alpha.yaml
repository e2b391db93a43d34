# Fig. 3 of Li & Jiang (2018) for alpha from 0.05 to 0.95 in 19 slices: the plane of
# fig3.yaml discovered at each alpha, the curves of one name joined into surfaces in
# (phi, eps, alpha), the codimension-two points of the slices joined into curves.
# Long (19 planes; `vdbvp reproduce` runs only the paper's figures); run it with
#   vdbvp run problems/sweep-alpha.yaml --workers 2        (or --scheduler ADDRESS)
# Names are the discovery's in the first slice, then follow each curve from slice to
# slice (the paper's names of fig3.yaml hold at alpha = 0.456 only).
problem: sweep-alpha
title: "Fig. 3 swept in alpha"
fixed: {}
sweep: {alpha: {from: 0.05, to: 0.95, num: 19}}
plane:
  x: {name: phi, min: 0, max: 2*pi}
  y: {name: eps, min: 0.001, max: 0.999}
collocation: {ntst: 6, ncol: 5}
# Newton corrector (IPOPT when it fails), as fig3.yaml
atlas: {h0: 0.005, h_max: 0.02, max_steps: 600, corrector: newton}
discover:
  grid: [16, 10]
  verify: [32, 20]
