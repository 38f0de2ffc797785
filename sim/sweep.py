"""``dr-qp sweep``: the fold over a grid of modes, solvers, noise levels, obstacles, sizes and seeds.

A grid is the product of

* modes (``pinv``, ``qp-paper``, ``qp-constrained``),
* solvers (QP modes only: ``pinv`` runs once per cell whatever the solvers),
* sensing-noise standard deviations (m), obstacle off/on, nodes per cloth side,

and ``seeds`` runs per cell (seeds ``seed_start .. seed_start + seeds - 1``; a cell without
noise is deterministic and runs once, with the first seed).  It comes from the command line, from a
TOML file (``--grid FILE``, keys as the options, see ``examples/sweep.toml``), or both (the
command line wins).  Runs execute on a local process pool (default) or on Ray
(``--backend ray``); each run is deterministic given its :class:`~dr_qp_sim.experiment.FoldConfig`, so
both give the same numbers.

Output folder ``DIR``:

* ``runs/<run_id>/``: each run's ``metrics.json`` and figures (``error.txt`` when it failed),
  written as soon as the run finishes;
* ``results.csv``: one row per finished run, appended and flushed as it finishes;
  ``status`` is ``ok`` (the run completed; ``success`` says whether the fold succeeded) or
  ``failed`` (it raised, blew up or its worker died; ``error`` says why);
* ``summary.json``, ``summary.md`` and the table on the terminal: per cell, the success rate
  with its 95 % Wilson interval, the median and interquartile range of the final and phase-1
  symmetry errors (% of the side), the largest stretch, the smallest obstacle distance, the
  median controller tick time and the failures;
* ``success_vs_noise.png``, ``symmetry_error.png``.

``run_id`` is a readable slug plus a hash of the run's full FoldConfig, so re-running a command
on the same ``DIR`` skips every run already in ``results.csv`` and an interrupted sweep
resumes; if FoldConfig's defaults change, the runs get new ids and are run again.
"""

from __future__ import annotations

import argparse
import csv
import datetime as _dt
import hashlib
import itertools
import json
import math
import os
import shutil
import sys
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

import dr_qp

from .experiment import MODE_CHOICES, FoldConfig
from .sweep_backends import BACKENDS, RayNotAvailableError, SweepError, make_backend

__all__ = [
    "Grid",
    "Cell",
    "RunSpec",
    "SweepResult",
    "SweepError",
    "RayNotAvailableError",
    "run_sweep",
    "load_grid_file",
    "read_results",
    "summarise",
    "wilson_interval",
    "format_table",
    "add_parser",
    "run",
    "RESULT_FIELDS",
]

#: Columns of ``results.csv``, in order.
RESULT_FIELDS = (
    "run_id",
    "status",
    "mode",
    "solver",
    "noise",
    "obstacle",
    "nodes",
    "seed",
    "phase_time",
    "success",
    "corners_together",
    "symmetry_within_limits",
    "final_symmetry_error_fraction",
    "phase1_symmetry_error_fraction",
    "regrasp1_symmetry_error_fraction",
    "max_stretch_ratio",
    "min_obstacle_distance",
    "controller_tick_ms",
    "wall_time_s",
    "error",
    "worker",
    "finished_at",
)
_METRIC_COLUMNS = RESULT_FIELDS[RESULT_FIELDS.index("final_symmetry_error_fraction") : RESULT_FIELDS.index("error")]
_CHECK_COLUMNS = ("corners_together", "symmetry_within_limits")
#: FoldConfig fields that change only what is drawn, not what is measured: not part of run_id.
_OUTPUT_ONLY = ("gif", "gui")
#: FoldConfig fields the grid sets itself (a ``[fold]`` table may not override them).
_GRID_FIELDS = ("mode", "formulation", "solver", "noise", "obstacle", "nodes", "seed", "phase_time", "gif")
Z95 = 1.959963984540054  # two-sided 95 % normal quantile


# --------------------------------------------------------------------------- grid


@dataclass(frozen=True)
class Cell:
    """One combination of the grid's factors; ``solver`` is None for pinv.  noise: m."""

    mode: str
    solver: str | None
    noise: float
    obstacle: bool
    nodes: int

    @property
    def series(self) -> str:
        """The line a plot draws this cell on: ``pinv`` or ``qp-paper/osqp``."""
        return self.mode if self.solver is None else f"{self.mode}/{self.solver}"


