"""The numerical kernel of a corrector step: G(u), its Jacobian, their LU, the Newton loop.

Three levels, chosen by a :class:`~vdbvp.core.compiled.CompileOptions`:

* None: CasADi's evaluator on fixed buffers and SuperLU;
* ``CompileOptions()``: the same functions, a native LU refactorisation;
* ``CompileOptions(functions=True)``: one C library holding the generated G and
  its Jacobian, the LU and the chord-Newton loop (:data:`NEWTON_C`), so that a
  whole corrector step is one call from Python.

The loop in C is the one of :meth:`vdbvp.core.correctors.NewtonCorrector._newton`
(same tests, same order of operations), and returns the tangent of the
converged point from its last LU.
"""

from __future__ import annotations

import ctypes

import casadi as ca
import numpy as np

from .compiled import (BuildError, CompileOptions, FastFunction, agrees, build_library,
                       casadi_source, warn_fallback)
from .sparselu import C_SOURCE as LU_SOURCE, SparseLU

NEWTON_C = r"""
static double vdbvp_maxabs(const double *r, int n)
{
    double m = 0.0;
    for (int i = 0; i < n; i++) {
        double a = fabs(r[i]);
        if (isnan(a)) return a;
        if (a > m) m = a;
    }
    return m;
}

/* Chord-Newton on G(u; par) = 0 from u (overwritten by the iterates): the LU is
   kept while it cuts the residual fourfold. info = (iterations, residual,
   factorisations). 0: converged, tan = LU \ e_N; 1: diverged; 2: not converged in
   maxiter; 5: an evaluation failed; 10 + k: the LU returned k (1: repivot, 2: singular). */
int vdbvp_newton(vdbvp_lu *lu, double *u, const double *par, double tol, int maxiter,
                 double *r, double *jac, double *du, double *tan, casadi_int *iw,
                 double *w, double *info)
{
    const casadi_real *arg[VDBVP_SZ_ARG];
    casadi_real *res[VDBVP_SZ_RES];
    int n = lu->n, st;
    arg[0] = u;
    arg[1] = par;
    res[0] = r;
    res[1] = jac;
    info[0] = 0; info[2] = 1;
    if (vdbvp_gj(arg, res, iw, w, 0)) return 5;
    if ((st = vdbvp_lu_factor(lu, jac))) return 10 + st;
    double norm = vdbvp_maxabs(r, n);
    info[1] = norm;
    for (int it = 1; it <= maxiter; it++) {
        vdbvp_lu_solve(lu, r, du);
        double dmax = 0.0, umax = 0.0;
        for (int i = 0; i < n; i++) {
            u[i] -= du[i];
            if (fabs(du[i]) > dmax) dmax = fabs(du[i]);
            if (fabs(u[i]) > umax) umax = fabs(u[i]);
        }
        if (vdbvp_g(arg, res, iw, w, 0)) return 5;
        double now = vdbvp_maxabs(r, n);
        info[0] = it;
        info[1] = now;
        if (!isfinite(now) || (it > 3 && now > 0.5 * norm)) return 1;
        int slow = now > 0.25 * norm;
        norm = now;
        if (norm <= 1e-12 || (norm <= tol && dmax <= 1e-10 * (1 + umax))) {
            for (int i = 0; i < n; i++) du[i] = 0.0;
            du[n - 1] = 1.0;
            vdbvp_lu_solve(lu, du, tan);
            return 0;
        }
        if (slow) {                          /* refresh the Jacobian here */
            if (vdbvp_gj(arg, res, iw, w, 0)) return 5;
            if ((st = vdbvp_lu_factor(lu, jac))) return 10 + st;
            info[2] += 1;
        }
    }
    return 2;
}
"""


class Kernel:
    """G(u, par) and its Jacobian (CasADi SX in ``u``, ``par``), their LU, the Newton loop."""

    def __init__(self, u, par, g, jac, native: CompileOptions | None):
        self.N = u.numel()
        fns = [ca.Function("vdbvp_g", [u, par], [g]), ca.Function("vdbvp_gj", [u, par], [g, jac])]
        lib, self.fallback = None, None
        if native is not None and native.functions:
            try:
                lib = build_library(self._source(fns), "vdbvp_kernel", native)
                if not all(agrees(FastFunction(fn, lib), fn) for fn in fns):
                    raise BuildError("the compiled residual differs from CasADi's")
            except BuildError as exc:
                lib, self.fallback = None, str(exc)
                warn_fallback("compiled corrector kernel", self.fallback)
        self.g, self.gj = (FastFunction(fn, lib, self.fallback) for fn in fns)
        sp = jac.sparsity()
        self.lu = SparseLU(sp.colind(), sp.row(), self.N, native, lib=lib)
        self.compiled = lib is not None
        if self.compiled:
            self._bind_newton(lib, fns[1])

    @staticmethod
    def _source(fns) -> str:
        sz_arg = max(fn.sz_arg() for fn in fns)
        sz_res = max(fn.sz_res() for fn in fns)
        return "\n".join([casadi_source(fns), LU_SOURCE, f"#define VDBVP_SZ_ARG {sz_arg}",
                          f"#define VDBVP_SZ_RES {sz_res}", NEWTON_C])

    def _bind_newton(self, lib, gj) -> None:
        f = lib.vdbvp_newton
        f.restype = ctypes.c_int
        N = self.N
        self._u, self._par = np.zeros(N), np.zeros(2 * N)
        self._du, self._tan, self._info = np.zeros(N), np.zeros(N), np.zeros(3)
        self._iw = np.zeros(max(self.g._iw.size, self.gj._iw.size), np.int64)
        self._w = np.zeros(max(self.g._w.size, self.gj._w.size))
        r, self._jac = self.gj.outs
        P = ctypes.c_void_p                       # ctypes objects made once: a cheap call
        head = (P(self.lu.struct_ptr), P(self._u.ctypes.data), P(self._par.ctypes.data))
        tail = tuple(P(a.ctypes.data) for a in (r, self._jac, self._du, self._tan, self._iw,
                                                self._w, self._info))
        self._newton = lambda tol, maxiter: f(*head, ctypes.c_double(tol),
                                              ctypes.c_int(maxiter), *tail)

    # ---- pieces
    def residual(self, u, par) -> np.ndarray:
        return self.g(u, par)[0].copy()

    def factor(self, u, par) -> np.ndarray:
        """LU of the Jacobian at (u, par); the residual there (one evaluation)."""
        r, jac = self.gj(u, par)
        self.lu.factor(jac)
        return r.copy()

    def newton(self, u_pred, t, tol: float, maxiter: int) -> tuple | None:
        """The whole chord-Newton loop in C from u_pred along t:
        (status, u, iterations, residual, tangent or None); None when the native LU
        was dropped (the caller runs the loop in Python).

        A pivot the fixed order cannot take is handled here: the order is chosen
        afresh (SuperLU) at the Jacobian of the iterate and the loop rerun.
        """
        N = self.N
        for attempt in range(2):
            self._u[:] = u_pred
            self._par[:N] = u_pred
            self._par[N:] = t
            if not self.lu.ordered:
                self.lu.choose_order(self.gj(u_pred, self._par)[1])
            if not self.lu.native:
                return None
            status = self._newton(tol, maxiter)
            if status in (11, 12) and attempt == 0:
                self.lu.choose_order(self._jac)   # raises when SuperLU finds it singular
                continue
            break
        it, res = int(self._info[0]), float(self._info[1])
        return status, self._u.copy(), it, res, self._tan.copy() if status == 0 else None
