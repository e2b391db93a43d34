"""Independent closed-form reference ("oracle") for the forced oscillator on a
moving belt with Coulomb friction (Kowalczyk & Piiroinen 2008, Physica D 237;
Guardia, Hogan & Seara 2010, SIAM J. Appl. Dyn. Syst. 9):

    x'' + x = cos(omega t) - F sgn(x' - V)

    slip_pos (v > V):  x'' + x = cos(omega t) - F
    slip_neg (v < V):  x'' + x = cos(omega t) + F
    stick    (v = V):  x = x0 + V (t - t0)   while |cos(omega t) - x| <= F

Every phase is explicit: a slip is x = -s F + K cos(omega t) + C1 cos(t - t0)
+ C2 sin(t - t0) with K = 1/(1 - omega^2), a stick is a straight line. Event
times are roots of these closed forms, bracketed on a grid and polished with
brentq. Pure numpy/scipy; deliberately shares nothing with ``vdbvp``.

Period-one orbits (period T = 2 pi / omega):

* pure slip: the particular solution x = F + K cos(omega t) of slip_neg, an
  orbit where K omega < V. The period map of a slip is a rotation by T, so it
  is neutrally stable, and at omega = 1/n (T a multiple of 2 pi) every
  x + a cos t + b sin t is periodic too: not isolated (:class:`NotIsolated`).
* with stick phases: a stick exit state is fixed by its time alone (x =
  cos(omega tau) -+ F, v = V), so an orbit with k stick phases per period is a
  root of g(tau) = tau_k(tau) - tau - T, with tau_k the k-th stick exit after
  tau. Roots are bracketed on a grid of tau in [0, T) and polished; the stick
  does NOT forget the state (the exit time depends on where the stick began),
  so such an orbit has a multiplier d tau_k / d tau, which may exceed 1.
* what a trajectory from rest settles on: :func:`attractor`.
"""
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq, minimize_scalar

DT = 0.01                 # maximal grid spacing used to bracket roots
DELTA = 1e-5              # a slip leaving v = V is searched from t0 + DELTA
XTOL, RTOL = 1e-15, 4.0 * np.finfo(float).eps
CHUNK = 2048              # grid points evaluated at a time
MAX_PHASES = 2000         # phases followed in one call before giving up (chattering)
ISOLATION_TOL = 1e-6      # |sin(pi / omega)| below this: the pure slip is not isolated
MODES = ("stick", "slip_pos", "slip_neg")
_S = {"slip_pos": 1.0, "slip_neg": -1.0}     # friction is -s F in x''


class NotIsolated(ValueError):
    """The period-one orbit is one of a continuous family (omega = 1/n)."""


class Chattering(RuntimeError):
    """More than MAX_PHASES phases in one call."""


@dataclass(frozen=True)
class Params:
    omega: float
    F: float
    V: float

    @property
    def T(self):
        return 2 * np.pi / self.omega

    @property
    def K(self):
        return 1.0 / (1.0 - self.omega ** 2)


# --------------------------------------------------------------------------
# closed forms of one phase
# --------------------------------------------------------------------------
def state(mode, x0, v0, t0, t, p):
    """(x, v) at times t of the phase ``mode`` started at (x0, v0, t0); vectorised."""
    t = np.asarray(t, float)
    if mode == "stick":
        return x0 + p.V * (t - t0), p.V + 0 * t
    s, K, w = _S[mode], p.K, p.omega
    C1 = x0 - (-s * p.F + K * np.cos(w * t0))
    C2 = v0 + K * w * np.sin(w * t0)
    d = t - t0
    x = -s * p.F + K * np.cos(w * t) + C1 * np.cos(d) + C2 * np.sin(d)
    v = -K * w * np.sin(w * t) - C1 * np.sin(d) + C2 * np.cos(d)
    return x, v


def force(t, x, p):
    """Applied force other than friction, cos(omega t) - x."""
    return np.cos(p.omega * np.asarray(t, float)) - x


def _curvature(mode, x0, v0, t0, p):
    """A bound on |d^2/dt^2| of the phase's event function."""
    if mode == "stick":
        return p.omega ** 2
    s, K, w = _S[mode], p.K, p.omega
    R = np.hypot(x0 - (-s * p.F + K * np.cos(w * t0)), v0 + K * w * np.sin(w * t0))
    return abs(K) * w ** 3 + R