@dataclass(frozen=True)
class RunSpec:
    """One run: its cell, its seed, the FoldConfig it runs and its stable id."""

    cell: Cell
    seed: int
    config: FoldConfig
    run_id: str


def run_id_for(config: FoldConfig) -> str:
    """Stable id of a run: readable slug + 10 hex digits of a hash of every FoldConfig field that
    affects the result (all but ``gif`` and ``gui``), e.g. ``qp-paper-osqp-noise0.00125-obs1-n15-s3-1a2b3c4d5e``."""
    params = {k: v for k, v in asdict(config).items() if k not in _OUTPUT_ONLY}
    digest = hashlib.sha1(json.dumps(params, sort_keys=True, default=repr).encode()).hexdigest()[:10]
    solver = config.solver if config.mode == "qp" else None
    slug = f"{config.label}-{solver or 'nosolver'}-noise{config.noise:g}-obs{int(config.obstacle)}"
    return f"{slug}-n{config.nodes}-s{config.seed}-{digest}"


@dataclass(frozen=True)
class Grid:
    """A sweep's grid.  Units: noise m, phase_time s.

    Attributes:
        modes: command-line mode names (:data:`dr_qp_sim.experiment.MODE_CHOICES`).
        solvers: QP solver names (qp modes only; pinv runs once per cell).
        noise: sensing-noise standard deviations per coordinate, m.
        obstacle: obstacle off (False) / on (True).
        nodes: nodes per cloth side (odd).
        seeds: runs per cell, seeds ``seed_start .. seed_start + seeds - 1``.  A cell without
            sensing noise is deterministic (the seed only seeds the noise): it runs once.
        seed_start: the first seed (report on seeds that were not used to tune: the fold's
            parameters were chosen on seeds 1 to 3, the committed sweeps use 100 and up).
        phase_time: FoldConfig.phase_time, s (None: FoldConfig's default).
        fold: further FoldConfig fields for every run (e.g. ``{"side": 0.5}``).
        gif: write each run's fold.gif (off by default in sweeps: it is the slow part).
    """

    modes: tuple[str, ...] = MODE_CHOICES
    solvers: tuple[str, ...] = ("osqp",)
    noise: tuple[float, ...] = (0.0,)
    obstacle: tuple[bool, ...] = (False,)
    nodes: tuple[int, ...] = (FoldConfig.nodes,)
    seeds: int = 10
    seed_start: int = 0
    phase_time: float | None = None
    fold: Mapping[str, Any] = field(default_factory=dict)
    gif: bool = False

    def __post_init__(self) -> None:
        for name in ("modes", "solvers", "noise", "obstacle", "nodes"):
            values = tuple(dict.fromkeys(getattr(self, name)))  # drop repeats, keep order
            if not values:
                raise SweepError(f"{name}: the grid needs at least one value")
            object.__setattr__(self, name, values)
        bad = [m for m in self.modes if m not in MODE_CHOICES]
        if bad:
            raise SweepError(f"modes: expected some of {', '.join(MODE_CHOICES)}, got {', '.join(map(repr, bad))}")
        if isinstance(self.seeds, bool) or not isinstance(self.seeds, int) or self.seeds < 1:
            raise SweepError(f"seeds: expected a number of seeds >= 1, got {self.seeds!r}")
        if isinstance(self.seed_start, bool) or not isinstance(self.seed_start, int) or self.seed_start < 0:
            raise SweepError(f"seed_start: expected a seed >= 0, got {self.seed_start!r}")
        clash = sorted(set(self.fold) & set(_GRID_FIELDS))
        if clash:
            raise SweepError(f"[fold] may not set {', '.join(clash)}: the grid sets them (use the grid's own keys)")
        known = {f.name for f in fields(FoldConfig)}
        unknown = sorted(set(self.fold) - known)
        if unknown:
            raise SweepError(f"[fold]: unknown FoldConfig fields {', '.join(unknown)}")
        object.__setattr__(self, "fold", dict(self.fold))

    def cells(self) -> list[Cell]:
        """Every cell, in the order of the grid's values."""
        out = []
        for mode, noise, obstacle, nodes in itertools.product(self.modes, self.noise, self.obstacle, self.nodes):
            for solver in (None,) if mode == "pinv" else self.solvers:
                out.append(Cell(mode, solver, float(noise), bool(obstacle), int(nodes)))
        return out

    def config(self, cell: Cell, seed: int) -> FoldConfig:
        """The FoldConfig of one run."""
        kwargs: dict[str, Any] = {**self.fold, "noise": cell.noise, "obstacle": cell.obstacle, "nodes": cell.nodes}
        kwargs.update(seed=seed, gif=self.gif)
        if self.phase_time is not None:
            kwargs["phase_time"] = self.phase_time
        if cell.solver is not None:
            kwargs["solver"] = cell.solver
        return FoldConfig.from_mode(cell.mode, **kwargs)

    def runs(self) -> list[RunSpec]:
        """Every run, seed by seed over all cells (an interrupted sweep has every cell started)."""
        cells = self.cells()
        specs = []
        for k, seed in enumerate(range(self.seed_start, self.seed_start + self.seeds)):
            for cell in cells:
                if cell.noise == 0.0 and k > 0:  # deterministic: one run is the cell
                    continue
                cfg = self.config(cell, seed)
                specs.append(RunSpec(cell, seed, cfg, run_id_for(cfg)))
        return specs

    def to_dict(self) -> dict[str, Any]:
        """The grid as JSON data (the keys of a grid file)."""
        d = asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}


