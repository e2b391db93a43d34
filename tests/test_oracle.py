"""Self-checks of the closed-form oracle (vdbvp/audit/vds_oracle.py).

The oracle is checked against its own defining properties (ODE, event
conditions, periodicity), against independent numerics (finite differences,
quad, tight solve_ivp integrations at random points of every orbit type and
from rest, extended-precision Newton), against the phi -> phi + pi symmetry of
the system, and exactly on bifurcation curves (type changes bisected down to
adjacent floats), where event-driven solutions are weakest.
"""

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp
from scipy.optimize import brentq

from conftest import draw_by_type
from vdbvp.audit import vds_oracle as oracle

TWO_PI = 2 * np.pi
ALPHA = 0.456
PAPER_POINTS = [  # (eps, phi, expected type)
    (0.8, np.pi, "E1"),
    (0.8, 0.0, "E2"),
    (0.8, 2 * np.pi / 3, "E3"),
    (0.6, 2 * np.pi / 3, "E4"),
    (0.6, 5 * np.pi / 3, "E5"),
    (0.2, 2 * np.pi / 3, "E6"),
]
_rng = np.random.default_rng(20180101)
RANDOM_POINTS = [(float(_rng.uniform(0.05, 0.98)), float(_rng.uniform(0, 1)),
                  float(_rng.uniform(0, TWO_PI))) for _ in range(12)]
ORACLE_EPS_RANGE = {"E1": (0.6, 0.98), "E2": (0.6, 0.98), "E3": (0.6, 0.98),
                    "E4": (0.3, 0.9), "E5": (0.3, 0.9), "E6": (0.02, 0.45)}
BY_TYPE = draw_by_type(20260101, 3, ORACLE_EPS_RANGE, 5000)
TYPED_POINTS = [pytest.param(p[:3], id=f"{t}-{k}") for t, ps in sorted(BY_TYPE.items())
                for k, p in enumerate(ps)]
ALL_POINTS = ([(e, ALPHA, ph) for e, ph, _ in PAPER_POINTS] + RANDOM_POINTS
              + [p[:3] for t in sorted(BY_TYPE) for p in BY_TYPE[t]])
_cache = {}
# quad reports round-off when asked for ~1e-14; the assertions carry the real tolerance
pytestmark = pytest.mark.filterwarnings("ignore::scipy.integrate.IntegrationWarning")


def orbit(eps, alpha, phi):
    key = (eps, alpha, phi)
    if key not in _cache:
        _cache[key] = oracle.periodic_orbit(eps, alpha, phi)
    return _cache[key]


def start_velocities(orb):
    # every interior boundary is a physical event, which happens at v = 0
    return [orb["v0"]] + [0.0] * (len(orb["segments"]) - 1)


def dvdt(mode, t, eps, alpha, phi):
    fn = 1 + alpha * np.sin(t + phi)
    return {"stick": 0 * t, "forward": np.sin(t) - eps * fn, "backward": np.sin(t) + eps * fn}[mode]


# --------------------------------------------------------------------------
# closed forms of a single phase
# --------------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["forward", "backward"])
def test_velocity_solves_ode(mode):
    rng = np.random.default_rng(1)
    for _ in range(20):
        eps, alpha, phi = rng.uniform(0.05, 1), rng.uniform(0, 1), rng.uniform(0, TWO_PI)
        v0, t0 = rng.uniform(-2, 2), rng.uniform(-10, 10)
        assert oracle.velocity(mode, v0, t0, t0, eps, alpha, phi) == pytest.approx(v0, abs=1e-15)
        t = t0 + np.linspace(0.01, 8, 50)
        h = 1e-5
        fd = (oracle.velocity(mode, v0, t0, t + h, eps, alpha, phi)
              - oracle.velocity(mode, v0, t0, t - h, eps, alpha, phi)) / (2 * h)
        np.testing.assert_allclose(fd, dvdt(mode, t, eps, alpha, phi), atol=1e-9)


