"""Harmonically forced linear oscillator with Coulomb friction on the ground.

    x'' + c x' + k x = A cos t - mu sign(x')

State y = (x, v, t): position, velocity and forcing phase (time mod 2pi).
F = -k x + A cos t is the force besides friction. On v = 0 the two slip fields
are (0, F -+ mu, 1); where |F| <= mu both point into v = 0 and the Filippov
sliding motion is the stick mode (0, 0, 1). Triplets ("mode, ended by"):
stick_pos/stick_neg: stick until F = +mu / -mu starts a positive/negative slip;
pos_stop/neg_stop: a slip until v = 0; stick_wrap/pos_wrap/neg_wrap: a mode cut
by the period wrap t = 2pi. Orbit types name the cyclic mode sequence: rest,
non_stop, two_stops, two_stops_reversing (each slip reverses once before it
stops), four_stops.
"""

from __future__ import annotations

import math

from casadi import cos, fabs

from ..core.model import HybridSystem, Interval, Periodic

TWO_PI = 2 * math.pi


def make_friction_oscillator() -> HybridSystem:
    s = HybridSystem("friction_oscillator")
    x = s.state("x", description="position")
    v = s.state("v", description="velocity dx/dt")
    t = s.state("t", Periodic(TWO_PI), "forcing phase, in [0, 2pi)")
    k = s.parameter("k", Interval(0, math.inf, open_lo=True), "spring stiffness (> 0)")
    c = s.parameter("c", Interval(0, math.inf), "viscous damping (>= 0)")
    A = s.parameter("A", Interval(0, math.inf), "forcing amplitude (>= 0)")
    mu = s.parameter("mu", Interval(0, math.inf, open_lo=True), "Coulomb friction force (> 0)")

    F = -k * x + A * cos(t)                               # force besides friction
    s.mode("stick", [0, 0, 1], inside={"F<=mu": mu - F, "F>=-mu": F + mu}, sliding=True)
    s.mode("slip_pos", [v, F - c * v - mu, 1], inside={"v>0": v})
    s.mode("slip_neg", [v, F - c * v + mu, 1], inside={"v<0": -v})

    s.event("h_p", F - mu)                                # stick -> positive slip
    s.event("h_n", F + mu)                                # stick -> negative slip
    s.event("h", v)                                       # a slip ends at v = 0
    s.event("h_2pi", TWO_PI - t)
    s.reset("g_id")
    s.reset("g_stop", [x, 0, t])                          # onto v = 0 exactly (no 1e-16 slip)
    s.reset("g_2pi", [x, v, t - TWO_PI])
    s.set_wrap("h_2pi", "g_2pi")

    s.transition("stick", "h_p", +1, "g_id", "slip_pos")
    s.transition("stick", "h_n", -1, "g_id", "slip_neg")
    # at v = 0 a slip reverses at once if F beats friction the other way, else sticks
    s.transition("slip_pos", "h", -1, "g_stop", [("slip_neg", -(F + mu)), ("stick", None)])
    s.transition("slip_neg", "h", +1, "g_stop", [("slip_pos", F - mu), ("stick", None)])
    s.initial([("slip_pos", v), ("slip_neg", -v), ("slip_pos", F - mu),
               ("slip_neg", -(F + mu)), ("stick", None)])

    for name, mode, event, reset in [
            ("stick_pos", "stick", "h_p", "g_id"), ("stick_neg", "stick", "h_n", "g_id"),
            ("pos_stop", "slip_pos", "h", "g_stop"), ("neg_stop", "slip_neg", "h", "g_stop"),
            ("stick_wrap", "stick", "h_2pi", "g_2pi"), ("pos_wrap", "slip_pos", "h_2pi", "g_2pi"),
            ("neg_wrap", "slip_neg", "h_2pi", "g_2pi")]:
        s.triplet(name, mode, event, reset)

    s.quadrature("W_friction", mu * fabs(v))              # energy dissipated by friction
    s.quadrature("W_forcing", A * cos(t) * v)             # work done by the forcing
    s.output("amplitude", fabs(x), "max", "largest |x| over the period")
    s.output("friction_power", mu * fabs(v), "mean", "mean power dissipated by friction")

    for name, modes in [("rest", ["stick"]), ("non_stop", ["slip_pos", "slip_neg"]),
                        ("two_stops", ["stick", "slip_pos", "stick", "slip_neg"]),
                        ("two_stops_reversing", ["stick", "slip_pos", "slip_neg",
                                                 "stick", "slip_neg", "slip_pos"]),
                        ("four_stops", ["stick", "slip_pos", "stick", "slip_pos",
                                        "stick", "slip_neg", "stick", "slip_neg"])]:
        s.orbit_type(name, modes)
    return s


FRICTION_OSCILLATOR = make_friction_oscillator()
