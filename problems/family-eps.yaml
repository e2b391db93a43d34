# A one-parameter family of the VDS (Li & Jiang 2018) in eps at alpha = 0.456 and
# phi = 2pi/3 (the Fig. 2 line of Fig. 3), from the stick-free orbit E6 at eps = 0.2
# to eps = 0.95. Along the line the orbit crosses three curves of Fig. 3 (the oracle's
# type changes: E6 -> E4 -> E3 -> E1): cs3 (eps = 0.36770417...), cs1 (0.71797543...)
# and ad1 (0.87205181...); at each the family switches signature by itself, and the
# multipliers on both sides show the crossings do not change the stability.
problem: family-eps
title: "VDS family in eps at alpha = 0.456, phi = 2pi/3"
fixed: {alpha: 0.456, phi: 2*pi/3}
collocation: {ntst: 6, ncol: 5}
atlas: {h0: 0.005, h_max: 0.02, max_steps: 600}
families:
  - name: eps
    parameter: eps
    start: {eps: 0.2}
    box: [0.2, 0.95]
    direction: up
