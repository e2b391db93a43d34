"""Floquet multipliers of periodic orbits of hybrid systems, with saltation matrices.

The monodromy matrix M maps a perturbation of the state at the orbit's start
to the perturbation one period later. It is the product, in time order, of
each segment's transition matrix Phi_i (the segment's flow Jacobian at fixed
duration) and the saltation matrix S_i of the event that ends it:
M = S_N Phi_N ... S_1 Phi_1. Two ways to get Phi_i:

* ``variational``: integrate dPhi/dt = J_m(y) Phi with y' = f_m(y), J_m the
  CasADi Jacobian of the mode's field, from any :class:`Orbit`;
* ``collocation``: the implicit function theorem on a segment's collocation
  equations R(w) = 0 of a :class:`BVPSolution` (its start y(0) given, the rest
  of w solved for), so Phi_i = d y(1)/d y(0) of the discrete problem itself.

Saltation matrix. A perturbation xi of the state reaching the event h = 0 at
time tau arrives at dtau = -(grad h . xi) / (grad h . f_prev), where it is
reset by g; flowing back by dtau with f_next brings it to time tau:
  dy+ = G_y (xi + f_prev dtau) - f_next dtau
      = [G_y + (f_next - G_y f_prev) grad h^T / (grad h . f_prev)] xi,
G_y the reset Jacobian, f_next evaluated at the reset state. Entering a stick
(sliding) mode, f_next is the sliding field; the rows it does not move become
zero (the rank drop of a stick phase). The section/wrap cut has G_y = I and
f_next = f_prev, so S = I. A zero transversality grad h . f_prev (grazing)
leaves S undefined: that is a failure, reported, never a multiplier.

Trivial multiplier. A periodic (forcing phase) state advances at unit rate in
every mode and is only shifted by resets, so its row of M is exactly e_k^T and
M is block triangular: the multiplier 1 of the phase is removed by deleting the
phase row and column, which leaves the Jacobian of the period map of the other
states. Without a periodic state (autonomous systems) the multiplier along the
flow is identified as the eigenvalue nearest 1 whose eigenvector is parallel
to the vector field at the start; it is reported, with its distance from 1 as
an accuracy indicator, and left out of the stability decision.
"""

from __future__ import annotations

import enum
import functools
import math
import weakref
from dataclasses import dataclass, field
from typing import Callable

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp
from scipy.sparse import csc_matrix
from scipy.sparse.linalg import splu

from ..errors import VdbvpError
from .bvp import BVPSolution
from .compiled import compiled_function
from .model import HybridSystem
from .orbit import Orbit
from .pyfun import python_function

STABILITY_TOL = 1e-8        # stable: every non-trivial |mu| < 1 - tol
TRANSVERSALITY_TOL = 1e-9   # |grad h . f| below this times |grad h| |f|: grazing
PHASE_ROW_TOL = 1e-9        # the phase row of M must be e_k^T to this
FLOW_ALIGNMENT = 1 - 1e-6   # |cos| between an eigenvector and the flow to call it trivial
RTOL, ATOL = 1e-13, 1e-14   # variational integration (as the simulator)


class MonodromyError(VdbvpError, RuntimeError):
    """The monodromy matrix of an orbit cannot be computed (grazing, singular, ...)."""


# ------------------------------------------------------------------ results
@dataclass(frozen=True)
class Jump:
    """The event ending segment ``segment`` (0-based) and its saltation matrix."""

    segment: int
    event: str
    reset: str
    transversality: float          # grad h . f_prev at the event
    saltation: np.ndarray = field(repr=False)
    kind: str = "event"            # or "sliding": a projection onto a sliding surface


@dataclass(frozen=True)
class Monodromy:
    """M of the full state (rows/columns in ``state_names`` order), taken at ``start``."""

    matrix: np.ndarray
    start: np.ndarray
    state_names: tuple
    method: str                    # "variational" or "collocation"
    phase_index: int | None        # the periodic state, if any
    flow: np.ndarray = field(repr=False)   # the vector field at ``start``
    jumps: tuple = ()

    @property
    def period_map_jacobian(self) -> np.ndarray:
        """M without the phase row and column (M itself without a periodic state)."""
        if self.phase_index is None:
            return self.matrix
        keep = [i for i in range(len(self.state_names)) if i != self.phase_index]
        return self.matrix[np.ix_(keep, keep)]


