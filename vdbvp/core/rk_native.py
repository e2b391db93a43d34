"""DOP853's quiet steps in C: no Python between the steps far from any event.

Most steps of a mode run are quiet: every exit event is armed, its step calm (all
sub-step samples inside, val < 0, with no inner maximum: the step function's flag)
with no maximum at the step's edges either (no touch to test), and the section is
not reached. For such a step the simulator's Python only moves each event's history
on. :class:`NativeSteps` takes quiet steps in C, in a loop around the compiled
DOP853 step (CasADi's generated code of the same SX function), with
:meth:`Integration.step`'s control written in the same operations in the same
order, so the steps are the same to the last bit. It stops after the first step
that is not quiet (or after ``limit`` steps, so that Ctrl-C is seen), and the
simulator treats that step as before.

Contract
--------
``NativeSteps(dop, options)``: builds (or takes from the disk cache) the C loop
for ``dop`` (a :class:`~vdbvp.core.rk.Dop853`); raises
:class:`~vdbvp.core.compiled.BuildError` when it cannot, or when the compiled
step does not agree with CasADi's.
``NativeSteps.advance(run, watches, k_phase, t_section, limit) -> (steps, code)``:
``run`` an :class:`~vdbvp.core.rk.Integration` of ``dop``; ``watches`` a list of
(k, hist) for the armed exit events (k: the exit's place among the step's events;
hist: its last one or two (t, val) samples, as the simulator keeps them). Takes
accepted steps until one is not quiet (code LOUD: ``run`` is left just after it,
as ``run.step()`` would, its ``g`` and ``calm`` set; the histories are those
before it), min(``limit``, CHUNK) quiet ones were taken (QUIET), or the step fell
below the spacing of floats (TOO_SMALL: nothing moved on that step). ``steps``: the
:class:`~vdbvp.core.rk.Dense` of every quiet step, in order; the watches'
histories are moved on over them.
"""

from __future__ import annotations

import ctypes

import numpy as np

from ..errors import VdbvpError
from .compiled import BuildError, CompileOptions, FastFunction, agrees, build_library, \
    casadi_source
from .rk import EXPONENT, MAX_FACTOR, MIN_FACTOR, SAFETY, Dense, Dop853

QUIET, LOUD, TOO_SMALL = 0, 1, 2

# Integration.step's control (rk.py), operation for operation: Python's min(a, b)
# is b < a ? b : a and max(a, b) is b > a ? b : a, also for a NaN.
_LOOP = r"""
#include <math.h>

/* Is the accepted step quiet (as simulate._Watch.feed's common step and the section
   test decide)? If so, move the histories on as feed does. G: each exit's m vals;
   C: each exit's calm flag (rk.step_function). */
static int vdbvp_quiet(const double* G, const double* C, long long m, long long nw,
                       const long long* wk, double* hist, long long* hn, double t_old,
                       double t, double t_sec, const double* z, long long k_phase) {
  if ((k_phase >= 0 ? z[k_phase] : t) >= t_sec) return 0;
  for (long long c = 0; c < nw; ++c) {
    const double* v = G + wk[c] * m;
    double* h = hist + 4 * c;
    double a = h[2 * (hn[c] - 1) + 1];
    if (!(C[wk[c]] != 0)) return 0;
    if (hn[c] == 2 && a >= h[1] && a >= v[0]) return 0;
    if (m > 1 && v[0] >= a && v[0] >= v[1]) return 0;
  }
  for (long long c = 0; c < nw; ++c) {
    const double* v = G + wk[c] * m;
    double* h = hist + 4 * c;
    if (m > 1) { h[0] = t_old + (double)(m - 1) * ((t - t_old) / (double)m); h[1] = v[m - 2]; }
    else { h[0] = h[2 * (hn[c] - 1)]; h[1] = h[2 * (hn[c] - 1) + 1]; }
    h[2] = t; h[3] = v[m - 1];
    hn[c] = 2;
  }
  return 1;
}

/* info[0]: accepted steps taken; info[1]: QUIET 0, LOUD 1, TOO_SMALL 2. Returns the
   step function's failure code (0: none). */
int vdbvp_advance(const double* p, const double* tol, double max_step, double* th,
                  long long n, long long m, long long nw, const long long* wk,
                  double* hist, long long* hn, long long k_phase, double t_sec,
                  long long limit, double* out_t, double* out_z, double* out_F, double* G,
                  double* C, long long* iw, double* w, long long* info) {
  double h_arg, err;
  const double* arg[4];
  double* res[5];
  info[0] = 0; info[1] = 0;
  for (long long s = 0; s < limit; ++s) {
    double t = out_t[s];
    const double* z = out_z + s * n;
    double min_step = 10 * fabs(nextafter(t, INFINITY) - t);
    double h_abs = max_step < th[1] ? max_step : th[1];
    h_abs = min_step > h_abs ? min_step : h_abs;
    int rejected = 0;
    double t_new, h;
    for (;;) {
      if (h_abs < min_step) { info[1] = 2; return 0; }
      t_new = t + h_abs;
      h = t_new - t;
      h_arg = h;
      arg[0] = z; arg[1] = p; arg[2] = &h_arg; arg[3] = tol;
      res[0] = out_z + (s + 1) * n; res[1] = &err; res[2] = out_F + s * 7 * n;
      res[3] = G; res[4] = C;
      int flag = STEP_NAME((const casadi_real**)arg, (casadi_real**)res, iw, w, 0);
      if (flag) return flag;
      if (err < 1) {
        double factor;
        if (err == 0) factor = MAX_FACTOR_;
        else { double f = SAFETY_ * pow(err, EXPONENT_); factor = f < MAX_FACTOR_ ? f : MAX_FACTOR_; }
        th[1] = h * (rejected ? (factor < 1.0 ? factor : 1.0) : factor);
        break;
      }
      double f = SAFETY_ * pow(err, EXPONENT_);
      h_abs = h * (f > MIN_FACTOR_ ? f : MIN_FACTOR_);
      rejected = 1;
    }
    out_t[s + 1] = t_new;
    info[0] = s + 1;
    if (!vdbvp_quiet(G, C, m, nw, wk, hist, hn, t, t_new, t_sec, out_z + (s + 1) * n,
                     k_phase)) { info[1] = 1; return 0; }
  }
  return 0;
}
"""

