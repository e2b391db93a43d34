"""Correctors of a pseudo-arclength step, as strategy objects.

The system to solve is G(u) = [F(u); t.W(u - u_pred)] = 0 (:class:`ArclengthSystem`):
the manifold's equations plus the arclength condition along the predictor's
tangent t, in the weighted inner product W of the manifold. A
:class:`Corrector` takes that system, a predicted point and the tolerance on
the residual, and returns the corrected point and the iteration count, or
raises :class:`CorrectorError`. It never returns an unconverged point.

* :class:`IpoptCorrector`: IPOPT on the square NLP (the robust default; the
  predictor and tangent are NLP parameters, so a step rebuilds nothing);
* :class:`NewtonCorrector`: chord-Newton, falling back to IPOPT when it fails.

Both evaluate G and its Jacobian on fixed buffers (one call returns the
residual and the Jacobian's nonzeros) and factorise with
:class:`~vdbvp.core.sparselu.SparseLU` (a native refactorisation when a C
compiler works, SuperLU otherwise); ``native`` (a
:class:`~vdbvp.core.compiled.CompileOptions`) says what to build, None builds
nothing. ``CompileOptions(functions=True)`` also compiles the problem's own
functions, the fastest corrector. Choose one by object (``NewtonCorrector()``)
or by name (``corrector("newton")``).
"""

from __future__ import annotations

import abc
import hashlib
import math
from collections import OrderedDict

import casadi as ca
import numpy as np
from scipy.sparse import csr_matrix, vstack
from scipy.sparse.linalg import spsolve

from ..errors import SolverError, VdbvpError
from .compiled import CompileOptions
from .kernel import Kernel
from .solvers import check_interrupt, square_nlpsol

DEFAULT_NATIVE = CompileOptions()      # the native LU only: built once per machine


class CorrectorError(SolverError):
    """A corrector did not converge; the atlas halves the step."""


_NEWTON_STATUS = {1: "diverged", 2: "did not converge", 5: "could not evaluate the residual",
                  11: "needs a pivot order it cannot get", 12: "met a singular Jacobian"}


