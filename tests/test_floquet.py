"""Floquet multipliers against closed forms derived here, not by the code under test.

* VDS, stick orbit: after v = 0 the stick holds v = 0 whatever came before, so
  the period map of v is constant near the orbit: multiplier exactly 0.
* VDS, stick-free orbit (E6): in slip dv/dt = sin t -+ eps f_n(t) does not
  depend on v, so a perturbation of v is carried unchanged, and at a v = 0
  crossing at t_c it only changes the crossing time by -dv/a_before; after
  it v differs by a_after * dt, so dv_after = (a_after / a_before) dv. Hence
  dP/dv0 = prod over crossings of a_after / a_before, checked against a finite
  difference of the oracle's period map.
* Friction oscillator: in slip (x, v)' = A_lin (x, v) + forcing(t) with
  A_lin = [[0, 1], [-k, -c]]; at fixed phase, a slip of duration tau maps
  perturbations by expm(A_lin tau); a crossing of v = 0 from a slip with
  acceleration a- into one with a+ at the same (x, t) is diag(1, a+/a-) (the
  same argument as for the VDS, x continuous). Non-stop orbit: the product of
  these. Orbit with stick phases: a stick is entered at v = 0 and leaves at the
  time F = +-mu fixes from x alone, with zero acceleration at the exit (no jump
  in the field), so the map from one stick position x_s to the next is
  d x_s' / d x_s = expm(A_lin tau_slip)[0, 0] (v(tau) = 0 at the stop): the
  period map has rank one, multipliers 0 and the product over its slips.
* A forced linear oscillator in one mode: the period map is expm(A_lin 2 pi),
  multipliers exp(lambda 2 pi), lambda = -c/2 +- i sqrt(k - c^2/4).
* An autonomous limit cycle written by hand (r' = r (a - r^2), theta' = 1):
  nontrivial multiplier exp(-2 a 2 pi), trivial 1 along the flow.
"""
import json
import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.linalg import expm

from vdbvp.audit import vds_oracle as oracle
from vdbvp.core import floquet as fq
from vdbvp.core.bvp import BVPSolution, SignatureProblem, discretize, solve_orbit
from vdbvp.core.collocation import Collocation
from vdbvp.core.model import HybridSystem, Interval, Periodic
from vdbvp.core.orbit import Orbit, Segment
from vdbvp.core.simulate import periodic_orbit
from vdbvp.systems import VDS, make_friction_oscillator

TWO_PI = 2 * math.pi
ALPHA, PHI = 0.456, 2 * math.pi / 3
_ORBITS = {}


def _sim(system, **params):
    """The simulator's periodic orbit, computed once per module run."""
    key = (system.name, tuple(sorted(params.items())))
    if key not in _ORBITS:
        _ORBITS[key] = periodic_orbit(system, params)
    return _ORBITS[key]


# ---------------------------------------------------------------- the VDS
@pytest.mark.parametrize("eps, phi", [(0.8, math.pi), (0.6, PHI)], ids=["E1", "E4"])
def test_vds_stick_orbit_is_superstable(eps, phi):
    params = dict(eps=eps, alpha=ALPHA, phi=phi)
    orbit = _sim(VDS, **params)
    assert "stick" in orbit.cyclic_modes
    col = solve_orbit(VDS, params, guess=orbit)
    for fl in (fq.floquet(orbit), fq.floquet(col)):
        assert fl.status is fq.Status.OK, fl.message
        assert fl.multipliers.shape == (1,)
        assert abs(fl.multipliers[0]) < 1e-12
        assert fl.stable is True
        assert fl.trivial.kind is fq.TrivialKind.PHASE and fl.trivial.removed and fl.trivial.state == "t"
        assert fl.trivial.distance < 1e-13
    assert fq.floquet(orbit).method == "variational"
    assert fq.floquet(col).method == "collocation"


