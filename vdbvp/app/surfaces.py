"""A sweep's slices joined: curve names kept across slices, surfaces, codim-2 curves.

A sweep runs one discover plane per value of a fixed parameter (a slice).
Discovery names a slice's curves by itself (named points, else the order
found), so the same curve could be ``cs1`` in one slice and ``cs3`` in the
next. :func:`match_names` names each slice's curves after the previous
slice's: curves of equal kind are paired by nearness in the plane (mean
distance both ways, in units of the plane's box), nearest pairs first; a curve
without a partner keeps its own name unless an earlier slice used it.
Slices are named in order, so the names do not depend on which slice finished
first.

A surface is the set of curves of one name (and kind) over the slices: points
(x, y, swept value). The codimension-two points of a slice (C2, and the
CS/SS/AS/GS/SV points where curves meet) are merged where several curves end
at one point, then joined across neighbouring slices by nearness into curves
of their own.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .outputs import read_rows, write_stability

MATCH_TOL = 0.3          # mean distance (box units) under which two curves may be one
POINT_TOL = 0.2          # distance between codim-2 points of neighbouring slices
SAME_POINT = 2e-3        # codim-2 points of one slice closer than this are one
CODIM2 = ("C2", "CS", "SS", "AS", "GS", "SV")
SAMPLES = 60             # points of a curve used to measure the distance


@dataclass(frozen=True)
class SliceCurve:
    """A curve of one slice: name, kind, its CSV rows and run.json special points."""

    name: str
    kind: str
    rows: list
    specials: list = ()

    def xy(self, xn: str, yn: str) -> tuple:
        return (np.array([r[xn] for r in self.rows]), np.array([r[yn] for r in self.rows]))


# ------------------------------------------------------------------ names
def curve_gap(geometry, a: tuple, b: tuple) -> float:
    """Mean distance both ways between two curves (x, y arrays), in box units."""
    def one_way(p, q):
        idx = np.unique(np.linspace(0, len(p[0]) - 1, min(SAMPLES, len(p[0]))).astype(int))
        return np.mean([geometry.distance(p[0][k], p[1][k], q) for k in idx])
    return 0.5 * (one_way(a, b) + one_way(b, a))


def match_names(geometry, previous: list, current: list, used: set, prefix) -> dict:
    """{current name: name in the sweep} for ``current`` [(name, kind, (x, y))],
    given the previous slice's curves in the same form and the names any earlier
    slice used (``used`` is updated). ``prefix(kind)`` starts a fresh name."""
    pairs = sorted((curve_gap(geometry, p[2], c[2]), i, j)
                   for i, p in enumerate(previous) for j, c in enumerate(current)
                   if p[1] == c[1])
    out, taken = {}, set()
    for gap, i, j in pairs:
        if gap < MATCH_TOL and i not in taken and current[j][0] not in out:
            taken.add(i)
            out[current[j][0]] = previous[i][0]
    for name, kind, _ in current:            # no partner: its own name, if still free
        if name not in out:
            out[name] = name if name not in used else _fresh(prefix(kind), used)
        used.add(out[name])
    return out


def _fresh(prefix: str, used: set) -> str:
    k = 1
    while f"{prefix}{k}" in used:
        k += 1
    return f"{prefix}{k}"


# --------------------------------------------------------------- surfaces
@dataclass
class Surface:
    """The curves of one name over the slices: [(slice index, rows)]."""

    name: str
    kind: str
    parts: list = field(default_factory=list)

    def rows(self) -> list:
        return [{"slice": i + 1, **r} for i, rows in self.parts for r in rows]


def join_surfaces(slices: list) -> list:
    """Surfaces from each slice's curves (a list of SliceCurve lists), in the order
    their names first appear. A name used for two kinds is an error of the caller."""
    out = {}
    for i, curves in enumerate(slices):
        for c in curves:
            s = out.setdefault(c.name, Surface(c.name, c.kind))
            if s.kind != c.kind:
                raise ValueError(f"curve {c.name} is {s.kind} and {c.kind} in different slices")
            s.parts.append((i, c.rows))
    return list(out.values())


@dataclass
class Codim2Point:
    slice: int
    params: dict
    types: list
    curves: list


def slice_points(geometry, curves: list, slice_index: int, parameters) -> list:
    """A slice's codimension-two points, one per place (where several curves end
    at one point, that point once, with every curve and type that has it)."""
    pts = []
    for c in curves:
        for s in c.specials:
            if s["type"] not in CODIM2:
                continue
            x, y = s[geometry.xn], s[geometry.yn]
            near = next((p for p in pts if geometry.distance(
                x, y, (np.array([p.params[geometry.xn]]), np.array([p.params[geometry.yn]])))
                < SAME_POINT), None)
            if near is None:
                pts.append(Codim2Point(slice_index, {n: s[n] for n in parameters},
                                       [s["type"]], [c.name]))
            else:
                near.types += [s["type"]] if s["type"] not in near.types else []
                near.curves += [c.name] if c.name not in near.curves else []
    return pts


def join_points(geometry, per_slice: list) -> list:
    """Codim-2 points of neighbouring slices chained by nearness (nearest first)
    into curves: a list of lists of Codim2Point, in the order they start."""
    chains = []
    open_ = []                      # chains whose last point is in the previous slice
    for pts in per_slice:
        pairs = sorted((_point_gap(geometry, ch[-1], p), a, b)
                       for a, ch in enumerate(open_) for b, p in enumerate(pts))
        used_a, used_b, nxt = set(), set(), []
        for gap, a, b in pairs:
            if gap < POINT_TOL and a not in used_a and b not in used_b:
                used_a.add(a)
                used_b.add(b)
                open_[a].append(pts[b])
                nxt.append(open_[a])
        for b, p in enumerate(pts):
            if b not in used_b:
                chains.append([p])
                nxt.append(chains[-1])
        open_ = nxt
    return chains


def _point_gap(geometry, p: Codim2Point, q: Codim2Point) -> float:
    xn, yn = geometry.xn, geometry.yn
    return geometry.distance(p.params[xn], p.params[yn],
                             (np.array([q.params[xn]]), np.array([q.params[yn]])))


# ----------------------------------------------------------------- reading
def read_slice(folder: Path) -> list:
    """The curves a slice's folder holds (its run.json and CSV files)."""
    import json
    rec = json.loads((folder / "run.json").read_text())
    out = []
    for b in rec.get("branches", []):
        rows = read_rows(folder / b["csv"])
        out.append(SliceCurve(b["name"], b["kind"], rows, b.get("special_points", [])))
    return out


