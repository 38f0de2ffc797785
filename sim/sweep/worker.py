"""What a sweep worker process runs: one fold per task, every outcome returned as a record.

This module imports only the standard library at its top, so that :func:`init_worker` can pin
the BLAS/OpenMP thread pools to one thread *before* numpy is loaded in a fresh worker process
(N workers on N cores, one thread each: no oversubscription, and the same threading as Ray
workers, which get ``OMP_NUM_THREADS=1`` from Ray).

A task is a plain dict (picklable by any backend)::

    {"run_id": str, "config": {FoldConfig field: value}, "runner": "module:function" | None,
     "scratch": folder for the run's temporary files | None}

:func:`execute` returns a record dict::

    {"run_id", "status": "ok" | "failed", "error": str | None, "traceback": str | None,
     "metrics": dict | None, "files": {file name: bytes}, "warnings": ["count x Category: text"],
     "worker": "host:pid", "wall_s": float}

The fold writes its outputs to a private temporary folder (inside the task's ``scratch`` folder
when that exists on the worker's machine, so that the parent can remove what a killed worker
left; else in the system's temporary folder); their bytes travel back in the record
and the parent writes them to ``DIR/runs/<run_id>/``.  So a Ray worker on another machine needs
no shared file system, and a run folder is only ever written by one process.
"""

from __future__ import annotations

import importlib
import os
import shutil
import signal
import socket
import tempfile
import time
import traceback
import warnings
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["init_worker", "execute", "run_fold_runner", "failure_record", "DEFAULT_RUNNER", "THREAD_VARIABLES"]

#: Runner used when a task names none: ``run_fold`` with the task's config.
DEFAULT_RUNNER = "dr_qp_sim.sweep.worker:run_fold_runner"

#: Thread-pool sizes set to 1 in local worker processes (unless already set in the environment).
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "VECLIB_MAXIMUM_THREADS")


def init_worker(quiet: bool = True) -> None:
    """Initializer of a local worker process (``ProcessPoolExecutor(initializer=...)``).

    Pins the numeric libraries to one thread, ignores SIGINT (the parent decides what a Ctrl-C
    stops and terminates its workers itself) and, with ``quiet``, sends the process's C-level
    stdout to ``/dev/null`` and imports pybullet with stderr muted (it prints its build time on
    import), so that the parent's progress bar stays readable.  stderr is otherwise kept: a
    crashing worker still says why.
    """
    for name in THREAD_VARIABLES:
        os.environ.setdefault(name, "1")
    # the package's import has loaded numpy (and its OpenBLAS) before this runs, so the
    # variables alone come too late: set the loaded libraries too (measured: two 2-thread
    # workers on two cores made a 60-arm evaluation 9.3 ms instead of 1.7 ms)
    from ..blas import set_blas_threads

    requested = os.environ["OPENBLAS_NUM_THREADS"]
    set_blas_threads(int(requested) if requested.isdigit() and int(requested) > 0 else 1)
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    except (ValueError, OSError):  # pragma: no cover - not the main thread / no signals
        pass
    if quiet:
        from .._quiet import import_pybullet_muted

        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.close(devnull)
        import_pybullet_muted()


def run_fold_runner(config: Any, out: Path) -> dict[str, Any]:
    """The default runner: ``run_fold(config, out, progress=False)``; returns the metrics.

    Raises whatever the fold raises (its metrics, with ``error``, and figures are written to
    the fresh ``out`` first: ``keep_previous=False``).
    """
    from ..experiment import run_fold

    return run_fold(config, out, progress=False, keep_previous=False).metrics


def _resolve(runner: str | None) -> Callable[[Any, Path], dict[str, Any]]:
    """``"package.module:function"`` -> the function (imported in the worker process)."""
    module, _, name = (runner or DEFAULT_RUNNER).partition(":")
    if not name:
        raise ValueError(f"runner must be 'module:function', got {runner!r}")
    return getattr(importlib.import_module(module), name)


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def failure_record(run_id: str, error: str, tb: str | None = None, *, worker: str | None = None) -> dict[str, Any]:
    """A record for a run that produced no result (its worker died, the task was lost)."""
    return {
        "run_id": run_id,
        "status": "failed",
        "error": error,
        "traceback": tb,
        "metrics": None,
        "files": {},
        "warnings": [],
        "worker": worker,
        "wall_s": None,
    }


def execute(task: dict[str, Any]) -> dict[str, Any]:
    """Run one task and return its record; never raises except on KeyboardInterrupt.

    Everything else a run can throw (the fold's own errors, a simulation blow-up, a solver that
    is not installed, SystemExit, MemoryError) becomes ``status="failed"`` with the error text
    and traceback; whatever metrics and figures the run wrote before failing are returned too.
    A KeyboardInterrupt is re-raised: it is the operator stopping the sweep, not the run failing,
    and recording it would make a resumed sweep skip the run.
    """
    wall0 = time.perf_counter()
    tmp = _scratch(task.get("scratch"))
    record: dict[str, Any] = failure_record(task.get("run_id", "?"), "not run", worker=_worker_name())
    try:
        with warnings.catch_warnings(record=True) as caught:  # kept with the run, off the terminal
            warnings.simplefilter("always")
            try:
                from ..experiment import FoldConfig

                config = FoldConfig(**task["config"])
                metrics = _resolve(task.get("runner"))(config, tmp)
                record.update(status="ok", error=None, metrics=_plain(metrics))
            except KeyboardInterrupt:
                raise
            except BaseException as exc:  # the record is the error report
                record.update(status="failed", error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())
                record["metrics"] = _read_metrics(tmp)
        counts = Counter(f"{w.category.__name__}: {w.message}" for w in caught)
        record["warnings"] = [f"{n} x {text}" for text, n in counts.items()]
        record["files"] = {f.name: f.read_bytes() for f in sorted(tmp.iterdir()) if f.is_file()}
    except KeyboardInterrupt:
        raise
    except BaseException as exc:  # reading the outputs failed; still report
        record.update(status="failed", error=f"{type(exc).__name__}: {exc}", traceback=traceback.format_exc())
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        record["wall_s"] = time.perf_counter() - wall0
    return record


def _scratch(folder: str | None) -> Path:
    """A fresh temporary folder, in ``folder`` if it exists here (a Ray node elsewhere: no)."""
    if folder and os.path.isdir(folder):
        try:
            return Path(tempfile.mkdtemp(prefix="run_", dir=folder))
        except OSError:
            pass
    return Path(tempfile.mkdtemp(prefix="dr_qp_sweep_"))


def _read_metrics(folder: Path) -> dict[str, Any] | None:
    """The metrics a failed run wrote before raising, if any."""
    import json

    try:
        return json.loads((folder / "metrics.json").read_text(encoding="utf-8"))
    except Exception:  # absent or unreadable: no metrics
        return None


def _plain(metrics: Any) -> dict[str, Any] | None:
    """The metrics as JSON data (numpy scalars and arrays -> Python), so any backend can ship them."""
    import json

    if metrics is None:
        return None
    return json.loads(json.dumps(dict(metrics), default=lambda v: v.tolist() if hasattr(v, "tolist") else str(v)))
