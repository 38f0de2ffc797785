"""The sweep's records: ``results.csv`` (one flushed row per run), run folders and the lock."""

from __future__ import annotations

import csv
import datetime as _dt
import json
import math
import os
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .backends import SweepError
from .grid import RunSpec

#: Columns of ``results.csv``, in order.
RESULT_FIELDS = (
    "run_id",
    "status",
    "scenario",
    "mode",
    "solver",
    "model",
    "params",
    "sensing",
    "noise",
    "obstacle",
    "nodes",
    "seed",
    "phase_time",
    "success",
    "corners_together",
    "symmetry_within_limits",
    "folded",
    "folded_as_the_mirror",
    "final_symmetry_error_fraction",
    "phase1_symmetry_error_fraction",
    "regrasp1_symmetry_error_fraction",
    "quarter_error",
    "mirror_quarter_error",
    "corner_spread_fraction",
    "max_stretch_ratio",
    "min_obstacle_distance",
    "controller_tick_ms",
    "final_task_error",
    "final_task_error_per_point",
    "covered_fraction",
    "time_to_threshold",
    "collisions",
    "wall_time_s",
    "error",
    "worker",
    "finished_at",
)
_METRIC_COLUMNS = RESULT_FIELDS[RESULT_FIELDS.index("final_symmetry_error_fraction") : RESULT_FIELDS.index("error")]
_CHECK_COLUMNS = ("corners_together", "symmetry_within_limits", "folded", "folded_as_the_mirror")
#: the phase-end columns: the phase's ``end_mean`` (the mean over its last 0.2 s, what success reads)
_PHASE_COLUMNS = {
    "phase1_symmetry_error_fraction": "fold",
    "regrasp1_symmetry_error_fraction": "regrasp_1",
    "final_symmetry_error_fraction": "to_plane",
}

# --------------------------------------------------------------------------- results.csv