# --------------------------------------------------------------------------
# root finding
# --------------------------------------------------------------------------
def _first_zero(g, lo, hi, curv):
    """First zero of g in (lo, hi], given g(lo) > 0; None if g stays > 0.

    Sign changes are bracketed on a grid of spacing <= DT. With |g''| <= curv
    the function dips below the chord between samples by at most curv h^2 / 8;
    grid-local minima lower than twice that are refined by a bounded
    minimisation, so a pair of close roots (a touch between samples) is seen.
    """
    if not hi > lo:
        return None
    n = max(int(np.ceil((hi - lo) / DT)), 2)
    h = (hi - lo) / n
    dip = 0.25 * curv * h * h
    for k0 in range(0, n, CHUNK):
        idx = np.arange(max(k0 - 2, 0), min(k0 + CHUNK, n) + 1)
        ts = lo + h * idx
        gs = g(ts)
        if k0 == 0 and not gs[0] > 0:
            raise RuntimeError(f"search start has wrong sign: g({lo!r}) = {gs[0]!r}")
        neg = np.flatnonzero(gs <= 0)
        stop = neg[0] if neg.size else len(ts)
        for j in range(1, min(stop, len(ts) - 1)):
            if gs[j] < dip and gs[j] <= gs[j - 1] and gs[j] <= gs[j + 1]:
                res = minimize_scalar(g, bounds=(ts[j - 1], ts[j + 1]), method="bounded",
                                      options={"xatol": 1e-14})
                if res.fun <= 0:
                    return float(res.x if res.fun == 0 else
                                 brentq(g, ts[j - 1], res.x, xtol=XTOL, rtol=RTOL))
        if neg.size:
            i = neg[0]
            return float(ts[i] if gs[i] == 0 else brentq(g, ts[i - 1], ts[i], xtol=XTOL, rtol=RTOL))
    return None


# --------------------------------------------------------------------------
# phases and trajectories
# --------------------------------------------------------------------------
def start_mode(x, v, t, p):
    """The mode at an arbitrary state (v = V: stick unless the force beats friction)."""
    if v > p.V:
        return "slip_pos"
    if v < p.V:
        return "slip_neg"
    A = force(t, x, p)
    return "slip_pos" if A > p.F else "slip_neg" if A < -p.F else "stick"


def _stick_end(x0, t0, t_end, p):
    hi = min(t_end, t0 + (2.0 + 2.0 * p.F) / p.V + 1.0)   # A + F <= 2 + 2F - V (t - t0)
    curv = p.omega ** 2

    def A(t):
        return force(t, x0 + p.V * (t - t0), p)
    cands = []
    for mode, g in (("slip_neg", lambda t: A(t) + p.F), ("slip_pos", lambda t: p.F - A(t))):
        lo = t0 if g(np.array([t0]))[0] > 0 else t0 + DELTA
        t1 = _first_zero(g, lo, hi, curv)
        if t1 is not None:
            cands.append((t1, mode))
    return min(cands) if cands else (np.inf, None)


def _slip_end(mode, x0, v0, t0, t_end, p):
    s = _S[mode]

    def g(t):
        return s * (state(mode, x0, v0, t0, t, p)[1] - p.V)
    lo = t0 + DELTA if v0 == p.V else t0
    t1 = _first_zero(g, lo, t_end, _curvature(mode, x0, v0, t0, p))
    if t1 is None:
        return np.inf, None
    A = force(t1, state(mode, x0, v0, t0, t1, p)[0], p)
    # past v = V: the other slip if the force beats friction there, else a stick;
    # a touch (v' = 0 found by the minimisation) with the force pulling back is a graze
    if mode == "slip_pos":
        return t1, ("slip_neg" if A + p.F < 0 else "slip_pos" if A - p.F > 0 else "stick")
    return t1, ("slip_pos" if A - p.F > 0 else "slip_neg" if A + p.F < 0 else "stick")


def phase_end(mode, x0, v0, t0, t_end, p):
    """(end time, next mode) of a phase; (inf, None) if it does not end before t_end."""
    if mode == "stick":
        return _stick_end(x0, t0, t_end, p)
    return _slip_end(mode, x0, v0, t0, t_end, p)


