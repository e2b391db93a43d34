"""Continuation of signature BVPs: a DiscreteBVP plus conditions as an atlas manifold.

u = (BVP unknowns w, free parameters). Fixed parameters are constants of the
manifold. Admissibility margins are monitors: where one crosses zero the fixed
signature stops being the true orbit, and the branch ends there (labelled
with the kind of bifurcation the margin stands for).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from .admissibility import NodeMargins
from .atlas import Atlas, AtlasOptions, Branch, Chart, Manifold, Monitor
from .bvp import BVPSolution, SignatureProblem, discretize
from .collocation import Collocation
from .conditions import Condition, View
from ..errors import ParameterError
from .model import Periodic


def margin_kind(condition: str) -> str:
    """Which sliding bifurcation a margin's zero is (for labels)."""
    if condition.startswith("guard"):
        return "crossing_sliding"
    if condition == "duration":
        return "segment_vanishes"
    if condition.startswith("transversal"):
        return "tangency"
    return "adding_sliding"


LABELS = {"crossing_sliding": "CS", "adding_sliding": "AS", "segment_vanishes": "SV",
          "tangency": "TG"}


@dataclass
class Continuation:
    """A signature BVP with conditions, ready to continue in ``free`` parameters."""

    problem: SignatureProblem
    free: list
    fixed: dict
    conditions: list
    settings: Collocation
    options: AtlasOptions
    boxes: dict
    meshes: list | None = None
    stop_on_inadmissible: bool = True

    def __post_init__(self):
        sysm = self.problem.system
        names = sysm.parameter_names
        for k in list(self.free) + list(self.fixed):
            if k not in names:
                raise ParameterError(f"unknown parameter {k!r}; expected one of {', '.join(names)}")
        missing = [k for k in names if k not in self.free and k not in self.fixed]
        if missing:
            raise ParameterError(f"parameter {missing[0]!r} is neither free nor fixed")
        splits = set(self.problem.splits)
        for c in self.conditions:
            splits |= set(c.splits)
        if splits != set(self.problem.splits):
            self.problem = SignatureProblem(sysm, self.problem.signature, sorted(splits))
        self.bvp = bvp = discretize(self.problem, self.settings, self.meshes)
        view = View(bvp)
        extra = [ca.vertcat(c.build(view)) for c in self.conditions]
        nfree = len(self.free)
        expected = bvp.F_expr.numel() + sum(e.numel() for e in extra) + 1
        if bvp.nw + nfree != expected:
            raise ParameterError(
                f"{len(self.conditions)} condition(s) with {sum(e.numel() for e in extra)} "
                f"equation(s) need {expected - bvp.nw} free parameter(s), got {nfree} "
                f"({', '.join(self.free) or 'none'})")
        self.p_sym_free = ca.SX.sym("pfree", nfree)
        p_full = []
        for name in names:
            if name in self.free:
                p_full.append(self.p_sym_free[self.free.index(name)])
            else:
                p_full.append(float(self.fixed[name]))
        G = ca.Function("G", [bvp.w_sym, bvp.p_sym], [ca.vertcat(bvp.F_expr, *extra)])
        u = ca.vertcat(bvp.w_sym, self.p_sym_free)
        F = G(bvp.w_sym, ca.vertcat(*p_full))
        self.names_eq = [b.name for b in bvp.equations]
        neq_bvp = bvp.F_expr.numel()
        cond_rows = []
        for c, e in zip(self.conditions, extra):
            cond_rows += [c.name] * e.numel()

        def describe(k):
            return bvp.equation_name(k) if k < neq_bvp else cond_rows[k - neq_bvp]
        coords = {name: bvp.nw + j for j, name in enumerate(self.free)}
        periodic = {n: v.domain.period for v in sysm.parameters for n in [v.name]
                    if isinstance(v.domain, Periodic) and n in self.free}
        self._cache = {}
        self._node_margins = NodeMargins(bvp)
        monitors = []
        self.manifold = Manifold(u, F, coords, dict(self.boxes), periodic, monitors, describe)
        self.atlas = Atlas(self.manifold, self.options)
        self._p_full_fn = ca.Function("pfull", [self.p_sym_free], [ca.vertcat(*p_full)])
        if sysm.quadratures:
            mean = ca.Function("mean", [bvp.w_sym, bvp.p_sym], [bvp.integral_expr() / bvp.period])
            self._mean = ca.Function("mean_u", [u], [mean(bvp.w_sym, ca.vertcat(*p_full))])

    def mean_of(self, u: np.ndarray) -> float:
        """Mean of the first quadrature's integrand (the mean velocity for the VDS)."""
        return float(self._mean(u))

    # ---- u <-> solutions
    def params_of(self, u: np.ndarray) -> np.ndarray:
        return np.asarray(self._p_full_fn(u[self.bvp.nw:])).ravel()

    def solution(self, u: np.ndarray) -> BVPSolution:
        return BVPSolution(self.bvp, u[: self.bvp.nw].copy(), self.params_of(u))

    def u_of(self, w: np.ndarray, params: dict) -> np.ndarray:
        return np.concatenate([w, [params[k] for k in self.free]])

    def margins(self, u: np.ndarray) -> dict:
        """Admissibility margins keyed by (segment, condition), from collocation nodes."""
        key = u.tobytes()
        if key not in self._cache:
            self._cache = {key: self._node_margins(u[: self.bvp.nw], self.params_of(u))}
        return self._cache[key]

    def watch_margins(self, u0: np.ndarray, held_tol: float = 1e-6, grace: int = 0) -> None:
        """Monitor every admissibility margin present at ``u0`` (terminal if configured).

        Margins already zero at ``u0`` are the ones the conditions hold at zero
        (the bifurcation being continued): they are not watched.
        """
        for key, m in self.margins(u0).items():
            if not np.isfinite(m.value) or (abs(m.value) < held_tol and not grace):
                continue
            kind = margin_kind(key[1])
            self.manifold.monitors.append(Monitor(
                f"seg{key[0]} {m.triplet}: {key[1]}",
                lambda u, key=key: self.margins(u).get(key, _NAN).value,
                LABELS[kind], terminal=self.stop_on_inadmissible,
                grace=grace if abs(m.value) < held_tol else 0))

    def watch(self, name: str, fn, label: str, value: float = 0.0, terminal: bool = False):
        self.manifold.monitors.append(Monitor(name, fn, label, terminal, value))

    # ---- running
    def start(self, w: np.ndarray, params: dict, direction: dict) -> Chart:
        u0 = self.u_of(w, params)
        d = np.zeros_like(u0)
        for k, s in direction.items():
            d[self.manifold.coords[k]] = s
        if not d.any():
            raise ParameterError("the start direction must move a free parameter")
        return self.atlas.initial(u0, d / np.linalg.norm(d))

    def run(self, start: Chart, progress=None) -> Branch:
        return self.atlas.run(start, progress=progress)


class _Nan:
    value = float("nan")


_NAN = _Nan()
