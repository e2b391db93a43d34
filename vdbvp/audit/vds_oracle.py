"""Independent closed-form reference ("oracle") for the Li & Jiang (2018)
vibration-driven system with dry friction.

    stick    : v = 0            while |sin t| <= eps*f_n(t)
    forward  : dv/dt = sin t - eps*f_n(t)   (v > 0)
    backward : dv/dt = sin t + eps*f_n(t)   (v < 0)
    f_n(t) = 1 + alpha*sin(t + phi)

Every phase has a closed-form solution, so all event times are roots of
closed-form expressions; they are bracketed on a grid and polished with
brentq.  Events exactly on a bifurcation curve (|h| at rounding level, tangent
exits, phases of zero length) are decided by the slope of h, see _mode_at_rest.
``triplets`` writes an orbit in the paper's notation (eq. 18) and ``margins``
gives the quantities whose zeros are the sliding bifurcations.
Pure numpy/scipy; deliberately shares nothing with ``vdbvp``.
"""
import math
from functools import lru_cache
from typing import NamedTuple

import numpy as np
from scipy.optimize import brentq, minimize_scalar

TWO_PI = 2.0 * np.pi
DT = 0.01                 # maximal grid spacing used to bracket roots
DELTA = 1e-5              # a slip leaving v = 0 is searched from t0 + DELTA
XTOL, RTOL = 1e-15, 4.0 * np.finfo(float).eps
REPEAT_TOL = 1e-13        # stick exits mod 2*pi considered equal
ZERO_TOL = 1e-13          # |h| at an event below which the slope of h decides the mode
SEAM_TOL = 1e-12          # an event this close to the end of a window ends the window
MAX_PERIODS = 100         # periods followed from rest before giving up on a stick orbit
QUICK_PERIODS = 8         # periods from rest tried before looking for a stick-free orbit
MODES = ("stick", "forward", "backward")
_FRICTION_SIGN = {"forward": -1.0, "backward": 1.0}   # sign of eps*f_n in dv/dt
_V_SIGN = {"forward": 1.0, "backward": -1.0}          # sign of v during the slip
ORBIT_TYPES = {
    ("stick", "forward"): "E1",
    ("stick", "backward"): "E2",
    ("stick", "forward", "stick", "backward"): "E3",
    ("stick", "forward", "backward"): "E4",
    ("stick", "backward", "forward"): "E5",
    ("forward", "backward"): "E6",
}


# --------------------------------------------------------------------------
# closed forms
# --------------------------------------------------------------------------
def f_n(t, alpha, phi):
    return 1.0 + alpha * np.sin(np.asarray(t, float) + phi)


def h_f(t, eps, alpha, phi):
    """Forward switching function: stick -> forward slip where it reaches 0."""
    t = np.asarray(t, float)
    return np.sin(t) - eps * f_n(t, alpha, phi)


def h_b(t, eps, alpha, phi):
    """Backward switching function: stick -> backward slip where it reaches 0."""
    t = np.asarray(t, float)
    return np.sin(t) + eps * f_n(t, alpha, phi)


def _check_mode(mode):
    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}")


def velocity(mode, v0, t0, t, eps, alpha, phi):
    """v(t) of the phase `mode` started at (v0, t0); vectorised over t."""
    _check_mode(mode)
    t = np.asarray(t, float)
    if mode == "stick":
        return np.zeros_like(t)
    int_fn = (t - t0) - alpha * (np.cos(t + phi) - np.cos(t0 + phi))  # int_{t0}^t f_n
    return v0 + np.cos(t0) - np.cos(t) + _FRICTION_SIGN[mode] * eps * int_fn


