"""The YAML runs of Fig. 3 and Fig. 8 (``vdbvp run problems/fig3.yaml``), checked
from the outside: every CSV point is re-checked against its defining condition in
closed form, cs1 is compared with an independent closed-form solve, the zero-drift
curve with the paper's Fig. 9(c) point and threshold, the statements of §4.2 with
the oracle on grids, and the files with their contract.

Nothing here imports ``vdbvp``: the runs go through the command line, the checks
use closed forms written in this file and ``tests/oracle.py``.  Both runs are
done once per session (in parallel) into a temporary folder.
"""
import csv
import json
import math
import re
import struct
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from scipy.optimize import brentq

from vdbvp.audit import vds_oracle as oracle

ROOT = Path(__file__).resolve().parents[1]
TWO_PI = 2.0 * math.pi
HALF_PI = 0.5 * math.pi
ALPHA = 0.456
TOL = 1e-8                      # item 1: every CSV point satisfies its condition to this
CSV_COLUMNS = ["eps", "alpha", "phi", "mean_velocity", "stable", "max_multiplier", "label",
               "step"]

# The paper's printed numbers (Li & Jiang 2018, §4.2 and Fig. 9(c)).
PAPER_FIG9C = (0.4271, 1.1121)            # (eps, phi) of the zero-drift example
PAPER_THRESHOLD = 0.7239                  # "When 0.7239 < eps < 1 ..."
# Measured with this file's independent closed forms (see the tests that use them):
#   Fig. 9(c): the zero-drift curve at eps = 0.4271 has phi = 1.11210253 (oracle brentq
#              and the fig8 curve agree to ~1e-9): the paper's 1.1121 is off by 2.5e-6,
#              i.e. within its printed precision.
#   threshold: cs1 meets phi = pi/2 at eps = 0.72299849768 (closed form; oracle type
#              bisection and the fig8 CS end points agree to ~1e-12): the paper's 0.7239
#              is off by 9.0e-4, beyond its printed precision (the statement itself already
#              holds for eps just above 0.7229985).
THRESHOLD_PRINTED_7 = 0.7229985

# branch -> (cyclic signature, guard of the condition, triplet the guard belongs to):
# crossing sliding: the guard vanishes at the start of that triplet's segment;
# adding sliding: the guard touches zero inside that (stick) triplet's segment.
EXPECTED_FIG3 = {
    "cs1": (("I1", "I3", "I4"), "h_b", "I4"),   # E4: stick, F, then B starts where h_b = 0
    "cs2": (("I4", "I3", "I2"), "h_f", "I3"),   # E5: stick, B, then F starts where h_f = 0
    "cs3": (("I4", "I3"), "h_f", "I3"),         # E6: B -> F where h_f = 0 (stick born)
    "cs4": (("I4", "I3"), "h_b", "I4"),         # E6: F -> B where h_b = 0
    "ad1": (("I1", "I3"), "h_b", "I1"),         # E1: h_b touches 0 in the stick
    "ad2": (("I4", "I2"), "h_f", "I2"),         # E2: h_f touches 0 in the stick
}
FIG8_BRANCHES = ["zd1-E6", "zd1-E4", "zd1-E3", "zd2-E6", "zd2-E5", "zd2-E3"]
SLIP = {"I3": "forward", "I4": "backward"}
STICK_GUARD = {"I1": "h_f", "I2": "h_b"}

REPORT = {}                      # measured numbers, printed at the end with -s


# ----------------------------------------------------------------------------------
# the runs (once per session, both at the same time)
# ----------------------------------------------------------------------------------
def _read_rows(path):
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        header = reader.fieldnames
        rows = [{k: _cell(k, v) for k, v in r.items()} for r in reader]
    return header, rows


def _cell(key, text):
    """CSV text as a value: labels as written, stable as True/False/None (unknown)."""
    if key == "label":
        return text
    if key == "stable":
        return {"true": True, "false": False, "": None}[text]
    return float(text) if text != "" else math.nan