class Status(enum.Enum):
    OK = "ok"
    FAILED = "failed"


class TrivialKind(enum.Enum):
    PHASE = "phase"   # of a periodic (forcing phase) state: exact, row and column removed
    FLOW = "flow"     # along the flow of an autonomous orbit: identified numerically, flagged


@dataclass(frozen=True)
class Trivial:
    """The trivial multiplier, left out of ``Floquet.multipliers`` and of stability."""

    kind: TrivialKind
    value: complex
    distance: float                # |value - 1|: an accuracy indicator
    removed: bool
    state: str | None = None       # the phase state's name
    alignment: float | None = None  # |cos(eigenvector, f)| for ``flow``

    def as_json(self) -> dict:
        return {"kind": self.kind.value, "value": [self.value.real, self.value.imag],
                "distance_from_1": self.distance, "removed": self.removed,
                "state": self.state, "alignment": self.alignment}


@dataclass(frozen=True)
class Floquet:
    """Non-trivial multipliers (sorted by modulus, descending) and stability.

    ``status`` FAILED (with ``message``) means the stability is unknown:
    ``stable`` and ``max_modulus`` are then None, never a guess.
    """

    multipliers: np.ndarray
    trivial: Trivial | None
    status: Status
    message: str = ""
    method: str = ""
    tol: float = STABILITY_TOL

    @property
    def ok(self) -> bool:
        return self.status is Status.OK

    @functools.cached_property
    def max_modulus(self) -> float | None:
        if not self.ok:
            return None
        return float(np.max(np.abs(self.multipliers))) if self.multipliers.size else 0.0

    @property
    def stable(self) -> bool | None:
        """Asymptotically stable: all non-trivial |mu| < 1 - tol (a neutral multiplier,
        |mu| = 1, is not stable); None if the computation failed."""
        return None if not self.ok else bool(self.max_modulus < 1 - self.tol)

    def as_json(self) -> dict:
        """What ``vdbvp orbit --json`` adds: ``floquet`` as [re, im] pairs and ``stable``."""
        return {"floquet": [[float(m.real), float(m.imag)] for m in self.multipliers],
                "stable": self.stable, "max_multiplier": self.max_modulus,
                "floquet_status": self.status.value, "floquet_message": self.message,
                "floquet_method": self.method,
                "trivial_multiplier": self.trivial.as_json() if self.trivial else None}

    @classmethod
    def failed(cls, message: str, method: str = "") -> "Floquet":
        return cls(np.zeros(0, complex), None, Status.FAILED, message, method)


# ------------------------------------------------------------ compiled pieces
class _Compiled:
    """The system's functions that the monodromy needs, built once per system.

    ``f``, ``grad`` and ``reset`` are plain Python functions (:func:`python_function`):
    a CasADi call from Python costs ~25 us, and a point's monodromy makes a dozen
    of these small calls.
    """

    def __init__(self, system: HybridSystem):
        y, p = system.y, system.p
        n = y.numel()
        self.n, self.p_sym, self._coll = n, p, {}
        self.f = {m: _fast(ca.Function(f"f_{m}", [y, p], [rhs]))
                  for m, rhs in system.modes.items()}
        self.grad = {e: _fast(ca.Function(f"dh_{e}", [y, p], [ca.jacobian(h, y)]))
                     for e, h in system.events.items()}
        self.reset = {r: _fast(ca.Function(f"g_{r}", [y, p], [g, ca.jacobian(g, y)]))
                      for r, g in system.resets.items()}
        self.sliding = _sliding_surfaces(system)
        Phi = ca.SX.sym("Phi", n, n)
        self._aug = {}
        for m, rhs in system.modes.items():     # y' = f, Phi' = J Phi (column-major)
            z = ca.vertcat(y, ca.vec(Phi))
            dz = ca.vertcat(rhs, ca.vec(ca.mtimes(ca.jacobian(rhs, y), Phi)))
            self._aug[m] = (ca.Function(f"var_{m}", [z, p], [dz]), None)

    def reset_map(self, reset: str, y, p) -> tuple:
        """(y+, G_y) of a reset."""
        g, G = self.reset[reset](y, p)
        return _vec(g), np.asarray(G, float).reshape(self.n, self.n, order="F")

    def collocation_jacobian(self, mesh, mode: str) -> "_SegmentJacobian":
        """dR/dw of a segment's collocation equations; kept per mesh, as meshes change
        rarely along a branch."""
        key = (mode, mesh.n, mesh.d, mesh.mesh.tobytes())
        if key not in self._coll:
            if len(self._coll) >= 64:
                self._coll.pop(next(iter(self._coll)))
            self._coll[key] = _SegmentJacobian(mesh, self.f_sym(mode), self.p_sym)
        return self._coll[key]

    def f_sym(self, mode: str) -> ca.Function:
        return self.f[mode].casadi

    def variational(self, mode: str):
        fn, fast = self._aug[mode]
        if fast is None:
            fast = python_function(fn)
            self._aug[mode] = (fn, fast)
        return fast


