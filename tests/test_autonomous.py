"""Autonomous systems (issue 12, item 4): a free period, the Poincaré section,
the integral phase condition, and the self-excited stick_slip_belt:

    x'' + 2 zeta x' + x = -mu(x' - V),   mu(u) = mu_s sgn(u) - k1 u + k3 u^3

Period and amplitude (largest and smallest x) of the simulator's and the
BVP's orbits against a long, tight solve_ivp simulation written here (it
shares nothing with vdbvp), for a pure-slip orbit (no event, V just below the
Hopf point) and a stick-slip orbit.
"""
import functools
import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vdbvp.core.bvp import SignatureProblem, discretize, solve_accurate
from vdbvp.core.conditions import View
from vdbvp.core.model import HybridSystem
from vdbvp.core.phase import integral_phase
from vdbvp.core.poincare import PoincareSimulator
from vdbvp.core.simulate import Simulator, periodic_orbit
from vdbvp.core.solvers import solve_square, square_nlpsol
from vdbvp.errors import ModelError, SignatureError, SimulationError, SolverError
from vdbvp.systems import SYSTEMS

ZETA, MU_S, K1, K3 = 0.05, 0.4, 0.3, 0.1
V_HOPF = math.sqrt((K1 - 2 * ZETA) / (3 * K3))      # linear damping 2 zeta - k1 + 3 k3 V^2 = 0
V_SLIP, V_STICK = 0.75, 0.6
TOL = 1e-8
SYSTEM = SYSTEMS["stick_slip_belt"]()


def params(V):
    return dict(V=V, zeta=ZETA, mu_s=MU_S, k1=K1, k3=K3)


# ------------------------------------------------------------- the reference
def slow_slip(t, y, V):
    """The slip slower than the belt (v < V): -mu(u) = mu_s + k1 u - k3 u^3."""
    x, v = y
    u = v - V
    return [v, -2 * ZETA * v - x + MU_S + K1 * u - K3 * u ** 3]


def crossings(sol, V):
    """Times and x of the v = 0 crossings downwards (x largest) and upwards (x smallest)."""
    down, up = sol.t_events[0], sol.t_events[1]
    return down, sol.y_events[0][:, 0], up, sol.y_events[1][:, 0]


def v_zero_down(t, y, V):
    return y[1]


def v_zero_up(t, y, V):
    return y[1]


v_zero_down.direction, v_zero_up.direction = -1, 1


@functools.lru_cache(maxsize=None)
def reference_slip(V, t_end=1200.0):
    """(period, x_max, x_min) of the pure slip, by a long simulation from x* + 0.6.
    The slip law holds only while v < V: checked over the last cycles."""
    x_eq = MU_S - K1 * V + K3 * V ** 3
    sol = solve_ivp(slow_slip, (0, t_end), [x_eq + 0.6, 0.0], args=(V,), method="DOP853",
                    rtol=1e-13, atol=1e-14, events=[v_zero_down, v_zero_up], dense_output=True)
    down, xd, up, xu = crossings(sol, V)
    late = np.linspace(t_end - 50, t_end, 5001)
    assert np.max(sol.sol(late)[1]) < V - 0.05, "the reference left the pure slip"
    assert abs((down[-1] - down[-2]) - (down[-2] - down[-3])) < 1e-11, "not settled"
    return down[-1] - down[-2], xd[-1], xu[-1]


def belt_speed(t, y, V):
    return y[1] - V


belt_speed.terminal, belt_speed.direction = True, 1


@functools.lru_cache(maxsize=None)
def reference_stick_slip(V, cycles=6):
    """(period, x_max, x_min) of the stick-slip orbit: slips by solve_ivp from rest,
    sticks (x = x0 + V t) in closed form until -2 zeta V - x reaches -mu_s."""
    x_exit = MU_S - 2 * ZETA * V
    y, t, exits, xmax, xmin = [0.0, 0.0], 0.0, [], [], []
    for _ in range(cycles):
        sol = solve_ivp(slow_slip, (t, t + 100), y, args=(V,), method="DOP853", rtol=1e-13,
                        atol=1e-14, events=[v_zero_down, v_zero_up, belt_speed])
        assert sol.status == 1, "the slip did not reach the belt speed"
        t, x = sol.t_events[2][0], sol.y_events[2][0][0]
        xmax.append(sol.y_events[0][-1][0])
        xmin.append(sol.y_events[1][-1][0])
        A = -2 * ZETA * V - x
        assert -MU_S <= A <= MU_S, "arrival at the belt speed is no stick"
        t += (x_exit - x) / V                      # the stick
        exits.append(t)
        y = [x_exit, V]
    assert abs((exits[-1] - exits[-2]) - (exits[-2] - exits[-3])) < 1e-12
    return exits[-1] - exits[-2], xmax[-1], xmin[-1]


@functools.lru_cache(maxsize=None)
def simulated(V):
    return periodic_orbit(SYSTEM, params(V))


def assert_period_and_amplitude(orbit, ref):
    period, x_max, x_min = ref
    assert orbit.period == pytest.approx(period, abs=TOL)
    assert orbit.output("x_max") == pytest.approx(x_max, abs=TOL)
    assert orbit.output("x_min") == pytest.approx(x_min, abs=TOL)


# ------------------------------------------------------------- simulation
def test_stick_slip_orbit_by_simulation():
    orbit = simulated(V_STICK)
    assert orbit.orbit_type == "SN" and orbit.cyclic_signature == ["neg_belt", "stick_neg"]
    assert orbit.signature == ["neg_belt", "stick_neg", "neg_sec"]
    assert orbit.segments[0].t_start == 0.0 and orbit.segments[-1].t_end == orbit.period
    assert_period_and_amplitude(orbit, reference_stick_slip(V_STICK))


