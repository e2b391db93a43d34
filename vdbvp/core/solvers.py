"""Nonlinear solves with IPOPT, with the convergence check the toolkit relies on.

IPOPT's return status is checked *and* the residual is re-evaluated
independently: a result is returned only when both say converged.
"""

from __future__ import annotations

import enum

import casadi as ca
import numpy as np
from scipy.sparse.linalg import spsolve

from ..errors import SolverError


class Result(enum.Enum):
    """Outcome of a solve; the message says what to do about it."""

    SUCCESS = "converged"
    IPOPT_FAILED = ("IPOPT did not converge; try a closer initial guess (smaller continuation "
                    "step) or check that the signature exists at these parameters")
    RESIDUAL_TOO_LARGE = ("IPOPT reported success but the residual is above tolerance; "
                          "refine the mesh or tighten the IPOPT tolerances")

    @property
    def message(self) -> str:
        return self.value


def square_nlpsol(name: str, x, p, g, max_iter: int = 100) -> ca.Function:
    """IPOPT for the square system g(x, p) = 0 (f = 0): the one set of options.

    A limited-memory Hessian: the Hessian plays no role in a square solve, and
    building the exact one costs as much as the rest of the NLP.
    """
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.tol": 1e-10, "ipopt.constr_viol_tol": 1e-11, "ipopt.max_iter": max_iter,
            "ipopt.hessian_approximation": "limited-memory", "expand": True}
    return ca.nlpsol(name, "ipopt", {"x": x, "p": p, "f": 0, "g": g}, opts)


def check_interrupt(stats: dict) -> None:
    """Re-raise a Ctrl-C that CasADi's IPOPT caught (it returns NonIpopt_Exception_Thrown).

    With SX functions nothing else raises inside the solve, so this status is
    the user's interrupt; retrying the step would swallow it.
    """
    if stats.get("return_status") in ("NonIpopt_Exception_Thrown", "User_Requested_Stop"):
        raise KeyboardInterrupt


def polish(w, p, F, J, steps: int = 2):
    """Newton steps on F(w, p) = 0 while each cuts the residual tenfold.

    IPOPT stops at its constraint tolerance (~1e-11); these steps take the
    solution to the rounding floor of the discrete equations.
    """
    r = np.asarray(F(w, p)).ravel()
    for _ in range(steps):
        Jw = J(w, p).sparse()
        try:
            w_new = w - spsolve(Jw.tocsc(), r)
        except RuntimeError:
            break
        r_new = np.asarray(F(w_new, p)).ravel()
        if not np.all(np.isfinite(r_new)) or np.abs(r_new).max() > 0.1 * np.abs(r).max():
            break
        w, r = w_new, r_new
    return w


def solve_square(solver, F, w0, p, residual_tol: float, equation_name, what: str, J=None):
    """Solve the square system F(w, p) = 0 with an IPOPT ``nlpsol`` (f = 0, g = F).

    Returns (w, stats). Raises :class:`SolverError` naming IPOPT's status, the
    largest residual and the equation where it sits.
    """
    sol = solver(x0=w0, p=p, lbg=0, ubg=0)
    st = solver.stats()
    check_interrupt(st)
    w = np.asarray(sol["x"]).ravel()
    if J is not None and st.get("success", False):
        w = polish(w, p, F, J)
    res = np.asarray(F(w, p)).ravel()
    worst = int(np.argmax(np.abs(res))) if res.size else 0
    rmax = float(np.abs(res[worst])) if res.size else 0.0
    status = st.get("return_status", "?")
    stats = {"ipopt_status": status, "iterations": int(st.get("iter_count", -1)),
             "residual": rmax}
    if not st.get("success", False) or status != "Solve_Succeeded" or not np.isfinite(rmax):
        result = Result.IPOPT_FAILED
    else:
        result = Result.SUCCESS if rmax <= residual_tol else Result.RESIDUAL_TOO_LARGE
    if result is not Result.SUCCESS:
        raise SolverError(f"{what}: {result.message} (IPOPT status {status}, "
                          f"{stats['iterations']} iterations, largest residual {rmax:.3g} in "
                          f"'{equation_name(worst)}')", result, stats)
    stats["result"] = result.name
    return w, stats
