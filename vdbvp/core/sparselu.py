"""Sparse LU for many matrices of one pattern (the Jacobians along a branch).

SuperLU (scipy) chooses the pivot order once: a column order (COLAMD) and
row pivots at the first matrix. The fill pattern of that order is computed
here, and every later matrix is refactorised in C with the same order and
pattern (what KLU calls a refactorisation): no pivot search, no symbolic
work, a few microseconds at a few hundred unknowns. A pivot that falls below
``tau`` times the largest entry left in its column fails the check; the
order is then chosen afresh at the current matrix (``repivots`` counts
that). Without a working compiler every factorisation is SuperLU's
(:attr:`SparseLU.fallback` says why).
"""

from __future__ import annotations

import ctypes
import heapq

import numpy as np
from scipy.sparse import csc_matrix
from scipy.sparse.linalg import splu

from .compiled import BuildError, CompileOptions, build_library, warn_fallback

C_SOURCE = r"""
#include <math.h>
#ifdef __GNUC__
#pragma GCC optimize ("O2")   /* loops: -O2 whatever the flags of generated code around */
#endif
/* One pivot order and fill pattern (Python's SparseLU owns every array).
   B (A permuted), column j: rows Bi[Bp[j]..Bp[j+1]) taking A's nonzeros ax[Bmap[.]].
   U column j: rows Ui (< j, ascending) with Ux, diagonal Ud[j]; L column j: rows Li
   (> j) with Lx (unit diagonal); B[pr[i], pc[j]] = A[i, j]. x, y: n of work, x zero. */
typedef struct {
    int n;
    const int *Bp, *Bi, *Bmap, *Up, *Ui, *Lp, *Li, *pr, *pc;
    double *Ux, *Ud, *Lx, *x, *y;
    double tau;
    int bad;
} vdbvp_lu;

/* 0: done; 1: a pivot below tau * the largest entry under it; 2: zero or not finite
   (lu->bad is the column). */
int vdbvp_lu_factor(vdbvp_lu *lu, const double *ax)
{
    double *x = lu->x;
    for (int j = 0; j < lu->n; j++) {
        for (int p = lu->Bp[j]; p < lu->Bp[j + 1]; p++) x[lu->Bi[p]] = ax[lu->Bmap[p]];
        for (int q = lu->Up[j]; q < lu->Up[j + 1]; q++) {
            int k = lu->Ui[q];
            double ukj = x[k];
            lu->Ux[q] = ukj;
            x[k] = 0.0;
            if (ukj != 0.0)
                for (int r = lu->Lp[k]; r < lu->Lp[k + 1]; r++) x[lu->Li[r]] -= lu->Lx[r] * ukj;
        }
        double piv = x[j], big = 0.0;
        x[j] = 0.0;
        lu->Ud[j] = piv;
        for (int r = lu->Lp[j]; r < lu->Lp[j + 1]; r++) {
            double v = fabs(x[lu->Li[r]]);
            if (v > big) big = v;
        }
        if (!(fabs(piv) > 0.0) || !isfinite(piv) || fabs(piv) < lu->tau * big) {
            for (int r = lu->Lp[j]; r < lu->Lp[j + 1]; r++) x[lu->Li[r]] = 0.0;
            lu->bad = j;
            return (fabs(piv) > 0.0 && isfinite(piv)) ? 1 : 2;
        }
        for (int r = lu->Lp[j]; r < lu->Lp[j + 1]; r++) {
            lu->Lx[r] = x[lu->Li[r]] / piv;
            x[lu->Li[r]] = 0.0;
        }
    }
    return 0;
}

/* A out = b: y[pr[i]] = b[i]; L U y = y; out[j] = y[pc[j]]. */
void vdbvp_lu_solve(vdbvp_lu *lu, const double *b, double *out)
{
    int n = lu->n;
    double *y = lu->y;
    for (int i = 0; i < n; i++) y[lu->pr[i]] = b[i];
    for (int j = 0; j < n; j++) {
        double yj = y[j];
        if (yj != 0.0)
            for (int r = lu->Lp[j]; r < lu->Lp[j + 1]; r++) y[lu->Li[r]] -= lu->Lx[r] * yj;
    }
    for (int j = n - 1; j >= 0; j--) {
        double yj = y[j] / lu->Ud[j];
        y[j] = yj;
        if (yj != 0.0)
            for (int q = lu->Up[j]; q < lu->Up[j + 1]; q++) y[lu->Ui[q]] -= lu->Ux[q] * yj;
    }
    for (int j = 0; j < n; j++) out[j] = y[lu->pc[j]];
}
"""


