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
                return np.asarray(fn(seg.dense(t)[:n], p)).ravel()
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
    """> 0 iff the rules pick ``target``: its guards hold and every earlier rule fails."""
    def lowest(rule):
        return num.guard_values(rule, y, p).min() if rule.guards else np.inf
    m = np.inf
    for rule in rules:
        if rule.mode == target:
            return float(min(m, lowest(rule)))
        m = min(m, -lowest(rule))
    return -np.inf
