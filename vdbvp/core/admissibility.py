"""Is a fixed-signature orbit a true orbit of the Filippov system?

A BVP solution of a given signature solves the segment equations whether or
not the system would really follow that sequence of modes. It is admissible
when every margin below is positive:

* ``duration``: each segment has positive length;
* the mode's ``inside`` conditions (e.g. v > 0 in forward slip, |sin t| <=
  eps f_n in stick) at interior local minima (and at the artificial t = 0
  cut of an anchored orbit); a physical segment end is judged by the two
  margins that follow, so a zero is not counted twice;
* ``transversal``: each physical event is crossed in its direction, i.e.
  direction * dh/dt > 0 at the segment's end;
* ``guard``: the mode entered at each boundary is the one the transition
  rules select (the first rule whose guards are all positive).

A margin passing through zero under continuation is a sliding bifurcation
(crossing-sliding: a guard; adding-sliding: an interior stick minimum; a
vanishing segment: a duration).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from .orbit import Orbit


@dataclass(frozen=True)
class Margin:
    segment: int          # 1-based, in the orbit's anchored order
    triplet: str | None
    condition: str
    value: float
    t: float


@dataclass
class Admissibility:
    margins: list
    tol: float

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


def admissibility(orbit: Orbit, samples: int = 48, tol: float = 1e-9,
                  active_tol: float = 1e-8) -> Admissibility:
    sysm = orbit.system
    num = sysm.numeric()
    p = sysm.parameter_vector(orbit.params)
    n = len(sysm.states)
    segs = orbit.segments
    margins = []
    wraps = [bool(sysm.wrap) and (s.event, s.reset) == sysm.wrap for s in segs]
    for i, seg in enumerate(segs, start=1):
        wrap_end, wrap_start = wraps[i - 1], wraps[i - 2]
        margins.append(Margin(i, seg.triplet, "duration", seg.duration, seg.t_start))
        fn = num.inside.get(seg.mode)
        if fn is not None and seg.duration > 0:
            labels = list(sysm.inside[seg.mode])

            def cond(t, fn=fn, seg=seg):
                return np.asarray(fn(seg.states(t)[:n], p)).ravel()
            # Chebyshev-spaced samples resolve the segment ends, where minima sit
            x = 0.5 * (1 - np.cos(np.linspace(0, np.pi, samples)))
            ts = seg.t_start + x * seg.duration
            vals = np.array([cond(t) for t in ts])
            for j, label in enumerate(labels):
                # end values count only at the artificial wrap cut: a physical
                # boundary is judged by the guard and transversality margins
                cands = [(v, t) for v, t, cut in ((vals[0, j], ts[0], wrap_start),
                                                  (vals[-1, j], ts[-1], wrap_end))
                         if cut and abs(v) > active_tol]
                for q in range(1, samples - 1):
                    if vals[q, j] <= vals[q - 1, j] and vals[q, j] <= vals[q + 1, j]:
                        r = minimize_scalar(lambda t: cond(t)[j], bounds=(ts[q - 1], ts[q + 1]),
                                            method="bounded", options={"xatol": 1e-12})
                        cands.append((float(r.fun), float(r.x)))
                if cands:
                    v, t = min(cands)
                    margins.append(Margin(i, seg.triplet, label, float(v), t))
        if sysm.wrap and (seg.event, seg.reset) == sysm.wrap:
            continue
        tr = sysm.transitions.get((seg.mode, seg.event))
        y_end = seg.dense(seg.t_end)[:n]
        rate = float(num.event_rate(seg.event, seg.mode)(y_end, p))
        margins.append(Margin(i, seg.triplet, f"transversal {seg.event}", tr.direction * rate,
                              seg.t_end))
        nxt = segs[i % len(segs)]
        y_new = np.asarray(num.reset[tr.reset](y_end, p)).ravel()
        margins.append(Margin(i, seg.triplet, f"guard: {seg.mode} -> {nxt.mode}",
                              _guard_margin(num, tr.rules, nxt.mode, y_new, p), seg.t_end))
    return Admissibility(margins, tol)


def _guard_margin(num, rules, target: str, y, p) -> float:
    return guard_margin([(rule.mode, num.guard_values(rule, y, p).min() if rule.guards
                          else np.inf) for rule in rules], target)


def guard_margin(lowest: list, target: str) -> float:
    """> 0 iff the rules pick ``target``: its guards hold and every earlier rule fails.

    ``lowest``: (mode, smallest guard value, +inf for an unguarded rule) in rule order.
    """
    m = np.inf
    for mode, low in lowest:
        if mode == target:
            return float(min(m, low))
        m = min(m, -low)
    return -np.inf


class NodeMargins:
    """The margins of :func:`admissibility` for a DiscreteBVP, from one CasADi call.

    Inside conditions are evaluated at every collocation node; an interior
    local minimum is refined by the parabola through its node and neighbours.
    Cheap enough to monitor at every continuation step. Segments are numbered
    as in the signature (the two parts of a split segment are one segment).
    """

    def __init__(self, bvp):
        import casadi as ca
        sysm, prob = bvp.system, bvp.problem
        self.bvp, self.sysm = bvp, sysm
        num = sysm.numeric()
        y, p = sysm.y, sysm.p
        w = bvp.w_sym
        outs, self.layout = [], []
        pos = [0]                                     # flat index of the next output

        def put(expr):
            expr = ca.SX(expr)
            outs.append(expr)
            pos[0] += expr.numel()
            return pos[0] - expr.numel()
        pieces_of = {}
        for i, (trip, lab, _) in enumerate(prob.pieces):
            pieces_of.setdefault(int(lab[3:].rstrip("ab")), []).append(i)
        self.segments = sorted(pieces_of)
        for k in self.segments:
            idx = pieces_of[k]
            trip = prob.pieces[idx[0]][0]
            rec = {"k": k, "trip": trip, "pieces": idx}
            T = sum(bvp.duration_expr(i) for i in idx)
            rec["T"] = put(T)
            fn = num.inside.get(trip.mode)
            if fn is not None:
                cols, taus = [], []
                t_off = 0
                for i in idx:
                    m = bvp.meshes[i]
                    ws, Ti = bvp.segment_unknowns(w, i)
                    for kk, Z in m.intervals(ws):
                        for r in range(m.d + 1):
                            cols.append(fn(Z[:, r], p))
                            taus.append((i, m.mesh[kk] + m.h[kk] * m.c[r]))
                    cols.append(fn(m.end(ws), p))
                    taus.append((i, 1.0))
                first = put(cols[0])
                for col in cols[1:]:
                    put(col)
                rec["inside"] = (first, len(cols), list(sysm.inside[trip.mode]))
                pi = np.array([i for i, _ in taus])
                ta = np.array([tau for _, tau in taus])
                # the cut of a split segment appears as the end of one part and the
                # start of the next: keep one
                keep = np.ones(len(taus), bool)
                keep[1:] = ~((pi[1:] != pi[:-1]) & (ta[1:] == 0.0))
                # the cut itself is held on the boundary by its condition: no margin there
                kept_pi = pi[keep]
                cuts = set(np.nonzero(kept_pi[1:] != kept_pi[:-1])[0].tolist())
                rec["taus"] = (pi, ta, keep, cuts)
            y_end = bvp.end_expr(idx[-1])
            if not (sysm.wrap and (trip.event, trip.reset) == sysm.wrap):
                tr = sysm.transitions[(trip.mode, trip.event)]
                rate = ca.jtimes(sysm.events[trip.event], y, sysm.modes[trip.mode])
                rec["transversal"] = put(tr.direction * ca.substitute(rate, y, y_end))
                y_new = ca.substitute(sysm.resets[tr.reset], y, y_end)
                nxt = prob.triplets[k % len(prob.triplets)]
                guards = []
                for rule in tr.rules:
                    if rule.guards:
                        g = ca.substitute(ca.vertcat(*rule.guards), y, y_new)
                        guards.append((rule.mode, put(g), g.numel()))
                    else:
                        guards.append((rule.mode, None, 0))
                rec["guards"] = (nxt.mode, guards, tr)
            self.layout.append(rec)
        self.fn = ca.Function("margins", [w, p], [ca.vertcat(*outs)])

    def __call__(self, w, p) -> dict:
        v = np.asarray(self.fn(w, p)).ravel()
        bvp = self.bvp
        out = {}
        dur_arr = np.array([w[o + m.nvar] for o, m in zip(bvp.offsets, bvp.meshes)], float)
        t0 = float(w[bvp.offsets[0] + bvp.k_phase])    # physical start time of every piece
        start_arr = t0 + np.concatenate([[0.0], np.cumsum(dur_arr)[:-1]])
        starts = dict(enumerate(start_arr))
        for rec in self.layout:
            k, trip = rec["k"], rec["trip"]
            t0 = starts[rec["pieces"][0]]
            out[(k, "duration")] = Margin(k, trip.name, "duration", v[rec["T"]], t0)
            if "inside" in rec:
                o, ncols, labels = rec["inside"]
                nl = len(labels)
                vals = v[o: o + ncols * nl].reshape(ncols, nl)
                pi, ta, keep, cuts = rec["taus"]
                ts = (start_arr[pi] + ta * dur_arr[pi])[keep]
                vals = vals[keep]
                for j, label in enumerate(labels):
                    best = None
                    c = vals[:, j]
                    mins = np.nonzero((c[1:-1] <= c[:-2]) & (c[1:-1] <= c[2:]))[0] + 1
                    for q in mins:
                        if q in cuts:
                            continue
                        vq, tq = _parabola_min(ts[q - 1: q + 2], c[q - 1: q + 2])
                        if best is None or vq < best[0]:
                            best = (vq, tq)
                    if best is not None:
                        out[(k, label)] = Margin(k, trip.name, label, float(best[0]), float(best[1]))
            if "transversal" in rec:
                t1 = start_arr[rec["pieces"][-1]] + dur_arr[rec["pieces"][-1]]
                out[(k, f"transversal {trip.event}")] = Margin(
                    k, trip.name, f"transversal {trip.event}", v[rec["transversal"]], t1)
                target, guards, tr = rec["guards"]
                m = guard_margin([(mode, v[o: o + ng].min() if o is not None else np.inf)
                                  for mode, o, ng in guards], target)
                label = f"guard: {trip.mode} -> {target}"
                out[(k, label)] = Margin(k, trip.name, label, float(m), t1)
        return out


def _parabola_min(ts, vs):
    """Minimum of the parabola through three points (the middle one lowest)."""
    (t0, t1, t2), (v0, v1, v2) = ts, vs
    if not t0 < t1 < t2:                  # a segment of zero length
        return v1, t1
    d1, d2 = (v1 - v0) / (t1 - t0), (v2 - v1) / (t2 - t1)
    a = (d2 - d1) / (t2 - t0)
    if not a > 0:
        return v1, t1
    tm = min(max(0.5 * (t0 + t1) - d1 / (2 * a), t0), t2)
    return v0 + d1 * (tm - t0) + a * (tm - t0) * (tm - t1), tm
