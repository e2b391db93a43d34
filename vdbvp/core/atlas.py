"""One-dimensional solution manifolds F(u) = 0, u in R^(n+1): a COCO-like atlas.

The atlas knows nothing about orbits. It takes a :class:`Manifold` (CasADi
expressions for F, the coordinates to report, monitors) and strategy objects:
a :class:`~vdbvp.core.correctors.Corrector` and an
:class:`~vdbvp.core.locators.EventLocator`. :meth:`Atlas.run` is the
algorithm: predict along the tangent, correct, and between each pair of
points look for special points (a box face, a monitor changing sign, a fold
of a reported coordinate); locate each, stop at a terminal one.

Step length is measured in the manifold's weighted norm (``Manifold.weights``):
a discretised orbit weighs its mesh values by the mesh, so that refining the
mesh does not shorten the steps in the parameters.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np

from ..errors import VdbvpError
from .correctors import ArclengthSystem, Corrector, CorrectorError, corrector
from .locators import EventLocator, IllinoisLocator, Located
from .results import Branch, LocateStatus, Point, PointKind, SpecialPoint, Stop, StopReason


@dataclass(frozen=True)
class AtlasOptions:
    """Step control; every field maps onto a YAML key of a run's ``atlas`` block."""

    h0: float = 0.02
    h_min: float = 1e-5
    h_max: float = 0.1
    h_grow: float = 1.5
    max_steps: int = 2000
    angle_max: float = 0.2          # radians between successive tangents
    fast_iterations: int = 3        # corrector iterations at or below which h grows
    locate_tol: float = 1e-10
    residual_tol: float = 1e-9

    def __post_init__(self):
        if not 0 < self.h_min <= self.h0 <= self.h_max:
            raise VdbvpError("atlas: need 0 < h_min <= h0 <= h_max "
                             f"(got h_min={self.h_min}, h0={self.h0}, h_max={self.h_max})")
        if not self.h_grow >= 1:
            raise VdbvpError(f"atlas: h_grow = {self.h_grow} must be >= 1 (it multiplies the "
                             "step after an easy one)")
        if not 1 <= self.max_steps <= 1_000_000:
            raise VdbvpError(f"atlas: max_steps = {self.max_steps} must be in 1..1000000")
        if not (0 < self.angle_max < math.pi and self.locate_tol > 0 and self.residual_tol > 0):
            raise VdbvpError("atlas: angle_max must be in (0, pi), locate_tol and residual_tol > 0")


@dataclass
class Monitor:
    """A scalar along the branch; a sign change of ``fn(u) - value`` is a special point.

    ``vector`` = (g, i) says that fn(u) is g(u)[i] for a vector function g that
    several monitors share (one call gives all their values at a new point; the
    atlas calls each such g once per point). ``fn`` stays what locates the point.
    """

    name: str
    fn: Callable                    # u -> float
    kind: PointKind
    terminal: bool = False
    value: float = 0.0
    grace: int = 0                  # steps before its sign changes count (it starts at 0)
    source: object = None           # typed origin (a MarginKey, an output name, ...)
    vector: tuple | None = None     # (u -> sequence of floats, index), shared


@dataclass
class Manifold:
    """F(u) = 0 with n equations in n+1 unknowns, plus named coordinates of u."""

    u: ca.SX
    F: ca.SX
    coords: dict                    # name -> index in u (reported parameters)
    boxes: dict = field(default_factory=dict)      # name -> (lo, hi)
    periodic: dict = field(default_factory=dict)   # name -> period
    monitors: list = field(default_factory=list)
    describe: Callable | None = None                # index -> equation name
    weights: np.ndarray | None = None               # of the arclength norm (default: ones)
    # (q, values): symbols of F held at values (F is continued at q = values); manifolds
    # that differ only in them share the symbolic Jacobian
    constants: tuple | None = None


@dataclass
class _Crossing:
    """A sign change between two points: what it is and its event function."""

    kind: PointKind
    terminal: bool
    fn: Callable
    what: str
    source: object = None