def _split(value: Any) -> list[Any]:
    """A list from a TOML list, a scalar, or a comma-separated string."""
    if isinstance(value, str):
        return [v.strip() for v in value.split(",") if v.strip()]
    if isinstance(value, (list, tuple)):
        return list(value)
    return [value]


def _floats(value: Any, name: str) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in _split(value))
    except (TypeError, ValueError):
        raise SweepError(f"{name}: expected numbers, got {value!r}") from None
    if any(not math.isfinite(v) or v < 0 for v in out):
        raise SweepError(f"{name}: expected finite numbers >= 0, got {value!r}")
    return out


def _ints(value: Any, name: str) -> tuple[int, ...]:
    out = []
    for v in _split(value):
        try:
            number = float(v) if not isinstance(v, bool) else math.nan
        except (TypeError, ValueError):
            number = math.nan
        if not math.isfinite(number) or number != int(number):
            raise SweepError(f"{name}: expected integers, got {value!r}")
        out.append(int(number))
    return tuple(out)


_TRUE = {"on", "true", "yes", "1", "y"}
_FALSE = {"off", "false", "no", "0", "n"}


def _bools(value: Any, name: str) -> tuple[bool, ...]:
    out = []
    for v in _split(value):
        if isinstance(v, bool):
            out.append(v)
        elif str(v).strip().lower() in _TRUE:
            out.append(True)
        elif str(v).strip().lower() in _FALSE:
            out.append(False)
        else:
            raise SweepError(f"{name}: expected off/on (or false/true), got {v!r}")
    return tuple(out)


def _strs(value: Any, name: str) -> tuple[str, ...]:
    out = tuple(str(v).strip() for v in _split(value))
    if not all(out):
        raise SweepError(f"{name}: expected names, got {value!r}")
    return out


#: Keys of a grid file besides the grid's own: the sweep options they set.
_FILE_OPTIONS = ("out", "backend", "workers", "address", "retry_failed")
_GRID_KEYS = ("modes", "solvers", "noise", "obstacle", "nodes", "seeds", "seed_start", "phase_time", "gif", "fold")


