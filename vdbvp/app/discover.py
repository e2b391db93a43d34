"""Automatic discovery of the sliding-bifurcation curves in a parameter plane.

1. Sample orbit types on the verification grid (step 4) with the simulator (a
   cell whose simulation fails is "?", counted and reported, never dropped); the
   coarse grid is every k-th cell of it where its sizes divide the fine grid's
   (:func:`subgrid`), else it is simulated on its own.
2. Every pair of grid neighbours of different type brackets a curve. Unless a
   curve already computed crosses the bracket, walk from one end towards the
   other until an admissibility margin vanishes (that names the bifurcation),
   add the condition and continue the curve both ways
   (:func:`~vdbvp.core.curves.continue_curve`). A walk that finds nothing is
   recorded as a failure; then the other end is tried.
   Brackets are walked in rounds, the walks of a round in parallel (an
   :class:`~vdbvp.app.engine.Engine`): a round takes, in bracket order, the
   first uncrossed bracket of each pair of orbit types (a sliding bifurcation
   is one change of orbit type), or, for zero drift (whose "types" are only
   forward and backward), of each pair of connected regions of the grid. Its
   curves are then kept in bracket order, duplicates dropped, and the next
   round takes what they left uncrossed; so the result does not depend on the
   engine. Two brackets of a round may lead to one curve, so a round first
   locates (tasks), then continues in waves (tasks): a walk whose located point
   lies on a curve of its signature and condition, kept before or found by an
   earlier walk of the round, is not continued (it would be found again and
   dropped with its continuations).
3. Where a segment of a curve's orbit vanished, switch signature and go on
   (inside the walk's task). A junction that lies on a curve the walk already
   continued, in that curve's signature and condition, is not switched: it would
   walk that curve again (found twice, it would be dropped). Curves dropped as
   duplicates and walks or switches skipped are counted in the record.
4. Completeness, both ways: on a finer verification grid every type change
   must be crossed by a computed curve, and every curve must separate two
   different orbits (checked by simulating on both sides at sample points;
   an end that does not is trimmed and reported). A type change of the fine
   grid that no curve crosses (a region thinner than a coarse cell) is walked
   as in 2 (at most FINE_ROUNDS rounds); what is still uncrossed is reported
   as unexplained.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..core.curves import (Curve, CurveKind, CurveSpec, Failure, Start, continue_curve,
                           continue_located, locate, switch_at_vanishing)
from ..core.compiled import CompileOptions
from ..core.results import LocateStatus, PointKind, SpecialPoint
from ..core.simulate import SimOptions, periodic_orbit
from ..errors import VdbvpError
from .config import system_of
from .curvedata import CurveData, curve_data
from .engine import SerialEngine

# the quiet steps in C (the same steps to the bit; the Python loop, warned, without a compiler)
FAST = SimOptions(rtol=1e-10, atol=1e-12, max_step=0.4, substeps=12,
                  native=CompileOptions(functions=True))
PREFIX = {CurveKind.CROSSING_SLIDING: "cs", CurveKind.SWITCHING_SLIDING: "ss",
          CurveKind.ADDING_SLIDING: "ad", CurveKind.GRAZING_SLIDING: "gs",
          CurveKind.ZERO_DRIFT: "zd"}


# ------------------------------------------------------------------ grids
def classify(system, params: dict, drift: str | None = None) -> tuple:
    """(type, error): the orbit type at a point, or the drift direction when ``drift``
    names a mean output; ("?", message) when the simulation fails."""
    try:
        o = periodic_orbit(system, params, FAST)
    except VdbvpError as exc:
        return "?", str(exc)
    if drift is None:
        return o.orbit_type, ""
    v = o.output(drift)
    return ("zero" if abs(v) < 1e-12 else "forward" if v > 0 else "backward"), ""


def _row(args):
    (ref, base_dir), fixed, xn, yn, xs, y, drift = args
    system = system_of(ref, base_dir) if isinstance(ref, str) else ref
    return [classify(system, dict(fixed, **{xn: float(x), yn: float(y)}), drift) for x in xs]


@dataclass
class TypeGrid:
    """Orbit types at cell centres: types[j][i] at (xs[i], ys[j]); failed cells are "?"."""

    xs: np.ndarray
    ys: np.ndarray
    types: np.ndarray
    errors: dict = field(default_factory=dict)     # (i, j) -> message of a "?" cell
    nested: tuple | None = None     # (kx, ky): every k-th cell of a finer grid (see subgrid)


def type_grid(system_ref, fixed: dict, plane, nx: int, ny: int, engine=None,
              drift: str | None = None, base_dir: str | None = None) -> TypeGrid:
    """``system_ref``: a HybridSystem (serial engine only), or a reference that worker
    processes resolve (with ``base_dir`` on the import path: the run file's folder).
    A row of the grid is a task of ``engine`` (default: serial)."""
    ax, ay = plane.x, plane.y
    xs = ax.min + (np.arange(nx) + 0.5) * (ax.max - ax.min) / nx
    ys = ay.min + (np.arange(ny) + 0.5) * (ay.max - ay.min) / ny
    jobs = [((system_ref, base_dir), fixed, ax.name, ay.name, xs, y, drift) for y in ys]
    names = [f"type grid {nx}x{ny}, row {j + 1} ({ay.name} = {y:.6g})" for j, y in enumerate(ys)]
    rows = (engine or SerialEngine()).map(_row, jobs, names=names)
    T = np.array([[t for t, _ in row] for row in rows], dtype=object)
    errors = {(i, j): e for j, row in enumerate(rows) for i, (t, e) in enumerate(row) if t == "?"}
    return TypeGrid(xs, ys, T, errors)


def subgrid(fine: TypeGrid, nx: int, ny: int) -> TypeGrid | None:
    """The nx x ny grid as every k-th cell of ``fine`` (k = its size over n, per axis),
    the cell kept in each block of k its middle one (the lower middle for even k);
    None where n does not divide the fine grid's size. Its cells sit up to a quarter
    of a cell off the centres type_grid would use; they are classified once."""
    kx, ky = len(fine.xs) // nx, len(fine.ys) // ny
    if kx * nx != len(fine.xs) or ky * ny != len(fine.ys) or min(kx, ky) < 1:
        return None
    ii, jj = kx * np.arange(nx) + (kx - 1) // 2, ky * np.arange(ny) + (ky - 1) // 2
    errors = {(a, b): fine.errors[(i, j)] for a, i in enumerate(ii) for b, j in enumerate(jj)
              if (i, j) in fine.errors}
    return TypeGrid(fine.xs[ii], fine.ys[jj], fine.types[np.ix_(jj, ii)], errors, (kx, ky))


@dataclass(frozen=True)
class Bracket:
    a: tuple
    b: tuple
    axis: str
    type_a: str
    type_b: str

    ij_a: tuple = ()                   # grid cells (i, j) of the two ends
    ij_b: tuple = ()

    def as_dict(self) -> dict:
        return {"from": list(map(float, self.a)), "to": list(map(float, self.b)),
                "types": [self.type_a, self.type_b]}

    def region_a(self, labels) -> int:
        return int(labels[self.ij_a[1], self.ij_a[0]])

    def region_b(self, labels) -> int:
        return int(labels[self.ij_b[1], self.ij_b[0]])


def brackets(grid: TypeGrid, periodic_x: bool, unknown: bool = False) -> list:
    """Neighbour pairs of different type; with ``unknown`` the pairs with a "?" cell
    instead (the completeness check counts them as unexplained)."""
    out = []
    T = grid.types
    ny, nx = T.shape
    for j in range(ny):
        for i in range(nx):
            for i2, j2, axis in ((i + 1, j, "x"), (i, j + 1, "y")):
                if (i2 == nx and periodic_x) or i2 >= nx or j2 >= ny:
                    continue              # across the wrap the other side covers it
                a, b = T[j, i], T[j2, i2]
                if a != b and (("?" in (a, b)) == unknown):
                    out.append(Bracket((grid.xs[i], grid.ys[j]), (grid.xs[i2], grid.ys[j2]),
                                       axis, a, b, (i, j), (i2, j2)))
    return out


def crossed(curves: list, br: Bracket, period_x: float | None) -> bool:
    """Does any computed curve (list of (x, y) arrays) cross the bracket segment?"""
    (x1, y1), (x2, y2) = br.a, br.b
    for xy in curves:
        x, y = np.asarray(xy[0], float), np.asarray(xy[1], float)
        # an x bracket meets a step where its y passes y1, a y bracket where its x passes x1
        a, b, at, lo, hi = ((x, y, y1, min(x1, x2), max(x1, x2)) if br.axis == "x" else
                            (y, x, x1, min(y1, y2), max(y1, y2)))
        step = ((b[:-1] - at) * (b[1:] - at) <= 0) & (b[:-1] != b[1:])
        if period_x:
            step &= ~(np.abs(x[1:] - x[:-1]) > period_x / 2)   # the wrap of a periodic x
        a0, a1, b0, b1 = a[:-1][step], a[1:][step], b[:-1][step], b[1:][step]
        c = a0 + (at - b0) * (a1 - a0) / (b1 - b0)
        if np.any((lo <= c) & (c <= hi)):
            return True
    return False


# ------------------------------------------------------------------ discovery
@dataclass
class Separation:
    """The other half of completeness: does the curve separate two different orbits?"""

    samples: int = 0
    separating: int = 0
    trimmed: list = field(default_factory=list)     # (end, points removed)
    equal: list = field(default_factory=list)       # (x, y, type) where both sides agree

    def as_dict(self) -> dict:
        return {"samples": self.samples, "separating": self.separating,
                "trimmed": [{"end": e, "points": n} for e, n in self.trimmed],
                "equal_sides": [{"x": x, "y": y, "type": t} for x, y, t in self.equal]}


@dataclass
class Discovery:
    grid: TypeGrid
    verify: TypeGrid
    curves: list
    failures: list
    unexplained: list
    unclassified: list
    walks_tried: int
    separation: dict                                 # curve name -> Separation
    duplicates: dict = field(default_factory=dict)   # {"dropped": n, "skipped": n}

    def record(self) -> dict:
        v = self.verify
        return {
            "grid": [len(self.grid.xs), len(self.grid.ys)], "verify": [len(v.xs), len(v.ys)],
            "xs": v.xs.tolist(), "ys": v.ys.tolist(), "types": v.types.tolist(),
            "regions": [{"type": t, "cells": c, "x": x, "y": y}
                        for t, c, x, y in regions(v.xs, v.ys, v.types)],
            "areas": region_areas(v.xs, v.ys, v.types), "walks_tried": self.walks_tried,
            "duplicates": self.duplicates,
            "failed_walks": [{"what": f.what, "where": f.where, "error": f.error}
                             for f in self.failures],
            "unexplained": [b.as_dict() for b in self.unexplained],
            "unclassified": [{"x": float(x), "y": float(y), "error": e}
                             for x, y, e in self.unclassified],
            "separation": {n: s.as_dict() for n, s in self.separation.items()}}


ON_CURVE = 2e-3           # box units: a point this close to a curve lies on it


class PlaneGeometry:
    """The run's plane with what discovery needs to measure and name curves in it."""

    def __init__(self, plane, system):
        self.system = system
        self.xn, self.yn = plane.x.name, plane.y.name
        self.bounds = {ax.name: (ax.min, ax.max) for ax in (plane.x, plane.y)}
        var_x = next(v for v in system.parameters if v.name == self.xn)
        self.period_x = getattr(var_x.domain, "period", None)
        self.ix = system.parameter_names.index(self.xn)
        self.iy = system.parameter_names.index(self.yn)
        self.wx = plane.x.max - plane.x.min
        self.wy = plane.y.max - plane.y.min

    def xy(self, curve: Curve) -> tuple:
        P = curve.params()
        x = P[:, self.ix] % self.period_x if self.period_x else P[:, self.ix]
        return x, P[:, self.iy]

    def distance(self, x, y, curve_xy) -> float:
        """Distance from (x, y) to a curve's polyline, in units of the plane's box
        (steps of a curve can be long: its points alone are not enough)."""
        return float(self.distances(np.array([x]), np.array([y]), curve_xy)[0])

    def distances(self, x, y, curve_xy) -> np.ndarray:
        """:meth:`distance` of each point (x[i], y[i]), as one array computation."""
        cx, cy = (np.asarray(c, float) for c in curve_xy)
        dx = cx - np.asarray(x, float)[:, None]
        if self.period_x:
            dx = (dx + self.period_x / 2) % self.period_x - self.period_x / 2
        ax = dx / self.wx                                    # curve relative to the point
        ay = (cy - np.asarray(y, float)[:, None]) / self.wy
        bx, by = np.diff(ax, axis=1), np.diff(ay, axis=1)
        seg2 = bx * bx + by * by
        ok = (seg2 > 0) & (np.abs(bx) < 0.5)               # no segment across the wrap
        lam = np.clip(-(ax[:, :-1] * bx + ay[:, :-1] * by) / np.where(ok, seg2, 1.0), 0.0, 1.0)
        d_seg = np.where(ok, np.hypot(ax[:, :-1] + lam * bx, ay[:, :-1] + lam * by), np.inf)
        d_pts = np.hypot(ax, ay)
        return np.minimum(d_pts.min(axis=1), d_seg.min(axis=1, initial=np.inf))

    def duplicate(self, new, curves, tol: float = ON_CURVE) -> bool:
        """Do most points of ``new`` lie on one curve already found?"""
        return any(np.mean(self.distances(*new, c) < tol) > 0.5 for c in curves)


FINE_ROUNDS = 3            # rounds of walks on the verification grid's unexplained brackets


def discover(cfg, engine=None, on_result=None, done=None, progress=None) -> Discovery:
    """Find every curve of the run's plane (a RunConfig with ``discover``); see the
    module docstring. Grid rows and walks are tasks of ``engine`` (default: serial);
    ``on_result(CurveData)`` is called for each curve kept, ``progress()`` after each
    task. ``done``: curves a resumed run had finished, {name: (x, y)}."""
    engine = engine or SerialEngine()
    d, plane = cfg.discover, PlaneGeometry(cfg.plane, cfg.system)
    drift = _drift_output(cfg.system) if d.kind == "zero_drift" else None
    tick = (lambda *_: progress()) if progress else None  # noqa: E731
    grids = dict(system_ref=cfg.system_ref, fixed=cfg.fixed, plane=cfg.plane, engine=engine,
                 drift=drift, base_dir=cfg.base_dir)
    fine = d.verify or (2 * d.grid[0], 2 * d.grid[1])
    verify = type_grid(nx=fine[0], ny=fine[1], **grids)
    # the coarse grid's cells, where they are cells of the fine grid, are not simulated twice
    grid = subgrid(verify, *d.grid) or type_grid(nx=d.grid[0], ny=d.grid[1], **grids)
    state = _State(plane, d.names, on_result)
    for name, xy in (done or {}).items():
        state.used.add(name)
        state.xys.append(xy)
    periodic = plane.period_x is not None
    walks = _Walks(cfg, plane, drift, engine, state, tick)
    walks.run(brackets(grid, periodic), _round_key(grid, periodic, drift))
    # a region the coarse grid missed (thinner than its cells): walk the fine grid's
    # unexplained brackets too, then check again
    changes = brackets(verify, periodic)
    walks.run(changes, _round_key(verify, periodic, drift), max_rounds=FINE_ROUNDS)
    missing = walks.uncrossed(changes)
    missing += brackets(verify, periodic, unknown=True)
    unclassified = [(verify.xs[i], verify.ys[j], e) for (i, j), e in verify.errors.items()]
    if grid.nested is None:
        unclassified += [(grid.xs[i], grid.ys[j], e) for (i, j), e in grid.errors.items()]
    return Discovery(grid, verify, state.curves, state.failures, missing, unclassified,
                     state.tried, state.separation,
                     {"dropped": state.dropped, "skipped": state.skipped})


class _Walks:
    """Walks of brackets in rounds: per round the first bracket of each key (a pair of
    types, or of regions) not crossed yet by a curve found, walked as engine tasks."""

    def __init__(self, cfg, plane: PlaneGeometry, drift, engine, state, tick):
        self.job, self.plane, self.drift = cfg.portable(), plane, drift
        self.engine, self.state, self.tick = engine, state, tick

    def uncrossed(self, todo: list) -> list:
        return [b for b in todo if not crossed(self.state.xys, b, self.plane.period_x)]

    def run(self, todo: list, key, max_rounds: int | None = None) -> None:
        p = self.plane
        rounds = 0
        while max_rounds is None or rounds < max_rounds:
            rounds += 1
            todo = self.uncrossed(todo)
            batch = _round(todo, key)
            if not batch:
                return
            todo = [b for b in todo if b not in batch]
            jobs = [Walk(self.job, b, self.drift) for b in batch]
            names = [f"walk across {b.type_a}|{b.type_b} at ({p.xn}, {p.yn}) = "
                     f"({b.a[0]:.4g}, {b.a[1]:.4g})" for b in batch]
            located = self.engine.map(locate_bracket, jobs, names, self.tick)
            for res in self._continued(jobs, located, names):
                self.state.take(res)

    def _continued(self, jobs: list, located: list, names: list) -> list:
        """The round's WalkResults, in bracket order. Two brackets may locate one curve:
        in waves, the first located walk of each signature and condition is continued;
        a later one whose point is on a curve kept before or found by an earlier walk
        of the round, in its signature and condition, is skipped (it would be found
        again and dropped with its continuations); the rest wait for the next wave."""
        out = [None if loc.start is not None else WalkResult([], loc.failures, loc.tried)
               for loc in located]
        while None in out:
            wave, systems = [], set()
            for i, loc in enumerate(located):
                if out[i] is not None or loc.system() in systems:
                    continue
                if self._retraced(loc, out[:i]):
                    out[i] = WalkResult([], loc.failures, loc.tried, skipped=1)
                else:
                    systems.add(loc.system())
                    wave.append(i)
            tasks = [(jobs[i], located[i]) for i in wave]
            for i, res in zip(wave, self.engine.map(continue_walk, tasks,
                                                    [names[i] for i in wave], self.tick)):
                out[i] = res
        return out

    def _retraced(self, loc: Locating, earlier: list) -> bool:
        """Is the located point on a curve of its signature and condition, kept before
        this round or found by an earlier walk of it (one curve of a system passes
        through a point)?"""
        found = [(_system(f.data), f.xy_kept) for res in earlier if res is not None
                 for f in res.found]
        return _lies_on(self.plane, *loc.params(self.plane), loc.system(),
                        self.state.known + found)


def _drift_output(system) -> str:
    from ..core.curves import default_output
    return default_output(system)


def _region_labels(grid: TypeGrid, periodic_x: bool) -> np.ndarray:
    """Connected regions of equal type on the grid, labelled 0, 1, ... (a region cut by
    the wrap of a periodic x is one region)."""
    from scipy import ndimage
    T = grid.types
    labels = -np.ones(T.shape, dtype=int)
    n = 0
    for typ in sorted(set(T.ravel())):
        lab, k = ndimage.label(T == typ)
        labels[lab > 0] = lab[lab > 0] - 1 + n
        n += k
    if periodic_x:                                   # join across x = min | x = max
        parent = list(range(n))

        def root(a):
            while parent[a] != a:
                a = parent[a]
            return a
        for j in range(T.shape[0]):
            if T[j, 0] == T[j, -1]:
                a, b = root(labels[j, 0]), root(labels[j, -1])
                parent[max(a, b)] = min(a, b)
        labels = np.vectorize(root)(labels)
    return labels


def _round_key(grid: TypeGrid, periodic_x: bool, drift):
    """What one round walks once: a pair of orbit types, or (zero drift) of regions."""
    if drift is None:
        return lambda b: frozenset((b.type_a, b.type_b))
    labels = _region_labels(grid, periodic_x)
    return lambda b: frozenset((b.region_a(labels), b.region_b(labels)))


def _round(todo: list, key) -> list:
    """The brackets of one round: in order, the first of each ``key``."""
    seen, out = set(), []
    for b in todo:
        if key(b) not in seen:
            seen.add(key(b))
            out.append(b)
    return out


@dataclass(frozen=True)
class Walk:
    """A walk's task: the run (portable), its bracket, the drift output (zero drift)."""

    cfg: object
    bracket: Bracket
    drift: str | None


@dataclass
class Found:
    """A curve a walk found, as data, with what discovery judges it by."""

    data: CurveData
    xy: tuple                  # in the plane as found
    xy_kept: tuple             # after the separation check trimmed its ends
    separation: Separation


@dataclass
class WalkResult:
    found: list                # the walk's curve, then its continuations (signature switch)
    failures: list
    tried: int
    skipped: int = 0           # walks or switches not continued: they would retrace a curve


@dataclass
class _State:
    plane: PlaneGeometry
    names: dict
    on_result: object
    curves: list = field(default_factory=list)       # CurveData, in the order kept
    xys: list = field(default_factory=list)
    failures: list = field(default_factory=list)
    separation: dict = field(default_factory=dict)
    used: set = field(default_factory=set)
    counters: dict = field(default_factory=dict)
    tried: int = 0
    dropped: int = 0                                 # curves found again, not kept
    skipped: int = 0                                 # walks and switches not continued
    known: list = field(default_factory=list)        # ((signature, condition), xy) kept

    def take(self, res: WalkResult) -> None:
        """A walk's result: its curve unless found before, then its continuations."""
        self.tried += res.tried
        self.failures += res.failures
        self.skipped += res.skipped
        if res.found and self.add(res.found[0]):
            first = self.curves[-1].name
            for f in res.found[1:]:
                self.add(f, switched_from=first)
        elif res.found:
            self.dropped += len(res.found) - 1        # the continuations go with it

    def add(self, f: Found, switched_from: str | None = None) -> bool:
        if self.plane.duplicate(f.xy, self.xys):
            self.dropped += 1
            return False                      # found twice: the first copy stays
        name = self._name(f.xy, PREFIX.get(f.data.kind, "c"))
        data = f.data.renamed(name, switched_from)
        self.used.add(name)
        self.separation[name] = f.separation
        self.curves.append(data)
        self.xys.append(f.xy_kept)
        self.known.append((_system(data), f.xy_kept))
        if self.on_result:
            self.on_result(data)
        return True

    def _name(self, xy, prefix: str) -> str:
        """The name of the point a curve passes through (e.g. the paper's cs1), else the
        next free ``<prefix><n>`` that no named point reserves."""
        for name, (x, y) in self.names.items():
            if name not in self.used and self.plane.distance(x, y, xy) < 0.02:
                return name
        while True:
            self.counters[prefix] = self.counters.get(prefix, 0) + 1
            name = f"{prefix}{self.counters[prefix]}"
            if name not in self.used and name not in self.names:
                return name


@dataclass
class Locating:
    """A walk's first stage: the located start (None if no end located), the failures
    before it and the ends tried (the last one gave the start)."""

    start: Start | None
    failures: list
    tried: int

    def params(self, plane: PlaneGeometry) -> tuple:
        return self.start.located.params[plane.xn], self.start.located.params[plane.yn]

    def system(self) -> tuple:
        """What names one curve through the located point: signature and condition."""
        return tuple(self.start.signature), self.start.condition().name


def _system(data: CurveData) -> tuple:
    """(signature, condition name) of a curve found: as Locating.system names it."""
    return tuple(data.record.get("signature", ())), data.record.get("condition")


def _specs(cfg, plane: PlaneGeometry, br: Bracket, drift) -> list:
    """The curve specs of a walk's two ends, in walking order."""
    lo, hi = (br.a[0], br.b[0]) if br.axis == "x" else (br.a[1], br.b[1])
    pad = 0.05 * (hi - lo)
    walks = [(br.a, 1, br.type_a), (br.b, -1, br.type_b)]
    if drift is None:
        # from the simpler orbit: on the other side the extra segment is the one that
        # vanishes on the curve, a degenerate place to continue from
        walks.sort(key=lambda w: len(cfg.system.orbit_types.get(w[2], ())) or 99)
    return [CurveSpec(start=dict(cfg.fixed, **{plane.xn: float(sx), plane.yn: float(sy)}),
                      plane=(plane.xn, plane.yn), locate=plane.xn if br.axis == "x" else plane.yn,
                      direction=direction,
                      kind=CurveKind.ZERO_DRIFT if drift else CurveKind.AUTO,
                      boxes=plane.bounds, locate_box=(lo - pad, hi + pad), output=drift,
                      max_steps=cfg.discover.max_steps or 600)
            for (sx, sy), direction, _ in walks]


def _failure(br: Bracket, plane: PlaneGeometry, spec: CurveSpec, exc) -> Failure:
    return Failure(f"walk across {br.type_a}|{br.type_b}",
                   {plane.xn: spec.start[plane.xn], plane.yn: spec.start[plane.yn]}, str(exc))


def locate_bracket(job: Walk) -> Locating:
    """A task: locate the bifurcation across one bracket (from the simpler orbit first;
    a walk that finds nothing is a failure, then the other end is tried)."""
    cfg = job.cfg.resolved()
    plane = PlaneGeometry(cfg.plane, cfg.system)
    specs = _specs(cfg, plane, job.bracket, job.drift)
    failures = []
    for k, spec in enumerate(specs):
        try:
            return Locating(locate(cfg.system, spec, cfg.numerics), failures, k + 1)
        except VdbvpError as exc:
            failures.append(_failure(job.bracket, plane, spec, exc))
    return Locating(None, failures, len(specs))


def continue_walk(task: tuple) -> WalkResult:
    """A task: (Walk, Locating) -> the walk's curves. Continue the located curve (if
    that fails, the next end is walked as a whole, as before the split), then switch
    past vanished segments; every curve checked and turned into data."""
    job, loc = task
    cfg = job.cfg.resolved()
    plane, br = PlaneGeometry(cfg.plane, cfg.system), job.bracket
    specs = _specs(cfg, plane, br, job.drift)
    failures, tried, curve = list(loc.failures), loc.tried, None
    if loc.start is not None:
        try:
            curve = continue_located(cfg.system, loc.start, cfg.numerics)
        except VdbvpError as exc:
            failures.append(_failure(br, plane, specs[tried - 1], exc))
    for spec in specs[tried:]:
        if curve is not None:
            break
        tried += 1
        try:
            curve = continue_curve(cfg.system, spec, cfg.numerics)
        except VdbvpError as exc:
            failures.append(_failure(br, plane, spec, exc))
    if curve is None:
        return WalkResult([], failures, tried)
    found = [_found(curve, cfg, plane, job.drift)]
    skipped = []                  # junctions whose switch would retrace a curve
    for nxt in switch_at_vanishing(curve, cfg.numerics, skip=_retraces(plane, curve, skipped)):
        if isinstance(nxt, Failure):
            failures.append(nxt)
        else:
            found.append(_found(nxt, cfg, plane, job.drift))
    return WalkResult(found, failures, tried, len(skipped))


def walk_bracket(job: Walk) -> WalkResult:
    """Both stages of a walk in one (what a round does, without its skips)."""
    return continue_walk((job, locate_bracket(job)))


def _retraces(plane: PlaneGeometry, curve: Curve, skipped: list):
    """``skip`` for switch_at_vanishing: is the junction on a curve this walk continued
    (``curve`` or a switch before), in the signature and condition the switch would
    have? Then the switch would walk that curve again (one system has one curve through
    a point; a curve of another system may cross it, as at the junction itself).
    Skipped junctions are appended to ``skipped``."""
    def skip(signature, condition, params, switched) -> bool:
        walked = [((tuple(c.signature), c.condition.name), plane.xy(c))
                  for c in [curve, *switched]]
        on = _lies_on(plane, params[plane.xn], params[plane.yn],
                      (tuple(signature), condition.name), walked)
        if on:
            skipped.append(params)
        return on
    return skip


def _lies_on(plane: PlaneGeometry, x: float, y: float, system: tuple, curves: list) -> bool:
    """Is (x, y) on one of ``curves`` ((system, xy) pairs) of the same ``system``
    (signature, condition name)? One curve of a system passes through a point."""
    return any(s == system and plane.distance(x, y, xy) < ON_CURVE for s, xy in curves)


def _found(curve: Curve, cfg, plane: PlaneGeometry, drift) -> Found:
    xy = plane.xy(curve)
    sep = check_separation(curve, cfg.system, cfg.fixed, plane, drift)   # may trim the ends
    return Found(curve_data(curve), xy, plane.xy(curve), sep)


# ------------------------------------------------------- separation (check 2)
def check_separation(curve: Curve, system, fixed: dict, plane: PlaneGeometry, drift,
                     samples: int = 8, delta: float = 3e-3) -> Separation:
    """Classify both sides of the curve at sample points (offset ``delta`` of the box
    along the normal); trim an end whose samples do not separate two orbit types."""
    x, y = plane.xy(curve)
    n = len(x)
    sep = Separation()
    if n < 5:
        return sep
    idx = np.unique(np.linspace(1, n - 2, min(samples, n - 2)).round().astype(int))
    ok = {}
    for k in idx:
        ok[int(k)] = _separates(curve, system, fixed, plane, drift, x, y, int(k), delta, sep)
    sep.samples, sep.separating = len(ok), sum(ok.values())
    good = [k for k, v in ok.items() if v]
    if good and len(good) < len(ok):
        _trim(curve, sep, min(good), max(good), ok)
    return sep


def _separates(curve, system, fixed, plane: PlaneGeometry, drift, x, y, k, delta, sep) -> bool:
    dx = np.array([x[k + 1] - x[k - 1], y[k + 1] - y[k - 1]]) / [plane.wx, plane.wy]
    if plane.period_x and abs(x[k + 1] - x[k - 1]) > plane.period_x / 2:
        return True                      # across the wrap: no normal here, not judged
    nrm = np.array([-dx[1], dx[0]]) / (np.hypot(*dx) or 1.0) * delta
    sides = []
    for s in (-1, 1):
        px = x[k] + s * nrm[0] * plane.wx
        py = y[k] + s * nrm[1] * plane.wy
        pt = dict(fixed, **{plane.xn: float(px), plane.yn: float(py)})
        sides.append(classify(system, pt, drift)[0])
    if sides[0] == sides[1] and "?" not in sides:
        sep.equal.append((float(x[k]), float(y[k]), sides[0]))
        return False
    return True


def _trim(curve: Curve, sep: Separation, first: int, last: int, ok: dict) -> None:
    """Cut the branch to the samples that separate (ends only; interior gaps are reported)."""
    bad_lo = [k for k, v in ok.items() if not v and k < first]
    bad_hi = [k for k, v in ok.items() if not v and k > last]
    br = curve.branch
    lo = max(bad_lo) + 1 if bad_lo else 0
    hi = min(bad_hi) - 1 if bad_hi else len(br.points) - 1
    if bad_lo:
        sep.trimmed.append(("start", lo))
    if bad_hi:
        sep.trimmed.append(("end", len(br.points) - 1 - hi))
    keep = [sp for sp in br.special_points if lo <= sp.index <= hi]
    br.points = br.points[lo: hi + 1]
    br.special_points = [sp.shifted(-lo) for sp in keep]
    for end, at in (("start", 0), ("end", len(br.points) - 1)):
        if any(e == end for e, _ in sep.trimmed):
            br.special_points.append(SpecialPoint(
                PointKind.EP, at, LocateStatus.NOT_CONVERGED, float("nan"),
                what="trimmed: beyond here the curve does not separate two orbit types",
                terminal=True))
    br.special_points.sort(key=lambda sp: sp.index)


# ------------------------------------------------------------------ regions
def regions(xs, ys, T) -> list:
    """Connected regions of equal type: [(type, cells, x, y)], with (x, y) the cell
    deepest inside the region (a band's centroid can lie in another region)."""
    from scipy import ndimage
    out = []
    for typ in sorted(set(T.ravel())):
        lab, n = ndimage.label(T == typ)
        for k in range(1, n + 1):
            mask = lab == k
            depth = ndimage.distance_transform_edt(np.pad(mask, 1))[1:-1, 1:-1]
            j, i = np.unravel_index(np.argmax(depth), mask.shape)
            out.append((typ, int(mask.sum()), float(xs[i]), float(ys[j])))
    return out


def region_areas(xs, ys, T) -> dict:
    """Area of each orbit type on the grid (in parameter units)."""
    cell = (xs[1] - xs[0]) * (ys[1] - ys[0]) if len(xs) > 1 and len(ys) > 1 else 0.0
    types, counts = np.unique(T.astype(str), return_counts=True)
    return {str(t): float(c * cell) for t, c in zip(types, counts)}