def trajectory(mode, x0, v0, t0, t_end, p):
    """Phases [(mode, x0, v0, t0, t1)] from (mode, x0, v0, t0) up to t_end."""
    phases = []
    for _ in range(MAX_PHASES):
        t1, nxt = phase_end(mode, x0, v0, t0, t_end, p)
        if t1 >= t_end:
            phases.append((mode, x0, v0, t0, t_end))
            return phases
        phases.append((mode, x0, v0, t0, t1))
        x0 = float(state(mode, x0, v0, t0, t1, p)[0])
        mode, v0, t0 = nxt, p.V, t1
    raise Chattering(f"more than {MAX_PHASES} phases between t = {t0:g} and {t_end:g}")


def end_state(phases, p):
    """(mode, x, v) at the end of the last phase."""
    mode, x0, v0, t0, t1 = phases[-1]
    x, v = state(mode, x0, v0, t0, t1, p)
    return mode, float(x), float(v)


# --------------------------------------------------------------------------
# period-one orbits
# --------------------------------------------------------------------------
@dataclass
class BeltOrbit:
    """A period-one orbit on [0, T]: phases (mode, x0, v0, t0, t1) in time order."""

    p: Params
    phases: list
    kind: str                       # "pure_slip" or "stick"
    multiplier: float = np.nan      # d tau_k / d tau of a stick orbit (nan: pure slip)
    info: dict = field(default_factory=dict)

    @property
    def modes(self):
        return [ph[0] for ph in self.phases]

    @property
    def cyclic_modes(self):
        return cyclic_modes(self.modes)

    @property
    def switch_times(self):
        return [ph[3] for ph in self.phases[1:]]

    @property
    def y0(self):
        return self.phases[0][1], self.phases[0][2]

    def at(self, t):
        """(x, v) at times t in [0, T]."""
        t = np.atleast_1d(np.asarray(t, float))
        out = np.empty((2, t.size))
        for i, ti in enumerate(t):
            ph = next((q for q in self.phases if ti <= q[4]), self.phases[-1])
            out[:, i] = state(ph[0], ph[1], ph[2], ph[3], ti, self.p)
        return out


def cyclic_modes(modes):
    """Modes with equal neighbours merged (also across the period), starting at a stick."""
    seq = [m for i, m in enumerate(modes) if i == 0 or m != modes[i - 1]]
    if len(seq) > 1 and seq[0] == seq[-1]:
        seq.pop()
    rots = [tuple(seq[i:] + seq[:i]) for i in range(len(seq))]
    starts = [r for r in rots if r[0] == "stick"] or rots
    return min(starts)


def pure_slip_orbit(p):
    """The isolated pure-slip orbit x = F + K cos(omega t), or None where it is not an
    orbit (K omega >= V: it reaches the belt speed). Raises NotIsolated at omega = 1/n."""
    amp = abs(p.K) * p.omega                       # max of v = -K omega sin(omega t)
    if not amp < p.V:
        return None
    if abs(np.sin(np.pi / p.omega)) < ISOLATION_TOL:
        raise NotIsolated(f"omega = {p.omega!r} is 1/n: x = F + K cos(omega t) + a cos t + "
                          "b sin t is periodic for every small (a, b)")
    return BeltOrbit(p, [("slip_neg", p.F + p.K, 0.0, 0.0, p.T)], "pure_slip")


def _exit_state(tau, kind, p):
    """x at a stick exit into ``kind`` at time tau: the force is -F (slip_neg) or +F."""
    A = -p.F if kind == "slip_neg" else p.F
    return float(np.cos(p.omega * tau) - A)


def stick_exits(tau, kind, horizon, p):
    """Phases from the stick exit (tau, kind) over ``horizon``, and the later exits
    [(time, kind, index of the phase it starts)]."""
    phases = trajectory(kind, _exit_state(tau, kind, p), p.V, tau, tau + horizon, p)
    exits = [(ph[3], ph[0], i) for i, ph in enumerate(phases)
             if i and phases[i - 1][0] == "stick"]
    return phases, exits


