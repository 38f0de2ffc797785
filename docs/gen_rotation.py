"""Generate the rotation table of docs/theory.md: the fold with each treatment of rotation.

    python docs/gen_rotation.py              # 25 x 25, 14 deterministic runs: about 5 minutes on two cores
    python docs/gen_rotation.py --replot     # the table and findings again from rotation.json

Runs the noise-free fold (pinv mode) with the paper's equations (``ControllerConfig.paper()``),
with translation-only grippers, with the weight on angular velocity at three length scales under
the reference's clamp, with the paper's twists under the speed-limited least squares, and with the
defaults; each at the reference cloth's k = 14 /m and at the fold's k = 20 /m.  It rewrites
``docs/generated/rotation_table.md`` and ``docs/generated/rotation_findings.md`` (included by
docs/theory.md) and ``docs/generated/rotation.json`` with the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from concurrent.futures import ProcessPoolExecutor
from datetime import date
from pathlib import Path
from typing import Any

import numpy as np

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
GENERATED = DOCS / "generated"
DATA = GENERATED / "rotation.json"
KS = (14.0, 20.0)
PHASES = ("fold", "regrasp_1", "to_plane")

# (key, label, ControllerConfig changes on top of the library's defaults; "paper" is the preset)
TREATMENTS: tuple[tuple[str, str, dict[str, Any]], ...] = (
    ("paper", "the paper (`ControllerConfig.paper()`: no weight, clamp)", {}),
    ("none", 'translation only (`rotation="none"`)', {"rotation": "none"}),
    ("l0.25-clamp", "`rotation_length` 0.25 m, clamp", {"rotation_length": 0.25, "speed_limit": "clamp"}),
    ("l0.5-clamp", "`rotation_length` 0.5 m, clamp", {"rotation_length": 0.5, "speed_limit": "clamp"}),
    ("l1-clamp", "`rotation_length` 1.0 m, clamp", {"rotation_length": 1.0, "speed_limit": "clamp"}),
    ("l0-limited", "`rotation_length` 0, speed-limited least squares", {"rotation_length": 0.0}),
    ("defaults", "defaults (`rotation_length` 0.5 m, speed-limited least squares)", {}),
)


def controller(key: str, k: float) -> dict[str, Any]:
    """The ``FoldConfig.controller`` of one cell: the treatment's changes (the paper: its whole preset) and its k."""
    sys.path.insert(0, str(ROOT))
    from dr_qp import ControllerConfig

    if key == "paper":
        return ControllerConfig.paper(k_trans=k, k_rot=k).to_dict()
    return {**next(ch for name, _, ch in TREATMENTS if name == key), "k_trans": k, "k_rot": k}


def jobs(nodes: int) -> list[tuple[str, dict[str, Any]]]:
    """Every run of the table, keyed ``treatment/k``, in the form of ``gen_tables.run_fold_metrics``."""
    return [
        (f"{key}/k{k:g}", {"mode": "pinv", "nodes": nodes, "controller": controller(key, k)})
        for key, _, _ in TREATMENTS
        for k in KS
    ]


def configs(nodes: int = 25) -> dict[str, Any]:
    """``{key: FoldConfig}`` of every run (what the docs test compares with the page)."""
    sys.path.insert(0, str(DOCS))
    from gen_tables import fold_configs

    return fold_configs(jobs(nodes))


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.2f} %"