def _fmt(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return str(value)


def _row(spec: RunSpec, record: Mapping[str, Any]) -> dict[str, str]:
    m = record.get("metrics") or {}
    row = {
        "run_id": spec.run_id,
        "status": record["status"],
        "scenario": spec.cell.scenario,
        "mode": spec.cell.mode,
        "solver": spec.cell.solver or "",
        "model": spec.cell.model,
        "params": " ".join(f"{k}={v!r}" for k, v in spec.cell.params),
        "sensing": " ".join(f"{k}={v!r}" for k, v in spec.cell.sensing),
        "noise": repr(spec.cell.noise),
        "obstacle": "on" if spec.cell.obstacle else "off",
        "nodes": str(spec.cell.nodes),
        "seed": str(spec.seed),
        "phase_time": repr(float(spec.config.phase_time)),
        "success": _fmt(bool(m.get("success")) and record["status"] == "ok"),
        "error": " ".join(str(record.get("error") or "").split()),  # one line
        "worker": record.get("worker") or "",
        "finished_at": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
    m = dict(m)
    phases = m.get("phase_symmetry") or {}
    for key, phase in _PHASE_COLUMNS.items():
        m[key] = (phases.get(phase) or {}).get("end_mean")
    m["quarter_error"] = (m.get("fold_quality") or {}).get("quarter_error")
    m["mirror_quarter_error"] = (m.get("mirror_fold_quality") or {}).get("quarter_error")
    for key in _METRIC_COLUMNS:
        row[key] = _fmt(m.get(key))
    checks = m.get("success_checks") or {}
    for key in _CHECK_COLUMNS:
        row[key] = _fmt(checks.get(key)) if key in checks else ""
    return {k: row[k] for k in RESULT_FIELDS}


def rebuild_results(specs: list[RunSpec], out: Path) -> int:
    """Write ``out/results.csv`` again from the run folders, with this version's columns.

    Each run's row is made from its recorded ``runs/<run_id>/metrics.json`` (what the version
    that ran it measured and judged; nothing is run again), keeping the worker and the time of
    the old row where there is one.  A run without a metrics file stays not done.

    Returns:
        The number of rows written.
    """
    old = read_results(out / "results.csv")
    rows = []
    for spec in specs:
        folder = out / "runs" / spec.run_id
        if not (folder / "metrics.json").is_file():
            continue
        metrics = json.loads((folder / "metrics.json").read_text(encoding="utf-8"))
        status = "failed" if (folder / "error.txt").is_file() else "ok"
        row = _row(spec, {"status": status, "metrics": metrics, "error": metrics.get("error")})
        before = old.get(spec.run_id) or {}
        row.update({k: before[k] for k in ("worker", "finished_at") if before.get(k)})
        rows.append(row)
    tmp = out / f".results.csv.tmp{os.getpid()}"
    with open(tmp, "w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=RESULT_FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, out / "results.csv")
    return len(rows)


def read_results(path: str | Path) -> dict[str, dict[str, str]]:
    """Rows of ``results.csv`` by run_id (a later row for a run_id replaces an earlier one).

    Rows that are incomplete (a sweep killed in the middle of writing one) are ignored, so the
    run they belong to counts as not done.
    """
    path = Path(path)
    if not path.exists():
        return {}
    rows: dict[str, dict[str, str]] = {}
    with open(path, newline="", encoding="utf-8") as f:
        for row in csv.DictReader(f):
            if None in row or any(v is None for v in row.values()):  # too many / too few fields
                continue
            if row.get("status") in ("ok", "failed") and row.get("run_id") and row.get("finished_at"):
                rows[row["run_id"]] = row
    return rows


class _ResultsFile:
    """``results.csv`` opened for appending: one flushed, fsynced row per finished run."""

    def __init__(self, path: Path) -> None:
        self.path = path
        exists = path.exists() and path.stat().st_size > 0
        if exists:
            with open(path, newline="", encoding="utf-8") as f:
                header = next(csv.reader(f), [])
            if tuple(header) != RESULT_FIELDS:
                raise SweepError(
                    f"{path} has other columns than this version writes ({', '.join(header)}); use another --out folder"
                )
            with open(path, "rb") as f:  # a row cut short by a kill: end it, so ours starts on a new line
                f.seek(-1, os.SEEK_END)
                ends_with_newline = f.read(1) in (b"\n", b"\r")
        self.file = open(path, "a", newline="", encoding="utf-8")
        if exists and not ends_with_newline:
            self.file.write("\r\n")
        self.writer = csv.DictWriter(self.file, fieldnames=RESULT_FIELDS)
        if not exists:
            self.writer.writeheader()
            self._flush()

    def append(self, row: Mapping[str, str]) -> None:
        self.writer.writerow(row)
        self._flush()

    def _flush(self) -> None:
        self.file.flush()
        os.fsync(self.file.fileno())

    def close(self) -> None:
        self.file.close()


def _write_run_folder(runs_dir: Path, record: Mapping[str, Any]) -> Path:
    """Write a run's files to ``runs/<run_id>/`` (through a temporary folder, then a rename)."""
    final = runs_dir / record["run_id"]
    tmp = runs_dir / f".{record['run_id']}.tmp{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    files = dict(record.get("files") or {})
    if "metrics.json" not in files and record.get("metrics") is not None:
        files["metrics.json"] = json.dumps(record["metrics"], indent=1).encode()
    if record.get("warnings"):
        files["warnings.txt"] = ("\n".join(record["warnings"]) + "\n").encode()
    if record["status"] != "ok":
        files["error.txt"] = (str(record.get("error")) + "\n\n" + str(record.get("traceback") or "")).encode()
    for name, data in files.items():
        (tmp / Path(name).name).write_bytes(data)
    if final.exists():
        shutil.rmtree(final)
    os.replace(tmp, final)
    return final


class _Lock:
    """An exclusive lock on ``DIR/.sweep.lock``: two sweeps must not append to one results.csv."""

    def __init__(self, out: Path) -> None:
        self.file = open(out / ".sweep.lock", "a+")
        try:
            import fcntl
        except ImportError:  # pragma: no cover - not POSIX: no lock
            return
        try:
            fcntl.flock(self.file.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self.file.close()
            raise SweepError(f"another sweep is writing to {out} (it holds {out / '.sweep.lock'})") from None

    def release(self) -> None:
        self.file.close()