_P, _I, _F64 = ctypes.c_void_p, ctypes.c_longlong, ctypes.c_double
# vdbvp_advance's arguments, in order
_ARGS = [_P, _P, _F64, _P, _I, _I, _I, _P, _P, _P, _I, _F64, _I, _P, _P, _P, _P, _P, _P, _P,
         _P]
CHUNK = 256               # steps a call may take (the buffers' size; Python runs between calls)


def _source(dop: Dop853) -> str:
    consts = (f"#define SAFETY_ {SAFETY!r}\n#define MAX_FACTOR_ {MAX_FACTOR!r}\n"
              f"#define MIN_FACTOR_ {MIN_FACTOR!r}\n#define EXPONENT_ ({EXPONENT!r})\n"
              f"#define M_MAX {max(dop.m, 1)}\n#define STEP_NAME {dop.step_fn.name()}\n")
    return casadi_source([dop.step_fn]) + consts + _LOOP


class NativeSteps:
    """The quiet-step loop of one :class:`Dop853` in C (see the module's contract).

    Its buffers are bound once (ctypes conversions cost more than a step); a call
    copies out what it took. One thread at a time, as the Dop853 itself."""

    def __init__(self, dop: Dop853, options: CompileOptions):
        lib = build_library(_source(dop), f"quiet_{dop.step_fn.name()}", options)
        check = FastFunction(dop.step_fn, lib)
        if not agrees(check, dop.step_fn):
            raise BuildError(f"the compiled {dop.step_fn.name()} differs from CasADi's")
        self.dop, self._lib, self._work = dop, lib, (check._iw, check._w)
        self._fn = lib.vdbvp_advance
        self._fn.argtypes, self._fn.restype = _ARGS, ctypes.c_int
        n, self.m = dop.n, max(dop.m, 1)
        self.p, self.tol, self.th = np.zeros(dop.step.ins[1].size), np.zeros(2), np.zeros(2)
        self.t, self.z = np.zeros(CHUNK + 1), np.zeros((CHUNK + 1, n))
        self.F = np.zeros((CHUNK, 7, n))
        self.G, self.C = np.zeros(max(self.m * dop.k, 1)), np.zeros(max(dop.k, 1))
        self.info = np.zeros(2, np.int64)
        self._bufs = [a.ctypes.data for a in (self.t, self.z, self.F, self.G, self.C,
                                              *self._work, self.info)]
        self._watch_buffers(4)

    def _watch_buffers(self, nw: int) -> None:
        self.wk, self.hn = np.zeros(nw, np.int64), np.zeros(nw, np.int64)
        self.hist = np.zeros(4 * nw)
        self._ptrs = [a.ctypes.data for a in (self.wk, self.hist, self.hn)]

    def advance(self, run, watches: list, k_phase: int | None, t_section: float, limit: int):
        nw, n = len(watches), self.dop.n
        if nw > len(self.wk):
            self._watch_buffers(nw)
        for c, (k, h) in enumerate(watches):
            self.wk[c], self.hn[c] = k, len(h)
            for i, (t, v) in enumerate(h):
                self.hist[4 * c + 2 * i], self.hist[4 * c + 2 * i + 1] = t, v
        self.p[:], self.tol[:], self.th[1] = run.p, run.tol, run.h_abs
        self.t[0], self.z[0] = run.t, run.z
        wk, hist, hn = self._ptrs
        flag = self._fn(self.p.ctypes.data, self.tol.ctypes.data, run.max_step,
                        self.th.ctypes.data, n, self.m, nw, wk, hist, hn,
                        -1 if k_phase is None else k_phase, t_section, min(limit, CHUNK),
                        *self._bufs)
        if flag:
            raise VdbvpError(f"{self.dop.step_fn.name()}: evaluation failed ({flag})")
        taken, code = int(self.info[0]), int(self.info[1])
        return self._taken(run, watches, taken, code), code

    def _taken(self, run, watches: list, taken: int, code: int) -> list:
        """Move ``run`` and the watches' histories on; the quiet steps' interpolants."""
        for c, (_, h) in enumerate(watches):
            h[:] = [(float(self.hist[4 * c + 2 * i]), float(self.hist[4 * c + 2 * i + 1]))
                    for i in range(int(self.hn[c]))]
        if not taken:
            return []
        ts, zs, Fs = self.t[: taken + 1].tolist(), self.z[: taken + 1].copy(), self.F[:taken].copy()
        run.h_abs = float(self.th[1])
        run.t_old, run.z_old, run.t, run.z, run._F = ts[-2], zs[-2], ts[-1], zs[-1], Fs[-1]
        if code == LOUD:
            run.g = self.G[: self.m * self.dop.k].tolist()
            run.calm = self.C[: self.dop.k].tolist()
        quiet = taken - (code == LOUD)
        return [Dense(ts[i], ts[i + 1], zs[i], zs[i + 1], Fs[i]) for i in range(quiet)]