def displacement(mode, v0, t0, t, eps, alpha, phi):
    """int_{t0}^t v ds of the phase `mode` started at (v0, t0); vectorised over t."""
    _check_mode(mode)
    t = np.asarray(t, float)
    if mode == "stick":
        return np.zeros_like(t)
    d = t - t0
    # int_{t0}^t int_{t0}^s f_n(u) du ds
    int2_fn = 0.5 * d * d - alpha * (np.sin(t + phi) - np.sin(t0 + phi) - d * np.cos(t0 + phi))
    return (v0 + np.cos(t0)) * d - (np.sin(t) - np.sin(t0)) + _FRICTION_SIGN[mode] * eps * int2_fn


# --------------------------------------------------------------------------
# scalar forms for root finding
# --------------------------------------------------------------------------
# Root finding evaluates the closed forms at one t at a time, ~10^5 times per grid;
# math on floats is ~20x cheaper there than numpy on 0-d arrays. The values g below
# repeat the numpy forms above operation for operation (and np.sin/np.cos round as
# math.sin/math.cos), so they are the same floats. The slopes dg only bound g.
class _Model:
    """h_f, h_b, their slopes, and the searches that end a stick, at one (eps, alpha, phi)."""

    def __init__(self, p):
        eps, alpha, phi = p
        sin, cos = math.sin, math.cos
        self.hf = lambda t: sin(t) - eps * (1.0 + alpha * sin(t + phi))
        self.hb = lambda t: sin(t) + eps * (1.0 + alpha * sin(t + phi))
        self.dhf = lambda t: cos(t) + -1.0 * eps * alpha * cos(t + phi)   # as in _dh
        self.dhb = lambda t: cos(t) + 1.0 * eps * alpha * cos(t + phi)
        # |g''| of h_f, h_b and of a slip's velocity
        self.curv = 1.0 + eps * abs(alpha)
        # (g, dg, next mode): a stick ends where g = -h_f (forward) or g = h_b reaches 0
        self.stick_searches = ((lambda t: -self.hf(t), lambda t: -self.dhf(t), "forward"),
                               (self.hb, self.dhb, "backward"))


@lru_cache(maxsize=16)
def _model(p):
    return _Model(p)


def _slip_search(mode, v0, t0, p):
    """(g, dg) of the slip (mode, v0, t0): g = s*v, s the sign of v in the slip."""
    eps, alpha, phi = p
    s, fe = _V_SIGN[mode], _FRICTION_SIGN[mode] * eps
    c, k0 = v0 + math.cos(t0), math.cos(t0 + phi)          # as in velocity()
    sin, cos = math.sin, math.cos

    def g(t):
        return s * ((c - cos(t)) + fe * ((t - t0) - alpha * (cos(t + phi) - k0)))

    def dg(t):
        return s * (sin(t) + fe * (1.0 + alpha * sin(t + phi)))
    return g, dg


# --------------------------------------------------------------------------
# root finding
# --------------------------------------------------------------------------
SAFE = 1e-9    # grid points are skipped only where g stays this far above dip


def _skip(gj, dgj, thr, curv, h):
    """How many grid points after t_j cannot have g <= thr, by
    g(t_j + s) >= gj + dgj*s - curv*s^2/2 (curv >= |g''|)."""
    d = gj - thr
    if d <= 0.0:
        return 0
    r = math.sqrt(dgj * dgj + 2.0 * curv * d)
    # the positive root of d + dgj*s - curv*s^2/2, in the form without cancellation
    s = (dgj + r) / curv if dgj > 0.0 else 2.0 * d / (r - dgj)
    return int(s / h)


def _dip_zero(g, a, b):
    """First zero of g in a grid-local dip [a, b] deeper than ZERO_TOL, else None."""
    res = minimize_scalar(g, bounds=(a, b), method="bounded", options={"xatol": 1e-14})
    if res.fun < -ZERO_TOL:                      # a touch within rounding is no zero
        return float(brentq(g, a, res.x, xtol=XTOL, rtol=RTOL))
    return None


