"""Files on disk: every write is atomic (temporary file, then rename); reading a run's
HDF5 file back with h5py and numpy alone (:func:`read_branch`)."""

from __future__ import annotations

import contextlib
import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import VdbvpError


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike):
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="." + path.name + ".", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_text(path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json(path, obj) -> None:
    write_text(path, json.dumps(obj, indent=2) + "\n")


# ------------------------------------------------------------ reading run files
class RunFileError(VdbvpError):
    pass


@dataclass
class SegmentData:
    """One piece of a curve's orbits: its triplet and, per point, node times and states."""

    label: str
    triplet: str
    mode: str
    mesh: np.ndarray
    times: np.ndarray          # (points, nodes): physical times of the nodes
    states: np.ndarray         # (points, nodes, states)


@dataclass
class BranchData:
    """A curve of a run's HDF5 file, read with h5py and numpy only."""

    name: str
    system_ref: str
    parameters: list
    state_names: list
    output_names: list
    params: np.ndarray         # (points, parameters)
    outputs: np.ndarray        # (points, outputs)
    labels: list
    signature: list
    splits: list
    condition: str
    ncol: int
    w: np.ndarray
    segments: list
    special_points: list = field(default_factory=list)   # dicts: index, kind, status, ...

    @property
    def meshes(self) -> list:
        return [s.mesh for s in self.segments]

    def orbit(self, step: int) -> tuple:
        """(t, states) of point ``step`` over one period: every node of every piece in
        time order (segment ends appear twice, once per side of the event)."""
        t = np.concatenate([s.times[step] for s in self.segments])
        y = np.concatenate([s.states[step] for s in self.segments])
        return t, y

    def column(self, name: str) -> np.ndarray:
        if name in self.parameters:
            return self.params[:, self.parameters.index(name)]
        if name in self.output_names:
            return self.outputs[:, self.output_names.index(name)]
        raise RunFileError(f"branch {self.name}: no column {name!r} (parameters "
                           f"{', '.join(self.parameters)}; outputs {', '.join(self.output_names)})")


def _strings(x) -> list:
    return [v.decode() if isinstance(v, bytes) else str(v) for v in np.atleast_1d(x)]


def read_branch(path, name: str) -> BranchData:
    """Read curve ``name`` of a run's ``<problem>.h5`` (see docs/hdf5.md)."""
    import h5py
    try:
        f = h5py.File(path, "r")
    except (OSError, ValueError) as exc:
        raise RunFileError(f"{path}: not a readable HDF5 file ({exc})") from None
    with f:
        if not str(f.attrs.get("format", "")).startswith("vdbvp-run/2"):
            raise RunFileError(f"{path}: not a vdbvp run file of format vdbvp-run/2")
        if name not in f:
            raise RunFileError(f"{path}: no branch {name!r} (branches: {', '.join(f) or 'none'})")
        g = f[name]
        segs = [SegmentData(k, str(s.attrs["triplet"]), str(s.attrs["mode"]), s["mesh"][()],
                            s["times"][()], s["states"][()])
                for k, s in ((k, g["segments"][k]) for k in _piece_order(g))]
        sp = g["special_points"]
        specials = [{"index": int(i), "kind": k, "status": st, "residual": float(r), "note": n}
                    for i, k, st, r, n in zip(sp["index"][()], _strings(sp["kind"][()]),
                                              _strings(sp["status"][()]), sp["residual"][()],
                                              _strings(sp["note"][()]))]
        return BranchData(name, str(f.attrs["system"]), _strings(f.attrs["parameters"]),
                          _strings(f.attrs["states"]), _strings(f.attrs["outputs"]),
                          g["params"][()], g["outputs"][()], _strings(g["labels"][()]),
                          _strings(g.attrs["signature"]),
                          [int(s) for s in np.atleast_1d(g.attrs["splits"])],
                          str(g.attrs["condition"]), int(g.attrs["ncol"]), g["w"][()], segs,
                          specials)


def _piece_order(g) -> list:
    """Piece groups in signature order (seg1, seg2a, seg2b, seg3, ...)."""
    def key(k):
        digits = "".join(c for c in k if c.isdigit())
        return int(digits), k
    return sorted(g["segments"], key=key)
