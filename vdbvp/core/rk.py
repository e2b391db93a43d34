"""DOP853 for small autonomous systems: one compiled CasADi call per step.

scipy's ``DOP853`` spends ~0.3 ms of Python per step around a right-hand side
of a few states (stage loop, wrappers, dense output). Here the whole step is
one SX function, evaluated on fixed buffers (:class:`FastFunction`), and only
the step-size control is Python.

Contract
--------
``Dop853(f, events=None, substeps=0)``
    ``f``: a CasADi Function ``(z, p) -> dz/dt`` callable on SX (an SX
    Function), ``z`` a dense vector of n states; the field is autonomous (a
    time that matters is one of the states). ``events``: an optional Function
    ``(z, p) -> g`` (k values), sampled at ``substeps`` (m) equal sub-steps of
    every step. Builds once ``step(z, p, h, tol) -> (z_new, err, F, G, C)``: the
    8th-order state after a step h; Hairer's error norm (the E5 estimate
    corrected by E3, as scipy's ``_estimate_error_norm``; 1 at the tolerance,
    ``tol = (rtol, atol)``); the dense-output coefficients F_0..F_6 (Hairer's,
    from the three extra stages; an n x 7 matrix, so its column-major buffer is
    F as 7 x n), with the Butcher tables of
    ``scipy.integrate._ivp.dop853_coefficients``; and g at the m sub-step
    states of the dense output, the last exactly at z_new (m x k, so its
    column-major buffer is event by event); and C, per event, 1 where its m samples
    are all < 0 with none of the inner ones (2..m-1) at least both its neighbours,
    else 0 (a step an event inside its mode can pass without a look, see
    :mod:`vdbvp.core.simulate`). One call per step: a step's Python costs
    microseconds per operation, the SX arithmetic nanoseconds.
``Dop853.probe(dense, p) -> FastFunction``
    the events and the state at a fraction x of ``dense``'s step (written to
    ``ins[2][0]``; ``evaluate()`` gives (g, z)), for root finders: one buffered
    call an evaluation. Up to the order of its sums, what ``dense(t)`` gives.
``Dop853.start(t0, z0, p, rtol, atol, max_step) -> Integration``
    forward in time, with scipy's initial step and control: Hairer's error
    norm, safety 0.9, factors in [0.2, 10], no growth right after a rejected
    step, steps at most ``max_step``, rtol at least 100 eps. It takes scipy's
    steps (with t_bound = inf): the same first step (one compiled call, apart by
    the order of its sums), and later ones apart by the rounding of the error
    estimates only.
``Integration.step() -> None | str``
    one accepted step (``t_old, z_old -> t, z``), or the reason it failed
    (the step fell below the spacing of floats near t; then nothing moved).
    ``Integration.g``: the events at the step's sub-steps (a list, event by
    event, m values each), at the times ``Dense.times(m)``; ``Integration.calm``:
    C as a list.
``Integration.dense() -> Dense``
    the interpolant of the last step: ``dense(t)`` is (n,) for a scalar t and
    (n, m) for m times (as scipy's ``DenseOutput``); ``dense.samples(m)`` is
    (times as a list, states (m, n)) at m equal sub-steps ending exactly at (t, z).

Buffers are shared by all integrations of one ``Dop853``: one thread at a time.
"""

from __future__ import annotations

import math
from functools import cache

import casadi as ca
import numpy as np
from scipy.integrate._ivp import dop853_coefficients as dc

from .compiled import FastFunction

SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 10.0
EPS = float(np.finfo(float).eps)
EXPONENT = -1.0 / 8.0                 # error estimator of order 7
TOO_SMALL = "Required step size is less than spacing between numbers."
_S = dc.N_STAGES                      # 12 stages, the 13th is f at the new state


def _combo(coeffs, K):
    """sum_j c_j K_j over the nonzero c_j (SX: no terms for the table's zeros)."""
    terms = [float(c) * k for c, k in zip(coeffs, K) if c != 0]
    return sum(terms[1:], terms[0])


def step_function(f: ca.Function, events: ca.Function | None = None,
                  m: int = 0) -> ca.Function:
    """The SX step (z, p, h, tol) -> (z_new, err, F as n x 7, G as m x k, C (k)) of ``f``."""
    n = f.numel_in(0)
    z, p, h = ca.SX.sym("z", n), ca.SX.sym("p", f.numel_in(1)), ca.SX.sym("h")
    tol = ca.SX.sym("tol", 2)

    def field(x):
        return f.call([x, p])[0]

    K = [field(z)]
    for s in range(1, _S):
        K.append(field(z + h * _combo(dc.A[s, :s], K)))
    z_new = z + h * _combo(dc.B, K)
    K.append(field(z_new))
    err5, err3 = _combo(dc.E5, K), _combo(dc.E3, K)
    for s in range(_S + 1, dc.N_STAGES_EXTENDED):
        K.append(field(z + h * _combo(dc.A[s, :s], K)))
    dz = z_new - z
    F = [dz, h * K[0] - dz, 2 * dz - h * (K[_S] + K[0])]
    F += [h * _combo(d, K) for d in dc.D]
    G, C = ca.SX(0, m), ca.SX(0, 1)
    if events is not None and m > 0:
        W = _grid(m)
        subs = [z + _combo(W[j], F) for j in range(m - 1)] + [z_new]
        G = ca.horzcat(*[events.call([x, p])[0] for x in subs]).T
        C = ca.vertcat(*[_calm([G[j, e] for j in range(m)]) for e in range(G.size2())])
    return ca.Function(f"dop853_{f.name()}", [z, p, h, tol],
                       [z_new, _error_norm(z, z_new, err5, err3, h, tol), ca.horzcat(*F), G, C])