def _first_zero(g, dg, curv, lo, hi, cap=math.inf):
    """First zero of g in (lo, hi], given g(lo) > 0; None if g stays > 0.

    Sign changes are bracketed on a grid of spacing h <= DT. Between grid points g
    can dip below its sampled values by at most curv*h^2/8 (curv >= |g''|, <= 2
    here); grid-local minima below dip = h^2/2 are refined by a bounded
    minimisation, so a pair of close roots (touching zero between two samples) is
    not missed; a touch no deeper than ZERO_TOL (a tangency on a bifurcation curve,
    decided by rounding) is not a zero.

    The grid is walked from lo, skipping the points where the bound of _skip
    (dg = g') keeps g above dip + SAFE: those can be neither a zero nor a dip, so
    the result is that of the full grid. With `cap`, the walk stops two points
    past cap: a zero found is the same, and None also means no zero up to cap.
    """
    n = max(int(math.ceil((hi - lo) / DT)), 2)
    h = (hi - lo) / n
    dip = 0.5 * h * h
    last = n if cap >= hi else min(n, max(int(math.ceil((cap - lo) / h)), 0) + 2)
    j, gj, g_left = 0, g(lo + h * 0), math.inf   # g_left = inf: g(t_{j-1}) > dip
    if not gj > 0:
        raise RuntimeError(f"search start has wrong sign: g({lo!r}) = {gj!r}")
    while j < last:
        k = _skip(gj, dg(lo + h * j), dip + SAFE, curv, h)
        if k > 0:
            if j + k >= last:
                return None
            j, g_left = j + k + 1, math.inf
            gj = g(lo + h * j)
        else:
            gn = g(lo + h * (j + 1))
            if j >= 1 and gj < dip and gj <= g_left and gj <= gn:
                t1 = _dip_zero(g, lo + h * (j - 1), lo + h * (j + 1))
                if t1 is not None:
                    return t1
            j, g_left, gj = j + 1, gj, gn
        if gj <= 0:
            t = lo + h * j
            return t if gj == 0 else float(brentq(g, lo + h * (j - 1), t, xtol=XTOL, rtol=RTOL))
    return None


def _mode_at_rest(t, p):
    """The mode that follows v = 0 at time t (eq. 12): forward slip if h_f > 0,
    backward if h_b < 0, else stick. Where |h| <= ZERO_TOL (an event on a
    bifurcation curve, where rounding decides the sign), its slope decides."""
    m = _model(p)
    hf, hb = m.hf(t), m.hb(t)
    if hf > ZERO_TOL or (hf >= -ZERO_TOL and m.dhf(t) > 0):
        return "forward"
    if hb < -ZERO_TOL or (hb <= ZERO_TOL and m.dhb(t) < 0):
        return "backward"
    return "stick"


def _stick_end(t0, p, cap=math.inf):
    """(end time, next mode) of a stick that starts at t0; (inf, None) if it never
    ends (or, with cap, not up to cap)."""
    hi = t0 + TWO_PI + 0.1          # h_f and h_b are 2*pi periodic
    end = (math.inf, None)
    m = _model(p)
    for g, dg, nxt in m.stick_searches:
        # a stick that starts on h = 0 (moving away from it, see _mode_at_rest) is
        # searched from t0 + DELTA, so that rounding at t0 cannot end it at once
        lo = t0 if g(t0) > ZERO_TOL else t0 + DELTA
        # the second search matters only up to the first one's end
        t1 = _first_zero(g, dg, m.curv, lo, hi, min(cap, end[0]))
        if t1 is not None:
            end = min(end, (t1, nxt))
    return end


