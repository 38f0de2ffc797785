"""The sweep's reports: the table, ``summary.md`` and the plots."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .grid import Cell, Grid
from .results import read_results
from .stats import _num, summarise

# --------------------------------------------------------------------------- table, markdown, plots

_COLUMNS = (
    ("mode", "mode"),
    ("solver", "solver"),
    ("variant", "model"),
    ("noise", "noise m"),
    ("obstacle", "obst"),
    ("nodes", "nodes"),
    ("runs", "runs"),
    ("success", "success [95% CI]"),
    ("checks", "sym / corners / folded / as mirror"),
    ("phase1", "fold end % [IQR]"),
    ("regrasp1", "re-grasp end % [IQR]"),
    ("final", "to-plane end % [IQR]"),
    ("quarter", "quarter % [IQR]"),
    ("mirror", "mirror's quarter %"),
    ("stretch", "max stretch"),
    ("obst_dist", "min obst mm"),
    ("tick", "tick ms"),
    ("failures", "failed"),
)


def _cell(c: Mapping[str, Any]) -> Cell:
    """The Cell of a summary's cell."""
    params = tuple((c.get("params") or {}).items())
    sensing = tuple((c.get("sensing") or {}).items())
    model, scenario = c.get("model", "dr"), c.get("scenario", "fold")
    return Cell(c["mode"], c["solver"], c["noise"], c["obstacle"], c["nodes"], model, params, sensing, scenario)


def _pct(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.0f}%"


def _spread(q: Mapping[str, Any]) -> str:
    if not q.get("n"):
        return "-"
    if q["n"] == 1:  # one run: its value, no quartiles
        return f"{q['median']:.2f}"
    return f"{q['median']:.2f} [{q['q1']:.2f}, {q['q3']:.2f}]"


def _cells_text(cell: Mapping[str, Any]) -> dict[str, str]:
    ci = cell["success_ci95"]
    if cell["success_rate"] is None:
        success = "-"
    elif cell.get("deterministic") and cell["runs"] == 1:  # one deterministic run: no interval
        success = "yes" if cell["successes"] else "no"
    else:
        success = f"{_pct(cell['success_rate'])} [{_pct(ci[0])}, {_pct(ci[1])}]"
    if cell["runs"] < cell["planned"]:
        runs = f"{cell['runs']}/{cell['planned']}"
    else:
        runs = str(cell["runs"])
    d = cell["min_obstacle_distance_m"]
    return {
        "mode": cell["mode"],
        "solver": cell["solver"] or "-",
        "variant": _cell(cell).variant or "dr",
        "noise": f"{cell['noise']:g}",
        "obstacle": "on" if cell["obstacle"] else "off",
        "nodes": str(cell["nodes"]),
        "runs": runs,
        "success": success,
        "checks": " / ".join(
            str(cell.get(k, 0))
            for k in ("symmetry_within_limits", "corners_together", "folded", "folded_as_the_mirror")
        ),
        "quarter": _spread(cell.get("quarter_error_pct") or {}),
        "mirror": _spread(cell.get("mirror_quarter_error_pct") or {}),
        "final": _spread(cell["final_symmetry_error_pct"]),
        "phase1": _spread(cell["phase1_symmetry_error_pct"]),
        "regrasp1": _spread(cell.get("regrasp1_symmetry_error_pct") or {}),
        "stretch": "-" if cell["max_stretch_ratio"] is None else f"{cell['max_stretch_ratio']:.3f}",
        "obst_dist": "-" if d is None else f"{1e3 * d:.1f}",
        "tick": "-" if cell["controller_tick_ms_median"] is None else f"{cell['controller_tick_ms_median']:.2f}",
        "failures": str(cell["failures"]),
    }


def format_table(summary: Mapping[str, Any], markdown: bool = False) -> str:
    """The per-cell table: aligned text for a terminal, or a markdown table."""
    rows = [_cells_text(c) for c in summary["cells"]]
    heads = [h for _, h in _COLUMNS]
    keys = [k for k, _ in _COLUMNS]
    if markdown:
        lines = ["| " + " | ".join(heads) + " |", "|" + "|".join("---" for _ in heads) + "|"]
        lines += ["| " + " | ".join(r[k] for k in keys) + " |" for r in rows]
        return "\n".join(lines)
    width = [max(len(h), *(len(r[k]) for r in rows)) if rows else len(h) for k, h in _COLUMNS]
    left = {"mode", "solver", "variant", "obstacle"}
    lines = ["  ".join(h.ljust(w) for h, w in zip(heads, width)), "  ".join("-" * w for w in width)]
    for r in rows:
        lines.append("  ".join(r[k].ljust(w) if k in left else r[k].rjust(w) for k, w in zip(keys, width)))
    return "\n".join(lines)