class Atlas:
    """Continuation of a :class:`Manifold`; build once, :meth:`run` many times."""

    def __init__(self, manifold: Manifold, options: AtlasOptions = AtlasOptions(),
                 corrector_: "Corrector | str | None" = None,
                 locator: EventLocator | None = None):
        self.m, self.opt = manifold, options
        self.corrector = corrector(corrector_)
        self.system = ArclengthSystem(manifold, self.corrector.native)
        self.N = self.system.N
        self.locator = locator or IllinoisLocator()

    # ---- pieces
    def correct(self, u_pred: np.ndarray, t: np.ndarray):
        return self.corrector.correct(self.system, u_pred, t, self.opt.residual_tol)

    def tangent(self, u, t_prev, reuse: bool = False) -> np.ndarray:
        return self.system.tangent(u, t_prev, reuse)

    def initial(self, u0: np.ndarray, direction: np.ndarray) -> Point:
        """Correct a start point with the tangent nearest ``direction``."""
        t = self.tangent(u0, direction)
        u, it = self.correct(u0, t)
        t = self.tangent(u, t)
        if t @ direction < 0:
            t = -t
        return Point(u, t, 0.0, iterations=it)

    def coord(self, u: np.ndarray, name: str) -> float:
        return float(u[self.m.coords[name]])

    def _step(self, cur: Point, h: float) -> tuple:
        """Predictor and corrector: the next point and the angle between tangents."""
        u, it = self.correct(cur.u + h * cur.t, cur.t)
        t = self.tangent(u, cur.t, reuse=True)
        angle = math.acos(max(-1.0, min(1.0, float(t @ (self.system.weights * cur.t)))))
        if angle > self.opt.angle_max and h > self.opt.h_min:
            raise CorrectorError(f"angle {angle:.3f} between tangents is too large")
        return Point(u, t, cur.s + h, iterations=it, h=h), angle

    # ---- the run
    def run(self, start: Point, progress=None) -> Branch:
        """Continue from ``start`` along its tangent until a stop (see StopReason)."""
        opt, t0 = self.opt, time.perf_counter()
        points = [start]
        specials = [SpecialPoint(PointKind.EP, 0, LocateStatus.EXACT, 0.0, what="start")]
        watch = _Watch(self.m, start)
        h, cur, stop = opt.h0, start, Stop(StopReason.MAX_STEPS)
        for step in range(opt.max_steps):
            t_step = time.perf_counter()
            try:
                new, angle = self._step(cur, h)
            except CorrectorError as exc:
                if h > opt.h_min:
                    h = max(opt.h_min, h / 2)
                    continue
                specials.append(SpecialPoint(PointKind.MX, len(points) - 1, LocateStatus.EXACT,
                                             0.0, what=str(exc), terminal=True))
                stop = Stop(StopReason.CORRECTOR_FAILED, str(exc))
                break
            crossings = watch.crossings(step, cur, new, self)
            ended = crossings and self._special_points(crossings, cur, h, points, specials)
            if ended:
                stop = ended
                break
            new.seconds = time.perf_counter() - t_step      # predictor to monitors, all in
            points.append(new)
            watch.advance(new)
            cur = new
            if progress:
                progress(step, new)
            if self._closed(start, new, len(points)):
                points.append(Point(start.u.copy(), start.t.copy(), new.s, h=new.h))
                specials.append(SpecialPoint(PointKind.EP, len(points) - 1, LocateStatus.EXACT,
                                             0.0, what="closed loop", terminal=True))
                stop = Stop(StopReason.CLOSED, "the curve closed on itself")
                break
            if new.iterations <= opt.fast_iterations and angle < opt.angle_max / 2:
                h = min(opt.h_max, h * opt.h_grow)
        if stop.reason is StopReason.MAX_STEPS:
            specials.append(SpecialPoint(PointKind.EP, len(points) - 1, LocateStatus.EXACT, 0.0,
                                         what="max_steps", terminal=True))
        return Branch(points, specials, (stop,), time.perf_counter() - t0, opt)

    def _special_points(self, crossings: list, cur: Point, h: float, points: list,
                        specials: list) -> Stop | None:
        """Locate every crossing between cur and cur + h and take them in arclength order:
        the earliest terminal one ends the run (those beyond it are past the end)."""
        found = [(c, self._locate(cur, h, c)) for c in crossings]
        found.sort(key=lambda f: (f[1].s if f[1].status is LocateStatus.LOCATED else 0.0,
                                  not f[0].terminal))
        for c, loc in found:
            if loc.status is not LocateStatus.LOCATED:
                # reported at the last point before it, with its bracket; a terminal one
                # ends the branch there rather than let it run past
                specials.append(SpecialPoint(c.kind, len(points) - 1, loc.status,
                                             abs(loc.value),
                                             tuple(cur.s + b for b in loc.bracket), c.what,
                                             c.terminal, c.source))
                if c.terminal:
                    return Stop(StopReason.LOCATE_FAILED, f"{c.kind.name}: {c.what}")
                continue
            points.append(Point(loc.u, self.tangent(loc.u, cur.t), cur.s + loc.s, h=loc.s))
            specials.append(SpecialPoint(c.kind, len(points) - 1, loc.status, abs(loc.value),
                                         tuple(cur.s + b for b in loc.bracket), c.what,
                                         c.terminal, c.source))
            if c.terminal:
                self._coinciding(found, c, loc, len(points) - 1, cur, specials)
                reason = StopReason.BOX if c.kind is PointKind.EP else StopReason.TERMINAL
                return Stop(reason, f"{c.kind.name}: {c.what}")
        return None

    def _coinciding(self, found, first, loc0, index, cur, specials) -> None:
        """Other terminal events located at the same point as the one that ends the run
        (a codimension-two meeting, e.g. a segment vanishing on a crossing curve)."""
        tol = 1e-8 * (1.0 + abs(loc0.s))
        for c, loc in found:
            if c is not first and c.terminal and loc.status is LocateStatus.LOCATED \
                    and abs(loc.s - loc0.s) <= tol:
                specials.append(SpecialPoint(c.kind, index, loc.status, abs(loc.value),
                                             tuple(cur.s + b for b in loc.bracket), c.what,
                                             True, c.source))

    def _locate(self, cur: Point, h: float, c: _Crossing):
        """Where c's event function vanishes between cur (s = 0) and s = h."""
        def correct_at(s):
            return self.correct(cur.u + s * cur.t, cur.t)[0]
        fa = c.fn(cur.u)
        try:
            ub = correct_at(h)
        except CorrectorError:
            return Located(0.0, None, fa, LocateStatus.FAILED, (0.0, h))
        return self.locator.locate(correct_at, c.fn, 0.0, fa, h, ub, c.fn(ub),
                                   self.opt.locate_tol)

    def _closed(self, start: Point, p: Point, n: int) -> bool:
        """Back at the start (periodic coordinates taken modulo their period)?"""
        if n < 8 or not self.m.periodic:
            return False
        w, tol = self.system.weights, 0.5 * p.h
        wrapped = []
        for name, per in self.m.periodic.items():
            i = self.m.coords[name]
            d = (p.u[i] - start.u[i] + per / 2) % per - per / 2
            if w[i] * d * d >= tol * tol:      # one coordinate is enough to be far
                return False
            wrapped.append((i, d))
        du = p.u - start.u
        for i, d in wrapped:
            du[i] = d
        return self.system.norm(du) < tol


