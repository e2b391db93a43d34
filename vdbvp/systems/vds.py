"""The vibration-driven system with dry friction (Li & Jiang 2018, eqs. 11-18).

State y = (v, t): body velocity and the phase of the internal-mass forcing.
Parameters p = (eps, alpha, phi): friction ratio, normal-force modulation and
phase shift. Normal force f_n = 1 + alpha sin(t + phi) (eq. 13).
"""

from __future__ import annotations

import math

from casadi import sin

from ..core.model import HybridSystem, Interval, Periodic

TWO_PI = 2 * math.pi


def make_vds() -> HybridSystem:
    s = HybridSystem("vds")
    v = s.state("v", description="body velocity dx/dt")
    t = s.state("t", Periodic(TWO_PI), "forcing phase, in [0, 2pi)")
    eps = s.parameter("eps", Interval(0, 1, open_lo=True, open_hi=True),
                      "max dry friction / horizontal forcing amplitude")
    alpha = s.parameter("alpha", Interval(0, 1),
                        "vertical / gravity force ratio (f_n >= 0 needs alpha <= 1)")
    phi = s.parameter("phi", Periodic(TWO_PI), "phase shift of the vertical forcing")

    friction = eps * (1 + alpha * sin(t + phi))          # eps * f_n
    h_f, h_b = sin(t) - friction, sin(t) + friction
    s.mode("stick", [0, 1],                               # eq. 14
           inside={"h_f<=0 (no forward slip)": -h_f, "h_b>=0 (no backward slip)": h_b},
           sliding=True)
    s.mode("forward", [sin(t) - friction, 1], inside={"v>0": v})    # eq. 15
    s.mode("backward", [sin(t) + friction, 1], inside={"v<0": -v})  # eq. 16

    s.event("h_f", sin(t) - friction)                     # stick -> forward slip
    s.event("h_b", sin(t) + friction)                     # stick -> backward slip
    s.event("h", v)                                       # slip ends at v = 0
    s.event("h_2pi", TWO_PI - t)
    s.reset("g_id")
    s.reset("g_2pi", [v, t - TWO_PI])                     # eq. 17
    s.set_wrap("h_2pi", "g_2pi")

    s.transition("stick", "h_f", +1, "g_id", "forward")
    s.transition("stick", "h_b", -1, "g_id", "backward")
    # A slip ending at v = 0 crosses straight into the opposite slip when the
    # applied force beats friction there (eq. 12, third case); else it sticks.
    s.transition("forward", "h", -1, "g_id", [("backward", -h_b), ("stick", None)])
    s.transition("backward", "h", +1, "g_id", [("forward", h_f), ("stick", None)])
    s.initial([("forward", v), ("backward", -v), ("forward", h_f), ("backward", -h_b),
               ("stick", None)])

    for name, mode, event, reset in [                     # eq. 18
            ("I1", "stick", "h_f", "g_id"), ("I2", "stick", "h_b", "g_id"),
            ("I3", "forward", "h", "g_id"), ("I4", "backward", "h", "g_id"),
            ("I5", "stick", "h_2pi", "g_2pi"), ("I6", "forward", "h_2pi", "g_2pi"),
            ("I7", "backward", "h_2pi", "g_2pi")]:
        s.triplet(name, mode, event, reset)

    s.quadrature("x", v)                                  # displacement
    s.output("mean_velocity", v, "mean", "eq. 19: the mean of v over a period (drift)")

    for name, modes in [("E1", ["stick", "forward"]), ("E2", ["stick", "backward"]),
                        ("E3", ["stick", "forward", "stick", "backward"]),
                        ("E4", ["stick", "forward", "backward"]),
                        ("E5", ["stick", "backward", "forward"]),
                        ("E6", ["forward", "backward"])]:
        s.orbit_type(name, modes)
    return s


VDS = make_vds()
