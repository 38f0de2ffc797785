"""Running a sweep: every run of the grid not yet recorded, written as it finishes."""

from __future__ import annotations

import shutil
import sys
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from .backends import SweepError, make_backend
from .grid import Grid, RunSpec
from .report import write_reports
from .results import _Lock, _ResultsFile, _row, _write_run_folder, read_results

# --------------------------------------------------------------------------- running


@dataclass
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes:
        out: the output folder.  summary: what ``summary.json`` holds.
        executed: run_ids run by this call, in the order they finished.
        skipped: run_ids already in results.csv (not run again).
        failed: run_ids of this call that failed.  interrupted: stopped by Ctrl-C.
    """

    out: Path
    summary: dict[str, Any]
    executed: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: list[str] = field(default_factory=list)
    interrupted: bool = False


def _task(spec: RunSpec, runner: str | None, scratch: Path) -> dict[str, Any]:
    return {"run_id": spec.run_id, "config": asdict(spec.config), "runner": runner, "scratch": str(scratch)}


class _Progress:
    """tqdm over runs, the running success rate in the postfix."""

    def __init__(self, total: int, done: Iterable[Mapping[str, str]], enabled: bool, desc: str) -> None:
        done = list(done)
        self.n = len(done)
        self.successes = sum(r["success"] == "true" for r in done)
        self.failures = sum(r["status"] == "failed" for r in done)
        self.bar: Any = None
        if enabled:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=self.n, unit="run", desc=desc, dynamic_ncols=True)
            self._postfix()

    def update(self, row: Mapping[str, str]) -> None:
        self.n += 1
        self.successes += row["success"] == "true"
        self.failures += row["status"] == "failed"
        if self.bar is not None:
            self.bar.update(1)
            self._postfix()

    def _postfix(self) -> None:
        rate = f"{100 * self.successes / self.n:.0f}% ({self.successes}/{self.n})" if self.n else "-"
        self.bar.set_postfix_str(f"success {rate}, failed {self.failures}")

    def write(self, text: str) -> None:
        if self.bar is not None:
            self.bar.write(text, file=sys.stderr)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _shorten(text: str, limit: int = 160) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


def check_out_folder(out: Path) -> None:
    """Create ``out`` and check that files can be written in it, or raise :class:`SweepError`."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = tempfile.mkdtemp(prefix=".check-", dir=out)  # results are written through temporary files
        shutil.rmtree(probe)
    except OSError as exc:
        raise SweepError(f"out: cannot write results in {out} ({exc.strerror or exc})") from None


def run_sweep(
    grid: Grid,
    out: str | Path,
    *,
    backend: str = "local",
    workers: int | None = None,
    address: str | None = None,
    progress: bool = True,
    retry_failed: bool = False,
    runner: str | None = None,
) -> SweepResult:
    """Run every run of ``grid`` not yet in ``out/results.csv``; write results as they finish.

    Args:
        grid: the :class:`Grid`.
        out: output folder (created).
        backend: ``"local"`` (process pool) or ``"ray"``.
        workers: worker processes / CPUs of a local Ray (default ``os.cpu_count()``).
        address: Ray cluster to join (ray backend).
        progress: show the progress bar (on stderr).
        retry_failed: run again the runs recorded as failed (the new row replaces the old one).
        runner: ``"module:function"`` run in the worker instead of ``run_fold`` (a test hook:
            ``function(config: FoldConfig, out: Path) -> metrics dict``; it must be importable
            in the worker process).

    Returns:
        A :class:`SweepResult`.  A Ctrl-C stops the sweep between results: what finished is
        kept, the reports are written for it, and ``interrupted`` is set.

    Raises:
        SweepError: bad output folder, another sweep on it, Ray missing.
    """
    out = Path(out)
    check_out_folder(out)
    specs = grid.runs()
    lock = _Lock(out)
    try:
        rows = read_results(out / "results.csv")
        redo = {"failed"} if retry_failed else set()
        todo = [s for s in specs if s.run_id not in rows or rows[s.run_id]["status"] in redo]
        skipped = [s.run_id for s in specs if s.run_id in rows and rows[s.run_id]["status"] not in redo]
        result = SweepResult(out, {}, skipped=skipped)
        if todo:
            engine = make_backend(backend, workers, address)
            by_id = {s.run_id: s for s in todo}
            scratch = (out / ".scratch").resolve()  # workers' temporary folders: gone even if a worker is killed
            shutil.rmtree(scratch, ignore_errors=True)
            scratch.mkdir()
            results = _ResultsFile(out / "results.csv")
            bar = _Progress(len(specs), [rows[r] for r in skipped], progress, f"sweep ({engine.name})")
            try:
                for record in engine.run(_task(s, runner, scratch) for s in todo):
                    spec = by_id[record["run_id"]]
                    _write_run_folder(out / "runs", record)
                    row = _row(spec, record)
                    results.append(row)
                    rows[spec.run_id] = row
                    result.executed.append(spec.run_id)
                    if record["status"] != "ok":
                        result.failed.append(spec.run_id)
                        bar.write(f"run {spec.run_id} failed: {_shorten(row['error'])}")
                    bar.update(row)
            except KeyboardInterrupt:
                result.interrupted = True
            finally:
                bar.close()
                results.close()
                shutil.rmtree(scratch, ignore_errors=True)
        result.summary = write_reports(grid, out, rows)
        return result
    finally:
        lock.release()
