"""The friction oscillator against an independent closed-form reference.

    x'' + c x' + k x = A cos t - mu sign(x'),   stick (v = 0) while |A cos t - k x| <= mu

Every phase has a closed form: a slip is the damped harmonic solution plus the
particular solution of the constant friction and the cosine forcing; a stick
ends where A cos t - k x_s reaches +-mu, i.e. at an arccos. The reference
below (numpy/scipy only, nothing from vdbvp) follows a trajectory from rest
period by period until it repeats, then every segment, switching time, state
and the two quadratures of the simulator's periodic orbit are compared to it.
"""
import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.optimize import brentq

from vdbvp.errors import ParameterError
from vdbvp.core.simulate import periodic_orbit
from vdbvp.systems import SYSTEMS

TWO_PI = 2 * np.pi
DT, DELTA = 0.01, 1e-4      # root-bracketing grid; a slip leaving v = 0 is searched from t0 + DELTA
TOL = 1e-9


# ------------------------------------------------------------- the reference
class Slip:
    """x(t), v(t) of x'' + c x' + k x = A cos t - s*mu from (x0, v0) at t0, s = +-1."""

    def __init__(self, s, x0, v0, t0, k, c, A, mu):
        assert 0 <= c < 2 * math.sqrt(k) and not (k == 1 and c == 0), "underdamped, non-resonant"
        D = (k - 1) ** 2 + c ** 2
        self.X, self.Y, self.xs = A * (k - 1) / D, A * c / D, -s * mu / k
        self.a, self.w, self.t0 = c / 2, math.sqrt(k - c * c / 4), t0
        self.C1 = x0 - self._xp(t0)
        self.C2 = (v0 - self._vp(t0) + self.a * self.C1) / self.w

    def _xp(self, t):
        return self.xs + self.X * np.cos(t) + self.Y * np.sin(t)

    def _vp(self, t):
        return -self.X * np.sin(t) + self.Y * np.cos(t)

    def __call__(self, t):
        tau = np.asarray(t, float) - self.t0
        e, cw, sw = np.exp(-self.a * tau), np.cos(self.w * tau), np.sin(self.w * tau)
        a, w, C1, C2 = self.a, self.w, self.C1, self.C2
        return (self._xp(t) + e * (C1 * cw + C2 * sw),
                self._vp(t) + e * ((-a * C1 + w * C2) * cw + (-a * C2 - w * C1) * sw))


class Stick:
    def __init__(self, xs):
        self.xs = xs

    def __call__(self, t):
        z = np.zeros_like(np.asarray(t, float))
        return self.xs + z, z


def stick_exit(xs, te, k, A, mu):
    """First t > te where A cos t - k xs reaches +mu upwards or -mu downwards."""
    cands = []
    n0 = int(np.floor(te / TWO_PI)) - 1
    for q, sign, mode in (((k * xs + mu) / A, -1, "slip_pos"), ((k * xs - mu) / A, 1, "slip_neg")):
        if abs(q) < 1:              # cos t = q; upward crossing where sin t < 0
            cands += [(TWO_PI * n + sign * math.acos(q), mode) for n in range(n0, n0 + 4)]
    return min(((t, m) for t, m in cands if t > te), default=(np.inf, None))


def slip_end(sl, s, t0):
    """First zero of v after t0, where s*v > 0 just after t0."""
    a = t0 + DELTA
    while True:
        ts = a + DT * np.arange(1025)
        hit = np.nonzero(s * sl(ts)[1] <= 0)[0]
        if hit.size:
            j = hit[0]
            assert j > 0, "slip ends within DELTA of its start"
            return brentq(lambda t: sl(t)[1], ts[j - 1], ts[j], xtol=1e-15, rtol=1e-15)
        a = ts[-1]


SIGN = {"slip_pos": 1.0, "slip_neg": -1.0}


