"""Two-parameter curves of sliding bifurcations (and zero drift), with their guards.

The one guarded route from a parameter point to a curve, shared by the YAML
runner, discovery and the Python API:

1. simulate at the start point; its cyclic signature is the BVP's;
2. continue in one parameter (``locate``) until the first admissibility margin
   (or, for zero drift, the output) crosses zero: that names the bifurcation;
3. turn that zero into a condition, free the second plane parameter and
   continue both ways. Every margin but the one the condition holds is
   watched (those zero at the start after a grace of two steps), and a
   crossing/switching curve stops where it turns into the other kind (C2).

:func:`switch_at_vanishing` continues a curve past an end where a segment's
duration vanished, in the shorter signature (the junction labelled C2).
"""

from __future__ import annotations

import enum
import time
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from ..errors import VdbvpError
from .admissibility import MarginKind
from .atlas import AtlasOptions
from .bvp import SignatureProblem, discretize
from .collocation import Collocation
from .compiled import CompileOptions
from .conditions import (Condition, adding_sliding, crossing_sliding, grazing_sliding,
                         switching_sliding, zero_drift)
from .continuation import Continuation
from .model import HybridSystem, Periodic
from .results import Branch, PointKind, StopReason
from .simulate import SimOptions, periodic_orbit
from .stability import stability_for


class CurveError(VdbvpError):
    """No curve of the asked kind from this start; the message says what to move."""


class CurveKind(enum.Enum):
    AUTO = "auto"
    CROSSING_SLIDING = "crossing_sliding"
    SWITCHING_SLIDING = "switching_sliding"
    ADDING_SLIDING = "adding_sliding"
    GRAZING_SLIDING = "grazing_sliding"
    ZERO_DRIFT = "zero_drift"


_SLIDING = {PointKind.CS: (CurveKind.CROSSING_SLIDING, CurveKind.SWITCHING_SLIDING),
            PointKind.AS: (CurveKind.ADDING_SLIDING,), PointKind.GS: (CurveKind.GRAZING_SLIDING,)}


@dataclass(frozen=True)
class Numerics:
    """Discretisation and continuation settings with their strategy objects."""

    collocation: Collocation = Collocation(adapt=False)
    atlas: AtlasOptions = AtlasOptions()
    corrector: object = None          # a Corrector or its name; None: IPOPT
    locator: object = None            # an EventLocator; None: Illinois regula falsi
    # the start orbit's simulation; its quiet steps in C (the same orbit to the bit,
    # ~2x faster; a mode's C loop is built once per machine, ~0.3 s)
    simulation: SimOptions = SimOptions(native=CompileOptions(functions=True))


@dataclass(frozen=True)
class CurveSpec:
    """Where a curve starts: a full parameter point, the plane (x, y), the
    parameter to walk in and its direction (+1 or -1), the kind wanted."""

    start: dict
    plane: tuple
    locate: str
    direction: int = 1
    kind: CurveKind = CurveKind.AUTO
    boxes: dict = field(default_factory=dict)     # plane parameter -> (lo, hi)
    locate_box: tuple | None = None               # (lo, hi) of the walk (discovery)
    output: str | None = None                     # zero drift: the output (default: first mean)
    user_values: dict = field(default_factory=dict)
    stop_on_inadmissible: bool = True
    max_steps: int | None = None


@dataclass
class Located:
    """The end of the one-parameter walk: where, what, and the walk's own branch."""

    params: dict
    kind: PointKind | None
    walk: Branch


@dataclass
class Curve:
    kind: CurveKind
    condition: Condition
    continuation: Continuation
    branch: Branch
    signature: list
    located: Located
    spec: CurveSpec
    wall_time: float = 0.0
    switched_from: object = None       # the Curve this one continues (signature switch)
    name: str = ""

    def params(self) -> np.ndarray:
        """Parameters at every point (rows, in the system's parameter order)."""
        c = self.continuation
        return np.array([c.params_of(p.u) for p in self.branch.points])

    def output(self, name: str) -> np.ndarray:
        return np.array([self.continuation.output(name, p.u) for p in self.branch.points])


def default_output(system: HybridSystem) -> str:
    means = [o.name for o in system.outputs.values() if o.reduce == "mean"]
    if not means:
        raise CurveError(f"{system.name} declares no mean output for a zero-drift curve")
    return means[0]


def plane_boxes(system: HybridSystem, bounds: dict) -> dict:
    """Bounds for the non-periodic parameters among ``bounds`` (periodic ones wrap)."""
    per = {v.name for v in system.parameters if isinstance(v.domain, Periodic)}
    return {k: tuple(b) for k, b in bounds.items() if k not in per}