def load_grid_file(path: str | Path) -> dict[str, Any]:
    """Read a TOML grid file (Python >= 3.11's ``tomllib``).

    Returns the raw table; :func:`grid_from_settings` turns it into a :class:`Grid`.
    """
    try:
        import tomllib
    except ImportError:  # pragma: no cover - Python 3.10
        raise SweepError(
            "--grid needs Python >= 3.11 (tomllib); on 3.10 give the grid as command-line options"
        ) from None
    path = Path(path)
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except FileNotFoundError:
        raise SweepError(f"--grid: no such file: {path}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"--grid: {path} is not valid TOML: {exc}") from None
    data = {k.replace("-", "_"): v for k, v in data.items()}
    unknown = sorted(set(data) - set(_GRID_KEYS) - set(_FILE_OPTIONS))
    if unknown:
        raise SweepError(
            f"--grid: {path}: unknown keys {', '.join(unknown)} (known: {', '.join(_GRID_KEYS + _FILE_OPTIONS)})"
        )
    if "fold" in data and not isinstance(data["fold"], dict):
        raise SweepError(f"--grid: {path}: [fold] must be a table of FoldConfig fields")
    return data


def grid_from_settings(settings: Mapping[str, Any]) -> Grid:
    """A :class:`Grid` from grid-file keys (lists, scalars or comma-separated strings)."""
    kwargs: dict[str, Any] = {}
    if settings.get("modes") is not None:
        kwargs["modes"] = _strs(settings["modes"], "modes")
    if settings.get("solvers") is not None:
        kwargs["solvers"] = _strs(settings["solvers"], "solvers")
    if settings.get("noise") is not None:
        kwargs["noise"] = _floats(settings["noise"], "noise")
    if settings.get("obstacle") is not None:
        kwargs["obstacle"] = _bools(settings["obstacle"], "obstacle")
    if settings.get("nodes") is not None:
        kwargs["nodes"] = _ints(settings["nodes"], "nodes")
    if settings.get("seeds") is not None:
        seeds = _ints(settings["seeds"], "seeds")
        if len(seeds) != 1:
            raise SweepError(f"seeds: expected one number of seeds, got {settings['seeds']!r}")
        kwargs["seeds"] = seeds[0]
    if settings.get("seed_start") is not None:
        (start,) = _ints(settings["seed_start"], "seed_start")
        kwargs["seed_start"] = start
    if settings.get("phase_time") is not None:
        (phase_time,) = _floats(settings["phase_time"], "phase_time")
        kwargs["phase_time"] = phase_time
    if settings.get("gif") is not None:
        kwargs["gif"] = bool(_bools(settings["gif"], "gif")[0])
    if settings.get("fold") is not None:
        kwargs["fold"] = dict(settings["fold"])
    grid = Grid(**kwargs)
    for cell in grid.cells():  # FoldConfig's own checks (odd nodes >= 5, ...), before anything starts
        grid.config(cell, 0)
    return grid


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
        "mode": spec.cell.mode,
        "solver": spec.cell.solver or "",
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
    m["regrasp1_symmetry_error_fraction"] = (m.get("phase_symmetry") or {}).get("regrasp_1", {}).get("end")
    for key in _METRIC_COLUMNS:
        row[key] = _fmt(m.get(key))
    checks = m.get("success_checks") or {}
    for key in _CHECK_COLUMNS:
        row[key] = _fmt(checks.get(key)) if key in checks else ""
    return {k: row[k] for k in RESULT_FIELDS}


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


# --------------------------------------------------------------------------- statistics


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
                "mode": cell.mode,
                "solver": cell.solver,
                "noise": cell.noise,
                "obstacle": cell.obstacle,
                "nodes": cell.nodes,
                "runs": len(found),
                "planned": len(specs),
                "completed": len(ok),
                "successes": successes,
                "success_rate": successes / len(found) if found else None,
                "success_ci95": list(ci) if ci else None,
                "deterministic": cell.noise == 0.0,
                "final_symmetry_error_pct": _quartiles(_column(ok, "final_symmetry_error_fraction"), 100.0),
                "phase1_symmetry_error_pct": _quartiles(_column(ok, "phase1_symmetry_error_fraction"), 100.0),
                "regrasp1_symmetry_error_pct": _quartiles(_column(ok, "regrasp1_symmetry_error_fraction"), 100.0),
                "corners_together": sum(r["corners_together"] == "true" for r in ok),
                "symmetry_within_limits": sum(r["symmetry_within_limits"] == "true" for r in ok),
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


# --------------------------------------------------------------------------- table, markdown, plots

_COLUMNS = (
    ("mode", "mode"),
    ("solver", "solver"),
    ("noise", "noise m"),
    ("obstacle", "obst"),
    ("nodes", "nodes"),
    ("runs", "runs"),
    ("success", "success [95% CI]"),
    ("checks", "corners / sym ok"),
    ("phase1", "fold end % [IQR]"),
    ("regrasp1", "re-grasp end % [IQR]"),
    ("final", "to-plane end % [IQR]"),
    ("stretch", "max stretch"),
    ("obst_dist", "min obst mm"),
    ("tick", "tick ms"),
    ("failures", "failed"),
)


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.0f}%"


