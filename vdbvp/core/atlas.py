"""One-dimensional solution manifolds F(u) = 0, u in R^(n+1): a COCO-like atlas.

The atlas knows nothing about orbits. It takes a :class:`Manifold` (CasADi
expressions for F and the coordinates to report) and :class:`AtlasOptions`,
and returns a :class:`Branch` of charts (points with tangents), labelled at
special points. Corrector: pseudo-arclength, ``t.(u - u_pred) = 0`` added to
F, solved by IPOPT with the predictor and tangent passed as NLP parameters,
so a step rebuilds nothing. Events are located by Illinois regula falsi on the
arclength: every trial is a corrector solve, so any monitor, smooth or not, works.

Labels (as in COCO/AUTO): EP end point (box or closed loop), FP fold of a
parameter, UZ user value, MX corrector failure at the minimum step, and any
monitor name the caller declares as terminal or not.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np
from scipy.sparse import csc_matrix, csr_matrix, vstack
from scipy.sparse.linalg import splu, spsolve

from ..errors import SolverError, VdbvpError
from .solvers import polish


@dataclass(frozen=True)
class AtlasOptions:
    """Step control; every field maps onto a YAML key of a run's ``atlas`` block."""

    h0: float = 0.02
    h_min: float = 1e-5
    h_max: float = 0.1
    h_grow: float = 1.5
    max_steps: int = 2000
    angle_max: float = 0.2          # radians between successive tangents
    fast_iterations: int = 3        # corrector iterations at or below which h grows
    locate_tol: float = 1e-10
    residual_tol: float = 1e-9
    corrector: str = "ipopt"        # or "newton": sparse LU, IPOPT when it fails

    def __post_init__(self):
        if self.corrector not in ("ipopt", "newton"):
            raise VdbvpError(f"atlas: corrector must be 'ipopt' or 'newton', not {self.corrector!r}")
        if not 0 < self.h_min <= self.h0 <= self.h_max:
            raise VdbvpError("atlas: need 0 < h_min <= h0 <= h_max "
                             f"(got h_min={self.h_min}, h0={self.h0}, h_max={self.h_max})")
        if self.max_steps < 1:
            raise VdbvpError("atlas: max_steps must be >= 1")


@dataclass
class Monitor:
    """A scalar along the branch; a sign change is a special point ``label``."""

    name: str
    fn: Callable                    # u -> float
    label: str
    terminal: bool = False
    value: float = 0.0
    grace: int = 0                  # steps before its sign changes count (it starts at 0)


@dataclass
class Manifold:
    """F(u) = 0 with n equations in n+1 unknowns, plus named coordinates of u."""

    u: ca.SX
    F: ca.SX
    coords: dict                    # name -> index in u (reported parameters)
    boxes: dict = field(default_factory=dict)      # name -> (lo, hi)
    periodic: dict = field(default_factory=dict)   # name -> period
    monitors: list = field(default_factory=list)
    describe: Callable | None = None                # index -> equation name


@dataclass
class Chart:
    u: np.ndarray
    t: np.ndarray
    s: float
    label: str = ""
    note: str = ""
    iterations: int = 0
    h: float = 0.0
    seconds: float = 0.0            # wall time of the step that made this chart


@dataclass
class Branch:
    charts: list
    stop: str
    wall_time: float

    @property
    def special(self) -> list:
        return [c for c in self.charts if c.label]


