"""What a run writes: CSV rows per branch, the HDF5 file and run.json records."""

from __future__ import annotations

import csv
import io

import numpy as np

from ..io import atomic_path
from ..core.model import Periodic


def rows_of(res: dict, system) -> list:
    two = res["continuation"]
    names = system.parameter_names
    per = {v.name: v.domain.period for v in system.parameters if isinstance(v.domain, Periodic)}
    rows = []
    for step, ch in enumerate(res["charts"]):
        p = two.params_of(ch.u)
        row = {}
        for n, v in zip(names, p):
            row[n] = float(v % per[n]) if n in per else float(v)
        row["mean_velocity"] = float(two.mean_of(ch.u))
        row["label"] = ch.label
        row["step"] = step
        rows.append(row)
    return rows


def csv_text(rows: list) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(rows[0]))
    w.writeheader()
    for r in rows:
        w.writerow({k: (f"{v:.15g}" if isinstance(v, float) else v) for k, v in r.items()})
    return buf.getvalue()


def write_h5(path: Path, results: list, system) -> None:
    import h5py
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["system"] = system.name
            f.attrs["parameters"] = ",".join(system.parameter_names)
            for res in results:
                two = res["continuation"]
                g = f.create_group(res["branch"]["name"])
                g.attrs["signature"] = ",".join(res["signature"])
                g.attrs["splits"] = ",".join(str(s) for s in two.problem.splits)
                g.attrs["condition"] = res["condition"].name
                U = np.array([ch.u for ch in res["charts"]])
                g.create_dataset("w", data=U[:, : two.bvp.nw])
                g.create_dataset("params", data=np.array([two.params_of(ch.u)
                                                          for ch in res["charts"]]))
                g.create_dataset("labels", data=np.array([ch.label or "-" for ch in res["charts"]],
                                                         dtype="S8"))
                for i, m in enumerate(two.bvp.meshes):
                    g.create_dataset(f"mesh{i}", data=m.mesh)
                g.attrs["ncol"] = two.bvp.meshes[0].d


def branch_record(res: dict, csv_name: str, rows: list, labels: list) -> dict:
    two = res["continuation"]
    br = res["branch"]
    steps = [h.wall_time / max(1, len(h.charts) - 1) for h in res["halves"]]
    return {"name": br["name"], "kind": br["kind"], "condition": res["condition"].name,
            "condition_description": res["condition"].description,
            "signature": res["signature"],
            "splits": list(two.problem.splits),
            "fixed_parameters": dict(two.fixed), "free_parameters": list(two.free),
            "start": br["start"], "located": res["locate"],
            "csv": csv_name, "points": len(rows), "special_points": labels,
            "stopped": [h.stop for h in res["halves"]],
            "wall_time": res["wall_time"], "time_per_step": float(np.mean(steps)),
            "label_at": br.get("label")}
