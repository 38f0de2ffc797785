"""The Sensing page's loop study: the symmetry loop at rest, its gain per tick and the lag it stands.

    python docs/gen_loop.py --run     # the folds (25 x 25, no noise), then the table
    python docs/gen_loop.py           # rewrite the tables from docs/generated/loop_study.json

The linear model of one robot-held point: ``e_{k+1} = e_k - a e_{k-d}``, with ``a = K T g`` the
loop gain per tick (task gain K in 1/s, control period T, the cloth's motion over the model's
prediction g) and ``d`` the ticks of lag between a twist and the error it changes.  For each lag
the table gives the largest stable ``a`` (where a root of ``z^(d+1) - z^d + a`` reaches the unit
circle) and the period of the oscillation there.  The folds measure, for a few task gains (and
with the library's online gain estimate), the mean and the swing (max - min) of the symmetry
error over the last 0.2 s of each robot-held phase, and how often the robot's grippers were at
their speed limit then.
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

DOCS = Path(__file__).resolve().parent
DATA = DOCS / "generated" / "loop_study.json"
TABLE = DOCS / "generated" / "loop_table.md"
LAGS_TABLE = DOCS / "generated" / "loop_lags_table.md"
#: label -> FoldConfig overrides (the fold's own k = 20 kept)
VARIANTS: dict[str, dict[str, Any]] = {
    "K = 33 /s (the fold's)": {},
    "K = 20 /s": {"gain": 20.0},
    "K = 15 /s": {"gain": 15.0},
    "K = 10 /s": {"gain": 10.0},
    "K = 33 /s, gain estimate on": {"controller": {"k_trans": 20.0, "k_rot": 20.0, "gain_estimation": True}},
}
PHASES = ("fold", "regrasp_1", "to_plane")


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


def run_one(label: str) -> dict[str, Any]:
    """One noise-free fold of a variant; the phase ends, swings and speed-limited share."""
    from dr_qp_sim.experiment import FoldConfig, run_fold

    import dr_qp

    clamped: list[bool] = []
    original = dr_qp.Controller.step

    def step(self: Any, *args: Any, **kwargs: Any) -> Any:
        cmd = original(self, *args, **kwargs)
        clamped.append(bool(np.all(cmd.clamped)))
        return cmd

    dr_qp.Controller.step = step  # type: ignore[method-assign]
    try:
        m = run_fold(FoldConfig(nodes=25, gif=False, **VARIANTS[label]), None, progress=False).metrics
    finally:
        dr_qp.Controller.step = original  # type: ignore[method-assign]
    series = np.array(m["symmetry_error"])
    out: dict[str, Any] = {"variant": label, "success": m["success"]}
    tick = 0
    for ph in m["phases"]:
        ticks = int(round((ph["end"] - ph["start"]) / 0.01))
        if ph["name"] in PHASES:
            w = series[(series[:, 0] > ph["end"] - 0.2) & (series[:, 0] <= ph["end"])][:, 1] / m["cloth_side"]
            last = clamped[tick + ticks - 20 : tick + ticks]
            out[ph["name"]] = {
                "mean": float(w.mean()),
                "swing": float(w.max() - w.min()),
                "speed_limited": float(np.mean(last)) if last else None,
            }
            tick += ticks
    return out


def tables(data: dict[str, Any]) -> tuple[str, str]:
    """The two markdown tables: the folds, and the lags' stability limits."""
    rows = [
        "| task gain | " + " | ".join(f"{p}: mean / swing / at speed limit" for p in PHASES) + " |",
        "|---|" + "---|" * len(PHASES),
    ]
    for r in data["runs"]:
        cells = []
        for p in PHASES:
            c = r[p]
            cells.append(f"{100 * c['mean']:.2f} % / {100 * c['swing']:.2f} % / {100 * c['speed_limited']:.0f} %")
        rows.append(f"| {r['variant']} | " + " | ".join(cells) + " |")
    lags = [
        "| lag d (ticks) | largest stable a = K T g | period there (ticks) | a relay's period, 2 (d + 1) (ticks) |",
        "|---|---|---|---|",
    ]
    for d, (a, period) in enumerate(data["lags"]):
        lags.append(f"| {d} | {a:.3f} | {period:.1f} | {2 * (d + 1)} |")
    return "\n".join(rows) + "\n", "\n".join(lags) + "\n"


def main() -> None:
    """Run the folds (``--run``) and write the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", action="store_true")
    args = parser.parse_args()
    if args.run:
        with ProcessPoolExecutor(2) as pool:
            runs = list(pool.map(run_one, VARIANTS))
        data = {"runs": runs, "lags": [critical_gain(d) for d in range(5)]}
        DATA.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    data = json.loads(DATA.read_text(encoding="utf-8"))
    folds, lags = tables(data)
    TABLE.write_text(folds, encoding="utf-8")
    LAGS_TABLE.write_text(lags, encoding="utf-8")
    print(f"wrote {TABLE} and {LAGS_TABLE}")


if __name__ == "__main__":
    main()
