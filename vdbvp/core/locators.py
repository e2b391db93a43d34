"""Event location along a branch, as strategy objects.

An :class:`EventLocator` finds the arclength s in (a, b) where a scalar event
function of the corrected point vanishes. Every trial is a corrector solve,
so any monitor, smooth or not, works. The result always says how well it
went (:class:`~vdbvp.core.results.LocateStatus`): a point that did not meet
the tolerance is reported as such, never as located.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .correctors import CorrectorError
from .results import LocateStatus


@dataclass
class Located:
    s: float
    u: np.ndarray | None            # None when no solve in the bracket converged
    value: float                    # the event function at u
    status: LocateStatus
    bracket: tuple


class EventLocator(abc.ABC):
    """Contract: ``locate(correct_at, fn, a, fa, b, ub, fb, tol)`` with fa, fb of
    opposite signs (``ub`` the corrected point at b) returns a :class:`Located`;
    it never raises CorrectorError (a failed trial ends the search honestly)."""

    @abc.abstractmethod
    def locate(self, correct_at: Callable, fn: Callable, a: float, fa: float, b: float,
               ub: np.ndarray, fb: float, tol: float) -> Located:
        ...


class IllinoisLocator(EventLocator):
    """Regula falsi with the Illinois modification (halve the stale end's value)."""

    def __init__(self, max_iter: int = 60):
        self.max_iter = max_iter

    def locate(self, correct_at, fn, a, fa, b, ub, fb, tol):
        lo, hi = (a, b) if a < b else (b, a)
        # until a trial inside the bracket converges, nothing is located
        best = Located(b, ub, fb, LocateStatus.FAILED, (lo, hi))
        slope = abs(fb - fa) / abs(b - a) if b != a else 0.0
        side = 0
        for _ in range(self.max_iter):
            if abs(best.value) <= tol or _pinned(best, a, b, slope, tol):
                best.status = LocateStatus.LOCATED
                break
            if fa == fb or abs(b - a) < 1e-14:
                break
            s = b - fb * (b - a) / (fb - fa)
            try:
                us = correct_at(s)
            except CorrectorError:
                break
            fs = fn(us)
            if not np.isfinite(fs):
                break
            if abs(fs) <= abs(best.value) or best.status is LocateStatus.FAILED:
                best = Located(s, us, fs, LocateStatus.NOT_CONVERGED, best.bracket)
            if np.sign(fs) == np.sign(fb):
                b, fb = s, fs
                if side == -1:
                    fa /= 2
                side = -1
            else:
                a, fa = s, fs
                if side == 1:
                    fb /= 2
                side = 1
            best.bracket = (min(a, b), max(a, b))
        return best


def _pinned(best: Located, a: float, b: float, slope: float, tol: float) -> bool:
    """The sign change held in a bracket where the event function's linear model is
    below tol, and a trial's value within 10 tol: what is left is the function's own
    rounding (near a fold the corrected point, and so the monitor, is noisy), not a
    jump (whose values stay large)."""
    return (best.status is not LocateStatus.FAILED and abs(b - a) * slope <= tol
            and abs(best.value) <= 10 * tol)
