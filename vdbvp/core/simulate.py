"""Exact event-driven simulation of hybrid systems and their periodic orbits.

Each mode is integrated with DOP853 at tight tolerance (one compiled CasADi
call per step, :mod:`vdbvp.core.rk`); events are bracketed on a sub-grid of
every step and located on the dense output with Brent's method.

Boundaries need care, since there an event can start at zero:

* an event that starts on its surface (|g| <= event_tol) is decided by the
  sign of its first non-vanishing Lie derivative along the mode's field: out
  of the mode, the mode ends at once (a zero-length segment, e.g. a stick
  entered exactly where a slip begins); into the mode, it is armed, and its
  end is searched after the excursion inside (a slip leaving stick at v = 0
  with dv/dt = 0 must run, not end where it starts);
* zero-length segments are dropped: the orbit on a sliding bifurcation is the
  limit of both sides, whose vanishing segment has no length;
* a zero-length excursion that returns to the mode it left (an excursion too
  small for the integrator to resolve, near a grazing) resumes that mode with
  the event disarmed until it is clearly inside again.

Periodic orbits of periodically forced systems are fixed points of the period
map P (state at phase 0 -> state one forcing period later). Orbits with a stick
phase forget their past and repeat after one period; stick-free orbits
contract slowly, so the fixed point is solved by Newton on P(x) - x, to the
accuracy the integrator can deliver.

Trajectories merge: after a stick (or any motion that forgets where it came
from) two runs that enter the same mode at the same time and state have the
same future. A period run given a reference run of the same period joins it
there and takes the rest from it (the isolation check's neighbours, the
transient's repeats), instead of integrating it again.
"""

from __future__ import annotations

import math
import weakref
from bisect import bisect_left
from dataclasses import dataclass, replace
from functools import lru_cache

import casadi as ca
import numpy as np
from scipy.optimize import minimize_scalar

from ..errors import ModelError, SimulationError, VdbvpError
from .model import HybridSystem
from .orbit import ISOLATION_TOL, Orbit, Segment, not_isolated
from . import rk_native
from .compiled import BuildError, CompileOptions, FastFunction, warn_fallback
from .rk import TOO_SMALL, Dop853
from .rk_native import NativeSteps

EPS = np.finfo(float).eps


@dataclass(frozen=True)
class SimOptions:
    rtol: float = 1e-13
    atol: float = 1e-14
    max_step: float = 0.1
    substeps: int = 8              # event signs checked at this many points per step
    transient_periods: int = 3
    newton_tol: float = 1e-12      # |P(x) - x| accepted outright ...
    fixed_point_tol: float = 1e-11  # ... if the fixed point's error it implies is below this
    newton_maxiter: int = 25
    max_backtracks: int = 30
    max_period_maps: int = 300     # period maps one orbit may take (transient, Newton, checks)
    max_events_per_period: int = 1000
    max_steps_per_mode: int = 100_000
    event_tol: float = 1e-12       # |event| (and its Lie derivatives) below this counts as zero
    time_tol: float = 1e-13        # segments shorter than this are the zero-length ones
    # with ``functions``: the quiet steps in C (rk_native; the same steps to the bit)
    native: CompileOptions | None = None

    def __post_init__(self):
        if not (isinstance(self.substeps, int) and 1 <= self.substeps <= 1000):
            raise VdbvpError(f"SimOptions: substeps = {self.substeps!r} must be an integer in "
                             "[1, 1000] (events are only seen at sub-steps)")


# The mode's exits at its start: each val = direction * g and its first two Lie
# derivatives (d/dt, d2/dt2 along the mode's field; they decide events that start
# on their surface), in one buffered call; compiled once per numeric system.
_STARTS = weakref.WeakKeyDictionary()


def _start_function(num, mode: str) -> FastFunction:
    cache = _STARTS.setdefault(num, {})
    if mode not in cache:
        s = num.system
        z = ca.SX.sym("z", num.n + num.nq)
        g, d1, d2 = [], [], []
        for tr in num.exits(mode):
            g.append(tr.direction * s.events[tr.event])
            d1.append(ca.jtimes(g[-1], s.y, s.modes[mode]))
            d2.append(ca.jtimes(d1[-1], s.y, s.modes[mode]))
        out = [ca.substitute(ca.vertcat(ca.SX(0, 1), *e), s.y, z[: num.n]) for e in (g, d1, d2)]
        cache[mode] = FastFunction(ca.Function(f"start_{mode}", [z, s.p], out))
    return cache[mode]