class Atlas:
    """Continuation of a :class:`Manifold`; build once, :meth:`run` many times."""

    def __init__(self, manifold: Manifold, options: AtlasOptions = AtlasOptions()):
        self.m, self.opt = manifold, options
        u, F = manifold.u, manifold.F
        N = u.numel()
        if F.numel() != N - 1:
            raise VdbvpError(f"continuation needs n equations in n+1 unknowns; got "
                             f"{F.numel()} equations in {N} unknowns")
        self.N = N
        up, tp = ca.SX.sym("u_pred", N), ca.SX.sym("t", N)
        g = ca.vertcat(F, ca.dot(tp, u - up))
        self.G = ca.Function("G", [u, ca.vertcat(up, tp)], [g])
        self.JG = ca.Function("JG", [u, ca.vertcat(up, tp)], [ca.jacobian(g, u)])
        self.JF = ca.Function("JF", [u], [ca.jacobian(F, u)])
        self.Ff = ca.Function("F", [u], [F])
        self._nlp = (u, ca.vertcat(up, tp), g)
        self._solver = None
        self._lu = None                   # (key, LU of [JF(u); t]) reused by tangent()
        self.stats = {"newton": 0, "ipopt": 0, "fallbacks": 0}

    @property
    def solver(self):
        """The IPOPT corrector NLP, built on first use (once per manifold)."""
        if self._solver is None:
            u, par, g = self._nlp
            self._solver = ca.nlpsol(
                "corrector", "ipopt", {"x": u, "p": par, "f": 0, "g": g},
                {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                 "ipopt.tol": 1e-10, "ipopt.constr_viol_tol": 1e-11, "ipopt.max_iter": 30,
                 "ipopt.hessian_approximation": "limited-memory", "expand": True})
        return self._solver

    # ---- pieces
    def _jacobian(self, u: np.ndarray, par: np.ndarray):
        """JG as a scipy CSC matrix, from CasADi's own column-compressed pattern."""
        if not hasattr(self, "_pattern"):
            sp = self.JG.sparsity_out(0)
            self._pattern = (np.array(sp.row()), np.array(sp.colind()), (sp.size1(), sp.size2()))
        row, colind, shape = self._pattern
        data = np.array(self.JG(u, par).nonzeros())
        return csc_matrix((data, row, colind), shape=shape)

    def _factor(self, u: np.ndarray, par: np.ndarray):
        key = (u.tobytes(), par[self.N:].tobytes())
        if self._lu is None or self._lu[0] != key:
            self._lu = (key, splu(self._jacobian(u, par)))
        return self._lu[1]

    def tangent(self, u: np.ndarray, t_prev: np.ndarray, reuse: bool = False) -> np.ndarray:
        """Null vector of JF(u), oriented along t_prev: solve [JF; t_prev^T] t = e_N.

        ``reuse``: take the corrector's last LU (a Jacobian a chord step away
        from u): accurate enough to predict and to measure angles, not to
        locate folds.
        """
        rhs = np.zeros(self.N)
        rhs[-1] = 1.0
        try:
            lu = self._lu[1] if reuse and self._lu is not None and \
                self._lu[0][1] == t_prev.tobytes() else self._factor(u, np.concatenate([u, t_prev]))
            t = lu.solve(rhs)
        except RuntimeError:              # singular: fall back to a least-squares view
            J = csr_matrix(self.JF(u).sparse())
            A = vstack([J, csr_matrix(t_prev.reshape(1, -1))]).tocsc()
            t = spsolve(A, rhs)
        return t / np.linalg.norm(t)

    def correct(self, u_pred: np.ndarray, t: np.ndarray):
        """(u, iterations) or raise SolverError."""
        if self.opt.corrector == "newton":
            try:
                out = self._newton(u_pred, t)
                self.stats["newton"] += 1
                return out
            except SolverError:
                self.stats["fallbacks"] += 1
        self.stats["ipopt"] += 1
        return self._ipopt(u_pred, t)

    def _newton(self, u_pred: np.ndarray, t: np.ndarray, maxiter: int = 12):
        """Newton on [F; t.(u - u_pred)] = 0 with sparse LU; as strict as IPOPT's check.

        The LU is kept while it still cuts the residual fourfold per iteration
        (chord steps), and refreshed otherwise; tangent() reuses the last one.
        """
        par = np.concatenate([u_pred, t])
        u = u_pred.copy()
        r = np.asarray(self.G(u, par)).ravel()
        norm = np.abs(r).max()
        lu = None
        for it in range(1, maxiter + 1):
            try:
                if lu is None:
                    lu = self._factor(u, par)
                du = lu.solve(-r)
            except RuntimeError as exc:
                raise SolverError(f"corrector: singular Jacobian ({exc})")
            u = u + du
            r = np.asarray(self.G(u, par)).ravel()
            new = np.abs(r).max()
            if not np.isfinite(new) or (it > 3 and new > 0.5 * norm):
                raise SolverError(f"corrector: Newton diverged (residual {new:.3g})")
            if new > 0.25 * norm:
                lu = None                               # slow: refresh the Jacobian
            norm = new
            if norm <= 1e-12 or (norm <= self.opt.residual_tol and
                                 np.abs(du).max() <= 1e-10 * (1 + np.abs(u).max())):
                return u, it
        raise SolverError(f"corrector: Newton did not converge in {maxiter} iterations "
                          f"(residual {norm:.3g})")

    def _ipopt(self, u_pred: np.ndarray, t: np.ndarray):
        par = np.concatenate([u_pred, t])
        sol = self.solver(x0=u_pred, p=par, lbg=0, ubg=0)
        st = self.solver.stats()
        u = np.asarray(sol["x"]).ravel()
        if st.get("success", False):
            u = polish(u, par, self.G, self.JG)
        res = np.abs(np.asarray(self.G(u, par)).ravel())
        worst = float(res.max())
        if not st.get("success", False) or not worst <= self.opt.residual_tol:
            k = int(np.argmax(res))
            name = self.m.describe(k) if self.m.describe and k < self.N - 1 else "arclength"
            raise SolverError(f"corrector: IPOPT status {st.get('return_status')}, largest "
                              f"residual {worst:.3g} in '{name}'")
        return u, int(st.get("iter_count", 0))

    def initial(self, u0: np.ndarray, direction: np.ndarray) -> Chart:
        """Correct a start point with the tangent nearest ``direction``."""
        t = self.tangent(u0, direction)
        u, it = self.correct(u0, t)
        t = self.tangent(u, t)
        if t @ direction < 0:
            t = -t
        return Chart(u, t, 0.0, iterations=it)

    def coord(self, u: np.ndarray, name: str) -> float:
        return float(u[self.m.coords[name]])

    # ---- the run
    def run(self, start: Chart, label0: str = "EP", progress=None) -> Branch:
        opt, m = self.opt, self.m
        t0 = time.perf_counter()
        start.label = start.label or label0
        charts = [start]
        mon_prev = {mo.name: mo.fn(start.u) - mo.value for mo in m.monitors}
        fold_prev = {k: start.t[i] for k, i in m.coords.items()}
        h, cur = opt.h0, start
        stop = "max_steps"
        for step in range(opt.max_steps):
            t_step = time.perf_counter()
            try:
                u_pred = cur.u + h * cur.t
                u, it = self.correct(u_pred, cur.t)
                t = self.tangent(u, cur.t, reuse=True)
                angle = math.acos(max(-1.0, min(1.0, float(t @ cur.t))))
                if angle > opt.angle_max and h > opt.h_min:
                    raise SolverError(f"angle {angle:.3f} between tangents is too large")
            except SolverError as exc:
                if h <= opt.h_min:
                    charts.append(Chart(cur.u, cur.t, cur.s, "MX", str(exc)))
                    stop = f"MX: corrector failed at the minimum step ({exc})"
                    break
                h = max(opt.h_min, h / 2)
                continue
            new = Chart(u, t, cur.s + h, iterations=it, h=h)
            # special points between cur and new; a box exit first (monitors may
            # not be defined outside the box)
            events = []
            out = self._outside(u)
            if out:
                events.append(("EP", True, None, out))
            else:
                for mo in m.monitors:
                    v, v0 = mo.fn(u) - mo.value, mon_prev[mo.name]
                    if step < mo.grace:
                        continue
                    if np.isfinite(v) and np.isfinite(v0) and v0 != 0 and np.sign(v) != np.sign(v0):
                        events.append((mo.label, mo.terminal, mo, mo.name))
                for k, i in m.coords.items():
                    a, b = fold_prev[k], t[i]
                    # a coordinate constant along the branch (|t_i| ~ rounding) has no fold
                    if a * b < 0 and max(abs(a), abs(b)) > 1e-8:
                        events.append(("FP", False, None, k))
            done = False
            for lab, terminal, mo, what in sorted(events, key=lambda e: not e[1]):
                pt = self._locate(cur, h, lab, mo, what)
                if pt is not None:
                    pt.label, pt.note = lab, what
                    charts.append(pt)
                    if terminal:
                        stop = f"{lab}: {what}"
                        done = True
                        break
            if done:
                break
            new.seconds = time.perf_counter() - t_step      # predictor to monitors, all in
            charts.append(new)
            mon_prev = {mo.name: mo.fn(u) - mo.value for mo in m.monitors}
            fold_prev = {k: t[i] for k, i in m.coords.items()}
            cur = new
            if progress:
                progress(step, new)
            if self._closed(start, new, len(charts)):
                end = Chart(start.u.copy(), start.t.copy(), new.s, "EP", "closed loop")
                charts.append(end)
                stop = "EP: the curve closed on itself"
                break
            if it <= opt.fast_iterations and angle < opt.angle_max / 2:
                h = min(opt.h_max, h * opt.h_grow)
        if charts[-1].label == "" :
            charts[-1].label = "EP"
        return Branch(charts, stop, time.perf_counter() - t0)

    def _outside(self, u) -> str | None:
        for name, (lo, hi) in self.m.boxes.items():
            x = self.coord(u, name)
            if x < lo or x > hi:
                return f"{name} left [{lo:g}, {hi:g}]"
        return None

    def _box_value(self, u, what) -> float:
        """Signed distance to the box face named in ``what`` (negative outside)."""
        name = what.split(" left")[0]
        lo, hi = self.m.boxes[name]
        x = self.coord(u, name)
        return min(x - lo, hi - x)

    def _closed(self, start: Chart, c: Chart, n: int) -> bool:
        """Back at the start (periodic coordinates taken modulo their period)?"""
        if n < 8 or not self.m.periodic:
            return False
        du = c.u - start.u
        for name, per in self.m.periodic.items():
            i = self.m.coords[name]
            du[i] = (du[i] + per / 2) % per - per / 2
        return bool(np.linalg.norm(du) < 0.5 * c.h)

    def _locate(self, cur: Chart, h: float, lab, mo, what):
        """Point on the branch, between cur (s=0) and s=h, where the event function vanishes."""
        if mo is not None:
            fn = lambda u: mo.fn(u) - mo.value  # noqa: E731
        elif lab == "FP":
            i = self.m.coords[what]
            fn = lambda u: self.tangent(u, cur.t)[i]  # noqa: E731
        else:
            fn = lambda u: self._box_value(u, what)  # noqa: E731
        a, fa = 0.0, fn(cur.u)
        b = h
        try:
            ub, _ = self.correct(cur.u + b * cur.t, cur.t)
        except SolverError:
            return None
        fb = fn(ub)
        side = 0
        best = (b, ub)
        for _ in range(60):
            if fa == fb:
                break
            s = b - fb * (b - a) / (fb - fa)
            try:
                us, it = self.correct(cur.u + s * cur.t, cur.t)
            except SolverError:
                break
            fs = fn(us)
            best = (s, us)
            if abs(fs) <= self.opt.locate_tol or abs(b - a) < 1e-14:
                break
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
        s, us = best
        return Chart(us, self.tangent(us, cur.t), cur.s + s, h=s)
