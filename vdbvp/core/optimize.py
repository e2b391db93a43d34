"""Optimisation of a named output over parameters, the orbit's BVP as constraints.

``optimize`` maximises (or minimises) a mean output of the periodic orbit,
e.g. the VDS drift ``mean_velocity``, over parameters in a box. IPOPT sees one
NLP per signature: unknowns (w, free parameters), the collocation equations
F(w, p) = 0 as equalities and the admissibility margins as smooth
inequalities >= 0, written as CasADi expressions of (w, p) from the same
rules as :mod:`vdbvp.core.admissibility`:

* DURATION: every segment's duration;
* INSIDE: the mode's inside conditions at every collocation node, except at
  a physical segment end (judged by the next two margins; at an artificial
  wrap cut the node counts);
* TRANSVERSAL: direction * dh/dt of the ending event at each physical end;
* GUARD: the rules pick the next segment's mode. The rules are ordered and
  the first whose guards are all > 0 wins, so the chosen rule's guards are
  each >= 0 and every earlier rule must fail. An earlier rule with one guard
  g fails iff -g >= 0: exact. With several guards it fails where any one is
  <= 0, a union; the NLP keeps the guard most negative at the start (a
  restriction, named in the row) and an unguarded earlier rule makes the
  signature impossible.

A signature is only a piece of the piecewise problem. When the optimum has an
active margin (a sliding-bifurcation boundary, multiplier > 0), the boundary
is solved with that margin as an equality, and the neighbouring signature is
restarted from a simulation just across it (along the improving direction of
the reduced gradient); the candidates are compared and the best returned, with
which one is a true optimum of the piecewise problem.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.sparse.linalg import spsolve

from ..errors import SignatureError, SimulationError, VdbvpError
from .admissibility import MarginKey, MarginKind, admissibility
from .bvp import BVPSolution, SignatureProblem, discretize
from .collocation import Collocation
from .model import HybridSystem, Periodic
from .orbit import Orbit
from .simulate import SimOptions, periodic_orbit
from .solvers import check_interrupt


class OptimizeError(VdbvpError):
    """A bad optimisation request or a failed solve. ``where`` is the key path of
    the offending entry (``("over", "alpha")``) so that a run file can name its line."""

    def __init__(self, message: str, where: tuple = ()):
        super().__init__(message)
        self.where = tuple(where)


class Sense(enum.Enum):
    MAXIMIZE = "maximize"
    MINIMIZE = "minimize"

    @property
    def sign(self) -> float:
        """Factor turning the objective into the quantity IPOPT minimises."""
        return -1.0 if self is Sense.MAXIMIZE else 1.0


class Role(enum.Enum):
    """How a candidate optimum was found; the value says it for people."""

    START = "optimum in the signature of the start"
    BOUNDARY = "optimum on the sliding boundary: the active margin held as an equality"
    NEIGHBOUR = "optimum in the neighbouring signature, restarted just across the boundary"


@dataclass(frozen=True, order=True)
class BoundKey:
    """A face of the parameter box: ``side`` is 'lo' or 'hi'."""

    parameter: str
    side: str

    def __str__(self) -> str:
        return f"{self.parameter} {'>=' if self.side == 'lo' else '<='} bound"


@dataclass(frozen=True)
class Active:
    """An active inequality at an optimum: ``multiplier`` >= 0 is the rate at which the
    objective would improve if the constraint were relaxed (summed over its rows); a
    margin held at 0 (a boundary problem) may have either sign, NaN where undefined."""

    key: object                 # MarginKey or BoundKey
    multiplier: float
    value: float                # the constraint's value at the optimum (about 0)
    t: float | None = None      # time on the orbit where it binds (margins)
    rows: int = 1
    detail: str = ""

    def as_json(self) -> dict:
        k = self.key
        rec = {"constraint": str(k), "multiplier": self.multiplier, "value": self.value,
               "rows": self.rows, "detail": self.detail}
        if isinstance(k, MarginKey):
            rec.update(kind=k.kind.value, segment=k.segment, label=k.label, t=self.t)
        else:
            rec.update(kind="bound", parameter=k.parameter, side=k.side)
        return rec


@dataclass(frozen=True)
class OptimizeSettings:
    """Discretisation, IPOPT and start-grid settings of :func:`optimize`."""

    collocation: Collocation = Collocation(ntst=8, ncol=5, adapt=False)
    start_grid: tuple = (12, 6)            # points per `over` parameter (first two; others 3)
    simulation: SimOptions = SimOptions(newton_maxiter=10)   # grids and checks (the default
    # tolerances: looser ones make the simulator fail at sliding boundaries)
    tol: float = 1e-10                     # IPOPT tolerance
    max_iter: int = 300
    residual_tol: float = 1e-8             # re-checked BVP residual and margin violation
    active_tol: float = 1e-6               # a margin below this is at its bound
    multiplier_tol: float = 1e-7           # ... and active if its multiplier is above this
    max_restarts: int = 3                  # boundary -> neighbour switches at most
    across: tuple = (1e-3, 3e-3, 1e-2, 3e-2, 1e-1)   # steps tried across a boundary
    vanish_tol: float = 1e-2               # a segment this short where IPOPT stalls vanishes
    # (IPOPT wanders at such a degenerate boundary: 1e-2..1e-6 in 30..300 iterations;
    # test_optimize's E4 -> E1 stall: 4e-6 or 2.0e-3, by the start orbit's rounding)
    same_point_tol: float = 1e-5           # candidates this close are one point

    def __post_init__(self):
        if not (len(self.start_grid) >= 1 and all(isinstance(n, int) and 2 <= n <= 200
                                                  for n in self.start_grid)):
            raise OptimizeError(f"start_grid {self.start_grid} needs whole numbers in 2..200")
        if not (1 <= self.max_iter <= 10000 and 0 <= self.max_restarts <= 10):
            raise OptimizeError("max_iter must be in 1..10000 and max_restarts in 0..10")


# ------------------------------------------------------------------ the request
@dataclass(frozen=True)
class Box:
    """A checked request: objective, sense, free parameters with bounds, fixed values.

    ``bounds[name]`` is (lo, hi) or None for a periodic parameter spanning its whole
    period (no bound; the optimum is wrapped into [lo, lo + period))."""

    objective: str
    sense: Sense
    over: dict
    fixed: dict
    bounds: dict
    names: tuple                # every parameter, in the system's order

    @property
    def free(self) -> list:
        return list(self.over)

    def point(self, values) -> dict:
        """All parameters (system order) with the free ones at ``values``."""
        got = dict(self.fixed, **dict(zip(self.over, map(float, values))))
        return {n: got[n] for n in self.names}


def check_box(system: HybridSystem, objective: str, sense, over: dict, fixed: dict) -> Box:
    """Validate an optimisation request; each error names the offending key."""
    try:
        sense = Sense(sense.value if isinstance(sense, Sense) else sense)
    except ValueError:
        raise OptimizeError(f"sense {sense!r} must be 'maximize' or 'minimize'", ("sense",))
    out = system.outputs.get(objective)
    if out is None:
        raise OptimizeError(f"objective {objective!r} is not a named output of {system.name} "
                            f"(outputs: {', '.join(system.outputs) or 'none'})", (sense.value,))
    if out.reduce != "mean":
        raise OptimizeError(f"objective {objective!r} is the {out.reduce} of an expression over "
                            "the orbit, not smooth in the unknowns; optimize takes mean outputs",
                            (sense.value,))
    if not over:
        raise OptimizeError("'over' needs at least one parameter with [lo, hi]", ("over",))
    variables = {v.name: v for v in system.parameters}
    for part, names in (("over", over), ("fixed", fixed)):
        for name in names:
            if name not in variables:
                raise OptimizeError(f"unknown parameter {name!r} (parameters: "
                                    f"{', '.join(variables)})", (part, name))
    for name in over:
        if name in fixed:
            raise OptimizeError(f"{name} is both in 'over' and in 'fixed'; give it once",
                                ("fixed", name))
    missing = [n for n in variables if n not in over and n not in fixed]
    if missing:
        raise OptimizeError(f"parameter {missing[0]!r} is neither in 'over' nor in 'fixed'",
                            ("fixed",))
    bounds = {name: _bound(variables[name], lohi) for name, lohi in over.items()}
    for name, value in fixed.items():
        if not (math.isfinite(float(value)) and variables[name].domain.contains(float(value))):
            raise OptimizeError(f"{name} = {float(value):g} is outside its domain "
                                f"{variables[name].domain}", ("fixed", name))
    return Box(objective, sense, {k: tuple(map(float, v)) for k, v in over.items()},
               {k: float(v) for k, v in fixed.items()}, bounds, tuple(variables))


def _bound(var, lohi) -> tuple | None:
    where = ("over", var.name)
    if len(lohi) != 2:
        raise OptimizeError(f"{var.name}: give [lo, hi], not {list(lohi)}", where)
    lo, hi = map(float, lohi)
    if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
        raise OptimizeError(f"{var.name}: [{lo:g}, {hi:g}] needs finite lo < hi", where)
    dom = var.domain
    if isinstance(dom, Periodic):
        if hi - lo > dom.period * (1 + 1e-12):
            raise OptimizeError(f"{var.name}: [{lo:g}, {hi:g}] spans more than its period "
                                f"{dom.period:g}; give at most one period", where)
        return None if hi - lo >= dom.period * (1 - 1e-12) else (lo, hi)
    for x in (lo, hi):
        if not dom.contains(x):
            raise OptimizeError(f"{var.name}: {x:g} is outside its domain {dom}", where)
    return lo, hi


# --------------------------------------------------- margins as NLP inequalities
@dataclass(frozen=True)
class _Row:
    """One smooth inequality row >= 0 of a margin: where it sits on the orbit."""

    key: MarginKey
    piece: int                  # BVP piece
    tau: float                  # position on the piece, 0..1
    detail: str = ""


def _is_wrap(system, trip) -> bool:
    return bool(system.wrap) and (trip.event, trip.reset) == system.wrap


def margin_rows(bvp, w0: np.ndarray, p0: np.ndarray) -> tuple[list, ca.SX]:
    """The admissibility margins of ``bvp`` as rows >= 0: (rows, column in (w, p)).

    ``w0, p0`` (the start) choose the guard kept for an earlier rule with several
    guards (see the module docstring)."""
    rows, exprs = [], []
    for part in (_duration_rows(bvp), _inside_rows(bvp), _boundary_rows(bvp, w0, p0)):
        for row, expr in part:
            rows.append(row)
            exprs.append(expr)
    return rows, ca.vertcat(*exprs)


def _segment(bvp, i: int) -> int:
    return bvp.problem.piece_segments[i] + 1


def _duration_rows(bvp):
    for i, (trip, lab, _) in enumerate(bvp.problem.pieces):
        yield _Row(MarginKey(_segment(bvp, i), MarginKind.DURATION), i, 0.0, lab), \
            bvp.duration_expr(i)


def _inside_rows(bvp):
    """Inside conditions at every node; a piece's end nodes only at a wrap cut (a
    physical end is judged by transversality and guard, a split's cut is held)."""
    sysm, pieces = bvp.system, bvp.problem.pieces
    M = len(pieces)
    for i, (trip, lab, split) in enumerate(pieces):
        conds = sysm.inside.get(trip.mode)
        if not conds:
            continue
        fn = ca.Function("inside", [sysm.y, sysm.p], [ca.vertcat(*conds.values())])
        prev = pieces[(i - 1) % M]
        keep_start = _is_wrap(sysm, prev[0]) and not prev[2]
        keep_end = _is_wrap(sysm, trip) and not split
        m = bvp.meshes[i]
        ws, _ = bvp.segment_unknowns(bvp.w_sym, i)
        nodes = [(m.mesh[k] + m.h[k] * m.c[r], Z[:, r]) for k, Z in m.intervals(ws)
                 for r in range(m.d + 1) if (k, r) != (0, 0) or keep_start]
        if keep_end:
            nodes.append((1.0, m.end(ws)))
        for tau, y in nodes:
            vals = fn(y, bvp.p_sym)
            for j, label in enumerate(conds):
                yield _Row(MarginKey(_segment(bvp, i), MarginKind.INSIDE, label), i, float(tau),
                           f"{lab} node tau={tau:.4f}"), vals[j]


