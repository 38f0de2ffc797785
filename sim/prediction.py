"""How well each model predicts the cloth, tick by tick, while one controller folds it.

The fold runs with its own controller (``FoldConfig.model``, diminishing rigidity by default).
Every control tick, each *tracked* model predicts the motion of the sensed points over the last
tick from the twists that were applied, ``dP = J(P) qdot T``, and is scored against the sensed
motion with :func:`dr_qp.prediction_error` (0 a perfect prediction, 1 as good as predicting no
motion), on the autonomous half of the cloth: the user's half moves with the user's grippers,
which no model of the autonomous grippers' twists can predict.  Then the model observes the tick, so a learning model (:class:`dr_qp.AdaptiveJacobian`,
:class:`dr_qp.LeastSquaresWindow`) learns from the same motion as it would if it acted.  The
tracked models never act: they are compared on one trajectory.

For an explicit-Jacobian model the study also follows the size of its columns relative to the
Jacobian it started from, ``|J_rot(t)|_F / |J_rot(0)|_F`` for the rotation columns and the same
for the translation columns: the diminishing-rigidity rotation columns overstate what a floppy
cloth does (``dr-qp probe``), so a model that learns should shrink them.

``python -m dr_qp_sim.prediction`` writes the docs' figure and table (the docs' Models page).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

import dr_qp

from .experiment import FoldConfig, run_fold
from .grippers import Gripper

__all__ = ["track_models", "default_models", "plot_tracking", "tracking_table", "tracking_summary", "tracking_findings"]


def default_models(k: float = 20.0) -> dict[str, dr_qp.Model]:
    """The models the docs compare, all started from diminishing rigidity with ``k`` (1/m)."""
    return {
        f"dr k={k:g}": dr_qp.DiminishingRigidity(k, k),
        "adaptive eta=1e-6": dr_qp.AdaptiveJacobian(1e-6, k, k),
        "adaptive eta=1e-2": dr_qp.AdaptiveJacobian(1e-2, k, k),
        "adaptive eta=0.1": dr_qp.AdaptiveJacobian(0.1, k, k),
        "adaptive eta=1": dr_qp.AdaptiveJacobian(1.0, k, k),
        "adaptive eta=0.1, min_motion=1e-6": dr_qp.AdaptiveJacobian(0.1, k, k, min_motion=1e-6),
        "least-squares": dr_qp.LeastSquaresWindow(None, k, k),
    }


def _column_scale(jac: np.ndarray | None, start: np.ndarray | None, g: int) -> tuple[float, float] | None:
    """``(|J_trans| / |J_trans(0)|, |J_rot| / |J_rot(0)|)`` of an explicit Jacobian (3N, 6G)."""
    if jac is None or start is None:
        return None
    cols = np.arange(6 * g).reshape(g, 6)
    trans, rot = cols[:, :3].ravel(), cols[:, 3:].ravel()
    return (
        float(np.linalg.norm(jac[:, trans]) / np.linalg.norm(start[:, trans])),
        float(np.linalg.norm(jac[:, rot]) / np.linalg.norm(start[:, rot])),
    )


def track_models(
    config: FoldConfig, models: Mapping[str, dr_qp.Model] | None = None, *, progress: bool = False
) -> dict[str, Any]:
    """Run the fold once and score every model's one-step prediction on its ticks.

    Args:
        config: the fold (its controller acts; the tracked models only watch).
        models: name -> model, fresh (they are bound here); default :func:`default_models`.
        progress: show the fold's progress bar.

    Returns:
        ``{"config", "phases", "models": {name: {"t", "error", "scale"}}}``: per model the tick
        times (s), the prediction errors and, for explicit-Jacobian models, the column scales
        ``[translation, rotation]`` per tick (else None).
    """
    tracked = dict(default_models((config.controller or {}).get("k_trans", 20.0)) if models is None else models)
    period = config.control_period
    out: dict[str, dict[str, list[Any]]] = {name: {"t": [], "error": [], "scale": []} for name in tracked}
    last: dict[str, Any] = {}
    start: dict[str, np.ndarray] = {}  # the Jacobian each explicit model started from
    side = np.zeros(config.nodes**2)  # weights: 1 on the autonomous side, 0 elsewhere
    planes: list[dr_qp.SymmetryPlane] = []

    def observer(t: float, phase: str, positions: np.ndarray, user: list[Gripper], robot: list[Gripper]) -> None:
        if not planes:  # before the first tick: the fold's own plane, between the grippers
            planes.append(dr_qp.SymmetryPlane.between([g.position for g in user], [g.position for g in robot]))

    def hook(t: float, sensed: np.ndarray, robot: list[Gripper], twists: np.ndarray, ctrl: Any) -> np.ndarray:
        origins = np.stack([g.position for g in robot])
        if not last:  # the first tick: bind to the controller's grasp, start the Jacobians here
            side[:] = planes[0].signed_distance(ctrl.rest_points) > 1e-9  # as the fold cuts its sides
            for name, model in tracked.items():
                model.bind(ctrl.distances)
                if hasattr(model, "J"):
                    start[name] = model.jacobian(sensed, origins)
        elif abs(t - last["t"] - period) < 1e-6:  # a tick right after another (no pause)
            observed = sensed - last["points"]
            for name, model in tracked.items():
                predicted = period * model.predict(last["points"], last["origins"], last["twists"])
                out[name]["t"].append(round(t, 4))
                out[name]["error"].append(dr_qp.prediction_error(predicted, observed, side))
                model.observe(last["points"], sensed, last["twists"], period)
                out[name]["scale"].append(_column_scale(getattr(model, "J", None), start.get(name), len(robot)))
        last.update(t=t, points=sensed.copy(), origins=origins, twists=twists.copy())
        return twists

    result = run_fold(config, None, progress=progress, hook=hook, observer=observer)
    return {"config": asdict(config), "phases": result.metrics.get("phases", []), "models": out}


def tracking_summary(study: Mapping[str, Any]) -> dict[str, dict[str, float | None]]:
    """Per model: the median prediction errors and the rotation columns' final scale.

    Each model's row has the median in each scored phase and over the run (``"run"``), and the
    rotation columns' scale at the end (``"rotation"``, None for a recomputed Jacobian).
    """
    times = np.concatenate([np.asarray(d["t"], float) for d in study["models"].values()] or [np.zeros(0)])
    phases = [ph for ph in study["phases"] if ((times >= ph["start"]) & (times < ph["end"])).any()]
    out: dict[str, dict[str, float | None]] = {}
    for name, data in study["models"].items():
        t, e = np.asarray(data["t"], float), np.asarray(data["error"], float)
        row: dict[str, float | None] = {}
        for ph in phases:
            inside = (t >= ph["start"]) & (t < ph["end"]) & np.isfinite(e)
            row[ph["name"]] = float(np.median(e[inside])) if inside.any() else None
        finite = np.isfinite(e)
        row["run"] = float(np.median(e[finite])) if finite.any() else None
        scales = [s for s in data["scale"] if s is not None]
        row["rotation"] = float(scales[-1][1]) if scales else None
        out[name] = row
    return out


def tracking_table(study: Mapping[str, Any]) -> str:
    """A markdown table: the median prediction error per phase and overall, per model."""
    summary = tracking_summary(study)
    phases = [k for k in next(iter(summary.values()), {}) if k not in ("run", "rotation")]
    head = "| model | " + " | ".join(phases) + " | whole run | rotation columns at the end |"
    lines = [head, "|" + " --- |" * (len(phases) + 3)]
    for name, row in summary.items():
        cells = ["-" if row[k] is None else f"{row[k]:.2f}" for k in (*phases, "run")]
        rot = "- (recomputed every tick)" if row["rotation"] is None else f"{row['rotation']:.2f} x the start"
        lines.append(f"| {name} | " + " | ".join(cells) + f" | {rot} |")
    return "\n".join(lines)


def tracking_findings(study: Mapping[str, Any]) -> dict[str, str]:
    """The numbers the docs' Models page quotes of the study, as sentences keyed by finding.

    The keys name the default study's models (:func:`default_models`): ``"dr"`` (diminishing
    rigidity), ``"broyden"`` (the adaptive arms with eta from 1e-2 to 1 at the reference's
    threshold), ``"min_motion"`` and ``"least_squares"``.
    """
    summary = tracking_summary(study)
    names = list(summary)
    dr = summary[names[0]]
    broyden = [summary[n] for n in names if n.startswith("adaptive") and "min_motion" not in n and "1e-6" not in n]
    gated = next(summary[n] for n in names if "min_motion" in n)
    ls = summary["least-squares"]

    def num(x: float | None) -> str:
        return "-" if x is None else f"{x:,.0f}" if x >= 100 else f"{x:.2f}"

    grown = [b["rotation"] for b in broyden if b["rotation"] is not None]
    worse = [b["run"] for b in broyden if b["run"] is not None]
    ls_phases = {k: v for k, v in ls.items() if k not in ("run", "rotation") and v is not None}
    ls_worst = max(ls_phases, key=lambda k: ls_phases[k])
    return {
        "dr": f"Its median error is {num(dr['run'])} over the run ({num(dr.get('fold'))} in the first fold).",
        "broyden": (
            f"With eta from 1e-2 to 1 the rotation columns end {min(grown):,.0f} to {max(grown):,.0f} times their "
            f"start, and over the run the predictions are {min(worse):.1f} to {max(worse):.1f} times worse than "
            "predicting nothing."
        ),
        "min_motion": (
            f"With eta = 0.1 it brings the error to {num(gated['run'])} over the run (diminishing rigidity: "
            f"{num(dr['run'])}), and its rotation columns end {num(gated['rotation'])} times their start, growing "
            "smoothly instead of at once."
        ),
        "least_squares": (
            f"Over the run its median error is {num(ls['run'])}, the best of the study, but {num(ls_phases[ls_worst])} "
            f"through the {ls_worst} phase, and its rotation columns end {num(ls['rotation'])} times their start."
        ),
    }


def plot_tracking(study: Mapping[str, Any], path: Path, window: int = 25) -> None:
    """The prediction error over time (running median over ``window`` ticks) and the column scales.

    Both axes are logarithmic and nothing is clipped: every model's line is on the figure.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(2, 1, figsize=(8, 6.6), sharex=True, height_ratios=(3, 2))
    colours = plt.get_cmap("tab10")
    for k, (name, data) in enumerate(study["models"].items()):
        # the first model (diminishing rigidity) as a wide pale band under the others: the adaptive
        # model that barely learns lies on it, and a thin line there would hide it
        style = {"lw": 4.0, "alpha": 0.45, "zorder": 1} if k == 0 else {"lw": 1.2, "zorder": 2}
        t, e = np.asarray(data["t"], float), np.asarray(data["error"], float)
        if len(e) >= window:
            pad = np.pad(e, (window // 2, window - 1 - window // 2), mode="edge")
            med = np.nanmedian(np.lib.stride_tricks.sliding_window_view(pad, window), axis=1)
            ax.plot(t, med, label=name, color=colours(k), **style)
        scales = [(tt, s) for tt, s in zip(t, data["scale"]) if s is not None]
        if scales:
            ts = np.array([tt for tt, _ in scales])
            rot = np.array([s[1] for _, s in scales])
            bx.plot(ts, rot, color=colours(k), **style)
    for ph in study["phases"]:
        for a in (ax, bx):
            a.axvline(ph["start"], color="0.85", lw=0.8, zorder=0)
        ax.text(ph["start"], 1.02, ph["name"], transform=ax.get_xaxis_transform(), fontsize=7, color="0.4")
    ax.axhline(1.0, color="0.3", ls="--", lw=0.8, label="1: as good as predicting no motion")
    ax.set_ylabel("one-step prediction error\n(running median, log scale)")
    ax.set_yscale("log")  # no clipping: the diverging adaptive arms reach 1e2, least squares 1e-7
    bx.set_ylabel("rotation columns\n|J_rot| / |J_rot(start)|")
    bx.set_xlabel("time (s)")
    bx.set_yscale("log")
    fig.legend(*ax.get_legend_handles_labels(), loc="lower center", ncol=3, fontsize=7, frameon=False)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    """Write the study's data, figure, table and quoted findings into ``--out``.

    That is ``prediction.json``, ``models_prediction.png``, ``prediction_table.md`` and
    ``prediction_<key>.md`` (:func:`tracking_findings`).
    """
    parser = argparse.ArgumentParser(prog="python -m dr_qp_sim.prediction", description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", type=int, default=25, help="nodes per cloth side (default 25)")
    parser.add_argument("--noise", type=float, default=0.0, help="sensing noise std, m (default 0)")
    parser.add_argument("--seed", type=int, default=100, help="seed (default 100)")
    parser.add_argument("--out", type=Path, default=Path("docs/generated"), help="output folder")
    parser.add_argument("--replot", action="store_true", help="redraw the figure and table from prediction.json")
    args = parser.parse_args(argv)
    if args.replot:
        study = json.loads((args.out / "prediction.json").read_text())
    else:
        study = track_models(FoldConfig(nodes=args.nodes, noise=args.noise, seed=args.seed, gif=False), progress=True)
    args.out.mkdir(parents=True, exist_ok=True)
    for data in study["models"].values():  # JSON has no NaN (a tick on which nothing moved)
        data["error"] = [None if e is None or math.isnan(e) else float(f"{e:.4g}") for e in data["error"]]
        data["scale"] = [None if c is None else [float(f"{x:.4g}") for x in c] for c in data["scale"]]
    (args.out / "prediction.json").write_text(json.dumps(study, default=str))
    plot_tracking(study, args.out / "models_prediction.png")
    (args.out / "prediction_table.md").write_text(tracking_table(study) + "\n")
    for key, sentence in tracking_findings(study).items():  # the numbers the Models page quotes
        # no newline at the end: the page includes each inside a list item, where a snippet's
        # trailing newline becomes a blank line that ends the list
        (args.out / f"prediction_{key}.md").write_text(sentence)
    print(tracking_table(study))
    return 0


if __name__ == "__main__":
    sys.exit(main())