_LEGEND = (
    "success: successful runs / runs (a failed run counts as unsuccessful), 95 % Wilson interval; a cell "
    "without noise is deterministic and is one run (yes/no). sym / corners / folded / as mirror: completed runs "
    "whose first fold and re-grasp ended within their symmetry limits / whose four corners ended together / "
    "whose quarter error ended within its limit / within 1.1 times the mirror baseline's (the success rule's "
    "checks, docs' folding page). Symmetry errors: % of the cloth side at the end (the mean over the last "
    "0.2 s) of the first fold, of the re-grasp and of the move to the plane (measured, not limited), median "
    "[first, third quartile] over completed runs. quarter: the cloth's quarter error at the end, % of the side; "
    "mirror's: the mirror baseline's on the same scene. max stretch: largest current/rest length of a structural "
    "pair in any completed run. min obst: smallest gripper-obstacle distance in any completed run, mm "
    "(negative: penetration). tick: median of the runs' median controller tick, ms. failed: runs that "
    "raised, blew up or lost their worker."
)


def _markdown(summary: Mapping[str, Any], out: Path) -> str:
    g = summary["grid"]
    lines = [
        "# Fold sweep",
        "",
        f"Output folder: `{out}`.  Runs: {summary['runs']} of {summary['planned']}, "
        f"successes: {summary['successes']}, failures: {summary['failures']}.",
        "",
        f"Grid: modes {', '.join(g['modes'])}; solvers {', '.join(g['solvers'])} (qp modes); "
        f"noise {', '.join(f'{v:g}' for v in g['noise'])} m; obstacle "
        f"{', '.join('on' if v else 'off' for v in g['obstacle'])}; nodes {', '.join(map(str, g['nodes']))}; "
        f"{g['seeds']} seeds per noisy cell from seed {g.get('seed_start', 0)} (one run without noise); phase time {g['phase_time'] if g['phase_time'] is not None else 'default'} s"
        + (f"; FoldConfig overrides {g['fold']}" if g["fold"] else "")
        + ".",
        "",
        format_table(summary, markdown=True),
        "",
        _LEGEND,
        "",
        "![success vs noise](success_vs_noise.png)",
        "",
        "![final symmetry error](symmetry_error.png)",
        "",
    ]
    return "\n".join(lines)


def _panels(summary: Mapping[str, Any]) -> list[tuple[bool, int]]:
    g = summary["grid"]
    return [(bool(o), int(n)) for o in g["obstacle"] for n in g["nodes"]]


def _series(summary: Mapping[str, Any]) -> list[str]:
    return list(dict.fromkeys(_cell(c).series for c in summary["cells"]))


