"""Forced oscillator on a moving belt with Coulomb friction (Kowalczyk &
Piiroinen 2008, Physica D 237; Guardia, Hogan & Seara 2010, SIAM J. Appl.
Dyn. Syst. 9):

    x'' + x = cos(omega t) - F sgn(x' - V)

State y = (x, v, t): position, velocity, forcing phase in [0, 2pi/omega).
A = cos(omega t) - x is the force besides friction. On v = V the slip fields
are (V, A -+ F, 1); where |A| <= F both point into v = V and the Filippov
sliding motion is the stick mode (V, 0, 1): the mass rides on the belt.
There is no damping: a pure-slip orbit is neutrally stable, and at
omega = 1/n it is one of a family (not isolated).

Triplets ("mode, ended by"): stick_pos/stick_neg: stick until A = +F / -F
starts a slip faster/slower than the belt; pos_belt/neg_belt: a slip until
v = V; stick_wrap/pos_wrap/neg_wrap: a mode cut by the period wrap.
Orbit types are the cyclic phase sequence in letters: S stick, N slip slower
than the belt (v < V), P slip faster (v > V): N is the pure slip, NP a
stick-free orbit crossing v = V twice, SN the basic stick-slip orbit, ...
"""

from __future__ import annotations

import math

from casadi import cos, fabs, pi

from ..core.model import HybridSystem, Interval, Periodic

POSITIVE = Interval(0, math.inf, open_lo=True)
ORBIT_TYPES = ["N", "NP", "SN", "SNP", "SPN", "SPNP", "SNSN", "SNSP", "SNPSP", "SNSNSP"]
LETTER = {"S": "stick", "N": "slip_neg", "P": "slip_pos"}


def make_friction_belt() -> HybridSystem:
    s = HybridSystem("friction_belt")
    omega = s.parameter("omega", POSITIVE, "forcing frequency (> 0)")
    F = s.parameter("F", POSITIVE, "Coulomb friction force (> 0)")
    V = s.parameter("V", POSITIVE, "belt speed (> 0)")
    x = s.state("x", description="position")
    v = s.state("v", description="velocity dx/dt")
    T = 2 * pi / omega
    t = s.state("t", Periodic(T), "forcing phase, in [0, 2pi/omega)")

    A = cos(omega * t) - x                                # force besides friction
    s.mode("stick", [V, 0, 1], inside={"A<=F": F - A, "A>=-F": A + F}, sliding=True)
    s.mode("slip_pos", [v, A - F, 1], inside={"v>V": v - V})
    s.mode("slip_neg", [v, A + F, 1], inside={"v<V": V - v})

    s.event("h_p", A - F)                                 # stick -> slip faster than the belt
    s.event("h_n", A + F)                                 # stick -> slip slower than the belt
    s.event("h", v - V)                                   # a slip reaches the belt speed
    s.event("h_wrap", T - t)
    s.reset("g_id")
    s.reset("g_belt", [x, V, t])                          # onto v = V exactly
    s.reset("g_wrap", [x, v, t - T])
    s.set_wrap("h_wrap", "g_wrap")

    s.transition("stick", "h_p", +1, "g_id", "slip_pos")
    s.transition("stick", "h_n", -1, "g_id", "slip_neg")
    # at v = V: cross into the other slip if the force beats friction there; a
    # touch with the force pulling back (a graze) keeps the slip; else stick
    s.transition("slip_pos", "h", -1, "g_belt",
                 [("slip_neg", -(A + F)), ("slip_pos", A - F), ("stick", None)])
    s.transition("slip_neg", "h", +1, "g_belt",
                 [("slip_pos", A - F), ("slip_neg", -(A + F)), ("stick", None)])
    s.initial([("slip_pos", v - V), ("slip_neg", V - v), ("slip_pos", A - F),
               ("slip_neg", -(A + F)), ("stick", None)])

    for name, mode, event, reset in [
            ("stick_pos", "stick", "h_p", "g_id"), ("stick_neg", "stick", "h_n", "g_id"),
            ("pos_belt", "slip_pos", "h", "g_belt"), ("neg_belt", "slip_neg", "h", "g_belt"),
            ("stick_wrap", "stick", "h_wrap", "g_wrap"),
            ("pos_wrap", "slip_pos", "h_wrap", "g_wrap"),
            ("neg_wrap", "slip_neg", "h_wrap", "g_wrap")]:
        s.triplet(name, mode, event, reset)

    s.output("amplitude", fabs(x), "max", "largest |x| over the period")
    s.output("friction_power", F * fabs(v - V), "mean",
             "mean power dissipated by sliding on the belt (0 in stick)")

    for name in ORBIT_TYPES:
        s.orbit_type(name, [LETTER[c] for c in name])
    return s
