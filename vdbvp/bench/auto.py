"""AUTO-07p on cs1, for the side-by-side table (AUTO itself is never in the repository).

``benchmarks/auto_cs1/`` holds the problem as AUTO users write it (cs1.f90:
the three segments of the E4 orbit on a shared [0, 1], durations as
parameters; c.cs1: the constants) and ``run.sh``, which fetches and builds
AUTO-07p from its public source. Here: compile the problem against a built
AUTO, write the closed-form start orbit, run both directions from it, and
measure CPU time (getrusage of the child) and the eps error of every point.
"""

from __future__ import annotations

import math
import os
import re
import resource
import shutil
import subprocess
from pathlib import Path

import numpy as np

from .cs1 import ALPHA, PHI0, cs1_orbit, max_eps_error
from .runs import Run

PROBLEM = Path(__file__).resolve().parents[2] / "benchmarks" / "auto_cs1"


class AutoError(RuntimeError):
    """AUTO could not be built or run; the message says what to do."""


def build(auto_dir: Path, work: Path) -> Path:
    """cs1.exe linked against ``auto_dir``/lib (a configured and built AUTO-07p)."""
    objs = sorted((auto_dir / "lib").glob("*.o"))
    if not objs:
        raise AutoError(f"{auto_dir}/lib has no object files: build AUTO-07p first "
                        "(benchmarks/auto_cs1/run.sh does)")
    work.mkdir(parents=True, exist_ok=True)
    shutil.copy(PROBLEM / "cs1.f90", work / "cs1.f90")
    for cmd in (["gfortran", "-O2", "-c", "cs1.f90", "-o", "cs1.o"],
                ["gfortran", "-O2", "cs1.o", "-o", "cs1.exe", *map(str, objs)]):
        run = subprocess.run(cmd, cwd=work, capture_output=True, text=True)
        if run.returncode:
            raise AutoError(f"{' '.join(cmd[:3])}: {run.stderr.strip()[:300]}")
    return work / "cs1.exe"


def write_start(work: Path, samples: int = 401) -> dict:
    """cs1.dat: the closed-form orbit on cs1 at phi = 2 pi/3, the six AUTO states
    on tau in [0, 1]; returns the PAR values (eps, phi, alpha, T1..T3)."""
    o = cs1_orbit(PHI0)
    T1, T2, T3 = o.durations
    rows = []
    for tau in np.linspace(0, 1, samples):
        t1, t2, t3 = o.te - 2 * math.pi + T1 * tau, o.t0 + T2 * tau, o.ts + T3 * tau
        rows.append([tau, 0.0, t1, o.velocity(t2, "forward"), t2,
                     o.velocity(t3, "backward"), t3])
    np.savetxt(work / "cs1.dat", np.array(rows), fmt="%.17g")
    return {1: o.eps, 2: o.phi, 3: ALPHA, 4: T1, 5: T2, 6: T3}


def constants(par: dict, ntst: int, ncol: int, jac: int, ds: float, nmx: int,
              eps: float = 1e-10) -> str:
    """c.cs1 with these settings; ``eps``: AUTO's Newton tolerances EPSL = EPSU."""
    text = (PROBLEM / "c.cs1").read_text()
    pars = ", ".join(f"{k}: {v!r}" for k, v in par.items())
    for key, val in (("NTST", ntst), ("NCOL", ncol), ("JAC", jac), ("DS", ds), ("NMX", nmx),
                     ("EPSL", eps), ("EPSU", eps)):
        text, n = re.subn(rf"\b{key}\s*=\s*[^,\n]+", f"{key} = {val}", text, count=1)
        if n != 1:
            raise AutoError(f"{PROBLEM / 'c.cs1'}: no {key} to set")
    text, n = re.subn(r"^PAR\s*=.*$", f"PAR = {{{pars}}}", text, count=1, flags=re.M)
    if n != 1:
        raise AutoError(f"{PROBLEM / 'c.cs1'}: no PAR line to set")
    return text