def continue_curve(system: HybridSystem, spec: CurveSpec, numerics: Numerics = Numerics(),
                   progress=None) -> Curve:
    """Locate the bifurcation from ``spec.start`` and continue its curve both ways."""
    return continue_located(system, locate(system, spec, numerics, progress), numerics, progress)


@dataclass
class Start:
    """A located bifurcation, ready for :func:`continue_located`. Plain data (the
    condition as its recipe), so that a task can return it: discovery decides which
    located curves are worth continuing."""

    spec: CurveSpec
    signature: list            # of the start orbit: the curve's BVP
    kind: CurveKind
    recipe: tuple              # (condition kind, its arguments): see _remade
    w0: np.ndarray             # the located point's unknowns of the curve's BVP
    located: Located
    seconds: float             # wall time of the locate

    def condition(self) -> Condition:
        return _remade(self.recipe)


def locate(system: HybridSystem, spec: CurveSpec, numerics: Numerics = Numerics(),
           progress=None) -> Start:
    """Steps 1-2 of the module docstring: simulate, walk in ``spec.locate`` to the
    first vanishing margin, and name the condition there."""
    t0 = time.perf_counter()
    orbit = periodic_orbit(system, spec.start, numerics.simulation)
    problem = SignatureProblem.for_orbit(orbit)
    one, sol, located = _walk(system, problem, orbit, spec, numerics, progress)
    kind, cond, split = _condition(one, located, spec)
    hit = located.walk.points[located.walk.special_points[-1].index]
    w0 = _start_vector(one, problem, cond, numerics, hit, split)
    return Start(spec, list(problem.signature), kind, _recipe(cond), w0, located,
                 time.perf_counter() - t0)


def continue_located(system: HybridSystem, start: Start, numerics: Numerics = Numerics(),
                     progress=None) -> Curve:
    """Step 3: continue a located curve both ways from its start."""
    t0 = time.perf_counter()
    spec, cond, located = start.spec, start.condition(), start.located
    problem = SignatureProblem(system, start.signature)
    opts = numerics.atlas if not spec.max_steps else replace(numerics.atlas,
                                                             max_steps=spec.max_steps)
    two = Continuation(problem, list(spec.plane), _fixed(spec.start, spec.plane), [cond],
                       numerics.collocation, opts, plane_boxes(system, spec.boxes),
                       stop_on_inadmissible=spec.stop_on_inadmissible,
                       corrector=numerics.corrector, locator=numerics.locator)
    _guard(two, two.u_of(start.w0, located.params), cond)
    _watch_user_values(two, spec)
    halves = [two.run(two.start(start.w0, located.params, {spec.plane[0]: d}), progress)
              for d in (-1, +1)]
    return Curve(start.kind, cond, two, Branch.join(*halves), problem.signature, located, spec,
                 start.seconds + time.perf_counter() - t0)


_MAKERS = {"crossing_sliding": crossing_sliding, "switching_sliding": switching_sliding,
           "adding_sliding": adding_sliding, "grazing_sliding": grazing_sliding,
           "zero_drift": zero_drift}


def _recipe(cond: Condition) -> tuple:
    """What rebuilds ``cond`` (its build function is a closure, not data)."""
    if cond.kind == "zero_drift":
        return cond.kind, cond.output
    at = () if cond.at == "inside" else (cond.at,)
    return (cond.kind, cond.segment, cond.event, *at)


def _remade(recipe: tuple) -> Condition:
    return _MAKERS[recipe[0]](*recipe[1:])


def _fixed(params: dict, free) -> dict:
    return {k: v for k, v in params.items() if k not in free}


def _walk(system, problem, orbit, spec: CurveSpec, numerics: Numerics, progress):
    """Continue in ``spec.locate`` from the start until the first terminal special point."""
    lp = spec.locate
    boxes = {lp: tuple(spec.locate_box)} if spec.locate_box else plane_boxes(system, spec.boxes)
    boxes = {k: b for k, b in boxes.items() if k == lp}
    one = Continuation(problem, [lp], _fixed(spec.start, [lp]), [], numerics.collocation,
                       numerics.atlas, boxes, corrector=numerics.corrector,
                       locator=numerics.locator)
    sol = one.bvp.solve(spec.start, orbit)
    u0 = one.u_of(sol.w, spec.start)
    one.watch_margins(u0)
    if spec.kind is CurveKind.ZERO_DRIFT:
        out = spec.output or default_output(system)
        one.watch(f"{out} = 0", lambda u: one.output(out, u), PointKind.UZ, 0.0,
                  terminal=True, source=out)
    walk = one.run(one.start(sol.w, spec.start, {lp: spec.direction}), progress=progress)
    last = walk.special_points[-1]
    where = one.param_dict(walk.points[last.index].u)
    ok = walk.stops[0].reason is StopReason.TERMINAL and (
        last.kind is PointKind.UZ if spec.kind is CurveKind.ZERO_DRIFT else
        last.kind in _SLIDING and (spec.kind is CurveKind.AUTO or spec.kind in _SLIDING[last.kind]))
    if not ok:
        raise CurveError(f"the one-parameter run in {lp} from {spec.start} found no "
                         f"{spec.kind.value} point; it stopped with '{walk.stops[0]}' at "
                         f"{where}. Move the start or the direction.")
    return one, sol, Located(where, last.kind, walk)


