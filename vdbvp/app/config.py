"""A run as typed, checked objects: :func:`load_run` -> :class:`RunConfig`.

YAML is only a front end: ``schema.read_yaml`` reads the file safely,
``schema.run_schema`` (built from the chosen system's parameters) checks its
shape, and this module evaluates the numbers and checks what a schema cannot
say (domains, the plane box, which parameter is fixed or free, sizes). Every
refusal is one line naming file, line and key (:meth:`RunConfig.where`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from fractions import Fraction
from functools import lru_cache
from pathlib import Path

from ..core.atlas import AtlasOptions
from ..core.collocation import Collocation
from ..core.model import HybridSystem, Periodic
from ..errors import VdbvpError
from ..expressions import ExpressionError, Number, parse_number
from ..io import BadName, check_name
from ..systems import SystemRefError, resolve
from .schema import MAX_NTST, Document, RunFileError, read_yaml, run_schema, validate

DEFAULT_SYSTEM = "vds"
MAX_GRID_CELLS = 10_000            # simulations of the discovery grid
MAX_VERIFY_CELLS = 40_000          # and of its verification grid


@dataclass(frozen=True)
class Axis:
    name: str
    min: float
    max: float


@dataclass(frozen=True)
class Plane:
    x: Axis
    y: Axis

    @property
    def names(self) -> tuple:
        return self.x.name, self.y.name


@dataclass(frozen=True)
class BranchSpec:
    name: str
    kind: str
    start: dict                        # plane parameter -> value
    locate_parameter: str
    locate_direction: str              # "up" or "down"
    max_steps: int | None = None
    user_values: dict = field(default_factory=dict)   # name -> tuple of values
    on_inadmissible: str = "stop"
    label_at: tuple | None = None      # (x, y) of the curve's label in the figure


@dataclass(frozen=True)
class DiscoverOptions:
    grid: tuple                        # (nx, ny)
    verify: tuple | None = None
    max_steps: int | None = None
    kind: str = "sliding"
    names: dict = field(default_factory=dict)         # curve name -> (x, y) on it


@dataclass(frozen=True)
class OrbitSpec:
    name: str
    params: dict
    title: str = ""
    periods: int | None = None


@dataclass(frozen=True)
class FamilySpec:
    """A one-parameter family: every parameter's start value (``fixed`` and the
    family's own ``start``), the parameter it varies in and its box."""

    name: str
    parameter: str
    start: dict                        # every parameter -> value
    box: tuple                         # (lo, hi) of the parameter
    direction: object = "both"         # +1, -1 or "both"
    max_steps: int | None = None
    max_switches: int = 15


@dataclass(frozen=True)
class Panel:
    name: str
    title: str
    fixed: dict                        # the panel's own values
    full_fixed: dict                   # the run's fixed values with the panel's on top


@dataclass(frozen=True)
class OptimizeSpec:
    """An ``optimize`` block: the (sense, output) pairs asked for, the box of the two
    free parameters, the fixed values, the figure's grid (it also gives the start)."""

    senses: tuple                      # (("maximize", "mean_velocity"), ...)
    over: dict                         # parameter -> (lo, hi)
    fixed: dict
    grid: tuple = (24, 11)
    start_grid: tuple | None = None


@dataclass(frozen=True)
class Sweep:
    """The plane is run for each value of a fixed parameter (a slice each)."""

    parameter: str
    values: tuple                      # strictly increasing, inside the domain


