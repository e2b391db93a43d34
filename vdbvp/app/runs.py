"""YAML-driven continuation runs: ``vdbvp run problems/fig3.yaml``.

A run file (:class:`~vdbvp.app.config.RunConfig`, the YAML is only its front
end) names a system, the fixed parameters, a parameter plane and either seeded
``branches`` (each a :class:`~vdbvp.core.curves.CurveSpec`, continued by
:func:`~vdbvp.core.curves.continue_curve`), ``discover`` (automatic, see
:mod:`vdbvp.app.discover`) or ``orbits`` (figures of single orbits); ``panels``
repeat a plane for several fixed values.

The output folder is checked and locked before any work
(:class:`~vdbvp.app.outdir.OutputFolder`); run.json carries ``status``
(running, complete, interrupted, failed) in every write, and each finished
curve is on disk (CSV, HDF5 group, run.json entry) before the next starts, so
``--resume`` finishes an interrupted or failed run from what it had.
"""

from __future__ import annotations

import csv
import sys
import time
from pathlib import Path

import numpy as np

from ..core.curves import CurveKind, CurveSpec, continue_curve, default_output
from ..core.simulate import periodic_orbit
from ..errors import VdbvpError
from .config import RunConfig, load_run
from .outdir import OutputFolder, check_path
from .outputs import append_h5, branch_record, csv_text, rows_of, special_records
from .provenance import versions


class RunError(VdbvpError):
    pass


def branch_spec(cfg: RunConfig, br) -> CurveSpec:
    """A seeded branch of the run file as a CurveSpec."""
    return CurveSpec(start=dict(cfg.fixed, **br.start), plane=cfg.plane.names,
                     locate=br.locate_parameter, direction=1 if br.locate_direction == "up" else -1,
                     kind=CurveKind(br.kind), boxes=plane_bounds(cfg),
                     user_values={k: list(v) for k, v in br.user_values.items()},
                     stop_on_inadmissible=br.on_inadmissible == "stop", max_steps=br.max_steps)


def plane_bounds(cfg: RunConfig) -> dict:
    return {ax.name: (ax.min, ax.max) for ax in (cfg.plane.x, cfg.plane.y)}


def run_file(path, out_dir=None, quiet: bool = False, workers: int = 1, force: bool = False,
             resume: bool = False, formats: tuple = ("png",)) -> dict:
    """Run a file into ``out_dir`` (default ``runs/<problem>``); see the module docstring.
    Figures are written in each of ``formats`` (png, pdf, svg)."""
    cfg = load_run(path)
    if cfg.optimize and set(formats) != {"png"}:
        raise RunError(f"{cfg.file}: an optimize run draws its figure as PNG only, "
                       f"not {', '.join(f for f in formats if f != 'png')}")
    out = check_path(out_dir if out_dir is not None else Path("runs") / cfg.problem)
    with OutputFolder.open(out, force=force, resume=resume) as folder:
        if cfg.optimize:
            return _run_optimize(cfg, folder, quiet)
        if cfg.orbits:
            return _run_orbits(cfg, folder, formats)
        if cfg.families:
            return _run_families(cfg, folder, quiet)
        if cfg.panels:
            return _run_panels(cfg, folder, quiet, workers, formats)
        return _run_plane(cfg, folder, quiet, workers, formats)


def _header(cfg: RunConfig) -> dict:
    return {"problem": cfg.problem, "title": cfg.title, "file": cfg.file,
            "system": cfg.system_ref, "versions": versions(), "status": "running"}


def _guarded(folder: OutputFolder, record: dict, work):
    """Run ``work()``; on Ctrl-C or an error, run.json says so before it propagates."""
    try:
        return work()
    except KeyboardInterrupt:
        _status(folder, record, "interrupted")
        raise
    except Exception as exc:
        _status(folder, record, "failed", error=str(exc).splitlines()[0] if str(exc) else
                type(exc).__name__)
        raise


def _status(folder: OutputFolder, record: dict, status: str, **fields) -> None:
    record.update(fields, status=status)
    folder.write_json("run", record)