class LUStruct(ctypes.Structure):
    """The C side's ``vdbvp_lu``: addresses of the arrays a SparseLU keeps alive."""

    _fields_ = ([("n", ctypes.c_int)] +
                [(f, ctypes.c_void_p) for f in ("Bp", "Bi", "Bmap", "Up", "Ui", "Lp", "Li",
                                                "pr", "pc", "Ux", "Ud", "Lx", "x", "y")] +
                [("tau", ctypes.c_double), ("bad", ctypes.c_int)])


class SingularMatrix(RuntimeError):
    """No usable pivot: the matrix is singular (to rounding) at these values."""


def _i32(a) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.int32)


def fill_pattern(Bp: np.ndarray, Bi: np.ndarray, n: int) -> tuple:
    """Patterns of L and U of B = L U without pivoting: column j's rows are the
    reach of B's column j through the L columns before it (ascending order)."""
    Lrows = [None] * n
    Up, Ui, Lp, Li = [0], [], [0], []
    for j in range(n):
        rows = set(Bi[Bp[j]: Bp[j + 1]].tolist())
        heap = [r for r in rows if r < j]
        heapq.heapify(heap)
        while heap:
            k = heapq.heappop(heap)
            for r in Lrows[k]:
                if r not in rows:
                    rows.add(r)
                    if r < j:
                        heapq.heappush(heap, r)
        Ui += sorted(r for r in rows if r < j)
        Lrows[j] = sorted(r for r in rows if r > j)
        Li += Lrows[j]
        Up.append(len(Ui))
        Lp.append(len(Li))
    return _i32(Up), _i32(Ui), _i32(Lp), _i32(Li)


