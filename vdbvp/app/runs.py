"""YAML-driven continuation runs: ``vdbvp run problems/fig3.yaml``.

A branch starts from a *parameter point*. The runner simulates there, takes
the cyclic signature, continues it in one parameter until the first
admissibility margin (or, for zero drift, the mean velocity) crosses zero,
turns that zero into a condition, frees the second plane parameter and
continues the curve both ways to its ends. Output (atomic writes, see README):
run.json, one CSV per branch, <problem>.h5 with full solutions, <problem>.png.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np

from ..core.atlas import AtlasOptions
from ..core.bvp import SignatureProblem
from ..core.collocation import Collocation
from ..core.conditions import adding_sliding, crossing_sliding, switching_sliding, zero_drift
from ..core.continuation import Continuation
from ..errors import VdbvpError
from ..io import write_json, write_text
from ..core.model import Periodic
from .provenance import versions
from .outputs import branch_record, csv_text, rows_of, write_h5
from .config import load_run
from .outdir import OutputFolder, check_path
from ..core.simulate import periodic_orbit


class RunError(VdbvpError):
    pass


def _boxes(cfg: dict, system, names) -> dict:
    """Plane bounds for non-periodic axes (periodic ones wrap instead)."""
    out = {}
    for a in ("x", "y"):
        ax = cfg["plane"][a]
        var = next(v for v in system.parameters if v.name == ax["name"])
        if ax["name"] in names and not isinstance(var.domain, Periodic):
            out[ax["name"]] = (ax["min"], ax["max"])
    return out


def run_branch(cfg: dict, br: dict, system, settings, options, progress=None) -> dict:
    """Locate the branch's bifurcation from its start point and continue the curve."""
    axes = [cfg["plane"][a]["name"] for a in ("x", "y")]
    t0 = time.perf_counter()
    params = dict(cfg["fixed"], **br["start"])
    orbit = periodic_orbit(system, params)
    problem = SignatureProblem(system, orbit.cyclic_signature)
    lp = br["locate"]["parameter"]
    other = next(a for a in axes if a != lp)
    fixed1 = dict(cfg["fixed"], **{other: params[other]})
    boxes = _boxes(cfg, system, [lp])
    if br.get("locate_box"):                          # discovery: stay inside a bracket
        boxes = {lp: tuple(br["locate_box"])}
    one = Continuation(problem, [lp], fixed1, [], settings, options, boxes)
    sol = one.bvp.solve(params, orbit)
    u0 = one.u_of(sol.w, params)
    one.watch_margins(u0)
    if br["kind"] == "zero_drift":
        one.watch("mean_velocity", one.mean_of, "UZ", 0.0, terminal=True)
    sign = 1 if br["locate"]["direction"] == "up" else -1
    first = one.run(one.start(sol.w, params, {lp: sign}), progress=progress)
    hit = first.charts[-1]
    where = {k: float(v) for k, v in zip(system.parameter_names, one.params_of(hit.u))}
    want = {"crossing_sliding": "CS", "switching_sliding": "CS", "adding_sliding": "AS",
            "zero_drift": "UZ", "auto": hit.label if hit.label in ("CS", "AS") else "CS/AS"}[
        br["kind"]]
    if hit.label != want:
        raise RunError(f"{cfg['_file']}: branch {br['name']}: the one-parameter run in {lp} from "
                       f"{br['start']} found no {br['kind']} point; it stopped with "
                       f"'{first.stop}' at {where}. Move the start or the direction.")
    cond, split_t = _condition(one, hit, br["kind"])
    two = Continuation(problem, axes, dict(cfg["fixed"]), [cond], settings, options,
                       _boxes(cfg, system, axes),
                       stop_on_inadmissible=br.get("on_inadmissible", "stop") == "stop")
    w0 = _start_vector(one, two, hit, split_t)
    two.watch_margins(two.u_of(w0, where))
    if cond.kind in ("crossing_sliding", "switching_sliding"):
        _watch_rate(two, cond)
    for name, values in br.get("user_values", {}).items():
        fn = two.mean_of if name == "mean_velocity" else \
            (lambda u, i=two.manifold.coords[name]: float(u[i]))
        for v in values:
            two.watch(f"{name} = {v:g}", fn, "UZ", v, terminal=False)
    halves = []
    for d in (-1, +1):
        start = two.start(w0, where, {axes[0]: d})
        if br.get("max_steps"):
            two.atlas.opt = AtlasOptions(**{**two.atlas.opt.__dict__, "max_steps": br["max_steps"]})
        halves.append(two.run(start, progress=progress))
    charts = halves[0].charts[::-1] + halves[1].charts[1:]
    return {"branch": br, "continuation": two, "charts": charts, "halves": halves,
            "locate": {"stop": first.stop, "point": where, "steps": len(first.charts)},
            "condition": cond, "signature": problem.signature,
            "wall_time": time.perf_counter() - t0}