def _boundary_rows(bvp, w0, p0):
    """TRANSVERSAL and GUARD rows at the physical end of each piece."""
    sysm, prob = bvp.system, bvp.problem
    y = sysm.y
    for i, (trip, lab, split) in enumerate(prob.pieces):
        if split or _is_wrap(sysm, trip):
            continue
        k = _segment(bvp, i)
        tr = sysm.transitions[(trip.mode, trip.event)]
        y_end = bvp.end_expr(i)
        rate = ca.jtimes(sysm.events[trip.event], y, sysm.modes[trip.mode])
        yield _Row(MarginKey(k, MarginKind.TRANSVERSAL, trip.event), i, 1.0, lab), \
            tr.direction * ca.substitute(rate, y, y_end)
        target = prob.triplets[k % len(prob.triplets)].mode
        key = MarginKey(k, MarginKind.GUARD, f"{trip.mode} -> {target}")
        y_new = ca.substitute(sysm.resets[tr.reset], y, y_end)
        for row, expr in _guard_rows(key, i, lab, tr.rules, target, y_new, bvp, w0, p0):
            yield row, expr


def _guard_rows(key, i, lab, rules, target, y_new, bvp, w0, p0):
    sysm = bvp.system
    for rule in rules:
        gs = [ca.substitute(g, sysm.y, y_new) for g in rule.guards]
        if rule.mode == target:
            for j, g in enumerate(gs):
                yield _Row(key, i, 1.0, f"{lab}: guard {j + 1} of rule {rule.mode} > 0"), g
            return
        if not gs:
            raise SignatureError(f"{key}: the unguarded rule for {rule.mode!r} always wins "
                                 f"before {target!r}; this signature is never an orbit")
        j = 0
        if len(gs) > 1:            # the union 'some guard <= 0': keep the one failing most
            f = ca.Function("g", [bvp.w_sym, bvp.p_sym], [ca.vertcat(*gs)])
            j = int(np.argmin(np.asarray(f(w0, p0)).ravel()))
        yield _Row(key, i, 1.0, f"{lab}: guard {j + 1} of rule {rule.mode} <= 0"), -gs[j]
    raise SignatureError(f"{key}: no rule selects {target!r}")


