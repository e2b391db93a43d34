"""A signature as one multi-segment collocation BVP, solved by IPOPT.

The model (:class:`SignatureProblem`: system, signature, boundary conditions
and extra conditions) is separate from the discretisation settings
(:class:`~vdbvp.collocation.Collocation`); :func:`discretize` joins them into a
:class:`DiscreteBVP` with an inspectable layout of unknowns and equations.

Boundary conditions, for segments i = 1..M with durations T_i:
  * event_i(y_i(1)) = 0                      (each segment ends on its event)
  * y_{i+1}(0) = reset_i(y_i(1))             (links, and i = M closes the cycle)
The closing link also shifts the periodic state by one period, less one
period per wrap triplet (I5-I7): an *anchored* signature (one wrap, as in the
paper) closes through g_2pi; a *cyclic* one (no wrap) through the shift, so
its durations sum to the period and t = 0 falls wherever it falls.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
from scipy.integrate import solve_ivp
from scipy.sparse.linalg import splu

from .collocation import Bisection, Collocation, Equidistribution, MeshAdapter, SegmentMesh
from ..errors import ParameterError, SignatureError, SolverError
from .model import HybridSystem
from .orbit import ISOLATION_TOL, Orbit, Segment, anchor, not_isolated
from .signature import check_signature
from .solvers import solve_square, square_nlpsol


class SignatureProblem:
    """The BVP model of one signature: segments, links, closure (no discretisation)."""

    def __init__(self, system: HybridSystem, signature: list, splits=(),
                 open_section: bool = False):
        """``splits``: 0-based indices of segments cut in two at an interior point
        (no event there; conditions such as adding-sliding act on the cut).
        ``open_section`` (autonomous systems): the section triplet does not have to
        end on the section; the phase is then free, and a phase condition
        (:func:`vdbvp.core.phase.integral_phase`) must be added to fix it."""
        self.system = system
        self.open_section = bool(open_section)
        self.signature = list(signature)
        self.triplets = check_signature(system, self.signature, cyclic=True)
        self.splits = tuple(sorted(set(splits)))
        for k in self.splits:
            if not 0 <= k < len(self.triplets):
                raise SignatureError(f"split segment {k + 1} is outside the signature "
                                     f"{self.signature}")
        # pieces: (triplet, label, ends_on_split); piece_segments: their 0-based segment
        self.pieces, self.piece_segments = [], []
        for k, trip in enumerate(self.triplets):
            if k in self.splits:
                self.pieces.append((trip, f"seg{k + 1}a", True))
                self.pieces.append((trip, f"seg{k + 1}b", False))
                self.piece_segments += [k, k]
            else:
                self.pieces.append((trip, f"seg{k + 1}", False))
                self.piece_segments.append(k)
        wraps = [t.name for t in self.triplets if system.wrap and (t.event, t.reset) == system.wrap]
        if len(wraps) > 1:
            raise SignatureError(f"signature {self.signature} wraps the period {len(wraps)} times "
                                 f"({', '.join(wraps)}); only period-one orbits are supported")
        self.n_wraps = len(wraps)
        self.formulation = "anchored" if wraps else "cyclic"
        if self.open_section and system.phase_index is not None:
            raise SignatureError(f"a phase condition is for autonomous systems; {system.name} "
                                 f"has the forcing phase {system.state_names[system.phase_index]}, "
                                 "whose wrap fixes the phase")
        if self.open_section and not wraps:
            raise SignatureError(f"signature {self.signature} has no section triplet to open: its "
                                 "events fix the phase; no phase condition is needed")

    @classmethod
    def for_orbit(cls, orbit: Orbit, splits=()) -> "SignatureProblem":
        """The problem of an orbit's own signature: cyclic where the orbit has events,
        anchored (one segment closed through the wrap) where it has none."""
        return cls(orbit.system, orbit.bvp_signature, splits)

    def __repr__(self):
        sp = f", splits={list(self.splits)}" if self.splits else ""
        sp += ", open section" if self.open_section else ""
        return f"SignatureProblem({self.system.name}, {self.signature}, {self.formulation}{sp})"

    def piece_index(self, segment: int, part: str = "") -> int:
        """Index in ``pieces`` of 0-based signature segment ``segment`` (part 'a'/'b' if split)."""
        label = f"seg{segment + 1}{part}"
        for i, (_, lab, _) in enumerate(self.pieces):
            if lab == label or (not part and lab == label + "a"):
                return i
        raise SignatureError(f"no segment {label} in {self!r}")


BVP_CACHE = 32          # DiscreteBVPs kept per system (each a few MB of CasADi graphs)


def discretize(problem: SignatureProblem, settings: Collocation = Collocation(),
               meshes: list | None = None) -> "DiscreteBVP":
    """Join a model and discretisation settings (uniform meshes unless given).

    Equal problems on equal meshes share one DiscreteBVP (it is not changed once
    built): a discovery builds the same few signatures over and over."""
    n = len(problem.system.states)
    if meshes is None:
        meshes = [SegmentMesh.uniform(n, settings.ntst, settings.ncol) for _ in problem.pieces]
    key = (tuple(problem.signature), problem.splits, problem.open_section, settings,
           tuple((m.n, m.d, m.mesh.tobytes()) for m in meshes))
    # per system as it is now: numeric() is rebuilt whenever the system changes
    kept = problem.system.numeric().derived.setdefault("bvps", OrderedDict())
    bvp = kept.pop(key, None)
    if bvp is None:
        bvp = DiscreteBVP(problem, settings, meshes)
    kept[key] = bvp                                 # most recent last
    if len(kept) > BVP_CACHE:
        kept.popitem(last=False)
    return bvp


@dataclass
class _Block:
    name: str
    start: int
    stop: int


class DiscreteBVP:
    """Unknowns w = [seg 1 values, T_1, seg 2 values, T_2, ...]; equations F(w, p) = 0."""

    def __init__(self, problem: SignatureProblem, settings: Collocation, meshes: list):
        self.problem, self.settings, self.meshes = problem, settings, meshes
        sysm = problem.system
        self.system = sysm
        num = sysm.numeric()
        self.k_phase = sysm.phase_index
        n = len(sysm.states)
        self.unknowns, self.equations = [], []
        offs, pos = [], 0
        for (trip, lab, _), m in zip(problem.pieces, meshes):
            self.unknowns.append(_Block(f"{lab} {trip.name} ({trip.mode}) states", pos, pos + m.nvar))
            self.unknowns.append(_Block(f"{lab} {trip.name} duration T", pos + m.nvar,
                                        pos + m.nvar + 1))
            offs.append(pos)
            pos += m.nvar + 1
        self.offsets, self.nw = offs, pos
        w, p = ca.SX.sym("w", pos), sysm.p
        self.w_sym, self.p_sym = w, p
        f = {m: ca.Function(f"f_{m}", [sysm.y, p], [rhs]) for m, rhs in sysm.modes.items()}
        ev = {e: ca.Function(f"h_{e}", [sysm.y, p], [g]) for e, g in sysm.events.items()}
        rs = {r: ca.Function(f"g_{r}", [sysm.y, p], [g]) for r, g in sysm.resets.items()}
        parts = []
        segs = [self.segment_unknowns(w, i) for i in range(len(meshes))]
        for (trip, lab, _), m, (ws, T) in zip(problem.pieces, meshes, segs):
            parts.append((f"{lab} {trip.name} collocation",
                          ca.vertcat(*m.residuals(ws, T, p, f[trip.mode]))))
        # the period stays symbolic in p (right when a parameter of it is a free unknown);
        # an autonomous orbit's period is free: the sum of the durations
        if self.k_phase is None:
            self.period = sum(self.duration_expr(i) for i in range(len(meshes)))
        else:
            self.period = sysm.period_expr
        self.period_of = ca.Function("period", [w, p], [self.period])
        shift = ca.SX.zeros(n)
        if self.k_phase is not None:
            shift[self.k_phase] = self.period * (1 - problem.n_wraps)
        shifted = self.k_phase is not None and problem.n_wraps == 0
        M = len(meshes)
        for i, ((trip, lab, split), m) in enumerate(zip(problem.pieces, meshes)):
            y_end = m.end(segs[i][0])
            j = (i + 1) % M
            nxt, nlab, _ = problem.pieces[j]
            y_next = meshes[j].start(segs[j][0])
            if split:                                   # an interior cut: continuity only
                parts.append((f"link {lab}->{nlab}: continuity at the cut", y_next - y_end))
                continue
            if not (problem.open_section and (trip.event, trip.reset) == sysm.wrap):
                parts.append((f"{lab} {trip.name} ends on {trip.event} = 0",
                              ev[trip.event](y_end, p)))
            closing = j == 0
            rhs = rs[trip.reset](y_end, p) - (shift if closing else 0)
            parts.append((f"link {lab}->{nlab}: y(0) of {nxt.name} = {trip.reset}(y(1) of "
                          f"{trip.name})" + (" - period shift" if closing and shifted else ""),
                          y_next - rhs))
            if closing:
                closing_part = len(parts) - 1
        pos = 0
        for name, expr in parts:
            self.equations.append(_Block(name, pos, pos + expr.numel()))
            pos += expr.numel()
        self.closing = self.equations[closing_part]       # the link that closes the cycle
        self.F_expr = ca.vertcat(*[e for _, e in parts])
        self.F = ca.Function("F", [w, p], [self.F_expr])
        self.J = ca.Function("J", [w, p], [ca.jacobian(self.F_expr, w)])
        self._quad = {name: ca.Function(f"q_{name}", [sysm.y, p], [q])
                      for name, q in sysm.quadratures.items()}
        self._num = num
        self._solver = None
        self.derived = {}          # built from this BVP alone (margins, outputs): shared

    # ---- symbolic views for conditions (expressions in w_sym, p_sym)
    def start_expr(self, i: int):
        return self.meshes[i].start(self.segment_unknowns(self.w_sym, i)[0])

    def end_expr(self, i: int):
        return self.meshes[i].end(self.segment_unknowns(self.w_sym, i)[0])

    def duration_expr(self, i: int):
        return self.segment_unknowns(self.w_sym, i)[1]

    def integral_expr(self, name: str | None = None):
        """Integral over the whole orbit of a quadrature's integrand."""
        q = self._quad[name or next(iter(self._quad))]
        return sum(m.integral(*self.segment_unknowns(self.w_sym, i), self.p_sym, q)
                   for i, m in enumerate(self.meshes))

    def output_expr(self, name: str):
        """A named output (``HybridSystem.output``) as an expression in (w_sym, p_sym):
        the mean over the period, or the max/min over the collocation nodes."""
        out = self.system.outputs.get(name)
        if out is None:
            raise SignatureError(f"system {self.system.name} has no output {name!r} "
                                 f"(outputs: {', '.join(self.system.outputs) or 'none'})")
        if out.reduce == "mean":
            return self.integral_expr(name) / self.period
        f = ca.Function(f"o_{name}", [self.system.y, self.p_sym], [out.expr])
        vals = [f(Z[:, r], self.p_sym) for i, m in enumerate(self.meshes)
                for _, Z in m.intervals(self.segment_unknowns(self.w_sym, i)[0])
                for r in range(m.d + 1)]
        vals = ca.vertcat(*vals)
        return ca.mmax(vals) if out.reduce == "max" else ca.mmin(vals)

    # ---- layout
    def start_time(self, w) -> float:
        """Physical time at the start of the first piece: its phase state, or 0 for an
        autonomous system (whose time origin is arbitrary)."""
        return 0.0 if self.k_phase is None else float(w[self.offsets[0] + self.k_phase])

    def segment_unknowns(self, w, i: int):
        o = self.offsets[i]
        nv = self.meshes[i].nvar
        return w[o: o + nv], w[o + nv]

    def describe(self) -> str:
        """Table of unknown and equation blocks with their index ranges."""
        lines = [f"{self.problem!r}: {self.nw} unknowns, {self.F_expr.numel()} equations, "
                 f"jacobian nonzeros {self.jacobian_nnz()}",
                 f"parameters p = ({', '.join(self.system.parameter_names)}) are fixed",
                 "unknowns:"]
        lines += [f"  [{b.start:5d}:{b.stop:5d}] {b.name}" for b in self.unknowns]
        lines.append("equations:")
        lines += [f"  [{b.start:5d}:{b.stop:5d}] {b.name}" for b in self.equations]
        return "\n".join(lines)

    def jacobian_nnz(self) -> int:
        return ca.jacobian(self.F_expr, self.w_sym).nnz()

    def equation_name(self, index: int) -> str:
        return next(b.name for b in self.equations if b.start <= index < b.stop)

    # ---- initial guesses
    def pack(self, pieces) -> np.ndarray:
        """Unknowns from one ``(states(tau) for tau in [0, 1], duration)`` per BVP piece:
        the one way an orbit, a restart or a split guess becomes a vector."""
        if len(pieces) != len(self.meshes):
            raise SignatureError(f"a guess needs {len(self.meshes)} pieces, got {len(pieces)}")
        w = np.zeros(self.nw)
        for (states, T), m, o in zip(pieces, self.meshes, self.offsets):
            w[o: o + m.nvar] = m.pack(states)
            w[o + m.nvar] = T
        return w

    def guess_from_orbit(self, orbit: Orbit, split_times: dict | None = None) -> np.ndarray:
        """Unknowns sampled from an orbit of the same signature (any method).

        A split segment is cut at ``split_times[segment]`` (0-based), else midway.
        """
        pieces = []
        for k, (t0, t1) in enumerate(orbit_pieces(orbit, self.problem)):
            if k in self.problem.splits:
                ts = (split_times or {}).get(k, 0.5 * (t0 + t1))
                pieces += [(t0, ts), (ts, t1)]
            else:
                pieces.append((t0, t1))
        return self.pack([(lambda tau, a=a, b=b: orbit.state_at(a + tau * (b - a)), b - a)
                          for a, b in pieces])

    def durations(self, w: np.ndarray) -> np.ndarray:
        return np.array([w[o + m.nvar] for o, m in zip(self.offsets, self.meshes)])

    # ---- solve
    def solve(self, params, guess, *, residual_tol: float = 1e-10) -> "BVPSolution":
        """Solve F(w, p) = 0 with IPOPT from ``guess`` (Orbit, BVPSolution or array)."""
        p = self.parameter_values(params)
        w0 = self._guess_vector(guess)
        bad = [i for i, T in enumerate(self.durations(w0)) if not T > 0]
        if bad:
            i = bad[0]
            raise SignatureError(f"segment {i + 1} ({self.problem.signature[i]}): duration guess "
                                 f"{self.durations(w0)[i]:.3g} must be > 0; start from an orbit "
                                 "of this signature")
        if self._solver is None:
            self._solver = _ipopt(self.w_sym, self.p_sym, self.F_expr)
        w, stats = solve_square(self._solver, self.F, w0, p, residual_tol, self.equation_name,
                                what=f"signature {{{', '.join(self.problem.signature)}}} at "
                                     f"{self.param_dict(p)}", J=self.J)
        T = self.durations(w)
        if np.any(T < 0):
            i = int(np.argmin(T))
            raise SolverError(f"signature {{{', '.join(self.problem.signature)}}}: IPOPT converged "
                              f"to a solution with duration {T[i]:.3g} < 0 in segment "
                              f"{self.problem.pieces[i][1]} ({self.problem.pieces[i][0].name}), which "
                              "is no orbit; start from a guess of this signature (IPOPT status "
                              f"{stats['ipopt_status']}, largest residual {stats['residual']:.3g})",
                              None, stats)
        stats["isolation"] = self.isolation(w, p)
        if np.isnan(stats["isolation"]):
            raise SolverError(f"signature {{{', '.join(self.problem.signature)}}} at "
                              f"{self.param_dict(p)}: the linearised BVP is singular at the "
                              "solution (an event reached tangentially, or an equilibrium "
                              "taken for an orbit): no isolated orbit; change the parameters "
                              "or start from another guess", None, stats)
        if stats["isolation"] < ISOLATION_TOL:      # a member of a family: no one answer
            raise not_isolated(f"signature {{{', '.join(self.problem.signature)}}} at "
                               f"{self.param_dict(p)}", stats["isolation"])
        return BVPSolution(self, w, p, stats)

    def isolation(self, w, p) -> float:
        """Smallest singular value of I - M, M the Jacobian of the discrete period map
        (y(0) of the first piece -> its image through the closing link): the Schur
        complement of the BVP Jacobian on the closing link. ~0 where the orbit is one
        of a family (J is singular); nan where the rest of J is singular too (an event
        reached tangentially, or an equilibrium, whose duration is arbitrary)."""
        J = self.J(w, p).sparse().tocsr()
        n = len(self.system.states)
        c = np.arange(self.offsets[0], self.offsets[0] + n)
        r0, r1 = self.closing.start, self.closing.stop
        rows = np.r_[0:r0, r1:J.shape[0]]
        cols = np.setdiff1d(np.arange(J.shape[1]), c)
        try:
            lu = splu(J[rows][:, cols].tocsc())
        except RuntimeError:
            return float("nan")
        X = lu.solve(J[rows][:, c].toarray())
        S = J[r0:r1][:, c].toarray() - J[r0:r1][:, cols] @ X
        return float(np.linalg.svd(S, compute_uv=False).min())

    def parameter_values(self, params) -> np.ndarray:
        names = self.system.parameter_names
        if isinstance(params, dict):
            return self.system.parameter_vector(params)
        arr = np.atleast_1d(np.asarray(params, float))
        if arr.size != len(names):
            raise ParameterError(f"expected {len(names)} parameters ({', '.join(names)}), "
                                 f"got {arr.size}")
        return self.system.parameter_vector(dict(zip(names, arr)))

    def param_dict(self, p) -> dict:
        return {k: float(v) for k, v in zip(self.system.parameter_names, p)}

    def _guess_vector(self, guess) -> np.ndarray:
        if isinstance(guess, Orbit):
            return self.guess_from_orbit(guess)
        if isinstance(guess, BVPSolution):
            return guess.resampled(self)
        w0 = np.asarray(guess, float).ravel()
        if w0.size != self.nw:
            raise SignatureError(f"initial guess has {w0.size} values, the BVP has {self.nw}")
        return w0