# The DOP853 step of each mode's field on z = (y, quadratures) (the quadratures do
# not feed back: their rate is a function of y), with the mode's exit events at the
# m sub-step states of every step, in one call. Looked up per numeric system, built
# once per process for equal functions: every task of a run resolves its own copy
# of the system, and a build costs ~20 ms a mode. No scipy fallback is needed: a
# mode's field is an SX expression of the model, which the SX step always takes.
_STEPPERS = weakref.WeakKeyDictionary()


@lru_cache(maxsize=64)
def _dop853(field: str, events: str, m: int) -> Dop853:
    return Dop853(ca.Function.deserialize(field), ca.Function.deserialize(events), m)


def _casadi(f) -> ca.Function:
    return getattr(f, "casadi", f)                  # python_function keeps its CasADi function


_NATIVE = weakref.WeakKeyDictionary()


def _native(dop: Dop853, opt: SimOptions) -> NativeSteps | None:
    """The C loop of ``dop``'s quiet steps if ``opt.native`` asks for functions and it
    builds (else None: the Python loop, warned once with the reason)."""
    if opt.native is None or not opt.native.functions:
        return None
    built = _NATIVE.setdefault(dop, {})
    if opt.native not in built:
        try:
            built[opt.native] = NativeSteps(dop, opt.native)
        except BuildError as exc:
            warn_fallback(f"compiled steps {dop.step_fn.name()}", str(exc))
            built[opt.native] = None
    return built[opt.native]


def _stepper(num, mode: str, m: int) -> Dop853:
    cache = _STEPPERS.setdefault(num, {})
    if (mode, m) not in cache:
        fn = _casadi(num.rhs[mode])
        z, p = ca.SX.sym("z", num.n + num.nq), ca.SX.sym("p", fn.numel_in(1))
        y = z[: num.n]
        field = ca.Function(f"field_{mode}", [z, p], [fn(y, p)])
        # each exit's val = direction * g (< 0 inside), as the watches take it
        g = [tr.direction * _casadi(num.event[tr.event])(y, p) for tr in num.exits(mode)]
        events = ca.Function(f"exits_{mode}", [z, p], [ca.vertcat(ca.SX(0, 1), *g)])
        cache[(mode, m)] = _dop853(field.serialize(), events.serialize(), m)
    return cache[(mode, m)]


def _on_step(probe, i: int, j: int, c: float, d, before):
    """f(t) for the root finders: entry j of the probe's output i (0: the exit events,
    1: the state) at t, minus c, for t in the step d (its start included: there the
    probe gives z_old itself); ``before(t)`` at earlier times (a bracket's left end)."""
    x, out, t_old, h, evaluate = probe.ins[2], probe.outs[i], d.t_old, d.h, probe.evaluate

    def f(t):
        if t < t_old:
            return before(t)
        x[0] = (t - t_old) / h                      # the fraction as Dense takes it
        evaluate()
        return float(out[j]) - c
    return f


def _brent(f, a: float, b: float, fa: float, fb: float, xtol: float = 1e-15,
           rtol: float = 4 * EPS, maxiter: int = 200) -> float:
    """The root of f in [a, b] by Brent's method (Brent 1973, zeroin), given fa and
    fb of opposite signs; to |bracket| < xtol + rtol |x| (scipy's brentq test). Here
    and not scipy's brentq: that one evaluates both ends again and wraps f in a NaN
    check, ~40 % of a root's cost when f is one buffered call."""
    c, fc, d, e = a, fa, b - a, b - a
    for _ in range(maxiter):
        if (fb > 0) == (fc > 0):              # keep the root between b and c
            c, fc, d, e = a, fa, b - a, b - a
        if abs(fc) < abs(fb):                 # b the best estimate
            a, b, c, fa, fb, fc = b, c, b, fb, fc, fb
        tol, half = 0.5 * (xtol + rtol * abs(b)), 0.5 * (c - b)
        if fb == 0 or abs(half) < tol:
            return b
        if abs(e) < tol or abs(fa) <= abs(fb):
            d = e = half                      # bisection
        else:
            s = fb / fa
            if a == c:                        # secant
                p, q = 2 * half * s, 1 - s
            else:                             # inverse quadratic interpolation
                q, r = fa / fc, fb / fc
                p = s * (2 * half * q * (q - r) - (b - a) * (r - 1))
                q = (q - 1) * (r - 1) * (s - 1)
            p, q = (p, -q) if p > 0 else (-p, q)
            if 2 * p < min(3 * half * q - abs(tol * q), abs(e * q)):
                e, d = d, p / q               # the interpolation step is accepted
            else:
                d = e = half
        a, fa = b, fb
        b += d if abs(d) > tol else (tol if half > 0 else -tol)
        fb = f(b)
        if fb != fb:                          # NaN: no sign to bracket with
            raise SimulationError(f"an event's value is NaN at t = {b:.15g} while locating it")
    raise SimulationError(f"locating an event in [{a:.15g}, {b:.15g}]: Brent's method did "
                          f"not converge in {maxiter} iterations")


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
        # bisect on the list: np.searchsorted would copy it into an array per call
        j = min(max(bisect_left(self.breaks, t) - 1, 0), len(self.interps) - 1)
        return self.interps[j](t).ravel()


