"""Independent checks of the run outputs with the closed-form oracle (vds_oracle).

Nothing here uses the solvers: orbit types, mean velocities, margins, thresholds
and roots all come from ``vds_oracle`` (looked up at call time, so that a test can
replace it by a wrong one and see every verdict turn).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from scipy.optimize import brentq

from . import vds_oracle
from .run_output import Branch, Run

FAILED = "?"                  # the oracle raised at this point
MARGIN_TOL = 1e-9             # a margin this small vanishes (curve points are ~1e-13 exact)
SIDE_OFFSET = 2e-3            # normal offset off a curve, in units of the plane's box
ORACLE_ERRORS = (RuntimeError, NotImplementedError, ValueError, ZeroDivisionError)


def orbit(params: tuple):
    """The oracle's orbit at (eps, alpha, phi), or None where it fails."""
    try:
        return vds_oracle.periodic_orbit(*params)
    except ORACLE_ERRORS:
        return None


def drift(mean_velocity: float, zero: float = 1e-12) -> str:
    return "zero" if abs(mean_velocity) < zero else "forward" if mean_velocity > 0 else "backward"


def _classify(points: list) -> list:
    out = []
    for p in points:
        o = orbit(p)
        out.append(FAILED if o is None else o["orbit_type"])
    return out


def oracle_types(points: list, workers: int = 1) -> list:
    """The oracle's orbit type at each (eps, alpha, phi); FAILED where it raised."""
    points = [tuple(map(float, p)) for p in points]
    workers = min(workers, os.cpu_count() or 1)
    if workers <= 1 or len(points) < 64:
        return _classify(points)
    chunks = [points[k::workers * 4] for k in range(workers * 4)]
    with ProcessPoolExecutor(workers) as pool:
        parts = list(pool.map(_classify, chunks))
    out = [None] * len(points)
    for k, part in enumerate(parts):
        out[k::workers * 4] = part
    return out


@dataclass(frozen=True)
class GridCheck:
    """The oracle's types on the cell centres of a run's verify grid, beside ours."""
    types: np.ndarray          # oracle types[j, i]
    ours: np.ndarray
    cell_area: float

    @property
    def mismatched(self) -> int:
        return int(np.sum(self.types != self.ours))

    @property
    def failed(self) -> int:
        return int(np.sum(self.types == FAILED))

    def areas(self) -> dict:
        kinds, counts = np.unique(self.types.astype(str), return_counts=True)
        return {str(k): float(c * self.cell_area) for k, c in zip(kinds, counts)}

    def present(self) -> set:
        return set(self.types.ravel()) - {FAILED}

    def summary(self) -> str:
        ny, nx = self.types.shape
        fail = f", {self.failed} oracle failures" if self.failed else ""
        return f"oracle on the same {nx}x{ny} grid: {self.mismatched} cells differ{fail}"


def grid_check(run: Run, workers: int = 1) -> GridCheck:
    d = run.discovery
    pts = [run.params(x, y) for y in d.ys for x in d.xs]
    T = np.array(oracle_types(pts, workers), dtype=object).reshape(len(d.ys), len(d.xs))
    # cell centres of the box (as the runner places them), so a cell is box / n
    cell = (run.x.max - run.x.min) / len(d.xs) * (run.y.max - run.y.min) / len(d.ys)
    return GridCheck(T, d.types, float(cell))


def grid_regions(T: np.ndarray) -> list:
    """Connected regions of one type on a grid (4-neighbour, the box not wrapped):
    [(type, cells)]."""
    out = []
    for typ in sorted(set(T.ravel()) - {FAILED}):
        lab, n = ndimage.label(T == typ)
        out += [(typ, int(np.sum(lab == k))) for k in range(1, n + 1)]
    return out


