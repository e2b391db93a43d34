"""The simulator on and next to the sliding bifurcation curves of Fig. 3 (alpha = 0.456).

Points ON the curves cs1..cs4, ad1 and ad2 are located by bisection in eps on
the orbit type of the closed-form oracle (vdbvp.audit.vds_oracle, which shares
no code with the simulator): down to adjacent floats, or to where the oracle
stops answering (within ~1e-12 of the cs curves and up to ~5e-10 of the ad
curves it raises: it searches a slip leaving v = 0 from t0 + 1e-5 on, and a
stick entered exactly on a switching surface fails its sign check; across
such a gap the points are spaced 1e-10 apart). At those points and at +-1e-12
and +-1e-10 from the middle the simulator must give one of the two
neighbouring orbit types and the mean velocity of the limit from both sides
(continuous across a sliding bifurcation; the oracle's values on the two
sides agree to 1e-9, which is checked too) to 1e-8.

The oracle's bisections are cached per session, so each curve point is
located once. The issue-9 points are here as well, each against the oracle
at the same point.
"""
import functools
import math

import numpy as np
import pytest

from vdbvp.audit import vds_oracle as oracle
from vdbvp.core.simulate import periodic_orbit
from vdbvp.systems import VDS

ALPHA = 0.456
TWO_PI = 2 * math.pi
CURVES = {frozenset(p): name for p, name in [      # the type pair each curve separates
    (("E3", "E4"), "cs1"), (("E3", "E5"), "cs2"), (("E4", "E6"), "cs3"),
    (("E5", "E6"), "cs4"), (("E1", "E3"), "ad1"), (("E2", "E3"), "ad2")]}
TOL_MEAN = 1e-8
OFFSETS = (1e-12, 1e-10)


@functools.lru_cache(maxsize=None)
def oracle_type(eps, phi):
    """The oracle's orbit type, or None where it raises (next to some curves)."""
    try:
        return oracle.periodic_orbit(eps, ALPHA, phi)["orbit_type"]
    except (RuntimeError, NotImplementedError):
        return None


@functools.lru_cache(maxsize=None)
def oracle_mean(eps, phi):
    return oracle.periodic_orbit(eps, ALPHA, phi)["mean_velocity"]


@functools.lru_cache(maxsize=None)
def locate(phi, lo, hi):
    """Every type change of the oracle in eps between lo and hi at phi, as brackets
    (lo, hi, type_lo, type_hi) shrunk by bisection on the oracle's type to adjacent
    floats or to where the oracle is silent; a third type in between splits the bracket."""
    todo, found = [(lo, hi, oracle_type(lo, phi), oracle_type(hi, phi))], []
    while todo:
        lo, hi, t_lo, t_hi = todo.pop()
        assert None not in (t_lo, t_hi) and t_lo != t_hi, (phi, lo, hi, t_lo, t_hi)
        while True:
            mid = 0.5 * (lo + hi)
            if not lo < mid < hi:
                break
            t = oracle_type(mid, phi)
            if t is None and hi - lo > 1e-8:        # silent far from a curve: look beside
                mid = lo + 0.381966 * (hi - lo)
                t = oracle_type(mid, phi)
            if t == t_lo:
                lo = mid
            elif t == t_hi:
                hi = mid
            elif t is None:                         # the bracket is as tight as it gets
                break
            else:                                   # a third type: two curves in between
                todo.append((mid, hi, t, t_hi))
                hi, t_hi = mid, t
        found.append((lo, hi, t_lo, t_hi))
    return sorted(found)


def check_curve_point(phi, lo, hi, t_lo, t_hi):
    """Problems of the simulator on and next to the curve bracketed by (lo, hi) at phi."""
    name = CURVES.get(frozenset((t_lo, t_hi)), f"{t_lo}|{t_hi}")
    assert hi - lo < 1e-8, f"{name} at phi = {phi!r}: oracle bracket [{lo!r}, {hi!r}] is wide"
    limit = oracle_mean(lo, phi)
    assert oracle_mean(hi, phi) == pytest.approx(limit, abs=1e-9), "oracle mean not continuous"
    mid = 0.5 * (lo + hi)
    # where the oracle is silent over more than 1e-10, points 1e-10 apart across
    # that gap: one of them is within 5e-11 of the curve
    n = int(np.ceil((hi - lo) / 1e-10))
    points = [lo, hi] + [mid + s * d for d in OFFSETS for s in (-1, 1)]
    points += [lo + (hi - lo) * k / n for k in range(1, n)] if n > 2 else []
    problems = []
    for eps in points:
        where = f"{name} at (eps, phi) = ({eps!r}, {phi!r}), oracle types {t_lo}|{t_hi}"
        try:
            orb = periodic_orbit(VDS, {"eps": eps, "alpha": ALPHA, "phi": phi})
        except Exception as exc:            # noqa: BLE001 - collect what the simulator says
            problems.append(f"{where}: {type(exc).__name__}: {exc}")
            continue
        if orb.orbit_type not in (t_lo, t_hi):
            problems.append(f"{where}: simulator type {orb.orbit_type} {orb.signature}")
        mean = orb.output("mean_velocity")
        if abs(mean - limit) > TOL_MEAN:
            problems.append(f"{where}: mean velocity {mean!r}, limit {limit!r}")
        if min(s.duration for s in orb.segments) <= 0:
            problems.append(f"{where}: a segment of no length in {orb.signature}")
    return name, problems


