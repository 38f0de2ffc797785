"""The Sensing page's fault table: the fold with each camera fault, in each mode, on seeds 100 to 109.

    python docs/gen_sensing.py --run [--modes pinv,qp-paper,qp-constrained] [--seeds 100-109]
    python docs/gen_sensing.py --run --again --modes pinv   # run those again with this checkout
    python docs/gen_sensing.py            # rewrite the table from the committed runs

``--run`` runs every (fault, mode, seed) fold at 25 x 25 (the fold's defaults otherwise) on a
process pool and appends one JSON line per run to ``docs/generated/sensing_runs.jsonl``
(committed; a run already there is not run again, unless ``--again``: then its newer row is
appended, and the table uses the newest row of each fault, mode and seed).  Without ``--run`` it writes
``docs/generated/sensing_table.md`` from that file: per fault and mode, the median over the
seeds of the symmetry error at the end of each phase the robot holds (% of the side), the
largest stretch over the seeds, and the successes.  The faults are those of
:class:`dr_qp_sim.sensing.SensingConfig`, each on top of the paper's noise (1.25 mm), which the
controller is told except in the "undeclared" rows.  The seeds are not all held out:
``unseen_horizon`` (0.05 s) was chosen on seeds 100 and 101 at 15 x 15, which this table
reports too (the pair filter's fix for dropout was checked on the same two seeds); the other
sensing defaults were not tuned on the fold.
"""

from __future__ import annotations

import argparse
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

DOCS = Path(__file__).resolve().parent
RUNS = DOCS / "generated" / "sensing_runs.jsonl"
TABLE = DOCS / "generated" / "sensing_table.md"
PAPER = 0.00125
NODES = 25
#: fault -> (noise, FoldConfig.sensing)
FAULTS: dict[str, tuple[float, dict[str, Any]]] = {
    "none (told 1.25 mm)": (PAPER, {}),
    "undeclared 1.25 mm": (PAPER, {"undeclared": True}),
    "told 5 mm": (4 * PAPER, {}),
    "undeclared 5 mm": (4 * PAPER, {"undeclared": True}),
    "outliers 1 %": (PAPER, {"outliers": 0.01}),
    "dropout 10 %": (PAPER, {"dropout": 0.1}),
    "camera occlusion": (PAPER, {"occlusion": "camera"}),
    "latency 3 ticks": (PAPER, {"latency": 3}),
    "stale 30 %": (PAPER, {"stale": 0.3}),
}
MODES: dict[str, dict[str, Any]] = {
    "pinv": {"mode": "pinv"},
    "qp-paper": {"mode": "qp", "formulation": "paper", "solver": "daqp"},
    "qp-constrained": {"mode": "qp", "formulation": "constrained", "solver": "daqp"},
}
PHASES = ("fold", "regrasp_1", "to_plane")
#: The rows of the success rule of the folded cloth (phase ends as the mean over the last 0.2 s);
#: the rows without it were run before (the phase's last sample, the old rule), and a cell that
#: has rows of this rule shows only those.
RULE = "folded"


def run_one(job: tuple[str, str, int]) -> dict[str, Any]:
    """One fold; its row of ``sensing_runs.jsonl``."""
    from dr_qp_sim.experiment import FoldConfig, run_fold

    fault, mode, seed = job
    noise, sensing = FAULTS[fault]
    t0 = time.time()
    row: dict[str, Any] = {
        "fault": fault,
        "mode": mode,
        "seed": seed,
        "nodes": NODES,
        "rule": RULE,
        "commit": _commit(),
    }
    cfg = FoldConfig(nodes=NODES, noise=noise, seed=seed, gif=False, sensing=sensing, **MODES[mode])
    try:
        m = run_fold(cfg, None, progress=False).metrics
    except Exception as exc:  # a failed run is a row too
        row.update(success=False, error=f"{type(exc).__name__}: {exc}"[:300])
        return row
    series = np.array(m["symmetry_error"])
    for ph in m["phases"]:
        if ph["name"] in PHASES:
            window = series[(series[:, 0] > ph["end"] - 0.2) & (series[:, 0] <= ph["end"])][:, 1] / m["cloth_side"]
            row[ph["name"]] = m["phase_symmetry"][ph["name"]]["end_mean"]
            row[ph["name"] + "_swing"] = float(window.max() - window.min())
    row["quarter_error"] = (m.get("fold_quality") or {}).get("quarter_error")
    row["mirror_quarter_error"] = (m.get("mirror_fold_quality") or {}).get("quarter_error")
    est = m["sensing"].get("noise_estimate")
    row.update(
        success=m["success"],
        max_stretch=m["max_stretch_ratio"],
        corners=m["corner_spread_fraction"],
        noise_estimate=None if not est else est["median"],
        rejected=m["sensing"]["rejected_points"],
        error=m["error"],
        wall_s=round(time.time() - t0, 1),
    )
    return row


