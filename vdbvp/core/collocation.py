"""Gauss-Legendre collocation of one segment, dy/dtau = T f(y, p) on tau in [0, 1].

The settings (:class:`Collocation`) are kept apart from the model: a segment's
discretisation only needs the state dimension, a mesh and NCOL. On each mesh
interval the state is the polynomial of degree NCOL through the interval's
start value and its values at the NCOL Gauss-Legendre points; its value at the
interval's end must equal the next interval's start (continuity equations).
Keeping every interval's start as an unknown keeps the Jacobian banded:
eliminating it would chain each interval to all earlier ones and fill the
lower triangle. Mesh-point values are superconvergent, of order 2*NCOL.

Unknown layout of a segment: ``[interval k: start (n), Gauss values (NCOL*n)]``
for k = 0..NTST-1; the segment's end is the last polynomial at 1.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import VdbvpError


@dataclass(frozen=True)
class Collocation:
    """Discretisation settings: NTST mesh intervals of NCOL Gauss points per segment.

    ``tol`` is the target for the estimated error of the mesh-point values and
    durations; with ``adapt`` the mesh is equidistributed and NTST doubled
    until the estimate meets it (never beyond ``max_ntst``).
    """

    ntst: int = 6
    ncol: int = 5
    tol: float = 1e-11
    adapt: bool = True
    max_ntst: int = 96

    def __post_init__(self):
        if not isinstance(self.ncol, int) or not 2 <= self.ncol <= 7:
            raise VdbvpError(f"Collocation: ncol = {self.ncol!r} must be an integer in 2..7")
        if not isinstance(self.ntst, int) or self.ntst < 1:
            raise VdbvpError(f"Collocation: ntst = {self.ntst!r} must be a positive integer")
        if not self.tol > 0:
            raise VdbvpError(f"Collocation: tol = {self.tol!r} must be positive")
        if self.max_ntst < self.ntst:
            raise VdbvpError("Collocation: max_ntst must be >= ntst")


def gauss_coefficients(d: int):
    """Gauss-Legendre points on [0, 1] and the collocation matrices, to rounding.

    Nodes c = (0, tau_1..tau_d) of the interval polynomial. Returns tau,
    C[r, j] = L_r'(tau_j), D[r] = L_r(1), B[j] = Gauss weight of tau_j.
    (casadi.collocation_coeff loses up to 1e-11 at NCOL = 7, enough to spoil
    the 2*NCOL convergence of fine meshes, so they are built here.)
    """
    ld = np.longdouble                       # 80-bit where the platform has it
    x = np.polynomial.legendre.leggauss(d)[0].astype(ld)
    for _ in range(3):                       # Newton on P_d polishes the roots
        p0, p1 = np.ones_like(x), x.copy()
        for k in range(2, d + 1):
            p0, p1 = p1, ((2 * k - 1) * x * p1 - (k - 1) * p0) / k
        dp = d * (x * p1 - p0) / (x * x - 1)
        x = x - p1 / dp
    B = 1 / ((1 - x * x) * dp * dp)          # Gauss weights on [0, 1]
    tau = (x + 1) / 2
    c = np.concatenate([[ld(0)], tau])
    n = len(c)
    bw = np.array([1 / np.prod([c[r] - c[m] for m in range(n) if m != r]) for r in range(n)])
    # barycentric differentiation matrix: Dm[i, r] = L_r'(c_i)
    Dm = np.zeros((n, n), dtype=ld)
    for i in range(n):
        for r in range(n):
            if i != r:
                Dm[i, r] = (bw[r] / bw[i]) / (c[i] - c[r])
        Dm[i, i] = -Dm[i].sum()
    C = Dm[1:, :].T
    D = np.array([np.prod([(1 - c[m]) / (c[r] - c[m]) for m in range(n) if m != r])
                  for r in range(n)])
    tau, C, D, B = (np.asarray(a, dtype=float) for a in (tau, C, D, B))
    return tau, C, D, B


class SegmentMesh:
    """Collocation of one segment on a fixed mesh of [0, 1]."""

    def __init__(self, n: int, mesh, ncol: int):
        self.n, self.d = n, ncol
        self.mesh = np.asarray(mesh, float)
        if self.mesh[0] != 0 or abs(self.mesh[-1] - 1) > 1e-15 or np.any(np.diff(self.mesh) <= 0):
            raise VdbvpError("a segment mesh must increase strictly from 0 to 1")
        self.ntst = len(self.mesh) - 1
        self.h = np.diff(self.mesh)
        self.tau, self.C, self.D, self.B = gauss_coefficients(ncol)
        self.c = np.concatenate([[0.0], self.tau])        # local nodes of an interval
        self.nvar = n * self.ntst * (ncol + 1)

    @classmethod
    def uniform(cls, n: int, ntst: int, ncol: int) -> "SegmentMesh":
        return cls(n, np.linspace(0, 1, ntst + 1), ncol)

    # ---- symbolic / numeric (works for SX, MX and numpy)
    def intervals(self, w):
        """Yield (k, Z) with Z = [start | Gauss values] (n x (d+1)) per interval."""
        for k in range(self.ntst):
            yield k, self._interval(w, k)

    def _interval(self, w, k: int):
        n, m = self.n, self.n * (self.d + 1)
        chunk = w[k * m: (k + 1) * m]
        if isinstance(w, np.ndarray):
            return chunk.reshape(self.d + 1, n).T
        return ca.reshape(chunk, n, self.d + 1)

    def start(self, w):
        return w[0:self.n]

    def end(self, w):
        return self._interval(w, self.ntst - 1) @ self.D

    def residuals(self, w, T, p, f: ca.Function) -> list:
        """Collocation equations h y'(tau_j) = h T f(y(tau_j), p), per interval.

        Scaled by the interval length h so that the rounding floor of the
        residual does not grow as the mesh is refined.
        """
        out, prev = [], None
        for k, Z in self.intervals(w):
            if prev is not None:                       # continuity at the mesh point
                out.append(Z[:, 0] - prev @ self.D)
            dZ = Z @ self.C
            for j in range(self.d):
                out.append(dZ[:, j] - self.h[k] * T * f(Z[:, j + 1], p))
            prev = Z
        return out

    def integral(self, w, T, p, q: ca.Function):
        """T * integral over [0, 1] of q(y(tau), p), by the Gauss rule of each interval."""
        total = 0
        for k, Z in self.intervals(w):
            for j in range(self.d):
                total = total + self.h[k] * self.B[j] * q(Z[:, j + 1], p)
        return T * total

    # ---- numeric helpers on a solved segment
    def node_values(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """All nodes tau (interval starts, Gauss points, end) and states (rows)."""
        taus, ys = self.node_values_many(np.asarray(w, float)[None, :])
        return taus, ys[0]

    def node_values_many(self, W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``node_values`` of the rows of W (points x nvar) at once: (taus, states
        points x nodes x n)."""
        n, d = self.n, self.d
        taus = np.append((self.mesh[:-1, None] + self.h[:, None] * self.c).ravel(), 1.0)
        chunks = W.reshape(len(W), self.ntst * (d + 1), n)       # rows: nodes of intervals
        ends = np.array([Z.T @ self.D for Z in chunks[:, -(d + 1):, :]]).reshape(len(W), 1, n)
        return taus, np.concatenate([chunks, ends], axis=1)

    def polynomial(self, w: np.ndarray):
        """Callable tau -> state of the collocation polynomial (piecewise)."""
        Zs = [Z for _, Z in self.intervals(np.asarray(w, float))]
        c = self.c
        weights = np.array([1 / np.prod([c[r] - c[m] for m in range(len(c)) if m != r])
                            for r in range(len(c))])

        def poly(tau: float) -> np.ndarray:
            k = int(np.clip(np.searchsorted(self.mesh, tau, side="right") - 1, 0, self.ntst - 1))
            s = (tau - self.mesh[k]) / self.h[k]
            L = np.array([weights[r] * np.prod([s - c[m] for m in range(len(c)) if m != r])
                          for r in range(len(c))])
            return Zs[k] @ L
        return poly

    def top_derivative(self, w: np.ndarray) -> np.ndarray:
        """d-th tau-derivative of the polynomial on each interval (ntst x n)."""
        c, d = self.c, self.d
        lead = np.array([math.factorial(d) / np.prod([c[r] - c[m] for m in range(d + 1) if m != r])
                         for r in range(d + 1)])
        return np.array([(Z @ lead) / self.h[k] ** d
                         for k, Z in self.intervals(np.asarray(w, float))])

    def equidistributed(self, w: np.ndarray, ntst: int) -> np.ndarray:
        """A mesh of ``ntst`` intervals equidistributing |y^(d+1)|^(1/(d+1)), as AUTO does."""
        D = self.top_derivative(w)
        if self.ntst == 1:
            return np.linspace(0, 1, ntst + 1)
        jumps = np.linalg.norm(np.diff(D, axis=0), axis=1)          # at interior mesh points
        mid = 0.5 * (self.h[:-1] + self.h[1:])
        dd = np.concatenate([[jumps[0] / mid[0]], jumps / mid, [jumps[-1] / mid[-1]]])
        dens = 0.5 * (dd[:-1] + dd[1:]) ** (1.0 / (self.d + 1))       # per interval
        dens = np.maximum(dens, 1e-3 * max(dens.max(), 1e-300)) + 1e-300
        cum = np.concatenate([[0.0], np.cumsum(dens * self.h)])
        new = np.interp(np.linspace(0, cum[-1], ntst + 1), cum, self.mesh)
        new[0], new[-1] = 0.0, 1.0
        return new

    def resample(self, w: np.ndarray, other: "SegmentMesh") -> np.ndarray:
        """Unknowns on ``other``'s mesh interpolated from this polynomial."""
        return other.pack(self.polynomial(w))

    def pack(self, fn) -> np.ndarray:
        """Unknown vector from a callable tau -> state (an initial guess)."""
        parts = []
        for k in range(self.ntst):
            for cj in self.c:
                parts.append(np.asarray(fn(self.mesh[k] + self.h[k] * cj), float).ravel()[: self.n])
        return np.concatenate(parts)