def _figure(panels: int) -> tuple[Any, list[Any]]:
    from matplotlib.figure import Figure  # no pyplot: no global state, no GUI backend

    cols = min(panels, 3)
    rows = math.ceil(panels / cols)
    fig = Figure(figsize=(5.0 * cols, 3.8 * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False).ravel().tolist()
    for ax in axes[panels:]:
        ax.set_visible(False)
    return fig, axes[:panels]


def plot_success_vs_noise(summary: Mapping[str, Any], path: Path) -> None:
    """Success rate against noise: a point per mode (and solver) and noise level, no lines.

    The noise axis is numeric (mm), so unequal steps look unequal.  The 95 % Wilson interval is
    the error bar (none for a deterministic cell of one run).  Series that coincide are set a
    little apart along the axis, by a fixed fraction of the noise range, and each has its own
    marker, so that every point stays visible; the caption says so.
    """
    noise = [float(v) for v in summary["grid"]["noise"]]
    series, panels = _series(summary), _panels(summary)
    fig, axes = _figure(len(panels))
    span = 1e3 * (max(noise) - min(noise)) if len(noise) > 1 else 1.0
    step = 0.025 * span  # mm between neighbouring series at one noise level
    markers = "osD^vP*X"
    for ax, (obstacle, nodes) in zip(axes, panels):
        for k, name in enumerate(series):
            xs, ys, lo, hi = [], [], [], []
            for c in summary["cells"]:
                cell = _cell(c)
                if cell.series != name or c["obstacle"] != obstacle or c["nodes"] != nodes or not c["runs"]:
                    continue
                xs.append(1e3 * float(c["noise"]) + (k - (len(series) - 1) / 2) * step)
                ys.append(100 * c["success_rate"])
                if c.get("deterministic") and c["runs"] == 1:  # one deterministic run: no interval
                    lo.append(0.0)
                    hi.append(0.0)
                else:
                    lo.append(max(0.0, 100 * (c["success_rate"] - c["success_ci95"][0])))
                    hi.append(max(0.0, 100 * (c["success_ci95"][1] - c["success_rate"])))
            if xs:
                ax.errorbar(
                    xs, ys, yerr=[lo, hi], marker=markers[k % len(markers)], linestyle="none", capsize=3, label=name
                )
        ax.set_xticks([1e3 * v for v in noise], [f"{1e3 * v:g}" for v in noise])
        ax.set_xlim(1e3 * min(noise) - 0.06 * span, 1e3 * max(noise) + 0.06 * span)
        ax.set_ylim(-3, 103)
        ax.set_xlabel("sensing noise std per coordinate (mm)")
        ax.set_ylabel("success rate (% of runs)")
        ax.set_title(f"{nodes} nodes per side, obstacle {'on' if obstacle else 'off'}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    fig.suptitle(
        "Fold success rate; error bars: 95 % Wilson interval\n"
        "(no noise: one deterministic run, no bar; the series at one\n"
        "noise level are drawn slightly apart so that equal rates show)",
        fontsize="medium",
    )
    fig.savefig(path, dpi=110)


def plot_symmetry_error(
    summary: Mapping[str, Any], rows: Mapping[str, Mapping[str, str]], grid: Grid, path: Path
) -> None:
    """Plot the final symmetry error (% of the side) of the completed runs.

    A box per mode (and solver) and noise level, with the runs drawn over it.
    """
    noise = list(grid.noise)
    series, panels = _series(summary), _panels(summary)
    colours = [f"C{k % 10}" for k in range(len(series))]
    data: dict[tuple[str, float, bool, int], list[float]] = {}
    for spec in grid.runs():
        row = rows.get(spec.run_id)
        value = None if row is None or row["status"] != "ok" else _num(row["final_symmetry_error_fraction"])
        if value is not None:
            key = (spec.cell.series, spec.cell.noise, spec.cell.obstacle, spec.cell.nodes)
            data.setdefault(key, []).append(100 * value)
    fig, axes = _figure(len(panels))
    width = 0.7 / max(1, len(series))
    rng = np.random.default_rng(0)  # jitter of the points only
    for ax, (obstacle, nodes) in zip(axes, panels):
        for k, name in enumerate(series):
            for j, level in enumerate(noise):
                values = data.get((name, level, obstacle, nodes))
                if not values:
                    continue
                x = j + (k - (len(series) - 1) / 2) * width
                ax.boxplot(
                    [values],
                    positions=[x],
                    widths=0.8 * width,
                    showfliers=False,
                    patch_artist=True,
                    boxprops={"facecolor": colours[k], "alpha": 0.35},
                    medianprops={"color": colours[k]},
                )
                ax.scatter(x + rng.uniform(-0.25, 0.25, len(values)) * width, values, s=9, color=colours[k], zorder=3)
        for k, name in enumerate(series):
            ax.scatter([], [], color=colours[k], label=name)
        ax.set_xticks(range(len(noise)), [f"{1e3 * v:g}" for v in noise])
        ax.set_xlim(-0.5, len(noise) - 0.5)
        ax.set_xlabel("sensing noise std per coordinate (mm)")
        ax.set_ylabel("final symmetry error (% of side)")
        ax.set_title(f"{nodes} nodes per side, obstacle {'on' if obstacle else 'off'}")
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize="small")
    fig.suptitle("Final symmetry error of completed runs")
    fig.savefig(path, dpi=110)


def write_reports(grid: Grid, out: Path, rows: Mapping[str, Mapping[str, str]] | None = None) -> dict[str, Any]:
    """Write ``summary.json``, ``summary.md`` and the two plots from ``results.csv``; return the summary."""
    rows = read_results(out / "results.csv") if rows is None else rows
    summary = summarise(grid, rows)
    (out / "summary.json").write_text(json.dumps(summary, indent=1) + "\n", encoding="utf-8")
    (out / "summary.md").write_text(_markdown(summary, out), encoding="utf-8")
    plot_success_vs_noise(summary, out / "success_vs_noise.png")
    plot_symmetry_error(summary, rows, grid, out / "symmetry_error.png")
    return summary