def _fast(fn: ca.Function):
    """``fn`` as a Python function with ``.casadi`` kept; outputs flattened column by
    column, as :func:`python_function` does (CasADi's own call as a fallback)."""
    fast = python_function(fn)
    if fast is fn:
        def call(*args, fn=fn):
            out = fn(*args)
            flat = [np.asarray(ca.DM(o).full(), float).ravel(order="F")
                    for o in (out if isinstance(out, tuple) else (out,))]
            return tuple(flat) if isinstance(out, tuple) else flat[0]
        call.casadi = fn
        return call
    return fast


class _SegmentJacobian:
    """dR/dw of one segment's collocation equations on fixed buffers, and the constant
    d y(1)/dw. Small segments are solved dense (a sparse factorisation's set-up
    costs more than the solve there), large ones with SuperLU."""

    DENSE_MAX = 400                 # unknowns of a segment solved dense

    def __init__(self, mesh, f, p_sym):
        w, T = ca.SX.sym("w", mesh.nvar), ca.SX.sym("T")
        R = ca.vertcat(*mesh.residuals(w, T, p_sym, f))
        JR = ca.Function("JR", [w, T, p_sym], [ca.jacobian(R, w)])
        self.fn = compiled_function(JR)
        sp = JR.sparsity_out(0)
        self.shape = (sp.size1(), sp.size2())
        self.rows, self.cols = np.asarray(sp.get_triplet()[0]), np.asarray(sp.get_triplet()[1])
        self.flat = self.rows * self.shape[1] + self.cols      # in the dense array, row-major
        self.colind, self.row = np.asarray(sp.colind()), np.asarray(sp.row())
        self.E = np.asarray(ca.Function("E", [w], [ca.jacobian(mesh.end(w), w)])(
            np.zeros(mesh.nvar)).full())

    def __call__(self, ws, T, p):
        """The Jacobian at (ws, T, p): a dense array, or CSC for a large segment."""
        nz = self.fn(ws, T, p)[0]
        if self.shape[1] <= self.DENSE_MAX:
            J = np.zeros(self.shape)
            J.ravel()[self.flat] = nz
            return J
        return csc_matrix((nz.copy(), self.row, self.colind), shape=self.shape)


def _sliding_surfaces(system: HybridSystem) -> dict:
    """{mode: {event: [side modes]}} of modes sliding on an event's surface: a
    transition on the event leads into the mode from a side mode, and the mode's
    field is tangent to the surface (grad h . f = 0, checked at random points)."""
    y, p = system.y, system.p
    rng = np.random.default_rng(2)
    pts = [(rng.uniform(-1, 1, y.numel()), rng.uniform(0.1, 0.9, p.numel())) for _ in range(3)]
    out = {}
    for (side, event), tr in system.transitions.items():
        for mode in dict.fromkeys(r.mode for r in tr.rules if r.mode != side):
            rate = ca.Function("rate", [y, p], [ca.jtimes(system.events[event], y,
                                                          system.modes[mode])])
            if all(abs(float(rate(yy, pp))) < 1e-12 for yy, pp in pts):
                sides = out.setdefault(mode, {}).setdefault(event, [])
                if side not in sides:
                    sides.append(side)
    return out