class ArclengthSystem:
    """G(u; u_pred, t) = [F(u); t.W(u - u_pred)], its Jacobian and an LU of it.

    The LU is the last one :meth:`factor` made (at ``lu_at`` = (u, t)); the
    corrector's last LU may serve the next tangent (``reuse``).
    """

    def __init__(self, manifold, native: CompileOptions | None = DEFAULT_NATIVE):
        u, F = manifold.u, manifold.F
        N = u.numel()
        if F.numel() != N - 1:
            raise VdbvpError(f"continuation needs n equations in n+1 unknowns; got "
                             f"{F.numel()} equations in {N} unknowns")
        self.N, self.manifold, self.native = N, manifold, native
        self.weights = np.ones(N) if manifold.weights is None else np.asarray(manifold.weights)
        # u and F may be an equal earlier manifold's: the symbols of g and its Jacobian
        self.u, self._F, self.par, self.g, self._jac = _arclength_symbols(
            u, F, self.weights, manifold.constants)
        self.G = ca.Function("G", [self.u, self.par], [self.g])
        self.JG = ca.Function("JG", [self.u, self.par], [self._jac])
        self._JF = None                      # only the singular tangent needs it
        self._kernel = None
        self.lu = None
        self.lu_at = None                    # (u, t bytes) of the LU (u None: a Newton iterate)
        self._lu_fresh = False               # made by this step's corrector?
        self._tan = None                     # the compiled loop's tangent from that LU
        self._e = np.zeros(N)
        self._e[-1] = 1.0
        self.cache = {}                      # per-corrector objects (an IPOPT solver)

    @property
    def JF(self) -> ca.Function:
        """dF/du (built on first use: ~10 ms of ca.jacobian per manifold)."""
        if self._JF is None:
            self._JF = ca.Function("JF", [self.u], [ca.jacobian(self._F, self.u)])
        return self._JF

    @property
    def kernel(self) -> Kernel:
        """Built on first use: a continuation that never runs compiles nothing."""
        if self._kernel is None:
            self._kernel = Kernel(self.u, self.par, self.g, self._jac, self.native)
            self.lu = self._kernel.lu
        return self._kernel

    def params(self, u_pred: np.ndarray, t: np.ndarray) -> np.ndarray:
        return np.concatenate([u_pred, t])

    def residual(self, u: np.ndarray, par: np.ndarray) -> np.ndarray:
        return self.kernel.residual(u, par)

    def jacobian(self, u: np.ndarray, par: np.ndarray):
        """JG as a scipy CSC matrix (CasADi's own column-compressed pattern)."""
        return self.kernel.lu.matrix(self.kernel.gj(u, par)[1])

    def factor(self, u: np.ndarray, par: np.ndarray, for_tangent: bool = False) -> np.ndarray:
        """LU of JG at (u, par), kept for solves; returns the residual G(u) (one call)."""
        try:
            r = self.kernel.factor(u, par)
        except RuntimeError as exc:          # SuperLU's or SparseLU's "singular"
            raise CorrectorError(f"corrector: singular Jacobian ({exc})") from None
        self.lu_at = (u.copy(), par[self.N:].tobytes())
        self._lu_fresh, self._tan = not for_tangent, None
        return r

    def solve(self, b: np.ndarray) -> np.ndarray:
        x = self.lu.solve(b)
        if not np.isfinite(x).all():
            raise CorrectorError("corrector: the linear solve gave non-finite values")
        return x

    def newton(self, u_pred: np.ndarray, t: np.ndarray, tol: float, maxiter: int):
        """The compiled chord-Newton loop (``native.functions``): (u, iterations), or
        None when it cannot run natively; its last LU and the tangent from it serve
        the next :meth:`tangent` (reuse)."""
        try:
            out = self.kernel.newton(u_pred, t, tol, maxiter)
        except RuntimeError as exc:          # SuperLU found the Jacobian singular
            raise CorrectorError(f"corrector: singular Jacobian ({exc})") from None
        if out is None:
            return None
        status, u, it, res, tan = out
        self.lu_at, self._lu_fresh, self._tan = (None, t.tobytes()), True, tan
        if status:
            self._lu_fresh = False
            raise CorrectorError(f"corrector: Newton {_NEWTON_STATUS.get(status, status)} "
                                 f"(residual {res:.3g} after {it} iterations)")
        return u, it

    def polish(self, u: np.ndarray, par: np.ndarray, steps: int = 2) -> np.ndarray:
        """Chord steps on G with the LU at u while each cuts the residual tenfold (as
        :func:`~vdbvp.core.solvers.polish` does with a fresh Jacobian per step, here on
        the buffers and LU of this system)."""
        try:
            r = self.factor(u, par)
        except CorrectorError:
            return u
        for _ in range(steps):
            try:
                u_new = u - self.solve(r)
            except CorrectorError:
                break
            r_new = self.residual(u_new, par)
            if not np.all(np.isfinite(r_new)) or np.abs(r_new).max() > 0.1 * np.abs(r).max():
                break
            u, r = u_new, r_new
        # the next tangent is factored at u itself: one a polish step away moved the TG
        # point of problems/family-eps.yaml at ad1 enough to lose it (test_families)
        self.lu_at, self._lu_fresh, self._tan = None, False, None
        return u

    def norm(self, v: np.ndarray) -> float:
        return math.sqrt(float(v @ (self.weights * v)))

    def tangent(self, u: np.ndarray, t_prev: np.ndarray, reuse: bool = False) -> np.ndarray:
        """Null vector of JF(u), oriented along t_prev: [JF; (W t_prev)^T] t = e_N.

        An LU at exactly (u, t_prev) is used as it is. ``reuse``: take the
        corrector's last LU (a Jacobian a chord step away from u): accurate
        enough to predict and to measure angles, not to locate folds.
        """
        try:
            at = self.lu_at
            same_t = at is not None and at[1] == t_prev.tobytes()
            fresh = reuse and self._lu_fresh and same_t
            if fresh and self._tan is not None:
                t = self._tan                # the compiled loop solved for it already
            else:
                if not (fresh or (same_t and at[0] is not None and np.array_equal(at[0], u))):
                    self.factor(u, self.params(u, t_prev), for_tangent=True)
                t = self.solve(self._e)
            self._lu_fresh, self._tan = False, None
        except RuntimeError:              # singular: fall back to a least-squares view
            J = csr_matrix(self.JF(u).sparse())
            A = vstack([J, csr_matrix((self.weights * t_prev).reshape(1, -1))]).tocsc()
            t = spsolve(A, self._e)
        norm = self.norm(t)
        if not math.isfinite(norm) or norm == 0:
            raise CorrectorError("tangent: the Jacobian is singular here")
        return t / norm