def _calm(v: list):
    """1 if the samples v are all < 0 and none of the inner ones is at least both its
    neighbours (no maximum to test for a touch), else 0: the sub-step loop of the
    common step, in SX instead of Python (~5 us a step and event)."""
    ok = v[0] < 0
    for j in range(1, len(v)):
        ok = ca.logic_and(ok, v[j] < 0)
    for j in range(1, len(v) - 1):
        ok = ca.logic_and(ok, ca.logic_not(ca.logic_and(v[j] >= v[j - 1], v[j] >= v[j + 1])))
    return ok


def _error_norm(z, z_new, err5, err3, h, tol):
    """Hairer's DOP853 error norm (scipy's, in SX): 1 at the tolerance, 0 for no error."""
    scale = tol[1] + tol[0] * ca.fmax(ca.fabs(z), ca.fabs(z_new))
    n5, n3 = ca.sumsqr(err5 / scale), ca.sumsqr(err3 / scale)
    norm = ca.fabs(h) * n5 / ca.sqrt((n5 + 0.01 * n3) * z.numel())
    return ca.if_else(ca.logic_and(n5 == 0, n3 == 0), 0, norm)


def _weights(x: float) -> list:
    """Weights of F_0..F_6 at the fraction x of the step: Hairer's dense output
    x, x(1-x), x^2(1-x), x^2(1-x)^2, ... (scipy's Horner scheme, expanded)."""
    u = 1.0 - x
    w1 = x * u                    # unrolled: the root finder's hot path
    w2 = w1 * x
    w3 = w2 * u
    w4 = w3 * x
    w5 = w4 * u
    return [x, w1, w2, w3, w4, w5, w5 * x]


@cache
def _grid(m: int):
    """Weights at the fractions j/m, j = 1..m: one matrix product per step."""
    return np.array([_weights(j / m) for j in range(1, m + 1)])


class Dense:
    """DOP853 interpolant of one step from (t_old, z_old) to (t, z)."""

    __slots__ = ("t_old", "t", "h", "z_old", "z", "F")

    def __init__(self, t_old, t, z_old, z, F):
        self.t_old, self.t, self.h = t_old, t, t - t_old
        self.z_old, self.z, self.F = z_old, z, F

    def __call__(self, t):
        if isinstance(t, float):                 # the hot case: plain floats
            return self.z_old + np.dot(_weights((t - self.t_old) / self.h), self.F)
        t = np.asarray(t, dtype=float)
        if t.ndim > 1:
            raise ValueError("`t` must be a float or a 1-D array.")
        x = (t - self.t_old) / self.h
        if t.ndim == 0:
            return self.z_old + np.dot(_weights(float(x)), self.F)
        return (self.z_old + np.array([_weights(float(v)) for v in x]) @ self.F).T

    def times(self, m: int) -> list:
        """The m equal sub-step times, the last exactly t (as np.linspace(t_old, t, m + 1)[1:])."""
        dt = self.h / m
        return [self.t_old + j * dt for j in range(1, m)] + [self.t]

    def samples(self, m: int):
        ts, zs = self.times(m), _grid(m) @ self.F
        zs += self.z_old
        zs[-1] = self.z
        return ts, zs


def initial_step_function(f: ca.Function) -> ca.Function:
    """Hairer's starting step (scipy's select_initial_step, t_bound = inf) in SX:
    (z, p, tol, max_step) -> h. One call instead of ~15 numpy operations on a few
    states (~45 us a mode run); the same arithmetic up to the order of the sums."""
    z, p = ca.SX.sym("z", f.numel_in(0)), ca.SX.sym("p", f.numel_in(1))
    tol, max_step = ca.SX.sym("tol", 2), ca.SX.sym("max_step")

    def rms(x):
        return ca.sqrt(ca.sumsqr(x) / x.numel())

    scale = tol[1] + ca.fabs(z) * tol[0]
    f0 = f.call([z, p])[0]
    d0, d1 = rms(z / scale), rms(f0 / scale)
    h0 = ca.if_else(ca.logic_or(d0 < 1e-5, d1 < 1e-5), 1e-6, 0.01 * d0 / d1)
    f1 = f.call([z + h0 * f0, p])[0]
    d2 = rms((f1 - f0) / scale) / h0
    h1 = ca.if_else(ca.logic_and(d1 <= 1e-15, d2 <= 1e-15), ca.fmax(1e-6, h0 * 1e-3),
                    (0.01 / ca.fmax(d1, d2)) ** (1 / 8))
    return ca.Function(f"first_{f.name()}", [z, p, tol, max_step],
                       [ca.fmin(ca.fmin(100 * h0, h1), max_step)])