def _condition(one: Continuation, hit, kind: str):
    """Turn the margin that vanished at ``hit`` into a bifurcation condition."""
    if kind == "zero_drift":
        return zero_drift(), None
    sysm = one.bvp.system
    name = hit.note                                    # "segK TRIP: condition"
    seg = int(name.split()[0][3:])
    margin = one.margins(hit.u)[(seg, name.split(": ", 1)[1])]
    orbit = one.solution(hit.u).to_orbit(anchored=False)
    num = sysm.numeric()
    p = one.params_of(hit.u)
    n = len(sysm.states)
    nseg = len(one.problem.triplets)
    if kind == "auto":
        kind = "adding_sliding" if hit.label == "AS" else "crossing_or_switching"
    if kind in ("crossing_sliding", "switching_sliding", "crossing_or_switching"):
        nxt = seg % nseg + 1
        y = orbit.segments[nxt - 1].dense(orbit.segments[nxt - 1].t_start)[:n]
        own = orbit.segments[seg - 1].event
        cands = [(abs(float(np.asarray(num.event[e](y, p)).ravel()[0])), e) for e in sysm.events
                 if e != own]
        val, ev = min(cands)
        found = "switching_sliding" if entrance_rate(sysm, ev, orbit.segments[nxt - 1].mode,
                                                     y, p) > 0 else "crossing_sliding"
        if kind == "crossing_or_switching":
            kind = found
        if found != kind:
            raise RunError(f"branch located a {found.replace('_', '-')} point ({name}, where "
                           f"{ev} = 0 at the start of segment {nxt}), not {kind}; set kind: "
                           f"{found} or move the start")
        make = crossing_sliding if kind == "crossing_sliding" else switching_sliding
        return make(nxt, ev, "start"), None
    if kind == "adding_sliding":
        label = name.split(": ", 1)[1]
        expr = sysm.inside[orbit.segments[seg - 1].mode][label]
        return adding_sliding(seg, sysm.event_matching(expr)), (seg - 1, margin.t)
    raise RunError(f"no condition for kind {kind!r}")


def entrance_rate(sysm, event: str, mode: str, y, p) -> float:
    """d/dt of the sliding region's inside condition bounded by ``event`` along
    ``mode``: > 0 where the orbit meets the boundary at an entrance of the stick
    region (switching-sliding), < 0 at an exit (crossing-sliding)."""
    side = sysm.sliding_side(event)
    sign = side[1] if side else 1
    return sign * float(sysm.numeric().event_rate(event, mode)(y, p))


def _watch_rate(two: Continuation, cond) -> None:
    """Stop a crossing/switching curve where it turns into the other kind (codim 2)."""
    import casadi as ca
    sysm, bvp = two.bvp.system, two.bvp
    seg = int(cond.name.split("segment ")[1].rstrip(")"))
    ev = cond.name.split("(")[1].split()[0]
    piece = two.problem.piece_index(seg - 1)
    mode = two.problem.pieces[piece][0].mode
    side = sysm.sliding_side(ev)
    rate = (side[1] if side else 1) * ca.jtimes(sysm.events[ev], sysm.y, sysm.modes[mode])
    expr = ca.substitute(rate, sysm.y, bvp.start_expr(piece))
    f = ca.Function("rate", [bvp.w_sym, bvp.p_sym], [expr])
    two.watch(f"d{ev}/dt at the start of segment {seg}",
              lambda u: float(f(u[: bvp.nw], two.params_of(u))), "C2", terminal=True)


def _start_vector(one: Continuation, two: Continuation, hit, split_t):
    if split_t is None:
        return hit.u[: one.bvp.nw]
    orbit = one.solution(hit.u).to_orbit(anchored=False)
    k, t = split_t
    # guess_from_orbit wants anchored-orbit times; the BVP's own order is used here
    w = np.zeros(two.bvp.nw)
    pieces = []
    for i, s in enumerate(orbit.segments):
        if i == k:
            pieces += [(s, s.t_start, t), (s, t, s.t_end)]
        else:
            pieces.append((s, s.t_start, s.t_end))
    n = len(one.bvp.system.states)
    for i, (m, (s, a, b)) in enumerate(zip(two.bvp.meshes, pieces)):
        o = two.bvp.offsets[i]
        w[o: o + m.nvar] = m.pack(lambda tau, s=s, a=a, b=b: s.dense(a + tau * (b - a))[:n])
        w[o + m.nvar] = b - a
    return w