@pytest.mark.parametrize("mode", ["forward", "backward", "stick"])
def test_displacement_is_integral_of_velocity(mode):
    rng = np.random.default_rng(2)
    for _ in range(20):
        eps, alpha, phi = rng.uniform(0.05, 1), rng.uniform(0, 1), rng.uniform(0, TWO_PI)
        v0, t0, t1 = rng.uniform(-2, 2), rng.uniform(-10, 10), rng.uniform(-10, 10)
        ref, _ = quad(lambda s: float(oracle.velocity(mode, v0, t0, s, eps, alpha, phi)),
                      t0, t1, epsabs=1e-14, epsrel=1e-13, limit=200)
        assert float(oracle.displacement(mode, v0, t0, t1, eps, alpha, phi)) == pytest.approx(ref, abs=1e-12)
    ts = np.linspace(t0, t0 + 3, 7)   # vectorised, zero at t0
    x = oracle.displacement(mode, v0, t0, ts, eps, alpha, phi)
    assert x.shape == ts.shape and x[0] == 0.0


def test_switching_functions():
    t = np.linspace(0, 7, 11)
    assert np.allclose(oracle.h_f(t, 0.3, 0.5, 1.0), np.sin(t) - 0.3 * (1 + 0.5 * np.sin(t + 1.0)))
    assert np.allclose(oracle.h_b(t, 0.3, 0.5, 1.0), np.sin(t) + 0.3 * (1 + 0.5 * np.sin(t + 1.0)))
    assert np.all(oracle.velocity("stick", 1.0, 0.0, t, 0.3, 0.5, 1.0) == 0)
    with pytest.raises(ValueError):
        oracle.velocity("slip", 0.0, 0.0, t, 0.3, 0.5, 1.0)


# --------------------------------------------------------------------------
# periodic orbits: the listed paper points
# --------------------------------------------------------------------------
@pytest.mark.parametrize("eps,phi,expected", PAPER_POINTS)
def test_paper_orbit_types(eps, phi, expected):
    orb = orbit(eps, ALPHA, phi)
    assert orb["orbit_type"] == expected
    assert oracle.ORBIT_TYPES[orb["cyclic_modes"]] == expected


# --------------------------------------------------------------------------
# periodic orbits: defining properties
# --------------------------------------------------------------------------
@pytest.mark.parametrize("point", ALL_POINTS)
def test_orbit_is_a_periodic_solution(point):
    eps, alpha, phi = point
    orb = orbit(*point)
    segs = orb["segments"]
    # tiling of [0, 2*pi], switch times = interior boundaries
    assert segs[0][1] == 0.0 and segs[-1][2] == TWO_PI
    assert all(a < b for _, a, b in segs)
    assert all(s[2] == n[1] for s, n in zip(segs, segs[1:]))
    assert orb["switch_times"] == [s[1] for s in segs[1:]]
    assert all(0 < t < TWO_PI for t in orb["switch_times"])
    assert all(s[0] != n[0] for s, n in zip(segs, segs[1:]))
    if segs[0][0] == "stick":
        assert orb["v0"] == 0.0

    for i, ((mode, a, b), v_start) in enumerate(zip(segs, start_velocities(orb))):
        v_end = float(oracle.velocity(mode, v_start, a, b, *point))
        if i + 1 < len(segs):
            nxt = segs[i + 1][0]
            assert abs(v_end) < 1e-13                       # continuity at the switch (v = 0)
            if mode == "stick":                             # exit where h reaches 0
                h = oracle.h_f if nxt == "forward" else oracle.h_b
                assert abs(float(h(b, *point))) < 1e-13
            else:                                           # mode chosen by the sign of h at v = 0
                hf, hb = float(oracle.h_f(b, *point)), float(oracle.h_b(b, *point))
                assert nxt == ("forward" if hf > 0 else "backward" if hb < 0 else "stick")
        else:
            assert v_end == pytest.approx(orb["v0"], abs=1e-13)  # periodicity
        inner = np.linspace(a, b, 2001)[1:-1]
        if mode == "stick":
            slack = eps * (1 + alpha * np.sin(inner + phi)) - np.abs(np.sin(inner))
            assert np.all(slack >= -1e-13)
        else:
            v = oracle.velocity(mode, v_start, a, inner, *point)
            assert np.all(v > 0) if mode == "forward" else np.all(v < 0)


@pytest.mark.parametrize("point", ALL_POINTS)
def test_mean_velocity_vs_quad(point):
    orb = orbit(*point)
    total = 0.0
    for (mode, a, b), v_start in zip(orb["segments"], start_velocities(orb)):
        val, _ = quad(lambda s: float(oracle.velocity(mode, v_start, a, s, *point)), a, b,
                      epsabs=1e-15, epsrel=1e-14, limit=200)
        total += val
    assert orb["mean_velocity"] == pytest.approx(total / TWO_PI, abs=1e-13)