def _run_panels(cfg: RunConfig, folder: OutputFolder, quiet: bool, workers: int,
                formats) -> dict:
    t0 = time.perf_counter()
    record = {**_header(cfg), "panels": [{"name": p.name, "dir": p.name, "fixed": p.full_fixed}
                                         for p in cfg.panels]}
    _status(folder, record, "running")

    def work():
        records = []
        for p in cfg.panels:
            sub = folder.sub(p.name)
            prev = sub.previous or {}
            if prev.get("status") == "complete" and folder.previous:   # resumed: keep it
                records.append(prev)
                continue
            records.append(_run_plane(cfg.for_panel(p), sub, quiet, workers, formats))
        from .plot import plot_panels
        fig = plot_panels(records, [folder.path / p.name for p in cfg.panels],
                          folder.file(cfg.problem, ".png"), cfg.title or cfg.problem, formats)
        record.update(figures=[f.name for f in fig.files], figure_notes=fig.notes())
        return records
    records = _guarded(folder, record, work)
    record.update(figure=f"{cfg.problem}.png", wall_time=time.perf_counter() - t0)
    _status(folder, record, "complete")
    return {**record, "panel_records": records}


def _run_orbits(cfg: RunConfig, folder: OutputFolder, formats) -> dict:
    """Orbit figures (Figs. 2, 4, 9): each orbit by simulation, re-solved by collocation."""
    from ..core.bvp import solve_orbit
    from .plot import plot_orbit, plot_orbit_grid
    t0 = time.perf_counter()
    record = {**_header(cfg), "orbits": []}
    _status(folder, record, "running")

    def work():
        items = []
        for o in cfg.orbits:
            sim = periodic_orbit(cfg.system, o.params)
            col = solve_orbit(cfg.system, o.params, guess=sim)
            plot_orbit(sim, folder.file(o.name, ".png"), periods=o.periods, title=o.title,
                       formats=formats)
            rec = {"name": o.name, "title": o.title, **sim.as_dict(),
                   "switch_times": sim.switch_times,
                   "collocation": {"signature": col.signature, "switch_times": col.switch_times,
                                   "outputs": col.outputs,
                                   "error_estimate": col.info.get("error_estimate")},
                   "figure": f"{o.name}.png"}
            folder.write_json(o.name, rec)
            record["orbits"].append(rec)
            items.append((sim, o.periods, o.title or o.name))
        files = plot_orbit_grid(items, folder.file(cfg.problem, ".png"),
                                cfg.title or cfg.problem, formats)
        record["figures"] = [f.name for f in files]
    _guarded(folder, record, work)
    record.update(figure=f"{cfg.problem}.png", wall_time=time.perf_counter() - t0)
    _status(folder, record, "complete")
    return record


def _run_optimize(cfg: RunConfig, folder: OutputFolder, quiet: bool) -> dict:
    """Optima of named outputs over two parameters (vdbvp.core.optimize), each started
    from the best simulated orbit of the figure's grid; the figure: the simulated
    objective over their plane with the optima marked."""
    from ..core.optimize import OptimizeSettings, check_box, optimize, scan_grid
    from .plot_optimum import plot_optimum
    spec, t0 = cfg.optimize, time.perf_counter()
    numerics = OptimizeSettings(collocation=cfg.collocation, **(
        {"start_grid": spec.start_grid} if spec.start_grid else {}))
    record = {**_header(cfg), "optimize": {"over": spec.over, "fixed": spec.fixed,
                                           **dict(spec.senses)},
              "collocation": numerics.collocation.__dict__}
    _status(folder, record, "running")
    bar = _progress(quiet)

    def work():
        scans, optima = {}, {}
        for sense, objective in spec.senses:
            box = check_box(cfg.system, objective, sense, spec.over, spec.fixed)
            if objective not in scans:
                bar.set_description(f"grid of {objective}")
                scans[objective] = scan_grid(cfg.system, box, spec.grid, numerics.simulation,
                                             progress=bar.update)
            bar.set_description(sense)
            optima[sense] = optimize(cfg.system, objective, sense, spec.over, spec.fixed,
                                     start=scans[objective], numerics=numerics)
        bar.close()
        scan = scans[spec.senses[0][1]]
        periodic = {v.name: v.domain.period for v in cfg.system.parameters
                    if v.name in spec.over and box.bounds[v.name] is None}
        plot_optimum(scan, {s: o for s, o in optima.items() if o.objective == scan.objective},
                     folder.file(cfg.problem, ".png"), cfg.title or cfg.problem, periodic)
        return scans, optima
    try:
        scans, optima = _guarded(folder, record, work)
    finally:
        bar.close()
    record.update(grid={o: s.as_json() for o, s in scans.items()},
                  optimum={s: o.as_json() for s, o in optima.items()},
                  figure=f"{cfg.problem}.png", wall_time=time.perf_counter() - t0)
    _status(folder, record, "complete")
    return record