def run_file(path, out_dir=None, quiet: bool = False, workers: int = 1, force: bool = False,
             resume: bool = False) -> dict:
    """Run a file; a file with ``panels`` runs once per panel into ``<out>/<panel>/``
    and draws them side by side in ``<out>/<problem>.png``. The file and the output
    folder are checked before any work (config.load_run, OutputFolder.open); run.json
    ends with ``status`` complete, failed or interrupted."""
    run = load_run(path)                # every check of the file (config.py), before any work
    cfg, system = run.legacy(), run.system
    out = Path("runs") / cfg["problem"] if out_dir is None else check_path(out_dir)
    if resume:
        raise RunError(f"{out}: --resume is not yet supported by the runner")
    with OutputFolder.open(out, force=force) as folder:
        folder.write_status("running", problem=cfg["problem"], file=cfg["_file"])
        try:
            record = _run(cfg, system, out, quiet, workers)
        except KeyboardInterrupt:
            _final_status(folder, "interrupted")
            raise
        except BaseException as exc:
            _final_status(folder, "failed", error=str(exc).splitlines()[0] if str(exc) else
                          type(exc).__name__)
            raise
        record["status"] = folder.write_status("complete")["status"]
    return record


def _final_status(folder, status: str, **fields) -> None:
    try:
        folder.write_status(status, **fields)
    except VdbvpError:
        pass                            # e.g. the disk is full: the original error is reported


def _run(cfg: dict, system, out: Path, quiet: bool, workers: int) -> dict:
    if "orbits" in cfg:
        return _run_orbits(cfg, system, out)
    if "panels" not in cfg:
        return _run_one(cfg, system, out, quiet, workers)
    panel_cfgs = []
    for panel in cfg["panels"]:
        pc = {k: v for k, v in cfg.items() if k != "panels"}
        pc["fixed"] = dict(cfg["fixed"], **panel["fixed"])
        pc["problem"] = f"{cfg['problem']}-{panel['name']}"
        pc["title"] = panel.get("title", f"({panel['name']})")
        panel_cfgs.append((panel["name"], pc))
    t0 = time.perf_counter()
    records = [_run_one(pc, system, out / name, quiet, workers) for name, pc in panel_cfgs]
    from .plot import plot_panels
    plot_panels(records, [out / name for name, _ in panel_cfgs], out / f"{cfg['problem']}.png",
                cfg.get("title", cfg["problem"]))
    record = {"problem": cfg["problem"], "title": cfg.get("title", ""), "file": cfg["_file"],
              "versions": versions(), "panels": [
                  {"name": name, "dir": name, "fixed": pc["fixed"]} for name, pc in panel_cfgs],
              "figure": f"{cfg['problem']}.png", "wall_time": time.perf_counter() - t0}
    write_json(out / "run.json", record)
    record["panel_records"] = records
    return record


def _run_orbits(cfg: dict, system, out: Path) -> dict:
    """Orbit figures (Figs. 2, 4, 9): each orbit by simulation, re-solved by collocation."""
    from ..core.bvp import solve_orbit
    from .plot import plot_orbit, plot_orbit_grid
    t0 = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    items = []
    for i, o in enumerate(cfg["orbits"]):
        params = {"eps": o["eps"], "alpha": o["alpha"], "phi": o["phi"]}
        try:
            system.parameter_vector(params)
        except VdbvpError as exc:
            raise RunError(f"{cfg['_file']}: line {cfg['_lines'].get(('orbits', i), 1)}: "
                           f"orbits[{i}]: {exc}")
        sim = periodic_orbit(system, params)
        col = solve_orbit(system, params, guess=sim)
        name = o["name"]
        plot_orbit(sim, out / f"{name}.png", periods=o.get("periods"), title=o.get("title"))
        rec = {"name": name, "title": o.get("title", ""), **sim.as_dict(),
               "switch_times": sim.switch_times,
               "collocation": {"signature": col.signature, "switch_times": col.switch_times,
                               "mean_velocity": col.mean_velocity,
                               "error_estimate": col.info.get("error_estimate")},
               "figure": f"{name}.png"}
        write_json(out / f"{name}.json", rec)
        items.append((rec, sim, o))
    plot_orbit_grid([(sim, o.get("periods"), o.get("title") or o["name"]) for _, sim, o in items],
                    out / f"{cfg['problem']}.png", cfg.get("title", cfg["problem"]))
    record = {"problem": cfg["problem"], "title": cfg.get("title", ""), "file": cfg["_file"],
              "versions": versions(), "orbits": [r for r, _, _ in items],
              "figure": f"{cfg['problem']}.png", "wall_time": time.perf_counter() - t0}
    write_json(out / "run.json", record)
    return record


