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


def cells(rows: list[dict[str, Any]]) -> dict[tuple[str, str], tuple[list[dict[str, Any]], bool]]:
    """``{(fault, mode): (runs, of the current rule)}``.

    The runs are the newest row of each seed, of the current rule where the cell has such rows.
    """
    newest = {(r["fault"], r["mode"], r["seed"], r.get("rule")): r for r in rows}  # the file is in run order
    rows = list(newest.values())
    out = {}
    for fault in FAULTS:
        for mode in MODES:
            cell = [r for r in rows if r["fault"] == fault and r["mode"] == mode]
            if cell:
                current = [r for r in cell if r.get("rule") == RULE]
                out[(fault, mode)] = (current or cell, bool(current))
    return out


def table(rows: list[dict[str, Any]]) -> str:
    """The markdown table of the runs."""
    lines = [
        "| fault | mode | seeds | first fold | re-grasp | to the plane | largest stretch | success |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (fault, mode), (cell, current) in cells(rows).items():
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


def _median(cell: list[dict[str, Any]], key: str) -> float:
    return float(np.median([r[key] for r in cell if r.get(key) is not None]))


def findings(rows: list[dict[str, Any]]) -> dict[str, str]:
    """The numbers the Sensing page quotes of the table, as sentences keyed by fault (pinv rows).

    Each compares a fault's medians at the first fold's and the re-grasp's end with the row
    without the fault (``none``; for the 5 mm rows the declared 5 mm row), the larger of the two
    ratios, and the successes; ``modes`` says how far the QP modes' runs are from pinv's.
    """
    table_cells = cells(rows)

    def pinv(fault: str) -> list[dict[str, Any]]:
        return table_cells[(fault, "pinv")][0]

    def ends(fault: str) -> str:
        return " and ".join(f"{100 * _median(pinv(fault), p):.2f} %" for p in ("fold", "regrasp_1"))

    def ratio(fault: str, base: str) -> str:
        r = max(_median(pinv(fault), p) / _median(pinv(base), p) for p in ("fold", "regrasp_1"))
        return f"at most {r:.2f} times"

    def wins(fault: str) -> str:
        cell = pinv(fault)
        return f"{sum(bool(r.get('success')) for r in cell)} of {len(cell)}"

    none, big = "none (told 1.25 mm)", "told 5 mm"
    occ = pinv("camera occlusion")
    missed = sorted(100 * r["quarter_error"] for r in occ if not r.get("success") and r.get("quarter_error"))
    mirror = max(100 * r["mirror_quarter_error"] for r in occ if r.get("mirror_quarter_error"))
    out = {
        "outliers": (
            f"{ends('outliers 1 %')} of the side against {ends(none)} without them (pinv), "
            f"{ratio('outliers 1 %', none)} those; {wins('outliers 1 %')} folds succeed."
        ),
        "latency": (
            f"{ends('latency 3 ticks')} (pinv), {ratio('latency 3 ticks', none)} the run without latency; "
            f"{wins('latency 3 ticks')} succeed."
        ),
        "occlusion": (
            f"{ends('camera occlusion')} against {ends(none)} (pinv), {ratio('camera occlusion', none)} those, "
            f"with the largest stretch {max(r['max_stretch'] for r in occ):.3f}; {wins('camera occlusion')} "
            f"succeed. The others end with quarter errors of {', '.join(f'{q:.2f}' for q in missed)} % against the "
            f"mirror's {mirror:.2f} % (the rule allows 1.1 times it)."
        ),
        "undeclared": (
            f"1.25 mm ends the first fold and the re-grasp at {ends('undeclared 1.25 mm')} against {ends(none)} "
            f"when declared ({ratio('undeclared 1.25 mm', none)} those); 5 mm at {ends('undeclared 5 mm')} "
            f"against {ends(big)} ({ratio('undeclared 5 mm', big)}; pinv). At 5 mm "
            f"{wins('undeclared 5 mm')} succeed undeclared and {wins(big)} declared."
        ),
        "dropout_stale": (
            f"dropout ends the first fold and the re-grasp at {ends('dropout 10 %')}, stale frames at "
            f"{ends('stale 30 %')} (pinv), {ratio('dropout 10 %', none)} and {ratio('stale 30 %', none)} the row "
            f"without them; {wins('dropout 10 %')} and {wins('stale 30 %')} succeed."
        ),
    }
    gaps, differing = {}, {}
    for mode in ("qp-paper", "qp-constrained"):
        per_fault = {}
        for fault in FAULTS:
            by_seed = {r["seed"]: r for r in pinv(fault)}
            worst = 0.0
            for r in table_cells[(fault, mode)][0]:
                other = by_seed.get(r["seed"])
                for p in ("fold", "regrasp_1"):
                    if other is not None and r.get(p) is not None and other.get(p) is not None:
                        worst = max(worst, abs(r[p] - other[p]))
            per_fault[fault] = worst
        gaps[mode] = max(per_fault.values())
        differing[mode] = [f for f, gap in per_fault.items() if gap > 1e-6]  # 1e-4 % of the side
    won = {key: sum(bool(r.get("success")) for r in cell) for key, (cell, _) in table_cells.items()}
    apart = {
        mode: max(abs(won[(f, mode)] - won[(f, "pinv")]) for f in FAULTS if (f, mode) in won and (f, "pinv") in won)
        for mode in ("qp-paper", "qp-constrained")
    }
    out["modes"] = (
        f"Run for run, the paper QP's first fold and re-grasp end within {100 * gaps['qp-paper']:.1e} % of the side "
        f"of pinv's, the constrained QP's within {100 * gaps['qp-constrained']:.2f} %; in any row their successes "
        f"differ from pinv's by at most {apart['qp-paper']} and {apart['qp-constrained']}. The constrained QP "
        f"differs by more than 1e-4 % of the side only in the rows {', '.join(differing['qp-constrained'])}."
    )
    return out


def write_findings(rows: list[dict[str, Any]]) -> None:
    """``sensing_<key>.md``, each without a final newline (the page includes them in list items)."""
    for key, sentence in findings(rows).items():
        (DOCS / "generated" / f"sensing_{key}.md").write_text(sentence, encoding="utf-8")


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
    write_findings(rows)
    print(f"wrote {TABLE} and the findings it quotes from {len(rows)} runs")


if __name__ == "__main__":
    main()