def _short_slip_end(mode, g, t0, t1, p):
    """End of a slip from rest at t0 that is over before t1 = t0 + DELTA (near a
    tangential stick exit, or a reversal on a switching-sliding curve).

    Where the slip rises above rounding, its end is bracketed after its peak. A slip
    too shallow for that (|v| < 1e-16: its start acceleration a = s*dv/dt is ~1e-8)
    ends at the zero of its Taylor model a*tau + a'*tau^2/2. A slip with a <= 0 has
    zero length and goes back to stick.
    """
    res = minimize_scalar(lambda t: -g(t), bounds=(t0, t1), method="bounded",
                          options={"xatol": 1e-14})
    if -res.fun > 0:
        t_end = float(brentq(g, res.x, t1, xtol=XTOL, rtol=RTOL))
        return t_end, _mode_at_rest(t_end, p)
    m, s = _model(p), _V_SIGN[mode]
    a, da = (s * m.hf(t0), s * m.dhf(t0)) if mode == "forward" else (s * m.hb(t0), s * m.dhb(t0))
    if a > 0 and da < 0:
        t_end = t0 - 2.0 * a / da
        return t_end, _mode_at_rest(t_end, p)
    return t0, "stick"


def _phase_end(mode, v0, t0, p, cap=math.inf):
    """(end time, next mode) of the phase (mode, v0, t0); (inf, None) if it never
    ends (or, with cap, not up to cap)."""
    eps, alpha, phi = p
    if mode == "stick":
        return _stick_end(t0, p, cap)
    g, dg = _slip_search(mode, v0, t0, p)
    # |cos t0 - cos t| <= 2 and the friction drifts v back to 0 at rate >= eps on average
    hi = t0 + (abs(v0) + 2.0 + 2.0 * eps * alpha) / eps + 1.0
    # leaving v = 0 (stick exit or direct crossing) the start itself is a zero: skip it
    lo = t0 + DELTA if v0 == 0.0 else t0
    if v0 == 0.0 and not g(lo) > 0:
        return _short_slip_end(mode, g, t0, lo, p)
    t1 = _first_zero(g, dg, _model(p).curv, lo, hi, cap)
    if t1 is None:
        if cap < hi:
            return math.inf, None
        raise RuntimeError("slip does not end within its a-priori bound")
    return t1, _mode_at_rest(t1, p)


def _trajectory(mode, v0, t0, t_end, p):
    """Phases (mode, v_start, t_start, t_stop) from (mode, v0, t0) up to t_end, and
    the end of the last phase (inf if it does not end by t_end; it is not looked for
    further).

    An event within SEAM_TOL of t_end is taken to be t_end itself (needed when
    t_end is a stick exit of a periodic orbit, computed once more).
    """
    segs = []
    while True:
        t1, nxt = _phase_end(mode, v0, t0, p, cap=t_end)
        if t1 >= t_end - SEAM_TOL:
            segs.append((mode, v0, t0, t_end))
            return segs, t1
        segs.append((mode, v0, t0, t1))
        mode, v0, t0 = nxt, 0.0, t1


def _start_mode(v0):
    # v0 = 0 at t = 0 is stick since sin 0 = 0 <= eps*f_n(0)
    return "forward" if v0 > 0 else "backward" if v0 < 0 else "stick"


class _FromRest:
    """The dynamics from rest at t = 0, followed until a stick exit repeats mod 2*pi;
    `run` can be called again with more periods and continues where it stopped.

    Times are kept reduced mod 2*pi (the forcing is 2*pi periodic) so that they
    stay accurate; `k` counts the periods.
    """

    def __init__(self, p):
        self.p, self.mode, self.t, self.k = p, "stick", 0.0, 0
        self.exits = []                           # (k, tau, mode after exit)

    def run(self, max_periods):
        """(tau, mode) of the repeating exit, tau in [0, 2*pi); "rest" if the system
        never leaves stick; None if no exit repeats within max_periods periods."""
        while self.k < max_periods:
            t1, nxt = _phase_end(self.mode, 0.0, self.t, self.p)
            if nxt is None:
                return "rest"
            j = math.floor(t1 / TWO_PI)
            self.k, t1 = self.k + j, t1 - j * TWO_PI
            if self.mode == "stick":
                found = self._repeat(t1, nxt)
                if found is not None:
                    return found
                self.exits.append((self.k, t1, nxt))
            self.mode, self.t = nxt, t1
        return None

    def _repeat(self, t1, nxt):
        """The earlier exit that the exit (t1, nxt) repeats, or None."""
        for k_old, tau_old, m_old in self.exits:
            d = t1 - tau_old
            if m_old == nxt and abs(np.remainder(d + np.pi, TWO_PI) - np.pi) < REPEAT_TOL:
                periods = round(((self.k - k_old) * TWO_PI + d) / TWO_PI)
                if periods != 1:
                    raise NotImplementedError(f"periodic orbit of period {periods}*2pi")
                return tau_old, m_old
        return None