def _spread(q: Mapping[str, Any]) -> str:
    if not q.get("n"):
        return "-"
    if q["n"] == 1:  # one run: its value, no quartiles
        return f"{q['median']:.2f}"
    return f"{q['median']:.2f} [{q['q1']:.2f}, {q['q3']:.2f}]"


def _cells_text(cell: Mapping[str, Any]) -> dict[str, str]:
    ci = cell["success_ci95"]
    if cell["success_rate"] is None:
        success = "-"
    elif cell.get("deterministic") and cell["runs"] == 1:  # one deterministic run: no interval
        success = "yes" if cell["successes"] else "no"
    else:
        success = f"{_pct(cell['success_rate'])} [{_pct(ci[0])}, {_pct(ci[1])}]"
    if cell["runs"] < cell["planned"]:
        runs = f"{cell['runs']}/{cell['planned']}"
    else:
        runs = str(cell["runs"])
    d = cell["min_obstacle_distance_m"]
    return {
        "mode": cell["mode"],
        "solver": cell["solver"] or "-",
        "noise": f"{cell['noise']:g}",
        "obstacle": "on" if cell["obstacle"] else "off",
        "nodes": str(cell["nodes"]),
        "runs": runs,
        "success": success,
        "checks": f"{cell.get('corners_together', 0)} / {cell.get('symmetry_within_limits', 0)}",
        "final": _spread(cell["final_symmetry_error_pct"]),
        "phase1": _spread(cell["phase1_symmetry_error_pct"]),
        "regrasp1": _spread(cell.get("regrasp1_symmetry_error_pct") or {}),
        "stretch": "-" if cell["max_stretch_ratio"] is None else f"{cell['max_stretch_ratio']:.3f}",
        "obst_dist": "-" if d is None else f"{1e3 * d:.1f}",
        "tick": "-" if cell["controller_tick_ms_median"] is None else f"{cell['controller_tick_ms_median']:.2f}",
        "failures": str(cell["failures"]),
    }


def format_table(summary: Mapping[str, Any], markdown: bool = False) -> str:
    """The per-cell table: aligned text for a terminal, or a markdown table."""
    rows = [_cells_text(c) for c in summary["cells"]]
    heads = [h for _, h in _COLUMNS]
    keys = [k for k, _ in _COLUMNS]
    if markdown:
        lines = ["| " + " | ".join(heads) + " |", "|" + "|".join("---" for _ in heads) + "|"]
        lines += ["| " + " | ".join(r[k] for k in keys) + " |" for r in rows]
        return "\n".join(lines)
    width = [max(len(h), *(len(r[k]) for r in rows)) if rows else len(h) for k, h in _COLUMNS]
    left = {"mode", "solver", "obstacle"}
    lines = ["  ".join(h.ljust(w) for h, w in zip(heads, width)), "  ".join("-" * w for w in width)]
    for r in rows:
        lines.append("  ".join(r[k].ljust(w) if k in left else r[k].rjust(w) for k, w in zip(keys, width)))
    return "\n".join(lines)


_LEGEND = (
    "success: successful runs / runs (a failed run counts as unsuccessful), 95 % Wilson interval; a cell "
    "without noise is deterministic and is one run (yes/no). corners / sym ok: runs whose four corners ended "
    "together / whose symmetry error was within its limit at the end of every controlled phase. "
    "Symmetry errors: % of the cloth side at the end of the first fold, of the re-grasp and of the move to "
    "the plane, median [first, third quartile] over completed runs. max stretch: largest current/rest length of a structural "
    "pair in any completed run. min obst: smallest gripper-obstacle distance in any completed run, mm "
    "(negative: penetration). tick: median of the runs' median controller tick, ms. failed: runs that "
    "raised, blew up or lost their worker."
)