# ------------------------------------------------------------ one signature's NLP
def _ipopt(name: str, x, f, g, settings: OptimizeSettings) -> ca.Function:
    """IPOPT with the exact Hessian (the objective's curvature matters here, unlike in
    the square solves of :mod:`solvers`)."""
    opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
            "ipopt.tol": settings.tol, "ipopt.constr_viol_tol": 0.1 * settings.residual_tol,
            "ipopt.max_iter": settings.max_iter, "expand": True,
            "ipopt.bound_relax_factor": 0.0}   # a bound is a domain edge (alpha <= 1)
    return ca.nlpsol(name, "ipopt", {"x": x, "f": f, "g": g}, opts)


@dataclass
class _Solved:
    """An IPOPT result and its independent re-check (``ok``; else ``message`` says why)."""

    x: np.ndarray
    lam_g: np.ndarray           # row multipliers in CasADi's sign (< 0: lower bound binds)
    lam_x: np.ndarray           # free-parameter bound multipliers (CasADi's sign)
    status: str
    iterations: int
    ok: bool
    feasible: bool              # BVP residual and margins within tolerance, converged or not
    message: str = ""
    equal: frozenset = frozenset()   # rows held at 0 (a boundary problem)


class SignatureNLP:
    """min sense * objective over (w, free parameters) in one signature:
    F(w, p) = 0, margin rows >= 0 (some held = 0), parameters in the box."""

    def __init__(self, system: HybridSystem, signature: list, box: Box,
                 settings: OptimizeSettings, orbit: Orbit):
        self.system, self.box, self.settings = system, box, settings
        self.problem = SignatureProblem(system, signature)
        self.bvp = bvp = discretize(self.problem, settings.collocation)
        self.w0 = bvp.guess_from_orbit(orbit)
        self.p0 = np.array([orbit.params[n] for n in box.free], float)
        pf = ca.SX.sym("p_free", len(box.free))
        p_full = ca.vertcat(*[pf[box.free.index(n)] if n in box.over else box.fixed[n]
                              for n in system.parameter_names])
        self.p_full = ca.Function("p_full", [pf], [p_full])
        self.rows, M = margin_rows(bvp, self.w0, np.asarray(self.p_full(self.p0)).ravel())

        def on_x(expr, name):
            return ca.Function(name, [bvp.w_sym, bvp.p_sym], [expr])(bvp.w_sym, p_full)
        x = ca.vertcat(bvp.w_sym, pf)
        f, F, G = on_x(bvp.output_expr(box.objective), "obj"), on_x(bvp.F_expr, "F"), on_x(M, "M")
        self.nw, self.nF = bvp.nw, bvp.F_expr.numel()
        self.parts = ca.Function("parts", [x], [f, F, G])
        self.solver = _ipopt("optimize", x, box.sense.sign * f, ca.vertcat(F, G), settings)
        # the reduced gradient of the objective along the free parameters (IFT on F)
        self._grad = ca.Function("grad", [x], [ca.jacobian(F, bvp.w_sym), ca.jacobian(F, pf),
                                               ca.gradient(f, bvp.w_sym), ca.gradient(f, pf)])
        lo = [(-np.inf if box.bounds[n] is None else box.bounds[n][0]) for n in box.free]
        hi = [(np.inf if box.bounds[n] is None else box.bounds[n][1]) for n in box.free]
        self.lbx = np.concatenate([np.full(self.nw, -np.inf), lo])
        self.ubx = np.concatenate([np.full(self.nw, np.inf), hi])

    @property
    def x0(self) -> np.ndarray:
        return np.concatenate([self.w0, self.p0])

    def solve(self, x0: np.ndarray, equal: frozenset = frozenset()) -> _Solved:
        """IPOPT from x0, rows in ``equal`` held at 0; re-checked as solve_square does:
        converged only if IPOPT says so *and* residual and margins are within tolerance."""
        ubg = np.concatenate([np.zeros(self.nF),
                              [0.0 if j in equal else np.inf for j in range(len(self.rows))]])
        sol = self.solver(x0=x0, lbx=self.lbx, ubx=self.ubx, lbg=0, ubg=ubg)
        st = self.solver.stats()
        check_interrupt(st)
        x = np.asarray(sol["x"]).ravel()
        _, F, G = (np.asarray(v).ravel() for v in self.parts(x))
        status, its = st.get("return_status", "?"), int(st.get("iter_count", -1))
        tol = self.settings.residual_tol
        worst_F = float(np.abs(F).max()) if np.all(np.isfinite(F)) else np.inf
        j = int(np.argmin(G)) if G.size else 0
        worst_G = float(-G[j]) if G.size else 0.0
        held = max([abs(G[k]) for k in equal], default=0.0)
        feasible = bool(worst_F <= tol and worst_G <= tol and held <= tol)
        ok = bool(st.get("success")) and status == "Solve_Succeeded" and feasible
        message = "" if ok else (
            f"signature {{{', '.join(self.problem.signature)}}}: IPOPT status {status} after "
            f"{its} iterations, largest BVP residual {worst_F:.2g}, smallest margin "
            f"{-worst_G:.2g} ({self.rows[j].key})")
        return _Solved(x, np.asarray(sol["lam_g"]).ravel()[self.nF:],
                       np.asarray(sol["lam_x"]).ravel()[self.nw:], status, its, ok, feasible,
                       message, frozenset(equal))

    def reduced_gradient(self, x: np.ndarray) -> np.ndarray:
        """d objective / d free parameters along the BVP's solution family at x."""
        Fw, Fp, fw, fp = self._grad(x)
        lam = spsolve(Fw.sparse().T.tocsc(), np.asarray(fw).ravel())
        return np.asarray(fp).ravel() - Fp.sparse().T @ lam

    def params(self, x: np.ndarray) -> dict:
        return self.box.point(x[self.nw:])

    def solution(self, x: np.ndarray) -> BVPSolution:
        p = np.asarray(self.p_full(x[self.nw:])).ravel()
        return BVPSolution(self.bvp, x[: self.nw].copy(), p)

    def row_times(self, x: np.ndarray) -> np.ndarray:
        """Time on the orbit (modulo the period) of every margin row at x."""
        bvp = self.bvp
        T = bvp.durations(x[: self.nw])
        starts = bvp.start_time(x) + np.concatenate([[0.0],
                                                                          np.cumsum(T)[:-1]])
        return np.array([(starts[r.piece] + r.tau * T[r.piece]) % bvp.period for r in self.rows])

    def active_rows(self, s: _Solved) -> frozenset:
        """Rows at 0 with a positive multiplier, and the rows held at 0 (whatever the
        sign of their multiplier: it says on which side the objective improves)."""
        G = np.asarray(self.parts(s.x)[2]).ravel()
        mu, st = -s.lam_g, self.settings
        return frozenset(j for j in range(len(self.rows))
                         if j in s.equal or (G[j] < st.active_tol and mu[j] > st.multiplier_tol))

    def actives(self, s: _Solved) -> list:
        """Active margins (grouped by MarginKey, multipliers summed) and box faces."""
        G = np.asarray(self.parts(s.x)[2]).ravel()
        mu, ts = -s.lam_g, self.row_times(s.x)
        st = self.settings
        groups = {}
        for j in sorted(self.active_rows(s)):
            groups.setdefault(self.rows[j].key, []).append(j)
        out = []
        for key, js in sorted(groups.items()):
            top = max(js, key=lambda j: mu[j])
            out.append(Active(key, float(mu[js].sum()), float(G[js].min()), float(ts[top]),
                              len(js), self.rows[top].detail))
        for name, p, lam in zip(self.box.free, s.x[self.nw:], s.lam_x):
            b = self.box.bounds[name]
            if b is None or not abs(lam) > st.multiplier_tol:
                continue
            side = "hi" if lam > 0 else "lo"
            gap = b[1] - p if side == "hi" else p - b[0]
            if gap < st.active_tol * max(1.0, b[1] - b[0]):
                out.append(Active(BoundKey(name, side), float(abs(lam)), float(gap),
                                  detail=f"{name} = {b[1] if side == 'hi' else b[0]:g}"))
        return out


