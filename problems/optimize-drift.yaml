# The fastest forward and backward drift of the vibration-driven system at eps = 0.6:
# the mean velocity (eq. 19) maximised and minimised over the phase shift phi (a whole
# period) and the normal-force modulation alpha (its whole domain [0, 1]). IPOPT solves
# the collocation BVP of the orbit with the admissibility margins as inequalities, from
# the best simulated orbit of the figure's grid. By the symmetry v(phi + pi) = -v(phi)
# the backward optimum is the forward one shifted by pi, with the opposite sign.
problem: optimize-drift
title: "Fastest drift at ε = 0.6: mean velocity over (φ, α)"
collocation: {ntst: 8, ncol: 5}
optimize:
  maximize: mean_velocity
  minimize: mean_velocity
  over: {phi: [0, 2*pi], alpha: [0, 1]}
  fixed: {eps: 0.6}
  grid: [24, 11]
