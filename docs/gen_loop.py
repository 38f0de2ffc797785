"""The Sensing page's loop study: the symmetry loop at rest and at the phase ends, before and after.

    python docs/gen_loop.py --run          # the missing cells' folds and rest episodes, then the tables
    python docs/gen_loop.py --run --again  # every cell again at this commit (about 40 minutes on two cores)
    python docs/gen_loop.py                # rewrite the tables from docs/generated/loop_study.jsonl

The linear model of one robot-held point: ``e_{k+1} = e_k - a e_{k-d}``, with ``a = K T g`` the
loop gain per tick (task gain K in 1/s, control period T, the cloth's motion over the model's
prediction g) and ``d`` the ticks of lag between a twist and the error it changes.  For each lag
the lags table gives the largest stable ``a`` (where a root of ``z^(d+1) - z^d + a`` reaches the
unit circle) and the period of the oscillation there.

The study runs the noise-free fold (the fold's own k = 20 and K = 33 /s) at 9, 17, 25, 35 and 45
nodes per side in every mode (pinv; qp with the paper and the constrained formulation, daqp),
with the task's velocities as given (``task_scaling="none"``, the controller before) and scaled
by each point's rigidity (``"rigidity"``, the default).  Per run: the mean and the swing
(max - min) of the symmetry error over the last 0.2 s of each robot-held phase, and the Gymnasium episode with zero
user actions (3 s): the largest error after 1 s and its largest change from one tick to the next.
Deterministic: one run per cell.  Each run is appended to the data file as it ends, with the
commit it ran at; the tables show the last run of each cell.
"""

from __future__ import annotations

import argparse
import json
import subprocess
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

DOCS = Path(__file__).resolve().parent
DATA = DOCS / "generated" / "loop_study.jsonl"
TABLE = DOCS / "generated" / "loop_table.md"
LAGS_TABLE = DOCS / "generated" / "loop_lags_table.md"
FINDINGS = DOCS / "generated" / "loop_findings.md"
SIZES = (9, 17, 25, 35, 45)
#: label -> FoldConfig overrides of the mode
MODES: dict[str, dict[str, Any]] = {
    "pinv": {"mode": "pinv"},
    "qp-paper": {"mode": "qp", "formulation": "paper", "solver": "daqp"},
    "qp-constrained": {"mode": "qp", "formulation": "constrained", "solver": "daqp"},
}
SCALINGS = ("none", "rigidity")
PHASES = ("fold", "regrasp_1", "to_plane")
#: the Gymnasium episode at rest: its length and the time after which it is judged, s
REST_TIME, REST_FROM = 3.0, 1.0


def _poly(lag: int, a: float) -> list[float]:
    """Coefficients of ``z^(lag+1) - z^lag + a``."""
    return [1.0, -1.0 + a] if lag == 0 else [1.0, -1.0] + [0.0] * (lag - 1) + [a]


def critical_gain(lag: int) -> tuple[float, float]:
    """Largest stable ``a`` of ``e_{k+1} = e_k - a e_{k-lag}`` and the oscillation's period there, ticks."""
    lo, hi = 0.0, 2.0
    for _ in range(60):
        a = 0.5 * (lo + hi)
        lo, hi = (a, hi) if np.abs(np.roots(_poly(lag, a))).max() < 1.0 else (lo, a)
    roots = np.roots(_poly(lag, hi))
    edge = roots[np.argmax(np.abs(roots))]
    angle = abs(float(np.angle(edge)))
    return lo, (2 * np.pi / angle if angle > 1e-9 else float("inf"))


def _config(nodes: int, mode: str, scaling: str) -> dict[str, Any]:
    """FoldConfig keyword arguments of one cell (the fold's k = 20 kept)."""
    return {"nodes": nodes, **MODES[mode], "controller": {"k_trans": 20.0, "k_rot": 20.0, "task_scaling": scaling}}


def rest_episode(nodes: int, mode: str, scaling: str) -> dict[str, float]:
    """The Gymnasium episode with zero user actions: the largest error after REST_FROM and its largest change, fractions of the side."""
    import dr_qp_sim.gym_env  # noqa: F401  (registers the ids)
    import gymnasium as gym

    env = gym.make("dr_qp/CollabFold-v0", **_config(nodes, mode, scaling))
    env.reset(seed=0)
    errors = []
    for _ in range(int(round(REST_TIME / 0.01))):
        _, _, terminated, truncated, info = env.step(np.zeros(12))
        errors.append(info["symmetry_error_fraction"])
        if terminated or truncated:
            break
    env.close()
    late = np.array(errors[int(round(REST_FROM / 0.01)) :])
    return {"max": float(late.max()), "max_change": float(np.abs(np.diff(late)).max())}


