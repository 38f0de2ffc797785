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

from .backends import BACKENDS, RayNotAvailableError, SweepError, make_backend
from .cli import add_parser, run, settings_from_args
from .grid import Cell, Grid, RunSpec, grid_from_settings, load_grid_file, run_id_for
from .report import format_table, plot_success_vs_noise, plot_symmetry_error, write_reports
from .results import RESULT_FIELDS, read_results, rebuild_results
from .runner import SweepResult, check_out_folder, run_sweep
from .stats import summarise, wilson_interval

__all__ = [
    "BACKENDS",
    "make_backend",
    "settings_from_args",
    "grid_from_settings",
    "run_id_for",
    "plot_success_vs_noise",
    "plot_symmetry_error",
    "write_reports",
    "check_out_folder",
    "Grid",
    "Cell",
    "RunSpec",
    "SweepResult",
    "SweepError",
    "RayNotAvailableError",
    "run_sweep",
    "load_grid_file",
    "read_results",
    "rebuild_results",
    "summarise",
    "wilson_interval",
    "format_table",
    "add_parser",
    "run",
    "RESULT_FIELDS",
]
