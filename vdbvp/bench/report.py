"""docs/performance.md from the measured runs: the side-by-side tables and how to reproduce."""

from __future__ import annotations

import math

from .runs import ACCURACY


def cheapest(runs: list, tool: str, config: str | None = None):
    """The accurate run of ``tool`` (and ``config``) with the least CPU per step."""
    ok = [r for r in runs if r.tool == tool and (config is None or r.config == config)
          and r.accurate and r.cpu_s]
    return min(ok, key=lambda r: r.ms_per_step) if ok else None


def _err(x: float) -> str:
    return "fails" if not math.isfinite(x) else f"{x:.1e}"


def _table(runs: list, ref) -> list:
    lines = ["| tool | configuration | NTST x NCOL | unknowns | steps | CPU ms per step | "
             f"max eps error | <= {ACCURACY:g} | x AUTO's cheapest |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in runs:
        ratio = f"{r.ms_per_step / ref.ms_per_step:.2f}" if ref and r.cpu_s else ""
        best = cheapest(runs, r.tool, r.config) is r
        ms = f"{r.ms_per_step:.3f}" if r.cpu_s else "-"
        lines.append(f"| {r.tool} | {r.config} | {r.ntst} x {r.ncol} | {r.unknowns} | "
                     f"{r.steps} | {'**' + ms + '**' if best else ms} | "
                     f"{_err(r.max_eps_error)} | {'yes' if r.accurate else 'no'} | {ratio} |")
    return lines


def _sweep(rows: list) -> list:
    lines = ["| tool | configuration | NTST | NCOL | unknowns | points | CPU ms per step |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r.tool} | {r.config} | {r.ntst} | {r.ncol} | {r.unknowns} | "
                     f"{r.points} | {r.ms_per_step:.3f} |")
    return lines


def _verdict(runs: list, floor: dict | None = None) -> list:
    ref = cheapest(runs, "AUTO-07p")
    if ref is None:
        return ["AUTO-07p was not run (`--auto DIR`), so there is no ratio."]
    out = [f"AUTO-07p's cheapest mesh that meets the accuracy: NTST {ref.ntst} x NCOL "
           f"{ref.ncol} ({ref.config}), **{ref.ms_per_step:.3f} ms** per step."]
    for config, target in (("newton-compiled", 1.0), ("newton", None), ("ipopt", 3.0)):
        best = cheapest(runs, "vdbvp", config)
        if best is None:
            continue
        ratio = best.ms_per_step / ref.ms_per_step
        goal = "" if target is None else (f" (target <= {target:g}x: "
                                         f"{'met' if ratio <= target else 'missed'})")
        out.append(f"* vdbvp {config} at its cheapest accurate mesh {best.ntst} x {best.ncol}: "
                   f"{best.ms_per_step:.3f} ms, **{ratio:.2f}x** AUTO{goal}.")
    if floor:
        budget = 3.0 * ref.ms_per_step
        out.append(f"* IPOPT's own floor: {floor['ms_per_solve']:.3f} ms per solve of the "
                   f"smallest square problem (one unknown, {floor['iterations']} iteration, "
                   f"{floor['status']}, vdbvp's IPOPT options), against a 3x budget of "
                   f"{budget:.3f} ms per step: "
                   + ("no corrector that calls IPOPT at every step can meet that target."
                      if floor["ms_per_solve"] > budget else "below the budget."))
    for r in runs:
        if r.tool == "vdbvp" and r.config.endswith("multipliers") and r.cpu_s:
            out.append(f"* vdbvp {r.config} at {r.ntst} x {r.ncol} (what `continue_curve` "
                       f"does by default): {r.ms_per_step:.3f} ms, "
                       f"{r.ms_per_step / ref.ms_per_step:.1f}x AUTO.")
    return out


def _breakdown(b) -> list:
    if not b:
        return ["(not measured)"]
    lines = [f"One extra run of {b['config']} with timers around its parts (CPU ms per step; "
             "the timers add a little):", "", "| part | ms per step |", "|---|---|"]
    lines += [f"| {k} | {v:.3f} |" for k, v in b["ms_per_step"].items()]
    return lines + ["", "The monitors (admissibility margins, the C2 entrance rate, the "
                    "Floquet multipliers when watched) are evaluated on fixed buffers, one "
                    "call per point each; the rest of a step is the atlas's own Python."]


def _classification(c) -> list:
    if not c:
        return ["(not measured)"]
    wrong = (f" **{len(c['wrong'])} differ from the closed-form oracle**: {c['wrong']}"
             if c["wrong"] else " All types agree with the closed-form oracle.")
    return [f"Discovery's grids classify each cell by simulation (`discover.classify`: "
            f"the periodic orbit from rest, its isolation checked): "
            f"**{c['ms_per_point']:.1f} ms** CPU per point, the VDS at alpha = 0.456 on "
            f"{c['points']} points of (phi, eps) with types {', '.join(c['types'])}.{wrong} "
            "A figure's discovery classifies about 770 points (a 32 x 20 verification "
            "grid, whose every other cell is the 16 x 10 grid, and both sides of each curve "
            "at 8 samples); the quiet steps of the simulation run in C (`rk_native`)."]


def markdown(results: dict, runs: list, sweep: list) -> str:
    """The whole of docs/performance.md."""
    ref = cheapest(runs, "AUTO-07p")
    m = results["meta"]
    lines = [
        "# Performance",
        "",
        f"Generated by `{m['command']}` on {m['machine']}, {m['date']} (load average "
        f"{m['load'][0]:.1f} at the start, {m['load'][1]:.1f} at the end; versions: "
        f"{m['versions']}). Raw numbers: `docs/bench-results.json`.",
        "",
        "All times are CPU time of one thread (`OMP_NUM_THREADS=1` for both tools): "
        "`time.process_time` around the continuation in vdbvp, `getrusage` of the child "
        "process for AUTO-07p (whole runs, start-up included). The runs of both tools "
        f"are interleaved, {m['repeats']} repeats, and each figure is the median, because "
        "the machine is shared.",
        "",
        "## cs1 per continuation step at equal accuracy",
        "",
        "The curve cs1 (crossing-sliding, alpha = 0.456) from (phi, eps) = (2 pi/3, 0.718) "
        "both ways until the stick phase vanishes. Every point of every timed run is "
        "checked against the closed form (`vdbvp/bench/cs1.py`); a mesh counts only if "
        f"all points are within {ACCURACY:g} in eps. The cheapest accurate mesh of each "
        "configuration is in bold.",
        "",
        *_table(runs, ref),
        "",
        *_verdict(runs, results.get("ipopt_floor")),
        "",
        "The rows without multipliers time the continuation with vdbvp's admissibility "
        "monitors but without the Floquet multipliers that the guarded route also "
        "watches at every point (ST, PD, NS): AUTO-07p computes no multipliers for a "
        "boundary value problem, so these rows compare the same work. The rows "
        "`+ multipliers` are the route as it runs by default.",
        "",
        "Configurations: `ipopt` is the default corrector (IPOPT on the square system; "
        "tangent and residual checks on buffers, native LU); `newton` is the chord-Newton "
        "corrector with CasADi's evaluator on fixed buffers and the native sparse LU "
        "refactorisation (`CompileOptions()`, built once per machine); `newton-compiled` "
        "adds the problem's residual, Jacobian and the whole Newton loop as C "
        "(`NewtonCorrector(native=CompileOptions(functions=True))`, built once per problem "
        "and mesh, cached in ~/.cache/vdbvp/native). AUTO-07p: `JAC=1` with the "
        "derivatives written out in `benchmarks/auto_cs1/cs1.f90`, `JAC=0` by differences.",
        "",
        "## Where a step's time goes",
        "",
        *_breakdown(results.get("breakdown")),
        "",
        "## Points per curve and cost across NTST",
        "",
        *_sweep(sweep),
        "",
        "The step length is measured in the parameters plus the mesh-weighted norm of the "
        "orbit (`Continuation._weights`), so the number of points does not depend on the "
        "mesh; the cost per step grows linearly with the unknowns.",
        "",
        "## Set-up",
        "",
        "| configuration | NTST x NCOL | CPU s to the curve's first timed run (simulation, "
        "walk, build, compile) |",
        "|---|---|---|",
        *[f"| {r.config} | {r.ntst} x {r.ncol} | {r.setup_s:.1f} |" for r in runs
          if r.tool == "vdbvp"],
        "",
        f"Cold start of a process to the first point of cs1 (IPOPT): "
        f"{results.get('cold_start_s', float('nan')):.2f} s wall.",
        "",
        "## Orbit-type classification",
        "",
        *_classification(results.get("classification")),
        "",
        "## Reproduce",
        "",
        "```",
        "benchmarks/auto_cs1/run.sh /tmp/auto    # fetch and build AUTO-07p, then the benchmark",
        "# or, with AUTO-07p built already:",
        "python -m vdbvp.bench --auto /path/to/auto/07p",
        "python -m vdbvp.bench --quick           # smoke run, seconds, no AUTO",
        "```",
        "",
        "AUTO-07p is not part of the repository: `run.sh` clones it from "
        "https://github.com/auto-07p/auto-07p, configures it without plotting, GUI, OpenMP "
        "or MPI, builds it with gfortran, and compiles `benchmarks/auto_cs1/cs1.f90` "
        "against it. The AUTO problem is the E4 orbit on cs1 as AUTO users write "
        "multi-segment orbits: three copies of the state (v, t) on a shared tau in [0, 1], "
        "the durations T1..T3 as parameters, ten boundary conditions (each segment ends "
        "on its event, the links, the closing shift of t by 2 pi, and h_b = 0 at the start "
        "of the backward slip), five free parameters (eps, phi, T1, T2, T3). Its start "
        "orbit is the closed form (`cs1.dat`), and it stops where T1 = 0 (UZSTOP), where "
        "vdbvp's curve ends too (the stick phase vanishes).",
        "",
    ]
    return "\n".join(lines)