# ------------------------------------------------------------------ results
@dataclass(frozen=True)
class Check:
    """The simulator at an optimum's parameters: an independent look at its orbit."""

    value: float | None
    signature: tuple
    orbit_type: str
    error: str = ""
    agrees: bool = False        # same value (and signature, off a boundary) as the BVP's

    def as_json(self) -> dict:
        return {"value": self.value, "signature": list(self.signature),
                "orbit_type": self.orbit_type, "agrees": self.agrees, "error": self.error}


@dataclass
class Optimum:
    """An optimum of ``objective`` (its ``sense``) and, on the returned best, every
    candidate compared (``candidates``) with the verdict on the piecewise problem."""

    objective: str
    sense: Sense
    parameters: dict
    value: float
    signature: list
    orbit_type: str
    active: list                    # of Active: margins (MarginKey) and box faces (BoundKey)
    ipopt_status: str
    iterations: int
    converged: bool
    role: Role
    orbit: Orbit = field(repr=False)
    note: str = ""
    simulated: Check | None = None
    true_optimum: bool | None = None
    verdict: str = ""
    candidates: list = field(default_factory=list)
    start: dict = field(default_factory=dict)
    failures: list = field(default_factory=list)

    @property
    def on_boundary(self) -> bool:
        """An active margin (or a segment vanishing where IPOPT stalled)."""
        return any(isinstance(a.key, MarginKey) for a in self.active)

    def as_json(self, nested: bool = True) -> dict:
        rec = {"objective": self.objective, "sense": self.sense.value,
               "parameters": self.parameters, "value": self.value,
               "signature": self.signature, "orbit_type": self.orbit_type,
               "active": [a.as_json() for a in self.active],
               "ipopt": {"status": self.ipopt_status, "iterations": self.iterations},
               "converged": self.converged, "role": self.role.name.lower(),
               "how": self.role.value, "note": self.note,
               "simulated": self.simulated.as_json() if self.simulated else None}
        if nested:
            rec.update(true_optimum=self.true_optimum, verdict=self.verdict, start=self.start,
                       candidates=[c.as_json(nested=False) for c in self.candidates],
                       failures=list(self.failures))
        return _finite(rec)


