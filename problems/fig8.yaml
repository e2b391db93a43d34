# Fig. 8 of Li & Jiang (2018): zero mean velocity (eq. 19) in (phi, eps) at alpha = 0.456.
# Each branch walks in phi from its start until the mean velocity changes sign,
# then continues v̄ = 0 in the plane until the orbit's signature changes.
problem: fig8
title: "Fig. 8: zero drift"
fixed: {alpha: 0.456}
plane:
  x: {name: phi, min: 0, max: 2*pi}
  y: {name: eps, min: 0.001, max: 0.999}
collocation: {ntst: 6, ncol: 5}
# Newton corrector (IPOPT when it fails): the same points, a third of the time per step
atlas: {h0: 0.005, h_max: 0.02, max_steps: 600, corrector: newton}
branches:
  - name: zd1-E6
    kind: zero_drift
    start: {phi: 0.05, eps: 0.2}
    locate: {parameter: phi, direction: up}
  - name: zd1-E4
    kind: zero_drift
    start: {phi: 1.2, eps: 0.5}
    locate: {parameter: phi, direction: up}
  - name: zd1-E3
    kind: zero_drift
    start: {phi: 1.3, eps: 0.85}
    locate: {parameter: phi, direction: up}
  - name: zd2-E6
    kind: zero_drift
    start: {phi: pi + 0.05, eps: 0.2}
    locate: {parameter: phi, direction: up}
  - name: zd2-E5
    kind: zero_drift
    start: {phi: pi + 1.2, eps: 0.5}
    locate: {parameter: phi, direction: up}
  - name: zd2-E3
    kind: zero_drift
    start: {phi: pi + 1.3, eps: 0.85}
    locate: {parameter: phi, direction: up}
