"""What a run writes: CSV rows per curve, the self-describing HDF5 file, run.json records.

The HDF5 layout (``FORMAT``) is documented in docs/hdf5.md and read back,
without vdbvp's solvers, by :func:`vdbvp.io.read_branch`.
"""

from __future__ import annotations

import contextlib
import csv
import io
from pathlib import Path

import numpy as np

from ..core.bvp import BVPSolution, DiscreteBVP, SignatureProblem
from ..core.collocation import Collocation, SegmentMesh
from ..core.model import Periodic
from ..core.stability import stability_fields, stability_for
from ..errors import VdbvpError
from ..io import atomic_path

FORMAT = "vdbvp-run/2"


def rows_of(curve) -> list:
    """One row per point: parameters (periodic ones wrapped), named outputs, stability
    (``stable`` true/false, '' when unknown; ``max_multiplier``), label, step."""
    two = curve.continuation
    labels = curve.branch.labels()
    rows = []
    for step, pt in enumerate(curve.branch.points):
        row = _point_values(two, pt.u)
        row.update(stability_fields(stability_for(two).at(pt.u)))
        row["label"] = labels[step]
        row["step"] = step
        rows.append(row)
    return rows


def _point_values(two, u) -> dict:
    """Parameters (periodic ones wrapped) and named outputs at a point of a continuation."""
    system = two.problem.system
    per = {v.name: v.domain for v in system.parameters if isinstance(v.domain, Periodic)}
    row = {n: float(per[n].wrap(v)) if n in per else float(v)
           for n, v in zip(system.parameter_names, two.params_of(u))}
    row.update({name: two.output(name, u) for name in system.outputs})
    return row


def write_stability(g, rows: list) -> None:
    """The ``stable`` and ``max_multiplier`` datasets of rows (docs/hdf5.md)."""
    S = g.create_dataset("stable", data=np.array([{"true": 1, "false": 0}.get(r["stable"], -1)
                                                  for r in rows], np.int8))
    S.attrs["meaning"] = "1 stable, 0 unstable, -1 unknown (the multipliers failed)"
    g.create_dataset("max_multiplier", data=np.array(
        [r["max_multiplier"] if isinstance(r["max_multiplier"], float) else np.nan
         for r in rows], float)).attrs["meaning"] = "max |Floquet multiplier|; NaN unknown"


TEXT_COLUMNS = {"label", "stable", "signature"}
INT_COLUMNS = {"step", "piece", "slice"}


def read_rows(path) -> list:
    """The rows of a CSV file this module wrote, typed as :func:`rows_of` makes them
    (text columns as text, an empty cell as '', the others as numbers)."""
    def typed(k, v):
        if k in TEXT_COLUMNS or v == "":
            return v
        return int(v) if k in INT_COLUMNS else float(v)
    with open(path, newline="") as f:
        return [{k: typed(k, v) for k, v in r.items()} for r in csv.DictReader(f)]


def _stable_json(text: str):
    return {"true": True, "false": False}.get(text)


def _multiplier_json(value):
    return value if isinstance(value, float) else None


def csv_text(rows: list) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    for r in rows:
        # repr: the shortest text that reads back as the same float (a wrapped angle
        # just below 2 pi must not print as 2 pi)
        w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def special_records(curve, rows: list, first_lab: int) -> list:
    """run.json entries of a curve's special points (numbered from ``first_lab``)."""
    system = curve.continuation.problem.system
    out = []
    for k, sp in enumerate(curve.branch.special_points):
        row = rows[sp.index]
        out.append({"lab": first_lab + k, "type": sp.kind.name, "status": sp.status.name,
                    "residual": sp.residual, "bracket": [float(b) for b in sp.bracket],
                    "note": sp.what, "terminal": sp.terminal, "step": row["step"],
                    **{n: row[n] for n in system.parameter_names},
                    **{n: row[n] for n in system.outputs},
                    "stable": _stable_json(row["stable"]),
                    "max_multiplier": _multiplier_json(row["max_multiplier"])})
    return out