def exit_rate(tau, kind, p):
    """d/dt of the force at a stick exit: < 0 is needed into slip_neg, > 0 into slip_pos."""
    return -p.omega * np.sin(p.omega * tau) - p.V


def _return_gaps(tau, kind, k_max, p):
    """For k = 1..k_max: (tau_k - tau - T, mode sequence up to that exit), or (None, None)."""
    out = [(None, None)] * k_max
    if exit_rate(tau, kind, p) * _S[kind] <= 0:          # no stick ends this way at tau
        return out
    phases, exits = stick_exits(tau, kind, 1.5 * p.T, p)
    for k, (t_k, m, i) in enumerate(exits[:k_max]):
        if m == kind:
            out[k] = (t_k - tau - p.T, tuple(ph[0] for ph in phases[:i]))
    return out


def _return_gap(tau, kind, k, p):
    return _return_gaps(tau, kind, k, p)[k - 1]


def stick_orbits(p, n_grid=240, k_max=3):
    """Every period-one orbit with stick phases found by the grid of exit times."""
    taus = np.linspace(0.0, p.T, n_grid, endpoint=False)
    edges = list(taus) + [p.T]
    found = []
    for kind in ("slip_neg", "slip_pos"):
        table = [_return_gaps(t, kind, k_max, p) for t in taus]
        table.append(table[0])                          # tau = T is tau = 0
        for k in range(1, k_max + 1):
            for j in range(n_grid):
                (g0, s0), (g1, s1) = table[j][k - 1], table[j + 1][k - 1]
                if g0 is None or g1 is None or s0 != s1 or g0 * g1 > 0:
                    continue
                orb = _polish(kind, k, edges[j], edges[j + 1], s0, p)
                if orb is not None and not any(_same(orb, o) for o in found):
                    found.append(orb)
    return found


def _polish(kind, k, a, b, seq, p):
    def g(t):
        gap, s = _return_gap(t, kind, k, p)
        if s != seq:
            raise _SequenceChanged
        return gap
    try:
        tau = brentq(g, a, b, xtol=XTOL, rtol=RTOL) if g(a) * g(b) < 0 else (a if g(a) == 0 else b)
        h = 1e-6
        mult = 1.0 + (g(tau + h) - g(tau - h)) / (2 * h)
    except _SequenceChanged:
        return None
    if abs(g(tau)) > 1e-10:
        return None
    return _anchored(kind, tau % p.T, p, mult)


class _SequenceChanged(Exception):
    pass


def _anchored(kind, tau, p, mult):
    """The orbit through the stick exit (tau, kind), cut at t = 0 and T."""
    phases = trajectory(kind, _exit_state(tau, kind, p), p.V, tau, tau + p.T, p)
    pieces = []
    for m, x0, v0, a, b in phases:
        if b <= p.T:
            pieces.append((m, x0, v0, a, b))
        elif a >= p.T:
            pieces.append((m, x0, v0, a - p.T, b - p.T))
        else:
            pieces.append((m, x0, v0, a, p.T))
            x, v = state(m, x0, v0, a, p.T, p)
            pieces.append((m, float(x), float(v), 0.0, b - p.T))
    pieces.sort(key=lambda q: q[3])
    # merge the seam at tau: the last phase ended at tau + T = the first one's start
    return BeltOrbit(p, [q for q in pieces if q[4] > q[3]], "stick", mult,
                     {"exit": (tau, kind)})


def _same(a, b, tol=1e-8):
    if a.cyclic_modes != b.cyclic_modes or len(a.switch_times) != len(b.switch_times):
        return False
    return np.allclose(a.switch_times, b.switch_times, rtol=0, atol=tol)


def period_map(y, p):
    """(x, v) at t = T from (x, v) = y at t = 0, and the phases on the way."""
    x, v = float(y[0]), float(y[1])
    phases = trajectory(start_mode(x, v, 0.0, p), x, v, 0.0, p.T, p)
    return np.array(end_state(phases, p)[1:]), phases


