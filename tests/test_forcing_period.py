"""A forcing period that depends on a parameter: Periodic(2*pi/omega).

    x'' + c x' + k x = A cos(omega t) - mu sign(x')

is the built-in friction oscillator (forcing cos s) in the time s = omega t,
with k' = k/omega^2, c' = c/omega, A' = A/omega^2, mu' = mu/omega^2 and
v' = v/omega. So the orbit of the omega system at omega must be the built-in
orbit, rescaled by hand: switching times t = s/omega, x the same, v = omega v',
and means of mu|v| and A cos(omega t) v multiplied by omega^3. This holds for
the simulator, for a collocation BVP built once and solved at two omegas, and
for a solve with omega as a free unknown (the period stays symbolic in p).
"""
import functools
import math

import casadi as ca
import numpy as np
import pytest

from vdbvp.core.bvp import SignatureProblem, discretize
from vdbvp.core.collocation import Collocation
from vdbvp.core.conditions import View, zero_drift
from vdbvp.core.model import HybridSystem, Interval, Periodic
from vdbvp.core.simulate import periodic_orbit
from vdbvp.core.solvers import solve_square, square_nlpsol
from vdbvp.errors import ModelError, ParameterError
from vdbvp.systems import SYSTEMS

POS = Interval(0, math.inf, open_lo=True)
FIXED = dict(k=4.0, c=0.1, A=1.0, mu=0.6)        # physical parameters of the omega system
TOL = 1e-9


def forced_oscillator() -> HybridSystem:
    s = HybridSystem("forced_oscillator")
    k, c = s.parameter("k", POS), s.parameter("c", Interval(0, math.inf))
    A, mu = s.parameter("A", Interval(0, math.inf)), s.parameter("mu", POS)
    om = s.parameter("omega", POS, "forcing frequency")
    x, v = s.state("x"), s.state("v")
    t = s.state("t", Periodic(2 * ca.pi / om), "forcing phase, in [0, 2pi/omega)")
    F = -k * x + A * ca.cos(om * t)
    s.mode("stick", [0, 0, 1], inside={"F<=mu": mu - F, "F>=-mu": F + mu})
    s.mode("slip_pos", [v, F - c * v - mu, 1], inside={"v>0": v})
    s.mode("slip_neg", [v, F - c * v + mu, 1], inside={"v<0": -v})
    s.event("h_p", F - mu)
    s.event("h_n", F + mu)
    s.event("h", v)
    s.event("h_2pi", 2 * ca.pi / om - t)
    s.reset("g_id")
    s.reset("g_stop", [x, 0, t])
    s.reset("g_2pi", [x, v, t - 2 * ca.pi / om])
    s.set_wrap("h_2pi", "g_2pi")
    s.transition("stick", "h_p", +1, "g_id", "slip_pos")
    s.transition("stick", "h_n", -1, "g_id", "slip_neg")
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
    s.quadrature("W_friction", mu * ca.fabs(v))
    s.quadrature("W_forcing", A * ca.cos(om * t) * v)
    s.output("friction_power", mu * ca.fabs(v), "mean")
    s.output("amplitude", ca.fabs(x), "max")
    return s


def rescaled(omega: float) -> dict:
    w2 = omega * omega
    return dict(k=FIXED["k"] / w2, c=FIXED["c"] / omega, A=FIXED["A"] / w2, mu=FIXED["mu"] / w2)


@pytest.fixture(scope="module")
def systems():
    return SYSTEM, BUILTIN


SYSTEM, BUILTIN = forced_oscillator(), SYSTEMS["friction_oscillator"]()


@functools.lru_cache(maxsize=None)
def orbits(omega: float):
    """(omega system's orbit, built-in orbit at the rescaled parameters), by simulation."""
    return periodic_orbit(SYSTEM, dict(FIXED, omega=omega)), periodic_orbit(BUILTIN, rescaled(omega))


