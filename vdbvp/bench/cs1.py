"""The benchmark problem cs1: the crossing-sliding curve of the VDS through
(phi, eps) = (2 pi/3, 0.718) at alpha = 0.456, and its closed form.

Every phase of the VDS integrates in closed form, so the condition of cs1
(the forward slip that starts at the stick exit h_f = 0 ends exactly where
h_b = 0) is a scalar equation in (eps, phi): :func:`cs1_residual`. A point
of either tool is judged by its distance in eps from that curve
(:func:`cs1_eps_error`). Nothing here uses the package's solvers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

ALPHA = 0.456
PHI0 = 2 * math.pi / 3            # the start of both tools' curves


def _stick_exit(eps: float, phi: float) -> float:
    """First upward zero of h_f = sin t - eps f_n in [0, 2 pi)."""
    def h_f(t):
        return np.sin(t) - eps * (1 + ALPHA * np.sin(t + phi))
    ts = np.linspace(0, 2 * math.pi, 2001)
    hv = h_f(ts)
    k = int(np.flatnonzero((hv[:-1] < 0) & (hv[1:] >= 0))[0])
    return brentq(h_f, ts[k], ts[k + 1], xtol=1e-15)


def _slip_end(v, t0: float, sign: float) -> float:
    """First zero of the slip velocity v(t) after t0 (sign: +1 forward, -1 backward)."""
    grid = np.linspace(t0 + 1e-3, t0 + 2 * math.pi, 4001)
    vals = sign * v(grid)
    j = int(np.flatnonzero((vals[:-1] > 0) & (vals[1:] <= 0))[0])
    return brentq(v, grid[j], grid[j + 1], xtol=1e-15)


def _forward(eps, phi, t0):
    def v(t):
        return np.cos(t0) - np.cos(t) - eps * ((t - t0) - ALPHA * (np.cos(t + phi) -
                                                                  np.cos(t0 + phi)))
    return v


def _backward(eps, phi, ts):
    def v(t):
        return np.cos(ts) - np.cos(t) + eps * ((t - ts) - ALPHA * (np.cos(t + phi) -
                                                                  np.cos(ts + phi)))
    return v


def cs1_residual(eps: float, phi: float) -> float:
    """h_b at the end of the forward slip that starts at the stick exit h_f = 0."""
    t0 = _stick_exit(eps, phi)
    ts = _slip_end(_forward(eps, phi, t0), t0, +1)
    return math.sin(ts) + eps * (1 + ALPHA * math.sin(ts + phi))


def cs1_eps_error(eps: float, phi: float) -> float:
    """|eps - eps*(phi)| from the closed-form condition, by a secant step."""
    g0, d = cs1_residual(eps, phi), 1e-7
    g1 = cs1_residual(eps + d, phi)
    return abs(g0 * d / (g1 - g0))


def max_eps_error(points) -> float:
    """Largest eps error over (eps, phi) pairs; a point the closed form cannot judge
    (no slip of this shape) counts as infinite error, never as none."""
    worst = 0.0
    for eps, phi in points:
        try:
            worst = max(worst, float(cs1_eps_error(eps, phi)))
        except (IndexError, ValueError):
            worst = math.inf
    return worst


@dataclass(frozen=True)
class Cs1Orbit:
    """The E4 orbit on cs1 at phi: stick exit t0, forward end ts, backward end te."""

    eps: float
    phi: float
    t0: float
    ts: float
    te: float

    @property
    def durations(self) -> tuple:
        return self.t0 - (self.te - 2 * math.pi), self.ts - self.t0, self.te - self.ts

    def velocity(self, t: float, part: str) -> float:
        slip = _forward(self.eps, self.phi, self.t0) if part == "forward" else \
            _backward(self.eps, self.phi, self.ts)
        return float(slip(t))


def cs1_orbit(phi: float = PHI0) -> Cs1Orbit:
    """The orbit on cs1 at ``phi`` in closed form (eps* by root finding)."""
    eps = brentq(lambda e: cs1_residual(e, phi), 0.70, 0.74, xtol=1e-15)
    t0 = _stick_exit(eps, phi)
    ts = _slip_end(_forward(eps, phi, t0), t0, +1)
    te = _slip_end(_backward(eps, phi, ts), ts, -1)
    return Cs1Orbit(eps, phi, t0, ts, te)
