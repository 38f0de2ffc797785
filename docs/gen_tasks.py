r"""Generate the coverage tasks' tables of docs/models.md from the sweeps' results.

For each task (``rope-cylinder``, ``cloth-cylinder``, ``cloth-table``), at the paper's noise
(1.25 mm), the rope with its 12 segments and the cloths at 11 x 11 (cylinder) and 15 x 15 (table):

    K="--set k_trans=0,4,8,12,16,20,24 --set k_rot=0,4,8,12,16,20,24"
    dr-qp sweep --scenarios TASK --modes pinv $K --noise 0.00125 --nodes NODES \
        --seeds 2 --seed-start 1 --out runs/tune_TASK          # tuning seeds (1 and 2; 1 for the cylinders)
    dr-qp sweep --scenarios TASK --modes pinv,qp-constrained \
        --models dr,adaptive,bandit-ucb1,bandit,bandit-kfmandb --noise 0.00125 --nodes NODES \
        --seeds 10 --seed-start 100 --out runs/held_TASK       # held-out seeds 100 to 109
    dr-qp sweep --scenarios TASK --modes pinv,qp-constrained --set k_trans=KT --set k_rot=KR \
        --noise 0.00125 --nodes NODES --seeds 10 --seed-start 100 --out runs/best_TASK
    python docs/gen_tasks.py runs          # reads runs/{tune,held,best}_TASK/results.csv

(KT, KR: the tuning sweep's best arm, the lowest mean final task error per cover point over its
seeds, :func:`best_arm`.)  The rope's stretching cone against the stretching rows:

    dr-qp sweep --grid cone.toml --out runs/cone_rope-cylinder_cone   # [fold] stretching_limit = "cone"
    dr-qp sweep --grid both.toml --out runs/cone_rope-cylinder_both   # [fold] stretching_limit = "both"

(rope-cylinder, qp-constrained, model dr, seeds 100 to 109 at 1.25 mm; a row's arm is read from its
folder's name.)

It copies the rows into ``docs/generated/tasks_results.csv`` and ``tasks_tuning.csv`` (committed,
so the tables can be made again without the runs: ``python docs/gen_tasks.py``) and writes
``docs/generated/tasks_table.md``.  ``python docs/gen_tasks.py --pictures`` runs each task once
(pinv, the paper's noise, seed 100, :data:`PICTURE_NODES`) and copies its ``task.png`` to
``docs/generated/task_<name>.png``.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

DOCS = Path(__file__).resolve().parent
GENERATED = DOCS / "generated"
RESULTS = GENERATED / "tasks_results.csv"
TUNING = GENERATED / "tasks_tuning.csv"
TABLE = GENERATED / "tasks_table.md"
FINDINGS = GENERATED / "tasks_findings.md"
TASKS = ("rope-cylinder", "cloth-cylinder", "cloth-table")
MODES = ("pinv", "qp-constrained")
BANDITS = ("bandit-ucb1", "bandit", "bandit-kfmandb")
#: the cloth's nodes per side in each task's runs (the rope's are its own)
PICTURE_NODES = {"rope-cylinder": 5, "cloth-cylinder": 11, "cloth-table": 15}
#: the reference's k of each task (its controller defaults)
REFERENCE_K = {"rope-cylinder": 10, "cloth-cylinder": 14, "cloth-table": 14}


def _read(path: Path) -> list[dict[str, str]]:
    with path.open(newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _write(path: Path, rows: list[dict[str, str]]) -> None:
    if not rows:
        return
    with path.open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def _params(row: dict[str, str]) -> dict[str, str]:
    return dict(p.split("=", 1) for p in row["params"].split()) if row["params"] else {}


def best_arm(rows: list[dict[str, str]], task: str) -> tuple[float, float] | None:
    """The tuning rows' best fixed arm of ``task``: (k_trans, k_rot) of the lowest mean final error per cover point."""
    errors: dict[tuple[float, float], list[float]] = {}
    for r in rows:
        if r["scenario"] == task and r["status"] == "ok" and r["final_task_error_per_point"]:
            p = _params(r)
            errors.setdefault((float(p["k_trans"]), float(p["k_rot"])), []).append(
                float(r["final_task_error_per_point"])
            )
    if not errors:
        return None
    return min(errors, key=lambda k: (float(np.mean(errors[k])), k))