def slip_orbit_from(y, p, tol=1e-12, maxiter=30):
    """A stick-free period-one orbit by Newton on P(y) - y (central differences) from y,
    or None. P is affine for a fixed sequence of crossings, so Newton ends in a few steps."""
    y = np.array(y, float)
    for _ in range(maxiter):
        Py, phases = period_map(y, p)
        G = Py - y
        if np.max(np.abs(G)) <= tol:
            if any(ph[0] == "stick" for ph in phases):
                return None
            J = np.column_stack([(period_map(y + e, p)[0] - period_map(y - e, p)[0]) / 2e-7
                                 for e in 1e-7 * np.eye(2)])
            mult = np.linalg.eigvals(J)
            return BeltOrbit(p, [ph for ph in phases if ph[4] > ph[3]],
                             "pure_slip" if len(phases) == 1 else "crossing",
                             float(np.max(np.abs(mult))), {"multipliers": mult})
        J = np.column_stack([(period_map(y + e, p)[0] - period_map(y - e, p)[0]) / 2e-7
                             for e in 1e-7 * np.eye(2)])
        try:
            y = y - np.linalg.solve(J - np.eye(2), G)
        except np.linalg.LinAlgError:
            return None
        if not np.all(np.isfinite(y)) or np.max(np.abs(y)) > 1e3:
            return None
    return None


@dataclass
class Found:
    """The isolated period-one orbits found, and ``family``: why there is a family of
    non-isolated period-one orbits as well (None if there is none)."""

    orbits: list
    family: str | None = None


def periodic_orbits(omega, F, V, n_grid=240, seeds=()):
    """All period-one orbits found: the pure slip (closed form, if it is an orbit), the
    stick orbits (grid of exit times) and crossing orbits (Newton from the pure slip's
    state, from the state the motion from rest reaches and from ``seeds``).

    At omega = 1/n the pure slips form a family (``Found.family``); orbits with
    a multiplier 1 (a stick orbit touching that family) are left out with it."""
    p = Params(float(omega), float(F), float(V))
    out, family = [], None
    try:
        slip = pure_slip_orbit(p)
        if slip is not None:
            out.append(slip)
    except NotIsolated as exc:
        family = str(exc)
    for orb in stick_orbits(p, n_grid):
        if abs(orb.multiplier - 1) < ISOLATION_TOL:
            family = family or f"a stick orbit with multiplier {orb.multiplier!r}"
        else:
            out.append(orb)
    rest = attractor(omega, F, V, periods=60).states[-1][1:]
    for y in [(p.F + p.K, 0.0), rest, *seeds]:
        orb = slip_orbit_from(y, p)
        # the pure slip has its closed form above (where it is a family, Newton lands on
        # some member of it)
        if orb is not None and orb.kind == "crossing" and not any(_same(orb, o) for o in out):
            out.append(orb)
    return Found(out, family)


# --------------------------------------------------------------------------
# what a trajectory settles on
# --------------------------------------------------------------------------
@dataclass
class Attractor:
    """Where the motion from rest goes: ``period`` (in forcing periods) of the cycle
    its stroboscopic states settle on within ``tol``, or None; ``sticks``: whether the
    last periods had stick phases; ``states``: (mode, x, v) at t = jT."""

    period: int | None
    sticks: bool
    states: list
    modes: tuple = ()               # cyclic modes of the last cycle (all of them if none)


def attractor(omega, F, V, periods=300, max_period=8, tol=1e-9):
    p = Params(float(omega), float(F), float(V))
    mode, x, v = start_mode(0.0, 0.0, 0.0, p), 0.0, 0.0
    states, sticks, modes = [], [], []
    for j in range(periods):
        phases = trajectory(mode, x, v, 0.0, p.T, p)
        mode, x, v = end_state(phases, p)
        states.append((mode, x, v))
        sticks.append(any(ph[0] == "stick" for ph in phases))
        modes.append([ph[0] for ph in phases])
        m = _cycle(states, max_period, tol)
        if m is not None:
            return Attractor(m, any(sticks[-m:]), states, cyclic_modes(sum(modes[-m:], [])))
    return Attractor(None, any(sticks[-20:]), states, tuple(sorted(set(sum(modes[-20:], [])))))


def _cycle(states, max_period, tol):
    for m in range(1, max_period + 1):
        if len(states) < 3 * m + 1:
            return None
        last = states[-(2 * m + 1):]
        if all(a[0] == b[0] and abs(a[1] - b[1]) <= tol and abs(a[2] - b[2]) <= tol
               for a, b in zip(last, last[m:])):
            return m
    return None