def _e6_closed_form(eps, alpha, phi):
    """The oracle's multiplier (product of acceleration ratios at the reversals); v0."""
    return oracle.e6_multiplier(eps, alpha, phi), oracle.periodic_orbit(eps, alpha, phi)["v0"]


def _oracle_period_map(v0, p):
    segs, _ = oracle._trajectory(oracle._start_mode(v0), v0, 0.0, TWO_PI, p)
    m, v, a, _ = segs[-1]
    return float(oracle.velocity(m, v, a, TWO_PI, *p))


def test_vds_e6_closed_form_matches_the_oracle_period_map():
    p = (0.2, ALPHA, PHI)
    mu, v0 = _e6_closed_form(*p)
    h = 1e-5
    fd = (_oracle_period_map(v0 + h, p) - _oracle_period_map(v0 - h, p)) / (2 * h)
    assert fd == pytest.approx(mu, abs=1e-9)
    assert 0 < mu < 1


def test_vds_e6_multiplier_both_methods():
    params = dict(eps=0.2, alpha=ALPHA, phi=PHI)
    mu, _ = _e6_closed_form(0.2, ALPHA, PHI)
    orbit = _sim(VDS, **params)
    assert orbit.orbit_type == "E6"
    col = solve_orbit(VDS, params, guess=orbit)
    for fl in (fq.floquet(orbit), fq.floquet(col), fq.floquet(col, method="variational")):
        assert fl.status is fq.Status.OK, fl.message
        assert fl.multipliers.shape == (1,)
        assert abs(fl.multipliers[0] - mu) < 1e-9
        assert fl.stable is True and fl.max_modulus == pytest.approx(mu, abs=1e-9)
    js = json.loads(json.dumps(fq.floquet(col).as_json()))
    assert js["stable"] is True and len(js["floquet"]) == 1
    assert js["floquet"][0] == [pytest.approx(mu, abs=1e-9), 0.0]


def test_vds_e6_collocation_converges_with_the_mesh():
    """The discrete sensitivity converges to the closed form as NTST grows."""
    params = dict(eps=0.2, alpha=ALPHA, phi=PHI)
    mu, _ = _e6_closed_form(0.2, ALPHA, PHI)
    orbit = _sim(VDS, **params)
    errs = []
    for ntst in (2, 4):
        bvp = discretize(SignatureProblem(VDS, orbit.signature),
                         Collocation(ntst=ntst, ncol=4, adapt=False))
        errs.append(abs(fq.floquet(bvp.solve(params, orbit)).multipliers[0] - mu))
    assert errs[1] < errs[0] / 20 and errs[1] < 1e-8


@pytest.mark.parametrize("ntst", [6, 80])
def test_vds_e6_collocation_on_small_and_large_meshes(ntst):
    """The segment transfers, condensed interval by interval, give the closed form on a
    coarse mesh and on one of 960 unknowns per segment."""
    params = dict(eps=0.2, alpha=ALPHA, phi=PHI)
    mu, _ = _e6_closed_form(0.2, ALPHA, PHI)
    orbit = _sim(VDS, **params)
    bvp = discretize(SignatureProblem(VDS, orbit.signature),
                     Collocation(ntst=ntst, ncol=5, adapt=False))
    assert bvp.meshes[0].nvar == 2 * ntst * 6
    fl = fq.floquet(bvp.solve(params, orbit))
    assert fl.status is fq.Status.OK, fl.message
    assert abs(fl.multipliers[0] - mu) < 1e-10


@pytest.mark.parametrize("eps, splits, want", [(0.6, (0,), 0.0), (0.2, (1,), None)],
                         ids=["E4 split stick", "E6 split slip"])
