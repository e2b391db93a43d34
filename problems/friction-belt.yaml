# friction_belt (issue 11, item 3): x'' + x = cos(omega t) - F sgn(x' - V) at F = 0.3
# (Kowalczyk & Piiroinen 2008; Guardia, Hogan & Seara 2010). Discovers the sliding-
# bifurcation curves of the (omega, V) plane: orbit types on a grid, a curve seeded in
# every bracket between neighbours of different type, checked on a finer grid.
# What the closed-form oracle finds in this box (docs/friction-belt.md): the pure slip N
# above V = omega/(1 - omega^2), neutrally stable; at omega = 1/2 and 1/3 above that
# curve the period-one orbits form a family (not isolated: the grid avoids both lines);
# regions where the motion settles on period-2 cycles (no attracting period-one orbit).
# A 6x6-grid version (no verify, max_steps 150) runs in 17 min: docs/friction-belt.md.
problem: friction-belt
title: "friction_belt: sliding bifurcations in (omega, V), F = 0.3"
system: friction_belt
fixed: {F: 0.3}
plane:
  x: {name: omega, min: 0.3, max: 0.95}
  y: {name: V, min: 0.02, max: 1.5}
collocation: {ntst: 8, ncol: 5}
atlas: {h0: 0.005, h_max: 0.02, max_steps: 800}
discover:
  grid: [13, 15]                  # omega steps of 0.0542: neither 1/2 nor 1/3 on the grid
  verify: [27, 31]
  names:                          # a point on each curve (from a 6x6-grid run of this file)
    gs_pure_slip: [0.45, 0.564263]   # N | SN: the pure slip grazes v = V, V = omega/(1 - omega^2)
    ss_SN_SNP: [0.483417, 0.388186]  # SN | SNP
    cs_SNP_NP: [0.638718, 0.486457]  # SNP | NP
    cs_SNSP_SPN: [0.445077, 0.133061]
    ss_SPN_SNP: [0.496817, 0.121157]
