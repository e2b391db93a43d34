"""Ctrl-C (or SIGTERM) stops a run within 2 s at any stage, leaving complete files
and run.json ``status: interrupted`` (real processes, real signals)."""
import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _default_sigint():
    # a test run started in the background (``cmd &``, nohup) ignores SIGINT, and a
    # child inherits that; the run under test is a foreground command: Ctrl-C reaches it
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _start(*args):
    return subprocess.Popen([sys.executable, "-m", "vdbvp", *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint)


def _interrupt(proc, wait_for, timeout=120, sig=signal.SIGINT):
    """Send ``sig`` once ``wait_for()`` holds; return (seconds to exit, stderr)."""
    t_end = time.time() + timeout
    while not wait_for():
        assert proc.poll() is None, proc.communicate()[1]
        assert time.time() < t_end, "the run never reached the stage to interrupt"
        time.sleep(0.05)
    t0 = time.perf_counter()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=30)
    return time.perf_counter() - t0, err


def _record(out):
    try:
        return json.loads((out / "run.json").read_text())
    except (OSError, ValueError):
        return None


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_interrupt_during_continuation(tmp_path, sig):
    out = tmp_path / "fig8"
    proc = _start("run", "problems/fig8.yaml", "--out", str(out), "--quiet")
    took, err = _interrupt(proc, lambda: (_record(out) or {}).get("branches"), sig=sig)
    assert proc.returncode == 130 and "interrupted" in err, err
    assert took < 2.0, took
    rec = _record(out)
    assert rec["status"] == "interrupted"
    assert 1 <= len(rec["branches"]) < 6
    for b in rec["branches"]:                 # every finished curve is complete on disk
        rows = list(csv.DictReader(open(out / b["csv"])))
        assert len(rows) == b["points"]
    assert not [p for p in out.iterdir() if p.name.startswith(".")]   # no temporary files


def _workers(pid):
    """The worker processes of a local Dask cluster started by process ``pid``."""
    import psutil
    try:
        kids = psutil.Process(pid).children(recursive=True)
    except psutil.NoSuchProcess:
        return []
    out = []
    for k in kids:
        try:
            if "resource_tracker" not in " ".join(k.cmdline()):
                out.append(k)
        except psutil.Error:
            pass
    return out


def test_interrupt_during_the_type_grid_with_workers(tmp_path):
    import psutil
    out = tmp_path / "fig3"
    proc = _start("run", "problems/fig3.yaml", "--out", str(out), "--quiet", "--workers", "2")
    t, seen = [], []

    def in_grid():                        # two worker processes are up: the grid has begun
        if not t:
            kids = _workers(proc.pid)
            if len(kids) >= 2 and (_record(out) or {}).get("status") == "running":
                t.append(time.time())
                seen.extend(kids)
        return bool(t) and time.time() - t[0] > 0.5
    took, err = _interrupt(proc, in_grid)
    assert proc.returncode == 130, err
    assert took < 2.0, took
    rec = _record(out)
    assert rec is not None and rec["status"] == "interrupted"
    assert "discovery" not in rec                 # stopped inside the type grid
    gone, alive = psutil.wait_procs(seen, timeout=1.0)
    assert not alive, f"worker processes left behind: {alive}"


def test_an_interrupt_in_casadi_wrapper_code_is_sent_again():
    """SWIG runs some of CasADi's Python wrapper code (DM_from_array, shape) while it
    matches arguments and discards what it raises: an interrupt raised there was lost
    (the run went on to the end). The handler sends the signal again instead, and
    raises it once it lands outside CasADi's module."""
    from vdbvp.app import cli
    saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    scope = {"__name__": "casadi.casadi", "sys": sys}
    exec("def here():\n    return sys._getframe()", scope)
    try:
        cli._terminate_as_interrupt()
        stop = signal.getsignal(signal.SIGTERM)
        with pytest.raises(KeyboardInterrupt):
            stop(signal.SIGTERM, sys._getframe())           # our code: raised at once
        t0, returned = time.perf_counter(), []
        with pytest.raises(KeyboardInterrupt):
            returned.append(stop(signal.SIGTERM, scope["here"]()))   # CasADi's: returns ...
            time.sleep(2)                                            # ... and comes back here
        assert returned == [None] and time.perf_counter() - t0 < 1
    finally:
        for s, h in saved.items():
            signal.signal(s, h)
