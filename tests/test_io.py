"""The input/output base: expressions, the name rule, atomic writes, output folders.

Expected values come from Python's own float parser, from exact arithmetic on
multiples of pi (written out by hand) or from the file system itself. Locks,
kills, full disks and read-only file systems use real processes and, where the
machine allows it, a real tmpfs in a private mount namespace (``unshare -m``).
"""

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from vdbvp.errors import VdbvpError
from vdbvp.expressions import ExpressionError, evaluate, parse_number
from vdbvp.io import BadName, WriteError, atomic_path, check_name, is_temporary, write_text
from vdbvp.app.outdir import OutputFolder, OutputFolderError, check_path

ROOT = Path(__file__).resolve().parents[1]
TWO_PI = 2 * math.pi


# ---------------------------------------------------------------- expressions
@pytest.mark.parametrize("text", ["2e-2", "1e-3", "2E+2", ".5", "5.", "-1.5E-3", "+7", "1_000.5",
                                  "0.1", "1e308", "4.9e-324"])
def test_every_float_literal_form(text):
    assert evaluate(text) == float(text)


@pytest.mark.parametrize("text", ["9**9**9", "10**10**7", "1e308*10", "exp(1000)", "2.0**5000",
                                  "(-8)**(1/3)", "0**-1", "1/0", "log(0)", "sqrt(-1)",
                                  "10**400 - 10**400"])
def test_huge_or_undefined_values_are_refused_at_once(text):
    t0 = time.perf_counter()
    with pytest.raises(ExpressionError) as exc:
        evaluate(text)
    assert time.perf_counter() - t0 < 0.05
    assert len(str(exc.value).splitlines()) == 1 and repr(text) in str(exc.value)


@pytest.mark.parametrize("text, words", [
    ("1" * 21, "more than 20 digits"), ("2*pi/" , "not a number"), ("__import__('os')", "not a"),
    ("inf", "unknown name 'inf'"), ("nan", "unknown name"), ("", "empty"), ("   ", "empty"),
    ("+".join(["1"] * 150), "too long"), ("+".join(["1"] * 60), "elements"), ("1j", "not a"),
    ("'3'", "not a"), ("-" * 190 + "1", "elements"), ("(" * 150 + "1" + ")" * 150, "too long")])
def test_bad_expressions(text, words):
    with pytest.raises(ExpressionError) as exc:
        evaluate(text)
    assert words in str(exc.value) and len(str(exc.value).splitlines()) == 1


def test_a_20_digit_integer_is_fine():
    assert evaluate("1" * 20) == float(int("1" * 20))
    with pytest.raises(ExpressionError):
        evaluate(True)


@pytest.mark.parametrize("text, period, expected", [
    ("2*pi/3 + 2*pi*10**9", TWO_PI, TWO_PI / 3),
    ("pi/3 - 2*pi*10**12", TWO_PI, math.pi / 3),
    ("2*pi*10**300 + pi/3", TWO_PI, math.pi / 3),
    ("tau*5 + 0.25", TWO_PI, 0.25),
    ("-pi/2", TWO_PI, 1.5 * math.pi),
    ("7*pi/2", math.pi, math.pi / 2),
    ("(2*pi/3)*10**9*3", TWO_PI, 0.0),
])
def test_whole_periods_drop_exactly(text, period, expected):
    """q*pi + rest with q exact: the reduction is exact up to the last rounding."""
    assert parse_number(text).reduced(period) == pytest.approx(expected, rel=1e-15, abs=1e-15)


def test_reduction_leaves_what_it_cannot_do_exactly():
    assert parse_number("2*pi/3").reduced(TWO_PI) == evaluate("2*pi/3")    # nothing to drop
    assert parse_number("1e308").reduced(TWO_PI) == 1e308   # a float: for Periodic.wrap
    assert parse_number("7.5").reduced(1.0) == 7.5          # period not a multiple of pi


# ------------------------------------------------------------------- names
@pytest.mark.parametrize("name", ["cs1", "zd1-E6", "A_b-3", "9", "a" * 64])
def test_good_names(name):
    assert check_name(name) == name


@pytest.mark.parametrize("name", ["../../ESCAPED", "/abs/path/ABSOLUTE", "cs1\n", "", "a" * 65,
                                  ".hidden", "-x", "a b", "é", "a/b", "a\\b", "x\0", 5, None])
def test_bad_names(name):
    with pytest.raises(BadName):
        check_name(name, "branch name")