def test_vds_split_segments_are_plain_continuity(eps, splits, want):
    """A segment cut in two (no event at the cut) has the same multiplier. The
    unknowns are the simulated orbit sampled on the mesh (residual ~1e-7): a
    split BVP is square only with an extra condition."""
    params = dict(eps=eps, alpha=ALPHA, phi=PHI)
    want = _e6_closed_form(eps, ALPHA, PHI)[0] if want is None else want
    orbit = _sim(VDS, **params)
    bvp = discretize(SignatureProblem(VDS, orbit.cyclic_signature, splits),
                     Collocation(ntst=8, adapt=False))
    sol = BVPSolution(bvp, bvp.guess_from_orbit(orbit), bvp.parameter_values(params))
    fl = fq.floquet(sol)
    assert fl.status is fq.Status.OK, fl.message
    assert abs(fl.multipliers[0] - want) < 1e-6


# ------------------------------------------------- the friction oscillator
FO = make_friction_oscillator()
SIGN = {"slip_pos": 1.0, "slip_neg": -1.0}


def _a_lin(k, c):
    return np.array([[0.0, 1.0], [-k, -c]])


def _slip(mode, x, v, t0, t1, k, c, A, mu):
    """Tight solve_ivp of one slip from (x, v) at t0 until v = 0 or t1: (t, x, v)."""
    s = SIGN[mode]

    def rhs(t, z):
        return [z[1], A * math.cos(t) - k * z[0] - c * z[1] - s * mu]

    stop = lambda t, z: z[1]  # noqa: E731
    stop.terminal, stop.direction = True, -s
    sol = solve_ivp(rhs, (t0, t1), [x, v], method="DOP853", rtol=1e-13, atol=1e-15,
                    events=stop)
    if sol.t_events[0].size:
        return float(sol.t_events[0][0]), float(sol.y_events[0][0][0]), 0.0
    return t1, float(sol.y[0, -1]), float(sol.y[1, -1])


def _stick_exit(x, t0, k, A, mu):
    """First t > t0 with A cos t - k x reaching +mu upwards or -mu downwards."""
    cands = []
    for q, sign, mode in (((k * x + mu) / A, -1, "slip_pos"), ((k * x - mu) / A, 1, "slip_neg")):
        if abs(q) < 1:
            n0 = math.floor(t0 / TWO_PI) - 1
            cands += [(TWO_PI * n + sign * math.acos(q), mode) for n in range(n0, n0 + 4)]
    return min((tm for tm in cands if tm[0] > t0), default=(math.inf, None))


def _fo_period(x, v, mode, k, c, A, mu):
    """Phases (mode, t_start, t_end, x at start, x at end) over [0, 2 pi] and the end state."""
    t, phases = 0.0, []
    while True:
        if mode == "stick":
            t1, nxt = _stick_exit(x, t, k, A, mu)
            t1 = min(t1, TWO_PI)
            phases.append(("stick", t, t1, x, x))
        else:
            t1, x1, v = _slip(mode, x, v, t, TWO_PI, k, c, A, mu)
            phases.append((mode, t, t1, x, x1))
            x, F = x1, A * math.cos(t1) - k * x1
            nxt = ("slip_neg" if F + mu < 0 else "stick") if mode == "slip_pos" else \
                  ("slip_pos" if F - mu > 0 else "stick")
        if t1 >= TWO_PI:
            return phases, x, v, mode
        mode, t = nxt, t1


def _fo_reference(k, c, A, mu, start=None, periods=40):
    """One period of the periodic orbit, followed from ``start`` (x, v) at t = 0 (default:
    rest) until it repeats to 1e-14: the repeat, not the start, makes it the orbit."""
    x, v = (0.0, 0.0) if start is None else map(float, start)
    mode = ("slip_pos" if A > mu else "stick") if v == 0 else "slip_pos" if v > 0 else "slip_neg"
    for _ in range(periods):
        phases, xe, ve, mode = _fo_period(x, v, mode, k, c, A, mu)
        if max(abs(xe - x), abs(ve - v)) < 1e-14:
            return phases
        x, v = xe, ve
    raise AssertionError("the reference orbit did not settle")


FO_NON_STOP = dict(k=2.0, c=0.2, A=1.0, mu=0.5)
FO_TWO_STOPS = dict(k=4.0, c=0.1, A=1.0, mu=0.6)