class _Recorder:
    """What a plane run has finished, written after each curve (atomic files)."""

    def __init__(self, cfg: RunConfig, folder: OutputFolder):
        self.cfg, self.folder = cfg, folder
        self.next_lab, self.t0 = 1, time.perf_counter()
        self.h5 = folder.file(cfg.problem, ".h5")
        n = cfg.numerics
        self.record = {
            **_header(cfg), "plane": {a: {"name": ax.name, "min": ax.min, "max": ax.max}
                                      for a, ax in (("x", cfg.plane.x), ("y", cfg.plane.y))},
            "fixed": dict(cfg.fixed), "outputs": list(cfg.system.outputs),
            "collocation": n.collocation.__dict__,
            "atlas": {**n.atlas.__dict__, "corrector": n.corrector.name}, "branches": []}
        self.done = self._resumed(folder.previous)
        self.write("running")

    def _resumed(self, prev: dict | None) -> dict:
        """Curves an interrupted or failed run had finished: {name: (x, y) arrays}."""
        done = {}
        if not prev or prev.get("problem") != self.cfg.problem or not self.h5.exists():
            return done
        for b in prev.get("branches", []):
            path = self.folder.file(b["name"], ".csv")
            if not path.exists():
                continue
            with open(path, newline="") as f:
                rows = list(csv.DictReader(f))
            xs, ys = (np.array([float(r[ax]) for r in rows]) for ax in self.cfg.plane.names)
            done[b["name"]] = (xs, ys)
            self.record["branches"].append(b)
            self.next_lab += len(b.get("special_points", []))
        return done

    def add(self, curve) -> None:
        rows = rows_of(curve)
        labels = special_records(curve, rows, self.next_lab)
        self.next_lab += len(labels)
        self.folder.write_text(curve.name, ".csv", csv_text(rows))
        rec = branch_record(curve, f"{curve.name}.csv", rows, labels)
        at = getattr(curve, "label_at", None)
        rec["label_at"] = {"x": at[0], "y": at[1]} if at else None
        append_h5(self.h5, curve, self.cfg.system, self.cfg.system_ref, rows,
                  str(Path(self.cfg.file).resolve().parent))
        self.record["branches"].append(rec)
        self.write()

    def order(self, names: list) -> None:
        """Named curves first, in the given order (the paper's), then the others."""
        rank = {n: i for i, n in enumerate(names)}
        self.record["branches"].sort(key=lambda b: rank.get(b["name"], len(names)))

    def write(self, status: str | None = None, **fields) -> None:
        self.record["wall_time"] = time.perf_counter() - self.t0
        _status(self.folder, self.record, status or self.record["status"], **fields)


def _run_plane(cfg: RunConfig, folder: OutputFolder, quiet: bool, workers: int,
               formats=("png",)) -> dict:
    rec = _Recorder(cfg, folder)
    bar = _progress(quiet)

    def work():
        progress = lambda *_: bar.update()  # noqa: E731
        if cfg.discover:
            _discover(cfg, rec, bar, progress, workers)
        else:
            for br in cfg.branches:
                if br.name in rec.done:
                    continue
                bar.set_description(br.name)
                curve = continue_curve(cfg.system, branch_spec(cfg, br), cfg.numerics, progress)
                curve.name, curve.label_at = br.name, br.label_at
                rec.add(curve)
        bar.close()
        from .plot import plot_plane, region_samples
        if not cfg.discover:        # no type grid: classify a few points per region
            drift = all(br.kind == CurveKind.ZERO_DRIFT.value for br in cfg.branches)
            rec.record["region_samples"] = region_samples(
                rec.record, folder.path, cfg.system,
                default_output(cfg.system) if drift else None)
        fig = plot_plane(rec.record, folder.path, folder.file(cfg.problem, ".png"), formats)
        rec.record.update(figure=f"{cfg.problem}.png", figures=[f.name for f in fig.files],
                          figure_notes=fig.notes())
    try:
        _guarded(folder, rec.record, work)
    finally:
        bar.close()
    rec.write("complete")
    return rec.record