SHARED_SYSTEMS = 32          # arclength systems kept for equal manifolds
_SHARED: OrderedDict = OrderedDict()


def _arclength_symbols(u, F, weights: np.ndarray, constants=None) -> tuple:
    """(u, F, par, g, dg/du) of G = [F; t.W(u - u_pred)]. The Jacobian costs ~60 ms
    (its arclength row is dense), and a discovery continues the same problem many
    times: a manifold whose F has the same algorithm (CasADi's serialisation of it,
    constants included) and the same weights takes the symbols made for the first.
    ``constants`` (q, values): F's symbols q are held at values, substituted after
    the cache, so that manifolds differing only in them share one Jacobian."""
    q = constants[0] if constants else ca.SX(0, 1)
    key = hashlib.sha256(ca.Function("F", [u, q], [F]).serialize().encode()
                         + np.asarray(weights, float).tobytes()).digest()
    hit = _SHARED.pop(key, None)
    if hit is None:
        N = u.numel()
        up, tp = ca.SX.sym("u_pred", N), ca.SX.sym("t", N)
        g = ca.vertcat(F, ca.dot(tp * ca.DM(weights), u - up))
        hit = (u, F, ca.vertcat(up, tp), g, ca.jacobian(g, u), q)
    _SHARED[key] = hit                      # most recent last
    if len(_SHARED) > SHARED_SYSTEMS:
        _SHARED.popitem(last=False)
    u, F, par, g, jac, q = hit
    if q.numel():
        F, g, jac = _held(u, par, F, g, jac, q, constants[1])
    return u, F, par, g, jac


def _held(u, par, F, g, jac, q, values) -> tuple:
    """F, g and the Jacobian at q = values. Substituting gives the graph built with the
    values as constants (simplified alike, up to exact sign moves), except where a
    value cancels a term (a zero factor): there the Jacobian of the constants has
    fewer nonzeros, and it is taken itself."""
    F, g, jac = ca.substitute([F, g, jac], [q], [ca.DM(values)])
    if ca.Function("g", [u, par], [g]).sparsity_jac(0, 0) != jac.sparsity():
        jac = ca.jacobian(g, u)
    return F, g, jac


class Corrector(abc.ABC):
    """Contract: ``correct(system, u_pred, t, tol)`` returns ``(u, iterations)`` with
    max |G(u)| <= tol, or raises CorrectorError; KeyboardInterrupt passes through."""

    name = "?"
    native: CompileOptions | None = DEFAULT_NATIVE

    @abc.abstractmethod
    def correct(self, system: ArclengthSystem, u_pred: np.ndarray, t: np.ndarray,
                tol: float) -> tuple:
        ...