def _fo_non_stop_monodromy(k, c, A, mu, start):
    """expm(A tau_N) S_{N-1} ... S_1 expm(A tau_1) over the phases from t = 0."""
    phases = _fo_reference(k, c, A, mu, start)
    assert all(m != "stick" for m, *_ in phases)
    M = np.eye(2)
    for i, (m, t0, t1, _, x1) in enumerate(phases):
        M = expm(_a_lin(k, c) * (t1 - t0)) @ M
        if i + 1 < len(phases):                  # v = 0 crossing at (x1, t1)
            F = A * math.cos(t1) - k * x1
            a_before, a_after = F - SIGN[m] * mu, F + SIGN[m] * mu
            M = np.diag([1.0, a_after / a_before]) @ M
    return M


def _sorted(mus):
    mus = np.asarray(mus, complex)
    return mus[np.lexsort((-mus.imag, -np.abs(mus)))]


def test_friction_oscillator_non_stop_against_expm_and_saltation():
    orbit = _sim(FO, **FO_NON_STOP)
    assert orbit.orbit_type == "non_stop"
    ref = _fo_non_stop_monodromy(**FO_NON_STOP, start=orbit.state_at(0.0)[:2])
    ref_mu = _sorted(np.linalg.eigvals(ref))
    mono = fq.monodromy(orbit)
    # simulation: the period map Jacobian at t = 0 itself (same section as the reference)
    np.testing.assert_allclose(mono.period_map_jacobian, ref, rtol=0, atol=1e-9)
    bvp = discretize(SignatureProblem(FO, orbit.signature), Collocation(ntst=8, adapt=False))
    col = bvp.solve(FO_NON_STOP, orbit)
    for fl in (fq.floquet(orbit), fq.floquet(col)):
        assert fl.status is fq.Status.OK, fl.message
        np.testing.assert_allclose(fl.multipliers, ref_mu, rtol=0, atol=1e-9)
        assert fl.stable is True


def test_friction_oscillator_stick_orbit_has_rank_one_period_map():
    k, c, A, mu = (FO_TWO_STOPS[n] for n in ("k", "c", "A", "mu"))
    phases = _fo_reference(k, c, A, mu)
    # slips as cyclic runs from a stick exit to the stop (one may cross t = 0)
    j = next(i for i, ph in enumerate(phases) if ph[0] == "stick")
    cyc = phases[j:] + phases[:j]
    runs, cur = [], 0.0
    for m, t0, t1, *_ in cyc + cyc[:1]:
        if m == "stick":
            if cur:
                runs.append(cur)
            cur = 0.0
        else:
            cur += t1 - t0
    assert len(runs) == 2
    mu_ref = np.prod([expm(_a_lin(k, c) * tau)[0, 0] for tau in runs])
    orbit = _sim(FO, **FO_TWO_STOPS)
    assert orbit.orbit_type == "two_stops"
    bvp = discretize(SignatureProblem(FO, orbit.signature), Collocation(ntst=8, adapt=False))
    col = bvp.solve(FO_TWO_STOPS, orbit)
    for fl in (fq.floquet(orbit), fq.floquet(col)):
        assert fl.status is fq.Status.OK, fl.message
        assert fl.multipliers.shape == (2,)
        assert abs(fl.multipliers[1]) < 1e-12                      # the rank drop
        assert abs(fl.multipliers[0] - mu_ref) < 1e-9
    assert abs(mu_ref) > 1e-3                                       # not a trivial 0 = 0


def test_friction_oscillator_rest_orbit():
    """At rest all period: x is neutral (a continuum of rest states), v returns to 0."""
    params = dict(k=2.0, c=0.2, A=0.4, mu=0.5)
    orbit = periodic_orbit(FO, params, allow_family=True)     # rest states: a family in x
    assert orbit.orbit_type == "rest" and orbit.info["isolated"] is False
    fl = fq.floquet(orbit)
    assert fl.status is fq.Status.OK, fl.message
    np.testing.assert_allclose(fl.multipliers, [1.0, 0.0], rtol=0, atol=1e-12)
    assert fl.stable is False
    assert fl.as_json()["stable"] is False