@pytest.mark.parametrize("point", ALL_POINTS)
def test_cyclic_modes_and_type(point):
    orb = orbit(*point)
    cyc = orb["cyclic_modes"]
    modes = [m for m, _, _ in orb["segments"]]
    if modes[0] == modes[-1] and len(modes) > 1:
        modes = modes[:-1]
    n = len(modes)
    assert len(cyc) == n
    assert any(tuple(modes[i:] + modes[:i]) == cyc for i in range(n))
    assert cyc[0] == ("stick" if "stick" in modes else "forward")
    assert orb["orbit_type"] == oracle.ORBIT_TYPES.get(cyc, "other:" + "-".join(cyc))


@pytest.mark.parametrize("point", ALL_POINTS)
def test_stick_exits_match_arcsin(point):
    """h_f = R sin(t - th) - eps and h_b = R' sin(t + th') + eps in closed form."""
    eps, alpha, phi = point
    orb = orbit(*point)
    with np.errstate(invalid="ignore"):     # nan: that exit does not exist (R < eps)
        a, b = 1 - eps * alpha * np.cos(phi), eps * alpha * np.sin(phi)
        tau_f = np.arctan2(b, a) + np.arcsin(eps / np.hypot(a, b))
        a, b = 1 + eps * alpha * np.cos(phi), eps * alpha * np.sin(phi)
        tau_b = np.pi - np.arctan2(b, a) + np.arcsin(eps / np.hypot(a, b))
    segs = orb["segments"]
    for (mode, _, t), (nxt, _, _) in zip(segs, segs[1:]):
        if mode == "stick":
            tau = tau_f if nxt == "forward" else tau_b
            d = np.remainder(t - tau + np.pi, TWO_PI) - np.pi
            assert abs(d) < 1e-14


def test_first_zero_against_closed_form_roots():
    """The root search skips grid points by a bound on g''; it must still find the
    first zero after a long positive stretch, a pair of roots closer than the grid
    spacing (1 + cos t = delta: t = acos(delta - 1), 2.8e-3 apart), and take a touch
    within ZERO_TOL for no zero."""
    def quad_(r1, r2):
        return lambda t: 0.5 * (t - r1) * (t - r2), lambda t: t - 0.5 * (r1 + r2)
    g, dg = quad_(40.0, 40.5)
    assert oracle._first_zero(g, dg, 1.0, 0.0, 60.0) == pytest.approx(40.0, abs=1e-12)
    assert oracle._first_zero(g, dg, 1.0, 0.0, 60.0, cap=39.0) is None
    delta = 1e-6
    t1 = oracle._first_zero(lambda t: 1 + np.cos(t) - delta, lambda t: -np.sin(t), 1.0, 0.0, 10.0)
    assert t1 == pytest.approx(np.arccos(delta - 1), abs=1e-10)
    touch = oracle.ZERO_TOL / 2
    assert oracle._first_zero(lambda t: 1 + np.cos(t) - touch, lambda t: -np.sin(t),
                              1.0, 0.0, 5.0) is None


# --------------------------------------------------------------------------
# accuracy: redo the event chain in extended precision (x87 long double)
# --------------------------------------------------------------------------
LD = np.longdouble


def _newton(g, dg, t):
    for _ in range(20):
        t = t - g(t) / dg(t)
    return t


