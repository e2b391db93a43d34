"""Files on disk: every write is atomic (temporary file, then rename), and every
name that becomes a file or an HDF5 group passes one rule, :func:`check_name`.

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
from pathlib import Path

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
