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
  of w solved for), so Phi_i = d y(1)/d y(0) of the discrete problem itself;
  solved mesh interval by mesh interval (:class:`_Plan`).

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
        return self.matrix[_without(len(self.state_names), self.phase_index)]


@functools.lru_cache(maxsize=None)
def _without(n: int, k: int) -> tuple:
    """np.ix_ of the indices but k, kept: building it costs more than the indexing."""
    keep = [i for i in range(n) if i != k]
    return np.ix_(keep, keep)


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
    # set once here: the monitors and rows ask it at every point (cached_property's lock
    # cost more than the value)
    max_modulus: float | None = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        mu = self.multipliers
        if not self.ok:
            value = None
        elif mu.size == 1:                       # hypot, as np.abs: without its set-up
            value = abs(complex(mu[0]))
        else:
            value = float(np.abs(mu).max()) if mu.size else 0.0
        object.__setattr__(self, "max_modulus", value)

    @property
    def ok(self) -> bool:
        return self.status is Status.OK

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
        self.n, self.p_sym, self._blocks = n, p, {}
        self._plans = weakref.WeakKeyDictionary()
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

    def interval_blocks(self, mesh, mode: str, label: str) -> ca.Function:
        """:func:`_interval_blocks` of a mode on a mesh; kept per mesh, as meshes change
        rarely along a branch (and several BVPs share a segment's)."""
        key = (mode, mesh.n, mesh.d, mesh.mesh.tobytes())
        if key not in self._blocks:
            if len(self._blocks) >= 64:
                self._blocks.pop(next(iter(self._blocks)))
            self._blocks[key] = _interval_blocks(mesh, self.f_sym(mode), self.p_sym, label)
        return self._blocks[key]

    def plan(self, bvp) -> "_Plan":
        """The collocation plan of a DiscreteBVP, kept while the BVP lives (a BVP is not
        changed once built, and a branch uses a few)."""
        plan = self._plans.get(bvp)
        if plan is None:
            plan = self._plans[bvp] = _Plan(self, bvp)
        return plan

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


@dataclass(frozen=True)
class _Piece:
    """A piece of a signature problem as the collocation monodromy walks it."""

    mode: str
    event: str | None              # None: an interior cut (no event)
    reset: str | None
    label: str
    mesh: object
    offset: int                    # of its unknowns in the BVP's w
    span: tuple                    # its intervals' rows in the stacked blocks
    jump_row: int | None           # its event's row of saltation data; None: _jump computes it
    entry_rows: dict               # {(event, side): row} of its sliding entries