def _finite(obj):
    """NaN and infinities as null: run.json stays valid JSON."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def _wrapped(system, box: Box, params: dict) -> dict:
    """Periodic parameters spanning their whole period into [lo, lo + period)."""
    out = dict(params)
    for v in system.parameters:
        if v.name in box.bounds and box.bounds[v.name] is None:
            lo = box.over[v.name][0]
            out[v.name] = lo + v.domain.wrap(params[v.name] - lo)
    return out


CHECK_TOL = 1e-7       # simulator and BVP values of one orbit agree to this


def simulate_check(system, opt: "Optimum", options: SimOptions) -> Check:
    """Simulate at the optimum's parameters; at a boundary either signature may appear."""
    try:
        orb = periodic_orbit(system, opt.parameters, options)
    except VdbvpError as exc:
        return Check(None, (), "failed", str(exc))
    value, sig = orb.output(opt.objective), tuple(orb.cyclic_signature)
    agrees = abs(value - opt.value) <= CHECK_TOL and (opt.on_boundary or
                                                      _same_cycle(sig, opt.signature))
    return Check(value, sig, orb.orbit_type, agrees=agrees)


# ------------------------------------------------------------------ the start
@dataclass
class GridScan:
    """The simulator on a grid of the box: the objective (NaN where no orbit was found),
    the orbit types and cyclic signatures, and every failure, labelled."""

    objective: str
    names: list
    axes: list
    values: np.ndarray
    types: np.ndarray
    signatures: np.ndarray
    failures: list

    def point(self, index: tuple) -> dict:
        return {n: float(a[i]) for n, a, i in zip(self.names, self.axes, index)}

    def ranked(self, sense: Sense) -> list:
        """Grid points with an orbit, best objective first."""
        flat = [(sense.sign * v, idx) for idx, v in np.ndenumerate(self.values) if np.isfinite(v)]
        return [self.point(idx) for _, idx in sorted(flat)]

    def as_json(self) -> dict:
        return {"objective": self.objective, "parameters": self.names,
                "shape": list(self.values.shape), "points": int(self.values.size),
                "failed": len(self.failures), "failures": self.failures[:20]}