# ---------------------------------------------------- a smooth forced system
def _forced_linear() -> HybridSystem:
    s = HybridSystem("forced_linear")
    x, v = s.state("x"), s.state("v")
    t = s.state("t", Periodic(TWO_PI))
    k = s.parameter("k", Interval(0, math.inf, open_lo=True))
    c = s.parameter("c")
    s.mode("free", [v, -k * x - c * v + ca.cos(t), 1])
    s.event("h_2pi", TWO_PI - t)
    s.reset("g_2pi", [x, v, t - TWO_PI])
    s.set_wrap("h_2pi", "g_2pi")
    s.initial("free")
    s.triplet("wrap", "free", "h_2pi", "g_2pi")
    return s


LINEAR = _forced_linear()


def _linear_multipliers(k, c):
    lam = np.linalg.eigvals(_a_lin(k, c))
    return _sorted(np.exp(lam * TWO_PI))


@pytest.mark.parametrize("c", [0.1, -0.1], ids=["damped", "anti-damped"])
def test_smooth_forced_oscillator(c):
    params = dict(k=2.0, c=c)
    orbit = _sim(LINEAR, **params)
    bvp = discretize(SignatureProblem(LINEAR, ["wrap"]), Collocation(ntst=10, adapt=False))
    col = bvp.solve(params, orbit)
    want = _linear_multipliers(2.0, c)
    for fl in (fq.floquet(orbit), fq.floquet(col)):
        assert fl.status is fq.Status.OK, fl.message
        np.testing.assert_allclose(fl.multipliers, want, rtol=0, atol=1e-9)
        assert fl.stable is (c > 0)


def test_ns_crossing_of_the_smooth_oscillator():
    """Damping through zero: the complex pair crosses |mu| = 1."""
    a, b = (fq.floquet(_sim(LINEAR, k=2.0, c=c)) for c in (0.1, -0.1))
    assert fq.stability_change(a, b) is True
    assert fq.crossings(a, b) == [fq.Bifurcation.NS]


# ------------------------------------------------------ branch monitoring
def _fl(*mus):
    return fq.Floquet(np.array(mus, complex), None, fq.Status.OK)


@pytest.mark.parametrize("before, after, kinds, change", [
    ((0.9, 0.2), (1.1, 0.2), [fq.Bifurcation.FOLD], True),
    ((-0.9, 0.2), (-1.1, 0.2), [fq.Bifurcation.PD], True),
    ((0.9 * np.exp(1j), 0.9 * np.exp(-1j)), (1.1 * np.exp(1.1j), 1.1 * np.exp(-1.1j)),
     [fq.Bifurcation.NS], True),
    ((1.5, 0.9), (1.5, 1.1), [fq.Bifurcation.FOLD], False),     # already unstable
    ((0.5, -0.3), (0.7, -0.6), [], False),
    ((1.5, 0.2), (1.2, 0.3), [], False),
])
def test_crossings_of_the_unit_circle(before, after, kinds, change):
    a, b = _fl(*before), _fl(*after)
    assert fq.crossings(a, b) == kinds
    assert fq.stability_change(a, b) is change


def test_bifurcation_functions_are_determinants():
    P = np.array([[0.3, 2.0, 0.1], [-0.4, 0.5, 0.0], [0.2, 0.1, -1.7]])
    mus = np.linalg.eigvals(P)
    f = fq.bifurcation_functions(_fl(*mus))
    assert f["FP"] == pytest.approx(np.linalg.det(P - np.eye(3)), rel=1e-12)
    assert f["PD"] == pytest.approx(np.linalg.det(P + np.eye(3)), rel=1e-12)
    assert f["stability"] == pytest.approx(max(abs(mus)) - 1, rel=1e-12)


