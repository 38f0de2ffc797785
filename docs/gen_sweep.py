"""Generate the sweep's table and figure of docs/sweeps.md from a sweep's summary.

    dr-qp sweep --modes pinv,qp-paper,qp-constrained --noise 0,0.00125,0.005 --nodes 25 \
        --seeds 20 --seed-start 100 --out runs/sweep25
    dr-qp sweep --modes pinv --noise 0.00125 --nodes 13,17,35 --seeds 10 --seed-start 100 --out runs/sizes
    python docs/gen_sweep.py runs/sweep25/summary.json runs/sizes/summary.json   # keep them, then write
    python docs/gen_sweep.py --runs runs/sizes/runs      # keep what each size run did, then write
    python docs/gen_sweep.py                             # rewrite from the committed summary

It copies the sweep's ``summary.json`` to ``docs/generated/sweep_summary.json`` (committed, so
that the table and the figure can be redrawn without the runs) and writes
``docs/generated/sweep_table.md`` (the command that makes the sweep, from the summary's grid,
and the sweep's own markdown table), ``docs/generated/sweep_findings.md`` (the page's paragraph
that quotes the sweep's numbers) and ``docs/generated/sweep_success_vs_noise.png``
(:func:`dr_qp_sim.sweep.plot_success_vs_noise`).  With ``--runs`` it also keeps, per run of the
sizes sweep, what the misses are judged by (``docs/generated/sizes_runs.csv``: the quarter errors,
the user's first re-grasp of B, the ticks with stretched pairs, the largest stretch) and writes
``docs/generated/sizes_misses.md``, which compares the runs that missed with the others.
"""

from __future__ import annotations

import csv
import json
import sys
from datetime import date
from pathlib import Path
from typing import Any

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
GENERATED = DOCS / "generated"
SUMMARY = GENERATED / "sweep_summary.json"
SIZES = GENERATED / "sizes_summary.json"
SIZE_RUNS = GENERATED / "sizes_runs.csv"
RUN_FIELDS = (
    "nodes",
    "seed",
    "quarter_error",
    "mirror_quarter_error",
    "folded_as_the_mirror",
    "b_grasp",
    "stretched_ticks",
    "max_stretch_ratio",
    "to_plane",
)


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


#: The sweep's targets: success in at least this share of the runs at each noise level (x the paper's).
TARGETS = {1: 0.95, 4: 0.80}
CHECKS = (
    ("symmetry_within_limits", "the first fold and the re-grasp within their limits"),
    ("corners_together", "the corners together"),
    ("folded", "the quarter error within its limit"),
    ("folded_as_the_mirror", "within 1.1 times the mirror baseline's"),
)