ARMED, WAITING, DISARMED = "armed", "waiting", "disarmed"


class _Watch:
    """One exit event of a mode run: may it fire yet, and where does it first fire.

    ``val = direction * g`` is < 0 inside the mode. An armed event fires where
    val reaches 0 or touches it from below; a waiting one (started on the
    surface, derivatives undecided) fires once val is clearly outside; a
    disarmed one cannot fire until val is clearly inside.
    """

    def __init__(self, tr, fn, k: int, m: int, tol: float):
        """``fn(z)``: the event at a state; ``k``: its place among the step's events,
        m samples each."""
        self.tr, self.fn, self.k, self.d, self.tol = tr, fn, k, tr.direction, tol
        self.lo, self.hi = k * m, (k + 1) * m
        self.state, self.on_surface, self.t0 = ARMED, False, None
        self.hist = []                       # the last two (t, val) samples

    def val(self, z) -> float:
        return self.d * float(self.fn(z)[0])

    def feed(self, d, g: list, calm: list, piece):
        """Bracket (a, b) of the first firing among the samples of the step ``d``, or
        None; ``g``: the step's vals, event by event, ``calm``: its flags (rk.py)."""
        vals = g[self.lo:self.hi]
        if self.state == ARMED and calm[self.k] and not self._edge_peak(vals):
            # the common step: armed, inside, no maximum to test for a touch; the loop
            # in _feed would only move the history on, to the step's last two samples
            # (at the times Dense.times gives)
            m = len(vals)
            last = [(d.t_old + (m - 1) * (d.h / m), vals[-2])] if m > 1 else self.hist[-1:]
            self.hist = last + [(d.t, vals[-1])]
            return None
        return self._feed(d.times(len(vals)), vals, piece)

    def _edge_peak(self, vals) -> bool:
        """A sample at least both its neighbours (``_feed`` would test a touch) that the
        step's calm flag does not see: the history's last, or the step's first."""
        hist, a = self.hist, self.hist[-1][1]
        if len(hist) == 2 and a >= hist[0][1] and a >= vals[0]:
            return True
        return len(vals) > 1 and vals[0] >= a and vals[0] >= vals[1]

    def _feed(self, ts, vals, piece):
        for t, v in zip(ts, vals):
            if self.state != ARMED:
                if v < -self.tol:
                    self.state, self.hist = ARMED, [(t, v)]
                elif v > self.tol and self.state == WAITING:
                    a, va = self.hist[-1]            # left the surface between a and t
                    return (a, t) if va < 0 else (a, a)
                elif v > np.sqrt(self.tol) and self.state == DISARMED:
                    raise _Degenerate(self.tr.event, t, v)
                else:
                    self.hist = [(t, v)]
                continue
            if v >= 0:
                return self._after_start(self.hist[-1][0], t, piece)
            if len(self.hist) == 2 and self.hist[1][1] >= self.hist[0][1] and self.hist[1][1] >= v:
                touch = self._touch(piece, self.hist[0][0], t)   # a maximum towards the surface
                if touch is not None:
                    return self.hist[0][0], touch
            self.hist = [self.hist[-1], (t, v)]
        return None

    def _touch(self, piece, a: float, b: float):
        r = minimize_scalar(lambda t: -self.val(piece(t)), bounds=(a, b), method="bounded",
                            options={"xatol": 1e-13})
        return float(r.x) if -r.fun >= 0 else None

    def _after_start(self, a: float, b: float, piece):
        """An event armed on its surface at the mode start a: its firing comes after
        the excursion inside, or at a itself if that excursion is below resolution."""
        if not (self.on_surface and a == self.t0):
            return a, b
        r = minimize_scalar(lambda t: self.val(piece(t)), bounds=(a, b), method="bounded",
                            options={"xatol": 1e-13})
        return (float(r.x), b) if r.fun < 0 else (a, a)