def _ipopt(w, p, F):
    return square_nlpsol("bvp", w, p, F, max_iter=100)


@dataclass
class BVPSolution:
    """A converged solution: unknowns ``w`` at parameters ``p``."""

    bvp: DiscreteBVP
    w: np.ndarray
    p: np.ndarray
    stats: dict = field(default_factory=dict)

    @property
    def params(self) -> dict:
        return self.bvp.param_dict(self.p)

    @property
    def durations(self) -> np.ndarray:
        return self.bvp.durations(self.w)

    def segment_states(self, i: int):
        """(tau nodes, states) of segment i."""
        ws, _ = self.bvp.segment_unknowns(self.w, i)
        return self.bvp.meshes[i].node_values(np.asarray(ws))

    def resampled(self, other: DiscreteBVP) -> np.ndarray:
        """This solution's unknowns interpolated onto another discretisation."""
        if other.problem.signature != self.bvp.problem.signature:
            raise SignatureError(f"cannot start {other.problem.signature} from a solution of "
                                 f"{self.bvp.problem.signature}")
        w = np.zeros(other.nw)
        for i, (m_new, o) in enumerate(zip(other.meshes, other.offsets)):
            ws, T = self.bvp.segment_unknowns(self.w, i)
            w[o: o + m_new.nvar] = self.bvp.meshes[i].resample(np.asarray(ws), m_new)
            w[o + m_new.nvar] = T
        return w

    def integral(self, name: str | None = None) -> float:
        """Integral of a quadrature's integrand over the whole orbit (Gauss rule)."""
        q = self.bvp._quad[name or next(iter(self.bvp._quad))]
        tot = 0.0
        for i, m in enumerate(self.bvp.meshes):
            ws, T = self.bvp.segment_unknowns(self.w, i)
            tot += float(m.integral(np.asarray(ws), T, self.p, q))
        return tot

    def to_orbit(self, anchored: bool = True) -> Orbit:
        """The same Orbit object the simulator returns, anchored at t = 0.

        ``anchored=False`` keeps the BVP's own segment order and continuous
        times (what continuation monitors need: segment numbers stay put).
        """
        bvp, sysm = self.bvp, self.bvp.system
        k = bvp.k_phase
        qnames = list(sysm.quadratures)
        segs, t, cut = [], None, None
        for i, ((trip, _, split), m) in enumerate(zip(bvp.problem.pieces, bvp.meshes)):
            ws, T = bvp.segment_unknowns(self.w, i)
            ws = np.asarray(ws, float)
            t0 = self.bvp.start_time(self.w) if t is None else t
            dense = _CollocationDense(m, ws, float(T), t0, self.p,
                                      [bvp._quad[q] for q in qnames], bvp._num.rhs[trip.mode])
            if cut is not None:                  # second part of a split segment: rejoin
                first = segs.pop()
                dense = _Joined(first.dense, t0, dense, len(sysm.states))
                t0 = first.t_start
            segs.append(Segment(trip.mode, t0, t0 + float(T) if cut is None else t + float(T),
                                trip.event, trip.reset, dense, trip.name))
            t = segs[-1].t_end
            cut = t if split else None
        period = float(bvp.period_of(self.w, self.p))
        if anchored and k is not None:                  # autonomous: starts where it starts
            segs = anchor(sysm, segs, period, k)
        return Orbit(sysm, self.params, segs, period, "collocation",
                     {"formulation": bvp.problem.formulation, **self.stats}, solution=self)