def findings(summary: dict[str, Any]) -> str:
    """The paragraph of docs/sweeps.md that quotes the sweep's numbers, every one from the summary."""
    cells = summary["cells"]
    noisy = sorted({c["noise"] for c in cells if c["noise"] > 0})
    paper = noisy[0]
    modes = list(dict.fromkeys(c["mode"] for c in cells))
    by = {(c["mode"], c["noise"]): c for c in cells}

    def wins(c: dict[str, Any]) -> str:
        return f"{c['successes']} of {c['runs']}"

    def med(c: dict[str, Any], key: str) -> str:
        q = c.get(key) or {}
        return "-" if q.get("median") is None else f"{q['median']:.2f} %"

    met = all(
        by[(m, n)]["success_rate"] is not None
        and by[(m, n)]["success_rate"] >= TARGETS.get(round(n / paper), TARGETS[4])
        for m in modes
        for n in noisy
    )
    per_mode = "; ".join(
        f"{m}: "
        + " and ".join(wins(by[(m, n)]) for n in noisy)
        + (f" (without noise: {'yes' if by[(m, 0.0)]['successes'] else 'no'})" if (m, 0.0) in by else "")
        for m in modes
    )
    misses = []
    for m in modes:
        for n in noisy:
            c = by[(m, n)]
            failed = [
                f"{label} in {c['completed'] - c[key]}" for key, label in CHECKS if c.get(key, 0) < c["completed"]
            ]
            if failed:
                misses.append(f"{m} at {1e3 * n:g} mm: " + ", ".join(failed))
    pinv = {c["noise"]: c for c in cells if c["mode"] == modes[0]}
    lines = [
        ("**The targets are met.**" if met else "**The targets are not all met.**")
        + " The aim was success under the rule of the [folding page](folding.md#running-it) in at least "
        "95 % of the runs at the paper's noise and 80 % at four times it; measured, at "
        + " and ".join(f"{1e3 * n:g} mm" for n in noisy)
        + f": {per_mode}. "
        + ("Where a run failed, the checks that failed: " + "; ".join(misses) + ". " if misses else "")
        + f"In {modes[0]} mode the first fold ends at {med(pinv[paper], 'phase1_symmetry_error_pct')} of the side "
        f"in the median at the paper's noise (re-grasp {med(pinv[paper], 'regrasp1_symmetry_error_pct')}), the "
        f"cloth's quarter error at {med(pinv[paper], 'quarter_error_pct')} against the mirror baseline's "
        f"{med(pinv[paper], 'mirror_quarter_error_pct')}, and the move to the plane, measured and not limited, at "
        f"{med(pinv[paper], 'final_symmetry_error_pct')}. The largest stretch of any run is "
        f"{max(c['max_stretch_ratio'] for c in cells if c['max_stretch_ratio'] is not None):.3f} (allowed 1.2); "
        f"{summary['failures']} of {summary['runs']} runs failed (raised, blew up or lost their worker).",
    ]
    return "\n".join(lines) + "\n"


