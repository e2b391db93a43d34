"""Bifurcation conditions: extra equations added to a signature BVP.

Each condition is a named building block that turns a :class:`View` of the
discretised BVP (segment end points, durations, integrals, parameters, as
CasADi expressions) into equations. Adding one condition to a
one-dimensional family of orbits frees one more parameter: two-parameter
curves of sliding bifurcations (Kuznetsov, Rinaldi & Gragnani 2003; di
Bernardo et al. 2008, ch. 8), written for a friction (stick) sliding mode:

* crossing-sliding: the orbit crosses the switching surface (v = 0) exactly
  at the boundary of the sliding (stick) region: the event that bounds the
  stick region vanishes where one segment hands over to the next;
* adding-sliding: inside a stick segment the orbit touches the boundary of
  the stick region tangentially (h = 0 and dh/dt = 0); the segment is split
  at that point, as the paper's condition on I5 implies;
* grazing-sliding: inside a slip segment the orbit reaches v = 0 tangentially
  (v = 0, dv/dt = 0) at the boundary of the stick region, so a stick phase of
  zero length is born;
* switching-sliding: the orbit reaches v = 0 just where the stick region
  begins (an entrance boundary point): a vanishing excursion into the
  opposite slip precedes the stick phase.
* zero drift: the mean of a quadrature (v for the VDS, eq. 19) is a value.
* user: any callable of the view.

Segments are numbered from 1 in the signature, as in the paper.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import casadi as ca

from ..errors import SignatureError


class View:
    """Symbolic access to a DiscreteBVP for building conditions."""

    def __init__(self, bvp):
        self.bvp = bvp
        self.system = bvp.system
        self.params = {n: bvp.p_sym[i] for i, n in enumerate(self.system.parameter_names)}

    def _piece(self, segment: int, part: str = "") -> int:
        n = len(self.bvp.problem.triplets)
        if not 1 <= segment <= n:
            raise SignatureError(f"condition refers to segment {segment}, but the signature "
                                 f"{self.bvp.problem.signature} has {n} segments")
        return self.bvp.problem.piece_index(segment - 1, part)

    def start(self, segment: int, part: str = ""):
        return self.bvp.start_expr(self._piece(segment, part))

    def end(self, segment: int, part: str = ""):
        i = self._piece(segment, part)
        if part == "" and self.bvp.problem.pieces[i][2]:
            i += 1                                    # end of a split segment: its 2nd part
        return self.bvp.end_expr(i)

    def duration(self, segment: int):
        i = self._piece(segment)
        T = self.bvp.duration_expr(i)
        return T + self.bvp.duration_expr(i + 1) if self.bvp.problem.pieces[i][2] else T

    def integral(self, quadrature: str | None = None):
        return self.bvp.integral_expr(quadrature)

    def mean(self, quadrature: str | None = None):
        return self.integral(quadrature) / self.bvp.period

    def output(self, name: str):
        return self.bvp.output_expr(name)

    def p(self, name: str):
        return self.params[name]

    def event(self, name: str, y):
        s = self.system
        if name not in s.events:
            raise SignatureError(f"unknown event {name!r}; known: {', '.join(s.events)}")
        return ca.substitute(s.events[name], s.y, y)

    def event_rate(self, name: str, mode: str, y):
        s = self.system
        rate = ca.jtimes(s.events[name], s.y, s.modes[mode])
        return ca.substitute(rate, s.y, y)

    def mode(self, segment: int) -> str:
        return self.bvp.problem.triplets[segment - 1].mode


@dataclass(frozen=True)
class Condition:
    """``build(view)`` returns the condition's equations (a CasADi column).

    ``segment`` (1-based), ``event`` and ``at`` say where a sliding condition
    acts, so that the runner never parses them out of the name.
    """

    name: str
    kind: str
    build: Callable = field(repr=False)
    splits: tuple = ()          # 0-based segments this condition needs cut in two
    description: str = ""
    segment: int | None = None
    event: str | None = None
    at: str | None = None
    output: str | None = None

    def held_margins(self, problem) -> set:
        """The admissibility margins this condition holds at zero (not to be watched):
        a crossing or switching condition at a segment boundary holds its guard, and
        the duration of the segment it starts when that segment ends on the same
        event (a stick entered on its exit surface: its duration is zero all along
        the curve, and watching it would stop the curve at rounding noise)."""
        from .admissibility import MarginKey, MarginKind
        if self.kind not in ("crossing_sliding", "switching_sliding"):
            return set()
        trips = problem.triplets
        k = self.segment if self.at == "end" else (self.segment - 2) % len(trips) + 1
        nxt = trips[k % len(trips)]
        held = {MarginKey(k, MarginKind.GUARD, f"{trips[k - 1].mode} -> {nxt.mode}")}
        if nxt.event == self.event:
            held.add(MarginKey(k % len(trips) + 1, MarginKind.DURATION))
        return held

    def moved_to(self, segment: int) -> "Condition":
        """The same condition on another segment (after a signature switch)."""
        make = {"crossing_sliding": crossing_sliding, "switching_sliding": switching_sliding}
        if self.kind not in make:
            raise SignatureError(f"{self.kind} conditions do not move between segments")
        return make[self.kind](segment, self.event, self.at)


def crossing_sliding(segment: int, event: str, at: str = "start") -> Condition:
    """``event`` vanishes at the start (or end) of ``segment``.

    For the VDS cs1 (paper §4.1): h_b = 0 at the start of the third segment of
    {I1, I3, I4, I5}, where the forward slip crosses v = 0 into backward slip.
    """
    if at not in ("start", "end"):
        raise SignatureError(f"crossing_sliding: at must be 'start' or 'end', not {at!r}")

    def build(v: View):
        y = v.start(segment) if at == "start" else v.end(segment)
        return v.event(event, y)
    return Condition(f"crossing_sliding({event} at {at} of segment {segment})", "crossing_sliding",
                     build, (), f"{event} = 0 at the {at} of segment {segment}", segment, event, at)


def _interior_tangency(kind: str, segment: int, event: str, what: str) -> Condition:
    """``event`` = 0 and d(event)/dt = 0 at a cut splitting ``segment`` in two."""
    def build(v: View):
        y = v.end(segment, "a")
        return ca.vertcat(v.event(event, y), v.event_rate(event, v.mode(segment), y))
    return Condition(f"{kind}({event} inside segment {segment})", kind, build, (segment - 1,),
                     f"{event} = 0 and d{event}/dt = 0 at an interior point of {what} "
                     f"segment {segment}", segment, event, "inside")


def adding_sliding(segment: int, event: str) -> Condition:
    """Interior tangency of ``event`` in (stick) ``segment``: h = 0 and dh/dt = 0 at a cut."""
    return _interior_tangency("adding_sliding", segment, event, "stick")


def grazing_sliding(segment: int, event: str = "h") -> Condition:
    """Interior tangency of the switching surface in a slip segment (split there)."""
    return _interior_tangency("grazing_sliding", segment, event, "slip")


def switching_sliding(segment: int, event: str, at: str = "start") -> Condition:
    """Same equation as :func:`crossing_sliding`, at an *entrance* of the stick region.

    In the VDS both happen where a slip reaches v = 0 exactly on a boundary
    h = 0 of the stick region. They differ in an inequality: at crossing-
    sliding the stick region is being left there (the crossing is followed by
    the opposite slip, or a vanishing stick), at switching-sliding it is being
    entered (the orbit makes a vanishing excursion into the opposite slip and
    then sticks). Where the rate dh/dt at the point passes through zero the two
    curves meet an adding-sliding curve (a codimension-two point).
    """
    c = crossing_sliding(segment, event, at)
    return Condition(c.name.replace("crossing", "switching"), "switching_sliding", c.build, (),
                     c.description + " (entering the stick region)", segment, event, at)


def zero_drift(output: str, value: float = 0.0) -> Condition:
    """A named mean output = ``value`` (the drift v̄ = 0 for the VDS, eq. 19)."""
    def build(v: View):
        return v.output(output) - value
    return Condition(f"zero_drift({output} = {value:g})", "zero_drift", build, (),
                     f"{output} = {value:g}", output=output)


def user(name: str, fn: Callable, splits: tuple = ()) -> Condition:
    """A condition from a callable ``fn(view) -> CasADi expression``."""
    return Condition(name, "user", fn, tuple(splits), getattr(fn, "__doc__", "") or "")
