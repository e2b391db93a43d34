"""YAML-driven continuation runs: ``vdbvp run problems/fig3.yaml``.

A run file names a system, the fixed parameters, a parameter plane and either
seeded ``branches`` (each a :class:`~vdbvp.core.curves.CurveSpec`, continued by
:func:`~vdbvp.core.curves.continue_curve`), ``discover`` (automatic, see
:mod:`vdbvp.app.discover`) or ``orbits`` (figures of single orbits); ``panels``
repeat a plane for several fixed values. The YAML is only a front end: it
becomes typed specs and :class:`~vdbvp.core.curves.Numerics` here. Output
(atomic writes, see README): run.json, one CSV per curve, <problem>.h5, the figure.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from ..core.atlas import AtlasOptions
from ..core.collocation import Collocation
from ..core.correctors import corrector
from ..core.curves import CurveKind, CurveSpec, Numerics, continue_curve
from ..core.simulate import periodic_orbit
from ..errors import VdbvpError
from ..io import write_json, write_text
from ..systems import resolve
from .outputs import branch_record, csv_text, rows_of, special_records, write_h5
from .provenance import versions
from .schema import _where, load_run


class RunError(VdbvpError):
    pass


def _check(cfg: dict, system) -> None:
    """Checks the schema cannot express: parameter names and domains."""
    f, lines = cfg["_file"], cfg["_lines"]
    names = system.parameter_names

    def fail(where, msg):
        raise RunError(f"{f}: line {lines.get(where, 1)}: {_where(where) or 'top level'}: {msg}")
    for k in cfg["fixed"]:
        if k not in names:
            fail(("fixed", k), f"unknown parameter {k!r} (parameters: {', '.join(names)})")
    axes = [cfg["plane"][a]["name"] for a in ("x", "y")]
    for a, n in zip(("x", "y"), axes):
        if n not in names:
            fail(("plane", a, "name"), f"unknown parameter {n!r} (parameters: {', '.join(names)})")
        if n in cfg["fixed"]:
            fail(("plane", a, "name"), f"{n} is both fixed and a plane axis")
        if not cfg["plane"][a]["min"] < cfg["plane"][a]["max"]:
            fail(("plane", a), "min must be below max")
    if axes[0] == axes[1]:
        fail(("plane", "y", "name"), "the two plane axes must differ")
    rest = [n for n in names if n not in cfg["fixed"] and n not in axes]
    if rest:
        fail(("fixed",), f"parameter {rest[0]!r} must be fixed or a plane axis")
    if ("branches" in cfg) == ("discover" in cfg):
        fail((), "give only one of 'branches' and 'discover'" if "branches" in cfg else
             "'branches' (seeded curves) or 'discover' (automatic) is required")
    seen = set()
    for i, br in enumerate(cfg.get("branches", [])):
        if br["name"] in seen:
            fail(("branches", i, "name"), f"branch name {br['name']!r} is used twice")
        seen.add(br["name"])
        for k in br["start"]:
            if k not in axes:
                fail(("branches", i, "start", k), f"the start gives plane parameters only "
                     f"({', '.join(axes)}), not {k!r}")
        for ax in axes:
            if ax not in br["start"]:
                fail(("branches", i, "start"), f"the start needs a value for {ax}")
        for k in br.get("user_values", {}):
            if k not in axes and k not in system.outputs:
                fail(("branches", i, "user_values", k), f"user values are for {', '.join(axes)} "
                     f"or an output ({', '.join(system.outputs) or 'none'}), not {k!r}")
        if br["locate"]["parameter"] not in axes:
            fail(("branches", i, "locate", "parameter"), f"locate along a plane parameter "
                 f"({', '.join(axes)}), not {br['locate']['parameter']!r}")
        point = dict(cfg["fixed"], **br["start"])
        for var in system.parameters:
            if not var.domain.contains(point[var.name]):
                key = ("branches", i, "start", var.name) if var.name in br["start"] \
                    else ("fixed", var.name)
                fail(key, f"{var.name} = {point[var.name]:g} is outside its domain {var.domain}")


def numerics_of(cfg: dict) -> Numerics:
    """The run file's collocation and atlas blocks as settings and strategy objects."""
    atlas = dict(cfg.get("atlas", {}))
    try:
        choice = corrector(atlas.pop("corrector", "ipopt"))
        settings = Collocation(**{**{"adapt": False}, **cfg.get("collocation", {})})
        return Numerics(settings, AtlasOptions(**atlas), choice)
    except (TypeError, VdbvpError) as exc:
        raise RunError(f"{cfg['_file']}: {exc}")


