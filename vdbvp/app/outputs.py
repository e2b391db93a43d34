"""What a run writes: CSV rows per curve, the self-describing HDF5 file, run.json records.

The HDF5 layout (``FORMAT``) is documented in docs/hdf5.md and read back,
without vdbvp's solvers, by :func:`vdbvp.io.read_branch`.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from ..core.bvp import BVPSolution, DiscreteBVP, SignatureProblem
from ..core.collocation import Collocation, SegmentMesh
from ..core.model import Periodic
from ..errors import VdbvpError
from ..io import atomic_path

FORMAT = "vdbvp-run/2"


def rows_of(curve) -> list:
    """One row per point: parameters (periodic ones wrapped), named outputs, label, step."""
    two = curve.continuation
    system = two.problem.system
    per = {v.name: v.domain for v in system.parameters if isinstance(v.domain, Periodic)}
    labels = curve.branch.labels()
    rows = []
    for step, pt in enumerate(curve.branch.points):
        p = two.params_of(pt.u)
        row = {n: float(per[n].wrap(v)) if n in per else float(v)
               for n, v in zip(system.parameter_names, p)}
        row.update({name: two.output(name, pt.u) for name in system.outputs})
        row["label"] = labels[step]
        row["step"] = step
        rows.append(row)
    return rows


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
                    **{n: row[n] for n in system.outputs}})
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
            "wall_time": curve.wall_time, "time_per_step": br.time_per_step}


# ------------------------------------------------------------------ HDF5
LAYOUT = ("w[i] holds the BVP unknowns of point i: for each piece (segment; a split segment "
          "is two pieces) its collocation values, interval after interval, each interval "
          "[start state, then the state at each of the ncol Gauss points], then the piece's "
          "duration T. The same values are in segments/<piece>/states at the physical times "
          "segments/<piece>/times; parameters are in params (columns in its 'columns' attribute).")


def append_h5(path, curve, system, system_ref: str) -> None:
    """Add (or replace) a curve's group in the run's HDF5 file, atomically: the new
    file is a copy of the old one plus the group, renamed into place."""
    import shutil

    import h5py
    path = Path(path)
    with atomic_path(path) as tmp:
        if path.exists():
            shutil.copyfile(path, tmp)
        with h5py.File(tmp, "a") as f:
            f.attrs.update(format=FORMAT, system=system_ref, system_name=system.name,
                           parameters=system.parameter_names, states=system.state_names,
                           outputs=list(system.outputs))
            if curve.name in f:
                del f[curve.name]
            _write_curve(f.create_group(curve.name), curve, h5py.string_dtype())


def _write_curve(g, curve, str_t) -> None:
    two = curve.continuation
    bvp, system = two.bvp, two.problem.system
    pts = curve.branch.points
    rows = rows_of(curve)
    g.attrs.update(kind=curve.kind.value, condition=curve.condition.name,
                   condition_description=curve.condition.description,
                   signature=list(curve.signature), splits=list(two.problem.splits),
                   ncol=bvp.meshes[0].d, layout=LAYOUT)
    U = np.array([p.u for p in pts])
    g.create_dataset("w", data=U[:, : bvp.nw]).attrs["layout"] = LAYOUT
    P = g.create_dataset("params", data=np.array([two.params_of(p.u) for p in pts]))
    P.attrs["columns"] = system.parameter_names
    O = g.create_dataset("outputs", data=np.array([[r[n] for n in system.outputs] for r in rows])
                         .reshape(len(rows), len(system.outputs)))
    O.attrs["columns"] = list(system.outputs)
    g.create_dataset("labels", data=[r["label"] for r in rows], dtype=str_t)
    _write_specials(g.create_group("special_points"), curve, str_t)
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


def _write_specials(g, curve, str_t) -> None:
    sps = curve.branch.special_points
    g.create_dataset("index", data=np.array([sp.index for sp in sps], dtype=np.int64))
    g.create_dataset("kind", data=[sp.kind.name for sp in sps], dtype=str_t)
    g.create_dataset("status", data=[sp.status.name for sp in sps], dtype=str_t)
    g.create_dataset("residual", data=np.array([sp.residual for sp in sps], float))
    g.create_dataset("note", data=[sp.what for sp in sps], dtype=str_t)


def _node_table(bvp: DiscreteBVP, W: np.ndarray, i: int):
    """Physical times (points x nodes) and states (points x nodes x n) of piece i."""
    m = bvp.meshes[i]
    times, states = [], []
    for w in W:
        dur = bvp.durations(w)
        t0 = float(w[bvp.offsets[0] + bvp.k_phase]) + float(np.sum(dur[:i]))
        ws, T = bvp.segment_unknowns(w, i)
        tau, ys = m.node_values(np.asarray(ws))
        times.append(t0 + tau * float(T))
        states.append(ys)
    return np.array(times), np.array(states)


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
        system = resolve(data.system_ref)
    if not 0 <= step < len(data.w):
        raise VdbvpError(f"{h5_path}: branch {branch} has steps 0..{len(data.w) - 1}, not {step}")
    meshes = [SegmentMesh(len(system.states), mesh, data.ncol) for mesh in data.meshes]
    problem = SignatureProblem(system, data.signature, data.splits)
    settings = settings or Collocation(ntst=meshes[0].ntst, ncol=data.ncol, adapt=False)
    return BVPSolution(DiscreteBVP(problem, settings, meshes), data.w[step], data.params[step])