class _Degenerate(Exception):
    """A disarmed event left its mode: the zero-length excursion was real."""

    def __init__(self, event, t, v):
        super().__init__(event, t, v)
        self.event, self.t, self.v = event, t, v


class Simulator:
    """Event-driven simulator of a :class:`HybridSystem` at fixed parameters."""

    def __init__(self, system: HybridSystem, params: dict, options: SimOptions = SimOptions()):
        self.system, self.options = system, options
        self.p = system.parameter_vector(params)        # periodic parameters wrapped
        self.params = dict(zip(system.parameter_names, (float(x) for x in self.p)))
        self.num = system.numeric()
        self.k_phase = system.phase_index            # None: autonomous (see poincare.py)
        self.period = system.period(self.p)          # per parameter point (2*pi/omega, say)
        self.n = self.num.n
        self.maps = 0            # period maps run so far (bounded by max_period_maps)

    def _where(self) -> str:
        return ", ".join(f"{k} = {v!r}" for k, v in self.params.items())

    # ---- one mode until an exit event or the next section
    def _watches(self, mode: str, t0: float, z0: np.ndarray, disarm: tuple):
        """Watches of the mode's exits; (watches, exit) where exit is a transition
        that ends the mode at t0 itself, or None."""
        num, p, tol = self.num, self.p, self.options.event_tol
        watches = []
        v0s, d1s, d2s = (v.tolist() for v in _start_function(num, mode)(z0, p))
        for k, tr in enumerate(num.exits(mode)):
            fn = num.event[tr.event]
            w = _Watch(tr, lambda z, fn=fn: fn(z[: self.n], p), k, self.options.substeps, tol)
            v0 = v0s[k]
            w.hist, w.t0 = [(t0, v0)], t0
            if v0 < -tol:
                pass
            elif tr.event in disarm:
                w.state = DISARMED
            elif v0 > tol:
                return watches, tr                      # entered outside: leaves at once
            else:
                d1, d2 = d1s[k], d2s[k]
                out = d1 if abs(d1) > tol else d2 if abs(d2) > tol else 0.0
                if out > 0:
                    return watches, tr                  # on the surface, moving out
                w.state, w.on_surface = (ARMED, True) if out < 0 else (WAITING, False)
            watches.append(w)
        return watches, None

    def run_mode(self, mode: str, t0: float, z0: np.ndarray, t_section: float,
                 disarm: tuple = (), piece: _Piece | None = None):
        """Integrate ``mode`` from (t0, z0) to its first exit or the section.

        Returns (t_hit, z_hit, transition or None for the section, piece);
        ``piece`` (the dense output) is extended if given.
        """
        num, p, opt = self.num, self.p, self.options
        piece = piece or _Piece(z0, t0)
        method = _stepper(num, mode, opt.substeps)
        watches, at_once = self._watches(mode, t0, z0, disarm)
        if at_once is not None:
            return t0, np.array(z0), at_once, piece
        run, native = method.start(t0, z0, p, opt.rtol, opt.atol, opt.max_step), \
            _native(method, opt)
        taken = 0
        while taken < opt.max_steps_per_mode:
            n, t_old = self._advance(run, native, watches, piece, t_section,
                                     opt.max_steps_per_mode - taken, mode)
            taken += n
            if t_old is None:
                continue                         # only quiet steps this time
            interp = run.dense()
            piece.add(run.t, interp)
            hits = self._hits(method, run, watches, piece, t_old, t_section, mode, t0)
            if hits:
                t_hit, tr = min(hits, key=lambda h: h[0])
                piece.breaks[-1] = t_hit
                return t_hit, self._state_at(method.probe(interp, p), interp, t_hit, piece), \
                    tr, piece
        raise SimulationError(f"mode {mode!r} from t = {t0:.15g} took more than "
                              f"{opt.max_steps_per_mode} steps at {self._where()}; "
                              "try a larger SimOptions.max_step or looser rtol")

    def _advance(self, run, native, watches, piece, t_section: float, budget: int, mode: str):
        """Up to the next step to look at: with ``native`` (and every watch armed) the
        quiet steps before it in C, added to ``piece``. Returns (steps taken, the time
        the step to look at starts), that time None if there is none yet."""
        t_old, taken = run.t, 0
        if native is not None and all(w.state == ARMED for w in watches):
            quiet, code = native.advance(run, [(w.k, w.hist) for w in watches], self.k_phase,
                                         t_section, budget)
            for d in quiet:
                piece.add(d.t, d)
            taken = len(quiet)
            if code == rk_native.QUIET:
                return taken, None
            msg = TOO_SMALL if code == rk_native.TOO_SMALL else None
            t_old = run.t if msg else run.t_old
        else:
            msg = run.step()
        if msg is not None:
            raise SimulationError(f"integration failed in mode {mode!r} at t = {t_old:.15g} "
                                  f"({msg}) at {self._where()}; try looser SimOptions.rtol")
        return taken + 1, t_old

    def _hits(self, method, run, watches, piece, t_old: float, t_section: float, mode, t0):
        """The exits (time, transition) and the section (time, None) within the step
        ``run`` just took (from t_old), from its events' signs on a sub-grid: a short
        excursion out of the mode (a brief stick exit, say) can start and end within
        one step."""
        p, k, interp = self.p, self.k_phase, piece.interps[-1]
        hits = []
        for w in watches:
            try:
                br = w.feed(interp, run.g, run.calm, piece)
            except _Degenerate as exc:
                raise SimulationError(
                    f"degenerate point: mode {mode!r} resumed after a zero-length excursion "
                    f"at t = {t0:.15g}, but event {exc.event} left it at t = {exc.t:.15g} "
                    f"(value {exc.v:.3g}) at {self._where()}; perturb the parameters by ~1e-9")
            if br is not None:
                f = _on_step(method.probe(interp, p), 0, w.k, 0.0, interp,
                             lambda t, w=w: w.val(piece(t)))
                hits.append((self._root(f, *br), w.tr))
        if k is None and interp.t >= t_section:
            hits.append((self._root(lambda t: t - t_section, t_old, interp.t), None))
        elif k is not None and interp.z[k] >= t_section:
            f = _on_step(method.probe(interp, p), 1, k, t_section, interp,
                         lambda t: piece(t)[k] - t_section)
            hits.append((self._root(f, t_old, interp.t), None))
        return hits

    @staticmethod
    def _state_at(probe, d, t: float, piece) -> np.ndarray:
        """The state at t, through the probe if t is in the step d (one buffered call
        instead of the interpolant in numpy)."""
        if t < d.t_old:
            return piece(t)
        probe.ins[2][0] = (t - d.t_old) / d.h
        return probe.evaluate()[1].copy()

    @staticmethod
    def _root(f, a: float, b: float) -> float:
        if a == b:
            return a
        fa, fb = f(a), f(b)
        if fa == 0:
            return a
        if fb == 0 or fa * fb > 0:   # exact zero at the end, or touched within rounding
            return b
        return _brent(f, a, b, fa, fb)

    # ---- one forcing period
    def run_period(self, y0: np.ndarray, mode: str | None = None, t0: float = 0.0,
                   join: "_Reference | None" = None):
        """Flow from phase t0 to t0 + period; returns (segments, y_end, mode_end).

        ``join``: a run of this simulator over the same period; where this run enters
        a mode at the time and state at which that run is in the mode, it has the
        same future (a stick or a sliding motion forgets where it came from), so the
        rest is taken from that run instead of integrated again."""
        if self.k_phase is None:
            raise ModelError(f"{self.system.name} is autonomous: it has no forcing period; use "
                             "vdbvp.core.poincare for its section map")
        self._count_map()
        sysm, num, opt = self.system, self.num, self.options
        z = np.concatenate([np.asarray(y0, float), np.zeros(num.nq)])
        z[self.k_phase] = t0
        mode = mode or num.choose(sysm.initial_rules, z[: self.n], self.p)
        if mode is None:
            raise ModelError(f"{sysm.name}: no initial rule selects a mode at y={y0}")
        t, t_sec = t0, t0 + self.period
        segs, resumed, disarm = [], None, ()
        for _ in range(opt.max_events_per_period):
            start, piece = (resumed.t_start, resumed.dense) if resumed else (t, None)
            t_hit, z_hit, tr, piece = self.run_mode(mode, t, z, t_sec, disarm, piece)
            if tr is None:                       # the section: cut, same mode continues
                ev, rs = sysm.wrap or ("section", "section")
                segs.append(self._segment(mode, start, t_hit, ev, rs, piece))
                return segs, z_hit[: self.n], mode
            y_new = np.asarray(num.reset[tr.reset](z_hit[: self.n], self.p)).ravel()
            nxt = num.choose(tr.rules, y_new, self.p)
            if nxt is None:
                raise SimulationError(f"no rule selects a mode after {tr.event} in {mode!r} "
                                      f"at t = {t_hit:.15g} at {self._where()}; check the "
                                      "model's transition rules")
            resumed, disarm = None, ()
            if t_hit - start > opt.time_tol:
                segs.append(self._segment(mode, start, t_hit, tr.event, tr.reset, piece))
            elif segs and segs[-1].mode == nxt:
                # out and straight back: an excursion below resolution; the mode it
                # left goes on, its exit event ignored until clearly inside again
                resumed = segs.pop()
                disarm = (resumed.event,)
            # else: a zero-length segment (the orbit on a boundary) is dropped
            z = np.concatenate([y_new, z_hit[self.n:]])
            mode, t = nxt, t_hit
            rest = join.rest(mode, t, z, self.n, opt.time_tol) if join and not resumed else None
            if rest is not None:
                return segs + rest, join.y_end.copy(), join.mode_end
        raise SimulationError(f"more than {opt.max_events_per_period} events in one period "
                              f"(chattering?) at {self._where()}; check the model's events "
                              "and guards")

    def _count_map(self) -> None:
        self.maps += 1
        if self.maps > self.options.max_period_maps:
            raise SimulationError(f"no period-one orbit found at {self._where()}: gave up after "
                                  f"{self.options.max_period_maps} period maps; try another "
                                  "starting state or nearby parameters")

    def _segment(self, mode, t0, t1, event, reset, piece) -> Segment:
        trip = self.system.triplet_for(mode, event, reset)
        return Segment(mode, t0, t1, event, reset, piece, trip.name if trip else None)

    # ---- periodic orbit
    def periodic_orbit(self, y0=None) -> Orbit:
        """Period-one orbit reached from ``y0`` (default: at rest at phase 0)."""
        opt = self.options
        y = np.zeros(self.n) if y0 is None else np.array(y0, float)
        y[self.k_phase] = 0.0
        mode, known, steps, prev = None, None, [], None
        for _ in range(opt.transient_periods):
            segs, y_end, end = self.run_period(y, mode, join=prev)
            prev = _Reference(segs, y_end.copy(), end)
            y_end[self.k_phase] = 0.0
            steps.append(y_end - y)
            if np.max(np.abs(steps[-1])) <= opt.newton_tol:   # a stick phase forgets the past
                return self._orbit(segs, "simulation", newton_iterations=0)
            # Newton's first map, if it started in the mode Newton's maps start in
            newton_like = mode is None or mode == self.num.choose(self.system.initial_rules,
                                                                  y, self.p)
            known = (y, y_end, segs) if newton_like else None
            y, mode = y_end, end
        y, its, segs, info = self._newton(*(known or (y, None, None)),
                                          B=self._contraction(steps) if known else None)
        return self._orbit(segs, "simulation+newton", newton_iterations=its, **info)

    def _contraction(self, steps: list):
        """A first secant model of dG/dx = dP/dx - I from the transient's last two
        steps: (c - 1) I with c their ratio (exact for one free state); None if
        there are not two."""
        if len(steps) < 2:
            return None
        free = [i for i in range(self.n) if i != self.k_phase]
        a, b = steps[-2][free], steps[-1][free]
        c = float(np.dot(a, b) / np.dot(a, a))
        return (c - 1.0) * np.eye(len(free)) if np.isfinite(c) else None

    def _newton(self, y: np.ndarray, Py: np.ndarray | None = None, segs=None, B=None):
        """Fixed point of the period map near y: Newton on G(x) = P(x) - x, the
        Jacobian by central differences, then by Broyden's secant updates while
        they reduce |G| as ``_newton_step`` asks (a map a step instead of 2n + 1).
        ``Py``, ``segs``: P(y) and its segments, if known; ``B``: a first secant
        model of dG/dx, if any.

        Accepted once |G| is at most newton_tol (or fixed_point_tol / |(J - I)^-1|
        where the contraction is weak, so that x itself is that accurate), or, when
        Newton stops making progress near the fixed point, at most 4x the period
        map's own error (estimated then): a residual the integrator cannot reduce
        is no reason to fail, a larger one is.
        Returns (y, iterations, the orbit's segments, info).
        """
        opt = self.options
        free = [i for i in range(self.n) if i != self.k_phase]
        last = {}                   # the segments of the last map of this simulator

        def P(x, sim=self):
            yy = y.copy()
            yy[free] = x
            segs, y_end, _ = sim.run_period(yy)
            if sim is self:
                last["x"], last["segs"] = x, segs
            return y_end[free]

        x = y[free]
        if Py is None:
            Px = P(x)
        else:
            Px, last["x"], last["segs"] = Py[free], x, segs
        noise, gain = None, 1.0                  # gain: |(J - I)^-1|, the error of x per |G|
        for it in range(opt.newton_maxiter + 1):
            r = float(np.max(np.abs(Px - x)))
            if r <= max(min(opt.newton_tol, opt.fixed_point_tol / gain), 4 * (noise or 0.0)):
                break
            if it == opt.newton_maxiter:
                self._no_orbit(f"Newton on the period map did not converge in {it} iterations "
                               f"(|P(x)-x| = {r:.3g})")
            # near the fixed point Newton converges fast: a step that does not halve
            # |G| means the integrator's accuracy is reached (or there is no orbit)
            near = r <= 1e-7
            factor = 0.5 if near else 1.0
            step = self._newton_step(P, x, Px, factor, 0, B) if B is not None else (None,)
            if step[0] is None:                  # no secant model, or it failed: a fresh one
                step = self._newton_step(P, x, Px, factor, 2 if near else opt.max_backtracks)
            x_new, Px_new, gain, B = step
            if x_new is None:
                if near and noise is None:
                    noise = self._map_noise(P, x, Px)
                    if r <= 4 * noise:
                        break
                self._no_orbit(f"Newton on the period map stalled at |P(x)-x| = {r:.3g}"
                               + (f", above 4x the period map's error {noise:.2g}"
                                  if noise is not None else ""))
            dx = x_new - x
            B = B + np.outer((Px_new - x_new) - (Px - x) - B @ dx, dx) / np.dot(dx, dx)
            x, Px = x_new, Px_new
        y = y.copy()
        y[free] = x
        # the orbit is the last map if it started at x (it did unless a noise check ran)
        segs = last["segs"] if last["x"] is x else self.run_period(y)[0]
        return y, it, segs, {"residual": r, "map_error": noise, "fixed_point_error": r * gain}

    def _newton_step(self, P, x, Px, factor: float, backtracks: int, B=None):
        """A Newton step on G = P(x) - x with ``B`` for dG/dx (None: from central
        differences), halved until |G| drops below ``factor`` times its value:
        (x, P(x), gain, B), x None if it never does (or a given B is singular)."""
        if B is None:
            B = self._difference_model(P, x, Px)
        try:
            inv = np.linalg.inv(B)
            gain = float(np.max(np.sum(np.abs(inv), axis=1)))
        except np.linalg.LinAlgError:
            gain = math.inf
        if not np.isfinite(gain):            # a secant model only: differences were checked
            return None, None, 1.0, B
        G = Px - x
        dx, r = inv @ G, np.max(np.abs(G))
        # backtrack: P is only piecewise smooth, a full step can leave the
        # branch of mode sequences the fixed point lies on
        for _ in range(backtracks + 1):
            xt = x - dx
            Pn = P(xt)
            if np.max(np.abs(Pn - xt)) < factor * r:
                return xt, Pn, gain, B
            dx = 0.5 * dx
        return None, None, gain, B

    def _difference_model(self, P, x, Px) -> np.ndarray:
        """dG/dx = dP/dx - I by central differences; no orbit if it is not finite or
        singular within the differences' rounding (eps |P| / h per entry)."""
        m = len(x)
        J = np.empty((m, m))
        for j in range(m):
            h = 1e-7 * max(1.0, abs(x[j]))
            e = np.zeros(m)
            e[j] = h
            J[:, j] = (P(x + e) - P(x - e)) / (2 * h)
        B = J - np.eye(m)
        if not np.all(np.isfinite(B)):
            self._no_orbit("the period map's Jacobian is not finite")
        if np.linalg.svd(B, compute_uv=False).min() <= 100 * EPS * max(
                1.0, np.max(np.abs(Px))) / (1e-7 * max(1.0, np.min(np.abs(x)))):
            self._no_orbit("the period map's Jacobian has an eigenvalue 1 (no contraction)")
        return B

    def _map_noise(self, P, x, Px) -> float:
        """Error of the period map at x: the difference from a finer integration."""
        opt = self.options
        fine = SimOptions(**{**opt.__dict__, "rtol": max(opt.rtol / 4, 2.5e-14),
                             "atol": opt.atol / 4, "max_step": opt.max_step / 2})
        self._count_map()
        return float(np.max(np.abs(P(x, Simulator(self.system, self.params, fine)) - Px)))

    def _no_orbit(self, why: str):
        raise SimulationError(f"no period-one orbit found at {self._where()}: {why}; try nearby "
                              "parameters or another starting state")

    def _orbit(self, segs, method, **info) -> Orbit:
        t0 = segs[0].t_start
        for s in segs:          # anchor the period at t = 0
            s.dense = _shifted(s.dense, t0)
            s.t_start, s.t_end = s.t_start - t0, s.t_end - t0
        segs[-1].t_end = self.period
        return Orbit(self.system, self.params, segs, self.period, method, info)


