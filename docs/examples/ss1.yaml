# The curve ss1 of Fig. 6(b) (phi = 2pi/3): the E1|E4 boundary, a switching-sliding curve.
# vdbvp run docs/examples/ss1.yaml
problem: ss1
fixed: {phi: 2*pi/3}
plane:
  x: {name: eps, min: 0.001, max: 0.999}
  y: {name: alpha, min: 0, max: 1}
branches:
  - name: ss1
    kind: switching_sliding
    start: {eps: 0.97, alpha: 0.95}
    locate: {parameter: eps, direction: down}