def branch_record(curve, csv_name: str, rows: list, labels: list) -> dict:
    two, br = curve.continuation, curve.branch
    spec = curve.spec
    return {"name": curve.name, "kind": curve.kind.value, "condition": curve.condition.name,
            "condition_description": curve.condition.description,
            "signature": list(curve.signature), "splits": list(two.problem.splits),
            "fixed_parameters": dict(two.fixed), "free_parameters": list(two.free),
            "start": {k: spec.start[k] for k in spec.plane},
            "located": {"point": curve.located.params,
                        "kind": curve.located.kind.name if curve.located.kind else None,
                        "steps": len(curve.located.walk.points)},
            "switched_from": curve.switched_from.name if curve.switched_from else None,
            "csv": csv_name, "points": len(rows), "special_points": labels,
            "stopped": [str(s) for s in br.stops],
            "stop_reasons": [{"reason": s.reason.name, "detail": s.detail,
                              "means": s.reason.value} for s in br.stops],
            "wall_time": curve.wall_time, "time_per_step": br.time_per_step,
            "floquet": _floquet_cost([stability_for(two)])}


def _floquet_cost(stabilities) -> dict:
    """What the multipliers cost: computations (cache misses), seconds, ms per one."""
    n = sum(st.computed for st in stabilities)
    sec = sum(st.seconds for st in stabilities)
    return {"computed": n, "seconds": sec, "ms_per_point": 1e3 * sec / max(1, n)}


# ------------------------------------------------------------------ families
def family_rows(family) -> list:
    """The bifurcation diagram: one row per point of every piece, in family order, with
    the parameters, named outputs, ``l2_norm`` (of the states but the phase, over the
    period), ``stable``, ``max_multiplier``, label, signature, piece and step (the row)."""
    rows = []
    for k, piece in enumerate(family.pieces):
        two, labels = piece.continuation, piece.branch.labels()
        sig = " ".join(piece.signature)
        for i, (pt, fl, norm) in enumerate(zip(piece.branch.points, piece.floquet(),
                                                piece.norm())):
            row = _point_values(two, pt.u)
            row["l2_norm"] = float(norm)
            row.update(stability_fields(fl))
            row.update(label=labels[i], signature=sig, piece=k, step=len(rows))
            rows.append(row)
    return rows


def piece_starts(family) -> list:
    """Row of the first point of each piece in :func:`family_rows`."""
    out, n = [], 0
    for piece in family.pieces:
        out.append(n)
        n += len(piece.branch.points)
    return out


def family_labels(family, rows: list, first_lab: int) -> list:
    """run.json entries of a family's special points (numbered from ``first_lab``)."""
    starts = piece_starts(family)
    system = family.pieces[0].continuation.problem.system
    labs = []
    for k, piece in enumerate(family.pieces):
        for sp in piece.branch.special_points:
            row = rows[starts[k] + sp.index]
            labs.append({"lab": first_lab + len(labs), "type": sp.kind.name,
                         "status": sp.status.name, "residual": sp.residual,
                         "bracket": [float(b) for b in sp.bracket], "note": sp.what,
                         "piece": k, "step": row["step"],
                         **{n: row[n] for n in system.parameter_names},
                         **{n: row[n] for n in system.outputs}, "l2_norm": row["l2_norm"],
                         "stable": _stable_json(row["stable"]),
                         "max_multiplier": _multiplier_json(row["max_multiplier"])})
    return labs


def family_record(family, csv_name: str, rows: list, labels: list) -> dict:
    """The run.json entry of a family: pieces, switches, labelled points, failures."""
    starts, par = piece_starts(family), family.parameter
    steps = sum(p.branch.steps for p in family.pieces)
    return {"name": family.name, "kind": "family", "parameter": par,
            "box": list(family.box), "direction": family.direction, "start": family.start,
            "csv": csv_name, "points": len(rows),
            "pieces": [{"signature": list(p.signature),
                        "rows": [starts[k], starts[k] + len(p.branch.points) - 1],
                        "stopped": [str(s) for s in p.branch.stops]}
                       for k, p in enumerate(family.pieces)],
            "switches": [{"type": w.kind.name, par: w.at[par], "from": list(w.old),
                          "to": list(w.new), "pieces": list(w.pieces), "gap": w.gap,
                          "offset": w.offset} for w in family.switches],
            "special_points": labels,
            "failures": [{"what": f.what, "where": f.where, "error": f.error}
                         for f in family.failures],
            "wall_time": family.wall_time, "time_per_step": family.wall_time / max(1, steps),
            "floquet": _floquet_cost([p.stability for p in family.pieces])}