class IpoptCorrector(Corrector):
    """IPOPT on the square system; Newton steps only when IPOPT's point misses ``tol``."""

    name = "ipopt"

    def __init__(self, max_iter: int = 30, native: CompileOptions | None = DEFAULT_NATIVE):
        self.max_iter, self.native = max_iter, native

    def _solver(self, system: ArclengthSystem):
        key = ("ipopt", self.max_iter)
        if key not in system.cache:
            system.cache[key] = square_nlpsol("corrector", system.u, system.par, system.g,
                                              self.max_iter)
        return system.cache[key]

    def correct(self, system, u_pred, t, tol):
        solver = self._solver(system)
        par = system.params(u_pred, t)
        sol = solver(x0=u_pred, p=par, lbg=0, ubg=0)
        st = solver.stats()
        check_interrupt(st)
        u = np.asarray(sol["x"]).ravel()
        ok = st.get("success", False)
        if ok:
            # always: a point only just inside tol moves margins that vanish together
            # (a fold where a segment vanishes, family-eps at ad1) enough to flip a sign
            u = system.polish(u, par)
        res = np.abs(system.residual(u, par))
        worst = float(res.max())
        if not ok or not worst <= tol:
            k = int(np.argmax(res))
            describe = system.manifold.describe
            name = describe(k) if describe and k < system.N - 1 else "arclength"
            raise CorrectorError(f"corrector: IPOPT status {st.get('return_status')}, largest "
                                 f"residual {worst:.3g} in '{name}'")
        return u, int(st.get("iter_count", 0))


class NewtonCorrector(Corrector):
    """Chord-Newton: the LU is kept while it cuts the residual fourfold per
    iteration and refreshed otherwise; ``fallback`` (IPOPT) when it fails."""

    name = "newton"

    def __init__(self, maxiter: int = 12, fallback: Corrector | None = None,
                 native: CompileOptions | None = DEFAULT_NATIVE):
        self.maxiter, self.native = maxiter, native
        self.fallback = IpoptCorrector(native=native) if fallback is None else fallback
        self.stats = {"newton": 0, "fallbacks": 0}

    def correct(self, system, u_pred, t, tol):
        try:
            out = self._newton(system, u_pred, t, tol)
            self.stats["newton"] += 1
            return out
        except CorrectorError:
            if not self.fallback:
                raise
            self.stats["fallbacks"] += 1
            return self.fallback.correct(system, u_pred, t, tol)

    def _newton(self, system, u_pred, t, tol):
        if system.kernel.compiled:
            out = system.newton(u_pred, t, tol, self.maxiter)
            if out is not None:
                return out
        par = system.params(u_pred, t)
        u = u_pred.copy()
        r = system.factor(u, par)
        norm = np.abs(r).max()
        for it in range(1, self.maxiter + 1):
            du = system.solve(-r)
            u = u + du
            r = system.residual(u, par)
            new = np.abs(r).max()
            if not np.isfinite(new) or (it > 3 and new > 0.5 * norm):
                raise CorrectorError(f"corrector: Newton diverged (residual {new:.3g})")
            slow, norm = new > 0.25 * norm, new
            if norm <= 1e-12 or (norm <= tol and np.abs(du).max() <= 1e-10 * (1 + np.abs(u).max())):
                return u, it
            if slow:                                    # refresh the Jacobian here
                r = system.factor(u, par)
        raise CorrectorError(f"corrector: Newton did not converge in {self.maxiter} iterations "
                             f"(residual {norm:.3g})")


CORRECTORS = {"ipopt": IpoptCorrector, "newton": NewtonCorrector}


def corrector(choice: "str | Corrector | None" = None) -> Corrector:
    """A corrector from a name (``"ipopt"``, ``"newton"``) or an object (None: IPOPT)."""
    if choice is None:
        return IpoptCorrector()
    if isinstance(choice, Corrector):
        return choice
    if choice not in CORRECTORS:
        raise VdbvpError(f"unknown corrector {choice!r}; choose one of {', '.join(CORRECTORS)}")
    return CORRECTORS[choice]()