JOIN_TOL = 1e-13          # states this close (relative) at one time are one trajectory


@dataclass
class _Reference:
    """A run over one period that others may join (``Simulator.run_period``)."""

    segments: list
    y_end: np.ndarray
    mode_end: str

    def rest(self, mode: str, t: float, z: np.ndarray, n: int, time_tol: float):
        """The segments from (t, z) on if this run is in ``mode`` at t with the same
        states, its quadratures moved to continue z's; else None."""
        for k, s in enumerate(self.segments):
            if s.mode == mode and s.t_start - time_tol <= t < s.t_end:
                zr = np.asarray(s.dense(t), float)
                # ndarray.max, not np.max: the wrapper costs more than the 2-state max
                if np.abs(zr[:n] - z[:n]).max() > JOIN_TOL * max(1.0, np.abs(z[:n]).max()):
                    return None
                off = np.concatenate([np.zeros(n), z[n:] - zr[n:]])
                first = replace(s, t_start=t, dense=_Offset(s.dense, off))
                return [first] + [replace(r, dense=_Offset(r.dense, off))
                                  for r in self.segments[k + 1:]]
        return None


class _Offset:
    """A dense output with its quadratures moved by a constant."""

    def __init__(self, dense, off):
        self.dense, self.off = dense, off

    def __call__(self, t):
        z = self.dense(t)
        return z + (self.off if np.ndim(z) == 1 else self.off[:, None])


