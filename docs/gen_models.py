r"""Generate the 20-seed tables of docs/models.md from the sweeps' results.

    dr-qp sweep --modes pinv --set k_trans=0,4,8,12,16,20,24 --set k_rot=0,4,8,12,16,20,24 \
        --nodes 15 --noise 0 --seeds 1 --out runs/grid49
    dr-qp sweep --modes pinv --models dr,adaptive,least-squares,bandit --nodes 15 \
        --noise 0,0.00125 --seeds 20 --seed-start 100 --out runs/models15
    dr-qp sweep --modes pinv --models dr --set k_trans=KT --set k_rot=KR --nodes 15 \
        --noise 0,0.00125 --seeds 20 --seed-start 100 --out runs/best15   # the grid's best (below)
    dr-qp sweep --modes pinv --models bandit-kfmandb --nodes 15 --noise 0,0.00125 --seeds 20 \
        --seed-start 100 --out runs/kfmandb15
    dr-qp sweep --modes pinv --models bandit --set adaptive_min_motion=1e-6 --nodes 15 \
        --noise 0,0.00125 --seeds 20 --seed-start 100 --out runs/bandit_mm15
    python docs/gen_models.py --grid runs/grid49/results.csv \
        runs/{models15,best15,kfmandb15,bandit_mm15}/results.csv

It copies the rows into ``docs/generated/models15_grid.csv`` and
``docs/generated/models15_results.csv`` (committed, so the tables can be regenerated without
the runs: ``python docs/gen_models.py``) and writes:

* ``docs/generated/models_best.md``: the best fixed arm of the 49, chosen on the noise-free
  grid (:func:`best_arm`; one deterministic run each, so no seed of the report is used);
* ``docs/generated/models_table.md``: per model and noise level, the symmetry error at the end
  of each controlled phase (median and the range of the middle half of the seeds, % of the
  side), the successes and the median controller tick.  A cell without noise and without random
  draws is deterministic and is one run;
* ``docs/generated/models_versus.md``: each bandit's median per phase against the best fixed
  arm's, with the ratio (the bandit papers' claim is a ratio within 1.1).
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

DOCS = Path(__file__).resolve().parent
GENERATED = DOCS / "generated"
COMBINED = GENERATED / "models15_results.csv"
GRID = GENERATED / "models15_grid.csv"
PHASES = (
    ("phase1_symmetry_error_fraction", "fold"),
    ("regrasp1_symmetry_error_fraction", "re-grasp"),
    ("final_symmetry_error_fraction", "to the plane"),
)
#: the fold's own rigidity decay (``dr_qp_sim.config.FoldConfig``), k_trans = k_rot = 20 /m
FOLD_K = (20.0, 20.0)
BANDITS = (
    "bandit (60 arms)",
    "bandit (60 arms, adaptive arms with min_motion = 1e-6)",
    "bandit, KF-MANDB (60 arms)",
)
#: the bandit papers' claim: within 10 % of the best fixed arm
WITHIN = 1.1


def _params(row: dict[str, str]) -> dict[str, float]:
    """``k_trans=16.0 k_rot=20.0`` -> ``{"k_trans": 16.0, "k_rot": 20.0}``."""
    return {k: float(v) for k, v in (p.split("=") for p in row["params"].split())}


def _k(row: dict[str, str]) -> tuple[float, float]:
    p = _params(row)
    return p.get("k_trans", FOLD_K[0]), p.get("k_rot", FOLD_K[1])


def best_arm(grid: list[dict[str, str]]) -> tuple[float, float]:
    """The best of the 49 diminishing-rigidity arms without noise: ``(k_trans, k_rot)``, 1/m.

    Among the arms whose run succeeds (all of them when none does), the lowest mean over the
    three phases of each phase's end divided by the smallest end any of them reaches, so that
    every phase counts alike (the move to the plane's ends are many times the others').  One
    deterministic run per arm: the report's seeds take no part in the choice.
    """
    ok = [r for r in grid if r["status"] == "ok"]
    wins = [r for r in ok if r["success"] == "true"] or ok
    least = [min(float(r[key]) for r in wins) for key, _ in PHASES]
    return _k(min(wins, key=lambda r: float(np.mean([float(r[key]) / m for (key, _), m in zip(PHASES, least)]))))


def _label(row: dict[str, str], best: tuple[float, float]) -> str:
    if row["model"] == "bandit" and "adaptive_min_motion" in row["params"]:
        return "bandit (60 arms, adaptive arms with min_motion = 1e-6)"
    if row["model"] == "dr":
        k = _k(row)
        name = f"dr, k = ({k[0]:g}, {k[1]:g}): "
        if k == FOLD_K:
            return name + ("the fold's, best without noise" if k == best else "the fold's")
        return name + ("best without noise" if k == best else "another arm")
    return {
        "adaptive": "adaptive (eta = 1e-6)",
        "least-squares": "least-squares",
        "bandit": "bandit (60 arms)",
        "bandit-kfmandb": "bandit, KF-MANDB (60 arms)",
    }[row["model"]]


def _values(cell: list[dict[str, str]], key: str) -> list[float]:
    return [float(r[key]) for r in cell if r["status"] == "ok" and r[key] not in ("", "nan", "None")]


def _cell(values: list[float]) -> str:
    if not values:
        return "-"
    v = 100.0 * np.asarray(values)
    if len(v) == 1:
        return f"{v[0]:.2f} %"
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return f"{med:.2f} % ({q1:.2f}-{q3:.2f})"


def _order(best: tuple[float, float]) -> list[str]:
    fold = f"dr, k = ({FOLD_K[0]:g}, {FOLD_K[1]:g}): the fold's"
    arms = (
        [fold + ", best without noise"]
        if best == FOLD_K
        else [fold, f"dr, k = ({best[0]:g}, {best[1]:g}): best without noise"]
    )
    return arms + ["adaptive (eta = 1e-6)", "least-squares", *BANDITS]


def models_table(rows: list[dict[str, str]], best: tuple[float, float]) -> str:
    """The markdown table of the rows, one line per model and noise level."""
    lines = [
        "| model | noise (m) | runs | success | " + " | ".join(name for _, name in PHASES) + " | tick (ms) |",
        "|" + " --- |" * (len(PHASES) + 5),
    ]
    for noise in sorted({float(r["noise"]) for r in rows}):
        for label in _order(best):
            cell = [r for r in rows if float(r["noise"]) == noise and _label(r, best) == label]
            if not cell:
                continue
            ok = [r for r in cell if r["status"] == "ok"]
            phases = [_cell(_values(cell, key)) for key, _ in PHASES]
            ticks = [float(r["controller_tick_ms"]) for r in ok if r["controller_tick_ms"]]
            success = sum(r["success"] == "true" for r in ok)
            tick = f"{np.median(ticks):.2f}" if ticks else "-"
            lines.append(
                f"| {label} | {noise:g} | {len(cell)} | {success}/{len(cell)} | " + " | ".join(phases) + f" | {tick} |"
            )
    return "\n".join(lines)


def versus_table(rows: list[dict[str, str]], best: tuple[float, float]) -> str:
    """Each bandit's median per phase and noise, with its ratio to the best fixed arm's (bold: within 1.1)."""
    best_label = _order(best)[0 if best == FOLD_K else 1]
    lines = [
        "| noise | phase | best fixed arm | " + " | ".join(BANDITS) + " |",
        "|" + " --- |" * (len(BANDITS) + 3),
    ]
    for noise in sorted({float(r["noise"]) for r in rows}):
        at = [r for r in rows if float(r["noise"]) == noise]
        ref_cell = [r for r in at if _label(r, best) == best_label]
        for key, phase in PHASES:
            ref = float(np.median(_values(ref_cell, key)))
            cells = []
            for label in BANDITS:
                values = _values([r for r in at if _label(r, best) == label], key)
                if not values:
                    cells.append("-")
                    continue
                med = float(np.median(values))
                text = f"{100 * med:.2f} % ({med / ref:.2f})"
                cells.append(f"**{text}**" if med <= WITHIN * ref else text)
            lines.append(f"| {noise:g} m | {phase} | {100 * ref:.2f} % | " + " | ".join(cells) + " |")
    within = sum(c.startswith("**") for line in lines[2:] for c in line.split(" | "))
    total = len(lines[2:]) * len(BANDITS)
    return "\n".join(lines) + f"\n\nWithin {WITHIN:g} times the best fixed arm: {within} of {total} cells.\n"


def best_text(grid: list[dict[str, str]], best: tuple[float, float], rows: list[dict[str, str]]) -> str:
    """The sentences that name the grid's winner, and how it and the fold's k do under noise."""
    ok = [r for r in grid if r["status"] == "ok"]
    wins = sum(r["success"] == "true" for r in ok)
    row = next(r for r in ok if _k(r) == best)
    fold = next((r for r in ok if _k(r) == FOLD_K), None)
    ends = " / ".join(f"{100 * float(row[key]):.2f}" for key, _ in PHASES)
    text = (
        f"Of the {len(grid)} arms, {wins} succeed without noise. The best is k = ({best[0]:g}, {best[1]:g}): "
        f"{ends} % at the ends of the first fold, the re-grasp and the move to the plane"
    )
    if fold is not None and best != FOLD_K:
        text += ", against " + " / ".join(f"{100 * float(fold[key]):.2f}" for key, _ in PHASES)
        text += f" % for the fold's ({FOLD_K[0]:g}, {FOLD_K[1]:g})"
    text += "."
    noisy = sorted({float(r["noise"]) for r in rows if float(r["noise"]) > 0})
    for noise in noisy:  # how the choice holds on the report's seeds
        parts = []
        for label in _order(best)[: 1 if best == FOLD_K else 2]:
            cell = [r for r in rows if float(r["noise"]) == noise and _label(r, best) == label]
            if not cell:
                continue
            meds = " / ".join(f"{100 * float(np.median(_values(cell, key))):.2f}" for key, _ in PHASES)
            wins_here = sum(r["success"] == "true" for r in cell if r["status"] == "ok")
            parts.append(f"{label.split(':')[0]}: {meds} % (medians), {wins_here} of {len(cell)} successes")
        if parts:
            seeds = sorted(int(r["seed"]) for r in rows if float(r["noise"]) == noise)
            text += f" At {1e3 * noise:g} mm of noise, seeds {seeds[0]} to {seeds[-1]}: " + "; ".join(parts) + "."
    return text + "\n"


def _copy(paths: list[str], to: Path) -> None:
    rows = [row for path in paths for row in csv.DictReader(Path(path).open())]
    with to.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def main(argv: list[str]) -> int:
    """Combine the given results files (or read the committed copies) and write the tables."""
    if argv[:1] == ["--grid"]:
        _copy([argv[1]], GRID)
        argv = argv[2:]
    if argv:
        _copy(argv, COMBINED)
    grid = list(csv.DictReader(GRID.open()))
    rows = list(csv.DictReader(COMBINED.open()))
    best = best_arm(grid)
    (GENERATED / "models_best.md").write_text(best_text(grid, best, rows))
    (GENERATED / "models_table.md").write_text(models_table(rows, best) + "\n")
    (GENERATED / "models_versus.md").write_text(versus_table(rows, best))
    print(best_text(grid, best, rows) + models_table(rows, best) + "\n\n" + versus_table(rows, best))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