def ref_period(x, v, mode, k, c, A, mu):
    """Segments (mode, t_start, t_end, solution) of one period from phase 0; end state."""
    t, segs = 0.0, []
    while True:
        if mode == "stick":
            sol, (t1, nxt) = Stick(x), stick_exit(x, t, k, A, mu)
        else:
            sol = Slip(SIGN[mode], x, v, t, k, c, A, mu)
            t1 = slip_end(sol, SIGN[mode], t)
        if t1 >= TWO_PI:
            segs.append((mode, t, TWO_PI, sol))
            xe, ve = sol(TWO_PI)
            return segs, float(xe), float(ve), mode
        segs.append((mode, t, t1, sol))
        if mode != "stick":         # v = 0: reverse if the force beats friction, else stick
            x, v = float(sol(t1)[0]), 0.0
            F = -k * x + A * math.cos(t1)
            nxt = ("slip_neg" if F + mu < 0 else "stick") if mode == "slip_pos" else \
                  ("slip_pos" if F - mu > 0 else "stick")
        mode, t = nxt, t1


def ref_orbit(k, c, A, mu, max_periods=400):
    """Periodic orbit reached from rest at x = 0, t = 0."""
    x = v = 0.0
    mode = "slip_pos" if A - mu > 0 else "stick"   # at rest, F = A cos 0 = A >= 0
    for _ in range(max_periods):
        segs, xe, ve, me = ref_period(x, v, mode, k, c, A, mu)
        if max(abs(xe - x), abs(ve - v)) <= 1e-14 and me == mode:
            return segs
        x, v, mode = xe, ve, me
    raise AssertionError("the reference did not settle on a period-one orbit")


def expected_triplets(segs):
    out = []
    for i, (mode, *_rest) in enumerate(segs):
        if i == len(segs) - 1:
            out.append({"stick": "stick_wrap", "slip_pos": "pos_wrap",
                        "slip_neg": "neg_wrap"}[mode])
        elif mode == "stick":
            out.append("stick_pos" if segs[i + 1][0] == "slip_pos" else "stick_neg")
        else:
            out.append("pos_stop" if mode == "slip_pos" else "neg_stop")
    return out


# ------------------------------------------------------------- the test points
POINTS = {  # name: (params, expected orbit type)
    "two_stops, t=0 slipping": (dict(k=4.0, c=0.1, A=1.0, mu=0.6), "two_stops"),
    "two_stops, t=0 sticking": (dict(k=9.0, c=0.1, A=1.0, mu=0.6), "two_stops"),
    "stops and reversals": (dict(k=6.0, c=0.1, A=1.0, mu=0.15), "two_stops_reversing"),
    "four_stops": (dict(k=49.0, c=0.1, A=1.0, mu=0.5), "four_stops"),
    "stick-free": (dict(k=2.0, c=0.2, A=1.0, mu=0.5), "non_stop"),
    "rest": (dict(k=2.0, c=0.2, A=0.4, mu=0.5), "rest"),
}


@pytest.fixture(scope="module")
def system():
    return SYSTEMS["friction_oscillator"]()


@pytest.fixture(scope="module", params=list(POINTS), ids=list(POINTS))
def case(request, system):
    params, kind = POINTS[request.param]
    # at rest every x with |k x| small enough is a rest state: a family, allowed here
    orbit = periodic_orbit(system, params, allow_family=kind == "rest")
    assert orbit.info["isolated"] is (kind != "rest")
    return params, kind, orbit, ref_orbit(**params)


def test_modes_triplets_and_orbit_type(case):
    params, kind, orbit, ref = case
    assert [s.mode for s in orbit.segments] == [m for m, *_ in ref]
    assert orbit.signature == expected_triplets(ref)
    assert orbit.orbit_type == kind


def test_switching_times(case):
    _, _, orbit, ref = case
    got = [(s.t_start, s.t_end) for s in orbit.segments]
    want = [(a, b) for _, a, b, _ in ref]
    np.testing.assert_allclose(got, want, rtol=0, atol=TOL)
    np.testing.assert_allclose(orbit.switch_times, [b for _, _, b, _ in ref[:-1]], rtol=0, atol=TOL)