class Run:
    def __init__(self, out, stdout, stderr, seconds):
        self.out, self.stdout, self.stderr, self.seconds = out, stdout, stderr, seconds
        self.record = json.loads((out / "run.json").read_text())
        self.branches = {b["name"]: b for b in self.record["branches"]}
        self.header, self.rows = {}, {}
        for b in self.record["branches"]:
            self.header[b["name"]], self.rows[b["name"]] = _read_rows(out / b["csv"])

    def columns(self, name, *keys):
        return [np.array([r[k] for r in self.rows[name]]) for k in keys]


@pytest.fixture(scope="session")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("runs")
    procs = {}
    t0 = time.perf_counter()
    for fig in ("fig3", "fig8"):
        procs[fig] = subprocess.Popen(
            [sys.executable, "-m", "vdbvp.app.cli", "run", f"problems/{fig}.yaml",
             "--out", str(base / fig), "--quiet"],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    out = {}
    for fig, p in procs.items():
        stdout, stderr = p.communicate(timeout=1800)
        assert p.returncode == 0, f"vdbvp run problems/{fig}.yaml failed:\n{stderr}"
        out[fig] = Run(base / fig, stdout, stderr, time.perf_counter() - t0)
    return out


@pytest.fixture(scope="session")
def fig3(runs):
    return runs["fig3"]


@pytest.fixture(scope="session")
def fig8(runs):
    return runs["fig8"]


@pytest.fixture(scope="session", autouse=True)
def _print_report():
    yield
    if REPORT:
        print("\n--- test_runs measurements ---")
        for k, v in REPORT.items():
            print(f"{k}: {v}")


# ----------------------------------------------------------------------------------
# closed forms (independent of vdbvp; see also tests/oracle.py)
# ----------------------------------------------------------------------------------
def h_f(t, e, a, p):
    return np.sin(t) - e * (1.0 + a * np.sin(t + p))


def h_b(t, e, a, p):
    return np.sin(t) + e * (1.0 + a * np.sin(t + p))


GUARDS = {"h_f": h_f, "h_b": h_b}


def slip_velocity(mode, t0, t, e, a, p):
    """v(t) of a slip that leaves v = 0 at t0 (dv/dt = sin t -/+ e f_n)."""
    s = -1.0 if mode == "forward" else 1.0
    t = np.asarray(t, float)
    return math.cos(t0) - np.cos(t) + s * e * ((t - t0) - a * (np.cos(t + p) - math.cos(t0 + p)))


def sinusoid(guard, e, a, p):
    """guard(t) = A sin t + B cos t + c = R sin(t + theta) + c; returns (R, theta, c)."""
    s = -1.0 if guard == "h_f" else 1.0
    A, B = 1.0 + s * e * a * math.cos(p), s * e * a * math.sin(p)
    return math.hypot(A, B), math.atan2(B, A), s * e


def stick_exit(guard, e, a, p):
    """The stick exit in [0, 2pi): the up-crossing of h_f or the down-crossing of h_b."""
    R, th, c = sinusoid(guard, e, a, p)
    if R <= abs(c):
        return None                                  # the guard never vanishes
    x = math.asin(e / R)
    t = x - th if guard == "h_f" else math.pi + x - th
    return t % TWO_PI


def slip_end(mode, t0, e, a, p, delta=1e-5, h=0.01):
    """First zero of v after a slip leaves v = 0 at t0 (grid bracketing + brentq)."""
    s = 1.0 if mode == "forward" else -1.0

    def g(t):
        return s * slip_velocity(mode, t0, t, e, a, p)

    span = (2.0 + 2.0 * e * a) / e + 1.0
    ts = t0 + delta + np.linspace(0.0, span, int(math.ceil(span / h)) + 1)
    gs = g(ts)
    assert gs[0] > 0, f"{mode} slip from t0={t0} starts the wrong way: {gs[0]}"
    i = int(np.flatnonzero(gs <= 0)[0])
    return brentq(g, ts[i - 1], ts[i], xtol=1e-15, rtol=4 * np.finfo(float).eps)


def stick_orbit(sig, e, a, p):
    """Closed-form orbit of a signature with one stick phase.

    The stick exit is fixed by the stick's guard (closed form); every slip then runs
    from v = 0 to its first zero.  Returns (start time of each segment, in the order of
    ``sig``; the stick's own start is the end of the last slip minus 2*pi) and the
    stick duration.
    """
    n = len(sig)
    (k,) = [i for i, s in enumerate(sig) if s in STICK_GUARD]
    t_exit = stick_exit(STICK_GUARD[sig[k]], e, a, p)
    assert t_exit is not None
    starts = [None] * n
    t = t_exit
    for j in range(1, n):
        i = (k + j) % n
        starts[i] = t
        t = slip_end(SLIP[sig[i]], t, e, a, p)
    starts[k] = t - TWO_PI
    return starts, t_exit - starts[k]


def stickfree_orbit(sig, guard, trip, e, a, p):
    """Closed-form stick-free orbit {F, B}: Newton on the switch times (tb: B -> F, tf:
    F -> B) of 'the forward slip from (tb, 0) returns to 0 at tf' and 'the backward slip
    from (tf, 0) returns to 0 at tb + 2pi'.  The start guess uses the condition; the
    solution does not (it is the periodic orbit at (e, a, p) whatever the condition)."""
    assert sorted(sig) == ["I3", "I4"]
    if trip == "I3":        # the guard is at the B -> F switch: the forward slip starts there
        tb = stick_exit(guard, e, a, p)
        tf = slip_end("forward", tb, e, a, p)
    else:                   # at the F -> B switch
        tf = stick_exit(guard, e, a, p)
        tb = slip_end("backward", tf, e, a, p) - TWO_PI
    for _ in range(60):
        F = np.array([slip_velocity("forward", tb, tf, e, a, p),
                      slip_velocity("backward", tf, tb + TWO_PI, e, a, p)])
        J = np.array([[-h_f(tb, e, a, p), h_f(tf, e, a, p)],
                      [h_b(tb, e, a, p), -h_b(tf, e, a, p)]])
        d = np.linalg.solve(J, -F)
        tb, tf = tb + d[0], tf + d[1]
        if np.max(np.abs(d)) < 1e-15:
            break
    F = np.array([slip_velocity("forward", tb, tf, e, a, p),
                  slip_velocity("backward", tf, tb + TWO_PI, e, a, p)])
    assert np.max(np.abs(F)) < 1e-13, F
    # a genuine orbit: v > 0 inside the forward slip, v < 0 inside the backward one
    s = np.linspace(tb, tf, 402)[1:-1]
    assert slip_velocity("forward", tb, s, e, a, p).min() > 0
    s = np.linspace(tf, tb + TWO_PI, 402)[1:-1]
    assert slip_velocity("backward", tf, s, e, a, p).max() < 0
    return {"I3": tb, "I4": tf}


def condition_residual(sig, guard, trip, e, a, p, kind):
    """The closed-form value of the branch's condition at (e, a, p)."""
    if kind == "adding_sliding":
        R, _, c = sinusoid(guard, e, a, p)
        return c - R if guard == "h_b" else R + c     # min h_b = e - R, max h_f = R - e
    if any(s in STICK_GUARD for s in sig):
        starts, _ = stick_orbit(sig, e, a, p)
        t = starts[sig.index(trip)]
    else:
        t = stickfree_orbit(sig, guard, trip, e, a, p)[trip]
    return float(GUARDS[guard](t, e, a, p))


def guard_extremum_time(guard, e, a, p):
    """Where h_b is minimal (h_f maximal) in t, in [0, 2pi)."""
    R, th, _ = sinusoid(guard, e, a, p)
    return ((-HALF_PI if guard == "h_b" else HALF_PI) - th) % TWO_PI


def cs1_residual(e, p, a=ALPHA):
    """h_b where the forward slip from the h_f stick exit returns to v = 0 (nan if no exit)."""
    t_exit = stick_exit("h_f", e, a, p)
    if t_exit is None:
        return math.nan
    return float(h_b(slip_end("forward", t_exit, e, a, p), e, a, p))


def cs1_eps(p, a=ALPHA):
    """eps on cs1 at this phi: bracket on an eps grid (independent of any run), brentq."""
    es = np.arange(0.30, 0.99, 0.005)
    gs = np.array([cs1_residual(x, p, a) for x in es])
    ok = np.isfinite(gs[:-1]) & np.isfinite(gs[1:]) & (np.sign(gs[:-1]) != np.sign(gs[1:]))
    (i,) = np.flatnonzero(ok)                       # exactly one root on the grid
    return brentq(lambda x: cs1_residual(x, p, a), es[i], es[i + 1], xtol=1e-15,
                  rtol=4 * np.finfo(float).eps)


def circ_dist(t, s):
    return abs((t - s + math.pi) % TWO_PI - math.pi)


def mean_velocity(e, p, a=ALPHA):
    return oracle.periodic_orbit(e, a, p)["mean_velocity"]


# ----------------------------------------------------------------------------------
# 1. every point satisfies its defining condition
# ----------------------------------------------------------------------------------
def _same_cycle(a, b):
    a, b = list(a), list(b)
    return len(a) == len(b) and any(a[i:] + a[:i] == b for i in range(len(a)))


@pytest.mark.parametrize("name", list(EXPECTED_FIG3))
def test_sliding_curves_satisfy_their_condition(fig3, name):
    br = fig3.branches[name]
    sig, guard, trip = EXPECTED_FIG3[name]
    assert _same_cycle(br["signature"], sig), br["signature"]
    m = re.fullmatch(r"(crossing_sliding|adding_sliding)\((h_[fb]) (?:at start of|inside) "
                     r"segment (\d+)\)", br["condition"])
    assert m, br["condition"]
    assert m.group(1) == br["kind"] and m.group(2) == guard
    assert br["signature"][int(m.group(3)) - 1] == trip, (br["signature"], br["condition"])
    rsig = tuple(br["signature"])
    worst, where = 0.0, None
    for r in fig3.rows[name]:
        e, a, p = r["eps"], r["alpha"], r["phi"]
        res = condition_residual(rsig, guard, trip, e, a, p, br["kind"])
        if abs(res) > worst:
            worst, where = abs(res), (r["step"], e, p)
    REPORT[f"item1 {name} worst residual"] = f"{worst:.2e} at (step, eps, phi) = {where}"
    assert worst <= TOL, (worst, where)


@pytest.mark.parametrize("name", ["cs1", "cs2"])
def test_crossing_sliding_orbit_has_its_stick(fig3, name):
    """Along cs1/cs2 the closed-form orbit keeps a stick phase of duration >= 0
    (it shrinks to 0 at the end points, labelled SV/CS where cs1..cs4 meet)."""
    sig = tuple(fig3.branches[name]["signature"])
    durations = [stick_orbit(sig, r["eps"], r["alpha"], r["phi"])[1] for r in fig3.rows[name]]
    assert min(durations) > -1e-8
    assert min(durations[1:-1]) > 0
    assert max(durations[0], durations[-1]) < 1e-6


@pytest.mark.parametrize("name", ["cs3", "cs4"])
def test_stickfree_closed_form_matches_oracle_nearby(fig3, name):
    """The closed-form stick-free solver of the checks agrees with the oracle a little
    inside E6 (below cs3/cs4), where the oracle's orbit is not degenerate."""
    sig, guard, trip = EXPECTED_FIG3[name]
    rows = fig3.rows[name][5:-5:10]
    for r in rows:
        e, a, p = r["eps"] - 1e-7, r["alpha"], r["phi"]
        mine = stickfree_orbit(tuple(fig3.branches[name]["signature"]), guard, trip, e, a, p)
        orb = oracle.periodic_orbit(e, a, p)
        assert orb["orbit_type"] == "E6", (r, orb["orbit_type"])
        assert len(orb["switch_times"]) == 2
        for t in mine.values():
            assert min(circ_dist(t, s) for s in orb["switch_times"]) < 1e-9, (r, mine, orb)


@pytest.mark.parametrize("name", ["ad1", "ad2"])
def test_adding_sliding_extremum_inside_the_stick(fig3, name):
    """The touch time of h_b (ad1) / h_f (ad2) lies inside the stick phase: of the
    closed-form orbit on the curve, and of the oracle's orbit just above the curve."""
    sig, guard, trip = EXPECTED_FIG3[name]
    rsig = tuple(fig3.branches[name]["signature"])
    want = {"ad1": "E1", "ad2": "E2"}[name]
    worst_margin = math.inf
    for r in fig3.rows[name]:
        e, a, p = r["eps"], r["alpha"], r["phi"]
        tm = guard_extremum_time(guard, e, a, p)
        assert abs(GUARDS[guard](tm, e, a, p)) <= TOL
        starts, duration = stick_orbit(rsig, e, a, p)
        k = rsig.index(trip)
        inside = (tm - starts[k]) % TWO_PI
        assert 0 < inside < duration, (r, tm, starts, duration)
        orb = oracle.periodic_orbit(e + 1e-6, a, p)
        assert orb["orbit_type"] == want, (r, orb["orbit_type"])
        assert any(m == "stick" and t0 <= tm <= t1 for m, t0, t1 in orb["segments"]), (r, tm)
        worst_margin = min(worst_margin, min(circ_dist(tm, s) for s in orb["switch_times"]))
    REPORT[f"item1 {name} min distance touch -> stick ends"] = f"{worst_margin:.3f}"
    assert worst_margin > 1e-2


@pytest.mark.parametrize("name", FIG8_BRANCHES)
def test_zero_drift_curves_have_zero_mean_velocity(fig8, name):
    br = fig8.branches[name]
    assert br["kind"] == "zero_drift" and br["condition"] == "zero_drift(mean_velocity = 0)"
    rows = fig8.rows[name]
    assert rows[0]["label"] in ("CS", "SV", "EP") and rows[-1]["label"] in ("CS", "SV", "EP")
    worst, where = 0.0, None
    for r in rows[1:-1]:                         # the two ends sit on crossing curves
        v = mean_velocity(r["eps"], r["phi"], r["alpha"])
        if abs(v) > worst:
            worst, where = abs(v), (r["step"], r["eps"], r["phi"])
    REPORT[f"item1 {name} worst |mean velocity|"] = f"{worst:.2e} at {where}"
    assert worst <= TOL, (worst, where)


# ----------------------------------------------------------------------------------
# 2. cs1 against an independent closed-form solve
# ----------------------------------------------------------------------------------
@pytest.mark.parametrize("phi", [1.2, 1.6, 2 * math.pi / 3, 2.6, 3.0])
def test_cs1_matches_closed_form_solve(fig3, phi):
    eps_c, phi_c = fig3.columns("cs1", "eps", "phi")
    assert np.all(np.diff(phi_c) > 0)                       # cs1 is a graph over phi
    eps_star = cs1_eps(phi)
    spline = float(CubicSpline(phi_c, eps_c)(phi))
    i = int(np.argmin(np.abs(phi_c - phi)))
    eps_near = cs1_eps(phi_c[i])
    REPORT[f"item2 cs1 phi={phi:.6f}"] = (
        f"eps closed form {eps_star:.12f}, spline - closed form {spline - eps_star:.1e}, "
        f"nearest CSV point phi={phi_c[i]:.6f}: CSV - closed form {eps_c[i] - eps_near:.1e}")
    assert spline == pytest.approx(eps_star, abs=1e-7)
    assert eps_c[i] == pytest.approx(eps_near, abs=TOL)


# ----------------------------------------------------------------------------------
# 3. the Fig. 9(c) point on the zero-drift curve
# ----------------------------------------------------------------------------------
def test_zero_drift_curve_through_fig9c(fig8):
    e9, p9 = PAPER_FIG9C
    hits = [n for n in FIG8_BRANCHES if n.startswith("zd1")
            and min(fig8.columns(n, "eps")[0]) <= e9 <= max(fig8.columns(n, "eps")[0])]
    assert hits == ["zd1-E4"], hits
    eps_c, phi_c = fig8.columns("zd1-E4", "eps", "phi")
    # the branch ends where a fold and a CS point coincide: two located points that
    # differ by rounding (either sign); monotonic otherwise
    assert np.all(np.diff(eps_c) > -1e-12)
    keep = np.r_[True, np.diff(eps_c) > 1e-12]
    assert keep.sum() >= len(eps_c) - 1
    eps_c, phi_c = eps_c[keep], phi_c[keep]
    phi_curve = float(CubicSpline(eps_c, phi_c)(e9))
    phi_oracle = brentq(lambda p: mean_velocity(e9, p), 1.10, 1.12, xtol=1e-15)
    REPORT["item3 Fig. 9(c)"] = (f"curve phi(0.4271) = {phi_curve:.10f}, oracle {phi_oracle:.10f}"
                                 f" (diff {phi_curve - phi_oracle:.1e}); paper 1.1121, "
                                 f"paper - oracle {p9 - phi_oracle:.1e}")
    assert phi_curve == pytest.approx(p9, abs=5e-5)         # the paper's printed precision
    assert phi_curve == pytest.approx(phi_oracle, abs=1e-7)
    assert p9 == pytest.approx(phi_oracle, abs=5e-5)


# ----------------------------------------------------------------------------------
# 4. the directional statements of §4.2 (alpha = 0.456), with the oracle on grids
# ----------------------------------------------------------------------------------
EPS_GRID = np.round(np.arange(0.02, 0.9801, 0.02), 10)


def _phi_grid(lo, hi):
    return list(np.linspace(lo, hi, 13)[1:-1]) + [lo + 1e-4, lo + 1e-3, hi - 1e-3, hi - 1e-4]


def _violations(eps_values, intervals, sign):
    bad = []
    for e in eps_values:
        for lo, hi in intervals:
            for p in _phi_grid(lo, hi):
                v = mean_velocity(e, p)
                if not sign * v > 0:
                    bad.append((float(e), float(p), v))
    return bad


@pytest.fixture(scope="module")
def threshold():
    """eps where the zero-drift curve reaches phi = pi/2 = where cs1 crosses phi = pi/2."""
    return cs1_eps(HALF_PI)


def test_forward_for_phi_in_half_pi_to_pi_for_any_eps():
    assert _violations(EPS_GRID, [(HALF_PI, math.pi)], +1) == []


def test_backward_for_phi_in_three_half_pi_to_two_pi_for_any_eps():
    assert _violations(EPS_GRID, [(3 * HALF_PI, TWO_PI)], -1) == []


def test_above_threshold_forward_in_half_pi_to_three_half_pi(threshold):
    eps = [threshold + 1e-4, threshold + 1e-3] + [e for e in EPS_GRID if e > threshold]
    assert _violations(eps, [(HALF_PI, 3 * HALF_PI)], +1) == []


def test_above_threshold_backward_in_0_to_half_pi_and_three_half_pi_to_two_pi(threshold):
    eps = [threshold + 1e-4, threshold + 1e-3] + [e for e in EPS_GRID if e > threshold]
    assert _violations(eps, [(0.0, HALF_PI), (3 * HALF_PI, TWO_PI)], -1) == []


def test_threshold_is_sharp(threshold):
    """Just below the threshold the zero-drift curve is still left of pi/2 and the
    strip between it and pi/2 drifts forward, so 'backward on (0, pi/2)' fails there."""
    e = threshold - 3e-3
    p0 = brentq(lambda p: mean_velocity(e, p), 1.4, HALF_PI - 1e-12, xtol=1e-15)
    assert 0 < HALF_PI - p0 < 1e-3
    assert mean_velocity(e, 0.5 * (p0 + HALF_PI)) > 0


def test_threshold_value(fig8, threshold):
    # the oracle, alone: bisection on the orbit type at phi = pi/2 (E4 below cs1, E3 above)
    lo, hi = 0.70, 0.75
    assert oracle.periodic_orbit(lo, ALPHA, HALF_PI)["orbit_type"] == "E4"
    assert oracle.periodic_orbit(hi, ALPHA, HALF_PI)["orbit_type"] == "E3"
    while hi - lo > 1e-10:
        m = 0.5 * (lo + hi)
        if oracle.periodic_orbit(m, ALPHA, HALF_PI)["orbit_type"] == "E4":
            lo = m
        else:
            hi = m
    assert round(lo, 7) == THRESHOLD_PRINTED_7
    assert threshold == pytest.approx(0.5 * (lo + hi), abs=1e-9)
    # the fig8 run: the CS-labelled end points of the zero-drift branches at phi = pi/2
    ends = [(r["eps"], n) for n in FIG8_BRANCHES for r in (fig8.rows[n][0], fig8.rows[n][-1])
            if r["label"] == "CS" and abs(r["phi"] - HALF_PI) < 1e-6]
    assert {n for _, n in ends} == {"zd1-E4", "zd1-E3"}, ends
    for e, n in ends:
        assert e == pytest.approx(threshold, abs=1e-7), (n, e)
    # cs1 of the fig3 run crosses phi = pi/2 there too (checked in item 2 via the closed form)
    REPORT["item4 threshold"] = (f"closed form {threshold:.12f}, oracle bisection "
                                 f"[{lo:.10f}, {hi:.10f}], fig8 CS ends "
                                 f"{', '.join(f'{n} {e:.12f}' for e, n in ends)}; paper "
                                 f"{PAPER_THRESHOLD} is off by {PAPER_THRESHOLD - threshold:.2e}")
    # the paper's printed 0.7239 is off by ~9e-4: beyond its printed precision
    assert 8.5e-4 < PAPER_THRESHOLD - threshold < 9.5e-4


def test_fig8_curves_stay_outside_the_claimed_intervals(fig8, threshold):
    """No computed zero-drift point lies inside an interval the paper calls one-signed."""
    for n in FIG8_BRANCHES:
        eps_c, phi_c = fig8.columns(n, "eps", "phi")
        for e, p in zip(eps_c, phi_c):
            assert not (HALF_PI + 1e-9 < p < math.pi - 1e-9), (n, e, p)
            assert not (3 * HALF_PI + 1e-9 < p < TWO_PI - 1e-9), (n, e, p)
            if e > threshold + 1e-9:
                assert abs(p - HALF_PI) < 1e-9 or abs(p - 3 * HALF_PI) < 1e-9, (n, e, p)


# ----------------------------------------------------------------------------------
# 5. the output contract
# ----------------------------------------------------------------------------------
BRANCH_KEYS = {"name", "kind", "condition", "signature", "fixed_parameters", "free_parameters",
               "csv", "points", "special_points", "stopped", "wall_time"}


def _png_size(data):
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


@pytest.mark.parametrize("fig, names", [("fig3", list(EXPECTED_FIG3)), ("fig8", FIG8_BRANCHES)])
def test_output_contract(runs, fig, names):
    run = runs[fig]
    rec = run.record
    assert {"problem", "versions", "branches"} <= set(rec)
    assert rec["problem"] == fig
    assert {"vdbvp", "python", "numpy", "scipy"} <= set(rec["versions"])
    assert [b["name"] for b in rec["branches"]] == names
    files = {p.name for p in run.out.iterdir()}
    assert files == {"run.json", f"{fig}.h5", f"{fig}.png"} | {f"{n}.csv" for n in names}
    for b in rec["branches"]:
        n = b["name"]
        assert BRANCH_KEYS <= set(b), BRANCH_KEYS - set(b)
        assert b["csv"] == f"{n}.csv"
        assert b["fixed_parameters"] == {"alpha": ALPHA}
        assert sorted(b["free_parameters"]) == ["eps", "phi"]
        assert isinstance(b["signature"], list) and all(re.fullmatch(r"I[1-7]", s)
                                                        for s in b["signature"])
        assert len(b["stopped"]) == 2 and all(isinstance(s, str) and s for s in b["stopped"])
        assert b["wall_time"] > 0
        assert run.header[n] == CSV_COLUMNS
        rows = run.rows[n]
        assert b["points"] == len(rows) >= 50
        assert [r["step"] for r in rows] == list(range(len(rows)))
        assert all(r["alpha"] == ALPHA for r in rows)
        assert all(0 <= r["phi"] < TWO_PI for r in rows)
        tol = rec["atlas"]["locate_tol"]          # a box end is located to this
        assert all(0.001 - tol <= r["eps"] <= 0.999 + tol for r in rows)
        # special points are the labelled CSV rows, in order, at the same parameters (where
        # several meet at one point, e.g. a segment vanishing on a crossing curve, the row
        # carries one of their labels)
        labelled = [r for r in rows if r["label"]]
        at = {}
        for sp in b["special_points"]:
            at.setdefault(sp["step"], []).append(sp)
        assert sorted(at) == [int(r["step"]) for r in labelled]
        for r in labelled:
            sps = at[int(r["step"])]
            assert r["label"] in {sp["type"] for sp in sps}
            for sp in sps:
                assert (sp["eps"], sp["phi"]) == pytest.approx((r["eps"], r["phi"]), abs=1e-14)
        assert rows[0]["label"] and rows[-1]["label"]      # both ends are labelled
        # the paper: sliding bifurcations keep the stability; every orbit on the curves is
        # stable (unknown only where the multipliers are undefined, at a labelled end)
        assert all(r["stable"] is True or (r["stable"] is None and r["label"]) for r in rows)
        assert all(r["max_multiplier"] < 1 for r in rows if r["stable"])
    png = (run.out / f"{fig}.png").read_bytes()
    w, h = _png_size(png)
    assert 400 <= w <= 4000 and 300 <= h <= 4000 and 10_000 < len(png) < 5_000_000
    import h5py
    with h5py.File(run.out / f"{fig}.h5", "r") as f:
        assert sorted(f.keys()) == sorted(names)
        for n in names:
            params = f[n]["params"][()]
            rows = run.rows[n]
            assert params.shape == (len(rows), 3)
            order = [str(x) for x in f.attrs["parameters"]]
            assert list(f[n]["params"].attrs["columns"]) == order
            P = dict(zip(order, params.T))
            assert np.allclose(P["eps"], [r["eps"] for r in rows], rtol=0, atol=1e-13)
            d = P["phi"] - np.array([r["phi"] for r in rows])
            assert np.max(np.abs((d + math.pi) % TWO_PI - math.pi)) < 1e-12


def test_fig3_has_the_six_branches(fig3):
    assert sorted(fig3.branches) == ["ad1", "ad2", "cs1", "cs2", "cs3", "cs4"]
    for n, b in fig3.branches.items():
        assert b["points"] >= 50, (n, b["points"])
        assert b["kind"] == ("adding_sliding" if n.startswith("ad") else "crossing_sliding")


def test_stdout_summary(runs):
    for fig, run in runs.items():
        assert "Traceback" not in run.stderr
        assert "run.json" in run.stdout
        for n in run.branches:
            assert n in run.stdout


# ----------------------------------------------------------------------------------
# discovery (problems/fig3.yaml is a discover run)
# ----------------------------------------------------------------------------------
def test_fig3_discovery_is_complete(fig3):
    """Every type change on the 32x20 verification grid lies on a computed curve; the
    regions are the paper's: eight regions, six types (E2 at both sides of phi = 0,
    counted twice inside the [0, 2pi] box as in the paper's figure)."""
    d = fig3.record["discovery"]
    assert d["unexplained"] == []
    assert len(fig3.record["branches"]) == 6
    types = {r["type"] for r in d["regions"]}
    assert types == {"E1", "E2", "E3", "E4", "E5", "E6"}
    assert len(d["regions"]) == 8, d["regions"]
    # independent: the oracle's type at every region's label point is that region's type
    for r in d["regions"]:
        got = oracle.periodic_orbit(r["y"], ALPHA, r["x"])["orbit_type"]
        assert got == r["type"], (r, got)
