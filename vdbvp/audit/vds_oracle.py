"""Independent closed-form reference ("oracle") for the Li & Jiang (2018)
vibration-driven system with dry friction.

    stick    : v = 0            while |sin t| <= eps*f_n(t)
    forward  : dv/dt = sin t - eps*f_n(t)   (v > 0)
    backward : dv/dt = sin t + eps*f_n(t)   (v < 0)
    f_n(t) = 1 + alpha*sin(t + phi)

Every phase has a closed-form solution, so all event times are roots of
closed-form expressions; they are bracketed on a grid and polished with
brentq.  Pure numpy/scipy; deliberately shares nothing with ``vdbvp``.
"""
import numpy as np
from scipy.optimize import brentq, minimize_scalar

TWO_PI = 2.0 * np.pi
DT = 0.01                 # maximal grid spacing used to bracket roots
DELTA = 1e-5              # a slip leaving v = 0 is searched from t0 + DELTA
XTOL, RTOL = 1e-15, 4.0 * np.finfo(float).eps
CHUNK = 1024              # grid points evaluated at a time
REPEAT_TOL = 1e-13        # stick exits mod 2*pi considered equal
MAX_PERIODS = 100         # periods followed from rest before giving up on a stick orbit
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
# root finding
# --------------------------------------------------------------------------
def _first_zero(g, lo, hi):
    """First zero of g in (lo, hi], given g(lo) > 0; None if g stays > 0.

    Sign changes are bracketed on a grid of spacing <= DT.  |g''| <= 2 for
    every function used here, so between grid points g can dip below its
    sampled values by at most ~h^2/4; grid-local minima lower than that are
    refined by a bounded minimisation, so a pair of close roots (touching
    zero between two samples) is not missed.
    """
    n = max(int(np.ceil((hi - lo) / DT)), 2)
    h = (hi - lo) / n
    dip = 0.5 * h * h
    for k0 in range(0, n, CHUNK):
        idx = np.arange(max(k0 - 2, 0), min(k0 + CHUNK, n) + 1)  # 2-point overlap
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


def _phase_end(mode, v0, t0, p):
    """(end time, next mode) of the phase (mode, v0, t0); (inf, None) if it never ends."""
    eps, alpha, phi = p
    if mode == "stick":
        # first up-crossing of h_f or down-crossing of h_b; both are 2*pi periodic
        hi = t0 + TWO_PI + 0.1
        tf = _first_zero(lambda t: -h_f(t, *p), t0, hi)
        tb = _first_zero(lambda t: h_b(t, *p), t0, hi)
        if tf is None and tb is None:
            return np.inf, None
        if tb is None or (tf is not None and tf <= tb):
            return tf, "forward"
        return tb, "backward"
    s = _V_SIGN[mode]
    # |cos t0 - cos t| <= 2 and the friction drifts v back to 0 at rate >= eps on average
    hi = t0 + (abs(v0) + 2.0 + 2.0 * eps * alpha) / eps + 1.0
    # leaving v = 0 (stick exit or direct crossing) the start itself is a zero: skip it
    lo = t0 + DELTA if v0 == 0.0 else t0
    t1 = _first_zero(lambda t: s * velocity(mode, v0, t0, t, *p), lo, hi)
    if t1 is None:
        raise RuntimeError("slip does not end within its a-priori bound")
    if h_f(t1, *p) > 0:
        return t1, "forward"
    if h_b(t1, *p) < 0:
        return t1, "backward"
    return t1, "stick"


def _trajectory(mode, v0, t0, t_end, p):
    """Phases (mode, v_start, t_start, t_stop) from (mode, v0, t0) up to t_end.

    An event within 1e-12 of t_end is taken to be t_end itself (needed when
    t_end is a stick exit of a periodic orbit, computed once more).
    """
    segs = []
    while True:
        t1, nxt = _phase_end(mode, v0, t0, p)
        if t1 >= t_end - 1e-12:
            segs.append((mode, v0, t0, t_end))
            return segs, t1
        segs.append((mode, v0, t0, t1))
        mode, v0, t0 = nxt, 0.0, t1


def _start_mode(v0):
    # v0 = 0 at t = 0 is stick since sin 0 = 0 <= eps*f_n(0)
    return "forward" if v0 > 0 else "backward" if v0 < 0 else "stick"


def _periodic_stick_exit(p):
    """Follow the dynamics from rest at t = 0 until a stick exit repeats mod 2*pi.

    Returns (tau, mode) of the exit in [0, 2*pi), "rest" if the system never
    leaves stick, or None if no exit repeats within MAX_PERIODS periods.
    Times are kept reduced mod 2*pi (the forcing is 2*pi periodic) so that
    they stay accurate; `k` counts the periods.
    """
    mode, t, k = "stick", 0.0, 0
    exits = []                                    # (k, tau, mode after exit)
    while k < MAX_PERIODS:
        t1, nxt = _phase_end(mode, 0.0, t, p)
        if nxt is None:
            return "rest"
        j = np.floor(t1 / TWO_PI)
        k, t1 = k + int(j), t1 - j * TWO_PI
        if mode == "stick":
            for k_old, tau_old, m_old in exits:
                d = t1 - tau_old
                if m_old == nxt and abs(np.remainder(d + np.pi, TWO_PI) - np.pi) < REPEAT_TOL:
                    periods = round(((k - k_old) * TWO_PI + d) / TWO_PI)
                    if periods != 1:
                        raise NotImplementedError(f"periodic orbit of period {periods}*2pi")
                    return tau_old, m_old
            exits.append((k, t1, nxt))
        mode, t = nxt, t1
    return None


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


def periodic_orbit(eps, alpha, phi):
    """The 2*pi periodic orbit, read off on [0, 2*pi] (see module docstring)."""
    p = (float(eps), float(alpha), float(phi))
    found = _periodic_stick_exit(p)
    if found == "rest":
        return dict(segments=[("stick", 0.0, TWO_PI)], switch_times=[], mean_velocity=0.0,
                    cyclic_modes=("stick",), orbit_type="other:stick", v0=0.0)
    if found is not None:
        # one period from the stick exit tau; it ends at the next exit tau + 2*pi
        tau, mode = found
        window, t_last = _trajectory(mode, 0.0, tau, tau + TWO_PI, p)
        if window[-1][0] != "stick" or abs(t_last - (tau + TWO_PI)) > 1e-12:
            raise RuntimeError("stick orbit does not close after one period")
    else:
        # stick-free orbit: P(v0) - v0 is -2*pi*eps (> 0: +2*pi*eps) for v0 >= V (<= -V)
        def gap(v0):
            segs, _ = _trajectory(_start_mode(v0), v0, 0.0, TWO_PI, p)
            m, v, a, _ = segs[-1]
            return float(velocity(m, v, a, TWO_PI, *p)) - v0
        big = 3.0 + p[0] * (TWO_PI + 2.0)
        v_star = brentq(gap, -big, big, xtol=XTOL, rtol=RTOL)
        window, _ = _trajectory(_start_mode(v_star), v_star, 0.0, TWO_PI, p)
        if any(m == "stick" for m, *_ in window):
            raise RuntimeError("fixed point of the period map has a stick phase")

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