class _Joined:
    """Dense output of a split segment's two parts, quadratures running on."""

    def __init__(self, a, t_cut: float, b, n: int):
        self.a, self.t_cut, self.b, self.n = a, t_cut, b, n
        self._offset = None

    @property
    def offset(self) -> np.ndarray:
        """The first part's quadratures at the cut (on first use: most callers want states)."""
        if self._offset is None:
            self._offset = np.asarray(self.a(self.t_cut))[self.n:]
        return self._offset

    def states(self, t: float) -> np.ndarray:
        return (self.a if t <= self.t_cut else self.b).states(t)

    def refined_states(self, t: float) -> np.ndarray:
        return (self.a if t <= self.t_cut else self.b).refined_states(t)

    def __call__(self, t: float) -> np.ndarray:
        if t <= self.t_cut:
            return self.a(t)
        z = np.array(self.b(t), float)
        z[self.n:] += self.offset
        return z


class _CollocationDense:
    """Dense output of a collocation segment in physical time: states, then quadratures."""

    def __init__(self, mesh: SegmentMesh, ws, T, t0, p, quads, rhs=None):
        self.poly, self.T, self.t0, self.p = mesh.polynomial(ws), T, t0, p
        self.mesh, self.quads, self.rhs = mesh, quads, rhs
        g, wts = np.polynomial.legendre.leggauss(mesh.d + 2)
        self.gx, self.gw = 0.5 * (g + 1), 0.5 * wts
        self._cum = None

    @property
    def cum(self) -> list:
        """Running integrals at the mesh points, on first use (margins and restarts need
        only states)."""
        if self._cum is None:
            cum = [np.zeros(len(self.quads))]
            for k in range(self.mesh.ntst):
                cum.append(cum[-1] + self._int(self.mesh.mesh[k], self.mesh.mesh[k + 1]))
            self._cum = cum
        return self._cum

    def _int(self, a: float, b: float) -> np.ndarray:
        if not self.quads or b <= a:
            return np.zeros(len(self.quads))
        vals = [[float(q(self.poly(a + (b - a) * x), self.p)) for q in self.quads] for x in self.gx]
        return self.T * (b - a) * (self.gw @ np.array(vals))

    def states(self, t: float) -> np.ndarray:
        """States only (no quadrature work): what margins and plots need."""
        tau = min(max((t - self.t0) / self.T, 0.0), 1.0) if self.T > 0 else 0.0
        return self.poly(tau)

    def refined_states(self, t: float) -> np.ndarray:
        """States at t integrated (DOP853, tight) with the mode's field from the mesh
        point before t: mesh-point values are superconvergent, O(h^(2 NCOL)), the
        polynomial between them only O(h^(NCOL+1)) (~1e-8 at default meshes), which
        is too coarse for an output such as the largest x of an orbit."""
        tau = min(max((t - self.t0) / self.T, 0.0), 1.0) if self.T > 0 else 0.0
        k = int(np.clip(np.searchsorted(self.mesh.mesh, tau, side="right") - 1, 0,
                        self.mesh.ntst - 1))
        t_k, y_k = self.t0 + self.mesh.mesh[k] * self.T, self.poly(self.mesh.mesh[k])
        if self.rhs is None or t <= t_k:
            return self.poly(tau)
        n = len(y_k)
        sol = solve_ivp(lambda s, y: np.asarray(self.rhs(y, self.p)).ravel()[:n], (t_k, t), y_k,
                        method="DOP853", rtol=1e-13, atol=1e-14)
        return sol.y[:, -1]

    def __call__(self, t: float) -> np.ndarray:
        tau = min(max((t - self.t0) / self.T, 0.0), 1.0) if self.T > 0 else 0.0
        k = int(np.clip(np.searchsorted(self.mesh.mesh, tau, side="right") - 1, 0, self.mesh.ntst - 1))
        q = self.cum[k] + self._int(self.mesh.mesh[k], tau)
        return np.concatenate([self.poly(tau), q])