def plane_axes(cfg: dict) -> tuple:
    return tuple(cfg["plane"][a]["name"] for a in ("x", "y"))


def plane_bounds(cfg: dict) -> dict:
    return {cfg["plane"][a]["name"]: (cfg["plane"][a]["min"], cfg["plane"][a]["max"])
            for a in ("x", "y")}


def branch_spec(cfg: dict, br: dict) -> CurveSpec:
    """A seeded branch of the run file as a CurveSpec."""
    return CurveSpec(start=dict(cfg["fixed"], **br["start"]), plane=plane_axes(cfg),
                     locate=br["locate"]["parameter"],
                     direction=1 if br["locate"]["direction"] == "up" else -1,
                     kind=CurveKind(br["kind"]), boxes=plane_bounds(cfg),
                     user_values=br.get("user_values", {}),
                     stop_on_inadmissible=br.get("on_inadmissible", "stop") == "stop",
                     max_steps=br.get("max_steps"))


def run_file(path, out_dir=None, quiet: bool = False, workers: int = 1) -> dict:
    """Run a file; a file with ``panels`` runs once per panel into ``<out>/<panel>/``
    and draws them side by side in ``<out>/<problem>.png``."""
    cfg = load_run(path)
    system = resolve(cfg.get("system", "vds"))
    out = Path(out_dir or Path("runs") / cfg["problem"])
    if "orbits" in cfg:
        return _run_orbits(cfg, system, out)
    if "panels" in cfg:
        return _run_panels(cfg, system, out, quiet, workers)
    _check(cfg, system)
    return _run_plane(cfg, system, out, quiet, workers)


def _run_panels(cfg: dict, system, out: Path, quiet: bool, workers: int) -> dict:
    panel_cfgs = []
    for i, panel in enumerate(cfg["panels"]):
        pc = {k: v for k, v in cfg.items() if k != "panels"}
        pc["fixed"] = dict(cfg["fixed"], **panel["fixed"])
        pc["problem"] = f"{cfg['problem']}-{panel['name']}"
        pc["title"] = panel.get("title", f"({panel['name']})")
        pc["_lines"] = {**cfg["_lines"], **{("fixed", k): cfg["_lines"].get(
            ("panels", i, "fixed", k), 1) for k in panel["fixed"]}}
        _check(pc, system)
        panel_cfgs.append((panel["name"], pc))
    t0 = time.perf_counter()
    records = [_run_plane(pc, system, out / name, quiet, workers) for name, pc in panel_cfgs]
    from .plot import plot_panels
    plot_panels(records, [out / name for name, _ in panel_cfgs], out / f"{cfg['problem']}.png",
                cfg.get("title", cfg["problem"]))
    record = {"problem": cfg["problem"], "title": cfg.get("title", ""), "file": cfg["_file"],
              "system": cfg.get("system", "vds"), "versions": versions(), "status": "complete",
              "panels": [{"name": name, "dir": name, "fixed": pc["fixed"]}
                         for name, pc in panel_cfgs],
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
        params = {k: o[k] for k in system.parameter_names if k in o}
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
                               "outputs": col.outputs,
                               "error_estimate": col.info.get("error_estimate")},
               "figure": f"{name}.png"}
        write_json(out / f"{name}.json", rec)
        items.append((rec, sim, o))
    plot_orbit_grid([(sim, o.get("periods"), o.get("title") or o["name"]) for _, sim, o in items],
                    out / f"{cfg['problem']}.png", cfg.get("title", cfg["problem"]))
    record = {"problem": cfg["problem"], "title": cfg.get("title", ""), "file": cfg["_file"],
              "system": cfg.get("system", "vds"), "versions": versions(), "status": "complete",
              "orbits": [r for r, _, _ in items],
              "figure": f"{cfg['problem']}.png", "wall_time": time.perf_counter() - t0}
    write_json(out / "run.json", record)
    return record