_CACHE: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _compiled(system: HybridSystem) -> _Compiled:
    key = system.numeric()            # rebuilt by the system whenever it changes
    if key not in _CACHE:
        _CACHE[key] = _Compiled(system)
    return _CACHE[key]


def _vec(x) -> np.ndarray:
    return np.asarray(x, float).ravel()


# ------------------------------------------------------------------ saltation
def saltation_matrix(G_y, grad_h, f_prev, f_next) -> tuple[np.ndarray, float]:
    """S = G_y + (f_next - G_y f_prev) grad_h^T / (grad_h . f_prev), and the denominator.

    Raises :class:`MonodromyError` when the crossing is not transversal.
    """
    G_y, grad_h = np.asarray(G_y, float), _vec(grad_h)
    f_prev, f_next = _vec(f_prev), _vec(f_next)
    denom = float(grad_h @ f_prev)
    scale = math.sqrt(grad_h @ grad_h) * math.sqrt(f_prev @ f_prev)    # np.linalg.norm's sums
    if not abs(denom) > TRANSVERSALITY_TOL * scale:
        raise MonodromyError(f"grad h . f = {denom:.3g} (|grad h| |f| = {scale:.3g}): the "
                             "event is reached tangentially (grazing), its saltation matrix "
                             "is undefined; the orbit's stability is unknown")
    return G_y + np.outer(f_next - G_y @ f_prev, grad_h) / denom, denom


def _jump(system, comp, p, i, mode, event, reset, y_end, next_mode, label) -> Jump:
    """Saltation at the end of segment ``i`` (run in ``mode``), ``next_mode`` after it."""
    n = comp.n
    if event in comp.grad and reset in comp.reset:
        grad = _vec(comp.grad[event](y_end, p))
        y_plus, G_y = comp.reset_map(reset, y_end, p)
    elif (event, reset) == ("section", "section") and system.phase_index is not None:
        k, period = system.phase_index, system.period(p)   # the cut at a multiple of the period
        grad = -np.eye(n)[k]
        y_plus, G_y = y_end - period * np.eye(n)[k], np.eye(n)
    else:
        raise MonodromyError(f"{label} ends on event {event!r} with reset {reset!r}, which "
                             f"system {system.name} does not declare")
    if next_mode not in comp.f:
        raise MonodromyError(f"{label}: unknown next mode {next_mode!r}")
    f_prev = _vec(comp.f[mode](y_end, p))
    f_next = _vec(comp.f[next_mode](y_plus, p))
    try:
        S, denom = saltation_matrix(G_y, grad, f_prev, f_next)
    except MonodromyError as err:
        raise MonodromyError(f"{label} ends on {event} at y = {np.round(y_end, 12).tolist()}: "
                             f"{err}") from None
    return Jump(i, event, reset, denom, S)


# ---------------------------------------------------------- segment transfers
def _flow_transfer(comp: _Compiled, mode: str, y0, T: float, p, label: str) -> np.ndarray:
    """Phi = dy(T)/dy(0) of one mode, by the variational equations (DOP853)."""
    n = comp.n
    if T == 0:
        return np.eye(n)
    fun = comp.variational(mode)
    z0 = np.concatenate([y0, np.eye(n).ravel(order="F")])
    sol = solve_ivp(lambda t, z: _vec(fun(z, p)), (0.0, T), z0, method="DOP853",
                    rtol=RTOL, atol=ATOL)
    if sol.status != 0 or not np.all(np.isfinite(sol.y[:, -1])):
        raise MonodromyError(f"{label}: variational integration failed ({sol.message})")
    return sol.y[n:, -1].reshape(n, n, order="F")