def orbit_pieces(orbit: Orbit, problem: SignatureProblem) -> list:
    """Time intervals of ``orbit`` matching each triplet of ``problem`` (in order).

    An anchored problem needs the orbit's own signature; a cyclic one the
    orbit's physical triplets up to rotation (the wrap piece merges into the
    segment it interrupts).
    """
    sig = problem.signature
    segs = orbit.segments
    if problem.formulation == "anchored":
        if orbit.signature != sig:
            raise SignatureError(f"the orbit at {orbit.params} has signature {orbit.signature}, "
                                 f"not {sig}; start from an orbit of this signature")
        return [(s.t_start, s.t_end) for s in segs]
    wrap = orbit.system.wrap
    items = [(s.triplet, s.t_start, s.t_end, (s.event, s.reset) == wrap) for s in segs]
    if items and items[-1][3]:                       # merge the wrap piece into the first
        last = items.pop()
        first = items.pop(0) if items else None
        if first is None or first[0] is None:
            raise SignatureError("cannot build a cyclic guess from this orbit")
        items.insert(0, (first[0], last[1] - orbit.period, first[2], False))
    names = [it[0] for it in items]
    for r in range(len(names)):
        if names[r:] + names[:r] == sig:
            rot = items[r:] + [(a, b + orbit.period, c + orbit.period, d) for a, b, c, d in items[:r]]
            return [(b, c) for _, b, c, _ in rot]
    raise SignatureError(f"the orbit at {orbit.params} has cyclic signature {names}, which is not "
                         f"a rotation of {sig}; start from an orbit of this signature")


