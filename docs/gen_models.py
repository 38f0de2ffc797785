r"""Generate the 20-seed tables of docs/models.md from the sweeps' results.

    dr-qp sweep --modes pinv --models dr,adaptive,least-squares,bandit --nodes 15 \
        --noise 0,0.00125 --seeds 20 --seed-start 100 --out runs/models15
    dr-qp sweep --modes pinv --models dr --set k_trans=16 --set k_rot=20 --nodes 15 \
        --noise 0,0.00125 --seeds 20 --seed-start 100 --out runs/best15
    dr-qp sweep --modes pinv --models bandit-kfmandb --nodes 15 --noise 0,0.00125 --seeds 20 \
        --seed-start 100 --out runs/kfmandb15
    dr-qp sweep --modes pinv --models bandit --set adaptive_min_motion=1e-6 --nodes 15 \
        --noise 0,0.00125 --seeds 20 --seed-start 100 --out runs/bandit_mm15
    python docs/gen_models.py runs/{models15,best15,kfmandb15,bandit_mm15}/results.csv

It copies the rows into ``docs/generated/models15_results.csv`` (committed, so the tables can
be regenerated without the runs: ``python docs/gen_models.py``) and writes
``docs/generated/models_table.md``: per model and noise level, the symmetry error at the end of
each controlled phase (median and the range of the middle half of the seeds, % of the side),
the successes and the median controller tick.  A cell without noise and without random draws is
deterministic and is one run.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

DOCS = Path(__file__).resolve().parent
GENERATED = DOCS / "generated"
COMBINED = GENERATED / "models15_results.csv"
PHASES = (
    ("phase1_symmetry_error_fraction", "fold"),
    ("regrasp1_symmetry_error_fraction", "re-grasp"),
    ("final_symmetry_error_fraction", "to the plane"),
)


def _label(row: dict[str, str]) -> str:
    if row["model"] == "bandit" and "adaptive_min_motion" in row["params"]:
        return "bandit (60 arms, adaptive arms with min_motion = 1e-6)"
    if row["model"] == "dr":
        return (
            "dr, k = (16, 20): best without noise" if "k_trans=16" in row["params"] else "dr, k = (20, 20): the fold's"
        )
    return {
        "adaptive": "adaptive (eta = 1e-6)",
        "least-squares": "least-squares",
        "bandit": "bandit (60 arms)",
        "bandit-kfmandb": "bandit, KF-MANDB (60 arms)",
    }[row["model"]]


def _cell(values: list[float]) -> str:
    if not values:
        return "-"
    v = 100.0 * np.asarray(values)
    if len(v) == 1:
        return f"{v[0]:.2f} %"
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return f"{med:.2f} % ({q1:.2f}-{q3:.2f})"


def models_table(rows: list[dict[str, str]]) -> str:
    """The markdown table of the rows, one line per model and noise level."""
    order = [
        "dr, k = (20, 20): the fold's",
        "dr, k = (16, 20): best without noise",
        "adaptive (eta = 1e-6)",
        "least-squares",
        "bandit (60 arms)",
        "bandit (60 arms, adaptive arms with min_motion = 1e-6)",
        "bandit, KF-MANDB (60 arms)",
    ]
    lines = [
        "| model | noise (m) | runs | success | " + " | ".join(name for _, name in PHASES) + " | tick (ms) |",
        "|" + " --- |" * (len(PHASES) + 5),
    ]
    for noise in sorted({float(r["noise"]) for r in rows}):
        for label in order:
            cell = [r for r in rows if float(r["noise"]) == noise and _label(r) == label]
            if not cell:
                continue
            ok = [r for r in cell if r["status"] == "ok"]
            phases = [_cell([float(r[key]) for r in ok if r[key] not in ("", "nan", "None")]) for key, _ in PHASES]
            ticks = [float(r["controller_tick_ms"]) for r in ok if r["controller_tick_ms"]]
            success = sum(r["success"] == "true" for r in ok)
            tick = f"{np.median(ticks):.2f}" if ticks else "-"
            lines.append(
                f"| {label} | {noise:g} | {len(cell)} | {success}/{len(cell)} | " + " | ".join(phases) + f" | {tick} |"
            )
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    """Combine the given results files (or read the committed copy) and write the table."""
    if argv:
        rows = [row for path in argv for row in csv.DictReader(Path(path).open())]
        with COMBINED.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    rows = list(csv.DictReader(COMBINED.open()))
    table = models_table(rows)
    (GENERATED / "models_table.md").write_text(table + "\n")
    print(table)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