def _collocation_transfer(comp: _Compiled, mesh, mode: str, ws, T: float, p,
                          label: str) -> np.ndarray:
    """Phi = d y(1)/d y(0) of a segment's collocation equations R(w) = 0 at fixed T.

    y(0) is the first n unknowns; R fixes the others (implicit function
    theorem: dw_rest = -R_rest^-1 R_0 dy0), and y(1) is linear in w.
    """
    n = mesh.n
    jac = comp.collocation_jacobian(mesh, mode)
    if jac.shape != (mesh.nvar - n, mesh.nvar):
        raise MonodromyError(f"{label}: {jac.shape[0]} collocation equations for "
                             f"{mesh.nvar - n} free unknowns")
    JR = jac(ws, T, p)
    try:
        if isinstance(JR, np.ndarray):
            X = -np.linalg.solve(JR[:, n:], JR[:, :n])
        else:
            X = -splu(JR[:, n:]).solve(JR[:, :n].toarray())
    except (RuntimeError, np.linalg.LinAlgError) as err:
        raise MonodromyError(f"{label}: the collocation Jacobian is singular ({err})") from None
    E = jac.E
    return E[:, :n] + E[:, n:] @ X


# ------------------------------------------------------------------ monodromy
@dataclass(frozen=True)
class _Leg:
    """One smooth piece of the cycle; ``event`` None: an interior cut (no event)."""

    mode: str
    event: str | None
    reset: str | None
    y0: np.ndarray
    y1: np.ndarray
    label: str
    transfer: Callable[[], np.ndarray]


def monodromy(source, method: str | None = None) -> Monodromy:
    """Monodromy matrix of a periodic orbit (an :class:`Orbit` or a :class:`BVPSolution`).

    ``method``: ``"collocation"`` (needs a BVPSolution, or an Orbit made from
    one) or ``"variational"`` (any Orbit); default: collocation when available.
    Raises :class:`MonodromyError` when it cannot be computed.
    """
    sol = source if isinstance(source, BVPSolution) else getattr(source, "solution", None)
    if method is None:
        method = "collocation" if sol is not None else "variational"
    if method == "collocation":
        if sol is None:
            raise MonodromyError("collocation multipliers need the BVPSolution of the orbit "
                                 "(an orbit by simulation has none); use method='variational'")
        system, p = sol.bvp.system, np.asarray(sol.p, float)
        legs = _legs_collocation(sol, _compiled(system), p)
    elif method == "variational":
        orbit = source.to_orbit(anchored=False) if isinstance(source, BVPSolution) else source
        system = orbit.system
        p = system.parameter_vector(orbit.params)
        legs = _legs_variational(orbit, _compiled(system), p)
    else:
        raise MonodromyError(f"unknown monodromy method {method!r}; use 'collocation' or "
                             "'variational'")
    return _compose(system, p, legs, method)


def _legs_variational(orbit: Orbit, comp: _Compiled, p) -> list:
    n, legs = comp.n, []
    for i, seg in enumerate(orbit.segments):
        label = f"segment {i + 1} ({seg.triplet or seg.mode})"
        if not seg.duration >= 0:
            raise MonodromyError(f"{label} has duration {seg.duration:.3g} < 0")
        y0 = _vec(seg.states(seg.t_start))[:n]
        y1 = _vec(seg.states(seg.t_end))[:n]
        run = (lambda seg=seg, y0=y0, label=label:
               _flow_transfer(comp, seg.mode, y0, seg.duration, p, label))
        legs.append(_Leg(seg.mode, seg.event, seg.reset, y0, y1, label, run))
    return legs


def _legs_collocation(sol: BVPSolution, comp: _Compiled, p) -> list:
    bvp, legs = sol.bvp, []
    for i, ((trip, lab, split), mesh) in enumerate(zip(bvp.problem.pieces, bvp.meshes)):
        ws, T = bvp.segment_unknowns(np.asarray(sol.w, float), i)
        ws, T = np.asarray(ws, float), float(T)
        label = f"{lab} ({trip.name})"
        run = (lambda mesh=mesh, ws=ws, T=T, mode=trip.mode, label=label:
               _collocation_transfer(comp, mesh, mode, ws, T, p, label))
        legs.append(_Leg(trip.mode, None if split else trip.event, None if split else trip.reset,
                         _vec(mesh.start(ws)), _vec(mesh.end(ws)), label, run))
    return legs


