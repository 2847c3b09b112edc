"""Executors: run cells and report each as it finishes, locally or on Ray.

Every executor has one signature, :data:`Executor`::

    executor(cells, models_dir, on_done, *, workers, address) -> None

It runs :func:`train.benchmark.cell.run_cell` on each cell (SB3 run directories under
``models_dir/<key>``) and calls ``on_done(cell, result, None)`` or ``on_done(cell, None, error)``
in the driver as each one finishes, in completion order. A failing cell does not stop the others;
KeyboardInterrupt stops the executor (running cells are cancelled). ``workers`` is the number of
parallel processes (serial: ignored); ``address`` a Ray cluster (Ray only; None elsewhere).
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from pathlib import Path
from typing import Any, Protocol

from train.benchmark.cell import run_cell
from train.benchmark.plan import Cell

__all__ = ["EXECUTORS", "Executor", "OnDone", "run_process", "run_ray", "run_serial"]


@contextlib.contextmanager
def _single_threaded_env() -> Iterator[None]:
    """Workers inherit one BLAS/OpenMP thread each: W workers on W cores, no oversubscription."""
    names = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    old = {n: os.environ.get(n) for n in names}
    for n in names:
        os.environ.setdefault(n, "1")
    try:
        yield
    finally:
        for n, v in old.items():
            if v is None:
                os.environ.pop(n, None)
            else:
                os.environ[n] = v


def _stop_worker(signum: int, frame: Any) -> None:
    """SIGTERM in a pool worker (the driver stopping its cells): exit now, but release this process's
    multiprocessing locks first (a tqdm bar makes one), else the resource tracker reports them as
    leaked semaphores when the driver exits. ``_exit_function`` is what a worker's normal exit runs."""
    import multiprocessing.util

    with contextlib.suppress(Exception):
        multiprocessing.util._exit_function()
    os._exit(128 + signum)


def _worker_init(driver: int) -> None:
    """Start of every pool worker: ignore Ctrl-C (the driver gets it too and stops its workers, so a
    worker prints no traceback of its own) and exit as soon as the driver is gone, even after a
    ``kill -9`` that gave it no chance to stop them: a daemon thread watches the parent pid (a POSIX
    orphan is re-parented; on Windows the parent pid never changes, and this watch never fires)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _stop_worker)
    parent = driver if os.name == "posix" else os.getppid()

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(0.5)
        os._exit(1)  # no cleanup to wait for: the driver, which owns the results, is dead

    threading.Thread(target=watch, name="hmrc-watch-driver", daemon=True).start()


OnDone = Callable[[Cell, dict[str, Any] | None, BaseException | None], None]


class Executor(Protocol):
    """The one signature of every executor (see the module docstring)."""

    def __call__(
        self, cells: list[Cell], models_dir: str, on_done: OnDone, *, workers: int = 1, address: str | None = None
    ) -> None: ...


def run_serial(
    cells: list[Cell], models_dir: str, on_done: OnDone, *, workers: int = 1, address: str | None = None
) -> None:
    """In this process, in order (for debugging)."""
    for c in cells:
        try:
            res = run_cell(c, models_dir)
        except Exception as e:
            on_done(c, None, e)
        else:
            on_done(c, res, None)


def run_process(
    cells: list[Cell], models_dir: str, on_done: OnDone, *, workers: int = 1, address: str | None = None
) -> None:
    """A local pool of ``workers`` spawned processes, one BLAS thread each."""
    import multiprocessing

    # spawn: a clean interpreter per worker (no forked threads, locks or torch state)
    ctx = multiprocessing.get_context("spawn")
    n = max(1, min(workers, len(cells)))
    ex = ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=_worker_init, initargs=(os.getpid(),))
    try:
        with _single_threaded_env():  # workers start at submit and inherit the environment
            futures: dict[Future, Cell] = {ex.submit(run_cell, c.to_dict(), models_dir): c for c in cells}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for f in done:
                err = f.exception()
                if isinstance(err, KeyboardInterrupt):
                    raise err
                on_done(futures[f], None if err else f.result(), err)
    except BaseException:
        procs = list((getattr(ex, "_processes", None) or {}).values())  # shutdown() forgets them
        ex.shutdown(wait=False, cancel_futures=True)
        for p in procs:  # stop the running cells now rather than wait for them
            p.terminate()
        for p in procs:
            p.join(timeout=10)
            if p.is_alive():  # stuck in C code that never returns to the SIGTERM handler
                p.kill()
                p.join(timeout=10)
        # the pool's manager thread now sees its workers gone and releases the pool's queues and
        # locks, so the resource tracker has no "leaked semaphore" to report when the driver exits
        ex.shutdown(wait=True)
        raise
    ex.shutdown(wait=True)


@contextlib.contextmanager
def _loopback_only() -> Iterator[None]:
    """Make the local Ray instance that ``ray.init`` starts listen on 127.0.0.1 only.

    ``ray.init(_node_ip_address="127.0.0.1")`` alone does not: on Linux Ray 2.61 replaces a loopback
    node address by the machine's routable one unless its constant ``ENABLE_RAY_CLUSTER`` is off
    (``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, read when ray is imported), and its GCS and raylet then
    listen on every interface. So that constant is off while ``ray.init`` runs (and the variable set
    for the processes it starts); with the node address 127.0.0.1 every Ray server binds to it.
    """
    from ray._private import ray_constants

    name = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
    old_env, old_flag = os.environ.get(name), getattr(ray_constants, "ENABLE_RAY_CLUSTER", None)
    os.environ[name] = "0"
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = old_flag
        if old_env is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = old_env


def run_ray(
    cells: list[Cell], models_dir: str, on_done: OnDone, *, workers: int = 1, address: str | None = None
) -> None:
    """Ray tasks of one CPU each: on the cluster at ``address`` (this checkout's packages shipped to
    it), or on a local instance of ``workers`` CPUs started (and stopped) here; a Ray already
    initialised by the caller is used and left running."""
    if importlib.util.find_spec("ray") is None:
        raise RuntimeError("--executor ray needs Ray: pip install -e '.[cluster]' (from the checkout)")
    import ray

    started = not ray.is_initialized()
    if started:
        kw: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
        if address is None:  # a local instance on this machine, reachable from it only
            kw["num_cpus"] = workers
            kw["_node_ip_address"] = "127.0.0.1"
        else:  # a cluster: ship this checkout's packages (the nodes need the dependencies only)
            import agents
            import hmrc_env
            import train

            mods = [str(Path(m.__file__).parent) for m in (hmrc_env, agents, train)]
            kw["runtime_env"] = {"py_modules": mods}
        with _loopback_only() if address is None else contextlib.nullcontext():
            ray.init(address=address, **kw)
    try:
        # a crashed worker (killed, out of memory, os._exit) gets its cell a second try; an exception
        # raised by the cell is its result and is not retried (Ray's default retry_exceptions=False)
        task = ray.remote(num_cpus=1, max_retries=1)(run_cell)
        refs = {task.remote(c.to_dict(), models_dir): c for c in cells}
        pending = list(refs)
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for r in done:
                    try:
                        res = ray.get(r)
                    except ray.exceptions.RayError as e:  # the task raised, or its worker died
                        on_done(refs[r], None, e)
                    else:
                        on_done(refs[r], res, None)
        except BaseException:
            for r in pending:
                ray.cancel(r, force=True)
            raise
    finally:
        if started:
            ray.shutdown()


#: name -> executor; the order is the CLI's (process is the default).
EXECUTORS: dict[str, Executor] = {"process": run_process, "ray": run_ray, "serial": run_serial}