# ------------------------------------------------------------------ accuracy
def refined(bvp: DiscreteBVP, sol: BVPSolution | None = None, factor: int = 2,
            adapter: MeshAdapter | None = None) -> DiscreteBVP:
    """The same problem on meshes with ``factor`` times the intervals, placed by
    ``adapter`` from ``sol`` (default: equidistributed), or bisected without ``sol``."""
    adapter = adapter or Equidistribution()
    meshes = []
    for i, m in enumerate(bvp.meshes):
        if sol is None:
            mesh = Bisection().mesh(m, None, factor * m.ntst)
        else:
            mesh = adapter.mesh(m, np.asarray(bvp.segment_unknowns(sol.w, i)[0]),
                                factor * m.ntst)
        mesh = np.asarray(mesh, float)
        if len(mesh) != factor * m.ntst + 1 or mesh[0] != 0 or mesh[-1] != 1 \
                or np.any(np.diff(mesh) <= 0):
            raise SolverError(f"{type(adapter).__name__} broke its contract on segment "
                              f"{i + 1}: a mesh must be {factor * m.ntst + 1} increasing "
                              "points from 0 to 1")
        meshes.append(SegmentMesh(m.n, mesh, m.d))
    return DiscreteBVP(bvp.problem, bvp.settings, meshes)