def probe_function(n: int, events: ca.Function | None) -> ca.Function:
    """(z_old, F, x, p) -> (g, z): the events and the state at the fraction x of a
    step, from its dense output (``Dense``): one call per evaluation of a root
    finder instead of the interpolant in numpy and an event call (~6x cheaper)."""
    z_old, F, x = ca.SX.sym("z_old", n), ca.SX.sym("F", n, 7), ca.SX.sym("x")
    w = _weights(x)
    z = z_old + sum([w[j] * F[:, j] for j in range(1, 7)], w[0] * F[:, 0])
    p = ca.SX.sym("p", events.numel_in(1) if events is not None else 0)
    g = events.call([z, p])[0] if events is not None else ca.SX(0, 1)
    return ca.Function("probe", [z_old, F, x, p], [g, z])


class Dop853:
    """The compiled DOP853 step of one right-hand side (see the module's contract)."""

    def __init__(self, f: ca.Function, events: ca.Function | None = None, substeps: int = 0):
        self.n = f.numel_in(0)
        self.k = events.numel_out(0) if events is not None else 0
        self.m = substeps if self.k else 0
        self.first = FastFunction(initial_step_function(f))
        self.step_fn = step_function(f, events, self.m)
        self.step = FastFunction(self.step_fn)
        self._probe = FastFunction(probe_function(self.n, events))
        self.owner = None          # the Integration whose p and tol are in step's buffers

    def start(self, t0: float, z0, p, rtol: float, atol: float, max_step: float):
        return Integration(self, t0, z0, p, rtol, atol, max_step)

    def probe(self, dense: "Dense", p) -> FastFunction:
        """The probe on ``dense``'s step at parameters p: write the fraction x of the
        step to ``ins[2][0]``, ``evaluate()``, read (g, z) from ``outs``."""
        fn = self._probe
        fn.ins[0][:] = dense.z_old
        fn.ins[1][:] = dense.F.ravel()              # F as 7 x n is the n x 7 column-major
        fn.ins[3][:] = p
        return fn


class Integration:
    """One forward integration with a :class:`Dop853`: accepted steps one at a time."""

    def __init__(self, method: Dop853, t0, z0, p, rtol, atol, max_step):
        self.method, self.p = method, np.array(p, float)
        self.rtol, self.atol = max(rtol, 100 * EPS), atol
        self.tol = np.array([self.rtol, atol])
        self.g, self.calm = [], []
        self.max_step = max_step
        self.t, self.z = float(t0), np.array(z0, float)
        self.t_old = self.z_old = self._F = None
        self.h_abs = self._initial_step()

    def _initial_step(self) -> float:
        """Hairer's starting step (scipy's select_initial_step, t_bound = inf)."""
        if self.z.size == 0:
            return np.inf
        fn = self.method.first
        fn.ins[0][:] = self.z
        fn.ins[1][:] = self.p
        fn.ins[2][0], fn.ins[2][1], fn.ins[3][0] = self.rtol, self.atol, self.max_step
        return float(fn.evaluate()[0][0])

    def step(self):
        t, fn = self.t, self._load()
        min_step = 10 * abs(math.nextafter(t, math.inf) - t)
        h_abs = max(min(self.h_abs, self.max_step), min_step)
        rejected = False
        while True:
            if h_abs < min_step:
                return TOO_SMALL
            t_new = t + h_abs
            h = t_new - t                         # the step actually made, rounded
            fn.ins[2][0] = h
            z_new, err, F, G, C = fn.evaluate()
            err = float(err[0])
            if err < 1:
                factor = MAX_FACTOR if err == 0 else min(MAX_FACTOR, SAFETY * err ** EXPONENT)
                self.h_abs = h * (min(1.0, factor) if rejected else factor)
                break
            h_abs = h * max(MIN_FACTOR, SAFETY * err ** EXPONENT)   # a NaN error shrinks too
            rejected = True
        self.t_old, self.z_old = t, self.z
        self.t, self.z = t_new, z_new.copy()
        self._F = F.reshape(7, self.method.n).copy()    # the n x 7 buffer, column-major
        self.g, self.calm = G.tolist(), C.tolist()
        return None

    def _load(self) -> FastFunction:
        """The compiled step with z in its buffers (once for all tries of a step); those
        of p and tol are written only when another integration used it since (they
        stay fixed here)."""
        fn, method = self.method.step, self.method
        if method.owner is not self:
            fn.ins[1][:] = self.p
            fn.ins[3][:] = self.tol
            method.owner = self
        fn.ins[0][:] = self.z
        return fn

    def dense(self) -> Dense:
        return Dense(self.t_old, self.t, self.z_old, self.z, self._F)
