"""Benchmarks (not part of the test run): ``python -m vdbvp.bench [--quick] [--auto DIR]``.

cs1 (alpha = 0.456) with each corrector configuration on several meshes, and
with AUTO-07p side by side when ``--auto`` names a built AUTO-07p: CPU per
continuation step of one thread, interleaved repeats, every point checked
against the closed form; points per curve and cost across NTST; set-up and
cold start. Writes docs/performance.md and docs/bench-results.json (a full
run) or the files given. ``--quick`` is a smoke run of seconds.
"""

from __future__ import annotations

import os

# one thread for both tools, before numpy, CasADi or IPOPT load a threaded BLAS
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse                                    # noqa: E402
import datetime                                    # noqa: E402
import subprocess                                  # noqa: E402
import sys                                         # noqa: E402
import tempfile                                    # noqa: E402
import time                                        # noqa: E402
from pathlib import Path                           # noqa: E402

from ..errors import VdbvpError                    # noqa: E402
from .auto import AutoError                        # noqa: E402
from .runs import CORRECTORS, Cs1Curve             # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
MESHES = [(1, 7), (2, 5), (3, 4), (4, 4), (6, 5)]             # vdbvp: NTST per segment
AUTO_MESHES = [(2, 4), (2, 5), (3, 4), (4, 4), (5, 4), (6, 4), (3, 5), (2, 6)]
SWEEP = (5, 10, 20, 40)


def first_point() -> None:
    """What a cold process does up to the first point of cs1 with the default corrector."""
    from .runs import cs1_spec
    from ..core.curves import continue_curve
    from ..systems import VDS
    curve = continue_curve(VDS, cs1_spec(max_steps=1))
    assert curve.branch.steps >= 1


def cold_start() -> float:
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "vdbvp.bench", "--first-point"], check=True,
                   cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)))
    return time.perf_counter() - t


def build_runs(args, work: Path) -> tuple:
    """The curves to time: (vdbvp and AUTO runs of the table, the NTST sweep); AUTO's
    files go to ``work``."""
    exe = None
    if args.auto:                                  # first: a missing AUTO fails at once
        from .auto import build
        exe = build(Path(args.auto), work)
    meshes = [(2, 5)] if args.quick else MESHES
    steps = 40 if args.quick else 600
    table = [Cs1Curve(c, n, k, steps, args.cache) for c in CORRECTORS for n, k in meshes]
    if not args.quick:                     # the guarded route's default: multipliers too
        table += [Cs1Curve(c, 2, 5, steps, args.cache, multipliers=True) for c in CORRECTORS]
    sweep = [] if args.quick else [Cs1Curve("newton", n, 5, steps, args.cache) for n in SWEEP]
    if exe is not None:
        from .auto import AutoCurve
        auto_meshes = [(2, 5)] if args.quick else AUTO_MESHES
        table += [AutoCurve(exe, work, n, k, jac) for jac in (1, 0) for n, k in auto_meshes]
        sweep += [] if args.quick else [AutoCurve(exe, work, n, 4, 1) for n in SWEEP]
    return table, sweep


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m vdbvp.bench", description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one mesh, 40 steps each way, "
                    "one repeat, no sweep and no cold start: a smoke run")
    ap.add_argument("--auto", metavar="DIR", help="a built AUTO-07p (its lib/*.o) to run "
                    "side by side (benchmarks/auto_cs1/run.sh builds one)")
    ap.add_argument("--repeats", type=int, default=None, help="timed runs of each curve "
                    "(default 5, --quick 1)")
    ap.add_argument("--md", metavar="FILE", help="write the report here (default for a full "
                    "run: docs/performance.md)")
    ap.add_argument("--json", metavar="FILE", help="write the numbers here (default for a "
                    "full run: docs/bench-results.json)")
    ap.add_argument("--cache", metavar="DIR", help="folder of built C libraries (default "
                    "~/.cache/vdbvp/native)")
    ap.add_argument("--first-point", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.first_point:
        first_point()
        return 0
    repeats = args.repeats if args.repeats is not None else (1 if args.quick else 5)
    if not 1 <= repeats <= 100:
        ap.error(f"--repeats {repeats}: give 1..100")
    if args.auto and not Path(args.auto).is_dir():
        ap.error(f"--auto {args.auto}: no such folder (benchmarks/auto_cs1/run.sh builds AUTO)")
    try:
        return _bench(args, repeats)
    except (AutoError, VdbvpError) as exc:
        print(f"python -m vdbvp.bench: {str(exc).splitlines()[0]}", file=sys.stderr)
        return 2


def _bench(args, repeats: int) -> int:
    md = args.md or (None if args.quick else str(ROOT / "docs" / "performance.md"))
    out = args.json or (None if args.quick else str(ROOT / "docs" / "bench-results.json"))
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="vdbvp-auto-") as work:
        table, sweep = build_runs(args, Path(work))
        for _ in range(repeats):                  # interleaved: both tools see the same load
            for c in table + sweep:
                c.time_once()
    results = _results(args, repeats, load0, table, sweep)
    from .report import cheapest
    from .runs import breakdown
    fastest = cheapest([c.run for c in table], "vdbvp", "newton-compiled")
    if fastest is not None:                       # its cheapest accurate mesh, by parts
        best = next(c for c in table if c.run is fastest)
        results["breakdown"] = {"config": f"{fastest.config} {fastest.ntst} x {fastest.ncol}",
                                "ms_per_step": breakdown(best)}
    _print(results)
    _write(md, out, results, [c.run for c in table], [c.run for c in sweep])
    return 0


