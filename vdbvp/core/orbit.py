"""Periodic orbits as sequences of segments, whichever method computed them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..errors import SimulationError, SolverError
from .model import HybridSystem
from .signature import classify, cyclic_modes

# smallest singular value of (period map Jacobian - I) below which a period-one
# orbit counts as one of a family: the simulator's finite differences are good
# to ~1e-6, the collocation Jacobian to rounding
ISOLATION_TOL = 1e-5


class NotIsolatedError(SimulationError, SolverError):
    """The period-one orbit is not isolated: it lies in a family of period-one orbits
    (a multiplier 1 of the period map), so no single orbit is the answer."""


def not_isolated(what: str, sigma: float) -> NotIsolatedError:
    return NotIsolatedError(
        f"{what}: not isolated: a family of period-one orbits (isolation {sigma:.2g} < "
        f"{ISOLATION_TOL:g}: the period map has a multiplier 1 or fixed points next to this "
        "one), e.g. an undamped oscillation whose free period divides the forcing period; "
        "change a parameter")


@dataclass
class Segment:
    """One smooth piece of an orbit, run in ``mode`` from ``t_start`` to ``t_end``.

    ``dense(t)`` returns the states followed by the running quadratures.
    ``event``/``reset`` end the segment; the period wrap uses the system's
    wrap event (h_2pi for the VDS).
    """

    mode: str
    t_start: float
    t_end: float
    event: str
    reset: str
    dense: Callable = field(repr=False)
    triplet: str | None = None

    def states(self, t: float) -> np.ndarray:
        """States at t (without quadratures where the dense output can skip them)."""
        fast = getattr(self.dense, "states", None)
        return np.asarray(fast(t)) if fast is not None else np.asarray(self.dense(t))

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start

    def as_dict(self) -> dict:
        return {"triplet": self.triplet, "mode": self.mode,
                "t_start": self.t_start, "t_end": self.t_end}


@dataclass
class Orbit:
    """A periodic orbit over one period [0, period], anchored at the section.

    ``segments`` are in time order and cut at t = 0 and t = period, as the
    paper anchors its signatures. ``solution`` is the BVPSolution a collocation
    orbit came from (its discrete sensitivities give the Floquet multipliers).
    """

    system: HybridSystem
    params: dict
    segments: list
    period: float
    method: str
    info: dict = field(default_factory=dict)
    solution: object = field(default=None, repr=False, compare=False)

    @property
    def signature(self) -> list:
        return [s.triplet or f"({s.mode},{s.event},{s.reset})" for s in self.segments]

    @property
    def cyclic_signature(self) -> list:
        """The signature without the artificial cut at t = 0 (no wrap triplets); empty
        for an orbit without events (a pure slip)."""
        wrap = self.system.wrap
        return [s.triplet for s in self.segments if (s.event, s.reset) != wrap]

    @property
    def bvp_signature(self) -> list:
        """The signature to continue this orbit with: the cyclic one, or, for an orbit
        without events, the anchored one (one segment ended by the wrap or section)."""
        return self.cyclic_signature or self.signature

    @property
    def cyclic_modes(self) -> tuple:
        return cyclic_modes([s.mode for s in self.segments])

    @property
    def orbit_type(self) -> str:
        return classify(self.system, self.cyclic_modes)

    @property
    def switch_times(self) -> list:
        """Times in (0, period) where the mode changes (physical events only)."""
        return [s.t_end for s, nxt in zip(self.segments, self.segments[1:])]

    def _quad_index(self, name: str | None) -> int:
        names = list(self.system.quadratures)
        if not names:
            raise ValueError(f"system {self.system.name} declares no quadrature")
        return len(self.system.states) + (names.index(name) if name else 0)

    def mean(self, name: str | None = None) -> float:
        """Mean over one period of a quadrature's integrand (default: the first)."""
        k = self._quad_index(name)
        total = sum(s.dense(s.t_end)[k] - s.dense(s.t_start)[k] for s in self.segments)
        return float(total / self.period)

    def output(self, name: str) -> float:
        """A named output of the system (see ``HybridSystem.output``) on this orbit."""
        out = self.system.outputs.get(name)
        if out is None:
            known = ", ".join(self.system.outputs) or "none"
            raise ValueError(f"system {self.system.name} has no output {name!r} (outputs: {known})")
        if out.reduce == "mean":
            return self.mean(name)
        return _extreme(self, out.expr, 1.0 if out.reduce == "max" else -1.0)

    @property
    def outputs(self) -> dict:
        """Every named output: {name: value}."""
        return {name: self.output(name) for name in self.system.outputs}

    def sample(self, n: int = 400) -> tuple[np.ndarray, np.ndarray, list]:
        """Times, states (rows) and mode names over one period, segment by segment."""
        ts, ys, ms = [], [], []
        for s in self.segments:
            m = max(2, int(np.ceil(n * s.duration / self.period)))
            for t in np.linspace(s.t_start, s.t_end, m):
                ts.append(t)
                ys.append(s.dense(t)[: len(self.system.states)])
                ms.append(s.mode)
        return np.array(ts), np.array(ys), ms

    def state_at(self, t: float) -> np.ndarray:
        """States at any time t; the periodic state is returned unwrapped (= t)."""
        n = len(self.system.states)
        r = t % self.period
        seg = next((s for s in self.segments if r <= s.t_end), self.segments[-1])
        y = np.array(seg.dense(r)[:n], float)
        k = self.system.phase_index
        if k is not None:
            y[k] += t - r
        return y

    def displacement(self, t, name: str | None = None) -> np.ndarray:
        """Quadrature (e.g. x) at times t >= 0 over any number of periods, x(0) = 0."""
        k = self._quad_index(name)
        t = np.atleast_1d(np.asarray(t, float))
        offsets, start = [], 0.0
        for s in self.segments:            # running integral at each segment start
            offsets.append(start)
            start += s.dense(s.t_end)[k] - s.dense(s.t_start)[k]
        per_period = start
        out = np.empty_like(t)
        for i, ti in enumerate(t):
            n, r = divmod(ti, self.period)
            j = next((j for j, s in enumerate(self.segments) if r <= s.t_end), -1)
            s = self.segments[j]
            out[i] = n * per_period + offsets[j] + s.dense(r)[k] - s.dense(s.t_start)[k]
        return out

    def as_dict(self) -> dict:
        outputs = self.outputs
        return {"system": self.system.name, "parameters": dict(self.params),
                "signature": self.signature, "orbit_type": self.orbit_type,
                "segments": [s.as_dict() for s in self.segments],
                **outputs, "outputs": outputs, "method": self.method}