# ----------------------------------------------------------- atomic writes
@pytest.mark.parametrize("mask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_writes_respect_the_umask(tmp_path, mask, mode):
    old = os.umask(mask)
    try:
        write_text(tmp_path / "a.csv", "x\n")
        with atomic_path(tmp_path / "b.png") as tmp:
            tmp.write_bytes(b"png")
        plain = tmp_path / "plain.txt"
        plain.write_text("x")                       # what open() itself gives
    finally:
        os.umask(old)
    for f in ("a.csv", "b.png", "plain.txt"):
        assert (tmp_path / f).stat().st_mode & 0o777 == mode, f


def test_a_failed_write_keeps_the_previous_file(tmp_path):
    path = tmp_path / "run.json"
    write_text(path, "old\n")
    with pytest.raises(RuntimeError):
        with atomic_path(path) as tmp:
            tmp.write_text("half")
            raise RuntimeError("stop")
    assert path.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.json"]


def test_temporary_names_are_recognised(tmp_path):
    with atomic_path(tmp_path / "fig3.h5") as tmp:
        assert is_temporary(tmp.name) and tmp.name.startswith(".fig3.h5.")
        tmp.write_bytes(b"")
    assert is_temporary(".fig3.h5.k2j_9a0b.h5")                  # the earlier mkstemp naming
    for name in ("fig3.h5", ".vdbvp.lock", ".gitignore", "run.json", ".fig3.h5.short.h5"):
        assert not is_temporary(name), name


# -------------------------------------------------------------- output folder
def test_path_checks(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    for bad, words in [("", "give a folder"), ("  ", "give a folder"), (str(f), "is a file"),
                       (str(f / "sub"), "is a file"), ("a\0b", "not a usable path")]:
        with pytest.raises(OutputFolderError) as exc:
            check_path(bad)
        assert words in str(exc.value)
    assert check_path(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()                      # checking creates nothing


def test_a_folder_with_a_previous_run_is_refused_unless_force(tmp_path):
    out = tmp_path / "out"
    (out / "a").mkdir(parents=True)
    for name in ("run.json", "cs1.csv", "fig.h5", "fig.png", "a/run.json", "a/old.csv"):
        (out / name).write_text(json.dumps({"problem": "old", "status": "complete"}))
    (out / "notes.txt").write_text("mine")
    with pytest.raises(OutputFolderError) as exc:
        OutputFolder.open(out)
    assert "previous run" in str(exc.value) and "--force" in str(exc.value)
    with OutputFolder.open(out, force=True) as folder:
        assert folder.previous == {"problem": "old", "status": "complete"}
    left = sorted(str(p.relative_to(out)) for p in out.rglob("*") if p.is_file())
    assert left == ["notes.txt"]                                # no stale result remains


def test_resume_keeps_the_results(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "run.json").write_text(json.dumps({"problem": "p", "status": "interrupted"}))
    (out / "cs1.csv").write_text("kept")
    with OutputFolder.open(out, resume=True) as folder:
        assert folder.previous["status"] == "interrupted"
        rec = folder.write_status("running", note="resumed")
    assert rec == {"problem": "p", "status": "running", "note": "resumed"}
    assert json.loads((out / "run.json").read_text()) == rec
    assert (out / "cs1.csv").read_text() == "kept"
    (out / "run.json").write_text(json.dumps({"status": "complete"}))
    with pytest.raises(OutputFolderError, match="nothing to resume"):
        OutputFolder.open(out, resume=True)
    with pytest.raises(OutputFolderError, match="not both"):
        OutputFolder.open(out, force=True, resume=True)
    with pytest.raises(OutputFolderError, match="nothing to resume"):
        OutputFolder.open(tmp_path / "empty", resume=True)


def test_names_cannot_leave_the_folder(tmp_path):
    with OutputFolder.open(tmp_path / "out") as folder:
        for bad in ("../../ESCAPED", "/abs/path/ABSOLUTE", "cs1\n"):
            with pytest.raises(BadName):
                folder.write_text(bad, ".csv", "x")
        assert folder.write_text("cs1", ".csv", "x") == tmp_path / "out" / "cs1.csv"
        with pytest.raises(ValueError):
            folder.write_status("done")
        assert (tmp_path / "out" / ".vdbvp.lock").exists()       # while open
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["cs1.csv", "out"]


def _child(code: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(code)], env=env,
                            stdout=subprocess.PIPE, text=True)


def test_a_second_run_into_a_locked_folder_is_refused(tmp_path):
    out = tmp_path / "out"
    child = _child(f"""
        import time
        from vdbvp.app.outdir import OutputFolder
        folder = OutputFolder.open({str(out)!r})
        print("locked", flush=True)
        time.sleep(60)
    """)
    try:
        assert child.stdout.readline().strip() == "locked"
        with pytest.raises(OutputFolderError, match="another vdbvp run"):
            OutputFolder.open(out)
    finally:
        child.kill()
        child.wait()
    OutputFolder.open(out).close()                  # the lock died with its process


def test_a_write_killed_by_sigkill_leaves_nothing_stale(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "fig.h5").write_bytes(b"complete")
    child = _child(f"""
        import time
        from vdbvp.io import atomic_path
        with atomic_path({str(out / "fig.h5")!r}) as tmp:
            tmp.write_bytes(b"half")
            print("writing", flush=True)
            time.sleep(60)
    """)
    try:
        assert child.stdout.readline().strip() == "writing"
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.wait()
    stale = [p.name for p in out.iterdir() if p.name.startswith(".fig.h5.")]
    assert len(stale) == 1 and is_temporary(stale[0])           # what SIGKILL leaves
    (out / ".old.csv.abcd1234.csv").write_text("left by an earlier version")
    OutputFolder.open(out).close()
    assert sorted(p.name for p in out.iterdir()) == ["fig.h5"]
    assert (out / "fig.h5").read_bytes() == b"complete"


# ------------------------------------------------- real full / read-only disks
def _mount_namespace_works() -> bool:
    if shutil.which("unshare") is None:
        return False
    r = subprocess.run(["unshare", "-m", "sh", "-c", "mount -t tmpfs -o size=64k tmpfs /mnt"],
                       capture_output=True)
    return r.returncode == 0


needs_tmpfs = pytest.mark.skipif(not _mount_namespace_works(),
                                 reason="needs unshare -m and mount (root in a container)")


def in_small_disk(tmp_path, size: str, code: str, read_only: bool = False):
    """Run ``code`` with a fresh tmpfs of ``size`` at ``tmp_path/disk`` (private mount)."""
    disk = tmp_path / "disk"
    disk.mkdir()
    script = tmp_path / "child.py"
    script.write_text(textwrap.dedent(code))
    ro = f" && mount -o remount,ro {disk}" if read_only else ""
    cmd = f"mount -t tmpfs -o size={size} tmpfs {disk}{ro} && exec {sys.executable} {script} {disk}"
    return subprocess.run(["unshare", "-m", "sh", "-c", cmd], capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=60)


@needs_tmpfs
def test_disk_full_during_a_write(tmp_path):
    """Text, HDF5 and PNG writes into a full tmpfs: one line each, the old file intact."""
    r = in_small_disk(tmp_path, "256k", """
        import json, os, sys
        from pathlib import Path
        import h5py, numpy as np
        import matplotlib; matplotlib.use("Agg"); import matplotlib.pyplot as plt
        from vdbvp.io import WriteError, atomic_path, write_text
        disk = Path(sys.argv[1])
        write_text(disk / "run.json", "complete\\n")
        def text():
            write_text(disk / "run.json", "x" * 1_000_000)
        def hdf5():
            with atomic_path(disk / "run.h5") as tmp, h5py.File(tmp, "w") as f:
                f.create_dataset("w", data=np.random.rand(200_000))
        def png():
            fig, ax = plt.subplots(figsize=(20, 20))
            ax.imshow(np.random.rand(800, 800))
            with atomic_path(disk / "run.png") as tmp:
                fig.savefig(tmp, format="png")
        errors = []
        for write in (text, hdf5, png):
            try:
                write()
                errors.append(None)
            except WriteError as exc:
                errors.append(str(exc))
        print(json.dumps({"errors": errors, "kept": (disk / "run.json").read_text(),
                          "files": sorted(os.listdir(disk))}))
    """)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for err in out["errors"]:
        assert err and "no space left on the disk" in err and "\n" not in err, err
    assert out["kept"] == "complete\n" and out["files"] == ["run.json"]


@needs_tmpfs
@pytest.mark.parametrize("size, read_only, words", [("64k", False, "free"),
                                                    ("64m", True, "read-only")])
def test_unusable_disks_are_refused_before_any_work(tmp_path, size, read_only, words):
    r = in_small_disk(tmp_path, size, """
        import sys
        from vdbvp.app.outdir import OutputFolder, OutputFolderError
        try:
            OutputFolder.open(sys.argv[1] + "/out")
        except OutputFolderError as exc:
            print(exc)
    """, read_only)
    assert r.returncode == 0, r.stderr
    assert words in r.stdout and len(r.stdout.strip().splitlines()) == 1, r.stdout


# ------------------------------------------------------------------ restart
def test_load_solution_on_a_missing_or_foreign_file(tmp_path):
    from vdbvp.app.outputs import load_solution
    from vdbvp.io import RunFileError as RestartError
    (tmp_path / "text.h5").write_text("not HDF5")
    for path, words in [(tmp_path / "none.h5", "no such file"),
                        (tmp_path / "text.h5", "cannot read"), (tmp_path, "cannot read")]:
        with pytest.raises(RestartError) as exc:
            load_solution(path, "cs1", 0)
        assert str(path) in str(exc.value) and words in str(exc.value)
        assert len(str(exc.value).splitlines()) == 1
    assert issubclass(RestartError, VdbvpError) and issubclass(WriteError, VdbvpError)