class _Watch:
    """Monitor values and tangent signs at the last point, to find sign changes.

    Each monitor is evaluated once per point: the values found for a new point
    become the last point's when the atlas accepts it.
    """

    def __init__(self, m: Manifold, start: Point):
        self.m = m
        self.coords = list(m.coords.items())
        self._pending = None
        self.advance(start)

    def _values(self, u) -> list:
        shared = {}                                # one call per shared vector function
        out = []
        for mo in self.m.monitors:
            if mo.vector is None:
                out.append(float(mo.fn(u) - mo.value))
                continue
            g, i = mo.vector
            vals = shared.get(id(g))
            if vals is None:
                vals = shared[id(g)] = g(u)
            out.append(float(vals[i]) - mo.value)
        return out

    def advance(self, p: Point) -> None:
        pending, self._pending = self._pending, None
        self.values = pending[1] if pending and pending[0] is p.u else self._values(p.u)
        self.signs = [p.t[i] for _, i in self.coords]

    def crossings(self, step: int, cur: Point, new: Point, atlas: Atlas) -> list:
        out = []
        face = _outside(self.m, new.u)
        if face:                           # monitors may not be defined outside the box
            name, lo, hi = face
            return [_Crossing(PointKind.EP, True, lambda u: min(u[self.m.coords[name]] - lo,
                                                               hi - u[self.m.coords[name]]),
                              f"{name} left [{lo:g}, {hi:g}]", name)]
        values = self._values(new.u)
        self._pending = (new.u, values)
        for mo, v, v0 in zip(self.m.monitors, values, self.values):
            # a sign change between finite values (plain floats: this runs every step)
            if v0 != 0 and (v == 0 or (v > 0) != (v0 > 0)) and step >= mo.grace \
                    and math.isfinite(v) and math.isfinite(v0):
                out.append(_Crossing(mo.kind, mo.terminal,
                                     lambda u, mo=mo: mo.fn(u) - mo.value, mo.name, mo.source))
        for (k, i), a in zip(self.coords, self.signs):
            b = new.t[i]
            # a coordinate constant along the branch (|t_i| ~ rounding) has no fold
            if a * b < 0 and max(abs(a), abs(b)) > 1e-8:
                out.append(_Crossing(PointKind.FP, False,
                                     lambda u, i=i: atlas.tangent(u, cur.t)[i], k, k))
        return out


def _outside(m: Manifold, u) -> tuple | None:
    for name, (lo, hi) in m.boxes.items():
        x = float(u[m.coords[name]])
        if x < lo or x > hi:
            return name, lo, hi
    return None