def _condition(one: Continuation, located: Located, spec: CurveSpec):
    """Turn the margin that vanished at the walk's end into a bifurcation condition.

    Returns (kind, condition, split) with split = (0-based segment, cut time) or None.
    """
    sysm = one.problem.system
    if spec.kind is CurveKind.ZERO_DRIFT:
        return CurveKind.ZERO_DRIFT, zero_drift(spec.output or default_output(sysm)), None
    sp = located.walk.special_points[-1]
    hit = located.walk.points[sp.index]
    key = sp.source
    margin = one.margins(hit.u)[key]
    mode = one.mode_of(key.segment)
    if key.kind is MarginKind.INSIDE:
        expr = sysm.inside[mode][key.label]
        make = adding_sliding if mode in sysm.sliding else grazing_sliding
        cond = make(key.segment, sysm.event_matching(expr))
        return CurveKind(cond.kind), cond, (key.segment - 1, margin.t)
    # a guard at the end of segment k: the crossing is at the start of the next one
    orbit = one.solution(hit.u).to_orbit(anchored=False)
    nxt = key.segment % len(one.problem.triplets) + 1
    seg = orbit.segments[nxt - 1]
    p = one.params_of(hit.u)
    y = seg.states(seg.t_start)[: len(sysm.states)]
    num = sysm.numeric()
    own = orbit.segments[key.segment - 1].event
    _, ev = min((abs(float(np.asarray(num.event[e](y, p)).ravel()[0])), e)
                for e in sysm.events if e != own)
    found = (CurveKind.SWITCHING_SLIDING if entrance_rate(sysm, ev, seg.mode, y, p) > 0
             else CurveKind.CROSSING_SLIDING)
    if spec.kind not in (CurveKind.AUTO, found):
        raise CurveError(f"the walk located a {found.value.replace('_', '-')} point ({key}, "
                         f"where {ev} = 0 at the start of segment {nxt}), not "
                         f"{spec.kind.value}; set kind: {found.value} or move the start")
    make = crossing_sliding if found is CurveKind.CROSSING_SLIDING else switching_sliding
    return found, make(nxt, ev, "start"), None


def entrance_rate(sysm, event: str, mode: str, y, p) -> float:
    """d/dt of the sliding region's inside condition bounded by ``event`` along
    ``mode``: > 0 where the orbit meets the boundary at an entrance of the stick
    region (switching-sliding), < 0 at an exit (crossing-sliding)."""
    side = sysm.sliding_side(event)
    sign = side[1] if side else 1
    return sign * float(sysm.numeric().event_rate(event, mode)(y, p))


def _guard(two: Continuation, u0: np.ndarray, cond: Condition, grace: int = 2) -> None:
    """Watch every margin but the held ones and the stability test functions (ST, PD,
    NS); a crossing/switching curve also watches the entrance rate, whose zero is
    where it turns into the other kind (C2)."""
    two.watch_margins(u0, grace=grace, exclude=cond.held_margins(two.problem))
    stability_for(two).watch()
    if cond.kind not in ("crossing_sliding", "switching_sliding"):
        return
    sysm, bvp = two.problem.system, two.bvp
    piece = two.problem.piece_index(cond.segment - 1)
    mode = two.problem.pieces[piece][0].mode
    side = sysm.sliding_side(cond.event)
    rate = (side[1] if side else 1) * ca.jtimes(sysm.events[cond.event], sysm.y,
                                                sysm.modes[mode])
    f = two.function_of_u("rate", ca.substitute(rate, sysm.y, bvp.start_expr(piece)))
    two.watch(f"d{cond.event}/dt at the start of segment {cond.segment}", f, PointKind.C2,
              terminal=True, source=cond)


def _watch_user_values(two: Continuation, spec: CurveSpec) -> None:
    sysm = two.problem.system
    for name, values in spec.user_values.items():
        if name in sysm.outputs:
            fn = (lambda u, name=name: two.output(name, u))
        else:
            fn = (lambda u, i=two.manifold.coords[name]: float(u[i]))
        for v in values:
            two.watch(f"{name} = {v:g}", fn, PointKind.UZ, v, source=name)


