"""The friction_belt flagship against its own closed form (vdbvp/audit/belt_oracle.py).

    x'' + x = cos(omega t) - F sgn(x' - V),   F = 0.3, (omega, V) in [0.3, 0.95] x [0.02, 1.5]

The oracle is checked first against independent numerics (solve_ivp) and the
defining conditions of its events; then the simulator and the collocation BVP
are compared with it at random points of the box: orbit types, switching
times and x(t). Where the period-one orbit is not isolated (omega = 1/n, with
a pure slip) both methods must refuse with NotIsolatedError.
"""
import functools
import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from vdbvp.audit import belt_oracle as oracle
from vdbvp.core.bvp import SignatureProblem, discretize, solve_accurate
from vdbvp.core.conditions import View, grazing_sliding
from vdbvp.core.floquet import floquet
from vdbvp.core.orbit import NotIsolatedError
from vdbvp.core.simulate import periodic_orbit
from vdbvp.core.solvers import solve_square, square_nlpsol
from vdbvp.errors import ParameterError, SignatureError
from vdbvp.systems import SYSTEMS
from vdbvp.systems.friction_belt import ORBIT_TYPES

F = 0.3
TOL_SIM = 1e-10            # switching times and states, simulation
TOL_BVP = 1e-9             # switching times, collocation (error estimate target 1e-11)
TOL_BVP_X = 1e-7           # x(t) between mesh points: the polynomial is O(h^(NCOL+1)) there
SYSTEM = SYSTEMS["friction_belt"]()
TRIPLET = {"stick": {"slip_pos": "stick_pos", "slip_neg": "stick_neg"},
           "slip_pos": "pos_belt", "slip_neg": "neg_belt"}
WRAP = {"stick": "stick_wrap", "slip_pos": "pos_wrap", "slip_neg": "neg_wrap"}
_rng = np.random.default_rng(2008)
RANDOM = [(round(float(_rng.uniform(0.3, 0.95)), 6), round(float(_rng.uniform(0.02, 1.5)), 6))
          for _ in range(14)]
FAST = [(0.3571, 1.2), (0.8, 0.3), (0.45, 0.45)]      # a pure slip (N), NP and SN


def params(omega, V):
    return dict(omega=omega, F=F, V=V)


@functools.lru_cache(maxsize=None)
def reference(omega, V):
    return oracle.periodic_orbits(omega, F, V)


@functools.lru_cache(maxsize=None)
def simulated(omega, V):
    return periodic_orbit(SYSTEM, params(omega, V))


def matching(orbit, found):
    """The oracle orbit with the simulator's phase sequence (the only one)."""
    same = [r for r in found.orbits if r.modes == [s.mode for s in orbit.segments]]
    assert len(same) == 1, ([s.mode for s in orbit.segments], [r.modes for r in found.orbits])
    return same[0]


def expected_signature(ref):
    modes = ref.modes
    out = [TRIPLET[m][modes[i + 1]] if m == "stick" else TRIPLET[m] for i, m in enumerate(modes[:-1])]
    return out + [WRAP[modes[-1]]]


def assert_matches(orbit, ref, tol, tol_x=None):
    assert orbit.signature == expected_signature(ref)
    letters = "".join({"stick": "S", "slip_neg": "N", "slip_pos": "P"}[m] for m in ref.cyclic_modes)
    if letters in ORBIT_TYPES:
        assert orbit.orbit_type == letters
    else:
        assert orbit.orbit_type.startswith("other: ")
    np.testing.assert_allclose(orbit.switch_times, ref.switch_times, rtol=0, atol=tol)
    ts = np.linspace(0, ref.p.T, 41)
    got = np.array([orbit.state_at(t)[:2] for t in ts]).T
    np.testing.assert_allclose(got, ref.at(ts), rtol=0, atol=tol_x or tol)


# ------------------------------------------------------------- the oracle itself
@pytest.mark.parametrize("mode", ["slip_pos", "slip_neg"])
def test_oracle_slip_solves_the_ode(mode):
    p = oracle.Params(0.7, F, 0.4)
    s = 1.0 if mode == "slip_pos" else -1.0
    num = solve_ivp(lambda t, y: [y[1], -y[0] + math.cos(p.omega * t) - s * F], (1.0, 9.0),
                    [0.3, -0.2], method="DOP853", rtol=1e-13, atol=1e-14, dense_output=True)
    ts = np.linspace(1.0, 9.0, 9)
    np.testing.assert_allclose(np.array(oracle.state(mode, 0.3, -0.2, 1.0, ts, p)), num.sol(ts),
                               rtol=0, atol=1e-10)


