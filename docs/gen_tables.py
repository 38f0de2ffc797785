"""Generate the measured tables of docs/folding.md: symmetry in every phase, and the ablations.

    python docs/gen_tables.py              # 25 x 25, every mode: about 10 minutes on two cores
    python docs/gen_tables.py --nodes 15   # a quicker look (the page shows 25 x 25)
    python docs/gen_tables.py --probe      # only the model's probed gains (docs/theory.md)

Runs the fold (deterministic, without noise) in pinv mode, the paper QP and the constrained QP,
and the mirror baseline; the over-stretch scenario and the fold with the obstacle, each with and
without the claim's terms, in every mode, and the over-stretch scenario with the paper's noise
and four times it.  It rewrites ``docs/generated/phase_table.md`` and
``docs/generated/ablation_table.md`` (included by docs/folding.md) and
``docs/generated/tables.json`` with the numbers.  With ``--probe`` it measures the model's
prediction gains (:mod:`dr_qp_sim.probe`) for the cloth before and after the jaw grasp and with a
bending spring, and rewrites ``docs/generated/probe_table.md`` and ``probe_findings.md`` (the
ranges docs/theory.md quotes), with the numbers in ``probe.json``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from datetime import date
from pathlib import Path
from typing import Any

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
GENERATED = DOCS / "generated"
MODES = ("pinv", "qp-paper", "qp-constrained")
PAPER_NOISE = 0.00125  # m: 0.25 % of the 0.5 m side


def run_fold_metrics(job: tuple[str, dict[str, Any]]) -> tuple[str, dict[str, Any]]:
    """One fold run in a worker process; returns its key and the metrics that the tables use."""
    key, kwargs = job
    sys.path.insert(0, str(ROOT))
    from dr_qp_sim.experiment import FoldConfig, run_fold

    mode = kwargs.pop("mode")
    with open(os.devnull, "w") as null, contextlib.redirect_stderr(null):
        m = run_fold(FoldConfig.from_mode(mode, gif=False, **kwargs), None, progress=False).metrics
    keep = (
        "success",
        "success_checks",
        "phase_symmetry",
        "symmetry_limits",
        "max_stretch_ratio",
        "min_obstacle_distance",
        "max_gamma",
        "corner_spread_fraction",
        "max_angular_speed",
        "prediction_error",
        "stretched_ticks",
        "controller_tick_ms",
    )
    out = {k: m.get(k) for k in keep}
    out["prediction_error"] = {k: v for k, v in (m.get("prediction_error") or {}).items() if k != "series"}
    return key, out


def fold_controller(**changes: Any) -> dict[str, Any]:
    """The fold's controller overrides (``FoldConfig.controller``: its k = 20 /m) with ``changes``.

    A run that switches a term off passes its change through this, so that it keeps the fold's
    controller: ``controller={...}`` alone replaces the fold's overrides and runs at the
    library's k = 14 /m.
    """
    sys.path.insert(0, str(ROOT))
    from dr_qp_sim.experiment import FoldConfig

    return {**FoldConfig().controller, **changes}


def fold_configs(todo: list[tuple[str, dict[str, Any]]]) -> dict[str, Any]:
    """``{key: FoldConfig}`` of jobs in the form of :func:`run_fold_metrics` (what the docs tests compare with the pages)."""
    sys.path.insert(0, str(ROOT))
    from dr_qp_sim.experiment import FoldConfig

    out = {}
    for key, kwargs in todo:
        kwargs = dict(kwargs)
        out[key] = FoldConfig.from_mode(kwargs.pop("mode"), gif=False, **kwargs)
    return out


def configs(nodes: int = 25) -> dict[str, Any]:
    """``{key: FoldConfig}`` of every run the tables need."""
    return fold_configs(jobs(nodes))


def jobs(nodes: int) -> list[tuple[str, dict[str, Any]]]:
    """Every run the tables need, by key."""
    out: list[tuple[str, dict[str, Any]]] = []
    for mode in MODES:
        out.append((f"fold/{mode}", {"mode": mode, "nodes": nodes}))
    out.append(("fold/mirror", {"mode": "pinv", "nodes": nodes, "robot": "mirror"}))
    for mode in MODES:
        for on in (True, False):
            tag = "on" if on else "off"
            out.append(
                (
                    f"overstretch/{mode}/{tag}",
                    {
                        "mode": mode,
                        "nodes": nodes,
                        "scenario": "overstretch",
                        "controller": fold_controller(stretching_avoidance=on),
                    },
                )
            )
            out.append(
                (
                    f"obstacle/{mode}/{tag}",
                    {
                        "mode": mode,
                        "nodes": nodes,
                        "obstacle": True,
                        "controller": fold_controller(collision_avoidance=on),
                    },
                )
            )
        for factor in (1, 4):
            out.append(
                (
                    f"overstretch-noise{factor}/{mode}",
                    {"mode": mode, "nodes": nodes, "scenario": "overstretch", "noise": factor * PAPER_NOISE, "seed": 1},
                )
            )
    for name, robot in (("still", "still"), ("follow", "follow"), ("mirror", "mirror")):
        out.append(
            (
                f"overstretch-baseline/{name}",
                {"mode": "pinv", "nodes": nodes, "scenario": "overstretch", "robot": robot},
            )
        )
    return out


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f}"


def phase_table(results: dict[str, dict[str, Any]]) -> str:
    """Markdown: end / max / mean symmetry error per controlled phase, by mode, and the baseline."""
    phases = ("fold", "regrasp_1", "to_plane")
    head = "| run | " + " | ".join(f"{p} end / max / mean" for p in phases) + " | largest stretch | corners | success |"
    lines = [head, "|---|" + "---|" * (len(phases) + 3)]
    for key, label in [(f"fold/{m}", m) for m in MODES] + [("fold/mirror", "mirror baseline")]:
        m = results[key]
        ps = m["phase_symmetry"]
        cells = [" / ".join(_pct(ps.get(p, {}).get(k)) for k in ("end", "max", "mean")) for p in phases]
        corners = f"{m['corner_spread_fraction']:.3f}" if m.get("corner_spread_fraction") is not None else "-"
        lines.append(
            f"| {label} | "
            + " | ".join(cells)
            + f" | {m['max_stretch_ratio']:.3f} | {corners} | {'yes' if m['success'] else 'no'} |"
        )
    limits = results["fold/pinv"]["symmetry_limits"]
    lines += [
        "",
        "Symmetry error in % of the cloth side; limits at the end of the phases: "
        + ", ".join(f"{k} {100 * v:.0f} %" for k, v in limits.items())
        + "; corners: the largest distance between the four original corners at the end, as a fraction of the "
        "side (limit 0.15).",
    ]
    return "\n".join(lines)


def ablation_table(results: dict[str, dict[str, Any]]) -> str:
    """Markdown: largest stretch and smallest obstacle distance with and without each claim's terms."""
    lines = [
        "| mode | over-stretch: largest stretch, defaults | without stretching avoidance | with the paper's noise | "
        "with 4 x the noise | obstacle: smallest distance (mm), defaults | without collision avoidance |",
        "|---|---|---|---|---|---|---|",
    ]
    for mode in MODES:
        on, off = results[f"overstretch/{mode}/on"], results[f"overstretch/{mode}/off"]
        n1, n4 = results[f"overstretch-noise1/{mode}"], results[f"overstretch-noise4/{mode}"]
        o_on, o_off = results[f"obstacle/{mode}/on"], results[f"obstacle/{mode}/off"]
        lines.append(
            f"| {mode} | {on['max_stretch_ratio']:.3f} | {off['max_stretch_ratio']:.3f} | "
            f"{n1['max_stretch_ratio']:.3f} | {n4['max_stretch_ratio']:.3f} | "
            f"{1e3 * o_on['min_obstacle_distance']:.1f} | {1e3 * o_off['min_obstacle_distance']:.1f} |"
        )
    base = {k: results[f"overstretch-baseline/{k}"]["max_stretch_ratio"] for k in ("still", "follow", "mirror")}
    lines += [
        "",
        f"Allowed stretch 1.2; d_min = 5 mm. Baselines of the over-stretch scenario (pinv harness, no controller): "
        f"autonomous grippers that stand still {base['still']:.3f}, that follow the user's grippers "
        f"{base['follow']:.3f}, that mirror them (what symmetry alone asks) {base['mirror']:.3f}.",
    ]
    return "\n".join(lines)


