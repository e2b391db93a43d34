"""YAML-driven continuation runs: ``vdbvp run problems/fig3.yaml``.

A run file (:class:`~vdbvp.app.config.RunConfig`, the YAML is only its front
end) names a system, the fixed parameters, a parameter plane and either seeded
``branches`` (each a :class:`~vdbvp.core.curves.CurveSpec`, continued by
:func:`~vdbvp.core.curves.continue_curve`), ``discover`` (automatic, see
:mod:`vdbvp.app.discover`) or ``orbits`` (figures of single orbits); ``panels``
repeat a plane for several fixed values, a ``sweep`` repeats a discover plane
for each value of one fixed parameter and joins the slices into surfaces
(:mod:`vdbvp.app.surfaces`).

The parallel parts (type-grid rows and walks of a discover plane, panels,
sweep slices) are tasks of an :class:`~vdbvp.app.engine.Engine`: serial, or
Dask. Tasks return data (:class:`~vdbvp.app.curvedata.CurveData`); only this
process writes files, so the results do not depend on the engine.

The output folder is checked and locked before any work
(:class:`~vdbvp.app.outdir.OutputFolder`); run.json carries ``status``
(running, complete, interrupted, failed) in every write, and each finished
curve is on disk (CSV, HDF5 group, run.json entry) before the next starts, so
``--resume`` finishes an interrupted or failed run from what it had.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.curves import CurveKind, CurveSpec, continue_curve, default_output
from ..core.simulate import periodic_orbit
from ..errors import VdbvpError
from .config import RunConfig, load_run
from .curvedata import CurveData, append_h5_image, curve_data
from .engine import Engine, SerialEngine
from .outdir import OutputFolder, check_path, remove_results
from .outputs import csv_text, read_rows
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


def run_file(path, out_dir=None, quiet: bool = False, engine: Engine | None = None,
             force: bool = False, resume: bool = False, formats: tuple = ("png",)) -> dict:
    """Run a file into ``out_dir`` (default ``runs/<problem>``); see the module docstring.
    ``engine`` runs the parallel parts (default: serial); the caller closes it. Figures
    are written in each of ``formats`` (png, pdf, svg)."""
    cfg = load_run(path)
    png_only = "optimize" if cfg.optimize else "families" if cfg.families else \
        "sweep" if cfg.sweep else None
    if png_only and set(formats) != {"png"}:
        raise RunError(f"{cfg.file}: a {png_only} run draws its figures as PNG only, "
                       f"not {', '.join(f for f in formats if f != 'png')}")
    out = check_path(out_dir if out_dir is not None else Path("runs") / cfg.problem)
    engine = engine or SerialEngine()
    with OutputFolder.open(out, force=force, resume=resume) as folder:
        if cfg.optimize:
            return _run_optimize(cfg, folder, quiet, engine)
        if cfg.orbits:
            return _run_orbits(cfg, folder, engine, formats)
        if cfg.families:
            return _run_families(cfg, folder, quiet, engine)
        if cfg.panels:
            return _run_panels(cfg, folder, quiet, engine, formats)
        if cfg.sweep:
            return _run_sweep(cfg, folder, quiet, engine)
        return _run_plane(cfg, folder, quiet, engine, formats)


def _header(cfg: RunConfig, engine: Engine) -> dict:
    return {"problem": cfg.problem, "title": cfg.title, "file": cfg.file,
            "system": cfg.system_ref, "versions": versions(), "engine": engine.describe(),
            "status": "running"}


def _guarded(folder: OutputFolder, record: dict, work):
    """Run ``work()``; on Ctrl-C or an error, run.json says so before it propagates."""
    try:
        return work()
    except BaseException as exc:
        _stopped(folder, record, exc)
        raise


def _stopped(folder: OutputFolder, record: dict, exc: BaseException) -> None:
    """run.json says that the run stopped: interrupted (Ctrl-C) or failed (an error)."""
    if isinstance(exc, KeyboardInterrupt):
        _status(folder, record, "interrupted")
    elif isinstance(exc, Exception):
        _status(folder, record, "failed", error=str(exc).splitlines()[0] if str(exc) else
                type(exc).__name__)


def _status(folder: OutputFolder, record: dict, status: str, **fields) -> None:
    record.update(fields, status=status)
    folder.write_json("run", record)


# ------------------------------------------------------- a plane as a task
@dataclass(frozen=True)
class PlaneJob:
    """A plane to compute in a worker: the run (portable) and the curves it already
    has ({name: (x, y)}, from a resumed run)."""

    cfg: RunConfig
    done: dict


@dataclass
class PlaneResult:
    curves: list                 # CurveData, in the order found
    discovery: object            # a Discovery, or None for seeded branches
    seconds: float


def plane_task(job: PlaneJob) -> PlaneResult:
    """A task: every curve of a plane (its own grids and walks serial), as data."""
    cfg = job.cfg.resolved()
    t0 = time.perf_counter()
    if cfg.discover:
        from .discover import discover
        found = discover(cfg, done=job.done)
        return PlaneResult(found.curves, found, time.perf_counter() - t0)
    curves = [_seeded(cfg, br) for br in cfg.branches if br.name not in job.done]
    return PlaneResult(curves, None, time.perf_counter() - t0)


def _seeded(cfg: RunConfig, br, progress=None) -> CurveData:
    curve = continue_curve(cfg.system, branch_spec(cfg, br), cfg.numerics, progress)
    curve.name, curve.label_at = br.name, br.label_at
    return curve_data(curve)


def _finish_plane(cfg: RunConfig, rec: "_Recorder", result: PlaneResult, **fields) -> dict:
    """Write a computed plane: its curves, discovery record, figure; status complete."""
    for c in result.curves:
        rec.add(c)
    if result.discovery is not None:
        rec.record["discovery"] = result.discovery.record()
        rec.order(list(cfg.discover.names))
    rec.record.update(fields, task_time=result.seconds)
    _plot_plane(cfg, rec)
    rec.write("complete")
    return rec.record


def _plot_plane(cfg: RunConfig, rec: "_Recorder") -> None:
    from .plot import plot_plane, region_samples
    if not cfg.discover:        # no type grid: classify a few points per region
        drift = all(br.kind == CurveKind.ZERO_DRIFT.value for br in cfg.branches)
        rec.record["region_samples"] = region_samples(
            rec.record, rec.folder.path, cfg.system,
            default_output(cfg.system) if drift else None)
    fig = plot_plane(rec.record, rec.folder.path, rec.folder.file(cfg.problem, ".png"),
                     rec.formats)
    rec.record.update(figure=f"{cfg.problem}.png", figures=[f.name for f in fig.files],
                      figure_notes=fig.notes())


class PanelRun:
    """A panels run into an open folder, in two halves with the tasks between them:
    ``jobs`` (:class:`PlaneJob`, tasks of :func:`plane_task`, named ``names``) are the
    panels still to compute, each written by :meth:`arrived` as it comes (in any
    order), then :meth:`finish` draws the figure of all panels. ``run_file`` runs the
    jobs alone; ``vdbvp reproduce`` runs them among the tasks of other files."""

    def __init__(self, cfg: RunConfig, folder: OutputFolder, engine: Engine, formats):
        self.cfg, self.folder, self.engine, self.formats = cfg, folder, engine, formats
        self.t0 = time.perf_counter()
        self.record = {**_header(cfg, engine), "panels": [
            {"name": p.name, "dir": p.name, "fixed": p.full_fixed} for p in cfg.panels]}
        _status(folder, self.record, "running")
        self.cfgs, self.subs, self.records = [], [], [None] * len(cfg.panels)
        self.jobs, self.names, self._todo = [], [], []     # filled by start()

    def start(self) -> None:
        """The panels' folders; a resumed run keeps its complete panels, the others
        become ``jobs``."""
        cfg, folder = self.cfg, self.folder
        self.cfgs = [cfg.for_panel(p) for p in cfg.panels]
        self.subs = [folder.sub(p.name) for p in cfg.panels]
        for i, sub in enumerate(self.subs):
            if (sub.previous or {}).get("status") == "complete" and folder.previous:
                self.records[i] = sub.previous                   # resumed: keep it
            else:
                self._todo.append((i, _Recorder(self.cfgs[i], sub, self.engine,
                                                self.formats)))
        self.jobs = [PlaneJob(self.cfgs[i].portable(), rec.done) for i, rec in self._todo]
        self.names = [f"panel {cfg.panels[i].name}" for i, _ in self._todo]

    def arrived(self, k: int, result: PlaneResult) -> None:
        """Write job ``k``'s panel (its folder's curves, figure, run.json)."""
        i, rec = self._todo[k]
        self.records[i] = _finish_plane(self.cfgs[i], rec, result)

    def finish(self) -> dict:
        """The figure of all panels; status complete."""
        from .plot import plot_panels
        missing = [p.name for p, r in zip(self.cfg.panels, self.records) if r is None]
        if missing:
            raise RunError(f"{self.cfg.file}: panels {', '.join(missing)} were not computed")
        fig = plot_panels(self.records, [s.path for s in self.subs],
                          self.folder.file(self.cfg.problem, ".png"),
                          self.cfg.title or self.cfg.problem, self.formats)
        self.record.update(figures=[f.name for f in fig.files], figure_notes=fig.notes())
        self.record.update(figure=f"{self.cfg.problem}.png",
                           wall_time=time.perf_counter() - self.t0)
        _status(self.folder, self.record, "complete")
        return {**self.record, "panel_records": self.records}

    def stopped(self, exc: BaseException) -> None:
        """run.json says that the run stopped, unless it is complete."""
        if self.record["status"] != "complete":
            _stopped(self.folder, self.record, exc)


def _run_panels(cfg: RunConfig, folder: OutputFolder, quiet: bool, engine: Engine,
                formats) -> dict:
    """The panels are tasks of the engine; each is written here as it arrives."""
    run = PanelRun(cfg, folder, engine, formats)
    bar = _progress(quiet)

    def arrived(k, result):
        run.arrived(k, result)
        bar.update()

    def work():
        run.start()
        engine.map(plane_task, run.jobs, run.names, arrived)
        return run.finish()
    try:
        return _guarded(folder, run.record, work)
    finally:
        bar.close()


# ------------------------------------------------------------------ sweeps
def _run_sweep(cfg: RunConfig, folder: OutputFolder, quiet: bool, engine: Engine) -> dict:
    """A discover plane per swept value (a slice, a task of the engine), written in
    order as the slices arrive, then joined into surfaces (see vdbvp.app.surfaces)."""
    t0 = time.perf_counter()
    sw = cfg.sweep
    slices = [cfg.for_slice(i) for i in range(len(sw.values))]
    record = {**_header(cfg, engine), "sweep": {"parameter": sw.parameter,
                                                "values": list(sw.values)},
              "plane": {a: {"name": ax.name, "min": ax.min, "max": ax.max}
                        for a, ax in (("x", cfg.plane.x), ("y", cfg.plane.y))},
              "fixed": dict(cfg.fixed),
              "slices": [{"name": cfg.slice_name(i), "dir": cfg.slice_name(i), "value": v}
                         for i, v in enumerate(sw.values)]}
    _status(folder, record, "running")
    bar = _progress(quiet)

    def work():
        writer = _SliceWriter(cfg, folder, slices, engine)
        todo = list(range(writer.next, len(slices)))

        def arrived(k, result):
            writer.arrived(todo[k], result)
            bar.update()
        engine.map(plane_task, [PlaneJob(slices[i].portable(), {}) for i in todo],
                   [f"slice {cfg.slice_name(i)} ({sw.parameter} = {sw.values[i]:.6g})"
                    for i in todo], arrived)
        record.update(_join_sweep(cfg, folder))
    try:
        _guarded(folder, record, work)
    finally:
        bar.close()
    record["wall_time"] = time.perf_counter() - t0
    _status(folder, record, "complete")
    return record


class _SliceWriter:
    """Writes the slices in order as they arrive (any order), each slice's curves
    named after the previous slice's (surfaces.match_names); a resumed sweep keeps
    its complete first slices."""

    def __init__(self, cfg: RunConfig, folder: OutputFolder, slices: list, engine: Engine):
        from .discover import PlaneGeometry
        self.cfg, self.folder, self.slices, self.engine = cfg, folder, slices, engine
        self.geometry = PlaneGeometry(cfg.plane, cfg.system)
        self.used, self.previous, self.pending, self.next = set(), [], {}, 0
        while self.next < len(slices) and self._complete(self.next):
            self._remember(self.next)
            self.next += 1

    def _complete(self, i: int) -> bool:
        prev = self.folder.sub(self.cfg.slice_name(i)).previous or {}
        sw = self.cfg.sweep
        return bool(self.folder.previous) and prev.get("status") == "complete" \
            and prev.get("fixed", {}).get(sw.parameter) == sw.values[i]

    def _remember(self, i: int) -> None:
        from .surfaces import read_slice
        xn, yn = self.cfg.plane.names
        self.previous = [(c.name, c.kind, c.xy(xn, yn))
                         for c in read_slice(self.folder.path / self.cfg.slice_name(i))]
        self.used.update(c[0] for c in self.previous)

    def arrived(self, i: int, result: PlaneResult) -> None:
        self.pending[i] = result
        while self.next in self.pending:
            self._write(self.next, self.pending.pop(self.next))
            self.next += 1

    def _write(self, i: int, result: PlaneResult) -> None:
        from .discover import PREFIX
        from .surfaces import match_names
        xn, yn = self.cfg.plane.names
        current = [(c.name, c.kind.value, (np.array([r[xn] for r in c.rows]),
                                           np.array([r[yn] for r in c.rows])))
                   for c in result.curves]
        names = match_names(self.geometry, self.previous, current, self.used,
                            lambda kind: PREFIX.get(CurveKind(kind), "c"))
        sub = self.folder.sub(self.cfg.slice_name(i))
        remove_results(sub.path)             # what an interrupted run left of this slice
        sub.previous = None
        rec = _Recorder(self.slices[i], sub, self.engine)
        _finish_plane(self.slices[i], rec, _renamed(result, names),
                      renamed={k: v for k, v in names.items() if k != v})
        self._remember(i)


def _renamed(result: PlaneResult, names: dict) -> PlaneResult:
    import dataclasses
    curves = [c.renamed(names[c.name], names.get(c.record.get("switched_from")))
              for c in result.curves]
    found = result.discovery
    if found is not None:
        found = dataclasses.replace(found, curves=curves, separation={
            names.get(k, k): v for k, v in found.separation.items()})
    return PlaneResult(curves, found, result.seconds)


def _join_sweep(cfg: RunConfig, folder: OutputFolder) -> dict:
    """Surfaces and codimension-two curves from the slices on disk: CSV files, the
    HDF5 file and the figures; their run.json entries."""
    from .discover import PlaneGeometry
    from .plot import plot_sweep
    from .surfaces import (codim2_name, join_points, join_surfaces, point_rows, read_slice,
                           slice_points, write_h5)
    sw, system = cfg.sweep, cfg.system
    geometry = PlaneGeometry(cfg.plane, system)
    per_slice = [read_slice(folder.path / cfg.slice_name(i)) for i in range(len(sw.values))]
    surfaces = join_surfaces(per_slice)
    chains = join_points(geometry, [slice_points(geometry, c, i, system.parameter_names)
                                    for i, c in enumerate(per_slice)])
    for s in surfaces:
        folder.write_text(f"surface-{s.name}", ".csv", csv_text(s.rows()))
    for k, chain in enumerate(chains):
        folder.write_text(codim2_name(k), ".csv",
                          csv_text(point_rows(chain, system.parameter_names)))
    write_h5(folder.file(cfg.problem, ".h5"), surfaces, chains, system, cfg.system_ref,
             sw.parameter, sw.values)
    plot_sweep(cfg, per_slice, surfaces, chains, folder.file(cfg.problem, ".png"),
               folder.file(f"{cfg.problem}-3d", ".png"))
    return {"surfaces": [{"name": s.name, "kind": s.kind, "csv": f"surface-{s.name}.csv",
                          "slices": [i + 1 for i, _ in s.parts],
                          "points": sum(len(r) for _, r in s.parts)} for s in surfaces],
            "codim2": [{"name": codim2_name(k), "csv": f"{codim2_name(k)}.csv",
                        "slices": [p.slice + 1 for p in ch],
                        "types": sorted({t for p in ch for t in p.types})}
                       for k, ch in enumerate(chains)],
            "figure": f"{cfg.problem}.png", "figure_3d": f"{cfg.problem}-3d.png"}


def _run_orbits(cfg: RunConfig, folder: OutputFolder, engine: Engine, formats) -> dict:
    """Orbit figures (Figs. 2, 4, 9): each orbit by simulation, re-solved by collocation."""
    from ..core.bvp import solve_orbit
    from .plot import plot_orbit, plot_orbit_grid
    t0 = time.perf_counter()
    record = {**_header(cfg, engine), "orbits": []}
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


def _run_optimize(cfg: RunConfig, folder: OutputFolder, quiet: bool, engine: Engine) -> dict:
    """Optima of named outputs over two parameters (vdbvp.core.optimize), each started
    from the best simulated orbit of the figure's grid; the figure: the simulated
    objective over their plane with the optima marked."""
    from ..core.optimize import OptimizeSettings, check_box, optimize, scan_grid
    from .plot_optimum import plot_optimum
    spec, t0 = cfg.optimize, time.perf_counter()
    numerics = OptimizeSettings(collocation=cfg.collocation, **(
        {"start_grid": spec.start_grid} if spec.start_grid else {}))
    record = {**_header(cfg, engine), "optimize": {"over": spec.over, "fixed": spec.fixed,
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

    def __init__(self, cfg: RunConfig, folder: OutputFolder, engine: Engine,
                 formats: tuple = ("png",)):
        self.cfg, self.folder, self.formats = cfg, folder, formats
        self.next_lab, self.t0 = 1, time.perf_counter()
        self.h5 = folder.file(cfg.problem, ".h5")
        n = cfg.numerics
        self.record = {
            **_header(cfg, engine), "plane": {a: {"name": ax.name, "min": ax.min, "max": ax.max}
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
            rows = read_rows(path)
            xs, ys = (np.array([r[ax] for r in rows], float) for ax in self.cfg.plane.names)
            done[b["name"]] = (xs, ys)
            self.record["branches"].append(b)
            self.next_lab += len(b.get("special_points", []))
        return done

    def add(self, data: CurveData) -> None:
        rec = data.numbered(self.next_lab)
        self.next_lab += len(data.specials)
        self.folder.write_text(data.name, ".csv", csv_text(data.rows))
        append_h5_image(self.h5, data, self.cfg.system, self.cfg.system_ref, self.cfg.base_dir)
        self.record["branches"].append(rec)
        self.write()

    def order(self, names: list) -> None:
        """Named curves first, in the given order (the paper's), then the others."""
        rank = {n: i for i, n in enumerate(names)}
        self.record["branches"].sort(key=lambda b: rank.get(b["name"], len(names)))

    def write(self, status: str | None = None, **fields) -> None:
        self.record["wall_time"] = time.perf_counter() - self.t0
        _status(self.folder, self.record, status or self.record["status"], **fields)


def _run_plane(cfg: RunConfig, folder: OutputFolder, quiet: bool, engine: Engine,
               formats: tuple = ("png",)) -> dict:
    """One plane, written curve by curve (a discover plane's grids and walks are
    tasks of the engine; seeded branches are continued here, one after the other)."""
    rec = _Recorder(cfg, folder, engine, formats)
    bar = _progress(quiet)

    def work():
        if cfg.discover:
            _discover(cfg, rec, bar, engine)
        else:
            for br in cfg.branches:
                if br.name in rec.done:
                    continue
                bar.set_description(br.name)
                rec.add(_seeded(cfg, br, lambda *_: bar.update()))
        bar.close()
        _plot_plane(cfg, rec)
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


def _run_families(cfg: RunConfig, folder: OutputFolder, quiet: bool, engine: Engine) -> dict:
    """Bifurcation diagrams: per family a CSV, an HDF5 group and a run.json entry, written
    as each finishes (``--resume`` keeps the finished ones); one figure at the end."""
    from .outputs import append_family_h5, family_labels, family_record, family_rows
    t0 = time.perf_counter()
    h5 = folder.file(cfg.problem, ".h5")
    record = {**_header(cfg, engine), "fixed": dict(cfg.fixed), "outputs": list(cfg.system.outputs),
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


def _discover(cfg: RunConfig, rec: _Recorder, bar, engine: Engine) -> None:
    from .discover import discover
    bar.set_description("discover")
    found = discover(cfg, engine, on_result=rec.add, done=rec.done, progress=bar.update)
    rec.record["discovery"] = found.record()
    rec.order(list(cfg.discover.names))


def _progress(quiet: bool):
    from tqdm import tqdm
    return tqdm(total=None, unit="step", file=sys.stderr, delay=1.0, disable=quiet,
                dynamic_ncols=True)
