"""Periodic orbits of autonomous hybrid systems, by their Poincaré map.

An autonomous system (no forcing phase) declares a Poincaré section with
:meth:`HybridSystem.set_section` (an event, its identity reset and a crossing
direction). The return map P takes a point of the section to the next
crossing in that direction; a period-one orbit is a fixed point of P, and its
period (the return time) is free. It is found by iterating P (a long
simulation: attracting orbits, and stick-slip orbits, whose stick forgets the
state, settle there) and then by Newton on P in coordinates of the section
(slowly attracting or repelling orbits). The section is watched along the
dense output of the simulator's mode runs; it is no transition of the model.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.optimize import brentq

from ..errors import ModelError, SimulationError
from .model import HybridSystem
from .orbit import ISOLATION_TOL, Orbit, not_isolated
from .pyfun import python_function
from .simulate import SimOptions, Simulator


@dataclass(frozen=True)
class PoincareOptions:
    transient_returns: int = 8     # returns iterated before Newton
    max_return_time: float = 1e3   # no return within this time: SimulationError
    chunk: float = 2.0             # time per integrator call while waiting for a return
    samples: int = 8               # section signs checked at this many points per step
    newton_tol: float = 1e-12
    newton_maxiter: int = 25
    equilibrium_tol: float = 1e-8  # |f| below this at the fixed point: an equilibrium


class _Chain:
    """Dense output of one segment run over several integrator calls."""

    def __init__(self, pieces):
        self.pieces = list(pieces)
        self.ends = [p.breaks[-1] for p in self.pieces]

    def __call__(self, t: float) -> np.ndarray:
        j = int(np.clip(np.searchsorted(self.ends, t), 0, len(self.pieces) - 1))
        return self.pieces[j](t)


class PoincareSimulator(Simulator):
    """Event-driven simulation of an autonomous system and its section map."""

    def __init__(self, system: HybridSystem, params: dict, options: SimOptions = SimOptions(),
                 poincare: PoincareOptions = PoincareOptions(), allow_family: bool = False):
        if system.phase_index is not None:
            raise ModelError(f"{system.name} has a forcing phase: its period map is "
                             "vdbvp.core.simulate.periodic_orbit, not a Poincaré section")
        if not system.section_direction:
            raise ModelError(f"{system.name} is autonomous but declares no Poincaré section; "
                             "add s.set_section(event, reset, direction)")
        super().__init__(system, params, options)
        self.poincare, self.allow_family = poincare, allow_family
        event = system.events[system.wrap[0]]
        self.h = python_function(ca.Function("section", [system.y, system.p], [event]))
        self.h_many = ca.Function("section", [system.y, system.p], [event]).map(
            poincare.samples + 1)                        # one call per integrator step
        self.dh = ca.Function("dsection", [system.y, system.p], [ca.jacobian(event, system.y)])
        self.direction = system.section_direction

    def _val(self, z) -> float:
        """direction * h: < 0 on the near side of the section, crossing upwards."""
        return self.direction * float(np.asarray(self.h(z[: self.n], self.p)).ravel()[0])

    # ---- one return
    def _crossing(self, piece, armed: bool, tol: float = 1e-12):
        """First crossing of the section on a mode run's dense output, counted only after
        the flow was strictly on its near side: (time or None, armed)."""
        m = self.poincare.samples
        for a, b, interp in zip(piece.breaks[:-1], piece.breaks[1:], piece.interps):
            ts = np.linspace(a, b, m + 1)
            Z = np.asarray(interp(ts)).reshape(-1, m + 1)[: self.n]
            vals = self.direction * np.asarray(self.h_many(Z, self.p)).ravel()
            for q in range(len(ts)):
                if not armed:
                    armed = vals[q] < -tol
                elif vals[q] >= 0:
                    if vals[q] == 0:
                        return ts[q], armed
                    return brentq(lambda t: self._val(piece(t)), ts[q - 1], ts[q],
                                  xtol=1e-15, rtol=4 * np.finfo(float).eps, maxiter=200), armed
        return None, armed

    def return_map(self, y0, mode: str | None = None, t0: float = 0.0):
        """Flow from y0 to the next crossing of the section; (segments, y_end, mode)."""
        sysm, num, opt = self.system, self.num, self.poincare
        z = np.concatenate([np.asarray(y0, float), np.zeros(num.nq)])
        mode = mode or num.choose(sysm.initial_rules, z[: self.n], self.p)
        if mode is None:
            raise ModelError(f"{sysm.name}: no initial rule selects a mode at y={y0}")
        armed = self._val(z) < -1e-12
        segs, t, start, pieces = [], t0, t0, []
        for _ in range(self.options.max_events_per_period):
            while True:
                t_hit, z_hit, tr, piece = self.run_mode(mode, t, z, t + opt.chunk)
                t_c, armed = self._crossing(piece, armed)
                if t_c is not None:
                    piece.breaks[-1] = t_c
                    pieces.append(piece)
                    segs.append(self._segment(mode, start, t_c, *sysm.wrap, _Chain(pieces)))
                    return segs, np.asarray(piece(t_c))[: self.n], mode
                pieces.append(piece)
                if tr is not None:
                    break
                if t_hit - t0 > opt.max_return_time:
                    raise SimulationError(
                        f"{sysm.name} at {self.params}: no return to the section "
                        f"{sysm.wrap[0]} within t = {opt.max_return_time:g} (the motion may "
                        "settle at an equilibrium, or never cross the section)")
                t, z = t_hit, z_hit
            segs.append(self._segment(mode, start, t_hit, tr.event, tr.reset, _Chain(pieces)))
            y_new = np.asarray(num.reset[tr.reset](z_hit[: self.n], self.p)).ravel()
            nxt = num.choose(tr.rules, y_new, self.p)
            if nxt is None:
                raise SimulationError(f"no rule selects a mode after {tr.event} in {mode!r} "
                                      f"at t={t_hit:.15g}")
            z, mode, t, start, pieces = np.concatenate([y_new, z_hit[self.n:]]), nxt, t_hit, \
                t_hit, []
        raise SimulationError(f"more than {self.options.max_events_per_period} events before "
                              "the section was reached (chattering?)")

    # ---- coordinates on the section
    def _eliminated(self, y) -> int:
        return int(np.argmax(np.abs(np.asarray(self.dh(y, self.p)).ravel())))

    def project(self, y, j: int) -> np.ndarray:
        """y moved onto the section along state j (Newton on h)."""
        y = np.array(y, float)
        for _ in range(30):
            hv = float(np.asarray(self.h(y, self.p)).ravel()[0])
            if abs(hv) <= 1e-15 * max(1.0, np.max(np.abs(y))):
                return y
            y[j] -= hv / float(np.asarray(self.dh(y, self.p)).ravel()[j])
        raise SimulationError(f"cannot put y = {y} on the section {self.system.wrap[0]}")

    # ---- periodic orbit
    def periodic_orbit(self, y0=None) -> Orbit:
        """Period-one orbit reached from ``y0`` (default: the origin)."""
        opt = self.poincare
        y = np.zeros(self.n) if y0 is None else np.array(y0, float)
        _, y, mode = self.return_map(y)                  # onto the section
        for it in range(opt.transient_returns):
            _, y_new, mode = self.return_map(y, mode)
            step = np.max(np.abs(y_new - y))
            y = y_new
            if step <= opt.newton_tol:
                return self._orbit(y, "simulation", returns=it + 1, newton_iterations=0)
        return self._newton(y)

    def _newton(self, y) -> Orbit:
        opt = self.poincare
        j = self._eliminated(y)
        free = [i for i in range(self.n) if i != j]

        def G(s):
            yy = y.copy()
            yy[free] = s
            yy = self.project(yy, j)
            return self.return_map(yy)[1][free] - s

        s = y[free]
        g = G(s)
        for it in range(opt.newton_maxiter):
            J = self._jacobian(G, s)
            if np.max(np.abs(g)) <= opt.newton_tol:
                return self._orbit(self._on_section(y, free, s, j), "simulation+newton",
                                   newton_iterations=it, isolation=self._isolation(J))
            ds = np.linalg.solve(J, g)
            for _ in range(30):                          # backtrack: P is piecewise smooth
                g_new = G(s - ds)
                if np.max(np.abs(g_new)) < np.max(np.abs(g)):
                    break
                ds = 0.5 * ds
            s, g = s - ds, g_new
        yy = self._on_section(y, free, s, j)
        self._not_an_equilibrium(yy, self.num.choose(self.system.initial_rules, yy, self.p))
        raise SimulationError(f"no period-one orbit found at {self.params}: Newton on the "
                              f"Poincaré map did not converge (|P(x)-x| = {np.max(np.abs(g)):.3g})")

    def _not_an_equilibrium(self, y, mode, tol: float | None = None) -> None:
        f = np.asarray(self.num.rhs[mode](y, self.p)).ravel()[: self.n]
        if np.max(np.abs(f)) <= (tol or self.poincare.equilibrium_tol):
            raise SimulationError(f"{self.system.name} at {self.params}: the motion settles at "
                                  f"the equilibrium y = {np.round(y, 12).tolist()} (|f| = "
                                  f"{np.max(np.abs(f)):.2g}): no periodic orbit here")

    @staticmethod
    def _jacobian(G, s, h: float = 1e-7) -> np.ndarray:
        """d G / d s by central differences (G = P - identity on the section)."""
        cols = []
        for k in range(len(s)):
            e = np.zeros(len(s))
            e[k] = h * max(1.0, abs(s[k]))
            cols.append((G(s + e) - G(s - e)) / (2 * e[k]))
        return np.column_stack(cols) if cols else np.zeros((0, 0))

    def _isolation(self, J) -> float:
        return float(np.linalg.svd(J, compute_uv=False).min()) if J.size else np.inf

    def _on_section(self, y, free, s, j):
        yy = y.copy()
        yy[free] = s
        return self.project(yy, j)

    def _orbit(self, y, method, **info) -> Orbit:
        """The orbit through the section point y, checked: no equilibrium, isolated."""
        segs, y_end, mode = self.return_map(y)
        self._not_an_equilibrium(y, segs[0].mode)
        if "isolation" not in info:
            j = self._eliminated(y)
            free = [i for i in range(self.n) if i != j]
            info["isolation"] = self._isolation(self._jacobian(
                lambda s: self.return_map(self._on_section(y, free, s, j))[1][free] - s, y[free]))
        info["isolated"] = info["isolation"] >= ISOLATION_TOL
        if not (info["isolated"] or self.allow_family):
            raise not_isolated(f"{self.system.name} at {self.params}", info["isolation"])
        period = segs[-1].t_end
        return Orbit(self.system, self.params, segs, period, method, info)


def periodic_orbit(system: HybridSystem, params: dict, y0=None, options: SimOptions = SimOptions(),
                   poincare: PoincareOptions = PoincareOptions(), *,
                   allow_family: bool = False) -> Orbit:
    """Periodic orbit of an autonomous ``system`` at ``params`` through its section
    (NotIsolatedError for one of a family, unless ``allow_family``)."""
    return PoincareSimulator(system, params, options, poincare, allow_family).periodic_orbit(y0)


__all__ = ["PoincareOptions", "PoincareSimulator", "periodic_orbit"]