@pytest.mark.skipif(np.finfo(LD).eps > 1e-18, reason="long double is not extended precision")
@pytest.mark.parametrize("eps,phi,expected", PAPER_POINTS)
def test_extended_precision(eps, phi, expected):
    orb = orbit(eps, ALPHA, phi)
    segs = orb["segments"]
    p = (LD(eps), LD(ALPHA), LD(phi))
    two_pi = 2 * np.arccos(LD(-1))

    def dh(sign):   # derivative of h_f (sign=-1) / h_b (sign=+1)
        return lambda t: np.cos(t) + sign * p[0] * p[1] * np.cos(t + p[2])

    def period(v0):
        """Follow the oracle's mode sequence from (v0, 0); events by Newton from its times."""
        v, a, times, x = v0, LD(0), [], LD(0)
        for (mode, _, b), (nxt, _, _) in zip(segs, segs[1:] + [(None, 0, 0)]):
            if nxt is None:
                b = two_pi
            elif mode == "stick":
                h, s = (oracle.h_f, -1) if nxt == "forward" else (oracle.h_b, 1)
                b = _newton(lambda t: h(t, *p), dh(s), LD(b))
            else:
                b = _newton(lambda t: oracle.velocity(mode, v, a, t, *p),
                            lambda t: dvdt(mode, t, *p), LD(b))
            times.append(b)
            x += oracle.displacement(mode, v, a, b, *p)
            v, a = (oracle.velocity(mode, v, a, b, *p) if nxt is None else LD(0)), b
        return v, times[:-1], x / two_pi

    v0 = LD(orb["v0"])
    for _ in range(60):           # period map is a contraction (P' = 0 with a stick phase)
        v0 = period(v0)[0]
    _, times, mean = period(v0)
    assert float(abs(v0 - LD(orb["v0"]))) < 1e-13
    err = np.abs(np.array(times, dtype=LD) - np.array(orb["switch_times"], dtype=LD))
    assert np.max(err) < 1e-13
    assert float(abs(mean - LD(orb["mean_velocity"]))) < 1e-13


# --------------------------------------------------------------------------
# independent brute-force integration (solve_ivp with events)
# --------------------------------------------------------------------------
def _integrate(eps, alpha, phi, mode, v, t, t_end):
    """Integrate eqs. 11-13 from (mode, v, t) to t_end by DOP853 with event location.

    Returns (events [(time, new mode)], mode and v at t_end, displacement)."""
    fn = lambda t: 1 + alpha * np.sin(t + phi)                      # noqa: E731
    ev_f = lambda t, y: np.sin(t) - eps * fn(t)                     # noqa: E731
    ev_b = lambda t, y: np.sin(t) + eps * fn(t)                     # noqa: E731
    ev_v = lambda t, y: y[0]                                        # noqa: E731
    for e in (ev_f, ev_b, ev_v):
        e.terminal = True
    y, events = np.array([v, 0.0]), []
    while t < t_end - 1e-12:
        if mode == "stick":
            ev_f.direction, ev_b.direction = 1, -1
            rhs, evs = (lambda t, y: [0.0, 0.0]), [ev_f, ev_b]
        else:
            s = -1 if mode == "forward" else 1
            ev_v.direction = s
            rhs, evs = (lambda t, y, s=s: [np.sin(t) + s * eps * fn(t), y[0]]), [ev_v]
        # leaving v = 0, the start is a zero of ev_v that solve_ivp does not count
        sol = solve_ivp(rhs, (t, t_end), y, method="DOP853", rtol=1e-12, atol=1e-13,
                        max_step=0.1, events=evs)
        t, y = sol.t[-1], sol.y[:, -1].copy()
        if sol.status == 1:                       # an event: choose the next mode (eq. 12)
            y[0] = 0.0
            if mode == "stick":
                mode = "forward" if len(sol.t_events[0]) else "backward"
            else:
                mode = "forward" if ev_f(t, y) > 0 else "backward" if ev_b(t, y) < 0 else "stick"
            events.append((t, mode))
    return events, mode, y[0], y[1]


def _oracle_events(orb):
    """The oracle's switches as (time, mode after it)."""
    return [(a, m) for m, a, _ in orb["segments"][1:]]


@pytest.mark.parametrize("point", TYPED_POINTS)
def test_one_period_against_solve_ivp(point):
    """From the oracle's state at t = 0, a tight DOP853 integration over one period
    meets the same events at the same times and comes back to the same state."""
    orb = orbit(*point)
    events, mode, v_end, x_end = _integrate(*point, orb["segments"][0][0], orb["v0"], 0.0,
                                            TWO_PI)
    ref = _oracle_events(orb)
    assert [m for _, m in events] == [m for _, m in ref]
    np.testing.assert_allclose([t for t, _ in events], [t for t, _ in ref], atol=1e-9)
    assert mode == orb["segments"][-1][0]
    assert v_end == pytest.approx(orb["v0"], abs=1e-9)
    assert x_end / TWO_PI == pytest.approx(orb["mean_velocity"], abs=1e-10)


def _from_rest(eps, alpha, phi, max_periods=40):
    """Period by period from rest until the mean velocity settles; the last period's
    events (mod 2 pi) and mean velocity."""
    mode, v, last = "stick", 0.0, None
    for k in range(max_periods):
        events, mode, v, x = _integrate(eps, alpha, phi, mode, v, k * TWO_PI, (k + 1) * TWO_PI)
        mean = x / TWO_PI
        if last is not None and abs(mean - last) < 1e-11:
            break
        last = mean
    return [(t - k * TWO_PI, m) for t, m in events], mean


