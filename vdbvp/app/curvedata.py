"""A computed curve as plain data: what a run writes of it, and nothing else.

A :class:`~vdbvp.core.curves.Curve` holds CasADi objects and cannot leave the
process that computed it. :func:`curve_data` turns it into a
:class:`CurveData` (CSV rows, run.json entries, the curve's HDF5 group as the
bytes of a small HDF5 file of its own), which a worker process returns to the
caller; only the caller writes files (:func:`append_h5_image`), so a task run
twice cannot write twice.
"""

from __future__ import annotations

import dataclasses
import io
import shutil
from dataclasses import dataclass
from pathlib import Path

from ..io import atomic_path
from .outputs import FORMAT, _write_curve, branch_record, rows_of, special_records

GROUP = "curve"              # the group's name inside CurveData.h5


@dataclass(frozen=True)
class CurveData:
    """One curve, ready to write. ``specials`` are numbered from 1 (a run numbers
    them on, see :meth:`numbered`); ``record`` is its run.json entry."""

    name: str
    kind: object                  # CurveKind
    rows: list
    specials: list
    record: dict
    h5: bytes
    label_at: tuple | None = None

    def renamed(self, name: str, switched_from: str | None = None) -> "CurveData":
        rec = dict(self.record, name=name, csv=f"{name}.csv")
        if switched_from is not None:
            rec["switched_from"] = switched_from
        return dataclasses.replace(self, name=name, record=rec)

    def numbered(self, first_lab: int) -> dict:
        """The run.json entry with the special points numbered from ``first_lab``."""
        labels = [dict(s, lab=first_lab + k) for k, s in enumerate(self.specials)]
        at = self.label_at
        return dict(self.record, special_points=labels,
                    label_at={"x": at[0], "y": at[1]} if at else None)


def curve_data(curve) -> CurveData:
    """``curve`` (a Curve, named) as data."""
    import h5py
    rows = rows_of(curve)
    specials = special_records(curve, rows, 1)
    record = branch_record(curve, f"{curve.name}.csv", rows, specials)
    buf = io.BytesIO()
    with h5py.File(buf, "w") as f:
        _write_curve(f.create_group(GROUP), curve, h5py.string_dtype())
    return CurveData(curve.name, curve.kind, rows, specials, record, buf.getvalue(),
                     getattr(curve, "label_at", None))


def append_h5_image(path, data: CurveData, system, system_ref: str) -> None:
    """Add (or replace) the curve's group in the run's HDF5 file, atomically (the
    new file is a copy of the old one plus the group, renamed into place)."""
    import h5py
    path = Path(path)
    with atomic_path(path) as tmp:
        if path.exists():
            shutil.copyfile(path, tmp)
        with h5py.File(tmp, "a") as f, h5py.File(io.BytesIO(data.h5), "r") as src:
            f.attrs.update(format=FORMAT, system=system_ref, system_name=system.name,
                           parameters=system.parameter_names, states=system.state_names,
                           outputs=list(system.outputs))
            if data.name in f:
                del f[data.name]
            src.copy(src[GROUP], f, name=data.name)
