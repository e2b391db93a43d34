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
from dataclasses import dataclass
from .outputs import _h5_group, _write_curve, branch_record, rows_of, special_records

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
        _write_curve(f.create_group(GROUP), curve, h5py.string_dtype(), rows)
    return CurveData(curve.name, curve.kind, rows, specials, record, buf.getvalue(),
                     getattr(curve, "label_at", None))


def append_h5_image(path, data: CurveData, system, system_ref: str,
                    system_dir: str = "") -> None:
    """Add (or replace) the curve's group in the run's HDF5 file, atomically (see
    :func:`vdbvp.app.outputs.append_h5`)."""
    import h5py
    with _h5_group(path, data.name, system, system_ref, system_dir) as (g, _), \
            h5py.File(io.BytesIO(data.h5), "r") as src:
        g.attrs.update(src[GROUP].attrs)
        for key in src[GROUP]:
            src.copy(src[GROUP][key], g)
