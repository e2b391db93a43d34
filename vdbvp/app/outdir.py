"""The output folder of a run: checked before any work, locked while in use.

:meth:`OutputFolder.open` refuses, with one line, a path that is empty, a file,
not writable (read-only file system, no permission) or on a nearly full disk;
takes an exclusive lock (``.vdbvp.lock``, ``fcntl.flock``, removed on close) so
that two runs never write into one folder at once; removes the hidden temporary files that a
killed write left behind; and refuses a folder holding another run's results
(its ``run.json``) unless ``force`` (the old results are removed first, so no
stale file remains) or ``resume`` (they are kept for the runner to continue).
``run.json`` carries ``status``: running, complete, interrupted or failed.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import shutil
import tempfile
from pathlib import Path

from ..errors import VdbvpError
from ..io import WriteError, check_name, is_temporary, write_json, write_text

LOCK_NAME = ".vdbvp.lock"
RECORD = "run.json"
STATUSES = ("running", "complete", "interrupted", "failed")
RESULT_SUFFIXES = (".csv", ".h5", ".png", ".pdf", ".svg", ".json")   # what a run writes
MIN_FREE_BYTES = 16 << 20
MAX_PATH = 4096


class OutputFolderError(VdbvpError, OSError):
    """The output folder cannot be used; nothing has been computed or written."""


def check_path(path, what: str = "--out") -> Path:
    """``path`` as a Path if it can be an output folder (it need not exist yet);
    else a one-line OutputFolderError. Nothing is created."""
    text = os.fspath(path) if isinstance(path, (str, os.PathLike)) else None
    if not isinstance(text, str) or not text.strip():
        raise OutputFolderError(f"{what} {path!r}: give a folder name")
    if "\0" in text or len(text) > MAX_PATH:
        raise OutputFolderError(f"{what} {text[:60]!r}: not a usable path")
    p = Path(text)
    if p.exists() and not p.is_dir():
        raise OutputFolderError(f"{what} {p}: is a file, not a folder; give a folder")
    parent = p
    while not parent.exists():            # the nearest existing ancestor will hold it
        parent = parent.parent
    if not parent.is_dir():
        raise OutputFolderError(f"{what} {p}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        why = "read-only file system" if os.statvfs(parent).f_flag & os.ST_RDONLY else \
            "no permission"
        raise OutputFolderError(f"{what} {p}: {parent} is not writable ({why})")
    return p


class OutputFolder:
    """An open, locked output folder; use as a context manager (or call close())."""

    def __init__(self, path: Path, lock_fd: int | None, previous: dict | None):
        self.path, self._lock_fd, self.previous = path, lock_fd, previous

    @classmethod
    def open(cls, path, force: bool = False, resume: bool = False,
             what: str = "--out") -> "OutputFolder":
        """Check, create and lock the folder; see the module docstring."""
        if force and resume:
            raise OutputFolderError(f"{what} {path}: give --force or --resume, not both")
        p = check_path(path, what)
        try:
            p.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise OutputFolderError(f"{what} {p}: cannot create the folder "
                                    f"({exc.strerror or exc})") from None
        _probe(p, what)
        lock_fd = _lock(p, what)
        try:
            remove_temporaries(p)
            previous = _read_record(p / RECORD)
            if previous is not None and not (force or resume):
                raise OutputFolderError(
                    f"{what} {p}: holds the results of a previous run (problem "
                    f"{previous.get('problem', '?')}, status {previous.get('status', '?')}); "
                    "use --force to replace them, --resume to finish that run, or another "
                    "folder")
            if resume and (previous is None or previous.get("status") == "complete"):
                raise OutputFolderError(f"{what} {p}: nothing to resume (" + (
                    "no run.json" if previous is None else "that run is complete") + ")")
            if force and previous is not None:
                remove_results(p)
        except BaseException:
            os.close(lock_fd)
            raise
        return cls(p, lock_fd, previous)

    # ---- writing
    def file(self, name: str, suffix: str = "") -> Path:
        """The path of ``name + suffix`` inside the folder; ``name`` passes the name rule,
        so nothing can be written outside the folder."""
        return self.path / (check_name(name, "output name") + suffix)

    def sub(self, name: str) -> "OutputFolder":
        """A subfolder (a panel's), covered by this folder's lock."""
        sub = self.file(name)
        try:
            sub.mkdir(exist_ok=True)
        except OSError as exc:
            raise WriteError(f"{sub}: cannot create the folder ({exc.strerror or exc})") from None
        return OutputFolder(sub, None, _read_record(sub / RECORD))

    def write_text(self, name: str, suffix: str, text: str) -> Path:
        path = self.file(name, suffix)
        write_text(path, text)
        return path

    def write_json(self, name: str, obj) -> Path:
        path = self.file(name, ".json")
        write_json(path, obj)
        return path

    def record(self) -> dict | None:
        """The run.json as it is on disk now (None if there is none)."""
        return _read_record(self.path / RECORD)

    def write_status(self, status: str, **fields) -> dict:
        """Set ``status`` (and ``fields``) in run.json, keeping what the runner wrote."""
        if status not in STATUSES:
            raise ValueError(f"status {status!r} is not one of {STATUSES}")
        rec = self.record() or {}
        rec.update(fields, status=status)
        write_json(self.path / RECORD, rec)
        return rec

    def close(self) -> None:
        """Release the lock and remove its file (while still holding it)."""
        if self._lock_fd is not None:
            if _same_file(self._lock_fd, self.path / LOCK_NAME):
                with contextlib.suppress(OSError):
                    os.unlink(self.path / LOCK_NAME)
            os.close(self._lock_fd)          # releases the flock
            self._lock_fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _probe(p: Path, what: str) -> None:
    """Write a small file, so that a read-only file system is found before any work."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".vdbvp-probe-", dir=p)
        try:
            os.write(fd, b"x" * 4096)
        finally:
            os.close(fd)
            os.unlink(probe)
    except OSError as exc:
        why = "the disk is full" if exc.errno in (errno.ENOSPC, errno.EDQUOT) else \
            "read-only file system" if exc.errno == errno.EROFS else exc.strerror or str(exc)
        raise OutputFolderError(f"{what} {p}: cannot write there ({why})") from None
    free = shutil.disk_usage(p).free
    if free < MIN_FREE_BYTES:
        raise OutputFolderError(f"{what} {p}: only {free // 1024} KiB free on its disk "
                                f"(a run needs at least {MIN_FREE_BYTES >> 20} MiB)")


def _lock(p: Path, what: str) -> int:
    """An fd holding ``flock`` on ``p/.vdbvp.lock``. The file is removed when the folder
    is closed, so after locking check that the path still names the locked file (else
    another run removed it meanwhile: lock the new one)."""
    path = p / LOCK_NAME
    for _ in range(5):
        try:
            fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
        except OSError as exc:
            raise OutputFolderError(f"{what} {p}: cannot create its lock file "
                                    f"({exc.strerror or exc})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise OutputFolderError(f"{what} {p}: another vdbvp run is writing into this "
                                        "folder; wait for it to finish or choose another "
                                        "folder") from None
            raise OutputFolderError(f"{what} {p}: cannot lock it ({exc.strerror or exc})") \
                from None
        if _same_file(fd, path):
            return fd
        os.close(fd)
    raise OutputFolderError(f"{what} {p}: cannot lock it (its lock file keeps changing)")


def _same_file(fd: int, path: Path) -> bool:
    try:
        a, b = os.fstat(fd), os.stat(path)
    except OSError:
        return False
    return (a.st_dev, a.st_ino) == (b.st_dev, b.st_ino)


def _read_record(path: Path) -> dict | None:
    try:
        text = path.read_text()
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError):
        return {"status": "unreadable"}
    try:
        rec = json.loads(text)
    except ValueError:
        return {"status": "unreadable"}
    return rec if isinstance(rec, dict) else {"status": "unreadable"}


def _folders(p: Path) -> list:
    """The folder and its direct subfolders that hold a run (panels)."""
    return [p] + sorted(d for d in p.iterdir() if d.is_dir() and not d.is_symlink()
                        and (d / RECORD).exists())


def remove_temporaries(p: Path) -> list:
    """Remove the temporary files a killed write left (``.<name>.<random>.tmp...``)."""
    removed = []
    for d in [p] + [d for d in p.iterdir() if d.is_dir() and not d.is_symlink()]:
        for f in d.iterdir():
            if f.is_file() and is_temporary(f.name):
                with contextlib.suppress(FileNotFoundError):
                    f.unlink()
                removed.append(f)
    return removed


def remove_results(p: Path) -> list:
    """Remove what a previous run wrote (CSV, HDF5, PNG, JSON) so no stale file stays."""
    removed = []
    for d in _folders(p):
        for f in d.iterdir():
            if f.is_file() and not f.is_symlink() and f.suffix in RESULT_SUFFIXES:
                try:
                    f.unlink()
                except OSError as exc:
                    raise OutputFolderError(f"{f}: cannot remove the previous run's file "
                                            f"({exc.strerror or exc})") from None
                removed.append(f)
    return removed