def _periodic_stick_exit(p, max_periods):
    """Follow the dynamics from rest at t = 0 until a stick exit repeats mod 2*pi.

    Returns (tau, mode) of the exit in [0, 2*pi), "rest" if the system never
    leaves stick, or None if no exit repeats within ``max_periods`` periods.
    """
    return _FromRest(p).run(max_periods)


# --------------------------------------------------------------------------
# periodic orbit
# --------------------------------------------------------------------------
def _cyclic_modes(modes):
    merged = [m for i, m in enumerate(modes) if i == 0 or m != modes[i - 1]]
    if len(merged) > 1 and merged[0] == merged[-1]:
        merged.pop()
    first = "stick" if "stick" in merged else "forward"
    order = {m: i for i, m in enumerate(MODES)}
    rots = [tuple(merged[i:] + merged[:i]) for i in range(len(merged)) if merged[i] == first]
    return min(rots, key=lambda r: [order[m] for m in r])   # e.g. E3 -> S,F,S,B not S,B,S,F


def _stick_free_window(p):
    """One period [0, 2*pi] of the stick-free periodic orbit; None if there is none.

    The fixed point v* of the period map P(v0) = v(2*pi) is bracketed:
    P(v0) - v0 is -2*pi*eps (> 0: +2*pi*eps) for v0 >= V (<= -V).
    """
    def gap(v0):
        segs, _ = _trajectory(_start_mode(v0), v0, 0.0, TWO_PI, p)
        m, v, a, _ = segs[-1]
        return float(velocity(m, v, a, TWO_PI, *p)) - v0
    big = 3.0 + p[0] * (TWO_PI + 2.0)
    v_star = brentq(gap, -big, big, xtol=XTOL, rtol=RTOL)
    window, _ = _trajectory(_start_mode(v_star), v_star, 0.0, TWO_PI, p)
    return None if any(m == "stick" for m, *_ in window) else window


def _window(p):
    """One period of the periodic orbit as phases (mode, v_start, t_start, t_stop).

    The periodic orbit is unique: P(v0) - v0 is continuous and non-increasing, and
    strictly decreasing wherever it vanishes (a stick phase gives P' = 0, each
    reversal through v = 0 multiplies P' by a ratio of accelerations in (0, 1), and
    without any v = 0 event P(v0) - v0 = -+2*pi*eps). So a stick-free orbit, once
    found, is the orbit that the dynamics from rest would reach; trying it after a
    few periods saves following a slowly contracting slip for MAX_PERIODS periods.
    Returns "rest" if the system never leaves stick.
    """
    rest = _FromRest(p)
    found = rest.run(QUICK_PERIODS)
    if found is None:
        window = _stick_free_window(p)
        if window is not None:
            return window
        found = rest.run(MAX_PERIODS)
        if found is None:
            raise RuntimeError(f"no periodic orbit found at {p} within {MAX_PERIODS} periods")
    if found == "rest":
        return "rest"
    # one period from the stick exit tau; it ends at the next exit tau + 2*pi
    tau, mode = found
    window, t_last = _trajectory(mode, 0.0, tau, tau + TWO_PI, p)
    # the next exit is at tau + 2*pi; a slip that ends there (on a crossing-sliding
    # curve) closes the orbit with a stick of zero length, or one of up to SEAM_TOL
    # that _trajectory absorbed
    if abs(t_last - (tau + TWO_PI)) > 2 * SEAM_TOL:
        raise RuntimeError("stick orbit does not close after one period")
    return window