def _shifted(fn, t0):
    return lambda t: fn(t + t0)


def periodic_orbit(system: HybridSystem, params: dict, options: SimOptions = SimOptions(), *,
                   allow_family: bool = False) -> Orbit:
    """Periodic orbit of ``system`` at ``params`` by exact simulation.

    Where it is one of a family of period-one orbits (rest states of a stick,
    an undamped slip whose free period divides the forcing period) it raises
    :class:`~vdbvp.core.orbit.NotIsolatedError`; with ``allow_family`` it returns
    the member the motion from rest reached, with ``info["isolated"] = False``."""
    if system.phase_index is None:                   # autonomous: the Poincaré map
        from .poincare import periodic_orbit as autonomous_orbit
        return autonomous_orbit(system, params, options=options, allow_family=allow_family)
    sim = Simulator(system, params, options)
    orbit = sim.periodic_orbit()
    orbit.info["isolation"] = isolation(sim, orbit)
    orbit.info["isolated"] = orbit.info["isolation"] >= ISOLATION_TOL
    if not (orbit.info["isolated"] or allow_family):
        raise not_isolated(f"{system.name} at {sim.params}", orbit.info["isolation"])
    return orbit


def isolation(sim: Simulator, orbit: Orbit, h: float = 1e-6) -> float:
    """How far the orbit is from being one of a family of fixed points of the period
    map P (~0 for a family), from P at y0 +- h e_j in the non-phase states:

    * the smallest singular value of dP/dy - I (central differences);
    * the smallest |G(y0 +- h e_j)| / h, G = P(y) - y: a neighbour that is a fixed
      point too. Where the orbit bounds a family (it touches a switching surface
      that the family members inside do not reach), P is not differentiable
      there, but the neighbours on the family's side are fixed points exactly.

    Newton alone cannot tell: on a family every point is a fixed point, and an
    orbit reached by simulation never formed the Jacobian at all."""
    y0 = np.array(orbit.segments[0].states(0.0)[: sim.n], float)
    y0[sim.k_phase] = 0.0
    free = [i for i in range(sim.n) if i != sim.k_phase]
    J = np.empty((len(free), len(free)))
    sides = []
    last = orbit.segments[-1]
    ref = _Reference(orbit.segments, np.asarray(last.states(last.t_end))[: sim.n], last.mode)
    for c, j in enumerate(free):
        e = np.zeros(sim.n)
        e[j] = h * max(1.0, abs(y0[j]))
        G = [sim.run_period(y0 + s * e, join=ref)[1][free] - (y0 + s * e)[free]
             for s in (1, -1)]
        J[:, c] = (G[0] - G[1]) / (2 * e[j])
        sides += [np.max(np.abs(g)) / e[j] for g in G]
    return float(min(np.linalg.svd(J, compute_uv=False).min(), min(sides)))
