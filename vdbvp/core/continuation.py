"""Continuation of signature BVPs: a DiscreteBVP plus conditions as an atlas manifold.

u = (BVP unknowns w, free parameters). Fixed parameters are constants of the
manifold. Admissibility margins are monitors: where one crosses zero the fixed
signature stops being the true orbit, and the branch ends there (labelled
with the kind of bifurcation the margin stands for). The guarded, one-call
route from a parameter point to a curve is :mod:`vdbvp.core.curves`.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import ParameterError
from .admissibility import MarginKey, node_margins, point_kind
from .atlas import Atlas, AtlasOptions, Manifold, Monitor
from .bvp import BVPSolution, SignatureProblem, discretize
from .collocation import Collocation
from .compiled import compiled_function
from .conditions import View
from .model import Periodic
from .results import Branch, Point, PointKind


@dataclass
class Continuation:
    """A signature BVP with conditions, ready to continue in ``free`` parameters.

    ``corrector`` and ``locator`` are strategy objects (or corrector names);
    None takes the defaults (IPOPT, Illinois regula falsi).
    """

    problem: SignatureProblem
    free: list
    fixed: dict
    conditions: list
    settings: Collocation = Collocation()
    options: AtlasOptions = AtlasOptions()
    boxes: dict | None = None
    meshes: list | None = None
    stop_on_inadmissible: bool = True
    corrector: object = None
    locator: object = None

    def __post_init__(self):
        sysm = self.problem.system
        self._check_parameters(sysm)
        splits = set(self.problem.splits).union(*[set(c.splits) for c in self.conditions])
        if splits != set(self.problem.splits):
            self.problem = SignatureProblem(sysm, self.problem.signature, sorted(splits))
        self.bvp = bvp = discretize(self.problem, self.settings, self.meshes)
        view = View(bvp)
        extra = [ca.vertcat(c.build(view)) for c in self.conditions]
        n_extra = sum(e.numel() for e in extra)
        if bvp.nw + len(self.free) != bvp.F_expr.numel() + n_extra + 1:
            raise ParameterError(
                f"{len(self.conditions)} condition(s) with {n_extra} equation(s) need "
                f"{n_extra + 1} free parameter(s), got {len(self.free)} "
                f"({', '.join(self.free) or 'none'})")
        self.p_sym_free = ca.SX.sym("pfree", len(self.free))
        self.fixed = {k: _wrapped(sysm, k, v) for k, v in self.fixed.items()}
        names = sysm.parameter_names
        # the fixed parameters as symbols held at their values (Manifold.constants): a
        # discovery continues one signature at many fixed values
        held = [n for n in names if n not in self.free]
        p_held = ca.SX.sym("pfixed", len(held))
        p_full = ca.vertcat(*[self.p_sym_free[self.free.index(n)] if n in self.free
                              else p_held[held.index(n)] for n in names])
        # p_full in numpy for params_of: a CasADi call from Python costs more than a
        # step's Newton iteration
        self._p_base = np.array([np.nan if n in self.free else self.fixed[n] for n in names])
        self._p_free = np.array([names.index(n) for n in self.free], int)
        self.u_sym = ca.vertcat(bvp.w_sym, self.p_sym_free)
        G = ca.Function("G", [bvp.w_sym, bvp.p_sym], [ca.vertcat(bvp.F_expr, *extra)])
        rows = [c.name for c, e in zip(self.conditions, extra) for _ in range(e.numel())]
        neq = bvp.F_expr.numel()

        def describe(k):
            return bvp.equation_name(k) if k < neq else rows[k - neq]
        coords = {name: bvp.nw + j for j, name in enumerate(self.free)}
        periodic = {v.name: v.domain.period for v in sysm.parameters
                    if isinstance(v.domain, Periodic) and v.name in self.free}
        self.manifold = Manifold(self.u_sym, G(bvp.w_sym, p_full), coords, dict(self.boxes or {}),
                                 periodic, [], describe, self._weights(),
                                 (p_held, [self.fixed[n] for n in held]))
        self.atlas = Atlas(self.manifold, self.options, self.corrector, self.locator)
        self._node_margins = node_margins(bvp)
        self._cache = {}
        self._outputs = {}

    def _check_parameters(self, sysm) -> None:
        names = sysm.parameter_names
        for k in list(self.free) + list(self.fixed):
            if k not in names:
                raise ParameterError(f"unknown parameter {k!r}; expected one of {', '.join(names)}")
        missing = [k for k in names if k not in self.free and k not in self.fixed]
        if missing:
            raise ParameterError(f"parameter {missing[0]!r} is neither free nor fixed")

    def _weights(self) -> np.ndarray:
        """Arclength weights: each segment's mesh values by 1/(nodes of the segment), so a
        segment counts as the mean square of its states; durations and parameters by 1."""
        bvp = self.bvp
        w = np.ones(bvp.nw + len(self.free))
        for o, m in zip(bvp.offsets, bvp.meshes):
            w[o: o + m.nvar] = 1.0 / (m.ntst * (m.d + 1))
        return w

    # ---- u <-> solutions
    def params_of(self, u: np.ndarray) -> np.ndarray:
        p = self._p_base.copy()
        p[self._p_free] = u[self.bvp.nw:]
        return p

    def param_dict(self, u: np.ndarray) -> dict:
        return dict(zip(self.problem.system.parameter_names, map(float, self.params_of(u))))

    def solution(self, u: np.ndarray) -> BVPSolution:
        return BVPSolution(self.bvp, u[: self.bvp.nw].copy(), self.params_of(u))

    def u_of(self, w: np.ndarray, params: dict) -> np.ndarray:
        sysm = self.problem.system
        return np.concatenate([w, [_wrapped(sysm, k, params[k]) for k in self.free]])

    def margins(self, u: np.ndarray) -> dict:
        """Admissibility margins {MarginKey: Margin}, from collocation nodes."""
        key = u.tobytes()
        if key not in self._cache:
            self._cache = {key: self._node_margins(u[: self.bvp.nw], self.params_of(u))}
        return self._cache[key]

    def output(self, name: str, u: np.ndarray) -> float:
        """A named output of the system at u (mean over the period, max or min)."""
        f = self._outputs.get(name)
        if f is None:
            # of (w, p) alone: built once per BVP, for every continuation sharing it
            bvp, nw = self.bvp, self.bvp.nw
            key = ("output", name)
            if key not in bvp.derived:
                bvp.derived[key] = _compiled_of(f"out_{name}", bvp, bvp.output_expr(name))
            g = bvp.derived[key]
            f = self._outputs[name] = lambda u: float(g(u[:nw], self.params_of(u))[0][0])
        return f(u)

    def function_of_u(self, name: str, expr):
        """``expr`` of (w, p) as a float-valued Python function of u, on fixed buffers
        (monitors call it at every point)."""
        f = _compiled_of(name, self.bvp, expr)
        nw = self.bvp.nw
        return lambda u: float(f(u[:nw], self.params_of(u))[0][0])

    # ---- monitors
    def mode_of(self, segment: int) -> str:
        return self.problem.triplets[segment - 1].mode

    def watch_margins(self, u0: np.ndarray, held_tol: float = 1e-6, grace: int = 0,
                      exclude=()) -> None:
        """Monitor every admissibility margin present at ``u0`` (terminal if configured).

        A margin already zero at ``u0`` is watched only with ``grace`` > 0 (from
        that step on); without grace it is taken to be the one the conditions
        hold at zero. ``exclude``: margin keys not to watch (held by a condition).
        """
        shared = self._margin_values      # one bound method: the atlas calls it once per point
        for key, m in self.margins(u0).items():
            zero = abs(m.value) < held_tol
            if not np.isfinite(m.value) or key in exclude or (zero and not grace):
                continue
            self.manifold.monitors.append(Monitor(
                f"{key} ({m.triplet})", lambda u, key=key: self._margin_value(u, key),
                point_kind(self.problem.system, key, self.mode_of(key.segment)),
                terminal=self.stop_on_inadmissible, grace=grace if zero else 0, source=key,
                vector=(shared, self._node_margins.index[key])))

    def _margin_value(self, u, key: MarginKey) -> float:
        return self.margins(u).value(key)

    def _margin_values(self, u) -> list:
        """Every margin at u, NaN where absent: the monitors' shared vector."""
        return self.margins(u).flat

    def watch(self, name: str, fn, kind: PointKind, value: float = 0.0,
              terminal: bool = False, source=None, vector=None) -> None:
        """``vector``: (g, i) when fn(u) is g(u)[i] for a g other monitors share."""
        self.manifold.monitors.append(Monitor(name, fn, kind, terminal, value, source=source,
                                              vector=vector))

    # ---- running
    def start(self, w: np.ndarray, params: dict, direction: dict) -> Point:
        u0 = self.u_of(w, params)
        d = np.zeros_like(u0)
        for k, s in direction.items():
            d[self.manifold.coords[k]] = s
        if not d.any():
            raise ParameterError("the start direction must move a free parameter")
        return self.atlas.initial(u0, d / np.linalg.norm(d))

    def run(self, start: Point, progress=None) -> Branch:
        return self.atlas.run(start, progress=progress)


def _compiled_of(name: str, bvp, expr):
    """``expr`` of the BVP's (w, p) on fixed buffers."""
    return compiled_function(ca.Function(name, [bvp.w_sym, bvp.p_sym], [ca.densify(ca.SX(expr))]))


def _wrapped(system, name: str, value) -> float:
    """A parameter value as the BVP takes it: periodic ones reduced into [0, period)."""
    var = next(v for v in system.parameters if v.name == name)
    return float(var.domain.wrap(value)) if isinstance(var.domain, Periodic) else float(value)