def periodic_orbit(eps, alpha, phi):
    """The 2*pi periodic orbit, read off on [0, 2*pi] (see module docstring)."""
    p = (float(eps), float(alpha), float(phi))
    window = _window(p)
    if window == "rest":
        return dict(segments=[("stick", 0.0, TWO_PI)], switch_times=[], mean_velocity=0.0,
                    cyclic_modes=("stick",), orbit_type="other:stick", v0=0.0)

    mean = sum(float(displacement(m, v, a, b, *p)) for m, v, a, b in window) / TWO_PI
    m, v, a, _ = next(s for s in window if s[2] <= TWO_PI <= s[3])
    v0 = float(velocity(m, v, a, TWO_PI, *p))

    # cut the window at 2*pi and shift the part beyond it back by one period
    pieces = []
    for m, _, a, b in window:
        if b <= TWO_PI:
            pieces.append([m, a, b])
        elif a >= TWO_PI:
            pieces.append([m, a - TWO_PI, b - TWO_PI])
        else:
            pieces += [[m, a, TWO_PI], [m, 0.0, b - TWO_PI]]
    pieces = [q for q in sorted(pieces, key=lambda q: q[1]) if q[2] > q[1] or len(pieces) == 1]
    merged = pieces[:1]                              # a zero-length phase leaves two
    for q in pieces[1:]:                             # phases of one mode side by side
        if q[0] == merged[-1][0]:
            merged[-1][2] = q[2]
        else:
            merged.append(q)
    pieces = merged
    pieces[0][1], pieces[-1][2] = 0.0, TWO_PI
    for prev, cur in zip(pieces, pieces[1:]):        # remove 1e-16 seams from the shift
        if abs(cur[1] - prev[2]) > 1e-12:
            raise RuntimeError("pieces do not tile [0, 2*pi]")
        cur[1] = prev[2]
    segments = [(m, float(a), float(b)) for m, a, b in pieces]
    cyc = _cyclic_modes([q[0] for q in segments])
    return dict(
        segments=segments,
        switch_times=[q[1] for q in segments[1:]],
        mean_velocity=mean,
        cyclic_modes=cyc,
        orbit_type=ORBIT_TYPES.get(cyc, "other:" + "-".join(cyc)),
        v0=v0,
    )


# --------------------------------------------------------------------------
# the orbit in the paper's notation (eq. 18), and the margins that decide its type
# --------------------------------------------------------------------------
_LAST_TRIPLET = {"stick": "I5", "forward": "I6", "backward": "I7"}
REST_TOL = 1e-6           # |v| below which an adding-sliding margin counts as "at rest"


def triplets(orbit):
    """The signature of `orbit` from t = 0 in the triplets I1..I7 of eq. 18.

    A stick ends on h_f (I1, towards forward slip) or h_b (I2); a slip ends at
    v = 0 (I3 forward, I4 backward); the last segment ends at t = 2*pi (I5-I7).
    """
    segs = orbit["segments"]
    out = []
    for (mode, _, _), nxt in zip(segs, segs[1:] + [None]):
        if nxt is None:
            out.append(_LAST_TRIPLET[mode])
        elif mode == "stick":
            out.append("I1" if nxt[0] == "forward" else "I2")
        else:
            out.append("I3" if mode == "forward" else "I4")
    return out


def orbit_velocity(orbit, t, eps, alpha, phi):
    """v(t) on the periodic orbit, t taken mod 2*pi."""
    t = float(np.remainder(t, TWO_PI))
    segs = orbit["segments"]
    for i, (mode, a, b) in enumerate(segs):
        if a <= t <= b:
            v_start = orbit["v0"] if i == 0 else 0.0
            return float(velocity(mode, v_start, a, t, eps, alpha, phi))
    raise ValueError(f"t = {t} outside the segments")