def _markdown(summary: Mapping[str, Any], out: Path) -> str:
    g = summary["grid"]
    lines = [
        "# Fold sweep",
        "",
        f"Output folder: `{out}`.  Runs: {summary['runs']} of {summary['planned']}, "
        f"successes: {summary['successes']}, failures: {summary['failures']}.",
        "",
        f"Grid: modes {', '.join(g['modes'])}; solvers {', '.join(g['solvers'])} (qp modes); "
        f"noise {', '.join(f'{v:g}' for v in g['noise'])} m; obstacle "
        f"{', '.join('on' if v else 'off' for v in g['obstacle'])}; nodes {', '.join(map(str, g['nodes']))}; "
        f"{g['seeds']} seeds per noisy cell from seed {g.get('seed_start', 0)} (one run without noise); phase time {g['phase_time'] if g['phase_time'] is not None else 'default'} s"
        + (f"; FoldConfig overrides {g['fold']}" if g["fold"] else "")
        + ".",
        "",
        format_table(summary, markdown=True),
        "",
        _LEGEND,
        "",
        "![success vs noise](success_vs_noise.png)",
        "",
        "![final symmetry error](symmetry_error.png)",
        "",
    ]
    return "\n".join(lines)


def _panels(summary: Mapping[str, Any]) -> list[tuple[bool, int]]:
    g = summary["grid"]
    return [(bool(o), int(n)) for o in g["obstacle"] for n in g["nodes"]]


def _series(summary: Mapping[str, Any]) -> list[str]:
    return list(dict.fromkeys(Cell(c["mode"], c["solver"], 0.0, False, 0).series for c in summary["cells"]))