# ------------------------------------------------------------ mesh adaptation
class MeshAdapter(abc.ABC):
    """How a segment's mesh is refined when the error estimate misses ``tol``
    (:func:`vdbvp.core.bvp.solve_accurate`).

    Contract: :meth:`mesh` returns the new mesh of one segment, ``ntst + 1``
    strictly increasing points from exactly 0 to exactly 1, from that segment's
    current mesh and unknowns ``w`` alone (so that a refinement is reproducible).
    """

    @abc.abstractmethod
    def mesh(self, segment: SegmentMesh, w: np.ndarray, ntst: int) -> np.ndarray:
        """The new mesh of ``ntst`` intervals."""


class Bisection(MeshAdapter):
    """Each interval cut into equal parts (``ntst`` a multiple of the current NTST):
    the old mesh points stay; also the reference of the error estimate."""

    def mesh(self, segment: SegmentMesh, w: np.ndarray, ntst: int) -> np.ndarray:
        if ntst % segment.ntst:
            raise VdbvpError(f"Bisection: {ntst} intervals are not a multiple of "
                             f"{segment.ntst}")
        return np.interp(np.linspace(0, segment.ntst, ntst + 1), np.arange(segment.ntst + 1),
                         segment.mesh)


class Equidistribution(MeshAdapter):
    """AUTO's rule: the intervals share |y^(d+1)|^(1/(d+1)) equally (the default)."""

    def mesh(self, segment: SegmentMesh, w: np.ndarray, ntst: int) -> np.ndarray:
        return segment.equidistributed(w, ntst)