def family_of(cfg: RunConfig, spec, progress=None):
    """A family of the run file, continued (see :func:`vdbvp.core.families.continue_family`)."""
    from dataclasses import replace

    from ..core.families import continue_family
    numerics = cfg.numerics
    if spec.max_steps:
        numerics = replace(numerics, atlas=replace(numerics.atlas, max_steps=spec.max_steps))
    fam = continue_family(cfg.system, spec.start, spec.parameter, spec.box, spec.direction,
                          numerics, progress, max_pieces=spec.max_switches + 1)
    fam.name = spec.name
    return fam


def _run_families(cfg: RunConfig, folder: OutputFolder, quiet: bool) -> dict:
    """Bifurcation diagrams: per family a CSV, an HDF5 group and a run.json entry, written
    as each finishes (``--resume`` keeps the finished ones); one figure at the end."""
    from .outputs import append_family_h5, family_labels, family_record, family_rows
    t0 = time.perf_counter()
    h5 = folder.file(cfg.problem, ".h5")
    record = {**_header(cfg), "fixed": dict(cfg.fixed), "outputs": list(cfg.system.outputs),
              "collocation": cfg.numerics.collocation.__dict__,
              "atlas": {**cfg.numerics.atlas.__dict__, "corrector": cfg.numerics.corrector.name},
              "families": _finished_families(cfg, folder, h5)}
    _status(folder, record, "running")
    bar = _progress(quiet)

    def work():
        done = {f["name"] for f in record["families"]}
        lab = 1 + sum(len(f["special_points"]) for f in record["families"])
        for spec in cfg.families:
            if spec.name in done:
                continue
            bar.set_description(spec.name)
            fam = family_of(cfg, spec, lambda *_: bar.update())
            rows = family_rows(fam)
            labels = family_labels(fam, rows, lab)
            lab += len(labels)
            folder.write_text(spec.name, ".csv", csv_text(rows))
            append_family_h5(h5, fam, cfg.system, cfg.system_ref, rows,
                             str(Path(cfg.file).resolve().parent))
            record["families"].append(family_record(fam, f"{spec.name}.csv", rows, labels))
            _status(folder, record, "running", wall_time=time.perf_counter() - t0)
        bar.close()
        from .plot_family import plot_families
        plot_families(record, folder.path, folder.file(cfg.problem, ".png"),
                      cfg.title or cfg.problem)
        record["figure"] = f"{cfg.problem}.png"
    try:
        _guarded(folder, record, work)
    finally:
        bar.close()
    record["order"] = [s.name for s in cfg.families]
    record["families"].sort(key=lambda f: record["order"].index(f["name"]))
    _status(folder, record, "complete", wall_time=time.perf_counter() - t0)
    return record


def _finished_families(cfg: RunConfig, folder: OutputFolder, h5) -> list:
    """Families an interrupted or failed run of this problem had written completely."""
    prev = folder.previous or {}
    if prev.get("problem") != cfg.problem or not h5.exists():
        return []
    names = {s.name for s in cfg.families}
    return [f for f in prev.get("families", [])
            if f.get("name") in names and folder.file(f["name"], ".csv").exists()]


def _discover(cfg: RunConfig, rec: _Recorder, bar, progress, workers) -> None:
    from .discover import discover
    bar.set_description("discover")
    found = discover(cfg, progress=progress, workers=workers, on_result=rec.add,
                     done=rec.done)
    rec.record["discovery"] = found.record()
    rec.order(list(cfg.discover.names))


def _progress(quiet: bool):
    from tqdm import tqdm
    return tqdm(total=None, unit="step", file=sys.stderr, delay=1.0, disable=quiet,
                dynamic_ncols=True)