MAX_GRID_POINTS = 40000


def grid_axes(box: Box, shape) -> list:
    """Grid values per free parameter; a whole period is sampled without its end point."""
    axes = []
    for k, name in enumerate(box.free):
        n = shape[k] if k < len(shape) else 5
        lo, hi = box.over[name]
        axes.append(np.linspace(lo, hi, n, endpoint=box.bounds[name] is not None))
    if math.prod(len(a) for a in axes) > MAX_GRID_POINTS:
        raise OptimizeError(f"a grid of {' x '.join(str(len(a)) for a in axes)} points is more "
                            f"than {MAX_GRID_POINTS}; use fewer points", ("grid",))
    return axes


def scan_grid(system: HybridSystem, box: Box, shape, options: SimOptions = SimOptions(),
              progress=None) -> GridScan:
    """Simulate the periodic orbit at every grid point of the box."""
    axes = grid_axes(box, shape)
    dims = tuple(len(a) for a in axes)
    values = np.full(dims, np.nan)
    types = np.full(dims, "", dtype=object)
    sigs = np.empty(dims, dtype=object)
    failures = []
    for idx in np.ndindex(*dims):
        params = box.point([a[i] for a, i in zip(axes, idx)])
        try:
            orb = periodic_orbit(system, params, options)
            values[idx] = orb.output(box.objective)
            types[idx], sigs[idx] = orb.orbit_type, tuple(orb.cyclic_signature)
        except VdbvpError as exc:
            types[idx], sigs[idx] = "failed", ()
            failures.append(f"{_fmt(params)}: {exc}")
        if progress:
            progress()
    return GridScan(box.objective, box.free, axes, values, types, sigs, failures)


def _fmt(params: dict) -> str:
    return ", ".join(f"{k} = {v:.6g}" for k, v in params.items())


def _same_cycle(a, b) -> bool:
    a, b = list(a), list(b)
    return len(a) == len(b) and any(a[r:] + a[:r] == b for r in range(max(1, len(a))))


def _start(system, box: Box, start, signature, settings: OptimizeSettings):
    """(parameters, simulated orbit) to start from, and the grid scan if one was made."""
    scan = None
    if start is None:
        start = scan_grid(system, box, settings.start_grid, settings.simulation)
    if isinstance(start, GridScan):
        scan, points = start, start.ranked(box.sense)
    else:
        points = [_start_point(box, start)]
    skipped = []
    for free in points[:50]:
        params = box.point([free[n] for n in box.free])
        orb = periodic_orbit(system, params, settings.simulation)
        sig = orb.cyclic_signature
        why = ("the orbit never leaves one mode" if not sig else
               f"signature {sig} is not {list(signature)}" if signature and
               not _same_cycle(sig, signature) else
               "the simulated orbit is not admissible" if not admissibility(orb).ok else "")
        if not why:
            return params, orb, scan
        skipped.append(f"{_fmt(free)}: {why}")
    where = "on the start grid" if scan is not None else "at the start"
    raise OptimizeError(f"no usable simulated orbit {where} ({len(points)} with an orbit"
                        + (f"; first skipped: {skipped[0]}" if skipped else "") + ")", ("start",))


