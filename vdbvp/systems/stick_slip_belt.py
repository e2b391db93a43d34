"""Self-excited stick-slip: a mass on a moving belt with velocity-weakening
friction (autonomous), in the form of Thomsen & Fidlin (2003, Int. J.
Non-Linear Mech. 38, 389-403: "Analytical approximations for stick-slip
vibration amplitudes"):

    x'' + 2 zeta x' + x = -mu(x' - V),   mu(u) = mu_s sgn(u) - k1 u + k3 u^3

State y = (x, v). u = v - V is the velocity relative to the belt; the friction
coefficient falls from mu_s with |u| (the Stribeck effect) and rises again
beyond |u| = sqrt(k1 / (3 k3)). A = -2 zeta v - x is the force besides
friction; on v = V the mass sticks to the belt while |A| <= mu_s.

The equilibrium x* = mu_s - k1 V + k3 V^3 (v = 0, slipping backwards) has the
linear damping 2 zeta - k1 + 3 k3 V^2: it loses stability at
V_H = sqrt((k1 - 2 zeta) / (3 k3)) in a (supercritical) Hopf bifurcation. For
V a little below V_H the self-excited orbit is a pure slip (no event); as V
decreases it grows until its velocity reaches the belt speed (grazing), and
below that it is a stick-slip orbit, which leaves the stick at the same state
(x = mu_s - 2 zeta V, v = V) every time: its multiplier is 0.

The Poincaré section is v = 0 crossed downwards (x at its largest): it cuts
the pure slip's one segment (triplet neg_sec). Triplets: stick_neg/stick_pos:
stick until A = -mu_s / +mu_s; neg_belt/pos_belt: a slip until v = V;
neg_sec/pos_sec: a slip cut by the section. Orbit types: N (pure slip, v < V
throughout), SN (stick, then slip slower than the belt), SNP, SPN, NP.
"""

from __future__ import annotations

import math

from ..core.model import HybridSystem, Interval

POSITIVE = Interval(0, math.inf, open_lo=True)
NONNEG = Interval(0, math.inf)


def make_stick_slip_belt() -> HybridSystem:
    s = HybridSystem("stick_slip_belt")
    V = s.parameter("V", POSITIVE, "belt speed (> 0)")
    zeta = s.parameter("zeta", NONNEG, "viscous damping ratio (>= 0)")
    mu_s = s.parameter("mu_s", POSITIVE, "static friction coefficient (> 0)")
    k1 = s.parameter("k1", NONNEG, "friction slope at zero slip (velocity weakening, >= 0)")
    k3 = s.parameter("k3", NONNEG, "cubic friction coefficient (>= 0)")
    x = s.state("x", description="position")
    v = s.state("v", description="velocity dx/dt")

    u = v - V                                             # velocity relative to the belt
    A = -2 * zeta * v - x                                 # force besides friction
    smooth = -k1 * u + k3 * u ** 3                        # mu(u) without its jump
    s.mode("stick", [V, 0], inside={"A<=mu_s": mu_s - A, "A>=-mu_s": A + mu_s}, sliding=True)
    s.mode("slip_pos", [v, A - (mu_s + smooth)], inside={"v>V": u})
    s.mode("slip_neg", [v, A - (-mu_s + smooth)], inside={"v<V": -u})

    s.event("h_p", A - mu_s)                              # stick -> slip faster than the belt
    s.event("h_n", A + mu_s)                              # stick -> slip slower than the belt
    s.event("h", u)                                       # a slip reaches the belt speed
    s.event("h_sec", v)                                   # the section: v = 0, downwards
    s.reset("g_id")
    s.reset("g_belt", [x, V])                             # onto v = V exactly

    s.transition("stick", "h_p", +1, "g_id", "slip_pos")
    s.transition("stick", "h_n", -1, "g_id", "slip_neg")
    s.transition("slip_pos", "h", -1, "g_belt",
                 [("slip_neg", -(A + mu_s)), ("slip_pos", A - mu_s), ("stick", None)])
    s.transition("slip_neg", "h", +1, "g_belt",
                 [("slip_pos", A - mu_s), ("slip_neg", -(A + mu_s)), ("stick", None)])
    s.initial([("slip_pos", u), ("slip_neg", -u), ("slip_pos", A - mu_s),
               ("slip_neg", -(A + mu_s)), ("stick", None)])
    s.set_section("h_sec", "g_id", -1)

    for name, mode, event, reset in [
            ("stick_pos", "stick", "h_p", "g_id"), ("stick_neg", "stick", "h_n", "g_id"),
            ("pos_belt", "slip_pos", "h", "g_belt"), ("neg_belt", "slip_neg", "h", "g_belt"),
            ("neg_sec", "slip_neg", "h_sec", "g_id"), ("pos_sec", "slip_pos", "h_sec", "g_id")]:
        s.triplet(name, mode, event, reset)

    s.output("x_max", x, "max", "largest x over the orbit")
    s.output("x_min", x, "min", "smallest x over the orbit")
    s.output("x_mean", x, "mean", "mean position over the period")

    for name, modes in [("N", ["slip_neg"]), ("NP", ["slip_neg", "slip_pos"]),
                        ("SN", ["stick", "slip_neg"]), ("SNP", ["stick", "slip_neg", "slip_pos"]),
                        ("SPN", ["stick", "slip_pos", "slip_neg"])]:
        s.orbit_type(name, modes)
    return s