def _label(row: dict[str, str], task: str) -> str:
    p = _params(row)
    source = row.get("source", "")
    k = REFERENCE_K[task]
    if source.endswith("_cone"):
        return f"fixed, k = ({k}, {k}), smmap's stretching cone instead of the rows"
    if source.endswith("_both"):
        return f"fixed, k = ({k}, {k}), the stretching cone and the rows"
    if row["model"] == "dr" and "k_trans" in p:
        return f"best fixed arm, k = ({float(p['k_trans']):g}, {float(p['k_rot']):g})"
    if row["model"] == "dr":
        return f"fixed, the reference's k = ({k}, {k})"
    return {
        "adaptive": "adaptive Jacobian",
        "bandit-ucb1": "UCB1-Normal (60 arms)",
        "bandit": "KF-MANB (60 arms)",
        "bandit-kfmandb": "KF-MANDB (60 arms)",
    }[row["model"]]


def _mm(values: list[float]) -> str:
    if not values:
        return "-"
    v = 1e3 * np.asarray(values)
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return f"{med:.1f} [{q1:.1f}, {q3:.1f}]"


def _floats(rows: list[dict[str, str]], key: str) -> list[float]:
    return [float(r[key]) for r in rows if r.get(key)]


def _median(rows: list[dict[str, str]]) -> float | None:
    v = _floats(rows, "final_task_error_per_point")
    return float(np.median(v)) if v else None


#: Bootstrap draws of the ratio of medians (seeded: the table is the same every time it is made).
BOOTSTRAP = 10000


def ratio_interval(values: list[float], best: list[float]) -> tuple[float, float]:
    """The 95 % bootstrap interval of ``median(values) / median(best)``, both resampled (seed 0).

    With 10 seeds a cell's median moves with its draws: the rope's KF-MANDB cell went from 1.15x
    to 1.06x between two versions whose only difference was 1e-15 in its arms' updates.
    """
    rng = np.random.default_rng(0)
    a = np.asarray(values)[rng.integers(0, len(values), (BOOTSTRAP, len(values)))]
    b = np.asarray(best)[rng.integers(0, len(best), (BOOTSTRAP, len(best)))]
    lo, hi = np.percentile(np.median(a, axis=1) / np.median(b, axis=1), [2.5, 97.5])
    return float(lo), float(hi)


def _within(values: list[float], best: list[float]) -> str:
    """``yes (1.06x; 0.90-1.16)``: within 10 % of the best fixed arm's median, with the ratio's 95 % interval."""
    ratio = float(np.median(values) / np.median(best))
    lo, hi = ratio_interval(values, best)
    return f"{'yes' if ratio <= 1.1 else 'no'} ({ratio:.2f}x; {lo:.2f}-{hi:.2f})"


def _arm_row(label: str, rows: list[dict[str, str]], best: list[float], bandit: bool) -> str:
    ok = [r for r in rows if r["status"] == "ok"]
    reached = _floats(ok, "time_to_threshold")
    stretch = _floats(ok, "max_stretch_ratio")
    clearance = _floats(ok, "min_obstacle_distance")
    errors = _floats(ok, "final_task_error_per_point")
    within = "-"
    if bandit and errors and best:
        within = _within(errors, best)
    return (
        f"| {label} | {_mm(_floats(ok, 'final_task_error_per_point'))} "
        f"| {f'{np.median(reached):.2f} s ({len(reached)})' if reached else 'never (0)'} "
        f"| {sum(r['success'] == 'true' for r in ok)}/{len(rows)} "
        f"| {max(stretch):.3f} | {1e3 * min(clearance):.1f} | {within} |"
        if ok
        else f"| {label} | - | - | 0/{len(rows)} | - | - | - |"
    )


_ORDER = ("fixed, the", "cone instead", "cone and", "best fixed", "adaptive", "UCB1", "KF-MANB", "KF-MANDB")