def rotation_table(results: dict[str, dict[str, Any]]) -> str:
    """Markdown: per treatment and k, each robot-held phase's end, the largest |w| and stretch."""
    lines = [
        "| treatment | k (1/m) | first fold | re-grasp | to the plane | largest commanded $\\lvert\\omega\\rvert$ (rad/s) "
        "| largest stretch | success |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for key, label, _ in TREATMENTS:
        for k in KS:
            m = results[f"{key}/k{k:g}"]
            ends = " | ".join(_pct(m["phase_symmetry"].get(p, {}).get("end_mean")) for p in PHASES)
            lines.append(
                f"| {label} | {k:g} | {ends} | {m['max_angular_speed']:.2f} | {m['max_stretch_ratio']:.3f} "
                f"| {'yes' if m['success'] else 'no'} |"
            )
    lines += [
        "",
        "25 x 25, no noise, pinv mode. Phase ends: the symmetry error's mean over the phase's last 0.2 s, % of the "
        "side. Largest commanded $\\lvert\\omega\\rvert$: the largest angular-velocity component the controller sent, "
        "after its speed limit. Success: the folding page's rule.",
    ]
    return "\n".join(lines)


def _end(results: dict[str, dict[str, Any]], key: str, phase: str = "fold") -> float:
    return float(results[key]["phase_symmetry"][phase]["end_mean"])


def findings(results: dict[str, dict[str, Any]]) -> str:
    """What the theory page says of the table, with the table's numbers."""

    def end(key: str, k: float, phase: str = "fold") -> str:
        return _pct(_end(results, f"{key}/k{k:g}", phase))

    def spin(key: str, k: float) -> str:
        return f"{results[f'{key}/k{k:g}']['max_angular_speed']:.2f} rad/s"

    clamped = ("l0.25-clamp", "l0.5-clamp", "l1-clamp")  # the length scale under the reference's clamp
    spread = max(np.ptp([_end(results, f"{key}/k{k:g}") for key in clamped]) for k in KS)
    folded = [key for key in results if results[key]["success"]]
    plane = [_end(results, key, "to_plane") for key in folded]
    return (
        f"With the paper's equations the first fold ends {end('paper', 20)} of the side off symmetric at the "
        f"fold's k = 20 /m and {end('paper', 14)} at the reference's 14 (the move to the plane "
        f"{end('paper', 20, 'to_plane')} and {end('paper', 14, 'to_plane')}), the grippers turning at up to "
        f"{spin('paper', 20)} and {spin('paper', 14)}. The paper's rotation alone, under the speed-limited least "
        f"squares (`rotation_length` 0), ends it at {end('l0-limited', 20)} and {end('l0-limited', 14)}, turning at "
        f"up to {spin('l0-limited', 20)}. Translation-only grippers end it at {end('none', 20)} and "
        f"{end('none', 14)}, and the defaults at {end('defaults', 20)} and {end('defaults', 14)}, turning at up to "
        f"{spin('defaults', 20)}: the weight keeps the grippers from turning at their limit. Between 0.25 and "
        f"1.0 m (under the clamp, {len(clamped) * len(KS)} runs) the length scale moves the first fold's end by at most "
        f"{100 * spread:.2f} % of the side at either k. The move to the plane ends {100 * min(plane):.2f} to "
        f"{100 * max(plane):.2f} % off in the {len(folded)} runs that succeed."
    )


def write(results: dict[str, dict[str, Any]], nodes: int) -> None:
    stamp = f"Generated by `python docs/gen_rotation.py` at {nodes} x {nodes} nodes on {date.today().isoformat()}."
    (GENERATED / "rotation_table.md").write_text(rotation_table(results) + "\n\n" + stamp + "\n", encoding="utf-8")
    (GENERATED / "rotation_findings.md").write_text(findings(results) + "\n", encoding="utf-8")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--nodes", type=int, default=25, help="nodes per cloth side (default 25)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--replot", action="store_true", help="the table and findings again from rotation.json")
    args = parser.parse_args(argv)
    GENERATED.mkdir(parents=True, exist_ok=True)
    if args.replot:
        data = json.loads(DATA.read_text(encoding="utf-8"))
        write(data["results"], data["nodes"])
        return 0
    sys.path.insert(0, str(DOCS))
    from gen_tables import run_fold_metrics  # one fold in a worker, the metrics the fold tables keep

    results: dict[str, dict[str, Any]] = {}
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for key, metrics in pool.map(run_fold_metrics, jobs(args.nodes)):
            results[key] = metrics
            fold = metrics["phase_symmetry"]["fold"]["end_mean"]
            print(f"{key}: first fold {100 * fold:.2f} %", file=sys.stderr, flush=True)
    DATA.write_text(json.dumps({"nodes": args.nodes, "results": results}, indent=1), encoding="utf-8")
    write(results, args.nodes)
    print(f"wrote rotation_table.md, rotation_findings.md and rotation.json to {GENERATED}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