@pytest.mark.parametrize("eps,phi,expected", PAPER_POINTS)
def test_brute_force_from_rest(eps, phi, expected):
    """Started at rest, the integration settles on the oracle's orbit: the dynamics
    reach it (the oracle's from-rest and stick-free shortcuts pick the right one)."""
    events, mean = _from_rest(eps, ALPHA, phi)
    ref = _oracle_events(orbit(eps, ALPHA, phi))
    assert [m for _, m in events] == [m for _, m in ref]
    np.testing.assert_allclose([t for t, _ in events], [t for t, _ in ref], atol=1e-8)
    assert mean == pytest.approx(orbit(eps, ALPHA, phi)["mean_velocity"], abs=1e-9)


@pytest.mark.parametrize("point", [p for p in TYPED_POINTS if p.id.endswith("-0")])
def test_the_periodic_orbit_is_unique(point):
    """The oracle's shortcut: a stick-free periodic orbit exists exactly where no stick
    orbit is reached from rest within MAX_PERIODS (both searched in full here)."""
    p = tuple(float(x) for x in point)
    stick = oracle._periodic_stick_exit(p, oracle.MAX_PERIODS)
    free = oracle._stick_free_window(p)
    assert (stick is None) == (free is not None)
    assert (free is not None) == (orbit(*p)["orbit_type"] == "E6")


# --------------------------------------------------------------------------
# symmetry: v -> -v, t -> t + pi maps phi to phi + pi and forward to backward
# --------------------------------------------------------------------------
@pytest.mark.parametrize("point", RANDOM_POINTS[:8])
def test_phi_plus_pi_symmetry(point):
    eps, alpha, phi = point
    o1, o2 = orbit(eps, alpha, phi), orbit(eps, alpha, phi + np.pi)
    assert o2["mean_velocity"] == pytest.approx(-o1["mean_velocity"], abs=1e-13)
    swap = {"stick": "stick", "forward": "backward", "backward": "forward"}
    assert o2["orbit_type"] == oracle.ORBIT_TYPES.get(oracle._cyclic_modes(
        [swap[m] for m in o1["cyclic_modes"]]), "other")
    # an event of v at s is an event of the mirrored orbit at s - pi
    shifted = np.sort(np.remainder(np.array(o1["switch_times"]) - np.pi, TWO_PI))
    assert len(shifted) == len(o2["switch_times"])
    d = np.remainder(shifted - np.array(o2["switch_times"]) + np.pi, TWO_PI) - np.pi
    assert np.max(np.abs(d)) < 1e-13


# --------------------------------------------------------------------------
# the paper's notation and the margins
# --------------------------------------------------------------------------
@pytest.mark.parametrize("eps,phi,printed", [
    (0.6, 2 * np.pi / 3, ["I1", "I3", "I4", "I5"]),      # Fig. 2 / 4(d)
    (0.8, np.pi, ["I1", "I3", "I5"]), (0.8, 0.0, ["I4", "I2", "I7"]),
    (0.8, 2 * np.pi / 3, ["I1", "I3", "I2", "I4", "I5"]), (0.2, 2 * np.pi / 3, ["I4", "I3", "I7"]),
    (0.6, 5 * np.pi / 3, ["I4", "I3", "I2", "I7"])])     # 4(e): the paper prints I1 for I2
def test_triplets_are_the_papers(eps, phi, printed):
    assert oracle.triplets(orbit(eps, ALPHA, phi)) == printed


@pytest.mark.parametrize("point", ALL_POINTS)
def test_margins_decide_the_orbit(point):
    """The sign of each slip-end margin is the choice the orbit makes there; the
    closed-form extrema of h_f, h_b are those of a dense sample."""
    orb = orbit(*point)
    ms = oracle.margins(*point, orbit=orb)
    ends = [m for m in ms if m.kind in ("crossing_sliding", "switching_sliding")]
    nxt = {a: m for m, a, _ in orb["segments"][1:]}
    for m in ends:
        after = nxt[m.time]
        if m.what.startswith("h_b"):          # after a forward slip
            assert after == ("stick" if m.value > 0 else "backward")
        else:
            assert after == ("stick" if m.value < 0 else "forward")
    assert ms[-1].kind == "zero_drift" and ms[-1].value == orb["mean_velocity"]
    t = np.linspace(0, TWO_PI, 200001)
    tf, mf = oracle.switching_extremum("f", *point)
    tb, mb = oracle.switching_extremum("b", *point)
    assert mf == pytest.approx(np.max(oracle.h_f(t, *point)), abs=1e-9)
    assert mb == pytest.approx(np.min(oracle.h_b(t, *point)), abs=1e-9)
    assert float(oracle.h_f(tf, *point)) == pytest.approx(mf, abs=1e-15)
    assert float(oracle.h_b(tb, *point)) == pytest.approx(mb, abs=1e-15)


