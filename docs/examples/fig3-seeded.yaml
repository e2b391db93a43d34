# Fig. 3 of Li & Jiang (2018) with hand-placed seeds (problems/fig3.yaml discovers them).
# Each branch starts at a parameter point inside a region, walks in one parameter
# until the orbit's signature stops being admissible, and continues that
# bifurcation in the plane both ways.
problem: fig3-seeded
title: "Fig. 3: sliding bifurcations"
fixed: {alpha: 0.456}
plane:
  x: {name: phi, min: 0, max: 2*pi}
  y: {name: eps, min: 0.001, max: 0.999}
collocation: {ntst: 6, ncol: 5}
atlas: {h0: 0.005, h_max: 0.02, max_steps: 600}
branches:
  - name: cs1          # E4 {I1,I3,I4} -> E3: h_b = 0 at the start of the backward slip
    kind: crossing_sliding
    start: {phi: 2*pi/3, eps: 0.6}
    locate: {parameter: eps, direction: up}
  - name: cs2          # E5 -> E3 (mirror of cs1 under phi -> phi + pi)
    kind: crossing_sliding
    start: {phi: 5*pi/3, eps: 0.6}
    locate: {parameter: eps, direction: up}
  - name: cs3          # E6 -> E4: a stick phase is born between backward and forward slip
    kind: crossing_sliding
    start: {phi: 2*pi/3, eps: 0.3}
    locate: {parameter: eps, direction: up}
  - name: cs4          # E6 -> E5 (mirror of cs3)
    kind: crossing_sliding
    start: {phi: 5*pi/3, eps: 0.3}
    locate: {parameter: eps, direction: up}
  - name: ad1          # E1 -> E3: h_b touches zero inside the long stick phase
    kind: adding_sliding
    start: {phi: pi, eps: 0.9}
    locate: {parameter: eps, direction: down}
  - name: ad2          # E2 -> E3: h_f touches zero inside the stick phase
    kind: adding_sliding
    start: {phi: 0, eps: 0.9}
    locate: {parameter: eps, direction: down}
