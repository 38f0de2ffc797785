"""Writing a run's results: ``metrics.json`` and the figures, atomically, or beside the folder when the run failed."""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "FoldResult",
    "write_outputs",
    "write_outputs_atomically",
    "write_incomplete_metrics",
    "incomplete_metrics_path",
    "json_default",
]


@dataclass
class FoldResult:
    """What a run measured (``metrics`` is what ``metrics.json`` holds)."""

    metrics: dict[str, Any]
    frames: list[dict[str, Any]]
    out: Path | None = None
    positions: Any = None  #: (N, 3) true node positions at the end of the run

    @property
    def success(self) -> bool:
        """Whether the fold succeeded (``metrics["success"]``)."""
        return bool(self.metrics.get("success"))


def incomplete_metrics_path(out: str | Path) -> Path:
    """Where a failed or interrupted run into ``out`` writes what it recorded.

    ``<out>.incomplete-metrics.json`` beside the folder (``runs/fold`` ->
    ``runs/fold.incomplete-metrics.json``), never inside it.
    """
    out = Path(out)
    return out.parent / f"{out.name}.incomplete-metrics.json"


def write_incomplete_metrics(metrics: dict[str, Any], out: Path) -> Path:
    """Write a failed run's metrics to :func:`incomplete_metrics_path` (the folder is not touched)."""
    path = incomplete_metrics_path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(metrics, f, indent=1, default=json_default)
    os.replace(tmp, path)
    return path


def write_outputs_atomically(result: FoldResult, out: Path, *, gif: bool = True) -> None:
    """:func:`write_outputs` into a temporary folder beside ``out``, then put it in ``out``'s place.

    The previous outputs in ``out`` are replaced only once the new ones are complete, so a run
    that fails while writing (a full disk, a Ctrl-C during the GIF) leaves them as they were.
    An ``<out>.incomplete-metrics.json`` of an earlier failed run is removed.
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    old = out.parent / f".{out.name}.old-{os.getpid()}"
    try:
        write_outputs(result, tmp, gif=gif)
        if out.exists():
            os.replace(out, old)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old.exists() and not out.exists():
            os.replace(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)
    incomplete_metrics_path(out).unlink(missing_ok=True)


def write_outputs(result: FoldResult, out: Path, *, gif: bool = True) -> None:
    """Write ``metrics.json`` (always), ``cloth_end.npy`` and the figures (when recorded).

    ``cloth_end.npy``: the true node positions at the run's end, (N, 3) float64, m, row-major
    over the grid (node ``r * n + c``), for a pipeline's own look at the folded cloth.
    """
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "metrics.json", "w", encoding="utf-8") as f:
        json.dump(result.metrics, f, indent=1, default=json_default)
    if result.positions is not None:
        np.save(out / "cloth_end.npy", np.asarray(result.positions, dtype=np.float64))
    if result.frames and result.frames[0]["errors"] is None:  # a task without a symmetry task
        from .figures_task import write_task_figures

        write_task_figures(result, out, gif=gif)
    elif result.frames:
        from .figures import animation, fold_strip, symmetry_plot

        fold_strip(result, out / "fold.png")
        symmetry_plot(result.metrics, out / "symmetry.png")
        if gif:
            animation(result, out / "fold.gif")


def json_default(value: Any) -> Any:
    """JSON for what ``json.dump`` cannot write: arrays as lists, numpy scalars as numbers, inf and NaN as null."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return str(value)