class SparseLU:
    """LU of matrices with CasADi's column-compressed pattern (``colind``, ``row``)."""

    def __init__(self, colind, row, n: int, compile: CompileOptions | None = None,
                 tau: float = 0.01, lib=None):
        """``lib``: a library holding C_SOURCE already (else one is built when
        ``compile`` is given; None: SuperLU for every factorisation)."""
        self.n, self.tau = n, tau
        self.colind, self.row = np.asarray(colind), np.asarray(row)
        self.repivots, self.fallback, self._lib = 0, None, None
        self._order = None                         # (pr, pc, Bp, Bi, Bmap, Up, Ui, Lp, Li)
        self._lu = None                            # SuperLU object on the fallback path
        if lib is None and compile is not None:
            try:
                lib = build_library(C_SOURCE, "vdbvp_lu", compile)
            except BuildError as exc:
                self.fallback = str(exc)
                warn_fallback("sparse LU", self.fallback)
        elif lib is None:
            self.fallback = "no CompileOptions given"
        if lib is not None:
            self._bind(lib)

    def _bind(self, lib) -> None:
        self._factor_c, self._solve_c = lib.vdbvp_lu_factor, lib.vdbvp_lu_solve
        self._factor_c.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
        self._factor_c.restype = ctypes.c_int
        self._solve_c.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p]
        self._solve_c.restype = None
        self._lib = lib
        self._x, self._y = np.zeros(self.n), np.zeros(self.n)
        self._b, self._out = np.zeros(self.n), np.zeros(self.n)
        self._io = (self._b.ctypes.data, self._out.ctypes.data)
        self.struct = LUStruct(n=self.n, tau=self.tau)
        self.struct_ptr = ctypes.addressof(self.struct)
        self._vbuf = None

    @property
    def native(self) -> bool:
        return self._lib is not None

    def matrix(self, values) -> csc_matrix:
        return csc_matrix((np.asarray(values, float), self.row, self.colind), shape=(self.n, self.n))

    def factor(self, values: np.ndarray) -> None:
        """Factorise the matrix with these nonzeros; SingularMatrix when it is singular."""
        if self._lib is None:
            self._lu = splu(self.matrix(values))
            return
        if self._order is None or self._refactor(values):
            self.choose_order(values)
            if self._lib is None:                  # dropped by the check
                return
            status = self._refactor(values)
            if status:
                raise SingularMatrix(f"LU: no usable pivot in column {self.struct.bad}")

    def choose_order(self, values) -> None:
        """Pivot order by SuperLU at these values; the fill pattern of that order."""
        lu = splu(self.matrix(values))             # raises RuntimeError when singular
        pr, pc = _i32(lu.perm_r), _i32(lu.perm_c)     # B[pr[i], pc[j]] = A[i, j]
        source = np.argsort(pc)
        cols, rows, nz = [], [], []
        for j in range(self.n):
            a, b = self.colind[source[j]], self.colind[source[j] + 1]
            r = pr[self.row[a:b]]
            order = np.argsort(r)
            rows.append(r[order])
            nz.append(np.arange(a, b)[order])
            cols.append(b - a)
        Bp = _i32(np.concatenate([[0], np.cumsum(cols)]))
        Bi, Bmap = _i32(np.concatenate(rows)), _i32(np.concatenate(nz))
        Up, Ui, Lp, Li = fill_pattern(Bp, Bi, self.n)
        self._Ux, self._Ud, self._Lx = np.zeros(len(Ui)), np.zeros(self.n), np.zeros(len(Li))
        # the arrays stay alive in _order; the C struct gets their addresses
        self._order = (pr, pc, Bp, Bi, Bmap, Up, Ui, Lp, Li)
        arrays = dict(Bp=Bp, Bi=Bi, Bmap=Bmap, Up=Up, Ui=Ui, Lp=Lp, Li=Li, pr=pr, pc=pc,
                      Ux=self._Ux, Ud=self._Ud, Lx=self._Lx, x=self._x, y=self._y)
        for name, a in arrays.items():
            setattr(self.struct, name, a.ctypes.data)
        self.repivots += 1
        self._check(lu, values)

    def _check(self, lu, values) -> None:
        """The native refactorisation must solve as SuperLU does at the matrix that chose
        its order; a library that builds but computes something else is dropped."""
        b = np.linspace(1.0, 2.0, self.n)
        ok = self._refactor(values) == 0
        if ok:
            x, ref = self.solve(b), lu.solve(b)
            ok = bool(np.all(np.abs(x - ref) <= 1e-8 * (1 + np.abs(ref).max())))
        if not ok:
            self._lib, self._lu = None, lu
            self.fallback = "the native LU disagrees with SuperLU"
            warn_fallback("sparse LU", self.fallback)

    @property
    def ordered(self) -> bool:
        return self._order is not None

    def _refactor(self, values) -> int:
        if values is not self._vbuf:               # a new buffer: take its address once
            if values.dtype != np.float64 or not values.flags.c_contiguous:
                values = np.ascontiguousarray(values, dtype=float)
            self._vbuf, self._vptr = values, values.ctypes.data
        return self._factor_c(self.struct_ptr, self._vptr)

    def solve(self, b: np.ndarray) -> np.ndarray:
        if self._lib is None:
            return self._lu.solve(np.asarray(b, float))
        self._b[:] = b
        self._solve_c(self.struct_ptr, *self._io)
        return self._out.copy()