def assert_same_orbit(orbit, ref, omega):
    """``orbit`` (time t) against the built-in ``ref`` (time s = omega t)."""
    assert orbit.signature == ref.signature
    assert orbit.period == pytest.approx(2 * math.pi / omega, abs=1e-14)
    got = [(s.t_start, s.t_end) for s in orbit.segments]
    want = [(s.t_start / omega, s.t_end / omega) for s in ref.segments]
    np.testing.assert_allclose(got, want, rtol=0, atol=TOL)
    for seg, rs in zip(orbit.segments, ref.segments):
        for s in np.linspace(rs.t_start, rs.t_end, 5):
            x, v, _ = rs.dense(s)[:3]
            np.testing.assert_allclose(seg.dense(s / omega)[:3], [x, omega * v, s / omega],
                                       rtol=0, atol=TOL)
    for q in ("W_friction", "W_forcing"):
        assert orbit.mean(q) == pytest.approx(omega ** 3 * ref.mean(q), abs=TOL)
    assert orbit.output("friction_power") == pytest.approx(omega ** 3 * ref.mean("W_friction"),
                                                           abs=TOL)
    assert orbit.output("amplitude") == pytest.approx(ref.output("amplitude"), abs=1e-8)


@pytest.mark.parametrize("omega", [0.7, 1.3])
def test_simulation_matches_hand_rescaling(systems, omega):
    orbit, ref = orbits(omega)
    assert orbit.cyclic_modes == ref.cyclic_modes
    assert_same_orbit(orbit, ref, omega)


def test_one_bvp_solved_at_two_omegas(systems):
    """The BVP is built once; its closing shift and mean follow omega."""
    sysw = systems[0]
    guess = orbits(0.7)[0]
    bvp = discretize(SignatureProblem(sysw, guess.cyclic_signature), Collocation(ntst=12))
    mean = ca.Function("mean", [bvp.w_sym, bvp.p_sym], [View(bvp).output("friction_power")])
    for omega in (0.7, 0.75):
        params = dict(FIXED, omega=omega)
        sol = bvp.solve(params, guess)
        ref = orbits(omega)[1]
        assert_same_orbit(sol.to_orbit(), ref, omega)
        assert float(mean(sol.w, sol.p)) == pytest.approx(omega ** 3 * ref.mean("W_friction"),
                                                          abs=TOL)


@pytest.mark.slow
def test_omega_as_a_free_unknown(systems):
    """Solve for omega such that the mean friction power is that of omega* = 0.7,
    starting from the orbit at omega = 0.75: omega is an unknown of the BVP."""
    sysw = systems[0]
    omega_star = 0.7
    target = omega_star ** 3 * orbits(omega_star)[1].mean("W_friction")
    guess = orbits(0.75)[0]
    bvp = discretize(SignatureProblem(sysw, guess.cyclic_signature), Collocation(ntst=12))
    om = ca.SX.sym("om")
    p_of = ca.vertcat(*[FIXED[n] for n in ("k", "c", "A", "mu")], om)
    cond = zero_drift("friction_power", target).build(View(bvp))
    G = ca.Function("G", [bvp.w_sym, bvp.p_sym], [ca.vertcat(bvp.F_expr, cond)])
    u = ca.vertcat(bvp.w_sym, om)
    g = G(bvp.w_sym, p_of)
    empty = ca.SX.sym("none", 0)
    solver = square_nlpsol("free", u, empty, g)
    Gu = ca.Function("Gu", [u, empty], [g])
    Ju = ca.Function("Ju", [u, empty], [ca.jacobian(g, u)])
    u0 = np.concatenate([bvp.guess_from_orbit(guess), [0.75]])
    u_sol, _ = solve_square(solver, Gu, u0, [], 1e-10, str, "free omega", J=Ju)
    assert u_sol[-1] == pytest.approx(omega_star, abs=1e-9)


def test_period_must_use_declared_parameters():
    s = HybridSystem("bad")
    om = ca.SX.sym("omega")                     # not declared with s.parameter
    with pytest.raises(ModelError, match="not a parameter declared before"):
        s.state("t", Periodic(2 * ca.pi / om))
    s2 = HybridSystem("bad2")
    x = s2.state("x")
    with pytest.raises(ModelError, match="uses x"):
        s2.state("t", Periodic(1 + x))
    with pytest.raises(ModelError, match="constant period"):
        s2.parameter("phi", Periodic(2 * ca.pi / x))


def test_period_must_be_positive(systems):
    """A period that is not finite and > 0 at the parameters is refused by name."""
    s = HybridSystem("neg")
    a = s.parameter("a")
    s.state("t", Periodic(a))
    assert s.period([2.5]) == 2.5
    with pytest.raises(ParameterError, match="period"):
        s.period([-1.0])
    with pytest.raises(ModelError, match="depends on parameters"):
        _ = s.periodic_state
    assert "omega" in str(systems[0].states[2].domain)       # the domain prints its expression
