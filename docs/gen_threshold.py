"""The folding page's gallery of folded (and unfolded) cloths, from which the quarter limit was chosen.

    python docs/gen_threshold.py --run      # run the gallery's folds, keep their final cloths
    python docs/gen_threshold.py            # redraw the gallery and its table from what was kept

``--run`` runs each fold of :data:`GALLERY` (controller, baselines, sizes, noise) and keeps, in
``docs/generated/threshold_runs.json`` (committed), its final cloth (node positions rounded to
0.1 mm) and its ``fold_quality``.  Without ``--run`` it draws
``docs/generated/threshold_gallery.png`` (each final cloth from two sides,
:func:`dr_qp_sim.figures.fold_result_views`, ordered by ``quarter_error``) and writes
``docs/generated/threshold_table.md``.  The limit (``FoldConfig.quarter_limit``) was chosen by
looking at these pictures: the cloths on one side of it are folded twice, on the other not.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

DOCS = Path(__file__).resolve().parent
GENERATED = DOCS / "generated"
RUNS = GENERATED / "threshold_runs.json"
FIGURE = GENERATED / "threshold_gallery.png"
TABLE = GENERATED / "threshold_table.md"

#: label -> FoldConfig fields: the default fold, the baselines, the sizes, the noise.
GALLERY: dict[str, dict[str, Any]] = {
    "25 x 25, default": {},
    "25 x 25, mirror baseline": {"robot": "mirror"},
    "25 x 25, 4x noise, seed 102": {"noise": 0.005, "seed": 102},
    "25 x 25, paper preset": {"controller": {"preset": "paper"}},
    "13 x 13, paper noise, seed 100": {"nodes": 13, "noise": 0.00125, "seed": 100},
    "13 x 13, mirror baseline": {"nodes": 13, "robot": "mirror"},
    "9 x 9, mirror baseline": {"nodes": 9, "robot": "mirror"},
    "9 x 9, default": {"nodes": 9},
    "25 x 25, follow baseline": {"robot": "follow"},
    "25 x 25, still baseline": {"robot": "still"},
}


def _config(fields: dict[str, Any]) -> Any:
    from dr_qp_sim.experiment import FoldConfig

    import dr_qp

    fields = dict(fields)
    if fields.get("controller", {}).get("preset") == "paper":  # the paper's equations, exactly
        fields["controller"] = dr_qp.ControllerConfig.paper().to_dict()
    return FoldConfig(gif=False, mirror_reference=False, **fields)


def run() -> None:
    """Run every fold of the gallery and keep its final cloth."""
    from dr_qp_sim.experiment import run_fold

    kept = json.loads(RUNS.read_text()) if RUNS.exists() else {}
    for label, fields in GALLERY.items():
        if label in kept:
            continue
        cfg = _config(fields)
        result = run_fold(cfg, None, progress=False)
        m = result.metrics
        kept[label] = {
            "fields": fields,
            "nodes": cfg.nodes,
            "side": cfg.side,
            "fold_quality": m["fold_quality"],
            "success_checks": m["success_checks"],
            "positions": np.round(np.asarray(result.positions), 4).tolist(),
        }
        print(f"{label}: quarter_error {m['fold_quality']['quarter_error']:.3f}", flush=True)
        RUNS.write_text(json.dumps(kept, indent=None) + "\n")


def draw() -> None:
    """The gallery figure and its table from the kept runs."""
    import matplotlib.pyplot as plt
    from dr_qp_sim.config import QUARTER_LIMIT
    from dr_qp_sim.figures import fold_result_views
    from dr_qp_sim.figures_views import PNG_METADATA, colour_bar

    kept = json.loads(RUNS.read_text())
    order = sorted(kept, key=lambda k: kept[k]["fold_quality"]["quarter_error"])
    cols = 2
    rows = (len(order) + cols - 1) // cols
    fig = plt.figure(figsize=(9.0, 2.5 * rows + 0.5), dpi=100)
    for i, label in enumerate(order):
        run = kept[label]
        r, c = divmod(i, cols)
        left, top = 0.01 + 0.5 * c, 1.0 - (r + 1) * (1.0 - 0.06) / rows
        h = (1.0 - 0.06) / rows
        axes = (
            fig.add_axes((left, top + 0.02 * h, 0.23, 0.64 * h)),
            fig.add_axes((left + 0.24, top + 0.02 * h, 0.23, 0.64 * h)),
        )
        fold_result_views(np.array(run["positions"]), run["nodes"], run["side"], axes)
        q = run["fold_quality"]
        verdict = _verdict(q)
        fig.text(
            left + 0.235,
            top + 0.84 * h,
            f"{label}\nquarter error {100 * q['quarter_error']:.1f} %, corners {100 * q['corner_spread']:.0f} %: {verdict}",
            ha="center",
            fontsize=8,
        )
    colour_bar(fig, (0.3, 0.015, 0.4, 0.012), "quarter", float(kept[order[0]]["side"]))
    fig.savefig(FIGURE, metadata=PNG_METADATA)
    plt.close(fig)
    lines = [
        f"| run | quarter error | corners | layers | judged (quarter limit {100 * QUARTER_LIMIT:g} %, corners 10 %) |",
        "|---|---|---|---|---|",
    ]
    for label in order:
        q = kept[label]["fold_quality"]
        verdict = _verdict(q)
        lines.append(
            f"| {label} | {100 * q['quarter_error']:.1f} % | {100 * q['corner_spread']:.1f} % | "
            f"{100 * q['layers']:.1f} % | {verdict} |"
        )
    TABLE.write_text("\n".join(lines) + "\n")
    print(f"wrote {FIGURE.relative_to(DOCS.parent)} and {TABLE.relative_to(DOCS.parent)}")


def _verdict(quality: dict[str, float]) -> str:
    """What the success rule's cloth checks say of a final cloth (the mirror ratio aside)."""
    from dr_qp_sim.config import QUARTER_LIMIT, FoldConfig

    folded = quality["quarter_error"] <= QUARTER_LIMIT
    together = quality["corner_spread"] <= FoldConfig.corner_tolerance
    if folded and together:
        return "folded"
    if folded:
        return "layered, corners apart"
    return "not folded"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--run", action="store_true", help="run the gallery's folds first")
    args = parser.parse_args()
    if args.run:
        run()
    draw()


if __name__ == "__main__":
    main()