def run_one(cell: tuple[int, str, str]) -> dict[str, Any]:
    """One cell: the noise-free fold's phase ends and swings, and the rest episode."""
    from dr_qp_sim.experiment import FoldConfig, run_fold

    nodes, mode, scaling = cell
    commit = subprocess.run(["git", "-C", str(DOCS), "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    m = run_fold(FoldConfig(gif=False, **_config(nodes, mode, scaling)), None, progress=False).metrics
    series = np.array(m["symmetry_error"])
    out: dict[str, Any] = {"nodes": nodes, "mode": mode, "scaling": scaling, "success": m["success"]}
    out["commit"] = commit.stdout.strip() or None
    out["max_stretch"] = m["max_stretch_ratio"]
    for ph in m["phases"]:
        if ph["name"] in PHASES:
            window = (series[:, 0] > ph["end"] - 0.2) & (series[:, 0] <= ph["end"])
            w = series[window][:, 1] / m["cloth_side"]
            out[ph["name"]] = {"mean": float(w.mean()), "swing": float(w.max() - w.min())}
    out["rest"] = rest_episode(nodes, mode, scaling)
    return out


def _pct(x: float, digits: int = 2) -> str:
    return f"{100 * x:.{digits}f} %"


def tables(runs: list[dict[str, Any]]) -> tuple[str, str]:
    """The two markdown tables: the study, and the lags' stability limits."""
    rows = [
        "| nodes | mode | task scaling | "
        + " | ".join(f"{p}: mean / swing" for p in PHASES)
        + " | at rest: max / max change | largest stretch |",
        "|---|---|---|" + "---|" * (len(PHASES) + 2),
    ]
    order = {(n, m, s): i for i, (n, m, s) in enumerate((n, m, s) for n in SIZES for m in MODES for s in SCALINGS)}
    for r in sorted(runs, key=lambda r: order.get((r["nodes"], r["mode"], r["scaling"]), 1 << 30)):
        cells = []
        for p in PHASES:
            c = r[p]
            cells.append(f"{_pct(c['mean'])} / {_pct(c['swing'])}")
        rest = r["rest"]
        cells.append(f"{_pct(rest['max'])} / {_pct(rest['max_change'], 3)}")
        cells.append(f"{r['max_stretch']:.3f}")
        rows.append(f"| {r['nodes']} | {r['mode']} | {r['scaling']} | " + " | ".join(cells) + " |")
    lags = [
        "| lag d (ticks) | largest stable a = K T g | period there (ticks) | a relay's period, 2 (d + 1) (ticks) |",
        "|---|---|---|---|",
    ]
    for d in range(5):
        a, period = critical_gain(d)
        lags.append(f"| {d} | {a:.3f} | {period:.1f} | {2 * (d + 1)} |")
    return "\n".join(rows) + "\n", "\n".join(lags) + "\n"


def findings(runs: list[dict[str, Any]]) -> str:
    """What the Sensing page says of the study, with its numbers: the default against the task as given."""

    def of(scaling: str) -> list[dict[str, Any]]:
        return [r for r in runs if r["scaling"] == scaling]

    def worst(rs: list[dict[str, Any]], key: str) -> float:
        return 100 * max(r[p][key] for r in rs for p in ("fold", "regrasp_1"))

    def plane(rs: list[dict[str, Any]]) -> str:
        ends = [100 * r["to_plane"]["mean"] for r in rs]
        return f"{min(ends):.2f} to {max(ends):.2f} %"

    scaled, given = of("rigidity"), of("none")
    commits = sorted({str(r.get("commit")) for r in runs})
    return (
        f"With the default scaling, at every size from {min(SIZES)} to {max(SIZES)} and in every mode, the first fold "
        f"and the re-grasp end at most {worst(scaled, 'mean'):.2f} % of the side off and swing at most "
        f"{worst(scaled, 'swing'):.3f} % over their last 0.2 s, every robot-held phase at most "
        f"{100 * max(r[p]['swing'] for r in scaled for p in PHASES):.3f} %; at rest the error after 1 s is at most "
        f"{100 * max(r['rest']['max'] for r in scaled):.3f} % and changes at most "
        f"{100 * max(r['rest']['max_change'] for r in scaled):.3f} % from one tick to the next. With the task as "
        f"given, the first fold and the re-grasp swing up to {worst(given, 'swing'):.2f} % and the error at rest "
        f"reaches {100 * max(r['rest']['max'] for r in given):.2f} %. The move to the plane ends {plane(scaled)} off "
        f"with the scaling and {plane(given)} without it. (Commit{'s' if len(commits) > 1 else ''} "
        f"{', '.join(f'`{c}`' for c in commits)}.)"
    )


def load() -> list[dict[str, Any]]:
    """The runs in the data file (the last of each cell)."""
    if not DATA.exists():
        return []
    runs: dict[tuple[int, str, str], dict[str, Any]] = {}
    for line in DATA.read_text(encoding="utf-8").splitlines():
        if line.strip():
            r = json.loads(line)
            runs[(r["nodes"], r["mode"], r["scaling"])] = r
    return list(runs.values())


def main() -> None:
    """Run the missing cells (``--run``; ``--nodes`` to pick sizes) and write the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", action="store_true")
    parser.add_argument("--nodes", type=int, nargs="*", default=list(SIZES))
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--again", action="store_true", help="with --run: run the cells already recorded too")
    args = parser.parse_args()
    if args.run:
        done = set() if args.again else {(r["nodes"], r["mode"], r["scaling"]) for r in load()}
        cells = [(n, m, s) for n in args.nodes for m in MODES for s in SCALINGS if (n, m, s) not in done]
        cells.sort(key=lambda c: -c[0])  # the largest cloths first, so that no worker waits on one at the end
        with ProcessPoolExecutor(args.workers) as pool, DATA.open("a", encoding="utf-8") as out:
            for result in pool.map(run_one, cells):
                out.write(json.dumps(result) + "\n")
                out.flush()
                print(result["nodes"], result["mode"], result["scaling"], flush=True)
    runs = load()
    folds, lags = tables(runs)
    TABLE.write_text(folds, encoding="utf-8")
    LAGS_TABLE.write_text(lags, encoding="utf-8")
    FINDINGS.write_text(findings(runs) + "\n", encoding="utf-8")
    print(f"wrote {TABLE}, {LAGS_TABLE} and {FINDINGS.name}")


if __name__ == "__main__":
    main()