class _Plan:
    """What the collocation monodromy of one DiscreteBVP needs at a point, from one
    call of one function of (w, p): the collocation blocks of every mesh interval,
    the saltation data of the events ending the pieces and of the sliding entries;
    then one solve for all intervals and one call that multiplies their transfers
    along each piece. (A point made a dozen small calls and a dense solve per
    segment before: most of its time.)"""

    def __init__(self, comp: "_Compiled", bvp):
        n, w, p = comp.n, ca.SX.sym("w", bvp.nw), comp.p_sym
        pieces = bvp.problem.pieces
        blocks, salt, self.pieces = [], [], []
        for i, ((trip, lab, split), mesh, o) in enumerate(zip(pieces, bvp.meshes, bvp.offsets)):
            label, ws = f"{lab} ({trip.name})", w[o: o + mesh.nvar]
            new = comp.interval_blocks(mesh, trip.mode, label)(ws, w[o + mesh.nvar], p)
            event, reset = (None, None) if split else (trip.event, trip.reset)
            nxt = pieces[(i + 1) % len(pieces)][0].mode
            prev = None if pieces[i - 1][2] else pieces[i - 1][0].event
            fused = event in comp.grad and reset in comp.reset and nxt in comp.f
            entries = [(e, side) for e, sides in comp.sliding.get(trip.mode, {}).items()
                       if e != prev for side in sides]         # as _sliding_entry asks them
            rows = {key: len(salt) + fused + j for j, key in enumerate(entries)}
            K0 = sum(pc.mesh.ntst for pc in self.pieces)
            self.pieces.append(_Piece(trip.mode, event, reset, label, mesh, o,
                                      (K0, K0 + mesh.ntst), len(salt) if fused else None, rows))
            blocks.append(new)
            if fused:
                salt.append(_saltation_sx(*_event_fields(comp, trip.mode, event, reset, nxt,
                                                         mesh.end(ws), p)))
            salt += [_saltation_sx(ca.SX.eye(n), *_entry_fields(comp, trip.mode, e, side,
                                                                ws[:n], p))
                     for e, side in entries]
        # one layout for the blocks of all pieces: they share the problem's ncol
        stacked = ca.densify(ca.vertcat(*blocks).T)        # column-major out: rows of blocks
        salt = ca.densify(ca.horzcat(ca.SX(n * n + 2, 0), *salt))
        self.fn = compiled_function(ca.Function("monodromy_data", [w, p], [stacked, salt]))
        m0 = bvp.meshes[0]
        self.n, self.shape = n, (self.pieces[-1].span[1], n * m0.d, n * (m0.d + 1))
        self.chain = _chain_function(self.pieces, n, self.shape)
        self.entries = [_entry_schedule(self.pieces, i, comp) for i in range(len(self.pieces))]
        self.system, self.k = bvp.system, bvp.k_phase
        self.names = tuple(bvp.system.state_names)

    def matrix(self, comp: "_Compiled", w: np.ndarray, p: np.ndarray) -> np.ndarray | None:
        """M as _compose makes it from this plan's legs (the same products in the same
        order) without building them; None where _compose would take another route or
        fail (a singular piece, a grazing row, one-sided entries that differ, a _jump
        that fails), so that the general path decides and words it."""
        n, nn = self.n, self.n * self.n
        blocks, salt = self.fn(w, p)
        phis = self._phis(blocks)
        if phis is None:
            return None
        salt = salt.reshape(-1, nn + 2)
        ok = (np.abs(salt[:, nn]) > TRANSVERSALITY_TOL * salt[:, nn + 1]).tolist()  # _grazes
        S = salt[:, :nn].reshape(-1, n, n)
        M = np.eye(n)
        for i, (pc, entries) in enumerate(zip(self.pieces, self.entries)):
            for entry in entries:
                E = _entry_matrix(comp, pc, entry, S, ok, w[pc.offset: pc.offset + n], p)
                if E is None:
                    return None
                M = E @ M
            M = phis[i] @ M
            if pc.event is None:
                continue
            if pc.jump_row is not None:
                if not ok[pc.jump_row]:
                    return None
                M = S[pc.jump_row] @ M
                continue
            y1 = _vec(pc.mesh.end(w[pc.offset: pc.offset + pc.mesh.nvar]))
            nxt = self.pieces[(i + 1) % len(self.pieces)].mode
            try:
                jump = _jump(self.system, comp, p, i, pc.mode, pc.event, pc.reset, y1, nxt,
                             pc.label)
            except MonodromyError:
                return None
            M = jump.saltation @ M
        return M if np.isfinite(M).all() else None

    def transfers(self, blocks: np.ndarray) -> list:
        """Phi = d y(1)/d y(0) of each piece's collocation equations at fixed T, or the
        MonodromyError of a singular one: one solve X_k = A_k^-1 B_k per interval."""
        phis = self._phis(blocks)
        if phis is not None:
            return list(phis)
        n, errors = self.n, {}
        blocks = blocks.reshape(self.shape)
        A, B = blocks[:, :, n:], blocks[:, :, :n]
        X = np.full(B.shape, np.nan)              # find the singular pieces one by one
        for i, pc in enumerate(self.pieces):
            try:
                X[slice(*pc.span)] = np.linalg.solve(A[slice(*pc.span)], B[slice(*pc.span)])
            except np.linalg.LinAlgError as err:
                errors[i] = MonodromyError(f"{pc.label}: the collocation Jacobian is "
                                           f"singular ({err})")
        phis = self.chain(X.ravel())[0].reshape(-1, n, n)
        return [errors.get(i, phis[i]) for i in range(len(self.pieces))]

    def _phis(self, blocks: np.ndarray) -> np.ndarray | None:
        """Every piece's Phi from one solve of all intervals; None if one is singular."""
        n = self.n
        blocks = blocks.reshape(self.shape)
        try:
            X = np.linalg.solve(blocks[:, :, n:], blocks[:, :, :n])
        except np.linalg.LinAlgError:
            return None
        return self.chain(X.ravel())[0].reshape(-1, n, n)


