"""Exact event-driven simulation of hybrid systems and their periodic orbits.

Each mode is integrated with DOP853 at tight tolerance; events are bracketed
step by step and located on the dense output with Brent's method. An event
only counts once its function has been strictly on the mode's side: a slip
that starts on a stick boundary (v = 0 with zero acceleration) begins on the
event surface and must not end there.

Periodic orbits of periodically forced systems are fixed points of the period
map P (state at phase 0 -> state one forcing period later). Orbits with a stick
phase forget their past and repeat after one period; stick-free orbits
contract slowly, so the fixed point is solved by Newton on P(x) - x.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import DOP853
from scipy.optimize import brentq, minimize_scalar

from ..errors import ModelError, SimulationError
from .model import HybridSystem
from .orbit import Orbit, Segment


@dataclass(frozen=True)
class SimOptions:
    rtol: float = 1e-13
    atol: float = 1e-14
    max_step: float = 0.1
    substeps: int = 8              # event signs checked at this many points per step
    transient_periods: int = 3
    newton_tol: float = 1e-12
    newton_maxiter: int = 25
    max_events_per_period: int = 1000


class _Piece:
    """Dense output of one mode run, stitched from the integrator's steps."""

    def __init__(self, z0: np.ndarray, t0: float):
        self.t0, self.z0 = t0, np.array(z0)
        self.breaks, self.interps = [t0], []

    def add(self, t_end: float, interp) -> None:
        self.breaks.append(t_end)
        self.interps.append(interp)

    def __call__(self, t: float) -> np.ndarray:
        if not self.interps:
            return self.z0.copy()
        j = int(np.clip(np.searchsorted(self.breaks, t) - 1, 0, len(self.interps) - 1))
        return np.asarray(self.interps[j](t)).ravel()