PROBES = (
    ("2.5 cm radius grasp (3 nodes), no bending springs: the harness before", {"corner_grasp": "radius"}),
    ("jaw grasp (4 nodes), no bending springs: the harness now", {}),
    ("jaw grasp, bending springs (1 N/m)", {"cloth": {"bending_stiffness": 1.0}}),
)


def _probe(job: tuple[str, dict[str, Any], int]) -> tuple[str, dict[str, float]]:
    label, kwargs, nodes = job
    sys.path.insert(0, str(ROOT))
    from dr_qp_sim.experiment import FoldConfig
    from dr_qp_sim.probe import probe_model

    with open(os.devnull, "w") as null, contextlib.redirect_stderr(null):
        result = probe_model(FoldConfig(nodes=nodes, **kwargs), (0.5, 2.5))
    return label, result.summary()


def probe_table(rows: list[tuple[str, dict[str, float]]]) -> str:
    kinds = list(rows[0][1])
    lines = ["| cloth and grasp | " + " | ".join(kinds) + " |", "|---|" + "---|" * len(kinds)]
    for label, summary in rows:
        lines.append(f"| {label} | " + " | ".join(f"{summary[k]:.2f}" for k in kinds) + " |")
    return "\n".join(lines)


def probe_findings(rows: list[tuple[str, dict[str, float]]]) -> str:
    """The probed gains' ranges over the grasps, as the theory page quotes them."""
    rot = [summary["rotation in-plane axes"] for _, summary in rows]
    trans = [summary["translation in-plane"] for _, summary in rows]
    over = [t / r for t, r in zip(trans, rot, strict=True)]
    return (
        f"actual/predicted gains of {min(rot):.2f} to {max(rot):.2f} for rotations about in-plane axes, against "
        f"{min(trans):.2f} to {max(trans):.2f} for in-plane translation: relative to translation, the model "
        f"overstates rotation {min(over):.1f} to {max(over):.1f} times (the probed-gains table, 25 x 25, k = 20 /m)."
    )


