"""The benchmark's tables (terminal and docs) and its JSON."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from .common import (
    REFERENCE_N,
    _fmt,
    _pct,
    _sci,
)
from .scenes import STRETCH

# --------------------------------------------------------------------------- tables


def _header(results: dict[str, Any]) -> str:
    m = results["machine"]
    s = results["settings"]
    v = m["versions"]
    quick = " **(quick run: tiny sizes and few ticks, not a measurement)**" if s["quick"] else ""
    return (
        f"Measured by `dr-qp bench` on {results['created'][:10]}{quick}: {m['cpu']}, {m['cpu_count']} cores, "
        f"Python {m['python']}, NumPy {v['numpy']}, pybullet {v['pybullet']}; load average "
        f"{_load_text(results.get('load_average_start'))} at the start and {_load_text(results.get('load_average_end'))} "
        f"at the end (the machine is shared); OpenBLAS threads {_threads_text(s)}. Times in ms. Controller ticks: medians over {s['ticks']} ticks after {s['warmup']} "
        f"warm-up ticks, every configuration on the same input (`bench/scenes.py`: the cloth hanging in front of "
        f"three obstacles, two autonomous grippers, six pairs over-stretched to {STRETCH:.2f} times their rest "
        f'length, desired velocities from `SymmetryTask`, the library\'s default configuration). "tick" is the wall '
        f"time of the `Controller.step` call; the parts are `Command.timings`.\n"
    )


def _threads_text(settings: dict[str, Any]) -> str:
    used = sorted(set(settings.get("blas_threads", {}).values()))
    found = sorted(set(settings.get("blas_threads_found", {}).values()))
    if not used:
        return "unknown"
    text = "/".join(str(v) for v in used)
    return text if used == found else f"{text} (`--blas-threads`; {'/'.join(str(v) for v in found)} by default)"


def _load_text(load: list[float] | None) -> str:
    return "-" if not load else " / ".join(f"{x:.2f}" for x in load)


def render_tables(results: dict[str, Any]) -> dict[str, str]:
    """The markdown of ``bench_table.md`` and ``solver_table.md``."""
    return {"bench": _bench_table(results), "solvers": _solver_table(results)}


def _bench_table(results: dict[str, Any]) -> str:
    lines = [_header(results)]
    lines.append(
        "| cloth | implementation | tick (ms) | total | Jacobian | stretching | collision | build | solve "
        "| µs per node | % of a pybullet step | ticks |"
    )
    lines.append("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for e in results["sizes"]:
        cloth = f"{e['n']} x {e['n']}"
        d = e["derived"]
        sim = e.get("sim", {})
        rows = [("pinv", "pinv")]
        for form in ("paper", "constrained"):
            fastest = d[f"fastest_{form}_solver"]
            if fastest:
                rows.append((f"qp-{form}/{fastest}", f"{form} QP, {fastest} (fastest)"))
        for label, name in rows:
            rec = e["controller"][label]
            m = rec["median_ms"]
            lines.append(
                f"| {cloth} | {name} | **{_fmt(rec['tick_ms'])}** | {_fmt(m.get('total'))} | {_fmt(m.get('jacobian'))} "
                f"| {_fmt(m.get('stretching'))} | {_fmt(m.get('collision'))} | {_fmt(m.get('build'))} "
                f"| {_fmt(m.get('solve'))} | {_fmt(d['us_per_node'].get(label), 3)} "
                f"| {_pct(d['fraction_of_sim_step'].get(label))} | {rec['ticks']} |"
            )
        naive = e.get("naive")
        if naive:
            m = naive["median_ms"]
            lines.append(
                f"| {cloth} | straightforward NumPy (pinv) | **{_fmt(naive['tick_ms'], 2)}** | {_fmt(m.get('total'), 2)} "
                f"| {_fmt(m.get('jacobian'), 2)} | {_fmt(m.get('stretching'), 2)} | {_fmt(m.get('collision'), 2)} | - "
                f"| {_fmt(m.get('solve'), 2)} | {_fmt(1e3 * naive['tick_ms'] / e['nodes'], 3)} "
                f"| {_pct(naive['tick_ms'] / sim['step_ms'] if sim.get('step_ms') else None)} | {naive['ticks']} |"
            )
        arms = e.get("arms")
        if arms:
            lines.append(
                f"| {cloth} | {arms['arms']} arms' answers, batched (`arm_answers`) | **{_fmt(arms['batched_ms'], 2)}** "
                f"| - | - | - | - | - | - | - | - | {arms['rounds']} rounds |"
            )
            lines.append(
                f"| {cloth} | {arms['arms']} separate ticks, one Controller per arm | **{_fmt(arms['separate_ms'], 2)}** "
                f"| - | - | - | - | - | - | - | - | {arms['rounds']} rounds |"
            )
            if arms.get("bandit_tick_ms"):
                lines.append(
                    f'| {cloth} | the bandit\'s tick (`model="bandit"`), alternated with `model="dr"`\'s '
                    f"{_fmt(arms['single_tick_ms'], 2)} ms | **{_fmt(arms['bandit_tick_ms'], 2)}** "
                    f"| - | - | - | - | - | - | - | - | {arms['bandit_ticks']} ticks |"
                )
        if sim.get("step_ms"):
            lines.append(
                f"| {cloth} | pybullet step ({sim['substeps']} substeps) | **{_fmt(sim['step_ms'], 2)}** | - | - | - | - "
                f"| - | - | {_fmt(1e3 * sim['step_ms'] / e['nodes'], 3)} | 100 % | {sim['steps']} steps |"
            )
        gym = e.get("gym", {})
        if gym.get("step_ms"):
            lines.append(
                f"| {cloth} | Gymnasium step (`dr_qp/CollabFold-v0`, the storyboard): dr_qp "
                f"{_fmt(gym['controller_ms'], 2)} + pybullet {_fmt(gym['simulation_ms'], 2)} "
                f"({round(gym['control_period'] / gym['dt'])} steps of {1e3 * gym['dt']:g} ms, {gym['substeps']} substeps) "
                f"| **{_fmt(gym['step_ms'], 2)}** | - | - | - | - | - | - | {_fmt(1e3 * gym['step_ms'] / e['nodes'], 3)} "
                f"| - | {gym['steps']} steps |"
            )
    lines.append("")
    lines.append(
        "The straightforward implementation (`bench/naive.py`) assembles the dense 3N x 6G Jacobian block by block "
        "in Python loops, takes `numpy.linalg.pinv` of it, computes the stretching term over the same pairs in "
        'plain NumPy and equation (2) with `numpy.linalg.pinv` (its "collision" includes equation (2)); it is '
        "timed for a budget of "
        f"{results['settings']['budget_s']:g} s per size (at least 3 ticks), the pybullet step likewise after a few "
        "warm-up steps (10 up to 45 x 45, 2 above): at 70 x 70 and 100 x 100 one step takes about half a second "
        'and two seconds, so only a few steps are measured there (column "ticks"). The Gymnasium step is one '
        "step of `dr_qp/CollabFold-v0` (`dr_qp_sim.gym_env`, agent `user`, the storyboard policy): one control "
        "tick of the fold's harness (dr_qp's tick and two pybullet steps of 5 ms, more substeps than the 1/240 s "
        "step above), from the start of the fold after 5 warm-up steps, timed likewise; its parts are "
        "`env.timings` (odd sizes up to 45 x 45).\n"
    )
    lines.append(_ratio_table(results))
    lines.append(_target_table(results))
    return "\n".join(lines)


def _ratio_table(results: dict[str, Any]) -> str:
    sizes = results["sizes"]
    head = "| ratio | " + " | ".join(f"{e['n']} x {e['n']}" for e in sizes) + " |"
    sep = "|---|" + "---:|" * len(sizes)
    rows = [head, sep]

    def row(name: str, values: list[str]) -> None:
        rows.append(f"| {name} | " + " | ".join(values) + " |")

    row(
        "pinv speed-up over the straightforward implementation",
        [_fmt(e["derived"]["naive_speedup"], 1) + " x" if e["derived"]["naive_speedup"] else "-" for e in sizes],
    )
    row(
        "largest twist difference, straightforward vs pinv",
        [_sci(e.get("naive", {}).get("max_twist_diff_to_pinv")) for e in sizes],
    )
    row("pinv tick / pybullet step", [_pct(e["derived"]["fraction_of_sim_step"].get("pinv")) for e in sizes])
    con = []
    for e in sizes:
        f = e["derived"]["fastest_constrained_solver"]
        con.append(_pct(e["derived"]["fraction_of_sim_step"].get(f"qp-constrained/{f}")) if f else "-")
    row("constrained QP tick (fastest solver) / pybullet step", con)
    row("µs per node, pinv", [_fmt(e["derived"]["us_per_node"].get("pinv"), 3) for e in sizes])
    out = "\n".join(rows) + "\n"
    scaling = results["per_node_cost_ratio"]
    if scaling["ratio"]:
        lo, hi = scaling["sizes"]
        out += (
            f"\nCost per node at {hi} x {hi} divided by cost per node at {lo} x {lo} (at most 1: the tick grows at "
            "most linearly with the number of nodes): "
            + ", ".join(f"{k} {v:.2f}" for k, v in scaling["ratio"].items())
            + ".\n"
        )
    return out


def _target_table(results: dict[str, Any]) -> str:
    rows = ["| target | result | measured |", "|---|---|---|"]
    for t in results["targets"]:
        rows.append(f"| {t['target']} | **{t['status']}** | {t['detail']} |")
    return "\n".join(rows) + "\n"


def _solver_table(results: dict[str, Any]) -> str:
    sizes = results["sizes"]
    solvers = results["settings"]["solvers"]
    lines = [_header(results)]
    by_n = {e["n"]: e for e in sizes}
    ref = by_n.get(REFERENCE_N) or (sizes[-1] if sizes else None)
    if ref is None:
        return "\n".join(lines)
    refname = ref["constrained_reference_solver"]
    last = ref["controller"].get(f"qp-constrained/{refname}", {}).get("last_command")
    gamma = max(last["gamma"]) if last and last.get("gamma") else None
    blend = f" (gamma = {gamma:.2f} on the nearest gripper here)" if gamma else ""
    lines.append(
        f"At {ref['n']} x {ref['n']} nodes (pinv mode: {_fmt(ref['controller']['pinv']['tick_ms'])} ms). Twist "
        "differences are the largest absolute component difference over the measured ticks (m/s and rad/s); "
        "the paper QP should equal pinv mode to solver tolerance. The constrained QP differs from pinv mode by "
        f"design: it does not apply equation (2), whose blend{blend} changes pinv mode's twist near an obstacle, "
        "and its collision rows do that work instead, binding only when the gap would close too fast; it is "
        f"compared with the exact active-set answer of {refname}. Failures: ticks that raised `NoSolutionFound`.\n"
    )
    lines.append(
        "| solver | paper QP (ms) | constrained QP (ms) | paper QP vs pinv | constrained QP vs pinv "
        f"| constrained QP vs {refname} | failures (paper / constrained) | setup (ms) |"
    )
    lines.append("|---|---:|---:|---:|---:|---:|---:|---:|")
    for s in solvers:
        paper = ref["controller"][f"qp-paper/{s}"]
        con = ref["controller"][f"qp-constrained/{s}"]
        lines.append(
            f"| {s} | {_fmt(paper['tick_ms'])} | {_fmt(con['tick_ms'])} | {_sci(paper['max_twist_diff_to_pinv'])} "
            f"| {_sci(con['max_twist_diff_to_pinv'])} | {_sci(con['max_twist_diff_to_reference'])} "
            f"| {paper['failures'] + paper['warmup_failures']} / {con['failures'] + con['warmup_failures']} "
            f"| {_fmt(con['setup_ms'], 1)} |"
        )
    if last:
        lines.append(
            f"\nThe constrained QP has {last['n_rows']} inequality rows here (collision and stretching) besides the "
            f"speed bounds; active at the answer: {', '.join(last['active_rows']) or 'none'}.\n"
        )
    for form in ("paper", "constrained"):
        lines.append(f"\n{form.capitalize()} QP tick by cloth size (ms, median):\n")
        lines.append("| solver | " + " | ".join(f"{e['n']} x {e['n']}" for e in sizes) + " |")
        lines.append("|---|" + "---:|" * len(sizes))
        for s in solvers:
            cells = []
            for e in sizes:
                rec = e["controller"][f"qp-{form}/{s}"]
                cell = _fmt(rec["tick_ms"])
                if rec["failures"]:
                    cell += f" ({rec['failures']} failed)"
                cells.append(cell)
            lines.append(f"| {s} | " + " | ".join(cells) + " |")
        lines.append("| *pinv mode* | " + " | ".join(_fmt(e["controller"]["pinv"]["tick_ms"]) for e in sizes) + " |")
    return "\n".join(lines) + "\n"


def _clean(value: Any) -> Any:
    """``value`` with non-finite floats as None (strict JSON has no inf or nan)."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, np.bool_):
        return bool(value)
    return str(value)
