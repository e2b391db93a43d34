"""One-parameter families of periodic orbits, across sliding bifurcations (AUTO's first use).

:func:`continue_family` continues the orbit through a start point in one
parameter, with no bifurcation condition: the signature's BVP with one free
parameter. Along each piece (one signature) the atlas labels folds of the
parameter (FP), changes of stability (ST), period doubling (PD) and
Neimark-Sacker points (NS) from the Floquet multipliers
(:class:`~vdbvp.core.stability.Stability`), and watches every admissibility
margin. Past a margin's zero the fixed signature is no orbit, so the piece
ends at the located point (CS, SS, AS, GS, SV, TG) and the family switches
signature by itself:

1. simulate just past the point (``offset`` further along the parameter),
   from the state of the orbit at the point;
2. check that the simulated orbit continues the old one (close in state);
   its signature is the new piece's;
3. if the new signature is the old one with its vanished segments dropped
   (an SV point), restart at the point itself (as
   :func:`~vdbvp.core.restart.restart_signature`); otherwise solve the new
   signature's BVP at the simulated point;
4. go on in the same direction.

Each switch is a special point of both pieces; a switch that cannot be made
is a :class:`~vdbvp.core.curves.Failure` of the family, never dropped.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from ..errors import VdbvpError
from .admissibility import MarginKey, MarginKind, point_kind
from .bvp import SignatureProblem
from .continuation import Continuation
from .curves import Failure, Numerics, entrance_rate
from .model import HybridSystem
from .results import Branch, LocateStatus, PointKind, SpecialPoint, StopReason
from .restart import restart_signature
from .simulate import Simulator
from .stability import Stability, stability_for

# margin zeros past which the signature changes (point_kind of each margin kind)
SWITCH_KINDS = (PointKind.CS, PointKind.SS, PointKind.AS, PointKind.GS, PointKind.SV,
                PointKind.TG)
DIRECTIONS = (1, -1, "both")


class FamilyError(VdbvpError):
    """A family cannot be started (bad input) or a switch cannot be made."""


@dataclass(frozen=True)
class Switch:
    """A change of signature between two pieces of a family."""

    kind: PointKind
    at: dict                  # parameters of the located point
    old: tuple                # signature before (along the direction of computation)
    new: tuple
    gap: float                # max state distance between the orbit at the point and the
    #                           simulated orbit just past it
    offset: float             # the new piece starts this far along the parameter (0: at it)
    pieces: tuple = ()        # (from, to): indices in Family.pieces, in the order computed


@dataclass
class Piece:
    """One signature's part of a family: its continuation, branch and multipliers."""

    signature: list
    continuation: Continuation
    branch: Branch
    stability: Stability
    norm_fn: object = field(repr=False, default=None)

    def floquet(self) -> list:
        return [self.stability.at(p.u) for p in self.branch.points]

    def params(self) -> np.ndarray:
        return np.array([self.continuation.params_of(p.u) for p in self.branch.points])

    def output(self, name: str) -> np.ndarray:
        return np.array([self.continuation.output(name, p.u) for p in self.branch.points])

    def norm(self) -> np.ndarray:
        """L2 norm of the states (the periodic phase excluded) over the period, per point."""
        c = self.continuation
        return np.array([float(self.norm_fn(p.u[: c.bvp.nw], c.params_of(p.u)))
                         for p in self.branch.points])


@dataclass
class Family:
    """Pieces in order along the family, the switches between them, the failures."""

    parameter: str
    box: tuple
    start: dict
    direction: object
    pieces: list
    switches: list
    failures: list
    wall_time: float = 0.0
    name: str = ""

    def specials(self, kind: PointKind) -> list:
        """(piece index, SpecialPoint) of one kind, in family order."""
        return [(i, sp) for i, pc in enumerate(self.pieces) for sp in pc.branch.special_points
                if sp.kind is kind]

    def value_at(self, i: int, sp: SpecialPoint) -> float:
        """The family parameter at a special point of piece i."""
        c = self.pieces[i].continuation
        return c.param_dict(self.pieces[i].branch.points[sp.index].u)[self.parameter]