def _entry_schedule(pieces: list, i: int, comp: "_Compiled") -> list:
    """[(event, sides, rows, entered)] of piece i's sliding entries, as _sliding_entry
    takes them: ``entered`` when some piece of its mode follows its event."""
    pc, out = pieces[i], []
    for event, sides in comp.sliding.get(pc.mode, {}).items():
        rows = tuple(pc.entry_rows[event, s] for s in sides if (event, s) in pc.entry_rows)
        if rows:
            entered = any(pieces[j - 1].event == event for j in range(len(pieces))
                          if pieces[j].mode == pc.mode)
            out.append((event, tuple(sides), rows, entered))
    return out


def _entry_matrix(comp, pc: _Piece, entry: tuple, S, ok: list, y0, p) -> np.ndarray | None:
    """The saltation _sliding_entry takes for ``entry`` (a planned row, or the numeric
    one where the row grazes); None where it would raise."""
    event, sides, rows, entered = entry
    Ss = []
    for side, r in zip(sides, rows):
        if ok[r]:
            Ss.append(S[r])
        else:
            try:
                Ss.append(saltation_matrix(np.eye(comp.n), comp.grad[event](y0, p),
                                           comp.f[side](y0, p), comp.f[pc.mode](y0, p))[0])
            except MonodromyError:
                if not entered:
                    return None
        if entered and Ss:          # the others are not looked at: no spread, errors kept
            return Ss[0]
    if not Ss or max(float(np.max(np.abs(E - Ss[0]))) for E in Ss) > PHASE_ROW_TOL:
        return None
    return Ss[0]


def _chain_function(pieces: list, n: int, shape: tuple):
    """Phi of every piece (rows of it) from the interval solutions X = A^-1 B (C order).

    Interval k's collocation equations fix its Gauss values from its start y_k,
    dX_k = -A_k^-1 B_k dy_k, and its end Z_k D starts the next interval, so
    dy_(k+1) = (D_0 I - sum_c D_c X_k,c) dy_k: the product along the piece is the
    implicit-function solve of the whole segment's equations.
    """
    K, r, _ = shape                                       # r = n ncol rows per interval
    X, phis = ca.SX.sym("X", K * r * n), []
    for pc in pieces:
        D, Phi = pc.mesh.D, ca.SX.eye(n)
        Dg = ca.sparsify(ca.DM(np.kron(D[None, 1:], np.eye(n))))     # sum_c D_c (.)_c
        for k in range(*pc.span):
            Xk = ca.reshape(X[k * r * n: (k + 1) * r * n], n, r).T
            Phi = ca.mtimes(float(D[0]) * ca.SX.eye(n) - ca.mtimes(Dg, Xk), Phi)
        phis.append(ca.vec(Phi.T))
    return compiled_function(ca.Function("transfers", [X], [ca.densify(ca.vertcat(*phis))]))


