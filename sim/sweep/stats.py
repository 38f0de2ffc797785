"""The sweep's statistics: Wilson intervals and the per-cell summary."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from .grid import Cell, Grid, RunSpec

# --------------------------------------------------------------------------- statistics


Z95 = 1.959963984540054  # two-sided 95 % normal quantile


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float] | None:
    """Wilson score interval of a binomial proportion (95 % by default); None when n = 0."""
    if n <= 0:
        return None
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    lo = 0.0 if successes == 0 else max(0.0, centre - half)  # exact ends: no -1e-17 below the rate
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return min(lo, p), max(hi, p)


def _num(value: str | None) -> float | None:
    if value is None or value == "":
        return None
    try:
        v = float(value)
    except ValueError:
        return None
    return v if math.isfinite(v) else None


def _column(rows: Iterable[Mapping[str, str]], key: str) -> list[float]:
    """The finite numbers of one column."""
    return [v for v in (_num(r[key]) for r in rows) if v is not None]


def _quartiles(values: Sequence[float], scale: float = 1.0) -> dict[str, Any]:
    if not values:
        return {"n": 0, "median": None, "q1": None, "q3": None, "iqr": None}
    q1, med, q3 = (float(v) * scale for v in np.percentile(np.asarray(values, dtype=float), [25, 50, 75]))
    return {"n": len(values), "median": med, "q1": q1, "q3": q3, "iqr": q3 - q1}


def summarise(grid: Grid, rows: Mapping[str, Mapping[str, str]]) -> dict[str, Any]:
    """Per-cell statistics of the grid's runs found in ``rows`` (see :func:`read_results`).

    Success rate: successful runs / recorded runs (a failed run counts as unsuccessful), with
    its 95 % Wilson interval.  The distributions (symmetry errors in % of the side, stretch,
    obstacle distance in m, tick time in ms) are over the runs that completed (status ok).
    """
    by_cell: dict[Cell, list[RunSpec]] = {c: [] for c in grid.cells()}
    for spec in grid.runs():
        by_cell[spec.cell].append(spec)
    cells: list[dict[str, Any]] = []
    for cell, specs in by_cell.items():
        found = [rows[s.run_id] for s in specs if s.run_id in rows]
        ok = [r for r in found if r["status"] == "ok"]
        failed = [r for r in found if r["status"] == "failed"]
        successes = sum(r["success"] == "true" for r in ok)
        ci = wilson_interval(successes, len(found))

        stretch, obstacle, tick = (
            _column(ok, k) for k in ("max_stretch_ratio", "min_obstacle_distance", "controller_tick_ms")
        )
        cells.append(
            {
                "scenario": cell.scenario,
                "mode": cell.mode,
                "solver": cell.solver,
                "model": cell.model,
                "params": dict(cell.params),
                "sensing": dict(cell.sensing),
                "noise": cell.noise,
                "obstacle": cell.obstacle,
                "nodes": cell.nodes,
                "runs": len(found),
                "planned": len(specs),
                "completed": len(ok),
                "successes": successes,
                "success_rate": successes / len(found) if found else None,
                "success_ci95": list(ci) if ci else None,
                "deterministic": cell.deterministic,
                "final_symmetry_error_pct": _quartiles(_column(ok, "final_symmetry_error_fraction"), 100.0),
                "phase1_symmetry_error_pct": _quartiles(_column(ok, "phase1_symmetry_error_fraction"), 100.0),
                "regrasp1_symmetry_error_pct": _quartiles(_column(ok, "regrasp1_symmetry_error_fraction"), 100.0),
                "quarter_error_pct": _quartiles(_column(ok, "quarter_error"), 100.0),
                "mirror_quarter_error_pct": _quartiles(_column(ok, "mirror_quarter_error"), 100.0),
                "corners_together": sum(r["corners_together"] == "true" for r in ok),
                "symmetry_within_limits": sum(r["symmetry_within_limits"] == "true" for r in ok),
                "folded": sum(r.get("folded") == "true" for r in ok),
                "folded_as_the_mirror": sum(r.get("folded_as_the_mirror") == "true" for r in ok),
                "max_stretch_ratio": max(stretch) if stretch else None,
                "min_obstacle_distance_m": min(obstacle) if obstacle else None,
                "controller_tick_ms_median": float(np.median(tick)) if tick else None,
                "failures": len(failed),
                "failure_errors": sorted({r["error"] for r in failed})[:5],
            }
        )
    total = sum(c["runs"] for c in cells)
    successes = sum(c["successes"] for c in cells)
    return {
        "grid": grid.to_dict(),
        "runs": total,
        "planned": sum(c["planned"] for c in cells),
        "successes": successes,
        "failures": sum(c["failures"] for c in cells),
        "success_rate": successes / total if total else None,
        "cells": cells,
    }