def compare(coarse: BVPSolution, fine: BVPSolution) -> np.ndarray:
    """Per segment: max difference of duration, end state and quadrature integrals."""
    out = []
    quads = list(coarse.bvp._quad.values())
    for i in range(len(coarse.bvp.meshes)):
        diffs = []
        for s in (coarse, fine):
            ws, T = s.bvp.segment_unknowns(s.w, i)
            m = s.bvp.meshes[i]
            ws = np.asarray(ws)
            diffs.append(np.concatenate([[float(T)], m.end(ws),
                                         [float(m.integral(ws, T, s.p, q)) for q in quads]]))
        out.append(float(np.max(np.abs(diffs[0] - diffs[1]))))
    return np.array(out)


def solve_accurate(problem: SignatureProblem, params, guess,
                   settings: Collocation = Collocation(),
                   adapter: MeshAdapter | None = None) -> BVPSolution:
    """Solve, estimate the error per segment against a solve on bisected meshes, and
    (with ``settings.adapt``) double NTST on meshes placed by ``adapter`` (default
    :class:`Equidistribution`) until the estimate meets ``settings.tol``. The returned
    solution carries ``stats['error_estimate']`` (per segment) and ``stats['ntst']``."""
    bvp = discretize(problem, settings)
    sol = bvp.solve(params, guess)
    while True:
        fine_bvp = refined(bvp)
        fine = fine_bvp.solve(params, sol)
        err = compare(sol, fine)
        ntst = [m.ntst for m in bvp.meshes]
        if err.max() <= settings.tol or not settings.adapt:
            break
        if 2 * max(ntst) > settings.max_ntst:
            from ..errors import SolverError
            raise SolverError(f"signature {problem.signature}: error estimate {err.max():.2g} "
                              f"> tol {settings.tol:g} with NTST up to {max(ntst)}; raise "
                              f"max_ntst or tol, or use a larger ncol")
        bvp = refined(bvp, sol, adapter=adapter)
        sol = bvp.solve(params, sol)
    sol.stats.update(error_estimate=err.tolist(), ntst=ntst, ncol=settings.ncol)
    return sol


def solve_orbit(system: HybridSystem, params: dict, signature: list | None = None,
                settings: Collocation = Collocation(), guess: Orbit | None = None,
                adapter: MeshAdapter | None = None) -> Orbit:
    """Periodic orbit by collocation; the simulator supplies signature and guess."""
    from .simulate import periodic_orbit
    guess = guess or periodic_orbit(system, params)
    problem = SignatureProblem(system, signature or guess.signature)
    sol = solve_accurate(problem, params, guess, settings, adapter)
    return sol.to_orbit()