def test_states_along_the_orbit(case):
    _, _, orbit, ref = case
    for seg, (_, a, b, sol) in zip(orbit.segments, ref):
        for t in np.linspace(a, b, 6):   # ends included: states at the switches
            got = seg.dense(t)[:3]
            x, v = sol(t)
            np.testing.assert_allclose(got, [x, v, t], rtol=0, atol=TOL,
                                       err_msg=f"{seg.mode} t={t}")


def test_quadratures(case):
    params, _, orbit, ref = case
    # friction work: mu |dx| per slip; forcing work: quadrature of the closed form
    slips = [(a, b, sol) for m, a, b, sol in ref if m != "stick"]
    w_fric = sum(params["mu"] * abs(float(sol(b)[0] - sol(a)[0])) for a, b, sol in slips)
    w_force = sum(quad(lambda t, sol=sol: params["A"] * math.cos(t) * float(sol(t)[1]), a, b,
                       epsabs=1e-14, epsrel=1e-13)[0] for a, b, sol in slips)
    assert orbit.mean("W_friction") * TWO_PI == pytest.approx(w_fric, abs=TOL)
    assert orbit.mean("W_forcing") * TWO_PI == pytest.approx(w_force, abs=TOL)


def test_inside_conditions_hold_on_the_reference(case, system):
    """The model's `inside` (Filippov admissibility) expressions are >= 0 on the true motion."""
    params, _, _, ref = case
    p = system.parameter_vector(params)
    for mode, a, b, sol in ref:
        fn = ca.Function("inside", [system.y, system.p],
                         [ca.vertcat(*system.inside[mode].values())])
        for t in np.linspace(a, b, 9)[1:-1]:
            x, v = sol(t)
            assert np.all(np.asarray(fn([x, v, t], p)).ravel() >= -1e-12), (mode, t)


def test_stick_free_orbit_is_symmetric():
    """(x, v)(t + pi) = -(x, v)(t) on the non-stop orbit; switches are pi apart."""
    segs = ref_orbit(**POINTS["stick-free"][0])
    (_, _, t1, _), (_, _, t2, sol) = segs[0], segs[1]
    assert t2 - t1 == pytest.approx(math.pi, abs=1e-12)
    x1 = float(segs[0][3](t1)[0])
    assert float(sol(t2)[0]) == pytest.approx(-x1, abs=1e-12)


def test_reference_slip_solves_the_ode():
    """Guard on the reference itself: the closed form against solve_ivp."""
    k, c, A, mu, s = 6.0, 0.1, 1.0, 0.15, -1.0
    sol = Slip(s, 0.3, -0.2, 1.0, k, c, A, mu)
    num = solve_ivp(lambda t, y: [y[1], -k * y[0] - c * y[1] + A * math.cos(t) - s * mu],
                    (1.0, 4.0), [0.3, -0.2], method="DOP853", rtol=1e-13, atol=1e-14,
                    dense_output=True)
    ts = np.linspace(1.0, 4.0, 7)
    np.testing.assert_allclose(np.array(sol(ts)), num.sol(ts), rtol=0, atol=1e-10)


@pytest.mark.parametrize("name, value", [("k", 0.0), ("k", -1.0), ("c", -0.1), ("A", -1.0),
                                         ("mu", 0.0), ("mu", -0.5), ("mu", math.nan),
                                         ("c", math.inf), ("A", "big")])
def test_parameters_outside_domain(system, name, value):
    params = dict(k=2.0, c=0.1, A=1.0, mu=0.5)
    params[name] = value
    with pytest.raises(ParameterError, match=name):
        system.parameter_vector(params)
    with pytest.raises(ParameterError):
        periodic_orbit(system, params)


def test_missing_and_unknown_parameters(system):
    with pytest.raises(ParameterError, match="mu"):
        periodic_orbit(system, dict(k=2.0, c=0.1, A=1.0))
    with pytest.raises(ParameterError, match="eps"):
        periodic_orbit(system, dict(k=2.0, c=0.1, A=1.0, mu=0.5, eps=0.3))