def write_probe(rows: list[tuple[str, dict[str, float]]], nodes: int, day: str) -> None:
    """probe_table.md and probe_findings.md from the probe's rows (also kept in probe.json)."""
    stamp = f"Generated by `python docs/gen_tables.py --probe` at {nodes} x {nodes} nodes on {day}."
    (GENERATED / "probe_table.md").write_text(probe_table(rows) + "\n\n" + stamp + "\n", encoding="utf-8")
    (GENERATED / "probe_findings.md").write_text(probe_findings(rows) + "\n", encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", type=int, default=25, help="nodes per cloth side (default 25)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--probe", action="store_true", help="measure the probed gains only")
    args = parser.parse_args(argv)
    GENERATED.mkdir(parents=True, exist_ok=True)
    if args.probe:
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            rows = list(pool.map(_probe, [(label, kw, args.nodes) for label, kw in PROBES]))
        day = date.today().isoformat()
        data = {"nodes": args.nodes, "date": day, "rows": rows}
        (GENERATED / "probe.json").write_text(json.dumps(data, indent=1), encoding="utf-8")
        write_probe(rows, args.nodes, day)
        print(f"wrote probe_table.md, probe_findings.md and probe.json to {GENERATED}")
        return 0
    todo = jobs(args.nodes)
    results: dict[str, dict[str, Any]] = {}
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for key, metrics in pool.map(run_fold_metrics, todo):
            results[key] = metrics
            print(f"{key}: stretch {metrics['max_stretch_ratio']:.3f}", file=sys.stderr, flush=True)
    stamp = (
        f"Generated by `python docs/gen_tables.py` at {args.nodes} x {args.nodes} nodes on {date.today().isoformat()}."
    )
    (GENERATED / "phase_table.md").write_text(phase_table(results) + "\n\n" + stamp + "\n", encoding="utf-8")
    (GENERATED / "ablation_table.md").write_text(ablation_table(results) + "\n\n" + stamp + "\n", encoding="utf-8")
    (GENERATED / "tables.json").write_text(json.dumps(results, indent=1), encoding="utf-8")
    print(f"wrote phase_table.md, ablation_table.md and tables.json to {GENERATED}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
