"""Files on disk: every write is atomic (temporary file, then rename), and every
name that becomes a file or an HDF5 group passes one rule, :func:`check_name`;
a run's HDF5 file is read back with h5py and numpy alone (:func:`read_branch`).

A write that fails (disk full, read-only file system, no permission) raises a
one-line :class:`WriteError`; the previous complete file, if any, is unchanged.
Temporary files are hidden, ``.<name>.<random>.tmp<suffix>``; a process killed
during a write leaves one behind, which :func:`is_temporary` recognises so that
the output folder can remove it when it is next opened.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import re
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import VdbvpError

NAME_RULE = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,63}")
FULL_BELOW = 1 << 20          # free bytes under which a failed write is put down to a full disk
NAME_HELP = "1-64 letters, digits, '_' or '-', starting with a letter or digit"
_TEMPORARY = re.compile(r"\.(?P<name>.+)\.[a-z0-9_]{8}\.tmp(\.[A-Za-z0-9]+)?"
                        r"|\.(?P<old>.+(?P<ext>\.[A-Za-z0-9]+))\.[a-z0-9_]{8}(?P=ext)")


class BadName(VdbvpError, ValueError):
    """A name that would become a file or an HDF5 group breaks :data:`NAME_RULE`."""


class WriteError(VdbvpError, OSError):
    """A file could not be written; the previous version (if any) is intact."""


def check_name(name, what: str = "name") -> str:
    """``name`` if it is safe as a file name and an HDF5 group; else a BadName."""
    if not isinstance(name, str) or NAME_RULE.fullmatch(name) is None:
        raise BadName(f"{what} {name!r} is not allowed: use {NAME_HELP}")
    return name


def is_temporary(filename: str) -> bool:
    """Is ``filename`` a temporary file left by an interrupted :func:`atomic_path`
    (this one's naming, or the ``.<name>.<random><suffix>`` of earlier versions)?"""
    return _TEMPORARY.fullmatch(filename) is not None


def current_umask() -> int:
    """The process umask, read without changing it where /proc allows."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike):
    """Yield a temporary path beside ``path``; rename it onto ``path`` on success.

    The file gets the mode an ordinary ``open`` would give (0o666 less the umask),
    not mkstemp's 0o600.
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=f".tmp{path.suffix}",
                                   dir=path.parent)
        os.close(fd)
        os.chmod(tmp, 0o666 & ~current_umask())
    except OSError as exc:
        raise WriteError(f"{path}: cannot write ({_reason(exc, path.parent)})") from None
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    except OSError as exc:
        raise WriteError(f"{path}: cannot write ({_reason(exc, path.parent)}); "
                         "the previous version of the file, if any, is unchanged") from None
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def _reason(exc: OSError, folder: Path) -> str:
    """A short reason; libraries (h5py) do not always set errno, so a disk that is
    (nearly) full is checked for itself."""
    if exc.errno in (errno.ENOSPC, errno.EDQUOT) or _free(folder) < FULL_BELOW:
        return "no space left on the disk"
    if exc.errno == errno.EROFS:
        return "read-only file system"
    text = (str(exc.strerror or exc).splitlines() or [type(exc).__name__])[0]
    return text[:160]


def _free(folder: Path) -> int:
    try:
        return shutil.disk_usage(folder).free
    except OSError:
        return FULL_BELOW                       # unknown: do not claim it is full


def write_text(path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json(path, obj) -> None:
    write_text(path, json.dumps(obj, indent=2) + "\n")


# ------------------------------------------------------------ reading run files
class RunFileError(VdbvpError):
    """A run's HDF5 file is missing, unreadable or not of this format."""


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
    system_dir: str            # the run file's folder (import paths resolve there)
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
    if not os.path.exists(path):
        raise RunFileError(f"{path}: no such file")
    try:
        f = h5py.File(path, "r")
    except (OSError, ValueError) as exc:
        raise RunFileError(f"{path}: cannot read it as HDF5 ({' '.join(str(exc).split())})") \
            from None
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
        return BranchData(name, str(f.attrs["system"]), str(f.attrs.get("system_dir", "")),
                          _strings(f.attrs["parameters"]),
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
