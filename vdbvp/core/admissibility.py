"""Is a fixed-signature orbit a true orbit of the Filippov system?

A BVP solution of a given signature solves the segment equations whether or
not the system would really follow that sequence of modes. It is admissible
when every margin below is positive:

* ``DURATION``: each segment has positive length;
* ``INSIDE``: the mode's ``inside`` conditions (e.g. v > 0 in forward slip,
  |sin t| <= eps f_n in stick) at interior local minima (and at the
  artificial t = 0 cut of an anchored orbit); a physical segment end is
  judged by the two margins that follow, so a zero is not counted twice;
* ``TRANSVERSAL``: each physical event is crossed in its direction, i.e.
  direction * dh/dt > 0 at the segment's end;
* ``GUARD``: the mode entered at each boundary is the one the transition
  rules select (the first rule whose guards are all positive);
* ``CUT``: a segment split at an interior point (adding- and grazing-sliding
  conditions act there) has both parts of positive length; a part reaching
  zero is where the tangency leaves the segment, a codimension-two point.

A margin passing through zero under continuation is a sliding bifurcation;
:func:`point_kind` names which. The rules live here once; two evaluators feed
them: :func:`admissibility` samples any :class:`Orbit` (simulated or not),
:class:`NodeMargins` evaluates a collocation BVP's nodes in one CasADi call,
cheap enough for every continuation step.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.optimize import minimize_scalar

from .compiled import CompileOptions, compiled_function
from .orbit import Orbit
from .results import PointKind


class MarginKind(enum.Enum):
    DURATION = "duration"
    INSIDE = "inside"
    TRANSVERSAL = "transversal"
    GUARD = "guard"
    CUT = "cut"          # a split segment's part: the interior cut reaches a segment end


@dataclass(frozen=True, order=True)
class MarginKey:
    """Which margin: segment (1-based, in signature order), kind and a label
    (the inside condition's label, the event, or ``mode -> next mode``)."""

    segment: int
    kind: MarginKind
    label: str = ""

    def __hash__(self) -> int:
        # cached: a monitor looks its key up at every continuation step
        h = self.__dict__.get("_hash")
        if h is None:
            h = hash((self.segment, self.kind, self.label))
            object.__setattr__(self, "_hash", h)
        return h

    def __reduce__(self):
        return MarginKey, (self.segment, self.kind, self.label)    # no cached hash

    def __str__(self) -> str:
        what = self.kind.value + (f" {self.label}" if self.label else "")
        return f"seg{self.segment} {what}"


@dataclass(frozen=True)
class Margin:
    key: MarginKey
    triplet: str | None
    value: float
    t: float

    @property
    def segment(self) -> int:
        return self.key.segment

    @property
    def kind(self) -> MarginKind:
        return self.key.kind

    @property
    def condition(self) -> str:
        """For people: ``guard: forward -> backward``, ``v>0``, ``duration``, ..."""
        k = self.key
        if k.kind is MarginKind.INSIDE:
            return k.label
        if k.kind is MarginKind.DURATION:
            return "duration"
        return f"{k.kind.value}{':' if k.kind is MarginKind.GUARD else ''} {k.label}"


def point_kind(system, key: MarginKey, mode: str) -> PointKind:
    """The sliding bifurcation a margin's zero stands for, in a segment of ``mode``."""
    if key.kind is MarginKind.GUARD:
        return PointKind.CS
    if key.kind is MarginKind.DURATION:
        return PointKind.SV
    if key.kind is MarginKind.TRANSVERSAL:
        return PointKind.TG
    if key.kind is MarginKind.CUT:
        return PointKind.C2
    return PointKind.AS if mode in system.sliding else PointKind.GS


@dataclass
class Admissibility:
    margins: list
    tol: float

    def __getitem__(self, key: MarginKey) -> Margin:
        return next(m for m in self.margins if m.key == key)

    @property
    def worst(self) -> Margin:
        return min(self.margins, key=lambda m: m.value)

    @property
    def ok(self) -> bool:
        return self.worst.value >= -self.tol

    def per_segment(self) -> dict:
        """Smallest margin of each segment: {segment: Margin}."""
        out = {}
        for m in self.margins:
            if m.segment not in out or m.value < out[m.segment].value:
                out[m.segment] = m
        return out

    def __str__(self) -> str:
        rows = [f"seg{k} {m.triplet}: min margin {m.value:+.3e} ({m.condition}) at t={m.t:.6f}"
                for k, m in sorted(self.per_segment().items())]
        return ("admissible" if self.ok else "NOT admissible") + "\n" + "\n".join(rows)


# ------------------------------------------------------------------ the rules
def guard_margin(lowest: list, target: str, fmin=min):
    """> 0 iff the rules pick ``target``: its guards hold and every earlier rule fails.

    ``lowest``: (mode, smallest guard value, +inf for an unguarded rule) in rule order;
    ``fmin``: the smaller of two values (``casadi.fmin`` on expressions).
    """
    m = np.inf
    for mode, low in lowest:
        if mode == target:
            return fmin(m, low)
        m = fmin(m, -low)
    return -np.inf


def _local_minima(c: np.ndarray, allowed: np.ndarray | None = None) -> np.ndarray:
    """Indices of interior local minima of the node values ``c`` (where ``allowed``)."""
    m = np.zeros(len(c), bool)
    m[1:-1] = (c[1:-1] <= c[:-2]) & (c[1:-1] <= c[2:])
    if allowed is not None:
        m &= allowed
    return np.nonzero(m)[0]


def _inside(k, name, labels, ts, vals, refine, ends=(), active_tol=0.0) -> list:
    """INSIDE margins of segment ``k`` (triplet ``name``) from node values (nodes x labels).

    ``refine(j, q)`` improves the minimum of label j near node q; ``ends``
    lists node positions whose own value counts (an artificial cut) unless it
    is within ``active_tol`` of zero there.
    """
    out = []
    for j, label in enumerate(labels):
        c = vals[:, j]
        cands = [(float(c[q]), float(ts[q])) for q in ends if abs(c[q]) > active_tol]
        cands += [refine(j, q) for q in _local_minima(c)]
        if cands:
            v, t = min(cands)
            out.append(Margin(MarginKey(k, MarginKind.INSIDE, label), name, float(v), t))
    return out


def _boundary(k, name, mode, event, rate: float, lowest: list, target: str,
              t_end: float) -> list:
    """TRANSVERSAL and GUARD margins at the physical end of segment k."""
    tr_key = MarginKey(k, MarginKind.TRANSVERSAL, event)
    g_key = MarginKey(k, MarginKind.GUARD, f"{mode} -> {target}")
    return [Margin(tr_key, name, float(rate), t_end),
            Margin(g_key, name, float(guard_margin(lowest, target)), t_end)]


def _is_wrap(system, trip) -> bool:
    return bool(system.wrap) and (trip.event, trip.reset) == system.wrap


# --------------------------------------------------- evaluator 1: any orbit
def admissibility(orbit: Orbit, samples: int = 48, tol: float = 1e-9,
                  active_tol: float = 1e-8) -> Admissibility:
    """Margins of an orbit from its dense output (minima refined on it)."""
    sysm = orbit.system
    num = sysm.numeric()
    p = sysm.parameter_vector(orbit.params)
    n = len(sysm.states)
    segs = orbit.segments
    wraps = [_is_wrap(sysm, s) for s in segs]
    margins = []
    x = 0.5 * (1 - np.cos(np.linspace(0, np.pi, samples)))    # Chebyshev: resolves the ends
    for i, seg in enumerate(segs, start=1):
        margins.append(Margin(MarginKey(i, MarginKind.DURATION), seg.triplet, seg.duration,
                              seg.t_start))
        fn = num.inside.get(seg.mode)
        if fn is not None and seg.duration > 0:
            def cond(t, fn=fn, seg=seg):
                return np.asarray(fn(seg.states(t)[:n], p)).ravel()
            ts = seg.t_start + x * seg.duration
            vals = np.array([cond(t) for t in ts])

            def refine(j, q, ts=ts, cond=cond):
                r = minimize_scalar(lambda t: cond(t)[j], bounds=(ts[q - 1], ts[q + 1]),
                                    method="bounded", options={"xatol": 1e-12})
                return float(r.fun), float(r.x)
            # end values count only at the artificial wrap cut
            ends = [q for q, cut in ((0, wraps[i - 2]), (samples - 1, wraps[i - 1])) if cut]
            margins += _inside(i, seg.triplet, list(sysm.inside[seg.mode]), ts, vals, refine,
                               ends, active_tol=active_tol)
        if wraps[i - 1]:
            continue
        tr = sysm.transitions[(seg.mode, seg.event)]
        y_end = seg.dense(seg.t_end)[:n]
        rate = tr.direction * float(num.event_rate(seg.event, seg.mode)(y_end, p))
        y_new = np.asarray(num.reset[tr.reset](y_end, p)).ravel()
        lowest = [(r.mode, num.guard_values(r, y_new, p).min() if r.guards else np.inf)
                  for r in tr.rules]
        margins += _boundary(i, seg.triplet, seg.mode, seg.event, rate, lowest,
                             segs[i % len(segs)].mode, seg.t_end)
    return Admissibility(margins, tol)


# ------------------------------------------- evaluator 2: collocation nodes
class NodeMargins:
    """The margins of :func:`admissibility` for a DiscreteBVP, from one CasADi call.

    Inside conditions are evaluated at every collocation node; an interior
    local minimum is refined by the parabola through its node and neighbours.
    Segments are numbered as in the signature (the two parts of a split
    segment are one segment).

    Every margin the signature can have has a fixed place in a flat vector
    (``keys``, ``index``): :meth:`values` is one evaluation on fixed buffers
    and a few array operations, and a monitor is an array lookup. Calling the
    object gives the same margins as a read-only mapping {MarginKey: Margin}
    (an inside condition with no interior minimum has no margin).
    """

    def __init__(self, bvp, native: CompileOptions | None = None):
        """``native`` with ``functions``: the margin function compiled to C too."""
        self.bvp, self.sysm = bvp, bvp.system
        self._outs, self._pos = [], 0
        self.layout = [self._segment(k, idx) for k, idx in sorted(_pieces_of(bvp.problem).items())]
        self.fn = ca.Function("vdbvp_margins", [bvp.w_sym, bvp.p_sym], [self._flatten()])
        del self._outs
        self._fast = compiled_function(self.fn, native)

    def _put(self, expr) -> int:
        expr = ca.SX(expr)
        self._outs.append(expr)
        self._pos += expr.numel()
        return self._pos - expr.numel()

    def _segment(self, k: int, idx: list) -> dict:
        bvp, sysm = self.bvp, self.sysm
        trip = bvp.problem.pieces[idx[0]][0]
        rec = {"k": k, "trip": trip, "pieces": idx,
               "T": self._put(sum(bvp.duration_expr(i) for i in idx))}
        if len(idx) == 2:
            rec["cut"] = self._put(ca.vertcat(*[bvp.duration_expr(i) for i in idx]))
        fn = sysm.numeric().inside.get(trip.mode)
        if fn is not None:
            rec["inside"] = self._inside_nodes(idx, fn, list(sysm.inside[trip.mode]))
        if not _is_wrap(sysm, trip):
            rec["boundary"] = self._boundary_exprs(k, trip, bvp.end_expr(idx[-1]))
        return rec

    def _inside_nodes(self, idx, fn, labels):
        """Inside values at every node of the segment's pieces; node positions kept."""
        bvp = self.bvp
        cols, pi, ta = [], [], []
        for i in idx:
            m = bvp.meshes[i]
            ws, _ = bvp.segment_unknowns(bvp.w_sym, i)
            for kk, Z in m.intervals(ws):
                for r in range(m.d + 1):
                    cols.append(fn(Z[:, r], bvp.p_sym))
                    pi.append(i)
                    ta.append(m.mesh[kk] + m.h[kk] * m.c[r])
            cols.append(fn(m.end(ws), bvp.p_sym))
            pi.append(i)
            ta.append(1.0)
        first = self._put(ca.vertcat(*cols))
        pi, ta = np.array(pi), np.array(ta)
        # a split's cut is the end of one part and the start of the next: keep one,
        # and no margin there (the condition holds the cut on the boundary)
        keep = np.ones(len(ta), bool)
        keep[1:] = ~((pi[1:] != pi[:-1]) & (ta[1:] == 0.0))
        kept = pi[keep]
        cuts = set(np.nonzero(kept[1:] != kept[:-1])[0].tolist())
        return first, len(cols), labels, pi, ta, keep, cuts

    def _boundary_exprs(self, k, trip, y_end):
        sysm, prob = self.sysm, self.bvp.problem
        y = sysm.y
        tr = sysm.transitions[(trip.mode, trip.event)]
        rate = ca.jtimes(sysm.events[trip.event], y, sysm.modes[trip.mode])
        o_rate = self._put(tr.direction * ca.substitute(rate, y, y_end))
        y_new = ca.substitute(sysm.resets[tr.reset], y, y_end)
        guards = []
        for rule in tr.rules:
            if rule.guards:
                g = ca.substitute(ca.vertcat(*rule.guards), y, y_new)
                guards.append((rule.mode, self._put(g), g.numel()))
            else:
                guards.append((rule.mode, None, 0))
        nxt = prob.triplets[k % len(prob.triplets)]
        return o_rate, guards, nxt.mode

    # ---- the flat layout
    def _flatten(self):
        """Keys in the order the mapping lists them, and one output vector holding, in
        key order, the margins (the guard rule on expressions) and their times, and
        each inside condition's node values, times and interior-minimum flags."""
        raw, w = ca.vertcat(*self._outs), self.bvp.w_sym
        bvp = self.bvp
        dur = [w[o + m.nvar] for o, m in zip(bvp.offsets, bvp.meshes)]
        # bvp.start_time on expressions: the phase state, or 0 for an autonomous system
        t0 = 0.0 if bvp.k_phase is None else w[bvp.offsets[0] + bvp.k_phase]
        start, cum = [], 0
        for d in dur:                              # the orbit's own time at each piece
            start.append(t0 + cum)
            cum = cum + d
        start_v, dur_v = ca.vertcat(*start), ca.vertcat(*dur)
        self.keys, self._trips, vals, times = [], [], [], []
        series, inside = [], []
        for rec in self.layout:
            k, trip, idx = rec["k"], rec["trip"], rec["pieces"]

            def add(key, value=0, time=0):
                self.keys.append(key)
                self._trips.append(trip.name)
                vals.append(value)
                times.append(time)
                return len(self.keys) - 1
            add(MarginKey(k, MarginKind.DURATION), raw[rec["T"]], start[idx[0]])
            if "cut" in rec:
                for j, part in enumerate("ab"):
                    add(MarginKey(k, MarginKind.CUT, part), raw[rec["cut"] + j], start[idx[j]])
            if "inside" in rec:
                o, ncols, labels, pi, ta, keep, cuts = rec["inside"]
                nodes = np.nonzero(keep)[0]
                at = pi[nodes].tolist()
                # whole columns: one CasADi call each, not one per node
                ts = start_v[at, 0] + ca.DM(ta[nodes]) * dur_v[at, 0]
                for j, label in enumerate(labels):
                    inside.append(add(MarginKey(k, MarginKind.INSIDE, label), np.nan))
                    series.append((raw[(o + nodes * len(labels) + j).tolist(), 0], ts, cuts))
            if "boundary" in rec:
                o_rate, guards, target = rec["boundary"]
                t_end = start[idx[-1]] + dur[idx[-1]]
                add(MarginKey(k, MarginKind.TRANSVERSAL, trip.event), raw[o_rate], t_end)
                lowest = [(mode, ca.mmin(raw[og: og + ng]) if og is not None else np.inf)
                          for mode, og, ng in guards]
                add(MarginKey(k, MarginKind.GUARD, f"{trip.mode} -> {target}"),
                    guard_margin(lowest, target, ca.fmin), t_end)
        self.index = {key: i for i, key in enumerate(self.keys)}
        self._inside_keys = np.array(inside, int)
        self._present = np.ones(len(self.keys), bool)     # inside ones: where found
        self._present[self._inside_keys] = False
        return self._pack(vals, times, series)

    def _pack(self, vals, times, series):
        """The output vector; offsets of its parts and of each inside series kept."""
        K, cs, ts, flags, self._series, n_c = len(vals), [], [], [], [], 0
        for n, (c, t, cuts) in enumerate(series):
            m = c.numel()
            self._series.append((n_c, m))
            n_c += m
            # interior minima: no neighbour lower (never at an end or a cut)
            mid = (c[1: m - 1] <= c[0: m - 2]) * (c[1: m - 1] <= c[2: m]) if m > 2 else ca.SX(0, 1)
            for q in cuts:
                if 0 < q < m - 1:
                    mid[q - 1] = 0
            flags += [ca.SX(0)] + ([mid, ca.SX(0)] if m > 1 else [])
            cs.append(c)
            ts.append(t)
        self._off = {"c": 2 * K}
        self._off["t"] = self._off["c"] + n_c
        self._off["f"] = self._off["t"] + n_c
        self._s_id = np.concatenate([np.full(m, n) for n, (_, m) in enumerate(self._series)]) \
            if series else np.zeros(0, int)
        return ca.vertcat(*[ca.SX(x) for x in vals + times], *cs, *ts, *flags)

    def values(self, w, p) -> tuple:
        """(values, times, present) in the order of ``keys``; absent margins are NaN."""
        out = self._fast(w, p)[0].copy()
        K, off = len(self.keys), self._off
        vals, times, present = out[:K], out[K: 2 * K], self._present.copy()
        if len(self._inside_keys):                 # NaN until a minimum is found
            for j in np.flatnonzero(out[off["f"]: off["f"] + len(self._s_id)]).tolist():
                self._refine(out, j, vals, times, present)
        return vals, times, present

    def _refine(self, out, j, vals, times, present) -> None:
        """Node j is an interior minimum of its series: the parabola's minimum there is
        a candidate; the smallest (value, time) of a series is its margin."""
        c, t = out[self._off["c"] + j - 1:], out[self._off["t"] + j - 1:]
        val, tm = _parabola_min(t[:3], c[:3])
        key = self._inside_keys[self._s_id[j]]
        if not present[key] or (val, tm) < (vals[key], times[key]):
            present[key], vals[key], times[key] = True, val, tm

    def __call__(self, w, p) -> "MarginMap":
        """{MarginKey: Margin} at unknowns ``w`` and parameters ``p``."""
        return MarginMap(self, *self.values(w, p))


def node_margins(bvp) -> "NodeMargins":
    """The (interpreted) NodeMargins of a DiscreteBVP, built once for all its users."""
    nm = bvp.derived.get("node_margins")
    if nm is None:
        nm = bvp.derived["node_margins"] = NodeMargins(bvp)
    return nm


class MarginMap(Mapping):
    """Read-only {MarginKey: Margin} over one flat evaluation; Margins built on demand."""

    def __init__(self, nm: NodeMargins, vals, times, present):
        self._nm, self._index = nm, nm.index
        self._vals, self._present = vals.tolist(), present.tolist()   # plain floats: fast lookups
        self._times = times

    def __getitem__(self, key: MarginKey) -> Margin:
        i = self._index[key]
        if not self._present[i]:
            raise KeyError(key)
        return Margin(key, self._nm._trips[i], self._vals[i], float(self._times[i]))

    def value(self, key: MarginKey) -> float:
        """The margin's value; NaN when it is absent."""
        i = self._index.get(key)
        return self._vals[i] if i is not None and self._present[i] else math.nan

    @property
    def flat(self) -> list:
        """Every value in the order of ``NodeMargins.keys`` (``index``), NaN where absent."""
        return [v if here else math.nan for v, here in zip(self._vals, self._present)]

    def __iter__(self):
        keys = self._nm.keys
        return (keys[i] for i, here in enumerate(self._present) if here)

    def __len__(self) -> int:
        return sum(self._present)


def _pieces_of(problem) -> dict:
    """Signature segment (1-based) -> indices of its BVP pieces (two where split)."""
    out = {}
    for i, seg in enumerate(problem.piece_segments):
        out.setdefault(seg + 1, []).append(i)
    return out


def _parabola_min(ts, vs):
    """Minimum of the parabola through three points (the middle one lowest)."""
    (t0, t1, t2), (v0, v1, v2) = ts, vs
    if not t0 < t1 < t2:                  # a segment of zero length
        return float(v1), float(t1)
    d1, d2 = (v1 - v0) / (t1 - t0), (v2 - v1) / (t2 - t1)
    a = (d2 - d1) / (t2 - t0)
    if not a > 0:
        return float(v1), float(t1)
    tm = min(max(0.5 * (t0 + t1) - d1 / (2 * a), t0), t2)
    return float(v0 + d1 * (tm - t0) + a * (tm - t0) * (tm - t1)), float(tm)
