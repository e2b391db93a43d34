"""Where the parallel parts of a run execute: in this process, or on Dask.

Every parallel part of vdbvp (type-grid rows, discovery walks, panels, sweep
slices, the panels and other run files of ``vdbvp reproduce``) is one call of
:meth:`Engine.map`: ordered results, an exception in a task re-raised here as
a one-line :class:`TaskError` naming the task, Ctrl-C cancelling everything.
Tasks are plain functions of picklable data (a system is passed as its
reference and resolved in the worker); they write no files, so a task that is
run twice (a retry after a worker died) cannot write twice: only the caller
writes what :meth:`Engine.map` returns.

:class:`SerialEngine` runs the tasks here, one after the other.
:class:`DaskEngine` runs them on a Dask cluster: an existing one
(``DaskEngine(address)``, e.g. ``tcp://host:8786`` of ``dask scheduler``) or
a local cluster of worker processes that it starts (``DaskEngine(workers=N)``).
"""

from __future__ import annotations

import abc
import logging
import signal
import time
import uuid

from ..errors import VdbvpError

CONNECT_TIMEOUT = 3.0        # s: an unreachable scheduler is reported well within 10 s
RETRIES = 1                  # reruns of a task that raised; a dead worker's tasks are rerun
                             # by the scheduler (distributed.scheduler.allowed-failures)
MAX_ADDRESS = 500


class EngineError(VdbvpError):
    """The engine cannot be used (e.g. no scheduler at the address); nothing was run."""


class TaskError(VdbvpError):
    """A task failed; the message names the task and gives the error's first line."""