class _Recorder:
    """What a plane run has finished, written after each curve (atomic files)."""

    def __init__(self, cfg: dict, system, numerics: Numerics, out: Path):
        self.cfg, self.system, self.out = cfg, system, out
        self.curves, self.next_lab, self.t0 = [], 1, time.perf_counter()
        self.h5 = out / f"{cfg['problem']}.h5"
        self.record = {
            "problem": cfg["problem"], "title": cfg.get("title", ""), "file": cfg["_file"],
            "system": cfg.get("system", "vds"), "versions": versions(), "status": "running",
            "plane": {a: cfg["plane"][a] for a in ("x", "y")}, "fixed": cfg["fixed"],
            "outputs": list(system.outputs), "collocation": numerics.collocation.__dict__,
            "atlas": {**numerics.atlas.__dict__, "corrector": numerics.corrector.name},
            "branches": []}
        out.mkdir(parents=True, exist_ok=True)
        self.write()

    def add(self, curve) -> None:
        rows = rows_of(curve)
        labels = special_records(curve, rows, self.next_lab)
        self.next_lab += len(labels)
        csv_name = f"{curve.name}.csv"
        write_text(self.out / csv_name, csv_text(rows))
        rec = branch_record(curve, csv_name, rows, labels)
        rec["label_at"] = getattr(curve, "label_at", None)
        self.curves.append(curve)
        self.record["branches"].append(rec)
        write_h5(self.h5, self.curves, self.system, self.record["system"])
        self.write()

    def order(self, names: list) -> None:
        """Named curves first, in the given order (the paper's), then the others."""
        rank = {n: i for i, n in enumerate(names)}
        self.record["branches"].sort(key=lambda b: rank.get(b["name"], len(names)))
        self.curves.sort(key=lambda c: rank.get(c.name, len(names)))
        if self.curves:
            write_h5(self.h5, self.curves, self.system, self.record["system"])

    def write(self, status: str | None = None) -> None:
        if status:
            self.record["status"] = status
        self.record["wall_time"] = time.perf_counter() - self.t0
        write_json(self.out / "run.json", self.record)


def _run_plane(cfg: dict, system, out: Path, quiet: bool, workers: int) -> dict:
    numerics = numerics_of(cfg)
    rec = _Recorder(cfg, system, numerics, out)
    bar = _progress(quiet)
    progress = lambda *_: bar.update()  # noqa: E731
    try:
        if "discover" in cfg:
            _discover(cfg, system, numerics, rec, bar, progress, workers)
        else:
            for br in cfg["branches"]:
                bar.set_description(br["name"])
                curve = continue_curve(system, branch_spec(cfg, br), numerics, progress)
                curve.name, curve.label_at = br["name"], br.get("label")
                rec.add(curve)
        bar.close()
        from .plot import plot_plane
        plot_plane(rec.record, out, out / f"{cfg['problem']}.png")
        rec.record["figure"] = f"{cfg['problem']}.png"
    except KeyboardInterrupt:
        bar.close()
        rec.write("interrupted")
        raise
    except Exception:
        bar.close()
        rec.write("failed")
        raise
    rec.write("complete")
    return rec.record


def _discover(cfg, system, numerics, rec: _Recorder, bar, progress, workers) -> None:
    from .discover import discover
    bar.set_description("discover")
    found = discover(cfg, system, numerics, progress=progress, workers=workers,
                     on_result=rec.add)
    rec.record["discovery"] = found.record()
    rec.order(list(cfg["discover"].get("names", {})))


def _progress(quiet: bool):
    from tqdm import tqdm
    return tqdm(total=None, unit="step", file=sys.stderr, delay=1.0, disable=quiet,
                dynamic_ncols=True)
