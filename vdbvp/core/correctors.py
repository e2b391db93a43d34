"""Correctors of a pseudo-arclength step, as strategy objects.

The system to solve is G(u) = [F(u); t.W(u - u_pred)] = 0 (:class:`ArclengthSystem`):
the manifold's equations plus the arclength condition along the predictor's
tangent t, in the weighted inner product W of the manifold. A
:class:`Corrector` takes that system, a predicted point and the tolerance on
the residual, and returns the corrected point and the iteration count, or
raises :class:`CorrectorError`. It never returns an unconverged point.

* :class:`IpoptCorrector`: IPOPT on the square NLP (the robust default; the
  predictor and tangent are NLP parameters, so a step rebuilds nothing);
* :class:`NewtonCorrector`: chord-Newton with sparse LU on CasADi's own
  pattern, falling back to IPOPT when it fails.

Choose one by object (``NewtonCorrector()``) or by name (``corrector("newton")``).
"""

from __future__ import annotations

import abc

import casadi as ca
import numpy as np
from scipy.sparse import csc_matrix, csr_matrix, vstack
from scipy.sparse.linalg import splu, spsolve

from ..errors import SolverError, VdbvpError
from .solvers import check_interrupt, polish, square_nlpsol


class CorrectorError(SolverError):
    """A corrector did not converge; the atlas halves the step."""


class ArclengthSystem:
    """G(u; u_pred, t) = [F(u); t.W(u - u_pred)] and its Jacobian, with a cached LU."""

    def __init__(self, manifold):
        u, F = manifold.u, manifold.F
        N = u.numel()
        if F.numel() != N - 1:
            raise VdbvpError(f"continuation needs n equations in n+1 unknowns; got "
                             f"{F.numel()} equations in {N} unknowns")
        self.N, self.manifold = N, manifold
        self.weights = np.ones(N) if manifold.weights is None else np.asarray(manifold.weights)
        up, tp = ca.SX.sym("u_pred", N), ca.SX.sym("t", N)
        g = ca.vertcat(F, ca.dot(tp * ca.DM(self.weights), u - up))
        self.u, self.par, self.g = u, ca.vertcat(up, tp), g
        self.G = ca.Function("G", [u, self.par], [g])
        self.JG = ca.Function("JG", [u, self.par], [ca.jacobian(g, u)])
        self.JF = ca.Function("JF", [u], [ca.jacobian(F, u)])
        sp = self.JG.sparsity_out(0)
        self._pattern = (np.array(sp.row()), np.array(sp.colind()), (sp.size1(), sp.size2()))
        self._lu = None                      # (key, LU of JG) reused by tangent()
        self._lu_fresh = False               # made by this step's corrector?
        self.cache = {}                      # per-corrector objects (an IPOPT solver)

    def params(self, u_pred: np.ndarray, t: np.ndarray) -> np.ndarray:
        return np.concatenate([u_pred, t])

    def residual(self, u: np.ndarray, par: np.ndarray) -> np.ndarray:
        return np.asarray(self.G(u, par)).ravel()

    def jacobian(self, u: np.ndarray, par: np.ndarray) -> csc_matrix:
        """JG as a scipy CSC matrix, from CasADi's own column-compressed pattern."""
        row, colind, shape = self._pattern
        return csc_matrix((np.array(self.JG(u, par).nonzeros()), row, colind), shape=shape)

    def factor(self, u: np.ndarray, par: np.ndarray, for_tangent: bool = False):
        """LU of JG at (u, par); one made by a corrector may serve the next tangent."""
        key = (u.tobytes(), par[self.N:].tobytes())
        if self._lu is None or self._lu[0] != key:
            self._lu = (key, splu(self.jacobian(u, par)))
        self._lu_fresh = not for_tangent
        return self._lu[1]

    def norm(self, v: np.ndarray) -> float:
        return float(np.sqrt(v @ (self.weights * v)))

    def tangent(self, u: np.ndarray, t_prev: np.ndarray, reuse: bool = False) -> np.ndarray:
        """Null vector of JF(u), oriented along t_prev: [JF; (W t_prev)^T] t = e_N.

        ``reuse``: take the corrector's last LU (a Jacobian a chord step away
        from u): accurate enough to predict and to measure angles, not to
        locate folds.
        """
        rhs = np.zeros(self.N)
        rhs[-1] = 1.0
        try:
            # only an LU this step's corrector made (a chord step away from u) will do
            same = self._lu_fresh and self._lu[0][1] == t_prev.tobytes()
            lu = self._lu[1] if reuse and same else self.factor(u, self.params(u, t_prev),
                                                                for_tangent=True)
            self._lu_fresh = False
            t = lu.solve(rhs)
        except RuntimeError:              # singular: fall back to a least-squares view
            J = csr_matrix(self.JF(u).sparse())
            A = vstack([J, csr_matrix((self.weights * t_prev).reshape(1, -1))]).tocsc()
            t = spsolve(A, rhs)
        if not np.all(np.isfinite(t)):
            raise CorrectorError("tangent: the Jacobian is singular here")
        return t / self.norm(t)


class Corrector(abc.ABC):
    """Contract: ``correct(system, u_pred, t, tol)`` returns ``(u, iterations)`` with
    max |G(u)| <= tol, or raises CorrectorError; KeyboardInterrupt passes through."""

    name = "?"

    @abc.abstractmethod
    def correct(self, system: ArclengthSystem, u_pred: np.ndarray, t: np.ndarray,
                tol: float) -> tuple:
        ...


class IpoptCorrector(Corrector):
    name = "ipopt"

    def __init__(self, max_iter: int = 30):
        self.max_iter = max_iter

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
        if st.get("success", False):
            u = polish(u, par, system.G, system.JG)
        res = np.abs(system.residual(u, par))
        worst = float(res.max())
        if not st.get("success", False) or not worst <= tol:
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

    def __init__(self, maxiter: int = 12, fallback: Corrector | None = None):
        self.maxiter = maxiter
        self.fallback = IpoptCorrector() if fallback is None else fallback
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
        par = system.params(u_pred, t)
        u = u_pred.copy()
        r = system.residual(u, par)
        norm = np.abs(r).max()
        lu = None
        for it in range(1, self.maxiter + 1):
            try:
                if lu is None:
                    lu = system.factor(u, par)
                du = lu.solve(-r)
            except RuntimeError as exc:
                raise CorrectorError(f"corrector: singular Jacobian ({exc})")
            u = u + du
            r = system.residual(u, par)
            new = np.abs(r).max()
            if not np.isfinite(new) or (it > 3 and new > 0.5 * norm):
                raise CorrectorError(f"corrector: Newton diverged (residual {new:.3g})")
            if new > 0.25 * norm:
                lu = None                               # slow: refresh the Jacobian
            norm = new
            if norm <= 1e-12 or (norm <= tol and np.abs(du).max() <= 1e-10 * (1 + np.abs(u).max())):
                return u, it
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