def task_table(rows: list[dict[str, str]], tuning: list[dict[str, str]], task: str) -> str:
    """The table of one task: a section per mode, a row per arm."""
    arm = best_arm(tuning, task)
    out = [
        f"**{task}**" + ("" if arm is None else f" (best fixed arm on the tuning seeds: k = ({arm[0]:g}, {arm[1]:g}))")
    ]
    out += [
        "",
        "| arm | final error per cover point, mm (median [IQR]) | time to the success level (median; runs) "
        "| success | largest stretch | closest obstacle, mm "
        "| within 10 % of the best fixed arm (median ratio; its 95 % bootstrap interval) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for mode in MODES:
        cell = [r for r in rows if r["scenario"] == task and r["mode"] == mode]
        if not cell:
            continue
        out.append(f"| *{mode}* | | | | | | |")
        groups: dict[str, list[dict[str, str]]] = {}
        for r in cell:
            groups.setdefault(_label(r, task), []).append(r)
        best_rows = next((v for k, v in groups.items() if k.startswith("best fixed")), [])
        best = _floats([r for r in best_rows if r["status"] == "ok"], "final_task_error_per_point")
        for label in sorted(groups, key=lambda k: next(i for i, p in enumerate(_ORDER) if p in k)):
            bandit = any(b in label for b in ("UCB1", "KF-MA"))
            out.append(_arm_row(label, groups[label], best, bandit))
    return "\n".join(out) + "\n"


def findings(rows: list[dict[str, str]], tuning: list[dict[str, str]]) -> str:
    """What the tables say, task by task, in sentences whose numbers come from the rows."""
    out = []
    for task in TASKS:
        cell = [
            r
            for r in rows
            if r["scenario"] == task and r["status"] == "ok" and not r.get("source", "").startswith("cone")
        ]
        if not cell:
            continue
        arm = best_arm(tuning, task)
        seeds = sorted({int(r["seed"]) for r in tuning if r["scenario"] == task})
        parts = [
            f"**{task}.** The best fixed arm on tuning seed{'s' if len(seeds) > 1 else ''} "
            f"{', '.join(map(str, seeds))} is k = ({arm[0]:g}, {arm[1]:g})."
            if arm
            else f"**{task}.**"
        ]
        for mode in MODES:
            by_mode = [r for r in cell if r["mode"] == mode]
            groups: dict[str, list[dict[str, str]]] = {}
            for r in by_mode:
                groups.setdefault(_label(r, task), []).append(r)
            best_rows = next((v for k, v in groups.items() if k.startswith("best fixed")), [])
            best_values = _floats(best_rows, "final_task_error_per_point")
            if not best_values:
                continue
            best = float(np.median(best_values))
            bandits = {
                k: _floats(v, "final_task_error_per_point")
                for k, v in groups.items()
                if any(b in k for b in ("UCB1", "KF-MA"))
            }
            ratios = {k: float(np.median(v)) / best for k, v in bandits.items()}
            within = [k.split(" (")[0] for k, r in ratios.items() if r <= 1.1]
            over = []
            for k, r in ratios.items():
                if r > 1.1:
                    lo, hi = ratio_interval(bandits[k], best_values)
                    over.append(f"{k.split(' (')[0]} ({r:.2f}x, 95 % {lo:.2f}-{hi:.2f})")
            stretched = sum(float(r["max_stretch_ratio"]) > 1.2 for r in by_mode if r["max_stretch_ratio"])
            parts.append(
                f"In {mode}, {len(within)} of {len(ratios)} bandits end within 10 % of it"
                + (f"; not {', '.join(over)}" if over else "")
                + f". {stretched} of {len(by_mode)} runs stretch a pair past 1.2."
            )
        out.append(" ".join(parts))
    return "\n\n".join(out) + "\n"


def tables(rows: list[dict[str, str]], tuning: list[dict[str, str]]) -> str:
    """Every task's table, in :data:`TASKS` order."""
    return "\n".join(task_table(rows, tuning, t) for t in TASKS if any(r["scenario"] == t for r in rows))


def pictures() -> None:
    """Run each task once and copy its strip to ``docs/generated/task_<name>.png``."""
    import shutil
    import tempfile

    from dr_qp_sim.config import FoldConfig
    from dr_qp_sim.experiment import run_fold

    for task in TASKS:
        cfg = FoldConfig(scenario=task, nodes=PICTURE_NODES[task], noise=0.00125, seed=100, gif=False)
        with tempfile.TemporaryDirectory() as folder:
            result = run_fold(cfg, Path(folder) / "run", progress=False)
            shutil.copy(Path(folder) / "run" / "task.png", GENERATED / f"task_{task}.png")
        m = result.metrics
        print(task, f"{1e3 * m['final_task_error_per_point']:.1f} mm per cover point", m["success_checks"])


def main(argv: list[str]) -> int:
    if argv == ["--pictures"]:
        pictures()
        return 0
    if argv and argv[0].startswith("-"):
        print("usage: python docs/gen_tasks.py [RUNS_DIR | --pictures]", file=sys.stderr)
        return 2
    if argv:
        runs = Path(argv[0])
        rows, tuning = [], []
        for task in TASKS:
            for path in sorted(runs.glob(f"*_{task}*/results.csv")):
                if not path.parent.name.startswith("tune_"):
                    rows += [{**r, "source": path.parent.name} for r in _read(path)]
            path = runs / f"tune_{task}" / "results.csv"
            tuning += _read(path) if path.exists() else []
        _write(RESULTS, rows)
        _write(TUNING, tuning)
    rows, tuning = _read(RESULTS), _read(TUNING)
    TABLE.write_text(tables(rows, tuning), encoding="utf-8")
    FINDINGS.write_text(findings(rows, tuning), encoding="utf-8")
    print(TABLE.read_text(encoding="utf-8"))
    print(FINDINGS.read_text(encoding="utf-8"))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