def _shifted(seg: Segment, shift: float, k: int, t0: float, t1: float, triplet, event, reset):
    """Piece [t0, t1] of ``seg`` moved by ``-shift`` in time (phase state too)."""
    def dense(t, fn=seg.dense):
        z = np.array(fn(t + shift), float)
        z[k] -= shift
        return z
    for attr in ("states", "refined_states"):
        fast = getattr(seg.dense, attr, None)
        if fast is not None:
            def states(t, fast=fast):
                z = np.array(fast(t + shift), float)
                z[k] -= shift
                return z
            setattr(dense, attr, states)
    return Segment(seg.mode, t0 - shift, t1 - shift, event, reset, dense, triplet)


def anchor(system: HybridSystem, segs: list, period: float, k: int) -> list:
    """Cut a cyclic chain of segments (continuous times over one period) at t = 0 mod period.

    The piece that runs into the cut gets the system's wrap triplet (I5-I7 for
    the VDS), as the paper anchors its signatures.
    """
    t_a = segs[0].t_start
    c = np.ceil(t_a / period - 1e-12) * period
    if abs(c - t_a) < 1e-11:            # already starts on the section
        out = [_shifted(s, c, k, s.t_start, s.t_end, s.triplet, s.event, s.reset) for s in segs]
        out[0].t_start, out[-1].t_end = 0.0, period
        return out
    j = next(j for j, s in enumerate(segs) if s.t_end > c)
    cut = segs[j]
    wrap_ev, wrap_rs = system.wrap or ("section", "section")
    trip = system.triplet_for(cut.mode, wrap_ev, wrap_rs)
    after = [_shifted(cut, c, k, c, cut.t_end, cut.triplet, cut.event, cut.reset)]
    after += [_shifted(s, c, k, s.t_start, s.t_end, s.triplet, s.event, s.reset)
              for s in segs[j + 1:]]
    before = [_shifted(s, c - period, k, s.t_start, s.t_end, s.triplet, s.event, s.reset)
              for s in segs[:j]]
    before.append(_shifted(cut, c - period, k, cut.t_start, c, trip.name if trip else None,
                           wrap_ev, wrap_rs))
    out = after + before
    out[0].t_start, out[-1].t_end = 0.0, period
    return out


def _extreme(orbit: Orbit, expr, sign: float, samples: int = 48) -> float:
    """max (sign +1) or min (sign -1) of expr(y, p) over the orbit: Chebyshev samples of
    each segment, the best refined by a bounded scalar search; where the dense output
    offers ``refined_states`` (collocation), the value at the extremum is taken from it."""
    import casadi as ca
    from scipy.optimize import minimize_scalar
    sysm = orbit.system
    f = ca.Function("out", [sysm.y, sysm.p], [expr])
    p = sysm.parameter_vector(orbit.params)
    n = len(sysm.states)
    best, where = -np.inf, None
    x = 0.5 * (1 - np.cos(np.linspace(0, np.pi, samples)))
    for seg in orbit.segments:
        def g(t, seg=seg):
            return sign * float(f(seg.states(t)[:n], p))
        ts = seg.t_start + x * seg.duration
        vals = [g(t) for t in ts]
        q = int(np.argmax(vals))
        if vals[q] > best:
            best, where = vals[q], (seg, ts[q])
        if 0 < q < samples - 1:
            r = minimize_scalar(lambda t: -g(t), bounds=(ts[q - 1], ts[q + 1]), method="bounded",
                                options={"xatol": 1e-12})
            if -float(r.fun) > best:
                best, where = -float(r.fun), (seg, float(r.x))
    refine = getattr(where[0].dense, "refined_states", None) if where else None
    if refine is not None:           # the argmax is good to ~1e-8, the value then to ~1e-16
        best = sign * float(f(np.asarray(refine(where[1]))[:n], p))
    return sign * best