def sizes_table(sizes: dict[str, Any], sweep: dict[str, Any]) -> str:
    """Per cloth size, pinv mode at the paper's noise: the phase ends, the quarter errors, corners, success."""
    paper = min(c["noise"] for c in sizes["cells"] if c["noise"] > 0)
    cells = [c for c in sizes["cells"] if c["mode"] == "pinv" and c["noise"] == paper]
    cells += [
        c
        for c in sweep["cells"]
        if c["mode"] == "pinv" and c["noise"] == paper and c["nodes"] not in {x["nodes"] for x in cells}
    ]

    def med(c: dict[str, Any], key: str) -> str:
        q = c.get(key) or {}
        return "-" if q.get("median") is None else f"{q['median']:.2f}"

    grid = sizes["grid"]
    lines = [
        f"pinv mode at {1e3 * paper:g} mm; seeds {grid['seed_start']} to {grid['seed_start'] + grid['seeds'] - 1} "
        f"(the 25 x 25 row: the sweep's seeds {sweep['grid']['seed_start']} to "
        f"{sweep['grid']['seed_start'] + sweep['grid']['seeds'] - 1}); medians, % of the side.",
        "",
        "| nodes | runs | first fold | re-grasp | to the plane | quarter error | mirror's | corners together | success |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for c in sorted(cells, key=lambda c: c["nodes"]):
        lines.append(
            f"| {c['nodes']} | {c['runs']} | {med(c, 'phase1_symmetry_error_pct')} | "
            f"{med(c, 'regrasp1_symmetry_error_pct')} | {med(c, 'final_symmetry_error_pct')} | "
            f"{med(c, 'quarter_error_pct')} | {med(c, 'mirror_quarter_error_pct')} | "
            f"{c['corners_together']} of {c['completed']} | {c['successes']} of {c['runs']} |"
        )
    return "\n".join(lines) + "\n"


def run_row(metrics: dict[str, Any]) -> dict[str, Any]:
    """What one run's ``metrics.json`` says of the checks against the mirror baseline (:data:`RUN_FIELDS`)."""
    b_grasps = [e.get("nodes") for e in metrics["events"] if e["event"] == "B grasps"]
    return {
        "nodes": metrics["nodes"],
        "seed": metrics["seed"],
        "quarter_error": metrics["fold_quality"]["quarter_error"],
        "mirror_quarter_error": metrics["mirror_fold_quality"]["quarter_error"],
        "folded_as_the_mirror": bool(metrics["success_checks"]["folded_as_the_mirror"]),
        "b_grasp": b_grasps[0] if b_grasps else "",  # the first re-grasp's, at the bottom of the user's side
        "stretched_ticks": metrics["stretched_ticks"],
        "max_stretch_ratio": metrics["max_stretch_ratio"],
        "to_plane": metrics["phase_symmetry"]["to_plane"]["end_mean"],
    }


def misses_table(rows: list[dict[str, str]]) -> str:
    """Per size, the runs that missed the check against the mirror baseline beside those that passed it."""
    lines = [
        "| nodes | runs | quarter error, % | B's first re-grasp, nodes | ticks with stretched pairs | largest stretch | to the plane, % |",
        "|---|---|---|---|---|---|---|",
    ]

    def span(values: list[float], fmt: str) -> str:
        lo, hi = min(values), max(values)
        return format(lo, fmt) if lo == hi else f"{lo:{fmt}}-{hi:{fmt}}"

    for nodes in sorted({int(r["nodes"]) for r in rows}):
        of_size = [r for r in rows if int(r["nodes"]) == nodes]
        for missed in (False, True):
            group = [r for r in of_size if (r["folded_as_the_mirror"] == "False") == missed]
            if not group:
                continue
            seeds = ", ".join(r["seed"] for r in group) if missed else f"{len(group)} passed"
            lines.append(
                f"| {nodes} | {('missed: seed ' if missed else '') + seeds} | "
                f"{span([100 * float(r['quarter_error']) for r in group], '.2f')} "
                f"(mirror {100 * float(group[0]['mirror_quarter_error']):.2f}) | "
                f"{span([int(r['b_grasp']) for r in group], 'd')} | "
                f"{span([int(r['stretched_ticks']) for r in group], 'd')} | "
                f"{span([float(r['max_stretch_ratio']) for r in group], '.3f')} | "
                f"{span([100 * float(r['to_plane']) for r in group], '.1f')} |"
            )
    return "\n".join(lines) + "\n"


def keep_runs(folder: Path) -> None:
    """Write :data:`SIZE_RUNS` from every ``*/metrics.json`` under ``folder`` (a sweep's ``runs``)."""
    rows = [run_row(json.loads(p.read_text(encoding="utf-8"))) for p in sorted(folder.glob("*/metrics.json"))]
    rows.sort(key=lambda r: (r["nodes"], r["seed"]))
    with SIZE_RUNS.open("w", newline="", encoding="utf-8") as f:
        writer = csv.DictWriter(f, fieldnames=RUN_FIELDS, lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)


def main(argv: list[str]) -> int:
    """Copy the given summary (if any), then write the table and the figure from the committed copy."""
    sys.path.insert(0, str(ROOT))
    from dr_qp_sim.sweep.report import plot_success_vs_noise

    if argv[:1] == ["--runs"]:
        keep_runs(Path(argv[1]))
        argv = argv[2:]
    for given, kept in zip(argv, (SUMMARY, SIZES)):  # the sweep's summary, then the sizes' one
        summary = json.loads(Path(given).read_text(encoding="utf-8"))
        summary.setdefault("measured", date.today().isoformat())
        kept.write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
    summary = json.loads(SUMMARY.read_text(encoding="utf-8"))
    if SIZES.exists():
        sizes = json.loads(SIZES.read_text(encoding="utf-8"))
        (GENERATED / "sizes_table.md").write_text(sizes_table(sizes, summary), encoding="utf-8")
    if SIZE_RUNS.exists():
        with SIZE_RUNS.open(encoding="utf-8") as f:
            (GENERATED / "sizes_misses.md").write_text(misses_table(list(csv.DictReader(f))), encoding="utf-8")
    (GENERATED / "sweep_table.md").write_text(sweep_table(summary), encoding="utf-8")
    (GENERATED / "sweep_findings.md").write_text(findings(summary), encoding="utf-8")
    plot_success_vs_noise(summary, GENERATED / "sweep_success_vs_noise.png")
    print(f"wrote sweep_table.md, sweep_findings.md and sweep_success_vs_noise.png to {GENERATED}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