def _interval_blocks(mesh, f: ca.Function, p, label: str) -> ca.Function:
    """(ws, T, p) -> [B_k | A_k] = d R_k / d [y_k, X_k] of every interval's collocation
    equations R_k (y_k its start, X_k its Gauss values), stacked: ntst nd x n(d + 1).

    Condensing needs the layout of SegmentMesh.residuals: R_k involves interval k's
    unknowns only, and the continuity rows read y_(k+1) - Z_k D. Checked once per
    mesh, as another layout would give wrong multipliers rather than an error.
    """
    n, d, K = mesh.n, mesh.d, mesh.ntst
    m, r = n * (d + 1), n * d
    ws, T = ca.SX.sym("w", mesh.nvar), ca.SX.sym("T")
    JR = ca.jacobian(ca.vertcat(*mesh.residuals(ws, T, p, f)), ws)
    if JR.shape != (mesh.nvar - n, mesh.nvar):
        raise MonodromyError(f"{label}: {JR.shape[0]} collocation equations for "
                             f"{mesh.nvar - n} free unknowns")
    colloc = [k * m + j for k in range(K) for j in range(r)]
    rows, cols = JR[colloc, :].sparsity().get_triplet()
    link = np.hstack([-np.kron(mesh.D[None, :], np.eye(n)), np.eye(n)])
    want = np.zeros(((K - 1) * n, mesh.nvar))
    for k in range(1, K):
        want[(k - 1) * n: k * n, (k - 1) * m: k * m + n] = link
    cont = JR[[k * m - n + i for k in range(1, K) for i in range(n)], :]
    if not (all(i // r == c // m for i, c in zip(rows, cols))
            and np.array_equal(_constant(cont), want)):
        raise MonodromyError(f"{label}: the collocation equations are not laid out "
                             "interval by interval as the monodromy expects")
    blocks = ca.vertcat(*[JR[k * m: k * m + r, k * m: (k + 1) * m] for k in range(K)])
    return ca.Function("blocks", [ws, T, p], [ca.densify(blocks)])


def _constant(x: ca.SX):
    """The value of an SX without symbols; None if it has some."""
    try:
        return np.asarray(ca.evalf(ca.densify(x)), float).reshape(x.shape)
    except RuntimeError:
        return None


def _event_fields(comp: "_Compiled", mode, event, reset, next_mode, y_end, p) -> tuple:
    """(G_y, grad h, f_prev, f_next) of an event at y_end, symbolic."""
    y_plus, G = comp.reset[reset].casadi(y_end, p)
    return (G, comp.grad[event].casadi(y_end, p), comp.f_sym(mode)(y_end, p),
            comp.f_sym(next_mode)(y_plus, p))


def _entry_fields(comp: "_Compiled", mode, event, side, y0, p) -> tuple:
    """(grad h, f_side, f_slide) of the return from ``side`` onto sliding ``mode``'s surface."""
    return (comp.grad[event].casadi(y0, p), comp.f_sym(side)(y0, p), comp.f_sym(mode)(y0, p))


def _saltation_sx(G, grad, f_prev, f_next):
    """[S row by row, grad h . f_prev, |grad h| |f_prev|]: saltation_matrix, symbolic."""
    grad = ca.vec(grad)
    denom = ca.dot(grad, f_prev)
    scale = ca.sqrt(ca.dot(grad, grad)) * ca.sqrt(ca.dot(f_prev, f_prev))
    S = G + ca.mtimes(f_next - ca.mtimes(G, f_prev), grad.T) / denom
    return ca.vertcat(ca.vec(S.T), denom, scale)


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
def _grazes(denom: float, scale: float) -> bool:
    """Is grad h . f (``denom``) too small against |grad h| |f| (``scale``) for a
    transversal crossing? (NaN grazes: no saltation matrix is claimed.)"""
    return not abs(denom) > TRANSVERSALITY_TOL * scale


def saltation_matrix(G_y, grad_h, f_prev, f_next) -> tuple[np.ndarray, float]:
    """S = G_y + (f_next - G_y f_prev) grad_h^T / (grad_h . f_prev), and the denominator.

    Raises :class:`MonodromyError` when the crossing is not transversal.
    """
    G_y, grad_h = np.asarray(G_y, float), _vec(grad_h)
    f_prev, f_next = _vec(f_prev), _vec(f_next)
    denom = float(grad_h @ f_prev)
    scale = math.sqrt(grad_h @ grad_h) * math.sqrt(f_prev @ f_prev)    # np.linalg.norm's sums
    if _grazes(denom, scale):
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


def _planned(data: np.ndarray, n: int) -> tuple | None:
    """(S, grad h . f_prev) from a row of a plan's saltation data; None where the row
    says grazing: the numeric path then decides, and words the error as it always has."""
    denom = float(data[n * n])
    if _grazes(denom, float(data[n * n + 1])):
        return None
    return data[:n * n].reshape(n, n).copy(), denom


def _planned_jump(system, comp, p, i, pc: _Piece, ws, data, next_mode) -> Jump:
    """The Jump ending piece ``pc`` from its row of saltation data, or by _jump."""
    known = _planned(data, comp.n)
    if known is None:
        return _jump(system, comp, p, i, pc.mode, pc.event, pc.reset, _vec(pc.mesh.end(ws)),
                     next_mode, pc.label)
    return Jump(i, pc.event, pc.reset, known[1], known[0])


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


# ------------------------------------------------------------------ monodromy
@dataclass(frozen=True)
class _Leg:
    """One smooth piece of the cycle; ``event`` None: an interior cut (no event)."""

    mode: str
    event: str | None
    reset: str | None
    y0: np.ndarray
    y1: np.ndarray | None              # None: ``jump`` does without it
    label: str
    transfer: Callable[[], np.ndarray]
    jump: Callable[[int, str], Jump] | None = None     # (i, next mode); None: by _jump
    # (S, denom) of a sliding entry (event, side) where a plan has it; None (or no
    # callable): _sliding_entry computes it
    entry: Callable[[str, str], tuple | None] | None = None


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
        comp = _compiled(system)
        legs = _legs_collocation(sol, comp, p)
    elif method == "variational":
        orbit = source.to_orbit(anchored=False) if isinstance(source, BVPSolution) else source
        system = orbit.system
        p = system.parameter_vector(orbit.params)
        comp = _compiled(system)
        legs = _legs_variational(orbit, comp, p)
    else:
        raise MonodromyError(f"unknown monodromy method {method!r}; use 'collocation' or "
                             "'variational'")
    return _compose(system, comp, p, legs, method)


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
    if not sol.bvp.problem.pieces:
        return []
    plan, w, n = comp.plan(sol.bvp), np.asarray(sol.w, float), comp.n
    blocks, salt = plan.fn(w, p)              # buffers: used up before the next call
    phis, salt = plan.transfers(blocks), salt.reshape(-1, n * n + 2)
    legs, system = [], sol.bvp.system
    for i, pc in enumerate(plan.pieces):
        ws = w[pc.offset: pc.offset + pc.mesh.nvar]
        if pc.jump_row is None:
            y1, jump = _vec(pc.mesh.end(ws)), None
        else:
            y1, jump = None, (lambda i, nxt, pc=pc, ws=ws: _planned_jump(
                system, comp, p, i, pc, ws, salt[pc.jump_row], nxt))
        legs.append(_Leg(pc.mode, pc.event, pc.reset, ws[:n].copy(), y1, pc.label,
                         lambda phi=phis[i]: _raised(phi), jump,
                         lambda event, side, pc=pc: _planned(salt[pc.entry_rows[event, side]], n)))
    return legs


def _raised(phi):
    """A transfer, or its MonodromyError raised (a singular piece of the plan)."""
    if isinstance(phi, MonodromyError):
        raise phi
    return phi


def _compose(system: HybridSystem, comp: _Compiled, p, legs: list, method: str) -> Monodromy:
    """M = S_N Phi_N ... S_1 Phi_1, with the sliding projections where they apply."""
    if not legs:
        raise MonodromyError("the orbit has no segments")
    M, jumps = np.eye(comp.n), []
    for i, leg in enumerate(legs):
        for jump in _sliding_entry(comp, p, legs, i):
            jumps.append(jump)
            M = jump.saltation @ M
        M = leg.transfer() @ M
        if leg.event is None:                    # an interior cut: continuity only
            continue
        nxt = legs[(i + 1) % len(legs)].mode
        jump = leg.jump(i, nxt) if leg.jump else _jump(system, comp, p, i, leg.mode, leg.event,
                                                        leg.reset, leg.y1, nxt, leg.label)
        jumps.append(jump)
        M = jump.saltation @ M
    if not np.isfinite(M).all():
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
        Ss, errors = [], []
        for side in sides:
            try:
                known = leg.entry(event, side) if leg.entry else None
                Ss.append(known or saltation_matrix(np.eye(comp.n), comp.grad[event](leg.y0, p),
                                                    comp.f[side](leg.y0, p),
                                                    comp.f[leg.mode](leg.y0, p)))
            except MonodromyError as err:
                errors.append(f"sliding on {event} from {side}: {err}")
        entered = any(legs[j - 1].event == event for j in range(len(legs))
                      if legs[j].mode == leg.mode)
        if errors and not (entered and Ss):
            raise MonodromyError(f"{leg.label}: {errors[0]}")
        spread = 0.0 if entered else max(float(np.max(np.abs(S - Ss[0][0]))) for S, _ in Ss)
        if spread > PHASE_ROW_TOL:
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
        fast = _planned_floquet(source, method, tol)
        if fast is not None:
            return fast
        mono = source if isinstance(source, Monodromy) else monodromy(source, method)
        return multipliers(mono, tol)
    except (VdbvpError, np.linalg.LinAlgError) as err:
        return Floquet.failed(str(err), method or "")


def _planned_floquet(source, method: str | None, tol: float) -> Floquet | None:
    """The collocation multipliers of a BVPSolution from its plan's matrix alone (no
    legs, Jump or Monodromy objects: most of a point's cost); None: the general path."""
    if not (isinstance(source, BVPSolution) and method in (None, "collocation")
            and source.bvp.problem.pieces):
        return None
    comp = _compiled(source.bvp.system)
    w, p = np.asarray(source.w, float), np.asarray(source.p, float)
    plan = comp.plan(source.bvp)
    M = plan.matrix(comp, w, p)
    if M is None:
        return None
    flow = None
    if plan.k is None:                      # autonomous: the field at the start
        pc = plan.pieces[0]
        flow = _vec(comp.f[pc.mode](w[pc.offset: pc.offset + comp.n].copy(), p))
    return _split(M, plan.k, plan.names, flow, "collocation", tol)


def multipliers(mono: Monodromy, tol: float = STABILITY_TOL) -> Floquet:
    """Split a monodromy matrix into its trivial multiplier and the others."""
    return _split(mono.matrix, mono.phase_index, mono.state_names, mono.flow, mono.method, tol)


def _split(M, k, names, flow, method: str, tol: float) -> Floquet:
    """:func:`multipliers` of M (``flow`` is read only without a phase, k None)."""
    if k is not None:
        mus, trivial = _phase_removed(M, k, names)
    else:
        mus, trivial = _flow_flagged(M, flow)
    if mus.size > 1:
        mus = mus[np.lexsort((-mus.imag, -np.abs(mus)))]
    return Floquet(mus, trivial, Status.OK, "", method, tol)


def _phase_removed(M, k: int, names):
    row = M[k].tolist()         # plain floats: M is finite (monodromy checks it)
    row[k] -= 1.0                                  # M[k] - e_k
    dev = max(map(abs, row))
    if dev > PHASE_ROW_TOL:
        raise MonodromyError(f"the row of the periodic state {names[k]!r} in the "
                             f"monodromy matrix is off e_k by {dev:.3g}: the phase does not "
                             "advance at unit rate in every mode")
    mus = _eigvals(M[_without(len(names), k)])
    value = complex(M[k, k])
    return mus, Trivial(TrivialKind.PHASE, value, abs(value - 1), True, names[k])


def _eigvals(P: np.ndarray) -> np.ndarray:
    """np.linalg.eigvals as complex; a finite 1 x 1 matrix is its own eigenvalue (eigvals'
    set-up costs ~30 us, a tenth of a point's multipliers)."""
    if P.shape == (1, 1) and math.isfinite(P[0, 0]):
        return P.ravel().astype(complex)
    return np.linalg.eigvals(P).astype(complex)


def _flow_flagged(M, f):
    """Autonomous: the eigenvalue nearest 1 among those whose eigenvector is along f."""
    mus, V = np.linalg.eig(M)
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
    mu, prod = fl.multipliers, np.multiply.reduce      # np.prod without its wrapper
    if mu.size == 1:            # one state besides the phase: the products are mu -+ 1 and 1
        m = complex(mu[0])
        return {"stability": fl.max_modulus - 1, "FP": (m - 1).real, "PD": (m + 1).real,
                "NS": 1.0}
    pairs = [mu[i] * mu[j] - 1 for i in range(len(mu)) for j in range(i + 1, len(mu))]
    return {"stability": fl.max_modulus - 1, "FP": float(prod(mu - 1).real),
            "PD": float(prod(mu + 1).real), "NS": float(prod(np.array(pairs, complex)).real)}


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