# --------------------------------------------------------------------------
# exactly on a bifurcation curve: the weak spot of event-driven solutions
# --------------------------------------------------------------------------
BOUNDARIES = [   # (curve, alpha, phi, eps bracket, kind of the margin that vanishes)
    ("cs1 E4|E3", ALPHA, 2 * np.pi / 3, (0.70, 0.75), "crossing_sliding"),
    ("cs3 E6|E4", ALPHA, 2 * np.pi / 3, (0.30, 0.45), "crossing_sliding"),
    ("ad1 E1|E3", ALPHA, np.pi, (0.60, 0.75), "adding_sliding"),
    ("ss1 E1|E4", 0.93, 2 * np.pi / 3, (0.87, 0.91), "switching_sliding"),
]
BOUNDARIES += [(f"mirror of {c}", a, ph + np.pi, br, k) for c, a, ph, br, k in BOUNDARIES]


@pytest.mark.parametrize("curve,alpha,phi,bracket,kind", BOUNDARIES)
def test_exactly_on_a_boundary(curve, alpha, phi, bracket, kind):
    """Bisect the type change down to adjacent floats in eps: the oracle answers at
    every point on the way (events at |h| ~ 1e-16, tangencies, zero-length phases),
    both sides keep their types, and the margin of the curve's kind vanishes."""
    def typ(e):
        return oracle.periodic_orbit(e, alpha, phi)["orbit_type"]
    a, b = bracket
    ta, tb = typ(a), typ(b)
    assert ta != tb
    while True:
        m = 0.5 * (a + b)
        if m in (a, b):
            break
        a, b = (m, b) if typ(m) == ta else (a, m)
    assert (typ(a), typ(b)) == (ta, tb) and b - a <= 2 * np.spacing(a)
    for e in (a, b):   # phases shorter than SEAM_TOL = 1e-12 are absorbed: |m| ~ 1e-12
        small = min(oracle.margins(e, alpha, phi), key=lambda m: abs(m.value))
        assert small.kind == kind and abs(small.value) < 1e-11, small


def test_exactly_on_a_zero_drift_curve():
    def v(ph):
        return oracle.periodic_orbit(0.4271, ALPHA, ph)["mean_velocity"]
    ph = brentq(v, 1.0, 1.3, xtol=1e-15)
    small = min(oracle.margins(0.4271, ALPHA, ph), key=lambda m: abs(m.value))
    assert small.kind == "zero_drift" and abs(small.value) < 1e-12


_rng_cols = np.random.default_rng(7)
RANDOM_COLUMNS = [(float(_rng_cols.uniform(0.05, 1)), float(_rng_cols.uniform(0, TWO_PI)))
                  for _ in range(4)]


@pytest.mark.parametrize("alpha,phi", RANDOM_COLUMNS)
def test_every_type_change_of_a_random_column(alpha, phi):
    """Along eps at a random (alpha, phi), every type change on a 12-point scan,
    bisected to adjacent floats, has a vanishing margin on both sides."""
    def typ(e):
        return oracle.periodic_orbit(e, alpha, phi)["orbit_type"]
    es = np.linspace(0.02, 0.98, 12)
    ts = [typ(e) for e in es]
    changes = 0
    for a, b, ta, tb in zip(es, es[1:], ts, ts[1:]):
        if ta == tb:
            continue
        changes += 1
        while 0.5 * (a + b) not in (a, b):
            m = 0.5 * (a + b)
            a, b = (m, b) if typ(m) == ta else (a, m)
        for e in (a, b):
            small = min(oracle.margins(e, alpha, phi), key=lambda m: abs(m.value))
            assert abs(small.value) < 1e-11 and small.kind != "zero_drift", (e, small)
    assert changes > 0