@pytest.mark.parametrize("point", FAST + RANDOM[:4])
def test_oracle_orbits_satisfy_their_events(point):
    """Each phase ends on its event, a stick holds inside |A| <= F, and one period closes."""
    found = reference(*point)
    assert found.orbits and found.family is None
    for ref in found.orbits:
        p = ref.p
        end = oracle.state(*ref.phases[-1][:4], p.T, p)
        np.testing.assert_allclose(end, ref.y0, rtol=0, atol=1e-11)
        for (m, x0, v0, t0, t1), nxt in zip(ref.phases, ref.phases[1:]):
            x1, v1 = oracle.state(m, x0, v0, t0, t1, p)
            np.testing.assert_allclose([x1, v1], nxt[1:3], rtol=0, atol=1e-12)
            A = math.cos(p.omega * t1) - x1
            if m == "stick":
                assert abs(abs(A) - F) < 1e-12
            else:
                assert abs(v1 - p.V) < 1e-12
            if m == "stick":
                ts = np.linspace(t0, t1, 50)
                assert np.all(np.abs(np.cos(p.omega * ts) - (x0 + p.V * (ts - t0))) <= F + 1e-12)


def test_oracle_pure_slip_is_a_solve_ivp_orbit():
    """The pure slip x = F + K cos(omega t) against solve_ivp over one period."""
    ref = reference(0.3571, 1.2).orbits[0]
    assert ref.kind == "pure_slip"
    p = ref.p
    num = solve_ivp(lambda t, y: [y[1], -y[0] + math.cos(p.omega * t) + F], (0, p.T),
                    list(ref.y0), method="DOP853", rtol=1e-13, atol=1e-14, dense_output=True)
    ts = np.linspace(0, p.T, 13)
    np.testing.assert_allclose(num.sol(ts), ref.at(ts), rtol=0, atol=1e-10)
    assert np.max(num.sol(np.linspace(0, p.T, 400))[1]) < p.V


def test_oracle_family_at_one_over_n():
    for omega in (0.5, 1 / 3):
        found = reference(omega, 1.2)
        assert found.family is not None and "1/n" in found.family
        assert all(o.kind != "pure_slip" for o in found.orbits)


# ------------------------------------------------------------- simulation
@pytest.mark.parametrize("point", FAST)
def test_simulation_matches_oracle(point):
    orbit = simulated(*point)
    assert_matches(orbit, matching(orbit, reference(*point)), TOL_SIM)


@pytest.mark.slow
@pytest.mark.parametrize("point", RANDOM)
def test_simulation_matches_oracle_random(point):
    orbit = simulated(*point)
    assert_matches(orbit, matching(orbit, reference(*point)), TOL_SIM)


def test_pure_slip_is_neutral_yet_found():
    """From rest the motion never settles (no damping: the pure slip is neutrally
    stable), yet the simulator returns the isolated orbit by solving the fixed point."""
    settle = oracle.attractor(0.3571, F, 1.2, periods=200)
    assert settle.period is None and not settle.sticks
    orbit = simulated(0.3571, 1.2)
    assert orbit.orbit_type == "N" and orbit.info["newton_iterations"] > 0
    K = 1 / (1 - 0.3571 ** 2)
    ts = np.linspace(0, orbit.period, 9)
    np.testing.assert_allclose([orbit.state_at(t)[0] for t in ts], F + K * np.cos(0.3571 * ts),
                               rtol=0, atol=TOL_SIM)


def test_outputs_of_the_pure_slip():
    """amplitude = max |x| = F + K (at t = 0); friction power F <|v - V|> = F V (<v> = 0)."""
    omega, V = 0.3571, 1.2
    K = 1 / (1 - omega ** 2)
    for orbit in (simulated(omega, V), solved(simulated(omega, V))):
        assert orbit.output("amplitude") == pytest.approx(F + K, abs=1e-9)
        assert orbit.output("friction_power") == pytest.approx(F * V, abs=1e-9)


@pytest.mark.parametrize("omega", [0.5, 1 / 3])
def test_simulation_refuses_a_family(omega):
    with pytest.raises(NotIsolatedError, match="not isolated: a family of period-one orbits"):
        periodic_orbit(SYSTEM, params(omega, 1.2))


@pytest.mark.parametrize("point", FAST)
def test_floquet_multipliers_against_the_oracle(point):
    """The pure slip's period map is a rotation by T = 2 pi/omega: multipliers
    exp(+-2 pi i/omega); a stick orbit's are d tau_k/d tau (the oracle's exit-time
    map) and 0; a crossing orbit's those of the oracle's period map (differences)."""
    orbit = simulated(*point)
    ref = matching(orbit, reference(*point))
    fl = floquet(orbit)
    assert fl.status.name == "OK", fl.message
    got = np.sort_complex(np.asarray(fl.multipliers))
    if ref.kind == "pure_slip":
        want = np.exp(np.array([-1j, 1j]) * 2 * math.pi / point[0])
    elif ref.kind == "stick":
        want = np.array([0.0, ref.multiplier])
    else:
        want = ref.info["multipliers"]
    np.testing.assert_allclose(got, np.sort_complex(np.asarray(want, complex)), rtol=0, atol=1e-6)