# ------------------------------------------------------------------ checks
def check_family(system: HybridSystem, start: dict, parameter: str, box, direction) -> tuple:
    """The start and box as floats, or a one-line FamilyError saying what to fix."""
    names = system.parameter_names
    if parameter not in names:
        raise FamilyError(f"{parameter!r} is not a parameter of {system.name} "
                          f"(parameters: {', '.join(names)})")
    missing = [n for n in names if n not in start]
    unknown = [n for n in start if n not in names]
    if missing or unknown:
        raise FamilyError(f"the start must give every parameter of {system.name} "
                          f"({', '.join(names)}): " + (f"{missing[0]!r} is missing" if missing
                                                       else f"{unknown[0]!r} is unknown"))
    try:
        lo, hi = (float(b) for b in box)
    except (TypeError, ValueError):
        raise FamilyError(f"box must be two numbers (lo, hi), got {box!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise FamilyError(f"box [{lo:g}, {hi:g}] of {parameter} must be finite with lo < hi")
    x = float(start[parameter])
    if not lo <= x <= hi:
        raise FamilyError(f"the start {parameter} = {x:g} is outside the box [{lo:g}, {hi:g}]")
    if direction not in DIRECTIONS:
        raise FamilyError(f"direction {direction!r} must be +1, -1 or 'both'")
    return {n: float(start[n]) for n in names}, (lo, hi)


# ------------------------------------------------------------------ the family
def continue_family(system: HybridSystem, start: dict, parameter: str, box, direction="both",
                    numerics: Numerics = Numerics(), progress=None, *, max_pieces: int = 16,
                    offset: float = 1e-6, switch_tol: float = 1e-4,
                    drop_tol: float = 1e-6) -> Family:
    """Continue the periodic orbit at ``start`` in ``parameter`` within ``box``.

    ``direction``: +1 (the parameter increasing at the start), -1, or "both".
    ``max_pieces``: signature switches allowed per direction (+1); ``offset``:
    how far past a sliding point the simulation that finds the next signature
    is made; ``switch_tol``: the largest state distance (relative to the
    orbit's size) between the orbit at the point and that simulation.
    """
    t0 = time.perf_counter()
    params, box = check_family(system, start, parameter, box, direction)
    if not 1 <= max_pieces <= 1000 or not 0 < offset < 1e-2 or not switch_tol > 0:
        raise FamilyError("max_pieces must be in 1..1000, offset in (0, 1e-2), switch_tol > 0")
    run = _Run(system, parameter, box, numerics, progress, max_pieces, offset, switch_tol,
               drop_tol)
    sim = Simulator(system, params).periodic_orbit()
    problem = SignatureProblem.for_orbit(sim)
    first = run.new_piece(problem, params)
    w0 = first.continuation.bvp.solve(params, sim).w
    run.watch(first, w0, params)           # once: the first piece runs both ways
    signs = (-1, 1) if direction == "both" else (direction,)
    halves = [run.direction(first, w0, params, s) for s in signs]
    pieces, switches = _assemble(halves, direction == "both")
    return Family(parameter, box, params, direction, pieces, switches, run.failures,
                  time.perf_counter() - t0)


class _Run:
    """What every piece of one family shares: settings, and the failures found."""

    def __init__(self, system, parameter, box, numerics, progress, max_pieces, offset,
                 switch_tol, drop_tol):
        self.system, self.par, self.box, self.numerics = system, parameter, box, numerics
        self.progress, self.max_pieces, self.offset = progress, max_pieces, offset
        self.switch_tol, self.drop_tol = switch_tol, drop_tol
        self.failures = []

    def new_piece(self, problem: SignatureProblem, params: dict) -> Piece:
        n = self.numerics
        cont = Continuation(problem, [self.par], {k: v for k, v in params.items()
                                                  if k != self.par}, [], n.collocation,
                            n.atlas, {self.par: self.box}, corrector=n.corrector,
                            locator=n.locator)
        return Piece(list(problem.signature), cont, None, stability_for(cont), _norm_function(cont))

    def direction(self, first: Piece, w0, params: dict, sign: int) -> list:
        """Pieces (and the switches that began each after the first) in one direction."""
        out, piece, w, entry = [], first, w0, None
        for _ in range(self.max_pieces):
            piece = self.run_piece(piece, w, params, sign, entry)
            out.append((piece, entry))
            sp, stop = piece.branch.special_points[-1], piece.branch.stops[0]
            if stop.reason is StopReason.LOCATE_FAILED:
                self.fail(piece, sp, f"the {sp.kind.name} point ({sp.what}) was not located; "
                          "the family stops before it (lower atlas.h_max)")
            if stop.reason is not StopReason.TERMINAL or sp.kind not in SWITCH_KINDS:
                return out
            try:
                nxt, w, params, sign, entry = self.switch(piece, sp)
            except VdbvpError as exc:
                self.fail(piece, sp, f"no signature switch at the {sp.kind.name} point: {exc}")
                return out
            piece.branch.special_points[-1] = replace(
                sp, kind=entry.kind, what=f"{sp.what}; switches to {{{', '.join(entry.new)}}}")
            piece = nxt
        self.fail(piece, piece.branch.special_points[-1],
                  f"stopped after {self.max_pieces} pieces in one direction (max_pieces)")
        return out

    def fail(self, piece: Piece, sp, error: str) -> None:
        where = piece.continuation.param_dict(piece.branch.points[sp.index].u)
        self.failures.append(Failure("family", where, error))

    @staticmethod
    def watch(piece: Piece, w, params) -> None:
        """Every admissibility margin (one zero at the start counts from step 2 on) and
        the stability test functions."""
        piece.continuation.watch_margins(piece.continuation.u_of(w, params), grace=2)
        piece.stability.watch()

    def run_piece(self, piece: Piece, w, params, sign, entry) -> Piece:
        """Continue ``piece`` from unknowns w at params, the parameter moving by ``sign``."""
        cont = piece.continuation
        branch = cont.run(cont.start(w, params, {self.par: sign}), progress=self.progress)
        if entry is not None:   # the switch is this piece's first special point
            branch.special_points[0] = SpecialPoint(
                entry.kind, 0, LocateStatus.EXACT, 0.0, what=_switch_text(entry, self.par),
                source=entry)
        return replace(piece, branch=branch)

    def switch(self, piece: Piece, sp: SpecialPoint) -> tuple:
        """The next piece at a located sliding point: (piece, w, params, sign, Switch)."""
        cont, pt = piece.continuation, piece.branch.points[sp.index]
        where = cont.param_dict(pt.u)
        sign = _travel(piece.branch, sp.index, cont.manifold.coords[self.par])
        sol = cont.solution(pt.u)
        sim, gap = self._simulate_past(sol, where, sign)
        sig = sim.bvp_signature
        if _same_cycle(sig, piece.signature):
            raise FamilyError(f"the orbit simulated past the point keeps the signature {sig}, "
                              "which the continuation found inadmissible there")
        nxt = self.new_piece(SignatureProblem(self.system, sig), where)
        w, at, off = self._start_unknowns(nxt, sol, sig, sim, where, sim.params)
        c = nxt.continuation
        u0 = c.u_of(w, at)
        seen = _guard_kind(cont, pt.u, sp.source) if sp.kind is PointKind.CS else sp.kind
        kind = _switch_kind(seen, c, u0, max(1e-9, 100 * off))
        self.watch(nxt, w, at)
        entry = Switch(kind, where, tuple(piece.signature), tuple(sig), gap, off)
        return nxt, w, at, sign, entry

    def _simulate_past(self, sol, where: dict, sign: int) -> tuple:
        """The orbit simulated ``offset`` past the point from the state of the orbit
        there, checked to continue it: (orbit, state distance)."""
        past = {**where, self.par: where[self.par] + sign * self.offset}
        lo, hi = self.box
        if not lo <= past[self.par] <= hi:
            raise FamilyError(f"{self.par} = {past[self.par]:.10g} past the point is outside "
                              f"the box [{lo:g}, {hi:g}]")
        old = sol.to_orbit()
        sim = Simulator(self.system, past).periodic_orbit(old.state_at(0.0))
        gap, scale = _distance(old, sim)
        if not gap <= self.switch_tol * (1 + scale):
            raise FamilyError(f"the orbit simulated at {self.par} = {past[self.par]:.10g} "
                              f"(signature {sim.cyclic_signature}) is {gap:.3g} away from the "
                              "orbit at the point: it does not continue it")
        return sim, gap

    def _start_unknowns(self, nxt: Piece, sol, sig, sim, where, past) -> tuple:
        """Exact restart at the point where only vanished segments are dropped (SV),
        else the new signature solved at the simulated point: (w, params, offset)."""
        if min(sol.durations) < self.drop_tol:
            try:
                start = restart_signature(sol, sig, self.drop_tol, self.numerics.collocation)
                return start.w, where, 0.0
            except VdbvpError:
                pass            # not a plain drop (segments merge): use the simulation
        return nxt.continuation.bvp.solve(past, sim).w, past, self.offset


def _travel(branch: Branch, index: int, i: int) -> int:
    """The way the parameter (u[i]) moved into point ``index``. Not the tangent there: a
    sliding point is often a fold of the fixed-signature branch too (a segment's
    duration ~ sqrt of the distance), where the tangent's sign means nothing."""
    pts = branch.points
    d = pts[index].u[i] - pts[index - 1].u[i] if index > 0 else 0.0
    if d == 0:
        d = pts[index].t[i]
    return 1 if d >= 0 else -1


def _switch_text(entry: Switch, par: str) -> str:
    off = f" (+{entry.offset:g})" if entry.offset else ""
    return (f"switched from {{{', '.join(entry.old)}}} at {par} = "
            f"{entry.at[par]:.12g}{off}")


# ------------------------------------------------------------------ helpers
def _norm_function(cont: Continuation):
    """(w, p) -> sqrt(1/period int |y|^2 dt) over the states but the periodic phase."""
    bvp, sysm = cont.bvp, cont.problem.system
    keep = [i for i in range(len(sysm.states)) if i != bvp.k_phase]
    y = sysm.y
    q = ca.Function("sq", [y, sysm.p], [ca.sumsqr(y[keep]) if keep else ca.SX(0)])
    total = sum(m.integral(*bvp.segment_unknowns(bvp.w_sym, i), bvp.p_sym, q)
                for i, m in enumerate(bvp.meshes))
    return ca.Function("l2", [bvp.w_sym, bvp.p_sym], [ca.sqrt(total / bvp.period)])


def _distance(a, b, samples: int = 400) -> tuple:
    """Max |y_a(t) - y_b(t)| over the period (the phase excluded) and max |y_a|."""
    k, n = a.system.periodic_state[0], len(a.system.states)
    ts = np.linspace(0.0, a.period, samples, endpoint=False)
    ya, yb = (np.delete(_sampled(o, ts, n), k, axis=1) for o in (a, b))
    return float(np.max(np.abs(ya - yb), initial=0.0)), float(np.max(np.abs(ya), initial=0.0))


def _sampled(orbit, ts, n: int) -> np.ndarray:
    """States (no quadratures: they cost) at times ts in [0, period)."""
    ends = np.array([s.t_end for s in orbit.segments])
    idx = np.minimum(np.searchsorted(ends, ts), len(ends) - 1)
    return np.array([orbit.segments[j].states(t)[:n] for j, t in zip(idx, ts)])


def _same_cycle(a, b) -> bool:
    a, b = list(a), list(b)
    return len(a) == len(b) and any(a[r:] + a[:r] == b for r in range(max(1, len(a))))


# which margin names a switch: a guard (CS/SS) or an inside condition (AS/GS) says
# what happens; a tangency (TG) or a vanishing segment (SV) is how it shows in a signature
_PRIORITY = {PointKind.CS: 0, PointKind.SS: 0, PointKind.AS: 1, PointKind.GS: 1,
             PointKind.TG: 2, PointKind.SV: 3}


def _switch_kind(old: PointKind, cont: Continuation, u0, tol: float) -> PointKind:
    """The kind of a switch: the old piece's vanished margin, or a margin of the new
    piece that is zero at its start (the same point seen from the other side), the
    more telling one (E3 -> E1 at ad1: a tangency in E3, adding-sliding in E1)."""
    kinds = [old]
    for key, m in cont.margins(u0).items():
        if abs(m.value) <= tol:
            k = point_kind(cont.problem.system, key, cont.mode_of(key.segment))
            kinds.append(_guard_kind(cont, u0, key) if k is PointKind.CS else k)
    return min((k for k in kinds if k in _PRIORITY), key=_PRIORITY.get, default=old)


def _guard_kind(cont: Continuation, u, key) -> PointKind:
    """A guard's zero is switching-sliding where the orbit enters the sliding region
    there, crossing-sliding where it leaves it (the rule of core/curves.py)."""
    if not isinstance(key, MarginKey) or key.kind is not MarginKind.GUARD:
        return PointKind.CS
    sysm = cont.problem.system
    orbit = cont.solution(u).to_orbit(anchored=False)
    seg = orbit.segments[key.segment % len(cont.problem.triplets)]
    p = cont.params_of(u)
    y = seg.states(seg.t_start)[: len(sysm.states)]
    num = sysm.numeric()
    own = orbit.segments[key.segment - 1].event
    others = [e for e in sysm.events if e != own]
    if not others:
        return PointKind.CS
    _, ev = min((abs(float(np.asarray(num.event[e](y, p)).ravel()[0])), e) for e in others)
    return PointKind.SS if entrance_rate(sysm, ev, seg.mode, y, p) > 0 else PointKind.CS


def _reversed(branch: Branch) -> Branch:
    n = len(branch.points)
    specials = sorted((replace(sp, index=n - 1 - sp.index) for sp in branch.special_points),
                      key=lambda sp: sp.index)
    return Branch(branch.points[::-1], specials, branch.stops[::-1], branch.wall_time,
                  branch.settings, dict(branch.info))


def _assemble(halves: list, both: bool) -> tuple:
    """Pieces in order along the family and the switches with their piece indices.

    With both directions the backward half comes first, reversed, and the two
    first pieces (same start, same continuation) are joined into one.
    """
    if not both:
        items = halves[0]
        pieces = [pc for pc, _ in items]
        switches = [replace(e, pieces=(i - 1, i)) for i, (_, e) in enumerate(items) if e]
        return pieces, switches
    back, fwd = halves
    first = replace(fwd[0][0], branch=Branch.join(back[0][0].branch, fwd[0][0].branch))
    before = [replace(pc, branch=_reversed(pc.branch)) for pc, _ in back[:0:-1]]
    pieces = before + [first] + [pc for pc, _ in fwd[1:]]
    nb = len(before)
    switches = [replace(e, pieces=(nb - k + 1, nb - k)) for k, (_, e) in enumerate(back)
                if e] + [replace(e, pieces=(nb + k - 1, nb + k)) for k, (_, e) in enumerate(fwd)
                         if e]
    switches.sort(key=lambda s: min(s.pieces))
    return pieces, switches