# --------------------------------------------------------------------------
# curves: the oracle on both sides of sampled points, and the margin that vanishes
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class CurveSample:
    params: tuple
    sides: tuple               # oracle class (type, or drift for zero_drift) on each side
    margin: object             # the oracle's smallest margin at the point (None: failed)
    runner_up: float           # |value| of the next smallest margin

    def separates(self) -> bool:
        return FAILED not in self.sides and self.sides[0] != self.sides[1]

    def vanishes(self, kind: str) -> bool:
        return (self.margin is not None and self.margin.kind == kind
                and abs(self.margin.value) <= MARGIN_TOL)


def _side_class(params: tuple, kind: str) -> str:
    o = orbit(params)
    if o is None:
        return FAILED
    return drift(o["mean_velocity"]) if kind == "zero_drift" else o["orbit_type"]


def _smallest_margins(params: tuple):
    try:
        ms = sorted(vds_oracle.margins(*params), key=lambda m: abs(m.value))
    except ORACLE_ERRORS:
        return None, math.nan
    return ms[0], (abs(ms[1].value) if len(ms) > 1 else math.inf)


def scaled_track(run: Run, branch: Branch) -> np.ndarray:
    """The branch's points in the plane, in units of the box, phi unwrapped (a CSV
    may wrap it into [0, 2 pi), which would turn a tangent across the wrap around)."""
    raw = np.array([[getattr(p, run.x.name), getattr(p, run.y.name)] for p in branch.points])
    for c, name in enumerate((run.x.name, run.y.name)):
        if name == "phi":
            raw[:, c] = np.unwrap(raw[:, c], period=2 * math.pi)
    return raw / [run.x.max - run.x.min, run.y.max - run.y.min]


def sample_curve(run: Run, branch: Branch, n: int = 5) -> list:
    """``n`` points spread over the middle 80 % of the branch, each checked by the
    oracle: the class on the two sides (offset normal to the curve) and the margin
    that vanishes on it."""
    sx, sy = run.x.max - run.x.min, run.y.max - run.y.min
    pts = branch.points
    xy = scaled_track(run, branch)
    m = len(pts)
    out = []
    for k in np.unique(np.linspace(0.1 * (m - 1), 0.9 * (m - 1), n).round().astype(int)):
        lo, hi = max(k - 1, 0), min(k + 1, m - 1)
        t = xy[hi] - xy[lo]
        nrm = np.array([-t[1], t[0]]) / (np.hypot(*t) or 1.0)
        sides = tuple(_side_class(run.params((xy[k, 0] + s * SIDE_OFFSET * nrm[0]) * sx,
                                             (xy[k, 1] + s * SIDE_OFFSET * nrm[1]) * sy),
                                  branch.kind) for s in (-1, 1))
        margin, runner_up = _smallest_margins(pts[k].params)
        out.append(CurveSample(pts[k].params, sides, margin, runner_up))
    return out


# --------------------------------------------------------------------------
# numbers: thresholds and zeros of the mean velocity
# --------------------------------------------------------------------------
def type_change(f, a: float, b: float, n: int = 45) -> float:
    """Bisection for where the oracle's type f(x) changes in [a, b] (nan if it does not)."""
    fa, fb = f(a), f(b)
    if fa == fb or FAILED in (fa, fb):
        return math.nan
    for _ in range(n):
        m = 0.5 * (a + b)
        fm = f(m)
        if fm == FAILED:
            return math.nan
        a, b = (m, b) if fm == fa else (a, m)
    return 0.5 * (a + b)


def oracle_type_at(params: tuple) -> str:
    o = orbit(params)
    return FAILED if o is None else o["orbit_type"]


def mean_velocity(params: tuple) -> float:
    o = orbit(params)
    return math.nan if o is None else float(o["mean_velocity"])


def zero_drift(g, a: float, b: float) -> float:
    """Root of the mean velocity g(x) in [a, b] (nan without a sign change)."""
    ga, gb = g(a), g(b)
    if not (np.isfinite(ga) and np.isfinite(gb)) or ga * gb > 0:
        return math.nan
    try:
        return float(brentq(g, a, b, xtol=1e-13))
    except (ValueError, RuntimeError):
        return math.nan