@dataclass(frozen=True)
class RunConfig:
    file: str
    problem: str
    title: str
    system_ref: str
    system: HybridSystem = field(repr=False)
    fixed: dict = field(default_factory=dict)
    plane: Plane | None = None
    collocation: Collocation = field(default_factory=Collocation)
    atlas: AtlasOptions = field(default_factory=AtlasOptions)
    corrector: str = "ipopt"
    branches: tuple = ()
    discover: DiscoverOptions | None = None
    orbits: tuple = ()
    panels: tuple = ()
    optimize: OptimizeSpec | None = None
    families: tuple = ()
    sweep: Sweep | None = None
    doc: Document | None = field(default=None, repr=False, compare=False)

    def where(self, key_path=()) -> str:
        """``file: line N: key`` of a key path such as ``("branches", 0, "start")``."""
        return self.doc.where(tuple(key_path)) if self.doc else f"{self.file}: {key_path}"

    def line(self, key_path=()) -> int:
        return self.doc.line(tuple(key_path)) if self.doc else 1

    def for_panel(self, panel: Panel) -> "RunConfig":
        """The one-plane run of a panel: its own problem name, title and fixed values."""
        return dataclasses.replace(self, problem=f"{self.problem}-{panel.name}",
                                   title=panel.title, fixed=dict(panel.full_fixed), panels=())

    def for_slice(self, i: int) -> "RunConfig":
        """The one-plane run of slice ``i`` of the sweep."""
        sw = self.sweep
        v = sw.values[i]
        return dataclasses.replace(self, problem=f"{self.problem}-{self.slice_name(i)}",
                                   fixed={**self.fixed, sw.parameter: v}, sweep=None)

    def slice_name(self, i: int) -> str:
        return f"{self.sweep.parameter}-{i + 1:02d}"

    @property
    def base_dir(self) -> str:
        """The run file's folder: where an import-path system is found."""
        return str(Path(self.file).resolve().parent)

    def portable(self) -> "RunConfig":
        """This run without the system object and the YAML document (both are rebuilt
        or not needed in a worker process): what a task is given."""
        return dataclasses.replace(self, system=None, doc=None)

    def resolved(self) -> "RunConfig":
        """A portable run with its system again, resolved from the reference (once per
        process)."""
        if self.system is not None:
            return self
        return dataclasses.replace(self, system=system_of(self.system_ref, self.base_dir))

    @property
    def numerics(self):
        """The collocation and atlas blocks as settings and strategy objects."""
        from ..core.correctors import corrector
        from ..core.curves import Numerics
        return Numerics(self.collocation, self.atlas, corrector(self.corrector))


@lru_cache(maxsize=8)
def system_of(ref: str, base_dir: str) -> HybridSystem:
    """The system a reference names, resolved once per process (worker processes
    resolve it from the reference: a CasADi object is never sent)."""
    return resolve(ref, base_dir=base_dir)


# --------------------------------------------------------------------- loading
def load_run(path: str | Path) -> RunConfig:
    """Read and check a run file; raise a one-line VdbvpError naming file, key and line."""
    doc = read_yaml(path)
    if not isinstance(doc.data, dict):
        raise RunFileError(f"{path}: a run file is a mapping with keys problem, fixed, plane, "
                           "branches (or discover, or orbits)")
    ref = doc.data.get("system", DEFAULT_SYSTEM)
    if not isinstance(ref, str):
        doc.fail(("system",), f"{ref!r} is not a system name or import path")
    try:
        system = resolve(ref, base_dir=Path(path).resolve().parent)
    except SystemRefError as exc:
        doc.fail(("system",) if "system" in doc.data else (), str(exc))
    validate(doc, run_schema(system.parameter_names))
    return _Builder(doc, ref, system).build()