def _child_cpu() -> float:
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    return ru.ru_utime + ru.ru_stime


def run_once(exe: Path, work: Path, par: dict, ntst: int, ncol: int, jac: int, ds: float,
             nmx: int = 2000, eps: float = 1e-10) -> tuple:
    """One AUTO run from the start orbit: (rows of (eps, phi), CPU seconds)."""
    for f in ("fort.7", "fort.8", "fort.9"):
        (work / f).unlink(missing_ok=True)
    env = dict(os.environ, OMP_NUM_THREADS="1")
    c0 = _child_cpu()
    run = subprocess.run([str(exe)], cwd=work, input=constants(par, ntst, ncol, jac, ds, nmx, eps),
                         capture_output=True, text=True, env=env, timeout=600)
    cpu = _child_cpu() - c0
    if run.returncode:
        raise AutoError(f"AUTO cs1 (NTST {ntst}, NCOL {ncol}) failed: "
                        f"{(run.stdout + run.stderr).strip()[-300:]}")
    return parse_b(work / "fort.7"), cpu


def parse_b(path: Path) -> list:
    """(eps, phi) of every point in an AUTO bifurcation file (fort.7)."""
    rows, cols = [], None
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) > 4 and parts[0] == "0" and parts[1] == "PT":
            cols = []                      # PT TY LAB PAR(1) L2-NORM MAX U(1) ... PAR(2) ...
            for tok in parts[1:]:
                if cols and cols[-1] in ("MAX", "MIN", "INTEGRAL"):
                    cols[-1] += " " + tok
                else:
                    cols.append(tok)
            continue
        if cols and len(parts) == len(cols) + 1 and parts[0] != "0":
            vals = dict(zip(cols, parts[1:]))
            rows.append((float(vals["PAR(1)"].replace("D", "E")),
                         float(vals["PAR(2)"].replace("D", "E"))))
    if not rows:
        raise AutoError(f"{path}: no continuation points")
    return rows


class AutoCurve:
    """cs1 by AUTO on one mesh: both directions from the start orbit, timed on demand.

    ``startup_s``: CPU of the same two runs stopped after one step (NMX = 2),
    the part of each timed run that is not continuation (reading, set-up, output).
    """

    def __init__(self, exe: Path, work: Path, ntst: int, ncol: int = 4, jac: int = 1,
                 ds: float = 0.005, tol: float = 1e-10):
        self.exe, self.work, self.settings = exe, work, (ntst, ncol, jac, ds, tol)
        self.par = write_start(work)
        self.startup_s = sum(self._run(sign, nmx=2)[1] for sign in (1, -1))
        pts = self._points()
        self.run = Run("AUTO-07p", f"JAC={jac}", ntst, ncol, 6 * (ntst * ncol + 1) + 5,
                       len(pts), len(pts) - 1, max_eps_error=max_eps_error(pts),
                       note=f"EPSL = EPSU = {tol:g}; start-up {1e3 * self.startup_s:.1f} ms "
                            "of CPU included")

    def _run(self, sign: int, nmx: int = 2000):
        ntst, ncol, jac, ds, tol = self.settings
        return run_once(self.exe, self.work, self.par, ntst, ncol, jac, sign * ds, nmx, tol)

    def _points(self, record: bool = False) -> list:
        pts, cpu = [], 0.0
        for sign in (1, -1):
            rows, c = self._run(sign)
            pts += rows if sign > 0 else rows[1:]
            cpu += c
        if record:
            self.run.cpu_s.append(cpu)
        return pts

    def time_once(self) -> float:
        pts = self._points(record=True)
        if len(pts) != self.run.points:
            raise AutoError(f"AUTO cs1 at NTST {self.run.ntst}: {len(pts)} points, the first "
                            f"run had {self.run.points}")
        return self.run.cpu_s[-1]
