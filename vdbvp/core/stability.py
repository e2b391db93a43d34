"""Floquet stability along a continuation: cached multipliers and their monitors.

:class:`Stability` computes :func:`~vdbvp.core.floquet.floquet` of the
collocation solution at a point of a :class:`~vdbvp.core.continuation.Continuation`
once per point (the atlas evaluates its monitors at every new point and at
every trial point of a location, the CSV writer once more) and turns the test
functions of :func:`~vdbvp.core.floquet.bifurcation_functions` into atlas
monitors: a change of stability (ST), period doubling (PD) and Neimark-Sacker
(NS), located like any other special point. A failed computation is NaN for
the monitors (no crossing is claimed) and an unknown ``stable`` in the rows.
"""

from __future__ import annotations

import time
from collections import OrderedDict

import numpy as np

from .floquet import Floquet, bifurcation_functions, floquet
from .results import PointKind

# A test function this close to zero is taken as exactly zero: a neutral
# multiplier that stays on the unit circle (a continuum of rest states, say)
# must not flicker through zero with rounding and fake a crossing at each step.
NEUTRAL_BAND = 1e-12
CACHE_SIZE = 4096            # points kept (a few KB each); a branch has a few thousand

MONITORS = {"stability": (PointKind.ST, "stability: max |mu| - 1"),
            "PD": (PointKind.PD, "period doubling: det(P + I)"),
            "NS": (PointKind.NS, "Neimark-Sacker: prod(mu_i mu_j - 1)")}
_ORDER = {name: i for i, name in enumerate(MONITORS)}


class Stability:
    """Floquet multipliers at the points of one continuation, computed once per point."""

    def __init__(self, continuation, method: str = "collocation"):
        self.c, self.method = continuation, method
        self._cache: OrderedDict = OrderedDict()     # u bytes -> [Floquet, test functions]
        self.computed = 0            # multiplier computations done (not cache hits)
        self.seconds = 0.0

    def _entry(self, u: np.ndarray) -> list:
        key = np.asarray(u, float).tobytes()
        hit = self._cache.get(key)
        if hit is None:
            t0 = time.perf_counter()
            fl = floquet(self.c.solution(np.asarray(u, float)), self.method)
            self.seconds += time.perf_counter() - t0
            self.computed += 1
            hit = self._cache[key] = [fl, None]
            if len(self._cache) > CACHE_SIZE:
                self._cache.popitem(last=False)
        return hit

    def at(self, u: np.ndarray) -> Floquet:
        return self._entry(u)[0]

    def function(self, name: str, u: np.ndarray) -> float:
        """A test function at u (NaN when the multipliers are unknown)."""
        if name in MONITORS:
            return self.functions(u)[_ORDER[name]]
        return _banded(bifurcation_functions(self.at(u))[name])

    def functions(self, u: np.ndarray) -> list:
        """Every test function of MONITORS at u, in its order (one evaluation per point:
        the monitors ask at every point, a location again at its points)."""
        hit = self._entry(u)
        if hit[1] is None:
            f = bifurcation_functions(hit[0])
            hit[1] = [_banded(f[name]) for name in MONITORS]
        return hit[1]

    def watch(self, names=tuple(MONITORS)) -> None:
        """Add the non-terminal monitors ``names`` (keys of MONITORS) to the continuation;
        they share one evaluation of the test functions per point."""
        shared, order = self.functions, list(MONITORS)    # one bound method for the atlas
        for name in names:
            kind, what = MONITORS[name]
            self.c.watch(what, lambda u, name=name: self.function(name, u), kind, source=name,
                         vector=(shared, order.index(name)))


def _banded(v: float) -> float:
    return 0.0 if abs(v) < NEUTRAL_BAND else v


def stability_for(continuation) -> Stability:
    """The one Stability of a continuation (made on first use, kept on it), so that the
    monitors, the CSV rows and the HDF5 file share its cache."""
    st = getattr(continuation, "_stability", None)
    if st is None:
        st = Stability(continuation)
        continuation._stability = st
    return st


def stability_fields(fl: Floquet | None) -> dict:
    """The CSV columns: ``stable`` true/false ('' when unknown) and ``max_multiplier``
    (a float, '' when unknown). Never true for a failed computation."""
    if fl is None or not fl.ok:
        return {"stable": "", "max_multiplier": ""}
    return {"stable": "true" if fl.stable else "false", "max_multiplier": float(fl.max_modulus)}


def multipliers_text(fl: Floquet) -> str:
    """For people and run.json notes: the multipliers or why they are unknown."""
    if not fl.ok:
        return f"unknown ({fl.message})"
    return ", ".join(f"{m.real:.6g}" if abs(m.imag) < 1e-14 else f"{m:.6g}"
                     for m in fl.multipliers) or "none"