# -------------------------------------------------------- an autonomous cycle
def _circle_system():
    s = HybridSystem("circle")
    x, y = s.state("x"), s.state("y")
    a = s.parameter("a", Interval(0, math.inf, open_lo=True))
    r2 = x * x + y * y
    s.mode("m", [x * (a - r2) - y, y * (a - r2) + x])
    s.event("section", y)
    s.event("graze", x - ca.sqrt(a))       # touched tangentially at (sqrt a, 0)
    s.reset("id")
    return s


CIRCLE = _circle_system()


def _circle_orbit(a, event):
    r = math.sqrt(a)
    dense = lambda t: np.array([r * math.cos(t), r * math.sin(t)])  # noqa: E731
    seg = Segment("m", 0.0, TWO_PI, event, "id", dense)
    return Orbit(CIRCLE, {"a": a}, [seg], TWO_PI, "closed form")


def test_autonomous_trivial_multiplier_is_flagged():
    a = 0.25
    fl = fq.floquet(_circle_orbit(a, "section"))
    assert fl.status is fq.Status.OK, fl.message
    np.testing.assert_allclose(fl.multipliers, [math.exp(-2 * a * TWO_PI)], rtol=0, atol=1e-11)
    assert fl.trivial.kind is fq.TrivialKind.FLOW and not fl.trivial.removed
    assert fl.trivial.distance < 1e-10 and fl.trivial.alignment > 1 - 1e-9
    assert fl.stable is True
    assert fl.as_json()["trivial_multiplier"]["kind"] == "flow"


# ---------------------------------------------------------------- failures
def test_grazing_event_fails_and_is_not_stable():
    fl = fq.floquet(_circle_orbit(0.25, "graze"))
    assert fl.status is fq.Status.FAILED
    assert "grazing" in fl.message and "segment 1" in fl.message
    assert fl.stable is None and fl.max_modulus is None
    js = fl.as_json()
    assert js["stable"] is None and js["floquet"] == [] and js["floquet_status"] == "failed"
    assert all(math.isnan(v) for v in fq.bifurcation_functions(fl).values())
    ok = fq.floquet(_circle_orbit(0.25, "section"))
    assert fq.stability_change(fl, ok) is None and fq.crossings(fl, ok) is None
    with pytest.raises(fq.MonodromyError, match="grazing"):
        fq.monodromy(_circle_orbit(0.25, "graze"))


def test_collocation_multipliers_of_a_simulated_orbit_fail_loudly():
    fl = fq.floquet(_circle_orbit(0.25, "section"), method="collocation")
    assert fl.status is fq.Status.FAILED and "BVPSolution" in fl.message
    assert fl.stable is None


def _sliding_system(slide_x):
    """v > 0: (1, -1), v < 0: (0, 1); on v = 0 the Filippov field is (1/2, 0)."""
    s = HybridSystem("slider")
    x, v = s.state("x"), s.state("v")
    s.mode("up", [1, -1])
    s.mode("down", [0, 1])
    s.mode("slide", [slide_x, 0])
    s.event("h", v)
    s.event("h_x", x - 1)
    s.reset("id")
    s.reset("back", [x - 1, v])
    s.transition("up", "h", -1, "id", "slide")
    s.transition("down", "h", +1, "id", "slide")
    s.transition("slide", "h_x", +1, "back", "slide")
    return s


@pytest.mark.parametrize("slide_x, ok", [(0.5, True), (5.0, False)],
                         ids=["Filippov field", "inconsistent field"])