# ------------------------------------------------------------- collocation
def solved(orbit):
    return solve_accurate(SignatureProblem.for_orbit(orbit), orbit.params, orbit).to_orbit()


@pytest.mark.parametrize("point", [(0.3571, 1.2), (0.45, 0.45)])
def test_collocation_matches_oracle(point):
    orbit = simulated(*point)
    assert_matches(solved(orbit), matching(orbit, reference(*point)), TOL_BVP, TOL_BVP_X)


@pytest.mark.slow
@pytest.mark.parametrize("point", RANDOM[:8])
def test_collocation_matches_oracle_random(point):
    orbit = simulated(*point)
    assert_matches(solved(orbit), matching(orbit, reference(*point)), TOL_BVP, TOL_BVP_X)


def test_orbit_without_events_is_one_anchored_segment():
    """A pure slip has no event: its cyclic signature is empty and the BVP is the one
    segment closed through the wrap (issue 11, item 5)."""
    orbit = simulated(0.3571, 1.2)
    assert orbit.cyclic_signature == [] and orbit.bvp_signature == ["neg_wrap"]
    problem = SignatureProblem.for_orbit(orbit)
    assert problem.formulation == "anchored" and problem.signature == ["neg_wrap"]
    with pytest.raises(SignatureError, match="neg_wrap"):
        SignatureProblem(SYSTEM, [])


def test_collocation_refuses_a_family():
    """One BVP, solved near and at omega = 1/2: isolated at 0.501, a family at 0.5."""
    guess = simulated(0.52, 1.2)
    bvp = discretize(SignatureProblem.for_orbit(guess))
    sol = bvp.solve(params(0.501, 1.2), guess)
    assert sol.stats["isolation"] > 1e-3
    with pytest.raises(NotIsolatedError, match="not isolated"):
        bvp.solve(params(0.5, 1.2), guess)


def test_grazing_of_the_pure_slip_with_omega_free():
    """The pure slip grazes the belt speed where K omega = V: with V = 1.2 fixed the
    BVP {neg_wrap} split at the tangency, with omega an unknown, must find
    omega* = (sqrt(1 + 4 V^2) - 1) / (2 V) (the period 2 pi/omega stays symbolic)."""
    V = 1.2
    omega_star = (math.sqrt(1 + 4 * V * V) - 1) / (2 * V)
    guess = simulated(0.6, V)
    cond = grazing_sliding(1, "h")
    problem = SignatureProblem(SYSTEM, ["neg_wrap"], splits=cond.splits)
    bvp = discretize(problem)
    om = ca.SX.sym("om")
    p_of = ca.vertcat(om, F, V)
    G = ca.Function("G", [bvp.w_sym, bvp.p_sym],
                    [ca.vertcat(bvp.F_expr, cond.build(View(bvp)))])
    u = ca.vertcat(bvp.w_sym, om)
    g = G(bvp.w_sym, p_of)
    none = ca.SX.sym("none", 0)
    # the tangency of the guess: v is largest at omega t = 3 pi / 2
    t_cut = 1.5 * math.pi / 0.6
    w0 = bvp.guess_from_orbit(guess, split_times={0: t_cut})
    u_sol, _ = solve_square(square_nlpsol("graze", u, none, g), ca.Function("Gu", [u, none], [g]),
                            np.concatenate([w0, [0.6]]), [], 1e-10, str, "grazing",
                            J=ca.Function("Ju", [u, none], [ca.jacobian(g, u)]))
    assert u_sol[-1] == pytest.approx(omega_star, abs=1e-9)


# ------------------------------------------------------------- the model
def test_inside_conditions_hold_on_the_oracle():
    p = SYSTEM.parameter_vector(params(0.45, 0.45))
    for ref in reference(0.45, 0.45).orbits:
        for m, x0, v0, t0, t1 in ref.phases:
            fn = ca.Function("inside", [SYSTEM.y, SYSTEM.p], [ca.vertcat(*SYSTEM.inside[m].values())])
            for t in np.linspace(t0, t1, 9)[1:-1]:
                x, v = oracle.state(m, x0, v0, t0, t, ref.p)
                assert np.all(np.asarray(fn([x, v, t], p)).ravel() >= -1e-12), (m, t)


def test_model_declarations():
    assert SYSTEM.sliding == {"stick"}
    assert SYSTEM.period(params(0.5, 1.0)) == pytest.approx(4 * math.pi, abs=1e-15)
    with pytest.raises(ParameterError, match="omega"):
        SYSTEM.parameter_vector(params(0.0, 1.0))
    with pytest.raises(ParameterError, match="V"):
        SYSTEM.parameter_vector(params(0.5, -1.0))
