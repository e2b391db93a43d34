"""The Dask engine with a real cluster: a scheduler and a worker started here as
separate processes (``python -m distributed.cli.dask_scheduler`` / ``dask_worker``,
as ``dask scheduler`` / ``dask worker`` would), a sweep run on it by the command
line and compared with the serial run, a worker killed in the middle of a task,
and the engine's own contract (order, errors, an unreachable scheduler)."""
import contextlib
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import assert_same_results, vdbvp_cli
from vdbvp.app.engine import DaskEngine, EngineError, SerialEngine, TaskError, make_engine

ROOT = Path(__file__).resolve().parents[1]


def _spawn(*args, log):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", *args], cwd=ROOT, env=env, stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """The scheduler address of a one-worker cluster (the worker under a nanny, which
    starts a new worker process if it dies)."""
    with _cluster(tmp_path_factory.mktemp("cluster"), nthreads=1) as address:
        yield address


@contextlib.contextmanager
def _cluster(d, nthreads: int):
    from distributed import Client
    log = open(d / "cluster.log", "w")
    sched = _spawn("distributed.cli.dask_scheduler", "--scheduler-file", d / "s.json",
                   "--host", "127.0.0.1", "--port", "0", "--no-dashboard", log=log)
    procs = [sched]
    try:
        t_end = time.time() + 60
        while not (d / "s.json").exists():
            assert sched.poll() is None and time.time() < t_end, (d / "cluster.log").read_text()
            time.sleep(0.1)
        time.sleep(0.2)
        address = json.loads((d / "s.json").read_text())["address"]
        procs.append(_spawn("distributed.cli.dask_worker", address, "--nworkers", "1",
                            "--nthreads", str(nthreads), "--no-dashboard", "--local-directory", d,
                            log=log))
        with Client(address, timeout=30) as c:
            c.wait_for_workers(1, timeout=60)
        yield address
    finally:
        for p in reversed(procs):            # the processes this fixture started
            p.send_signal(signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                p.kill()
        log.close()


@pytest.mark.slow
def test_a_sweep_on_a_cluster_equals_the_serial_run(cluster, mini_sweep, tmp_path):
    f, serial = mini_sweep
    out = tmp_path / "dask"
    r = vdbvp_cli("run", f, "--out", out, "--quiet", "--scheduler", cluster)
    assert r.returncode == 0, r.stderr
    assert_same_results(serial, out)
    rec = json.loads((out / "run.json").read_text())
    assert rec["engine"] == {"kind": "dask", "scheduler": cluster}
    assert json.loads((serial / "run.json").read_text())["engine"] == {"kind": "serial"}


def _processing(client, prefix):
    return {w: keys for w, keys in client.processing().items()
            if any(str(k).startswith(prefix) for k in keys)}


@pytest.mark.slow
def test_a_worker_killed_mid_task_is_survived(cluster, mini_sweep, tmp_path):
    """SIGKILL the worker while it computes a slice: its nanny starts a new one, the
    scheduler gives it the task again, and the run ends with the serial results
    (no slice lost, none twice: only the client writes, from the results it got)."""
    from distributed import Client
    f, serial = mini_sweep
    out = tmp_path / "killed"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    run = subprocess.Popen([sys.executable, "-m", "vdbvp", "run", str(f), "--out", str(out),
                            "--quiet", "--scheduler", cluster], cwd=ROOT, env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        with Client(cluster, timeout=30) as c:
            t_end = time.time() + 120
            busy = {}
            while not busy:
                assert run.poll() is None and time.time() < t_end, run.communicate()
                busy = _processing(c, "vdbvp-plane_task")
                time.sleep(0.05)
            time.sleep(1.0)                          # well inside the task
            (worker,) = busy
            pid = c.run(os.getpid, workers=[worker])[worker]
            os.kill(pid, signal.SIGKILL)             # the worker process our fixture started
            stdout, stderr = run.communicate(timeout=300)
            assert worker not in c.scheduler_info()["workers"]   # a new worker did the rest
    finally:
        if run.poll() is None:
            run.kill()
    assert run.returncode == 0, stderr
    assert_same_results(serial, out)


def _square(x):
    if x == 3:
        raise ValueError("three is refused")
    return x * x


def _worker_profiling(_):
    import dask
    return dask.config.get("distributed.worker.profile.enabled")


@pytest.mark.slow
def test_engines_return_results_in_order_and_name_a_failed_task():
    seen = []
    with SerialEngine() as serial, DaskEngine(workers=2) as local:
        for eng in (serial, local):
            seen.clear()
            assert eng.map(_square, [4, 1, 2, 0], on_result=lambda i, r: seen.append((i, r))) \
                == [16, 1, 4, 0]
            assert sorted(seen) == [(0, 16), (1, 1), (2, 4), (3, 0)]
            with pytest.raises(TaskError, match=r"^task cell 3 failed: ValueError: three is "
                                                r"refused$"):
                eng.map(_square, [1, 3], names=["cell 1", "cell 3"])
        assert local.describe() == {"kind": "dask-local", "workers": 2}
        # the local workers' stack sampler is off (nothing shows its samples)
        assert local.map(_worker_profiling, [0, 1]) == [False, False]
    assert isinstance(make_engine(None, None), SerialEngine)
    assert isinstance(make_engine(None, 1), SerialEngine)
    with pytest.raises(EngineError, match="not both"):
        make_engine("tcp://127.0.0.1:8786", 2)


def test_an_unreachable_scheduler_is_one_line_and_nothing_is_written(mini_file, tmp_path):
    with socket.socket() as s:                       # a port with nothing listening
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    out = tmp_path / "never"
    t0 = time.perf_counter()
    r = vdbvp_cli("run", mini_file, "--out", out, "--scheduler", f"tcp://127.0.0.1:{port}")
    took = time.perf_counter() - t0
    assert r.returncode == 2 and took < 10, (took, r.stderr)
    assert r.stderr == f"vdbvp: error: --scheduler tcp://127.0.0.1:{port}: nothing listens " \
        "there; start a scheduler with 'dask scheduler' or check the address\n"
    assert not out.exists()


def test_a_server_that_never_answers_is_given_up_within_the_timeout():
    from vdbvp.app.engine import CONNECT_TIMEOUT
    with socket.socket() as s:                       # accepts connections, says nothing
        s.bind(("127.0.0.1", 0))
        s.listen(4)
        address = f"tcp://127.0.0.1:{s.getsockname()[1]}"
        t0 = time.perf_counter()
        with pytest.raises(EngineError, match=f"^--scheduler {address}: no Dask scheduler "
                                              r"answers there within \d+\.\d s") as err:
            make_engine(address)
        assert time.perf_counter() - t0 < CONNECT_TIMEOUT + 2
    # the message gives the time it waited (3.0 s on a quiet machine, 3.1 s on a busy one)
    waited = float(re.search(r"within (\d+\.\d) s", str(err.value)).group(1))
    assert CONNECT_TIMEOUT - 0.05 <= waited < CONNECT_TIMEOUT + 2


@pytest.mark.parametrize("args, needle", [
    (["--scheduler", "not an address"], "is not a scheduler address"),
    (["--scheduler", "tcp://127.0.0.1:1", "--workers", "2"], "not both"),
    (["--scheduler", "nonsense://x"], "not a scheduler address (unknown address scheme"),
])
def test_bad_engine_options(capsys, mini_file, args, needle):
    from vdbvp.app.cli import main
    try:
        code = main(["run", str(mini_file), "--out", str(mini_file.parent / "x"), *args])
    except SystemExit as exc:                # argparse refuses the option itself
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2 and needle in err and err.count("\n") == 1, err
    assert not (mini_file.parent / "x").exists()


@pytest.mark.slow
def test_a_worker_with_two_threads_is_refused_before_any_task(tmp_path, mini_sweep):
    """Tasks share buffers within a process: a two-thread worker could run two on them
    at once. One line naming the worker and the fix, exit 2, nothing run."""
    f, _ = mini_sweep
    with _cluster(tmp_path, nthreads=2) as address:
        r = vdbvp_cli("run", f, "--out", tmp_path / "out", "--quiet", "--scheduler", address)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "has 2 threads" in r.stderr and "--nthreads 1" in r.stderr