@pytest.mark.slow
def test_pure_slip_orbit_by_simulation():
    orbit = simulated(V_SLIP)
    assert orbit.orbit_type == "N" and orbit.signature == ["neg_sec"]
    assert orbit.cyclic_signature == [] and orbit.info["newton_iterations"] > 0
    assert_period_and_amplitude(orbit, reference_slip(V_SLIP))


# ------------------------------------------------------------- collocation
def test_stick_slip_orbit_by_collocation():
    orbit = simulated(V_STICK)
    for signature in (orbit.signature, orbit.bvp_signature):     # anchored and cyclic
        sol = solve_accurate(SignatureProblem(SYSTEM, signature), orbit.params, orbit)
        assert sol.stats["isolation"] > 0.5             # the stick forgets: multiplier 0
        assert_period_and_amplitude(sol.to_orbit(), reference_stick_slip(V_STICK))


@pytest.mark.slow
def test_pure_slip_orbit_by_collocation():
    """One segment, ended by the section v = 0 (downwards); the period is free."""
    orbit = simulated(V_SLIP)
    problem = SignatureProblem.for_orbit(orbit)
    assert problem.signature == ["neg_sec"] and problem.formulation == "anchored"
    assert_period_and_amplitude(solve_accurate(problem, orbit.params, orbit).to_orbit(),
                                reference_slip(V_SLIP))


@pytest.mark.slow
def test_integral_phase_condition():
    """With the section opened, the integral phase condition against the orbit at
    V = 0.75 fixes the phase at V = 0.76: same period and amplitude as the section
    formulation, from a different point on the orbit."""
    ref_orbit = simulated(V_SLIP)
    ref = discretize(SignatureProblem.for_orbit(ref_orbit)).solve(ref_orbit.params, ref_orbit)
    section = discretize(SignatureProblem(SYSTEM, ["neg_sec"])).solve(params(0.76), ref_orbit)
    bvp = discretize(SignatureProblem(SYSTEM, ["neg_sec"], open_section=True))
    g = ca.vertcat(bvp.F_expr, integral_phase(ref).build(View(bvp)))
    assert g.numel() == bvp.nw                          # square again
    p = bvp.parameter_values(params(0.76))
    w, _ = solve_square(square_nlpsol("phase", bvp.w_sym, bvp.p_sym, g),
                        ca.Function("g", [bvp.w_sym, bvp.p_sym], [g]), ref.w, p, 1e-10, str,
                        "integral phase", J=ca.Function("J", [bvp.w_sym, bvp.p_sym],
                                                        [ca.jacobian(g, bvp.w_sym)]))
    assert float(bvp.period_of(w, p)) == pytest.approx(float(section.to_orbit().period), abs=1e-10)
    assert abs(w[1]) > 1e-6                             # v(0) != 0: not on the section


# ------------------------------------------------------------- onset and errors
@pytest.mark.slow
def test_hopf_onset():
    """Just below V_H a small orbit of period ~2 pi; just above, the equilibrium."""
    orbit = simulated(V_HOPF - 0.002)
    assert orbit.orbit_type == "N" and abs(orbit.period - 2 * math.pi) < 0.02
    assert orbit.output("x_max") - orbit.output("x_min") < 0.3
    x_eq = MU_S - K1 * (V_HOPF + 0.01) + K3 * (V_HOPF + 0.01) ** 3
    with pytest.raises(SimulationError, match="settles at the equilibrium"):
        PoincareSimulator(SYSTEM, params(V_HOPF + 0.01)).periodic_orbit([x_eq + 0.01, 0.0])


@pytest.mark.filterwarnings("ignore::scipy.sparse.linalg.MatrixRankWarning")
def test_an_equilibrium_is_no_orbit_of_the_bvp():
    """The equilibrium (x*, 0) lies on the section v = 0 and solves the one-segment BVP
    for any duration: the solve must refuse it, not return it as an orbit."""
    V = 0.8
    x_eq = MU_S - K1 * V + K3 * V ** 3
    bvp = discretize(SignatureProblem(SYSTEM, ["neg_sec"]))
    w0 = bvp.pack([(lambda tau: np.array([x_eq, 0.0]), 2 * math.pi)])
    with pytest.raises(SolverError, match="equilibrium"):
        bvp.solve(params(V), w0)


def test_section_declarations_are_checked():
    belt = SYSTEMS["friction_belt"]()
    with pytest.raises(ModelError, match="autonomous"):
        belt.set_section("h", "g_id", -1)
    with pytest.raises(ModelError, match="Poincaré section"):
        SYSTEM.transition("slip_neg", "h_sec", -1, "g_id", "slip_neg")
    with pytest.raises(ModelError, match="must be the identity"):
        SYSTEMS["stick_slip_belt"]().set_section("h_sec", "g_belt", -1)
    plain = HybridSystem("plain")
    x = plain.state("x")
    plain.mode("m", [-x])
    with pytest.raises(ModelError, match="no Poincaré section"):
        PoincareSimulator(plain, {})
    with pytest.raises(ModelError, match="autonomous"):
        Simulator(SYSTEM, params(0.6)).run_period(np.zeros(2))


def test_phase_condition_on_a_forced_system_is_refused():
    belt = SYSTEMS["friction_belt"]()
    with pytest.raises(SignatureError, match="a phase condition is for autonomous systems"):
        SignatureProblem(belt, ["neg_wrap"], open_section=True)
    with pytest.raises(SignatureError, match="its events fix the phase"):
        SignatureProblem(SYSTEM, ["neg_belt", "stick_neg"], open_section=True)