def _figure(panels: int) -> tuple[Any, list[Any]]:
    from matplotlib.figure import Figure  # no pyplot: no global state, no GUI backend

    cols = min(panels, 3)
    rows = math.ceil(panels / cols)
    fig = Figure(figsize=(5.0 * cols, 3.8 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel().tolist()
    for ax in axes[panels:]:
        ax.set_visible(False)
    return fig, axes[:panels]


def plot_success_vs_noise(summary: Mapping[str, Any], path: Path) -> None:
    """Success rate against noise, a line per mode (and solver), 95 % Wilson intervals as error bars."""
    noise = summary["grid"]["noise"]
    series, panels = _series(summary), _panels(summary)
    fig, axes = _figure(len(panels))
    width = 0.6 / max(1, len(series))
    for ax, (obstacle, nodes) in zip(axes, panels):
        for k, name in enumerate(series):
            xs, ys, lo, hi = [], [], [], []
            for c in summary["cells"]:
                cell = Cell(c["mode"], c["solver"], c["noise"], c["obstacle"], c["nodes"])
                if cell.series != name or c["obstacle"] != obstacle or c["nodes"] != nodes or not c["runs"]:
                    continue
                xs.append(noise.index(c["noise"]) + (k - (len(series) - 1) / 2) * width)
                ys.append(100 * c["success_rate"])
                if c.get("deterministic") and c["runs"] == 1:  # one deterministic run: no interval
                    lo.append(0.0)
                    hi.append(0.0)
                else:
                    lo.append(max(0.0, 100 * (c["success_rate"] - c["success_ci95"][0])))
                    hi.append(max(0.0, 100 * (c["success_ci95"][1] - c["success_rate"])))
            if xs:
                ax.errorbar(xs, ys, yerr=[lo, hi], marker="o", capsize=3, label=name)
        ax.set_xticks(range(len(noise)), [f"{1e3 * v:g}" for v in noise])
        ax.set_xlim(-0.5, len(noise) - 0.5)
        ax.set_ylim(-3, 103)
        ax.set_xlabel("sensing noise std per coordinate (mm)")
        ax.set_ylabel("success rate (%)")
        ax.set_title(f"{nodes} nodes per side, obstacle {'on' if obstacle else 'off'}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    fig.suptitle(
        "Fold success rate\n(error bars: 95 % Wilson interval; no noise: one deterministic run)", fontsize="medium"
    )
    fig.savefig(path, dpi=110)


def plot_symmetry_error(
    summary: Mapping[str, Any], rows: Mapping[str, Mapping[str, str]], grid: Grid, path: Path
) -> None:
    """Final symmetry error (% of the side) of the completed runs: a box per mode (and solver) and
    noise level, with the runs drawn over it."""
    noise = list(grid.noise)
    series, panels = _series(summary), _panels(summary)
    colours = [f"C{k % 10}" for k in range(len(series))]
    data: dict[tuple[str, float, bool, int], list[float]] = {}
    for spec in grid.runs():
        row = rows.get(spec.run_id)
        value = None if row is None or row["status"] != "ok" else _num(row["final_symmetry_error_fraction"])
        if value is not None:
            key = (spec.cell.series, spec.cell.noise, spec.cell.obstacle, spec.cell.nodes)
            data.setdefault(key, []).append(100 * value)
    fig, axes = _figure(len(panels))
    width = 0.7 / max(1, len(series))
    rng = np.random.default_rng(0)  # jitter of the points only
    for ax, (obstacle, nodes) in zip(axes, panels):
        for k, name in enumerate(series):
            for j, level in enumerate(noise):
                values = data.get((name, level, obstacle, nodes))
                if not values:
                    continue
                x = j + (k - (len(series) - 1) / 2) * width
                ax.boxplot(
                    [values],
                    positions=[x],
                    widths=0.8 * width,
                    showfliers=False,
                    patch_artist=True,
                    boxprops={"facecolor": colours[k], "alpha": 0.35},
                    medianprops={"color": colours[k]},
                )
                ax.scatter(x + rng.uniform(-0.25, 0.25, len(values)) * width, values, s=9, color=colours[k], zorder=3)
        for k, name in enumerate(series):
            ax.scatter([], [], color=colours[k], label=name)
        ax.set_xticks(range(len(noise)), [f"{1e3 * v:g}" for v in noise])
        ax.set_xlim(-0.5, len(noise) - 0.5)
        ax.set_xlabel("sensing noise std per coordinate (mm)")
        ax.set_ylabel("final symmetry error (% of side)")
        ax.set_title(f"{nodes} nodes per side, obstacle {'on' if obstacle else 'off'}")
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize="small")
    fig.suptitle("Final symmetry error of completed runs")
    fig.savefig(path, dpi=110)


def write_reports(grid: Grid, out: Path, rows: Mapping[str, Mapping[str, str]] | None = None) -> dict[str, Any]:
    """Write ``summary.json``, ``summary.md`` and the two plots from ``results.csv``; return the summary."""
    rows = read_results(out / "results.csv") if rows is None else rows
    summary = summarise(grid, rows)
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
    (out / "summary.md").write_text(_markdown(summary, out), encoding="utf-8")
    plot_success_vs_noise(summary, out / "success_vs_noise.png")
    plot_symmetry_error(summary, rows, grid, out / "symmetry_error.png")
    return summary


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


# --------------------------------------------------------------------------- command line


def add_parser(sub: argparse._SubParsersAction) -> argparse.ArgumentParser:
    """Add ``dr-qp sweep`` to the ``dr-qp`` subcommands."""
    p = sub.add_parser(
        "sweep",
        help="run the fold over a grid of modes, solvers, noise levels, obstacle, sizes and seeds",
        description="Run the collaborative fold over a grid (modes x solvers x noise x obstacle x nodes x seeds), "
        "on a local process pool or on Ray; results are written as runs finish, and re-running resumes.",
        epilog="Example: dr-qp sweep --modes pinv,qp-paper,qp-constrained --noise 0,0.00125,0.005 "
        "--seeds 10 --nodes 15 --out runs/sweep.  Re-run the same command to resume.",
    )
    d = Grid()
    p.add_argument("--grid", type=Path, help="TOML grid file (keys as these options; options given here win)")
    p.add_argument("--modes", help=f"comma-separated modes, of {','.join(MODE_CHOICES)} (default all)")
    p.add_argument("--solvers", help="comma-separated QP solvers, qp modes only (default osqp)")
    p.add_argument("--noise", help="comma-separated sensing-noise std per coordinate, m (default 0)")
    p.add_argument("--obstacle", help="off, on or off,on (default off)")
    p.add_argument("--nodes", help=f"comma-separated nodes per cloth side, odd (default {d.nodes[0]})")
    p.add_argument(
        "--seeds", type=int, help=f"runs per cell with noise (default {d.seeds}; a cell without noise runs once)"
    )
    p.add_argument("--seed-start", type=int, help="first seed (default 0; the committed sweeps report on 100 and up)")
    p.add_argument("--phase-time", type=float, help=f"duration of a moving phase, s (default {FoldConfig.phase_time})")
    p.add_argument(
        "--gif", action=argparse.BooleanOptionalAction, default=None, help="write each run's fold.gif (default off)"
    )
    p.add_argument("--backend", choices=BACKENDS, help="where runs execute (default local)")
    p.add_argument("--workers", type=int, help="worker processes / CPUs of a local Ray (default: all cores)")
    p.add_argument("--address", help="Ray cluster to join, e.g. auto or ray://host:10001 (ray backend)")
    p.add_argument("--out", type=Path, help="output folder (default runs/sweep)")
    p.add_argument("--retry-failed", action="store_true", default=None, help="run again the runs recorded as failed")
    p.add_argument("--dry-run", action="store_true", help="list the runs and how many are done, run nothing")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def settings_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """Grid-file keys from ``--grid`` overlaid with the options given on the command line."""
    settings = load_grid_file(args.grid) if getattr(args, "grid", None) else {}
    for key in _GRID_KEYS[:-1] + _FILE_OPTIONS:
        value = getattr(args, key, None)
        if value is not None:
            settings[key] = value
    return settings


def run(args: argparse.Namespace) -> int:
    """Entry point of ``dr-qp sweep``: 0 when every run is recorded (failed runs included),
    2 on a usage error (a bad grid, an unusable output folder, another sweep on it, Ray
    missing), 130 when interrupted."""
    try:
        settings = settings_from_args(args)
        grid = grid_from_settings(settings)
        out = Path(settings.get("out") or "runs/sweep")
        workers = settings.get("workers")
        if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
            raise SweepError(f"workers: expected a number >= 1, got {workers!r}")
        backend = settings.get("backend") or "local"
        specs = grid.runs()
        _warn_solvers(grid)
        if args.dry_run:
            rows = read_results(out / "results.csv")
            done = sum(s.run_id in rows for s in specs)
            for s in specs:
                print(("done  " if s.run_id in rows else "to do ") + s.run_id)
            print(f"{len(specs)} runs in {len(grid.cells())} cells, {done} done in {out}")
            return 0
        check_out_folder(out)
        print(
            f"dr-qp sweep: {len(specs)} runs in {len(grid.cells())} cells ({grid.seeds} seeds each) -> {out}",
            file=sys.stderr,
        )
        result = run_sweep(
            grid,
            out,
            backend=backend,
            workers=workers,
            address=settings.get("address"),
            progress=not args.quiet,
            retry_failed=bool(settings.get("retry_failed")),
        )
    except (SweepError, dr_qp.DrQPError) as exc:
        print(f"dr-qp sweep: error: {exc}", file=sys.stderr)
        return 2
    summary = result.summary
    print(format_table(summary))
    print(
        f"\n{len(result.executed)} runs done now, {len(result.skipped)} already done; {summary['runs']}/"
        f"{summary['planned']} recorded, {summary['successes']} successful, {summary['failures']} failed."
    )
    print(f"wrote {out}/results.csv, summary.json, summary.md, success_vs_noise.png, symmetry_error.png, runs/")
    if result.interrupted:
        print("interrupted: run the same command again to resume", file=sys.stderr)
        return 130
    return 0


def _warn_solvers(grid: Grid) -> None:
    """Say early when a solver of the grid is not installed (its runs will be recorded as failed)."""
    if all(m == "pinv" for m in grid.modes):
        return
    try:
        import qpsolvers

        available = set(qpsolvers.available_solvers)
    except Exception:  # pragma: no cover
        return
    missing = [s for s in grid.solvers if s not in available]
    if missing:
        print(
            f"dr-qp sweep: warning: solvers not installed: {', '.join(missing)} "
            f"(installed: {', '.join(sorted(available))}); their runs will fail",
            file=sys.stderr,
        )
