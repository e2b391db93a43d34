"""Self-checks of the closed-form oracle (tests/oracle.py).

The oracle is checked against its own defining properties (ODE, event
conditions, periodicity), against independent numerics (finite differences,
quad, solve_ivp, extended-precision Newton) and against the phi -> phi + pi
symmetry of the system.
"""

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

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
ALL_POINTS = [(e, ALPHA, ph) for e, ph, _ in PAPER_POINTS] + RANDOM_POINTS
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
    assert np.max(np.abs(np.array(times, dtype=LD) - np.array(orb["switch_times"], dtype=LD))) < 1e-13
    assert float(abs(mean - LD(orb["mean_velocity"]))) < 1e-13


# --------------------------------------------------------------------------
# independent brute-force simulation from rest (solve_ivp with events)
# --------------------------------------------------------------------------
def _simulate(eps, alpha, phi, t_end):
    """x(t_end) - x(t_end - 2 pi) of the trajectory starting at rest at t = 0."""
    fn = lambda t: 1 + alpha * np.sin(t + phi)
    ev_f = lambda t, y: np.sin(t) - eps * fn(t)
    ev_b = lambda t, y: np.sin(t) + eps * fn(t)
    ev_v = lambda t, y: y[0]
    for e in (ev_f, ev_b, ev_v):
        e.terminal = True
    mode, t, y, x_marks = "stick", 0.0, np.zeros(2), {}
    marks = [t_end - TWO_PI, t_end]
    while t < t_end - 1e-12:
        nxt_mark = min(m for m in marks if m > t + 1e-12)
        if mode == "stick":
            ev_f.direction, ev_b.direction = 1, -1
            rhs, events = (lambda t, y: [0.0, 0.0]), [ev_f, ev_b]
        else:
            ev_v.direction = -1 if mode == "forward" else 1
            s = -1 if mode == "forward" else 1
            rhs, events = (lambda t, y, s=s: [np.sin(t) + s * eps * fn(t), y[0]]), [ev_v]
        sol = solve_ivp(rhs, (t, nxt_mark), y, method="DOP853", rtol=1e-12, atol=1e-13,
                        max_step=0.05, events=events)
        t, y = sol.t[-1], sol.y[:, -1].copy()
        if sol.status == 1:       # an event
            y[0] = 0.0
            if mode == "stick":
                mode = "forward" if len(sol.t_events[0]) else "backward"
            else:
                mode = "forward" if ev_f(t, y) > 0 else "backward" if ev_b(t, y) < 0 else "stick"
        else:
            x_marks[nxt_mark] = y[1]
    return (x_marks[t_end] - x_marks[t_end - TWO_PI]) / TWO_PI


@pytest.mark.parametrize("eps,phi,expected", PAPER_POINTS)
def test_brute_force_from_rest(eps, phi, expected):
    mean = _simulate(eps, ALPHA, phi, 30 * TWO_PI)   # E6 contracts only by ~0.32 per period
    assert mean == pytest.approx(orbit(eps, ALPHA, phi)["mean_velocity"], abs=1e-7)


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