def _start_point(box: Box, start: dict) -> dict:
    missing = [n for n in box.free if n not in start]
    if missing:
        raise OptimizeError(f"the start needs a value for {missing[0]}", ("start",))
    for n in box.free:
        b = box.bounds[n]
        if b is not None and not b[0] <= float(start[n]) <= b[1]:
            raise OptimizeError(f"start {n} = {float(start[n]):g} is outside [{b[0]:g}, {b[1]:g}]",
                                ("start", n))
    return {n: float(start[n]) for n in box.free}


# ------------------------------------------------------------------ the search
@dataclass
class _Found:
    nlp: SignatureNLP
    solved: _Solved
    optimum: Optimum


class _Search:
    """Candidates of one request: the start signature, boundaries, neighbours."""

    def __init__(self, system, box: Box, settings: OptimizeSettings):
        self.system, self.box, self.settings = system, box, settings
        self.candidates, self.failures = [], []

    def solve_in(self, signature: list, orbit: Orbit, role: Role) -> _Found:
        nlp = SignatureNLP(self.system, signature, self.box, self.settings, orbit)
        return self._record(nlp, nlp.solve(nlp.x0), role)

    def _record(self, nlp: SignatureNLP, s: _Solved, role: Role, note: str = "") -> _Found:
        """The candidate of a solve; a feasible stall where a segment vanishes is a
        boundary reached (reported with its IPOPT status), anything else an error."""
        if s.ok:
            active = nlp.actives(s)
        else:
            vanished = self._vanished(nlp, s)
            if vanished is None:
                raise OptimizeError(s.message + "; no optimum (start closer, or refine the mesh)")
            active, note = [vanished], (
                f"IPOPT stopped ({s.status}) where {vanished.key} vanishes ({vanished.value:.2g}): "
                "a sliding boundary, where the NLP of this signature is degenerate (its "
                "multipliers are undefined); the point is reported, never taken as the optimum")
        params = _wrapped(self.system, self.box, nlp.params(s.x))
        orbit = nlp.solution(s.x).to_orbit()
        opt = Optimum(self.box.objective, self.box.sense, params, float(nlp.parts(s.x)[0]),
                      list(nlp.problem.signature), orbit.orbit_type, active, s.status,
                      s.iterations, s.ok, role, orbit, note)
        if s.ok:       # at a stall the orbit is degenerate, and so hard for the simulator
            opt.simulated = simulate_check(self.system, opt, self.settings.simulation)
        self.candidates.append(opt)
        return _Found(nlp, s, opt)

    def _vanished(self, nlp: SignatureNLP, s: _Solved) -> Active | None:
        T = nlp.bvp.durations(s.x[: nlp.nw])
        i = int(np.argmin(T))
        if not (s.feasible and T[i] < self.settings.vanish_tol):
            return None
        key = MarginKey(_segment(nlp.bvp, i), MarginKind.DURATION)
        t = float(nlp.row_times(s.x)[[r.key for r in nlp.rows].index(key)])
        return Active(key, math.nan, float(T[i]), t, 1,
                      f"{nlp.problem.pieces[i][1]} {nlp.problem.pieces[i][0].name}")

    def explore(self, found: _Found) -> None:
        """From an optimum on a boundary: the boundary problem (active margins held at 0)
        and the neighbouring signature across it, repeated while the neighbour's
        optimum is again on a boundary into a signature not yet seen."""
        seen = [found.nlp.problem.signature]
        for _ in range(self.settings.max_restarts):
            if not found.optimum.on_boundary:
                return
            if found.solved.ok:
                self._boundary(found)
            nxt = self._across(found)
            if nxt is None or any(_same_cycle(nxt.nlp.problem.signature, s) for s in seen):
                return
            seen.append(nxt.nlp.problem.signature)
            found = nxt

    def _boundary(self, found: _Found) -> None:
        rows = found.nlp.active_rows(found.solved)
        s = found.nlp.solve(found.solved.x, equal=rows)
        if not s.ok:
            self.failures.append(f"boundary problem ({len(rows)} margin rows held at 0): "
                                 f"{s.message}")
            return
        self._record(found.nlp, s, Role.BOUNDARY,
                     f"{len(rows)} margin row(s) held at 0: the problem on the boundary, one "
                     "free direction fewer")

    def _across(self, found: _Found) -> _Found | None:
        """Simulate just across the boundary along the improving direction; optimise in
        the signature found there."""
        nlp, x = found.nlp, found.solved.x
        p = x[nlp.nw:]
        d = self._direction(nlp, found)
        if d is None:
            self.failures.append(f"no improving direction across the boundary at "
                                 f"{_fmt(found.optimum.parameters)}")
            return None
        sig = nlp.problem.signature
        for step in self.settings.across:
            q = self._clip(p + step * d)
            params = self.box.point(q)
            try:
                orb = periodic_orbit(self.system, params, self.settings.simulation)
            except SimulationError as exc:
                self.failures.append(f"simulation across the boundary at {_fmt(params)}: {exc}")
                continue
            if orb.cyclic_signature and not _same_cycle(orb.cyclic_signature, sig):
                try:
                    return self.solve_in(orb.cyclic_signature, orb, Role.NEIGHBOUR)
                except VdbvpError as exc:
                    self.failures.append(f"neighbour {orb.cyclic_signature} from "
                                         f"{_fmt(params)}: {exc}")
                    return None
        self.failures.append(f"no other signature within {self.settings.across[-1]:g} of "
                             f"{_fmt(found.optimum.parameters)} along the improving direction")
        return None

    def _direction(self, nlp: SignatureNLP, found: _Found) -> np.ndarray | None:
        """The objective's improving reduced gradient, without components that leave the
        box at an active face; unit length."""
        g = -self.box.sense.sign * nlp.reduced_gradient(found.solved.x)
        if not np.all(np.isfinite(g)):
            return None
        for a in found.optimum.active:
            if isinstance(a.key, BoundKey):
                j = self.box.free.index(a.key.parameter)
                if (g[j] > 0) == (a.key.side == "hi"):
                    g[j] = 0.0
        norm = np.linalg.norm(g)
        return g / norm if norm > 0 else None

    def _clip(self, q: np.ndarray) -> np.ndarray:
        out = np.array(q, float)
        for j, name in enumerate(self.box.free):
            b = self.box.bounds[name]
            if b is not None:
                out[j] = min(max(out[j], b[0]), b[1])
        return out

    def judge(self) -> Optimum:
        """The best converged candidate, with the verdict on the piecewise problem."""
        done = [c for c in self.candidates if c.converged]
        if not done:
            raise OptimizeError("no candidate converged: " + "; ".join(
                [c.note for c in self.candidates] + self.failures))
        best = min(done, key=lambda c: self.box.sense.sign * c.value)
        best.true_optimum, best.verdict = self._verdict(best)
        sim = best.simulated
        if sim is not None and not sim.agrees:
            best.true_optimum = False
            best.verdict = (f"NOT confirmed: the simulator at these parameters finds "
                            f"{list(sim.signature)} with {best.objective} = {sim.value} "
                            f"({sim.error or 'another orbit'}); " + best.verdict)
        best.candidates, best.failures = list(self.candidates), list(self.failures)
        return best

    def _verdict(self, best: Optimum) -> tuple:
        sig = "{" + ", ".join(best.signature) + "}"
        if not best.on_boundary:
            return True, (f"no margin is active: a KKT point inside the region of {sig} "
                          "(box faces only, multipliers >= 0), so a local optimum of the "
                          "piecewise problem")
        for c in self.candidates:
            if (c.on_boundary and not _same_cycle(c.signature, best.signature)
                    and self._distance(c, best) < self.settings.same_point_tol):
                return True, (f"on the boundary between {sig} and {{{', '.join(c.signature)}}}, "
                              "and optimal from both sides: the neighbour's optimum comes back "
                              "to this point")
        return False, (f"on a sliding boundary of {sig}; the neighbouring signature did not "
                       "confirm it (see candidates and failures), so it is optimal in "
                       f"{sig} only")

    def _distance(self, a: Optimum, b: Optimum) -> float:
        d = []
        for n in self.box.free:
            x = a.parameters[n] - b.parameters[n]
            if self.box.bounds[n] is None:
                per = next(v.domain.period for v in self.system.parameters if v.name == n)
                x = (x + per / 2) % per - per / 2
            d.append(x)
        return float(np.linalg.norm(d))


def optimize(system: HybridSystem, objective: str, sense, over: dict, fixed: dict,
             start=None, numerics: OptimizeSettings = OptimizeSettings(),
             signature: list | None = None) -> Optimum:
    """Maximise or minimise the mean output ``objective`` over the parameters ``over``
    ({name: (lo, hi)}) with ``fixed`` ({name: value}) held.

    ``start``: None (the best admissible orbit of a simulated ``numerics.start_grid``),
    a :class:`GridScan`, or {name: value} of the ``over`` parameters. ``signature``:
    the BVP's (cyclic) signature, else the start orbit's. Returns the best candidate
    (see the module docstring) with all of them in ``candidates``.
    """
    box = check_box(system, objective, sense, over, fixed)
    params, orbit, _ = _start(system, box, start, signature, numerics)
    sig = list(signature) if signature else orbit.cyclic_signature
    search = _Search(system, box, numerics)
    search.explore(search.solve_in(sig, orbit, Role.START))
    best = search.judge()
    best.start = {"parameters": params, "signature": sig, "value": orbit.output(objective)}
    return best