class _Builder:
    """Turns a schema-valid document into a RunConfig, checking as it goes."""

    def __init__(self, doc: Document, ref: str, system: HybridSystem):
        self.doc, self.ref, self.system, self.data = doc, ref, system, doc.data
        self.vars = {v.name: v for v in system.parameters}

    def fail(self, path, message):
        self.doc.fail(tuple(path), message)

    def name(self, path, value, what="name") -> str:
        try:
            return check_name(value, what)
        except BadName as exc:
            self.fail(path, str(exc))

    def number(self, path, value) -> float:
        try:
            return parse_number(value).value
        except ExpressionError as exc:
            self.fail(path, str(exc))

    def param(self, path, name, value) -> float:
        """A parameter value (given, or a Number): whole periods dropped exactly, inside
        its domain."""
        try:
            num = value if isinstance(value, Number) else parse_number(value)
        except ExpressionError as exc:
            self.fail(path, str(exc))
        dom = self.vars[name].domain
        x = num.reduced(dom.period) if isinstance(dom, Periodic) else num.value
        if not dom.contains(x):
            self.fail(path, f"{name} = {x:g} is outside its domain {dom}")
        if isinstance(dom, Periodic):
            try:
                dom.wrap(x)                     # refuses an angle too large to mean anything
            except VdbvpError as exc:
                self.fail(path, str(exc))
        return x

    def params(self, path, mapping) -> dict:
        return {k: self.param(tuple(path) + (k,), k, v) for k, v in mapping.items()}

    # ---- the blocks of a run file
    def build(self) -> RunConfig:
        d = self.data
        problem = self.name(("problem",), d["problem"], "problem name")
        common = dict(file=self.doc.file, problem=problem, title=d.get("title", ""),
                      system_ref=self.ref, system=self.system, doc=self.doc,
                      collocation=self.collocation(), atlas=self.atlas(),
                      corrector=d.get("atlas", {}).get("corrector", "ipopt"))
        if "orbits" in d:
            for key in ("fixed", "plane", "branches", "discover", "panels", "families",
                        "sweep"):
                if key in d:
                    self.fail((key,), f"a run with 'orbits' gives each orbit's parameters; "
                              f"remove {key!r} (or the orbits)")
            return RunConfig(**common, orbits=self.orbits())
        if "optimize" in d:
            return RunConfig(**common, optimize=self.optimize())
        if "families" in d:
            for key in ("plane", "branches", "discover", "panels", "sweep"):
                if key in d:
                    self.fail((key,), f"a run with 'families' has no {key!r}: each family "
                              "varies one parameter from its start; remove one of them")
            fixed = self.params(("fixed",), d.get("fixed", {}))
            return RunConfig(**common, fixed=fixed, families=self.families(fixed))
        for key in ("fixed", "plane"):
            if key not in d:
                self.fail((), f"'{key}' is required (or give orbits)")
        if ("branches" in d) == ("discover" in d):
            self.fail((), "give only one of 'branches' and 'discover'" if "branches" in d else
                      "'branches' (seeded curves) or 'discover' (automatic) is required")
        fixed = self.params(("fixed",), d["fixed"])
        plane = self.plane()
        panels = self.panels(problem, fixed, plane)
        sweep = self.sweep(problem, fixed, plane)
        if not panels:
            swept = {sweep.parameter: sweep.values[0]} if sweep else {}
            self.free_and_fixed({**fixed, **swept}, plane, ("fixed",))
        for i, p in enumerate(panels):
            self.free_and_fixed(p.full_fixed, plane, ("panels", i, "fixed"))
        return RunConfig(**common, fixed=fixed, plane=plane, panels=panels, sweep=sweep,
                         branches=self.branches(plane),
                         discover=self.discover_options(plane))

    def sweep(self, problem: str, fixed: dict, plane: Plane) -> Sweep | None:
        raw = self.data.get("sweep")
        if raw is None:
            return None
        for key, why in (("panels", "panels and a sweep do not mix; make the panels "
                          "separate runs"), ("branches", "a sweep runs a discover plane for "
                                         "each value; use discover instead of branches")):
            if key in self.data:
                self.fail(("sweep",), why)
        if "discover" not in self.data:
            self.fail(("sweep",), "a sweep runs a discover plane for each value; add a "
                      "discover block")
        (name, spec), = raw.items()             # the schema allows exactly one parameter
        at = ("sweep", name)
        if name in plane.names:
            rest = [n for n in self.vars if n not in plane.names]
            self.fail(at, f"{name} is a parameter of the plane; sweep a parameter that is "
                      f"fixed in the plane ({', '.join(rest)})")
        if name in fixed:
            self.fail(("fixed", name), f"{name} is swept; remove it from fixed")
        values = self.sweep_values(at, name, spec)
        self.name(at, f"{problem}-{name}-{len(values):02d}", "problem-slice name")
        return Sweep(name, values)

    def steps(self, at, spec) -> list:
        """``num`` evenly spaced Numbers from ``from`` to ``to``: the pi parts exact (so
        that 2*pi is a whole period), the rest to 12 significant digits (0.05 to 0.95
        in 19 gives 0.4, not 0.39999999999999997)."""
        try:
            lo, hi = (parse_number(spec[k]) for k in ("from", "to"))
        except ExpressionError as exc:
            self.fail(at, str(exc))
        n = int(spec["num"])
        out = []
        for k in range(n):
            t = Fraction(k, n - 1)
            q = lo.q + t * (hi.q - lo.q)
            rest = float(f"{lo.rest + float(t) * (hi.rest - lo.rest):.12g}")
            out.append(Number(float(q) * math.pi + rest, q, rest))
        return out

    def sweep_values(self, at, name: str, spec) -> tuple:
        if isinstance(spec, list):
            values = [self.param(at + (i,), name, v) for i, v in enumerate(spec)]
        else:
            values = [self.param(at, name, v) for v in self.steps(at, spec)]
        if any(b <= a for a, b in zip(values, values[1:])):
            self.fail(at, f"the values of {name} must increase strictly (after whole periods "
                      f"are dropped): {', '.join(f'{v:g}' for v in values[:8])}"
                      + (" ..." if len(values) > 8 else ""))
        return tuple(values)

    def collocation(self) -> Collocation:
        raw = dict(self.data.get("collocation", {}))
        raw.setdefault("adapt", False)              # runs keep their mesh unless asked
        if "ntst" in raw:
            raw["ntst"] = int(raw["ntst"])
            raw.setdefault("max_ntst", min(MAX_NTST, max(raw["ntst"], Collocation.max_ntst)))
        for k in ("max_ntst", "ncol"):
            if k in raw:
                raw[k] = int(raw[k])
        if "tol" in raw:
            raw["tol"] = float(raw["tol"])
        try:
            return Collocation(**raw)
        except VdbvpError as exc:
            self.fail(("collocation",), str(exc))

    def atlas(self) -> AtlasOptions:
        raw = dict(self.data.get("atlas", {}))
        raw.pop("corrector", None)                 # a strategy object, not a step setting
        for k in ("max_steps", "fast_iterations"):
            if k in raw:
                raw[k] = int(raw[k])
        try:
            return AtlasOptions(**raw)
        except VdbvpError as exc:
            self.fail(("atlas",), str(exc).removeprefix("atlas: "))

    def plane(self) -> Plane:
        axes = []
        for a in ("x", "y"):
            raw = self.data["plane"][a]
            name = raw["name"]
            if name not in self.vars:
                self.fail(("plane", a, "name"), f"unknown parameter {name!r} "
                          f"(parameters: {', '.join(self.vars)})")
            lo, hi = (self.number(("plane", a, k), raw[k]) for k in ("min", "max"))
            if not lo < hi:
                self.fail(("plane", a), "min must be below max")
            dom = self.vars[name].domain
            for k, v in (("min", lo), ("max", hi)):
                if not dom.contains(v):
                    self.fail(("plane", a, k), f"the plane's {name} {k} = {v:g} is outside the "
                              f"domain {dom} of {name}; keep the box inside the domain")
            axes.append(Axis(name, lo, hi))
        if axes[0].name == axes[1].name:
            self.fail(("plane", "y", "name"), "the two plane axes must differ")
        return Plane(*axes)

    def free_and_fixed(self, fixed: dict, plane: Plane, path) -> None:
        """Each parameter is fixed (``path`` names where) or a plane axis, never both."""
        for a, n in zip(("x", "y"), plane.names):
            if n in fixed:
                where = path + (n,) if path[0] == "panels" and n in self.data_at(path) \
                    else ("plane", a, "name")
                self.fail(where, f"{n} is both fixed and a plane axis")
        rest = [n for n in self.vars if n not in fixed and n not in plane.names]
        if rest:
            self.fail(path, f"parameter {rest[0]!r} must be fixed or a plane axis")

    def data_at(self, path):
        node = self.data
        for k in path:
            node = node[k]
        return node

    def panels(self, problem: str, fixed: dict, plane: Plane) -> tuple:
        out, seen = [], set()
        for i, raw in enumerate(self.data.get("panels", [])):
            name = self.name(("panels", i, "name"), raw["name"], "panel name")
            self.name(("panels", i, "name"), f"{problem}-{name}", "problem-panel name")
            if name in seen:
                self.fail(("panels", i, "name"), f"panel name {name!r} is used twice")
            seen.add(name)
            own = self.params(("panels", i, "fixed"), raw["fixed"])
            out.append(Panel(name, raw.get("title", f"({name})"), own, {**fixed, **own}))
        return tuple(out)

    def branches(self, plane: Plane) -> tuple:
        out, seen = [], set()
        axes = plane.names
        for i, raw in enumerate(self.data.get("branches", [])):
            at = ("branches", i)
            name = self.name(at + ("name",), raw["name"], "branch name")
            if name in seen:
                self.fail(at + ("name",), f"branch name {name!r} is used twice")
            seen.add(name)
            for k in raw["start"]:
                if k not in axes:
                    self.fail(at + ("start", k), f"the start gives plane parameters only "
                              f"({', '.join(axes)}), not {k!r}")
            for ax in axes:
                if ax not in raw["start"]:
                    self.fail(at + ("start",), f"the start needs a value for {ax}")
            start = self.params(at + ("start",), raw["start"])
            self.inside_box(plane, start, at + ("start",))
            lp = raw["locate"]["parameter"]
            if lp not in axes:
                self.fail(at + ("locate", "parameter"), f"locate along a plane parameter "
                          f"({', '.join(axes)}), not {lp!r}")
            label = raw.get("label")
            out.append(BranchSpec(
                name, raw["kind"], start, lp, raw["locate"]["direction"],
                int(raw["max_steps"]) if "max_steps" in raw else None,
                self.user_values(at, raw.get("user_values", {}), axes),
                raw.get("on_inadmissible", "stop"),
                None if label is None else (self.number(at + ("label", "x"), label["x"]),
                                            self.number(at + ("label", "y"), label["y"]))))
        return tuple(out)

    def inside_box(self, plane: Plane, point: dict, path) -> None:
        """A point of a non-periodic plane axis must lie in the plane's box."""
        for ax in (plane.x, plane.y):
            if isinstance(self.vars[ax.name].domain, Periodic) or ax.name not in point:
                continue
            if not ax.min <= point[ax.name] <= ax.max:
                self.fail(tuple(path) + (ax.name,), f"{ax.name} = {point[ax.name]:g} is outside "
                          f"the plane [{ax.min:g}, {ax.max:g}]")

    def user_values(self, at, raw: dict, axes) -> dict:
        outputs = list(self.system.outputs)
        out = {}
        for k, values in raw.items():
            if k not in axes and k not in outputs:
                self.fail(at + ("user_values", k), f"user values are for "
                          f"{', '.join([*axes, *outputs])}, not {k!r}")
            out[k] = tuple(self.number(at + ("user_values", k, j), v)
                           for j, v in enumerate(values))
        return out

    def discover_options(self, plane: Plane) -> DiscoverOptions | None:
        raw = self.data.get("discover")
        if raw is None:
            return None
        grid = tuple(raw["grid"])
        verify = tuple(raw["verify"]) if "verify" in raw else (2 * grid[0], 2 * grid[1])
        for key, size, most in (("grid", grid, MAX_GRID_CELLS),
                                ("verify", verify, MAX_VERIFY_CELLS)):
            if size[0] * size[1] > most:
                self.fail(("discover", key), f"{size[0]} x {size[1]} = {size[0] * size[1]} "
                          f"cells is too many (at most {most})")
        names = {}
        for k, (x, y) in raw.get("names", {}).items():
            at = ("discover", "names", k)
            self.name(at, k, "curve name")
            names[k] = (self.number(at + (0,), x), self.number(at + (1,), y))
            self.inside_box(plane, dict(zip(plane.names, names[k])), at)
        return DiscoverOptions(grid, tuple(raw["verify"]) if "verify" in raw else None,
                               int(raw["max_steps"]) if "max_steps" in raw else None,
                               raw.get("kind", "sliding"), names)

    def optimize(self) -> OptimizeSpec:
        """The optimize block; the box rules are vdbvp.core.optimize.check_box's."""
        from ..core.optimize import OptimizeError, check_box
        raw, at = self.data["optimize"], ("optimize",)
        for key in ("fixed", "plane", "branches", "discover", "panels", "sweep"):
            if key in self.data:
                self.fail((key,), f"an optimize run takes no '{key}' (its block has over "
                          "and fixed); remove it")
        senses = tuple((s, raw[s]) for s in ("maximize", "minimize") if s in raw)
        if not senses:
            self.fail(at, "give 'maximize: OUTPUT' or 'minimize: OUTPUT' (or both)")
        if len(raw["over"]) != 2:
            self.fail(at + ("over",), f"give two parameters (the figure is their plane), "
                      f"not {len(raw['over'])}")
        over = {k: tuple(self.number(at + ("over", k, j), x) for j, x in enumerate(v))
                for k, v in raw["over"].items()}
        fixed = {k: self.number(at + ("fixed", k), v) for k, v in raw["fixed"].items()}
        for sense, objective in senses:
            try:
                check_box(self.system, objective, sense, over, fixed)
            except OptimizeError as exc:
                self.fail(at + exc.where, str(exc))
        grid = tuple(raw.get("grid", OptimizeSpec.grid))
        if grid[0] * grid[1] > MAX_GRID_CELLS:
            self.fail(at + ("grid",), f"{grid[0]} x {grid[1]} = {grid[0] * grid[1]} points is "
                      f"too many (at most {MAX_GRID_CELLS})")
        return OptimizeSpec(senses, over, fixed, grid,
                            tuple(raw["start_grid"]) if "start_grid" in raw else None)
    def families(self, fixed: dict) -> tuple:
        out, seen = [], set()
        for i, raw in enumerate(self.data["families"]):
            at = ("families", i)
            name = self.name(at + ("name",), raw["name"], "family name")
            if name in seen:
                self.fail(at + ("name",), f"family name {name!r} is used twice")
            seen.add(name)
            par = self.family_parameter(at, raw["parameter"], fixed)
            for k in raw["start"]:
                if k in fixed:
                    self.fail(at + ("start", k), f"{k} is given in fixed (line "
                              f"{self.doc.line(('fixed', k))}) and in the start; give it once")
            start = {**fixed, **self.params(at + ("start",), raw["start"])}
            missing = [n for n in self.vars if n not in start]
            if missing:
                self.fail(at + ("start",), f"the start needs a value for {missing[0]} (or put "
                          "it in fixed)")
            box = self.family_box(at, par, raw["box"], start[par])
            out.append(FamilySpec(name, par, start, box,
                                  {"up": 1, "down": -1}.get(raw.get("direction"), "both"),
                                  int(raw["max_steps"]) if "max_steps" in raw else None,
                                  int(raw.get("max_switches", FamilySpec.max_switches))))
        return tuple(out)

    def family_parameter(self, at, par, fixed: dict) -> str:
        """A family varies a system parameter that is not fixed by the run."""
        if par not in self.vars:
            self.fail(at + ("parameter",), f"unknown parameter {par!r} (parameters: "
                      f"{', '.join(self.vars)})")
        if par in fixed:
            self.fail(at + ("parameter",), f"{par} is fixed (fixed.{par}, line "
                      f"{self.doc.line(('fixed', par))}); a family varies its parameter: "
                      f"remove {par} from fixed and give its start value in the start")
        return par

    def family_box(self, at, par: str, raw, x0: float) -> tuple:
        lo, hi = (self.number(at + ("box", j), v) for j, v in enumerate(raw))
        if not lo < hi:
            self.fail(at + ("box",), f"the box [{lo:g}, {hi:g}] needs min < max")
        dom = self.vars[par].domain
        for j, v in enumerate((lo, hi)):
            if not dom.contains(v):
                self.fail(at + ("box", j), f"{par} = {v:g} is outside its domain {dom}; keep "
                          "the box inside the domain")
        if not lo <= x0 <= hi:
            self.fail(at + ("start", par), f"the start {par} = {x0:g} is outside the box "
                      f"[{lo:g}, {hi:g}]")
        return lo, hi

    def orbits(self) -> tuple:
        out, seen = [], set()
        for i, raw in enumerate(self.data["orbits"]):
            at = ("orbits", i)
            name = self.name(at + ("name",), raw["name"], "orbit name")
            if name in seen:
                self.fail(at + ("name",), f"orbit name {name!r} is used twice")
            seen.add(name)
            params = {k: self.param(at + (k,), k, raw[k]) for k in self.vars}
            out.append(OrbitSpec(name, params, raw.get("title", ""),
                                 int(raw["periods"]) if "periods" in raw else None))
        return tuple(out)
