"""Typed results of a continuation: points, special points, stop reasons, branches.

In the spirit of BifurcationKit's ``ContResult`` and diffrax's ``Solution``:
a :class:`Branch` holds its points in arclength order, its special points
(each with a kind, a location status, a residual and the bracket it was found
in) and why each direction stopped. Enumerations carry the text a user reads;
nothing here is parsed back from strings.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field, replace

import numpy as np


class PointKind(enum.Enum):
    """Special points, labelled as in AUTO/COCO; the value is the description."""

    EP = "end point: a box face, a closed loop or the start of a direction"
    FP = "fold of a parameter"
    CS = "crossing-sliding: a guard margin vanishes at a segment boundary"
    SS = "switching-sliding: the orbit meets v = 0 where the sliding region begins"
    AS = "adding-sliding: an interior minimum of a sliding segment's margin touches zero"
    GS = "grazing-sliding: a slip segment touches the switching surface inside"
    SV = "a segment's duration reaches zero"
    TG = "tangency: an event is reached with zero rate"
    C2 = "codimension-two point: two bifurcation curves meet here"
    UZ = "user value of a monitored quantity"
    PD = "period doubling: a Floquet multiplier crosses -1"
    NS = "Neimark-Sacker: a complex pair of Floquet multipliers crosses the unit circle"
    BP = "branch point or fold of the orbit family: a real Floquet multiplier crosses +1"
    ST = "change of stability"
    MX = "the corrector failed at the minimum step"

    @property
    def label(self) -> str:
        return self.name


# which kind names a point where several special points meet (the CSV has one label)
LABEL_ORDER = [PointKind.C2, PointKind.CS, PointKind.SS, PointKind.AS, PointKind.GS,
               PointKind.PD, PointKind.NS, PointKind.BP, PointKind.FP, PointKind.ST,
               PointKind.SV, PointKind.TG, PointKind.UZ, PointKind.MX, PointKind.EP]


class LocateStatus(enum.Enum):
    """How well a special point was located; the value says what it means."""

    LOCATED = ("located: the event function is below locate_tol at the point, or its sign "
               "change is pinned to a bracket over which it moves by less than locate_tol "
               "(then the value, at most 10 locate_tol, is the function's rounding)")
    NOT_CONVERGED = ("not converged: the event function stayed above locate_tol inside the "
                     "bracket; the point before the event is reported with the bracket and "
                     "the best residual; lower h_max or raise locate_tol")
    FAILED = ("not located: no corrector solve inside the bracket converged; the point "
              "before the event is reported with the bracket")
    EXACT = "exact: a start or end point, no location needed"


class StopReason(enum.Enum):
    """Why a direction of a branch stopped; the value says what to do about it."""

    BOX = "left the parameter box"
    CLOSED = "the curve closed on itself"
    MAX_STEPS = "reached atlas.max_steps; raise it to continue further"
    TERMINAL = "a terminal special point (the orbit stops being admissible, or a codimension-two point)"
    LOCATE_FAILED = ("a terminal event could not be located (see its special point); the branch "
                     "stops before it rather than run past it; lower h_max")
    CORRECTOR_FAILED = ("the corrector failed at the minimum step; lower atlas.h_min, refine the "
                        "mesh, or check the condition for a singular point")
    INTERRUPTED = "interrupted by the user (Ctrl-C)"


@dataclass
class Point:
    """A point of a solution manifold: unknowns ``u``, unit tangent ``t``, arclength ``s``."""

    u: np.ndarray
    t: np.ndarray
    s: float
    iterations: int = 0
    h: float = 0.0
    seconds: float = 0.0            # wall time of the step that made this point


@dataclass(frozen=True)
class SpecialPoint:
    """A special point of a branch: ``index`` is its row in ``Branch.points``."""

    kind: PointKind
    index: int
    status: LocateStatus
    residual: float                  # |event function| at the point (0 for exact ones)
    bracket: tuple = (np.nan, np.nan)  # arclength interval the event was found in
    what: str = ""                   # the monitor, coordinate or box face, for people
    terminal: bool = False
    source: object = None            # typed origin: a MarginKey, a parameter name, ...

    def shifted(self, offset: int) -> "SpecialPoint":
        return replace(self, index=self.index + offset)


@dataclass(frozen=True)
class Stop:
    reason: StopReason
    detail: str = ""

    def __str__(self) -> str:
        return f"{self.reason.name}: {self.detail}" if self.detail else self.reason.name


@dataclass
class Branch:
    """Points of one continuation, special points and why each direction stopped.

    A branch computed in one direction has one stop; :meth:`join` glues the
    backward half (reversed) to the forward one, giving two.
    """

    points: list
    special_points: list
    stops: tuple
    wall_time: float = 0.0
    settings: object = None
    info: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.points)

    @property
    def steps(self) -> int:
        return max(0, len(self.points) - 1)

    @property
    def time_per_step(self) -> float:
        return self.wall_time / max(1, self.steps)

    def kind_at(self, index: int) -> PointKind | None:
        """The kind of the special point at row ``index``, or None; where several meet,
        terminal ones first, then by LABEL_ORDER (a crossing curve before a vanishing
        segment, anything before an end point)."""
        found = [sp for sp in self.special_points if sp.index == index]
        found.sort(key=lambda sp: (not sp.terminal, LABEL_ORDER.index(sp.kind)))
        return found[0].kind if found else None

    def kinds_at(self, index: int) -> set:
        """Every kind of special point at row ``index``."""
        return {sp.kind for sp in self.special_points if sp.index == index}

    def labels(self) -> list:
        """One label per point ('' where none): what the CSV shows."""
        return [(k.label if (k := self.kind_at(i)) else "") for i in range(len(self.points))]

    def specials(self, kind: PointKind) -> list:
        return [sp for sp in self.special_points if sp.kind is kind]

    @property
    def last(self) -> Point:
        return self.points[-1]

    @staticmethod
    def join(backward: "Branch", forward: "Branch") -> "Branch":
        """One branch from two runs that start at the same point in opposite directions."""
        n = len(backward.points)
        points = backward.points[::-1] + forward.points[1:]
        # the common start is interior now: not an end point
        specials = [replace(sp, index=n - 1 - sp.index) for sp in backward.special_points
                    if sp.index > 0 or sp.kind is not PointKind.EP]
        specials += [sp.shifted(n - 1) for sp in forward.special_points if sp.index > 0]
        specials.sort(key=lambda sp: sp.index)
        return Branch(points, specials, backward.stops + forward.stops,
                      backward.wall_time + forward.wall_time, forward.settings,
                      {"halves": (backward.steps, forward.steps)})