def test_an_orbit_sliding_throughout(slide_x, ok):
    """Sliding along v = 0 from x = 0 to the reset at x = 1, never entering: a
    perturbation dv returns to v = 0 along its side's field f in time dv / -f_v,
    landing (f_x - slide_x) dv / -f_v ahead of the slide: 1/2 dv from both sides
    for the Filippov field (M = [[1, 1/2], [0, 0]]: multiplier 0 besides the
    flow's 1); -4 dv and 5 dv for slide_x = 5, so no derivative."""
    system = _sliding_system(slide_x)
    dense = lambda t: np.array([slide_x * t, 0.0])  # noqa: E731
    T = 1 / slide_x
    orbit = Orbit(system, {}, [Segment("slide", 0.0, T, "h_x", "back", dense)], T, "closed form")
    fl = fq.floquet(orbit)
    if ok:
        assert fl.status is fq.Status.OK, fl.message
        np.testing.assert_allclose(fl.multipliers, [0.0], atol=1e-15)
        assert fl.trivial.kind is fq.TrivialKind.FLOW and fl.trivial.distance < 1e-15
        np.testing.assert_allclose(fq.monodromy(orbit).matrix, [[1, 0.5], [0, 0]], atol=1e-15)
    else:
        assert fl.status is fq.Status.FAILED and "no derivative" in fl.message
        assert fl.stable is None


def test_fallback_evaluator_flattens_as_python_function(monkeypatch):
    """A function python_function cannot translate is called through CasADi: its matrix
    outputs must come out column by column too (the reset Jacobian is reshaped so)."""
    import casadi as ca
    y, p = ca.SX.sym("y", 2), ca.SX.sym("p", 1)
    g = ca.vertcat(y[0] * p, y[1] + 3 * y[0])
    fn = ca.Function("g", [y, p], [g, ca.jacobian(g, y)])
    args = (np.array([1.0, 2.0]), np.array([5.0]))
    monkeypatch.setattr(fq, "python_function", lambda f: f)
    g_val, G = fq._fast(fn)(*args)
    assert np.array_equal(g_val, [5.0, 5.0])
    assert np.array_equal(G.reshape(2, 2, order="F"), [[5.0, 0.0], [3.0, 1.0]])


def _general(sol):
    return fq.multipliers(fq.monodromy(sol))


@pytest.mark.parametrize("case", ["E1", "E4", "E6", "E4 split", "FO two stops"])
def test_planned_floquet_is_the_general_path_bitwise(case):
    """floquet of a BVPSolution by its plan's matrix alone = multipliers(monodromy(.))."""
    system, params, splits = {
        "E1": (VDS, dict(eps=0.8, alpha=ALPHA, phi=math.pi), ()),
        "E4": (VDS, dict(eps=0.6, alpha=ALPHA, phi=PHI), ()),
        "E6": (VDS, dict(eps=0.2, alpha=ALPHA, phi=PHI), ()),
        "E4 split": (VDS, dict(eps=0.6, alpha=ALPHA, phi=PHI), (0,)),
        "FO two stops": (FO, FO_TWO_STOPS, ())}[case]
    orbit = _sim(system, **params)
    bvp = discretize(SignatureProblem(system, orbit.cyclic_signature, splits),
                     Collocation(ntst=8, adapt=False))
    sol = BVPSolution(bvp, bvp.guess_from_orbit(orbit), bvp.parameter_values(params))
    fast, ref = fq._planned_floquet(sol, None, fq.STABILITY_TOL), _general(sol)
    assert fast is not None and ref.ok
    assert fast.multipliers.tobytes() == ref.multipliers.tobytes()
    assert (fast.trivial, fast.max_modulus, fast.stable) == (ref.trivial, ref.max_modulus,
                                                            ref.stable)
    assert fq.bifurcation_functions(fast) == fq.bifurcation_functions(ref)


def test_planned_floquet_leaves_grazing_to_the_general_path(monkeypatch):
    """Where a planned row grazes the general path decides, and words the failure."""
    params = dict(eps=0.2, alpha=ALPHA, phi=PHI)
    col = solve_orbit(VDS, params, guess=_sim(VDS, **params))
    monkeypatch.setattr(fq, "TRANSVERSALITY_TOL", 1e300)
    assert fq._planned_floquet(col, None, fq.STABILITY_TOL) is None
    fl = fq.floquet(col)
    assert fl.status is fq.Status.FAILED and "grazing" in fl.message