def _start_vector(one: Continuation, problem, cond: Condition, numerics: Numerics, hit,
                  split) -> np.ndarray:
    """The walk's end as unknowns of the curve's BVP (cut in two where split)."""
    if split is None:
        return hit.u[: one.bvp.nw].copy()
    orbit = one.solution(hit.u).to_orbit(anchored=False)
    k, t = split
    pieces = []
    for i, s in enumerate(orbit.segments):
        cuts = [(s.t_start, t), (t, s.t_end)] if i == k else [(s.t_start, s.t_end)]
        pieces += [(lambda tau, s=s, a=a, b=b: s.states(a + tau * (b - a)), b - a)
                   for a, b in cuts]
    # the BVP the curve's Continuation makes (equal problems share one, see discretize)
    cut = SignatureProblem(problem.system, problem.signature,
                           sorted(set(problem.splits) | set(cond.splits)))
    return discretize(cut, numerics.collocation).pack(pieces)


@dataclass
class Failure:
    """A walk or a switch that found nothing: reported, never dropped."""

    what: str
    where: dict
    error: str


def switch_at_vanishing(curve: Curve, numerics: Numerics = Numerics(), progress=None,
                        drop_tol: float = 1e-6, skip=None) -> list:
    """Curves (or Failures) continuing ``curve`` past each end where a segment's
    duration vanished: restarted without that segment, the same condition
    re-indexed, the direction whose orbit stays admissible kept; their first
    point is the codimension-two junction (C2).

    ``skip(signature, condition, params, switched)``, if given, is asked before each
    switch with the system it would continue, the junction's parameters and the
    curves switched so far; True leaves that end out (the caller accounts for it)."""
    cond, two = curve.condition, curve.continuation
    if two.problem.splits or cond.kind not in ("crossing_sliding", "switching_sliding",
                                               "zero_drift"):
        return []
    out, br = [], curve.branch
    for at in (0, len(br.points) - 1):
        if PointKind.SV not in br.kinds_at(at):
            continue                      # that end is a box face, a C2, ...: no switch
        sol = two.solution(br.points[at].u)
        d = int(np.argmin(sol.durations))
        if sol.durations[d] > drop_tol or len(two.problem.signature) < 3:
            continue
        if cond.segment is not None and cond.segment - 1 == d:
            continue                      # the condition's own segment vanished
        try:
            if skip and skip(*_switched_system(curve, d), sol.params,
                             [c for c in out if isinstance(c, Curve)]):
                continue
            nxt = _switch(curve, sol, d, numerics, progress, drop_tol)
        except VdbvpError as exc:
            nxt = Failure("signature switch", sol.params, str(exc))
        if nxt is not None:
            out.append(nxt)
    return out


def _switched_system(curve: Curve, d: int) -> tuple:
    """(signature, condition) of the switch where segment ``d`` (0-based) vanished."""
    cond = curve.condition
    sig = [t for i, t in enumerate(curve.signature) if i != d]
    new = cond if cond.segment is None else cond.moved_to(
        cond.segment - 1 if d < cond.segment - 1 else cond.segment)
    return sig, new


def _switch(curve: Curve, sol, d: int, numerics: Numerics, progress, drop_tol):
    from .restart import restart_signature
    spec = curve.spec
    sig, new = _switched_system(curve, d)
    start = restart_signature(sol, sig, drop_tol, numerics.collocation)
    where = start.params
    nxt = Continuation(start.bvp.problem, list(spec.plane), _fixed(where, spec.plane), [new],
                       numerics.collocation, numerics.atlas,
                       plane_boxes(curve.continuation.problem.system, spec.boxes),
                       corrector=numerics.corrector, locator=numerics.locator)
    u0 = nxt.u_of(start.w, where)
    held = new.held_margins(nxt.problem)
    zero = {k for k, m in nxt.margins(u0).items() if abs(m.value) < 1e-6} - held
    _guard(nxt, u0, new)
    best = None
    for sign in (-1, 1):
        br = nxt.run(nxt.start(start.w, where, {spec.plane[0]: sign}), progress=progress)
        if len(br.points) < 4:
            continue
        probe = nxt.margins(br.points[2].u)
        if any(probe[k].value < -1e-9 for k in zero if k in probe):
            continue              # that way the shorter signature is no orbit
        if best is None or len(br.points) > len(best.points):
            best = br
    if best is None:
        return Failure("signature switch", where, f"neither direction of {sig} stays "
                       "admissible from the junction")
    best.special_points[0] = replace(best.special_points[0], kind=PointKind.C2,
                                     what="signature switch")
    located = Located(where, PointKind.C2, best)
    return Curve(CurveKind(new.kind), new, nxt, best, start.bvp.problem.signature, located,
                 replace(spec, start=where), best.wall_time, switched_from=curve)
