"""The one reader of run outputs (run.json and a CSV per branch) for the audit.

The runner's formats belong to vdbvp.app; everything the audit reads goes through
here, so that a change of format is one edit. Tolerant of the known variants: a
special point's kind under ``type`` or ``kind``, extra CSV columns, a run without
discovery, branches or orbits.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..app.config import Axis
from ..errors import VdbvpError


class RunOutputError(VdbvpError):
    """A run output folder is missing a file or a key the audit needs."""


@dataclass(frozen=True)
class Point:
    """A point of a branch (a CSV row) or a special point of it."""
    eps: float
    alpha: float
    phi: float
    mean_velocity: float
    label: str = ""
    step: int = 0

    @property
    def params(self) -> tuple:
        return (self.eps, self.alpha, self.phi)


@dataclass(frozen=True)
class Branch:
    name: str
    kind: str
    points: tuple            # Point per CSV row, in continuation order
    special_points: tuple    # Point with label = its kind (CS, EP, FP, ...)


@dataclass(frozen=True)
class Region:
    type: str
    cells: int
    x: float
    y: float


@dataclass(frozen=True)
class Discovery:
    xs: np.ndarray           # cell centres of the verify grid
    ys: np.ndarray
    types: np.ndarray        # types[j, i] at (xs[i], ys[j]), from the runner's simulator
    regions: tuple
    areas: dict
    unexplained: tuple


@dataclass(frozen=True)
class Orbit:
    name: str
    params: tuple            # (eps, alpha, phi)
    signature: tuple
    orbit_type: str
    switch_times: tuple
    mean_velocity: float


@dataclass(frozen=True)
class Run:
    folder: Path
    fixed: dict
    x: Axis | None
    y: Axis | None
    branches: tuple = ()
    discovery: Discovery | None = None
    orbits: tuple = ()
    panels: dict = field(default_factory=dict)   # name -> Run

    def params(self, x: float, y: float) -> tuple:
        """(eps, alpha, phi) at the plane point (x, y)."""
        p = dict(self.fixed, **{self.x.name: x, self.y.name: y})
        return (float(p["eps"]), float(p["alpha"]), float(p["phi"]))

    def branch(self, name: str) -> Branch:
        for b in self.branches:
            if b.name == name:
                return b
        raise RunOutputError(f"{self.folder}/run.json: no branch {name!r}")


def _need(d: dict, key: str, where: Path):
    if key not in d:
        raise RunOutputError(f"{where}: no key {key!r}; was it written by `vdbvp run`?")
    return d[key]


def _point(d: dict, label: str = "", step=0) -> Point:
    return Point(float(d["eps"]), float(d["alpha"]), float(d["phi"]),
                 float(d.get("mean_velocity", "nan") or "nan"), label, int(float(step or 0)))


def _csv_points(path: Path) -> tuple:
    if not path.is_file():
        raise RunOutputError(f"{path}: branch CSV missing")
    with open(path, newline="") as f:
        return tuple(_point(r, r.get("label", "") or "", r.get("step", 0))
                     for r in csv.DictReader(f))


def _branch(d: dict, folder: Path, where: Path) -> Branch:
    sps = tuple(_point(s, s.get("kind", s.get("type", "")), s.get("step", 0))
                for s in d.get("special_points", []))
    return Branch(_need(d, "name", where), d.get("kind", ""),
                  _csv_points(folder / _need(d, "csv", where)), sps)


def _discovery(d: dict, where: Path) -> Discovery:
    regions = tuple(Region(r.get("type", r.get("kind")), int(r["cells"]), float(r["x"]),
                           float(r["y"])) for r in _need(d, "regions", where))
    return Discovery(np.asarray(_need(d, "xs", where), float),
                     np.asarray(_need(d, "ys", where), float),
                     np.array(_need(d, "types", where), dtype=object), regions,
                     dict(_need(d, "areas", where)), tuple(d.get("unexplained", [])))


def _orbit(d: dict, where: Path) -> Orbit:
    p = _need(d, "parameters", where)
    return Orbit(_need(d, "name", where), (float(p["eps"]), float(p["alpha"]), float(p["phi"])),
                 tuple(_need(d, "signature", where)), _need(d, "orbit_type", where),
                 tuple(float(t) for t in d.get("switch_times", [])),
                 float(_need(d, "mean_velocity", where)))


def read_run(folder: Path) -> Run:
    """The run in ``folder`` (its run.json), with its panels read as runs of their own."""
    folder = Path(folder)
    where = folder / "run.json"
    if not where.is_file():
        raise RunOutputError(f"{where}: missing; run `vdbvp reproduce` (or `vdbvp run`) first")
    try:
        d = json.loads(where.read_text())
    except (ValueError, UnicodeDecodeError) as e:
        raise RunOutputError(f"{where}: not a JSON run record ({e})") from None
    plane = d.get("plane") or {}
    axes = [Axis(a["name"], float(a["min"]), float(a["max"])) if a else None
            for a in (plane.get("x"), plane.get("y"))]
    panels = {p["name"]: read_run(folder / p.get("dir", p["name"])) for p in d.get("panels", [])}
    return Run(folder, dict(d.get("fixed") or {}), axes[0], axes[1],
               tuple(_branch(b, folder, where) for b in d.get("branches", [])),
               _discovery(d["discovery"], where) if d.get("discovery") else None,
               tuple(_orbit(o, where) for o in d.get("orbits", [])), panels)