def append_family_h5(path, family, system, system_ref: str, rows: list,
                     system_dir: str = "") -> None:
    """A family's group: attributes and one subgroup per piece (``piece0``, ...), each
    laid out as a curve's group (so ``read_branch(path, "<family>/piece0")`` reads it)."""
    starts = piece_starts(family)
    with _h5_group(path, family.name, system, system_ref, system_dir) as (g, str_t):
        g.attrs.update(kind="family", parameter=family.parameter, box=list(family.box),
                       direction=str(family.direction), pieces=len(family.pieces))
        for k, piece in enumerate(family.pieces):
            mine = rows[starts[k]: starts[k] + len(piece.branch.points)]
            sub = g.create_group(f"piece{k}")
            _write_branch(sub, piece.continuation, piece.branch, mine,
                          dict(kind="family", condition="none", condition_description=
                               f"one free parameter, {family.parameter}, no condition",
                               signature=list(piece.signature)), str_t)
            sub.create_dataset("l2_norm", data=np.array([r["l2_norm"] for r in mine]))
        sw = g.create_group("switches")
        sw.create_dataset("kind", data=[w.kind.name for w in family.switches], dtype=str_t)
        sw.create_dataset("at", data=np.array([w.at[family.parameter]
                                               for w in family.switches], float))
        sw.create_dataset("pieces", data=np.array([w.pieces for w in family.switches],
                                                  np.int64).reshape(-1, 2))


# ------------------------------------------------------------------ HDF5
LAYOUT = ("w[i] holds the BVP unknowns of point i: for each piece (segment; a split segment "
          "is two pieces) its collocation values, interval after interval, each interval "
          "[start state, then the state at each of the ncol Gauss points], then the piece's "
          "duration T. The same values are in segments/<piece>/states at the physical times "
          "segments/<piece>/times; parameters are in params (columns in its 'columns' attribute).")


def append_h5(path, curve, system, system_ref: str, rows: list | None = None,
              system_dir: str = "") -> None:
    """Add (or replace) a curve's group in the run's HDF5 file, atomically: the new
    file is a copy of the old one plus the group, renamed into place. ``rows``: the
    curve's CSV rows when already made (they carry the multipliers' results)."""
    with _h5_group(path, curve.name, system, system_ref, system_dir) as (g, str_t):
        _write_curve(g, curve, str_t, rows)


@contextlib.contextmanager
def _h5_group(path, name: str, system, system_ref: str, system_dir: str = ""):
    """A fresh group ``name`` in a copy of the run's HDF5 file, renamed into place.
    ``system_dir``: the run file's folder, where a model module named by an import path
    lives, so that a restart needs no registry."""
    import shutil

    import h5py
    path = Path(path)
    with atomic_path(path) as tmp:
        if path.exists():
            shutil.copyfile(path, tmp)
        with h5py.File(tmp, "a") as f:
            f.attrs.update(format=FORMAT, system=system_ref, system_dir=system_dir,
                           system_name=system.name,
                           parameters=system.parameter_names, states=system.state_names,
                           outputs=list(system.outputs))
            if name in f:
                del f[name]
            yield f.create_group(name), h5py.string_dtype()


def _write_curve(g, curve, str_t, rows: list | None = None) -> None:
    two = curve.continuation
    _write_branch(g, two, curve.branch, rows if rows is not None else rows_of(curve),
                  dict(kind=curve.kind.value, condition=curve.condition.name,
                       condition_description=curve.condition.description,
                       signature=list(curve.signature)), str_t)