def _compose(system: HybridSystem, p, legs: list, method: str) -> Monodromy:
    """M = S_N Phi_N ... S_1 Phi_1, with the sliding projections where they apply."""
    if not legs:
        raise MonodromyError("the orbit has no segments")
    comp = _compiled(system)
    M, jumps = np.eye(comp.n), []
    for i, leg in enumerate(legs):
        for jump in _sliding_entry(comp, p, legs, i):
            jumps.append(jump)
            M = jump.saltation @ M
        M = leg.transfer() @ M
        if leg.event is None:                    # an interior cut: continuity only
            continue
        nxt = legs[(i + 1) % len(legs)].mode
        jump = _jump(system, comp, p, i, leg.mode, leg.event, leg.reset, leg.y1, nxt, leg.label)
        jumps.append(jump)
        M = jump.saltation @ M
    if not np.all(np.isfinite(M)):
        raise MonodromyError(f"the {method} monodromy matrix is not finite")
    flow = _vec(comp.f[legs[0].mode](legs[0].y0, p))
    return Monodromy(M, legs[0].y0, tuple(system.state_names), method, _phase_index(system),
                     flow, tuple(jumps))


def _sliding_entry(comp, p, legs, i) -> list:
    """Projections onto the sliding surfaces of leg i's mode, unless the previous leg
    ends on that surface (its saltation projected already).

    A perturbation off a sliding surface returns to it along the field of the
    side it is on (f_side), so it meets the saltation of that crossing with
    f_next the sliding field. The projection is the identity on perturbations
    in the surface; it matters at the start of the cycle and for an orbit that
    never enters the sliding mode (a rest orbit). There the two sides must agree,
    else the period map has no derivative. (Where the orbit does enter, any side
    gives the same multipliers.)
    """
    leg, prev = legs[i], legs[i - 1]
    out = []
    for event, sides in comp.sliding.get(leg.mode, {}).items():
        if prev.event == event:
            continue
        grad = _vec(comp.grad[event](leg.y0, p))
        f_slide = _vec(comp.f[leg.mode](leg.y0, p))
        Ss, errors = [], []
        for side in sides:
            try:
                Ss.append(saltation_matrix(np.eye(comp.n), grad, comp.f[side](leg.y0, p),
                                           f_slide))
            except MonodromyError as err:
                errors.append(f"sliding on {event} from {side}: {err}")
        entered = any(legs[j - 1].event == event for j in range(len(legs))
                      if legs[j].mode == leg.mode)
        if errors and not (entered and Ss):
            raise MonodromyError(f"{leg.label}: {errors[0]}")
        spread = max(float(np.max(np.abs(S - Ss[0][0]))) for S, _ in Ss)
        if not entered and spread > PHASE_ROW_TOL:
            raise MonodromyError(f"{leg.label}: the orbit slides on {event} throughout and the "
                                 f"one-sided returns to it from {', '.join(sides)} differ "
                                 f"(by {spread:.3g}): the period map has no derivative")
        out.append(Jump(i, event, "(sliding entry)", Ss[0][1], Ss[0][0], "sliding"))
    return out


def _phase_index(system: HybridSystem) -> int | None:
    return system.phase_index


# ------------------------------------------------------------------- floquet
def floquet(source, method: str | None = None, tol: float = STABILITY_TOL) -> Floquet:
    """Floquet multipliers of an orbit; a failure gives status FAILED, never a result."""
    try:
        mono = source if isinstance(source, Monodromy) else monodromy(source, method)
        return multipliers(mono, tol)
    except (VdbvpError, np.linalg.LinAlgError) as err:
        return Floquet.failed(str(err), method or "")


def multipliers(mono: Monodromy, tol: float = STABILITY_TOL) -> Floquet:
    """Split a monodromy matrix into its trivial multiplier and the others."""
    if mono.phase_index is not None:
        mus, trivial = _phase_removed(mono)
    else:
        mus, trivial = _flow_flagged(mono)
    order = np.lexsort((-mus.imag, -np.abs(mus)))
    return Floquet(mus[order], trivial, Status.OK, "", mono.method, tol)