# ----------------------------------------------------------------- writing
FORMAT = "vdbvp-sweep/1"


def point_rows(chain: list, parameters) -> list:
    return [{"slice": p.slice + 1, **{n: p.params[n] for n in parameters},
             "types": " ".join(p.types), "curves": " ".join(p.curves)} for p in chain]


def write_h5(path, surfaces: list, chains: list, system, system_ref: str, swept: str,
             values) -> None:
    """The sweep's HDF5 file: a group per surface (``surfaces/<name>``) and per
    codimension-two curve (``codim2/<name>``), rows as in their CSV files."""
    import h5py

    from ..io import atomic_path
    params, outs = system.parameter_names, list(system.outputs)
    str_t = h5py.string_dtype()
    with atomic_path(Path(path)) as tmp, h5py.File(tmp, "w") as f:
        f.attrs.update(format=FORMAT, system=system_ref, parameters=params, outputs=outs,
                       swept=swept, values=np.asarray(values, float))
        for s in surfaces:
            rows = s.rows()
            g = f.create_group(f"surfaces/{s.name}")
            g.attrs.update(kind=s.kind, slices=[i + 1 for i, _ in s.parts])
            g.create_dataset("params", data=[[r[n] for n in params] for r in rows]) \
                .attrs["columns"] = params
            g.create_dataset("outputs", data=np.array([[r[n] for n in outs] for r in rows])
                             .reshape(len(rows), len(outs))).attrs["columns"] = outs
            g.create_dataset("slice", data=np.array([r["slice"] for r in rows], np.int64))
            g.create_dataset("step", data=np.array([r["step"] for r in rows], np.int64))
            g.create_dataset("labels", data=[r["label"] for r in rows], dtype=str_t)
            write_stability(g, rows)
        for k, chain in enumerate(chains):
            g = f.create_group(f"codim2/{codim2_name(k)}")
            g.create_dataset("params", data=[[p.params[n] for n in params] for p in chain]) \
                .attrs["columns"] = params
            g.create_dataset("slice", data=np.array([p.slice + 1 for p in chain], np.int64))
            g.create_dataset("types", data=[" ".join(p.types) for p in chain], dtype=str_t)
            g.create_dataset("curves", data=[" ".join(p.curves) for p in chain], dtype=str_t)


def codim2_name(k: int) -> str:
    return f"codim2-{k + 1}"
