"""Generate the sweep's table and figure of docs/sweeps.md from a sweep's summary.

    dr-qp sweep --modes pinv,qp-paper,qp-constrained --noise 0,0.00125,0.005 --nodes 25 \
        --seeds 20 --seed-start 100 --out runs/sweep25
    python docs/gen_sweep.py runs/sweep25/summary.json   # keep that summary, then write
    python docs/gen_sweep.py                             # rewrite from the committed summary

It copies the sweep's ``summary.json`` to ``docs/generated/sweep_summary.json`` (committed, so
that the table and the figure can be redrawn without the runs) and writes
``docs/generated/sweep_table.md`` (the command that makes the sweep, from the summary's grid,
and the sweep's own markdown table), ``docs/generated/sweep_findings.md`` (the page's paragraph
that quotes the sweep's numbers) and ``docs/generated/sweep_success_vs_noise.png``
(:func:`dr_qp_sim.sweep.plot_success_vs_noise`).
"""

from __future__ import annotations

import json
import sys
from datetime import date
from pathlib import Path
from typing import Any

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
GENERATED = DOCS / "generated"
SUMMARY = GENERATED / "sweep_summary.json"


def command(grid: dict[str, Any]) -> str:
    """The ``dr-qp sweep`` command line of a summary's grid (the options the docs' sweep sets)."""
    parts = [
        "dr-qp sweep",
        f"--modes {','.join(grid['modes'])}",
        f"--noise {','.join(f'{v:g}' for v in grid['noise'])}",
        f"--nodes {','.join(str(n) for n in grid['nodes'])}",
        f"--seeds {grid['seeds']}",
        f"--seed-start {grid['seed_start']}",
    ]
    if grid.get("obstacle") and any(grid["obstacle"]):
        parts.append("--obstacle " + ",".join("on" if o else "off" for o in grid["obstacle"]))
    if list(grid.get("models") or ["dr"]) != ["dr"]:
        parts.append(f"--models {','.join(grid['models'])}")
    return " ".join(parts) + " --out runs/sweep25"


def sweep_table(summary: dict[str, Any]) -> str:
    """The markdown that docs/sweeps.md includes."""
    from dr_qp_sim.sweep.report import _LEGEND, format_table

    grid = summary["grid"]
    last = grid["seed_start"] + grid["seeds"] - 1
    lines = [
        f"Measured on {summary.get('measured', 'an unrecorded date')}, on seeds {grid['seed_start']} to {last} "
        f"({grid['nodes'][0]} x {grid['nodes'][0]} nodes):",
        "",
        "```bash",
        command(grid),
        "```",
        "",
        format_table(summary, markdown=True),
        "",
        _LEGEND,
    ]
    return "\n".join(lines) + "\n"


def findings(summary: dict[str, Any]) -> str:
    """The paragraph of docs/sweeps.md that quotes the sweep's numbers, every one from the summary."""
    cells = summary["cells"]
    noisy = sorted({c["noise"] for c in cells if c["noise"] > 0})
    paper, four = noisy[0], noisy[-1]
    pinv = {c["noise"]: c for c in cells if c["mode"] == "pinv"}
    con = {c["noise"]: c for c in cells if c["mode"] == "qp-constrained"}

    def same(key: str) -> bool:  # whether every mode gives pinv mode's value at every noise level
        return all(c[key] == pinv[c["noise"]][key] for c in cells)

    def med(c: dict[str, Any], key: str) -> str:
        return f"{c[key]['median']:.1f} %"

    from dr_qp_sim.experiment import FoldConfig

    every = " in every mode" if same("successes") else " in pinv mode"
    lim = {n: {k: f"{100 * v:g}" for k, v in FoldConfig.default_symmetry_limits(n).items()} for n in (0.0, paper)}
    lines = [
        "**The targets are not reached.** The aim was success in at least 95 % of the runs at the paper's "
        f"noise and 80 % at four times it; measured: {pinv[paper]['successes']} of {pinv[paper]['runs']} and "
        f"{pinv[four]['successes']} of {pinv[four]['runs']}{every}. The first fold and the re-grasp hold their "
        f"limits in the median (pinv mode: first fold {med(pinv[paper], 'phase1_symmetry_error_pct')} and "
        f"{med(pinv[four], 'phase1_symmetry_error_pct')} of the side, limit {lim[paper]['fold']} %; re-grasp "
        f"{med(pinv[paper], 'regrasp1_symmetry_error_pct')} and {med(pinv[four], 'regrasp1_symmetry_error_pct')}), "
        f"the corners end together in {pinv[paper]['corners_together']} and {pinv[four]['corners_together']} of "
        f"{pinv[paper]['runs']}, and the largest stretch of any run is "
        f"{max(c['max_stretch_ratio'] for c in cells):.3f} (allowed 1.2). What fails is the move to the plane: "
        f"{med(pinv[paper], 'final_symmetry_error_pct')} and {med(pinv[four], 'final_symmetry_error_pct')} of the "
        f"side in the median against a limit of {lim[paper]['to_plane']} % with noise "
        f"({pinv[0.0]['final_symmetry_error_pct']['median']:.1f} % without noise, limit {lim[0.0]['to_plane']} %).",
        "",
        "The three modes give the same runs to within a few hundredths of a percent: the paper QP equals pinv "
        "mode to solver tolerance, and the constrained QP, whose rows rarely bind in the fold, tracks within "
        f"{con[paper]['final_symmetry_error_pct']['median'] / pinv[paper]['final_symmetry_error_pct']['median']:.3f} "
        "times pinv mode's symmetry error at the paper's noise "
        f"({con[paper]['final_symmetry_error_pct']['median']:.2f} % against "
        f"{pinv[paper]['final_symmetry_error_pct']['median']:.2f} %); {summary['failures']} of {summary['runs']} "
        "runs failed (raised, blew up or lost their worker).",
    ]
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    """Copy the given summary (if any), then write the table and the figure from the committed copy."""
    sys.path.insert(0, str(ROOT))
    from dr_qp_sim.sweep.report import plot_success_vs_noise

    if argv:
        summary = json.loads(Path(argv[0]).read_text(encoding="utf-8"))
        summary.setdefault("measured", date.today().isoformat())
        SUMMARY.write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
    summary = json.loads(SUMMARY.read_text(encoding="utf-8"))
    (GENERATED / "sweep_table.md").write_text(sweep_table(summary), encoding="utf-8")
    (GENERATED / "sweep_findings.md").write_text(findings(summary), encoding="utf-8")
    plot_success_vs_noise(summary, GENERATED / "sweep_success_vs_noise.png")
    print(f"wrote sweep_table.md, sweep_findings.md and sweep_success_vs_noise.png to {GENERATED}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