class Engine(abc.ABC):
    """Runs ``fn`` over ``items``; see the module docstring."""

    @abc.abstractmethod
    def map(self, fn, items, names=None, on_result=None) -> list:
        """``[fn(item) for item in items]``, in order. ``names[i]`` names task i in
        errors (default ``fn.__name__ [i]``); ``on_result(i, result)`` is called here
        as each task finishes (progress, incremental records)."""

    def close(self) -> None:
        """Release the engine's processes and connections."""

    @abc.abstractmethod
    def describe(self) -> dict:
        """What ran the tasks, for run.json (``kind`` and, for Dask, where)."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _names(fn, items, names) -> list:
    if names is None:
        return [f"{fn.__name__} [{i}]" for i in range(len(items))]
    names = list(names)
    if len(names) != len(items):
        raise ValueError(f"{len(names)} names for {len(items)} tasks")
    return names


def _task_error(name: str, exc: BaseException) -> TaskError:
    text = " ".join(str(exc).split())
    what = text if isinstance(exc, VdbvpError) else f"{type(exc).__name__}: {text}"
    return TaskError(f"task {name} failed: {what or type(exc).__name__}")


class SerialEngine(Engine):
    """The tasks one after the other, in this process."""

    def map(self, fn, items, names=None, on_result=None) -> list:
        items = list(items)
        names = _names(fn, items, names)
        out = []
        for i, (item, name) in enumerate(zip(items, names)):
            try:
                res = fn(item)
            except Exception as exc:
                raise _task_error(name, exc) from exc
            out.append(res)
            if on_result:
                on_result(i, res)
        return out

    def describe(self) -> dict:
        return {"kind": "serial"}


class DaskEngine(Engine):
    """Tasks on a Dask cluster: at ``address`` (checked now, within
    ``CONNECT_TIMEOUT``), or a local cluster of ``workers`` processes, one thread
    each, started when the first tasks come (and stopped by :meth:`close`)."""

    def __init__(self, address: str | None = None, workers: int | None = None,
                 retries: int = RETRIES):
        if (address is None) == (workers is None):
            raise ValueError("give a scheduler address or a number of local workers")
        self.address, self.workers, self.retries = address, workers, retries
        self.client = self.cluster = None
        if address is not None:
            self.client = _connect(address)

    def _ensure(self):
        """The client; a local cluster is started here (its scheduler first, then the
        workers, so that Ctrl-C while they start finds them to stop)."""
        if self.client is None:
            import dask
            from distributed import Client, LocalCluster
            try:
                # no dashboard, so no use for the workers' statistical profiler: it
                # samples the task's stack every 10 ms (~8% of a reproduction's CPU)
                with dask.config.set({"distributed.worker.profile.enabled": False}):
                    # the scheduler's HTTP routes on a free local port
                    self.cluster = LocalCluster(
                        n_workers=0, threads_per_worker=1, processes=True,
                        dashboard_address=None,
                        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"},
                        silence_logs=logging.CRITICAL)
                    self.client = Client(self.cluster, set_as_default=False,
                                         timeout=CONNECT_TIMEOUT)
                    self.cluster.scale(self.workers)
                    self.client.wait_for_workers(self.workers)
            except BaseException:
                self._stop()
                raise
        return self.client

    def map(self, fn, items, names=None, on_result=None) -> list:
        from distributed import as_completed
        items = list(items)
        names = _names(fn, items, names)
        if not items:
            return []
        client = self._ensure()
        _one_thread_workers(client)
        token = uuid.uuid4().hex[:10]
        futures = []
        try:
            futures = [client.submit(fn, item, key=f"vdbvp-{fn.__name__}-{i}-{token}",
                                     retries=self.retries, pure=False)
                       for i, item in enumerate(items)]
            index = {f.key: i for i, f in enumerate(futures)}
            out = [None] * len(items)
            for fut in as_completed(futures, loop=client.loop):
                i = index[fut.key]
                try:
                    out[i] = fut.result()
                except Exception as exc:
                    raise _task_error(names[i], exc) from exc
                fut.release()
                if on_result:
                    on_result(i, out[i])
        except BaseException as exc:
            self._cancel(futures, hard=isinstance(exc, KeyboardInterrupt))
            raise
        return out

    def _cancel(self, futures, hard: bool) -> None:
        """Drop the tasks; on Ctrl-C a local cluster's processes are killed instead
        (a running task cannot be interrupted inside a worker)."""
        if hard and self.cluster is not None:
            self._stop()
            return
        try:
            self.client.cancel(futures, force=True)
        except Exception:       # the connection may be gone already; nothing to cancel
            pass

    def _stop(self) -> None:
        if self.cluster is not None:
            _kill_local(self.cluster)
        self.close(timeout=1)        # quick: there is nothing left to wait for

    def describe(self) -> dict:
        if self.address is not None:
            return {"kind": "dask", "scheduler": self.address}
        return {"kind": "dask-local", "workers": self.workers}

    def close(self, timeout: float = 10) -> None:
        client, cluster = self.client, self.cluster
        self.client = self.cluster = None
        for thing in (client, cluster):
            if thing is not None:
                try:
                    thing.close(timeout=timeout)
                except Exception:   # closing after the processes were killed may time out
                    pass


def _one_thread_workers(client) -> None:
    """Tasks keep per-process buffers (compiled functions, shared BVPs, Floquet's
    Jacobians): a worker with two threads would run two tasks on them at once."""
    for addr, w in client.scheduler_info().get("workers", {}).items():
        if w.get("nthreads", 1) > 1:
            raise EngineError(f"the Dask worker {addr} has {w['nthreads']} threads; vdbvp's "
                              "tasks share buffers within a process: start workers with "
                              "--nthreads 1 (more of them with --nworkers N)")


def _connect(address: str):
    """A Client of the scheduler at ``address``, or a one-line EngineError within
    ``CONNECT_TIMEOUT`` (the handshake is tried first with a hard time limit: a
    failed Client would take its own 10 s to close)."""
    if not isinstance(address, str) or not address.strip() or len(address) > MAX_ADDRESS \
            or any(c.isspace() for c in address):
        raise EngineError(f"--scheduler {str(address)[:60]!r}: give a scheduler address "
                          "such as tcp://host:8786")
    _listening(address)                # before importing distributed: it takes seconds
    import asyncio

    from distributed import Client
    from distributed.comm import connect

    async def probe():
        comm = await connect(address, timeout=CONNECT_TIMEOUT)
        await comm.close()
    t0 = time.monotonic()
    try:
        asyncio.run(asyncio.wait_for(probe(), CONNECT_TIMEOUT))
        return Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except Exception as exc:       # refused, timed out, not a Dask server, a bad address
        why = " ".join(str(exc).split())[:160] or type(exc).__name__
        if isinstance(exc, (OSError, TimeoutError)):
            what = f"no Dask scheduler answers there within {time.monotonic() - t0:.1f} s"
        elif isinstance(exc, ValueError):
            what = "not a scheduler address"
        else:
            what = "the server there does not answer as a Dask scheduler"
        raise EngineError(f"--scheduler {address}: {what} ({why}); start one with "
                          "'dask scheduler' or check the address") from None


def _listening(address: str) -> None:
    """For a tcp address (``tcp://host:port`` or ``host:port``), refuse at once where
    nothing listens (the Dask handshake would retry until its timeout)."""
    import socket
    scheme, _, loc = address.partition("://") if "://" in address else ("tcp", "", address)
    host, sep, port = loc.rpartition(":")
    if scheme != "tcp" or not sep or not port.isdigit():
        return                   # other schemes and bad addresses: the handshake says
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT):
            pass
    except ConnectionRefusedError:
        raise EngineError(f"--scheduler {address}: nothing listens there; start a scheduler "
                          "with 'dask scheduler' or check the address") from None
    except (OSError, ValueError, OverflowError):
        return                   # reported by the handshake, with its own reason


def _kill_local(cluster) -> None:
    """SIGKILL the worker processes of a local cluster, after telling their nannies
    not to start new ones. They are found as this process's spawned children (while
    the cluster starts, its nannies may not know their processes yet)."""
    import psutil
    for nanny in list(getattr(cluster, "workers", {}).values()):
        if hasattr(nanny, "close_gracefully"):
            nanny.close_gracefully(reason="vdbvp interrupted")
    kids = []
    for p in psutil.Process().children(recursive=True):
        try:
            if "multiprocessing.spawn" in " ".join(p.cmdline()):
                p.send_signal(signal.SIGKILL)
                kids.append(p)
        except psutil.Error:             # gone already
            pass
    psutil.wait_procs(kids, timeout=1.0)


def make_engine(scheduler: str | None = None, workers: int | None = None) -> Engine:
    """The engine of the command-line options: ``--scheduler ADDRESS`` (an existing
    cluster), ``--workers N`` (N > 1: a local cluster of N processes) or neither
    (serial)."""
    if scheduler is not None and workers is not None:
        raise EngineError("give --scheduler (an existing cluster) or --workers (a local "
                          "one), not both")
    if scheduler is not None:
        return DaskEngine(address=scheduler)
    if workers is not None and workers > 1:
        return DaskEngine(workers=workers)
    return SerialEngine()
