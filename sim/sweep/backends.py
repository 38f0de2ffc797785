"""Where a sweep's runs execute: a local process pool, or Ray (a local instance or a cluster).

A backend takes tasks (see :mod:`dr_qp_sim.sweep.worker`) and yields one record per task, in the
order the runs finish, so the caller can write each result as soon as it exists.  A backend
never raises for one run: a run's exception comes back as a failed record from the worker,
and a worker process that dies (segfault, out-of-memory kill) becomes a failed record too.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections import deque
from collections.abc import Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

import dr_qp

from .worker import execute, failure_record, init_worker

__all__ = ["SweepError", "RayNotAvailableError", "LocalBackend", "RayBackend", "make_backend", "BACKENDS"]

BACKENDS = ("local", "ray")


class SweepError(dr_qp.DrQPError):
    """A sweep cannot start or go on: a bad grid, an unusable output folder, a missing backend."""


class RayNotAvailableError(SweepError):
    """``--backend ray`` was asked for and Ray is not installed."""

    def __init__(self, cause: BaseException | None = None) -> None:
        detail = f" ({type(cause).__name__}: {cause})" if cause is not None else ""
        super().__init__(
            "the ray backend needs Ray, which is not installed" + detail + "; "
            "install the extra with: pip install 'dr_qp[ray]' (or use --backend local)"
        )


def _died(task: dict[str, Any], how: str) -> dict[str, Any]:
    return failure_record(task["run_id"], f"WorkerDied: {how}")


class LocalBackend:
    """A ``ProcessPoolExecutor`` on this machine, one run per task.

    Processes are started with ``spawn`` (pybullet is not fork-safe once connected, and a
    forked child would inherit the parent's threads and BLAS state).  At most ``workers`` tasks
    are in flight, so when a worker process dies and breaks the pool, the runs that were in
    flight are the only suspects: each is then run alone in its own process, which tells the
    run that kills its process (recorded as failed with the exit code) from the innocent ones
    (which complete normally); then a new pool takes the rest.

    Args:
        workers: number of worker processes (default ``os.cpu_count()``).
        quiet_workers: send the workers' stdout to /dev/null (pybullet prints on import).
    """

    name = "local"

    def __init__(self, workers: int | None = None, *, quiet_workers: bool = True) -> None:
        self.workers = max(1, int(workers or os.cpu_count() or 1))
        self.quiet_workers = quiet_workers
        self.context = mp.get_context("spawn")

    def describe(self) -> str:
        """One line on where the runs execute."""
        return f"local process pool, {self.workers} workers (spawn)"

    def run(self, tasks: Iterable[dict[str, Any]]) -> Iterator[dict[str, Any]]:
        """Yield a record per task as runs finish."""
        queue = deque(tasks)
        suspects: list[dict[str, Any]] = []
        while queue or suspects:
            if suspects:
                batch = suspects.copy()
                suspects.clear()
                yield from self._isolated(batch)
            if queue:
                yield from self._pool_pass(queue, suspects)

    def _pool_pass(self, queue: deque[dict[str, Any]], suspects: list[dict[str, Any]]) -> Iterator[dict[str, Any]]:
        """Run tasks from ``queue`` in one pool until it is empty or the pool breaks."""
        pool = ProcessPoolExecutor(
            max_workers=self.workers, mp_context=self.context, initializer=init_worker, initargs=(self.quiet_workers,)
        )
        inflight: dict[Future, dict[str, Any]] = {}
        broken = False
        try:
            while inflight or (queue and not broken):
                while queue and not broken and len(inflight) < self.workers:
                    task = queue.popleft()
                    try:
                        inflight[pool.submit(execute, task)] = task
                    except BrokenProcessPool:
                        queue.appendleft(task)
                        broken = True
                if not inflight:
                    break
                done, _ = wait(inflight, return_when=FIRST_COMPLETED)
                for future in done:
                    task = inflight.pop(future)
                    try:
                        record = future.result()
                    except BrokenProcessPool:
                        suspects.append(task)  # in flight when a worker died: rerun it alone
                        broken = True
                        continue
                    except Exception as exc:  # the record could not be sent back (e.g. unpicklable)
                        record = failure_record(task["run_id"], f"{type(exc).__name__}: {exc}")
                    yield record
        except BaseException:
            _kill_pool(pool)
            raise
        else:
            pool.shutdown(wait=True)

    def _isolated(self, tasks: list[dict[str, Any]]) -> Iterator[dict[str, Any]]:
        """Run each task alone in a fresh process (up to ``workers`` at once).

        A death is then that run's, and its exit code is known.
        """
        from multiprocessing.connection import wait as wait_readable

        todo = list(tasks)
        running: dict[Any, tuple[Any, dict[str, Any]]] = {}  # reading end -> (process, task)
        try:
            while todo or running:
                while todo and len(running) < self.workers:
                    task = todo.pop(0)
                    parent, child = self.context.Pipe(duplex=False)
                    proc = self.context.Process(
                        target=_isolated_main, args=(task, child, self.quiet_workers), daemon=True
                    )
                    proc.start()
                    child.close()
                    running[parent] = (proc, task)
                ready: list[Any] = wait_readable(list(running))
                for conn in ready:
                    proc, task = running.pop(conn)
                    try:
                        record = conn.recv()
                    except EOFError:  # the process ended without sending its record
                        record = None
                    conn.close()
                    proc.join()
                    if record is None:
                        code = proc.exitcode
                        how = f"killed by signal {-code}" if code is not None and code < 0 else f"exit code {code}"
                        record = _died(task, f"the worker process died while running this run ({how})")
                    yield record
        except BaseException:
            for conn, (proc, _) in running.items():
                proc.terminate()
                proc.join()
                conn.close()
            raise


def _isolated_main(task: dict[str, Any], conn: Any, quiet: bool) -> None:
    init_worker(quiet)
    conn.send(execute(task))
    conn.close()


def _kill_pool(pool: ProcessPoolExecutor) -> None:
    """Stop a pool now: cancel what has not started and terminate the worker processes."""
    processes = list(getattr(pool, "_processes", {}).values())  # not public API; no other way to stop running tasks
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in processes:
        if proc.is_alive():
            proc.terminate()
    for proc in processes:
        proc.join(timeout=5)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError as exc:
        raise RayNotAvailableError(exc) from exc
    return ray


class RayBackend:
    """Ray tasks, one run per task (``num_cpus=1``, no automatic retries).

    Uses the Ray session the process already has (``ray.init`` called by the caller), else
    joins ``address`` (shipping this checkout's ``sim`` and ``dr_qp`` packages to the cluster
    with ``runtime_env={"py_modules": ...}``; the cluster needs the dependencies installed),
    else starts a local instance with ``num_cpus=workers``.  A session it started, it shuts down
    at the end.  Ray is imported only when the backend runs.

    Args:
        workers: CPUs of a local instance (default ``os.cpu_count()``).
        address: address of an existing cluster (``"auto"``, ``"ray://host:10001"``, ...).
    """

    name = "ray"

    def __init__(self, workers: int | None = None, *, address: str | None = None) -> None:
        self.workers = max(1, int(workers or os.cpu_count() or 1))
        self.address = address
        self._ray = _import_ray()

    def describe(self) -> str:
        """One line on where the runs execute."""
        where = f"cluster at {self.address}" if self.address else f"local instance, {self.workers} CPUs"
        return f"ray ({where})"

    def _init(self) -> bool:
        ray = self._ray
        if ray.is_initialized():
            return False
        if self.address:
            import sim

            ray.init(
                address=self.address,
                runtime_env={"py_modules": [Path(sim.__file__).parent, Path(dr_qp.__file__).parent]},
                log_to_driver=False,
            )
        else:
            ray.init(num_cpus=self.workers, include_dashboard=False, log_to_driver=False)
        return True

    def run(self, tasks: Iterable[dict[str, Any]]) -> Iterator[dict[str, Any]]:
        """Yield a record per task as runs finish."""
        ray = self._ray
        started = self._init()
        remote = ray.remote(num_cpus=1, max_retries=0)(execute)
        try:
            cpus = int(ray.cluster_resources().get("CPU", self.workers))
        except Exception:  # pragma: no cover - older Ray / client mode
            cpus = self.workers
        limit = max(2, 2 * cpus)  # keep the scheduler fed without shipping every task at once
        queue = deque(tasks)
        pending: dict[Any, dict[str, Any]] = {}
        try:
            while queue or pending:
                while queue and len(pending) < limit:
                    task = queue.popleft()
                    pending[remote.remote(task)] = task
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    task = pending.pop(ref)
                    try:
                        record = ray.get(ref)
                    except Exception as exc:  # worker crashed, node died, object lost
                        record = _died(task, f"{type(exc).__name__}: {exc}".splitlines()[0])
                    yield record
        except BaseException:
            for ref in pending:
                try:
                    ray.cancel(ref, force=True)
                except Exception:  # already finished or gone
                    pass
            raise
        finally:
            if started:
                ray.shutdown()


def make_backend(name: str, workers: int | None = None, address: str | None = None) -> LocalBackend | RayBackend:
    """The backend called ``name`` (:data:`BACKENDS`)."""
    if name == "local":
        if address:
            raise SweepError("--address is for the ray backend (add --backend ray)")
        return LocalBackend(workers)
    if name == "ray":
        return RayBackend(workers, address=address)
    raise SweepError(f"backend: expected one of {', '.join(BACKENDS)}, got {name!r}")