def _write_branch(g, two, branch, rows: list, attrs: dict, str_t) -> None:
    """One branch of one signature: the layout of docs/hdf5.md (curves and the
    pieces of a family alike)."""
    bvp, system = two.bvp, two.problem.system
    pts = branch.points
    g.attrs.update(**attrs, splits=list(two.problem.splits), ncol=bvp.meshes[0].d,
                   layout=LAYOUT)
    U = np.array([p.u for p in pts])
    g.create_dataset("w", data=U[:, : bvp.nw]).attrs["layout"] = LAYOUT
    P = g.create_dataset("params", data=np.array([two.params_of(p.u) for p in pts]))
    P.attrs["columns"] = system.parameter_names
    O = g.create_dataset("outputs", data=np.array([[r[n] for n in system.outputs] for r in rows])
                         .reshape(len(rows), len(system.outputs)))
    O.attrs["columns"] = list(system.outputs)
    g.create_dataset("labels", data=[r["label"] for r in rows], dtype=str_t)
    write_stability(g, rows)
    _write_specials(g.create_group("special_points"), branch, str_t)
    segs = g.create_group("segments")
    for i, ((trip, label, _), m) in enumerate(zip(two.problem.pieces, bvp.meshes)):
        times, states = _node_table(bvp, U[:, : bvp.nw], i)
        s = segs.create_group(label)
        s.attrs.update(triplet=trip.name, mode=trip.mode, event=trip.event, reset=trip.reset,
                       ncol=m.d, state_names=system.state_names)
        s.create_dataset("mesh", data=m.mesh)
        s.create_dataset("times", data=times)
        s.create_dataset("states", data=states).attrs["columns"] = system.state_names
        g.create_dataset(f"mesh{i}", data=m.mesh)       # for load_solution


def _write_specials(g, branch, str_t) -> None:
    sps = branch.special_points
    g.create_dataset("index", data=np.array([sp.index for sp in sps], dtype=np.int64))
    g.create_dataset("kind", data=[sp.kind.name for sp in sps], dtype=str_t)
    g.create_dataset("status", data=[sp.status.name for sp in sps], dtype=str_t)
    g.create_dataset("residual", data=np.array([sp.residual for sp in sps], float))
    g.create_dataset("note", data=[sp.what for sp in sps], dtype=str_t)


def _node_table(bvp: DiscreteBVP, W: np.ndarray, i: int):
    """Physical times (points x nodes) and states (points x nodes x n) of piece i: the
    nodes of :meth:`SegmentMesh.node_values`, for all points at once."""
    m, o = bvp.meshes[i], bvp.offsets[i]
    tau, states = m.node_values_many(W[:, o: o + m.nvar])
    dur = np.array([bvp.durations(w) for w in W])
    t0 = np.array([bvp.start_time(w) for w in W]) + np.sum(dur[:, :i], axis=1)
    times = t0[:, None] + tau[None, :] * dur[:, i][:, None]
    return times.reshape(len(W), -1), states


def load_solution(h5_path, branch: str, step: int, system=None,
                  settings: Collocation | None = None) -> BVPSolution:
    """A saved point of a run as a BVPSolution (restart, as COCO's ``coll_read_solution``).

    ``step`` is the row of the branch's CSV. The system is resolved from the
    reference stored in the file unless given. The solution can start another
    continuation, e.g. ``Continuation(sol.bvp.problem, ..., meshes=sol.bvp.meshes)``.
    """
    from ..io import read_branch
    data = read_branch(h5_path, branch)
    if system is None:
        from ..systems import resolve
        system = resolve(data.system_ref, base_dir=data.system_dir or None)
    if not 0 <= step < len(data.w):
        raise VdbvpError(f"{h5_path}: branch {branch} has steps 0..{len(data.w) - 1}, not {step}")
    meshes = [SegmentMesh(len(system.states), mesh, data.ncol) for mesh in data.meshes]
    problem = SignatureProblem(system, data.signature, data.splits)
    settings = settings or Collocation(ntst=meshes[0].ntst, ncol=data.ncol, adapt=False)
    return BVPSolution(DiscreteBVP(problem, settings, meshes), data.w[step], data.params[step])