def switching_extremum(which, eps, alpha, phi):
    """(t in [0, 2*pi), value) of max h_f (which = "f") or min h_b ("b") over a period.

    h_f = -eps + A sin t + B cos t with A = 1 - eps*alpha*cos(phi), B = -eps*alpha*sin(phi),
    h_b = +eps + A sin t + B cos t with the signs of the alpha terms flipped, and
    A sin t + B cos t = R sin(t + theta).
    """
    s = -1.0 if which == "f" else 1.0
    a, b = 1.0 + s * eps * alpha * np.cos(phi), s * eps * alpha * np.sin(phi)
    r, theta = np.hypot(a, b), np.arctan2(b, a)
    if which == "f":
        return float(np.remainder(np.pi / 2 - theta, TWO_PI)), float(r - eps)
    return float(np.remainder(-np.pi / 2 - theta, TWO_PI)), float(eps - r)


def _dh(which, t, eps, alpha, phi):
    s = -1.0 if which == "f" else 1.0
    return float(np.cos(t) + s * eps * alpha * np.cos(t + phi))


class Margin(NamedTuple):
    """A quantity whose sign decides the orbit type, and the sliding bifurcation
    (or zero drift) at which it vanishes."""
    kind: str
    value: float
    time: float
    what: str


def margins(eps, alpha, phi, orbit=None):
    """Every margin of the periodic orbit at (eps, alpha, phi).

    - At each end of a slip at v = 0, the other switching function (h_b after a
      forward slip, h_f after a backward one) decides between stick and reversal;
      where it vanishes, the stick in between has zero length. Crossing sliding if
      that switching function is moving towards the stick exit (the stick ends at
      once), switching sliding if away from it (a zero-length slip is born).
    - max h_f and min h_b over the period (closed form), listed when the orbit is at
      rest (|v| <= REST_TOL) at that time: where one vanishes, the stick touches
      its exit tangentially: adding sliding.
    - The mean velocity: zero drift.
    """
    p = (float(eps), float(alpha), float(phi))
    orbit = orbit or periodic_orbit(*p)
    segs = orbit["segments"]
    out = []
    for (mode, _, t), _ in zip(segs, segs[1:]):
        if mode == "stick":
            continue
        which, stick_side = ("b", 1.0) if mode == "forward" else ("f", -1.0)
        h = (h_b if which == "b" else h_f)(t, *p)
        kind = ("crossing_sliding" if stick_side * _dh(which, t, *p) < 0
                else "switching_sliding")
        out.append(Margin(kind, float(h), float(t), f"h_{which} at the end of a {mode} slip"))
    for which, name in (("f", "max h_f"), ("b", "min h_b")):
        t, value = switching_extremum(which, *p)
        if abs(orbit_velocity(orbit, t, *p)) <= REST_TOL:
            out.append(Margin("adding_sliding", value, t, f"{name}, at rest"))
    out.append(Margin("zero_drift", float(orbit["mean_velocity"]), np.nan, "mean velocity"))
    return out


def e6_multiplier(eps, alpha, phi):
    """The Floquet multiplier dP/dv0 of a stick-free (E6) orbit: the velocity's
    variation is carried through each slip and scaled at every reversal v = 0 by the
    ratio of the accelerations after and before it (the saltation of v)."""
    ref = periodic_orbit(eps, alpha, phi)
    if ref["orbit_type"] != "E6":
        raise ValueError(f"({eps}, {alpha}, {phi}) is {ref['orbit_type']}, not E6")
    prod = 1.0
    for (m0, _, t), (m1, *_rest) in zip(ref["segments"], ref["segments"][1:]):
        if m0 != m1:          # slip accelerations: h_f in forward, h_b in backward slip
            acc = {"forward": float(h_f(t, eps, alpha, phi)),
                   "backward": float(h_b(t, eps, alpha, phi))}
            prod *= acc[m1] / acc[m0]
    return prod