def _results(args, repeats, load0, table, sweep) -> dict:
    from ..app.provenance import machine, versions
    cmd = "python -m vdbvp.bench" + (" --quick" if args.quick else "") + \
        (" --auto DIR" if args.auto else "")
    results = {"meta": {"command": cmd, "machine": machine(), "versions": versions(),
                        "date": datetime.date.today().isoformat(), "repeats": repeats,
                        "load": (load0, os.getloadavg()[0])},
               "runs": [c.run.as_dict() for c in table],
               "sweep": [c.run.as_dict() for c in sweep]}
    if not args.quick:
        results["cold_start_s"] = cold_start()
        results["classification"] = classification()
        results["ipopt_floor"] = ipopt_floor()
    return results


def classification(alpha: float = 0.456) -> dict:
    """CPU per orbit-type classification, the unit of discovery's grids: the VDS on
    8 x 4 points of (phi, eps), each type checked against the closed-form oracle."""
    import numpy as np

    from ..app.discover import classify
    from ..audit import vds_oracle
    from ..systems import VDS
    pts = [(phi, eps) for phi in np.linspace(0.1, 6.2, 8) for eps in (0.1, 0.4, 0.7, 0.95)]
    classify(VDS, {"alpha": alpha, "phi": 2.0, "eps": 0.5})          # build the steppers
    c0 = time.process_time()
    types = [classify(VDS, {"alpha": alpha, "phi": phi, "eps": eps})[0] for phi, eps in pts]
    cpu = time.process_time() - c0
    wrong = [(phi, eps, t) for (phi, eps), t in zip(pts, types)
             if t != vds_oracle.periodic_orbit(eps, alpha, phi)["orbit_type"]]
    return {"points": len(pts), "ms_per_point": 1e3 * cpu / len(pts),
            "types": sorted(set(types)), "wrong": wrong}


def ipopt_floor(solves: int = 300) -> dict:
    """CPU per IPOPT solve of the smallest square problem, x - 1 = 0 from 1 + 1e-6 (one
    iteration), with the options of vdbvp's IPOPT corrector (``square_nlpsol``): the
    cost of calling IPOPT at all, whatever the problem."""
    import casadi as ca

    from ..core.solvers import square_nlpsol
    x, p = ca.SX.sym("x"), ca.SX.sym("p")
    solver = square_nlpsol("floor", x, p, x - p)
    args = {"x0": 1.0 + 1e-6, "p": 1.0, "lbg": 0.0, "ubg": 0.0}
    solver(**args)
    c0 = time.process_time()
    for _ in range(solves):
        solver(**args)
    cpu = time.process_time() - c0
    return {"ms_per_solve": 1e3 * cpu / solves, "iterations": solver.stats()["iter_count"],
            "status": solver.stats()["return_status"]}


def _print(results: dict) -> None:
    m = results["meta"]
    print(f"{m['machine']}, {m['date']}, load {m['load'][0]:.1f} -> {m['load'][1]:.1f}")
    for r in results["runs"] + results["sweep"]:
        print(f"{r['tool']:9s} {r['config']:16s} {r['ntst']:3d} x {r['ncol']}: {r['steps']:4d} "
              f"steps, {r['ms_per_step']:.3f} ms/step, max eps error {r['max_eps_error']:.1e}")


def _write(md, out, results, runs, sweep) -> None:
    from ..io import write_json, write_text
    from .report import markdown
    if out:
        write_json(out, results)
    if md:
        write_text(md, markdown(results, runs, sweep))


if __name__ == "__main__":
    sys.exit(main())