def _phase_removed(mono: Monodromy):
    k, M = mono.phase_index, mono.matrix
    row = M[k].copy()
    row[k] -= 1.0                                  # M[k] - e_k
    dev = float(np.max(np.abs(row)))
    if dev > PHASE_ROW_TOL:
        raise MonodromyError(f"the row of the periodic state {mono.state_names[k]!r} in the "
                             f"monodromy matrix is off e_k by {dev:.3g}: the phase does not "
                             "advance at unit rate in every mode")
    mus = np.linalg.eigvals(mono.period_map_jacobian).astype(complex)
    value = complex(M[k, k])
    return mus, Trivial(TrivialKind.PHASE, value, abs(value - 1), True, mono.state_names[k])


def _flow_flagged(mono: Monodromy):
    """Autonomous: the eigenvalue nearest 1 among those whose eigenvector is along f."""
    mus, V = np.linalg.eig(mono.matrix)
    f = mono.flow
    if not np.linalg.norm(f) > 0:
        raise MonodromyError("the vector field vanishes at the orbit's start: no flow "
                             "direction to identify the trivial multiplier by")
    align = np.abs(V.conj().T @ f) / (np.linalg.norm(V, axis=0) * np.linalg.norm(f))
    cands = np.flatnonzero(align >= FLOW_ALIGNMENT)
    if not cands.size:
        raise MonodromyError(f"no eigenvector of the monodromy matrix is along the flow "
                             f"(best |cos| = {align.max():.6f}): the trivial multiplier "
                             "cannot be identified")
    j = int(cands[np.argmin(np.abs(mus[cands] - 1))])
    value = complex(mus[j])
    trivial = Trivial(TrivialKind.FLOW, value, abs(value - 1), False, None, float(align[j]))
    return np.delete(mus, j).astype(complex), trivial


# --------------------------------------------------------- branch monitoring
class Bifurcation(enum.Enum):
    """Crossings of the unit circle between two points of a branch."""

    FOLD = "FP"     # a real multiplier through +1 (fold or branch point)
    PD = "PD"       # a real multiplier through -1 (period doubling)
    NS = "NS"       # a complex pair through |mu| = 1 (Neimark-Sacker)


def bifurcation_functions(fl: Floquet) -> dict:
    """Continuous test functions of a Floquet result; a sign change between two
    points of a branch marks a crossing (NaN when the multipliers are unknown).

    ``stability``: max |mu| - 1; ``FP``: prod (mu - 1) = det(P - I);
    ``PD``: prod (mu + 1) = det(P + I); ``NS``: prod_{i<j} (mu_i mu_j - 1), zero
    when a complex pair has modulus 1 (also at a real pair mu, 1/mu: a neutral
    saddle, as in AUTO). Symmetric functions of the eigenvalues of a real
    matrix: real and continuous in its entries.
    """
    if not fl.ok:
        return {name: math.nan for name in ("stability", "FP", "PD", "NS")}
    mu = fl.multipliers
    pairs = [mu[i] * mu[j] - 1 for i in range(len(mu)) for j in range(i + 1, len(mu))]
    return {"stability": fl.max_modulus - 1, "FP": float(np.prod(mu - 1).real),
            "PD": float(np.prod(mu + 1).real), "NS": float(np.prod(pairs).real)}


def stability_change(a: Floquet, b: Floquet) -> bool | None:
    """Whether stability differs between two points; None if either is unknown."""
    if a.stable is None or b.stable is None:
        return None
    return a.stable != b.stable


def crossings(a: Floquet, b: Floquet) -> list | None:
    """Bifurcations between two points: test functions that change sign (None if
    either point's multipliers are unknown). Two crossings of one kind between
    the same two points cancel: keep the steps small."""
    if not (a.ok and b.ok):
        return None
    fa, fb = bifurcation_functions(a), bifurcation_functions(b)
    return [kind for kind in Bifurcation if fa[kind.value] * fb[kind.value] < 0]
