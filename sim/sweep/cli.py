"""``dr-qp sweep``: the subcommand's options and entry point."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import dr_qp

from ..config import MODE_CHOICES, FoldConfig
from ..scenarios import SCENARIO_NAMES
from .backends import BACKENDS, SweepError
from .grid import _FILE_OPTIONS, _GRID_KEYS, Grid, grid_from_settings, load_grid_file
from .report import format_table, write_reports
from .results import read_results, rebuild_results
from .runner import check_out_folder, run_sweep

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
    p.add_argument(
        "--scenarios",
        "--scenario",
        dest="scenarios",
        help=f"comma-separated scenarios, of {','.join(SCENARIO_NAMES)} (default fold)",
    )
    p.add_argument("--modes", help=f"comma-separated modes, of {','.join(MODE_CHOICES)} (default all)")
    p.add_argument("--solvers", help="comma-separated QP solvers, qp modes only (default osqp)")
    p.add_argument("--models", "--model", dest="models", help="comma-separated models: " + ", ".join(dr_qp.MODEL_NAMES))
    p.add_argument(
        "--set",
        action="append",
        metavar="NAME=V1,V2",
        help="sweep a ControllerConfig parameter, e.g. --set k_trans=10,14,20 (repeatable: every combination)",
    )
    p.add_argument("--noise", help="comma-separated sensing-noise std per coordinate, m (default 0)")
    faults = p.add_argument_group("sensing axes (the camera's faults, comma-separated values; docs' Sensing page)")
    faults.add_argument(
        "--undeclared-noise", dest="undeclared", help="off, on or off,on: the controller is not told the noise"
    )
    faults.add_argument("--outliers", help="probabilities per point and tick of a 10 cm jump, e.g. 0,0.01")
    faults.add_argument("--dropout", help="probabilities per point and tick of being unseen, e.g. 0,0.1")
    faults.add_argument("--occlusion", help="none, camera or none,camera")
    faults.add_argument("--latency", help="frame ages in control ticks, e.g. 0,3")
    faults.add_argument("--stale", help="probabilities per tick of a repeated frame, e.g. 0,0.3")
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
    p.add_argument(
        "--rebuild",
        action="store_true",
        help="rewrite results.csv and the reports from the run folders' metrics.json with this version's "
        "columns (a sweep recorded by an older version), run nothing",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def settings_from_args(args: argparse.Namespace) -> dict[str, Any]:
    """Grid-file keys from ``--grid`` overlaid with the options given on the command line."""
    settings = load_grid_file(args.grid) if getattr(args, "grid", None) else {}
    for key in [k for k in _GRID_KEYS if k != "fold"] + list(_FILE_OPTIONS):
        value = getattr(args, key, None)
        if value is not None:
            settings[key] = value
    return settings


def run(args: argparse.Namespace) -> int:
    """Entry point of ``dr-qp sweep``; returns the exit status.

    0 when every run is recorded (failed runs included), 2 on a usage error (a bad grid, an
    unusable output folder, another sweep on it, Ray missing), 130 when interrupted.
    """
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
        if args.rebuild:
            n = rebuild_results(specs, out)
            summary = write_reports(grid, out)
            print(format_table(summary))
            print(
                f"rebuilt {out}/results.csv from {n} run folders; {summary['successes']} of {summary['runs']} successful"
            )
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