# one point on each curve of Fig. 3: (phi, eps bracket), checked against the oracle's types
FAST_POINTS = {
    "cs1": (2 * math.pi / 3, 0.70, 0.73),
    "cs2": (5 * math.pi / 3, 0.70, 0.73),
    "cs3": (2 * math.pi / 3, 0.35, 0.38),
    "cs4": (4.2388, 0.41, 0.44),
    "ad1": (math.pi, 0.67, 0.70),
    "ad2": (0.5736, 0.72, 0.76),
}


@pytest.mark.parametrize("curve", list(FAST_POINTS))
def test_on_and_next_to_curve(curve):
    phi, lo, hi = FAST_POINTS[curve]
    (point,) = locate(phi, lo, hi)
    name, problems = check_curve_point(phi, *point)
    assert name == curve
    assert not problems, "\n".join(problems)


def _sweep_brackets(n_phi: int, n_eps: int):
    """Every type change of the oracle along eps, on a grid of n_phi phases."""
    out = []
    eps = np.linspace(0.05, 0.95, n_eps)
    for phi in (np.arange(n_phi) + 0.5) * TWO_PI / n_phi:
        types = [oracle_type(float(e), float(phi)) for e in eps]
        out += [(float(phi), float(a), float(b)) for a, b, ta, tb in
                zip(eps, eps[1:], types, types[1:]) if ta != tb and None not in (ta, tb)]
    return out


@pytest.mark.slow
def test_curve_sweep():
    """All curve crossings along eps at 24 phases (about 70 points, 6 simulations each)."""
    brackets = _sweep_brackets(24, 31)
    names, problems = set(), []
    points = [(phi, pt) for phi, lo, hi in brackets for pt in locate(phi, lo, hi)]
    for phi, pt in points:
        name, probs = check_curve_point(phi, *pt)
        names.add(name)
        problems += probs
    assert {"cs1", "cs2", "cs3", "cs4", "ad1", "ad2"} <= names, names
    assert not problems, f"{len(problems)} problem(s) at {len(points)} curve points:\n" + \
        "\n".join(problems)


# --------------------------------------------------------------------------
# the points of issue 9 (defect 2), against the oracle at the same point
# --------------------------------------------------------------------------
ISSUE_POINTS = {
    "cs1": (0.71797543051, 2 * math.pi / 3),     # gave E1, mean 0.1507 (limit 0.12773)
    "cs2": (0.71797543051, 5 * math.pi / 3),     # gave E2, the mirror
    "ad1": (0.6868131633373242, math.pi),        # eps + 5e-10: no orbit after 55 s
    "cs3": (0.36770417157185875, 2 * math.pi / 3),   # Newton residual
}


@pytest.mark.parametrize("curve", list(ISSUE_POINTS))
def test_issue_points(curve):
    eps0, phi = ISSUE_POINTS[curve]
    pair = next(p for p, name in CURVES.items() if name == curve)
    for eps in (eps0 - 5e-10, eps0, eps0 + 5e-10):
        r = oracle.periodic_orbit(eps, ALPHA, phi)
        orb = periodic_orbit(VDS, {"eps": eps, "alpha": ALPHA, "phi": phi})
        assert r["orbit_type"] in pair
        assert orb.orbit_type in pair, (eps, orb.orbit_type, orb.signature)
        assert orb.output("mean_velocity") == pytest.approx(r["mean_velocity"], abs=1e-10), eps


def test_issue_cs1_mirror():
    """cs1 and cs2 are mirror images (phi -> phi + pi, v -> -v): opposite mean velocities."""
    eps, phi = ISSUE_POINTS["cs1"]
    a = periodic_orbit(VDS, {"eps": eps, "alpha": ALPHA, "phi": phi})
    b = periodic_orbit(VDS, {"eps": eps, "alpha": ALPHA, "phi": phi + math.pi})
    assert b.output("mean_velocity") == pytest.approx(-a.output("mean_velocity"), abs=1e-12)
    assert (a.orbit_type, b.orbit_type) in {("E4", "E5"), ("E3", "E3")}