class Simulator:
    """Event-driven simulator of a :class:`HybridSystem` at fixed parameters."""

    def __init__(self, system: HybridSystem, params: dict, options: SimOptions = SimOptions()):
        self.system, self.options = system, options
        self.params = dict(params)
        self.p = system.parameter_vector(params)
        self.num = system.numeric()
        per = system.periodic_state
        if per is None:
            raise ModelError(f"{system.name}: the simulator needs a periodic (forcing phase) state")
        self.k_phase, self.period = per
        self.n = self.num.n

    # ---- one mode until an exit event or the next section
    def run_mode(self, mode: str, t0: float, z0: np.ndarray, t_section: float):
        num, p, opt, k = self.num, self.p, self.options, self.k_phase
        exits = num.exits(mode)
        evs = [(tr, num.event[tr.event]) for tr in exits]

        def g(tr_fn, z):
            return float(np.asarray(tr_fn[1](z[: self.n], p)).ravel()[0])

        rhs = num.rhs[mode]
        fun = lambda t, z: np.asarray(rhs(z[: self.n], p)).ravel()  # noqa: E731
        solver = DOP853(fun, t0, z0, t_bound=np.inf, rtol=opt.rtol, atol=opt.atol,
                        max_step=opt.max_step)
        piece = _Piece(z0, t0)
        # an exit counts only after its event was strictly on the mode's side
        armed = [g(e, z0) * e[0].direction < 0 for e in evs]
        while True:
            t_old, z_old = solver.t, solver.y.copy()
            msg = solver.step()
            if solver.status == "failed":
                raise SimulationError(f"integration failed in mode {mode!r} at t={t_old}: {msg}")
            interp = solver.dense_output()
            piece.add(solver.t, interp)
            z_new = solver.y
            hits = []
            # the event's sign on a sub-grid of the step: a short excursion out of
            # the mode (a brief stick exit, say) can start and end within one step
            sub = np.linspace(t_old, solver.t, opt.substeps + 1)
            zs = [z_old] + [np.asarray(interp(t)).ravel() for t in sub[1:-1]] + [z_new]
            for i, e in enumerate(evs):
                d = e[0].direction
                vals = np.array([g(e, z) for z in zs]) * d     # < 0 inside the mode
                out = None
                for q in range(1, len(vals)):
                    if not armed[i]:
                        armed[i] = vals[q] < 0
                        continue
                    if vals[q] >= 0:
                        out = (sub[q - 1], sub[q])
                        break
                    if q + 1 < len(vals) and vals[q] >= vals[q - 1] and vals[q] >= vals[q + 1]:
                        # a maximum towards the surface: does it touch or cross it?
                        f = lambda t, e=e, d=d: -d * g(e, interp(t))  # noqa: E731
                        r = minimize_scalar(f, bounds=(sub[q - 1], sub[q + 1]), method="bounded",
                                            options={"xatol": 1e-13})
                        if -r.fun >= 0:
                            out = (sub[q - 1], float(r.x))
                            break
                if out is not None:
                    f = lambda t, e=e: g(e, interp(t))  # noqa: E731
                    hits.append((self._root(f, *out), e[0]))
            # section: the phase state reaching t_section (phase increases)
            if z_new[k] >= t_section:
                f = lambda t: interp(t)[k] - t_section  # noqa: E731
                hits.append((self._root(f, t_old, solver.t), None))
            if hits:
                t_hit, tr = min(hits, key=lambda h: h[0])
                z_hit = np.asarray(interp(t_hit)).ravel()
                piece.breaks[-1] = t_hit
                return t_hit, z_hit, tr, piece

    @staticmethod
    def _root(f, a: float, b: float) -> float:
        fa, fb = f(a), f(b)
        if fa == 0:
            return a
        if fb == 0 or fa * fb > 0:   # exact zero at the end, or touched within rounding
            return b
        return brentq(f, a, b, xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200)

    # ---- one forcing period
    def run_period(self, y0: np.ndarray, mode: str | None = None, t0: float = 0.0):
        """Flow from phase t0 to t0 + period; returns (segments, y_end, mode_end)."""
        sysm, num = self.system, self.num
        z = np.concatenate([np.asarray(y0, float), np.zeros(num.nq)])
        z[self.k_phase] = t0
        mode = mode or num.choose(sysm.initial_rules, z[: self.n], self.p)
        if mode is None:
            raise ModelError(f"{sysm.name}: no initial rule selects a mode at y={y0}")
        t, t_sec = t0, t0 + self.period
        segs = []
        for _ in range(self.options.max_events_per_period):
            t_hit, z_hit, tr, piece = self.run_mode(mode, t, z, t_sec)
            if tr is None:                       # the section: cut, same mode continues
                ev, rs = sysm.wrap or ("section", "section")
                segs.append(self._segment(mode, t, t_hit, ev, rs, piece))
                return segs, z_hit[: self.n], mode
            segs.append(self._segment(mode, t, t_hit, tr.event, tr.reset, piece))
            y_new = np.asarray(num.reset[tr.reset](z_hit[: self.n], self.p)).ravel()
            nxt = num.choose(tr.rules, y_new, self.p)
            if nxt is None:
                raise SimulationError(f"no rule selects a mode after {tr.event} in {mode!r} "
                                      f"at t={t_hit:.15g}")
            z = np.concatenate([y_new, z_hit[self.n:]])
            mode, t = nxt, t_hit
        raise SimulationError(f"more than {self.options.max_events_per_period} events in one "
                              "period (chattering?); check the model's events and guards")

    def _segment(self, mode, t0, t1, event, reset, piece) -> Segment:
        trip = self.system.triplet_for(mode, event, reset)
        return Segment(mode, t0, t1, event, reset, piece, trip.name if trip else None)

    # ---- periodic orbit
    def periodic_orbit(self, y0=None) -> Orbit:
        """Period-one orbit reached from ``y0`` (default: at rest at phase 0)."""
        opt = self.options
        y = np.zeros(self.n) if y0 is None else np.array(y0, float)
        y[self.k_phase] = 0.0
        free = [i for i in range(self.n) if i != self.k_phase]
        mode = None
        for _ in range(opt.transient_periods):
            segs, y_end, mode = self.run_period(y, mode)
            y_end[self.k_phase] = 0.0
            step = np.max(np.abs(y_end - y))
            y = y_end
            if step <= opt.newton_tol:        # a stick phase forgets the past: done
                segs, y_end, mode = self.run_period(y, mode)
                return self._orbit(segs, "simulation", newton_iterations=0)
        # slow contraction (stick-free): Newton on G(x) = P(x) - x, FD Jacobian
        def P(x):
            yy = y.copy()
            yy[free] = x
            return self.run_period(yy)[1][free]

        x = y[free]
        G = P(x) - x
        for it in range(1, opt.newton_maxiter + 1):
            if np.max(np.abs(G)) <= opt.newton_tol:
                yy = y.copy()
                yy[free] = x
                segs, _, _ = self.run_period(yy)
                return self._orbit(segs, "simulation+newton", newton_iterations=it - 1)
            J = np.empty((len(free), len(free)))
            for j in range(len(free)):
                h = 1e-7 * max(1.0, abs(x[j]))
                e = np.zeros(len(free))
                e[j] = h
                J[:, j] = (P(x + e) - P(x - e)) / (2 * h)
            dx = np.linalg.solve(J - np.eye(len(free)), G)
            # backtrack: P is only piecewise smooth, a full step can leave the
            # branch of mode sequences the fixed point lies on
            for _ in range(30):
                G_new = P(x - dx) - (x - dx)
                if np.max(np.abs(G_new)) < np.max(np.abs(G)):
                    break
                dx = 0.5 * dx
            x, G = x - dx, G_new
        raise SimulationError(f"no period-one orbit found at {self.params}: Newton on the period "
                              f"map did not converge (|P(x)-x| = {np.max(np.abs(G)):.3g})")

    def _orbit(self, segs, method, **info) -> Orbit:
        t0 = segs[0].t_start
        for s in segs:          # anchor the period at t = 0
            s.dense = _shifted(s.dense, t0)
            s.t_start, s.t_end = s.t_start - t0, s.t_end - t0
        segs[-1].t_end = self.period
        return Orbit(self.system, self.params, segs, self.period, method, info)


def _shifted(fn, t0):
    return lambda t: fn(t + t0)


def periodic_orbit(system: HybridSystem, params: dict, options: SimOptions = SimOptions()) -> Orbit:
    """Periodic orbit of ``system`` at ``params`` by exact simulation."""
    return Simulator(system, params, options).periodic_orbit()