def _commit() -> str:
    """The checkout's commit (short), which a row records."""
    import subprocess

    done = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], cwd=DOCS, capture_output=True, text=True, check=False
    )
    return done.stdout.strip() or "unknown"


def _one_thread() -> None:
    """A worker's OpenBLAS on one thread (two workers on two cores)."""
    from dr_qp_sim.blas import set_blas_threads

    set_blas_threads(1)


def _seeds(text: str) -> list[int]:
    lo, _, hi = text.partition("-")
    return list(range(int(lo), int(hi or lo) + 1))


def table(rows: list[dict[str, Any]]) -> str:
    """The markdown table of the runs."""
    newest = {(r["fault"], r["mode"], r["seed"], r.get("rule")): r for r in rows}  # the file is in run order
    rows = list(newest.values())
    lines = [
        "| fault | mode | seeds | first fold | re-grasp | to the plane | largest stretch | success |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for fault in FAULTS:
        for mode in MODES:
            cell = [r for r in rows if r["fault"] == fault and r["mode"] == mode]
            if not cell:
                continue
            current = [r for r in cell if r.get("rule") == RULE]
            cell = current or cell
            old = "" if current else " (old rule)"
            ok = [r for r in cell if r.get("fold") is not None]

            def med(key: str, ok: list[dict[str, Any]] = ok) -> str:
                return f"{100 * float(np.median([r[key] for r in ok])):.2f} %" if ok else "-"

            stretch = f"{max(r['max_stretch'] for r in ok):.3f}" if ok else "-"
            failed = len(cell) - len(ok)
            wins = sum(bool(r.get("success")) for r in cell)
            note = f" ({failed} failed)" if failed else ""
            lines.append(
                f"| {fault} | {mode} | {len(cell)} | {med('fold')} | {med('regrasp_1')} | {med('to_plane')} "
                f"| {stretch} | {wins} of {len(cell)}{note}{old} |"
            )
    return "\n".join(lines) + "\n"


def main() -> None:
    """Run the folds (``--run``) or rewrite the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", action="store_true", help="run the folds not yet in the runs file")
    parser.add_argument("--modes", default=",".join(MODES))
    parser.add_argument("--faults", default=",".join(FAULTS), help="comma-separated fault names")
    parser.add_argument("--seeds", default="100-109", help="a seed or a range, e.g. 100-109")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--again", action="store_true", help="run the chosen folds even if they are in the runs file")
    args = parser.parse_args()
    rows = [json.loads(line) for line in RUNS.read_text().splitlines() if line.strip()] if RUNS.exists() else []
    if args.run:
        done = {(r["fault"], r["mode"], r["seed"]) for r in rows if r.get("rule") == RULE}
        jobs = [
            (f, m, s)
            for f in args.faults.split(",")
            for m in args.modes.split(",")
            for s in _seeds(args.seeds)
            if args.again or (f, m, s) not in done
        ]
        with (
            ProcessPoolExecutor(args.workers, initializer=_one_thread) as pool,
            open(RUNS, "a", encoding="utf-8") as out,
        ):
            for row in pool.map(run_one, jobs):
                out.write(json.dumps(row) + "\n")
                out.flush()
                rows.append(row)
    TABLE.write_text(table(rows), encoding="utf-8")
    print(f"wrote {TABLE} from {len(rows)} runs")


if __name__ == "__main__":
    main()