def _run_one(cfg: dict, system, out: Path, quiet: bool, workers: int) -> dict:
    try:
        settings = Collocation(**{**{"adapt": False}, **cfg.get("collocation", {})})
        atlas = dict(cfg.get("atlas", {}))
        if os.environ.get("VDBVP_CORRECTOR"):          # benchmarks switch correctors
            atlas["corrector"] = os.environ["VDBVP_CORRECTOR"]
        options = AtlasOptions(**atlas)
    except (TypeError, VdbvpError) as exc:
        raise RunError(f"{cfg['_file']}: {exc}")
    out.mkdir(parents=True, exist_ok=True)
    bar = _progress(quiet)
    record = {"problem": cfg["problem"], "title": cfg.get("title", ""), "file": cfg["_file"],
              "versions": versions(), "plane": {a: cfg["plane"][a] for a in ("x", "y")},
              "fixed": cfg["fixed"], "collocation": settings.__dict__,
              "atlas": options.__dict__, "branches": []}
    results, labs = [], [0]
    t0 = time.perf_counter()

    def save(res):
        br = res["branch"]
        rows = rows_of(res, system)
        labels = []
        for row, ch in zip(rows, res["charts"]):
            if ch.label:
                labs[0] += 1
                labels.append({"lab": labs[0], "type": ch.label, "note": ch.note,
                               "step": row["step"], **{n: row[n] for n in system.parameter_names},
                               "mean_velocity": row["mean_velocity"]})
        csv_name = f"{br['name']}.csv"
        write_text(out / csv_name, csv_text(rows))
        results.append(res)
        record["branches"].append(branch_record(res, csv_name, rows, labels))
        write_h5(out / f"{cfg['problem']}.h5", results, system)
        record["wall_time"] = time.perf_counter() - t0
        write_json(out / "run.json", record)

    progress = lambda *_: bar.update()  # noqa: E731
    if "discover" in cfg:
        from .discover import discover, region_areas, regions
        bar.set_description("discover")
        found = discover(cfg, system, settings, options, progress=progress,
                         workers=workers, on_result=save)
        xs, ys, T = found["verify_grid"]
        record["discovery"] = {
            "grid": cfg["discover"]["grid"], "verify": [len(xs), len(ys)],
            "xs": xs.tolist(), "ys": ys.tolist(), "types": T.tolist(),
            "regions": [{"type": t, "cells": c, "x": x, "y": y} for t, c, x, y in regions(xs, ys, T)],
            "areas": region_areas(xs, ys, T), "walks_tried": found["walks_tried"],
            "unexplained": [{"from": list(map(float, b[0])), "to": list(map(float, b[1])),
                             "types": [b[3], b[4]]} for b in found["unexplained"]]}
        # named curves first, in the file's order (the paper's), then the others
        order = list(cfg["discover"].get("names", {}))
        rank = {n: i for i, n in enumerate(order)}
        record["branches"].sort(key=lambda b: rank.get(b["name"], len(order)))
        results.sort(key=lambda r: rank.get(r["branch"]["name"], len(order)))
        write_h5(out / f"{cfg['problem']}.h5", results, system)
    else:
        for br in cfg["branches"]:
            bar.set_description(br["name"])
            save(run_branch(cfg, br, system, settings, options, progress=progress))
    bar.close()
    from .plot import plot_plane
    plot_plane(record, out, out / f"{cfg['problem']}.png")
    record["figure"] = f"{cfg['problem']}.png"
    record["wall_time"] = time.perf_counter() - t0     # grids, curves and figure
    write_json(out / "run.json", record)
    return record


def _progress(quiet: bool):
    from tqdm import tqdm
    return tqdm(total=None, unit="step", file=sys.stderr, delay=1.0, disable=quiet,
                dynamic_ncols=True)
