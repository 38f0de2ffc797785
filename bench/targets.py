"""The benchmark's derived numbers (ratios, speed-ups) and its targets."""

from __future__ import annotations

import math
from typing import Any

from .common import (
    AGREEMENT_LIMIT,
    ARMS_LIMIT_MS,
    BANDIT_RATIO_LIMIT,
    CONSTRAINED_LIMIT_MS,
    LINEAR_SIZES,
    MEMORY_LIMIT_MB,
    MEMORY_N,
    NAIVE_SPEEDUP_LIMIT,
    PINV_LIMIT_MS,
    REFERENCE_N,
    SIM_FRACTION_LIMIT,
    _fmt,
    _pct,
    _sci,
)

# --------------------------------------------------------------------------- derived numbers and targets


def _fastest(entry: dict[str, Any], formulation: str) -> str | None:
    """Solver with the smallest median tick (without failures) for a formulation at one size."""
    best, best_ms = None, math.inf
    for rec in entry["controller"].values():
        if rec["mode"] == "qp" and rec["formulation"] == formulation and rec["tick_ms"] is not None:
            if rec["failures"] == 0 and rec["tick_ms"] < best_ms:
                best, best_ms = rec["solver"], rec["tick_ms"]
    return best


def _derive(results: dict[str, Any]) -> None:
    """Per size: fastest solvers, per-node costs, fractions of the pybullet step, speed-up."""
    for entry in results["sizes"]:
        d: dict[str, Any] = {
            "fastest_paper_solver": _fastest(entry, "paper"),
            "fastest_constrained_solver": _fastest(entry, "constrained"),
        }
        sim_ms = entry.get("sim", {}).get("step_ms")
        per_node = {}
        fraction = {}
        for label, rec in entry["controller"].items():
            if rec["tick_ms"] is not None:
                per_node[label] = 1e3 * rec["tick_ms"] / entry["nodes"]  # us per node
                if sim_ms:
                    fraction[label] = rec["tick_ms"] / sim_ms
        d["us_per_node"] = per_node
        d["fraction_of_sim_step"] = fraction
        naive = entry.get("naive", {})
        pinv_ms = entry["controller"]["pinv"]["tick_ms"]
        d["naive_speedup"] = naive["tick_ms"] / pinv_ms if naive.get("tick_ms") and pinv_ms else None
        entry["derived"] = d
    by_n = {e["n"]: e for e in results["sizes"]}
    lo, hi = LINEAR_SIZES
    scaling = {}
    if lo in by_n and hi in by_n:
        for label in by_n[lo]["derived"]["us_per_node"]:
            a = by_n[lo]["derived"]["us_per_node"].get(label)
            b = by_n[hi]["derived"]["us_per_node"].get(label)
            if a and b:
                scaling[label] = b / a
    results["per_node_cost_ratio"] = {"sizes": [lo, hi], "ratio": scaling}


def _target(name: str, status: str, value: Any, limit: Any, detail: str) -> dict[str, Any]:
    return {"target": name, "status": status, "value": value, "limit": limit, "detail": detail}


def evaluate_targets(results: dict[str, Any]) -> list[dict[str, Any]]:
    """PASS / FAIL (or SKIP when the size it needs was not measured) for every speed target."""
    by_n = {e["n"]: e for e in results["sizes"]}
    out: list[dict[str, Any]] = []
    ref = by_n.get(REFERENCE_N)
    skip = f"not measured: needs the {REFERENCE_N} x {REFERENCE_N} cloth (--sizes)"

    def status(ok: bool) -> str:
        return "PASS" if ok else "FAIL"

    if ref is None:
        for name in (
            "pinv tick",
            "constrained QP tick",
            "tick vs pybullet step",
            "speed-up over the naive implementation",
        ):
            out.append(_target(name, "SKIP", None, None, skip))
    else:
        c = ref["controller"]
        pinv_ms = c["pinv"]["tick_ms"]
        out.append(
            _target(
                "pinv tick",
                status(pinv_ms is not None and pinv_ms <= PINV_LIMIT_MS),
                pinv_ms,
                PINV_LIMIT_MS,
                f"median pinv tick at {REFERENCE_N} x {REFERENCE_N}: {_fmt(pinv_ms)} ms (limit {PINV_LIMIT_MS} ms)",
            )
        )
        fastest = ref["derived"]["fastest_constrained_solver"]
        con_ms = c[f"qp-constrained/{fastest}"]["tick_ms"] if fastest else None
        out.append(
            _target(
                "constrained QP tick",
                status(con_ms is not None and con_ms <= CONSTRAINED_LIMIT_MS),
                con_ms,
                CONSTRAINED_LIMIT_MS,
                f"median constrained QP tick with the fastest solver ({fastest}) at {REFERENCE_N} x {REFERENCE_N}: "
                f"{_fmt(con_ms)} ms (limit {CONSTRAINED_LIMIT_MS} ms)",
            )
        )
        sim_ms = ref.get("sim", {}).get("step_ms")
        if sim_ms is None:
            out.append(_target("tick vs pybullet step", "SKIP", None, SIM_FRACTION_LIMIT, "pybullet step not measured"))
        else:
            fr_pinv = pinv_ms / sim_ms if pinv_ms else None
            fr_con = con_ms / sim_ms if con_ms else None
            ok = fr_pinv is not None and fr_con is not None and max(fr_pinv, fr_con) <= SIM_FRACTION_LIMIT
            out.append(
                _target(
                    "tick vs pybullet step",
                    status(ok),
                    {"pinv": fr_pinv, "constrained": fr_con},
                    SIM_FRACTION_LIMIT,
                    f"pinv {_pct(fr_pinv)} and constrained QP {_pct(fr_con)} of one pybullet step "
                    f"({_fmt(sim_ms)} ms, {ref['sim']['substeps']} substeps) at {REFERENCE_N} x {REFERENCE_N} "
                    f"(limit {_pct(SIM_FRACTION_LIMIT)})",
                )
            )
        naive = ref.get("naive", {})
        speedup = ref["derived"]["naive_speedup"]
        agree = naive.get("max_twist_diff_to_pinv")
        ok = speedup is not None and speedup >= NAIVE_SPEEDUP_LIMIT and agree is not None and agree <= AGREEMENT_LIMIT
        out.append(
            _target(
                "speed-up over the naive implementation",
                status(ok),
                {"speedup": speedup, "max_twist_diff": agree},
                {"speedup": NAIVE_SPEEDUP_LIMIT, "max_twist_diff": AGREEMENT_LIMIT},
                f"pinv is {_fmt(speedup, 1)} x faster than the straightforward implementation "
                f"({_fmt(naive.get('tick_ms'))} ms) at {REFERENCE_N} x {REFERENCE_N}, largest twist difference to the paper preset "
                f"{_sci(agree)} (limits: {NAIVE_SPEEDUP_LIMIT:g} x, {AGREEMENT_LIMIT:g})",
            )
        )
    # agreement with the naive implementation at every size
    diffs = [e.get("naive", {}).get("max_twist_diff_to_pinv") for e in results["sizes"]]
    diffs = [d for d in diffs if d is not None]
    if diffs:
        out.append(
            _target(
                "naive implementation agrees with pinv (paper preset) at every size",
                status(max(diffs) <= AGREEMENT_LIMIT),
                max(diffs),
                AGREEMENT_LIMIT,
                f"largest twist difference over sizes {', '.join(str(e['n']) for e in results['sizes'])}: "
                f"{_sci(max(diffs))} (limit {AGREEMENT_LIMIT:g})",
            )
        )
    lo, hi = LINEAR_SIZES
    ratio = results["per_node_cost_ratio"]["ratio"]
    if not ratio:
        out.append(
            _target("linear scaling", "SKIP", None, 1.0, f"needs the {lo} x {lo} and {hi} x {hi} cloths (--sizes)")
        )
    else:
        fastest = by_n[hi]["derived"]["fastest_constrained_solver"]
        keys = ["pinv"] + ([f"qp-constrained/{fastest}"] if fastest else [])
        values = {k: ratio.get(k) for k in keys}
        worst = max((v for v in ratio.values() if v is not None), default=None)
        ok = all(v is not None and v <= 1.0 for v in values.values())
        out.append(
            _target(
                "linear scaling",
                status(ok),
                values,
                1.0,
                f"cost per node at {hi} x {hi} over cost per node at {lo} x {lo}: "
                + ", ".join(f"{k} {_fmt(v, 2)}" for k, v in values.items())
                + f" (at most 1 = linear; worst of all modes and solvers {_fmt(worst, 2)})",
            )
        )
    arms = (ref or {}).get("arms") if ref else None
    if not arms:
        out.append(_target("60 arms in one tick", "SKIP", None, ARMS_LIMIT_MS, skip))
    else:
        out.append(
            _target(
                "60 arms in one tick",
                status(arms["batched_ms"] <= ARMS_LIMIT_MS),
                arms["batched_ms"],
                ARMS_LIMIT_MS,
                f"the reference {arms['arms']} arms' answers at {REFERENCE_N} x {REFERENCE_N}, batched "
                f"(dr_qp.arms.arm_answers): {_fmt(arms['batched_ms'])} ms, against {_fmt(arms['separate_ms'])} ms "
                f"for {arms['arms']} separate ticks (limit {ARMS_LIMIT_MS:g} ms)",
            )
        )
    if arms and arms.get("bandit_tick_ms"):
        ratio = arms["bandit_tick_ms"] / arms["single_tick_ms"]
        out.append(
            _target(
                "bandit tick",
                status(ratio <= BANDIT_RATIO_LIMIT),
                ratio,
                BANDIT_RATIO_LIMIT,
                f"the bandit over the reference arms at {REFERENCE_N} x {REFERENCE_N}: {_fmt(arms['bandit_tick_ms'])} ms "
                f"a tick against {_fmt(arms['single_tick_ms'])} ms for one model, {_fmt(ratio, 2)} times "
                f"(limit {BANDIT_RATIO_LIMIT:g} times)",
            )
        )
    mem = results.get("memory", {})
    if "maxrss_mb" not in mem:
        out.append(_target("peak memory", "SKIP", None, MEMORY_LIMIT_MB, str(mem.get("skipped") or mem.get("error"))))
    else:
        peak = max(v for v in (mem["maxrss_mb"], mem.get("peak_rss_mb"), mem["traced_peak_mb"]) if v is not None)
        n_by_n_bool = mem["n_by_n_float64_mb"] / 8.0
        # at small sizes an N x N array is too small to show; from 50 MB on it must not be there
        ok = peak < MEMORY_LIMIT_MB and (n_by_n_bool < 50.0 or mem["traced_peak_mb"] < n_by_n_bool)
        where = "" if mem["n"] == MEMORY_N else f" (at {mem['n']} x {mem['n']}, not {MEMORY_N} x {MEMORY_N})"
        hwm = mem.get("peak_rss_mb")
        hwm0 = mem.get("peak_rss_after_imports_mb")
        parent = mem.get("parent_peak_rss_mb")
        out.append(
            _target(
                "peak memory",
                status(ok) + where,
                {"maxrss_mb": mem["maxrss_mb"], "peak_rss_mb": hwm, "traced_peak_mb": mem["traced_peak_mb"]},
                MEMORY_LIMIT_MB,
                f"controller-only process at {mem['n']} x {mem['n']} ({mem['controllers']} controllers, "
                f"{mem['ticks_per_controller']} ticks each): `ru_maxrss` {mem['maxrss_mb']:.0f} MB, own peak RSS "
                f"(`VmHWM`) {_fmt(hwm, 0)} MB ({_fmt(hwm0, 0)} MB after the imports; the parent was at "
                f"{_fmt(parent, 0)} MB when it started the process), tracemalloc peak of the builds and ticks "
                f"{mem['traced_peak_mb']:.1f} MB; one N x N float64 array would be {mem['n_by_n_float64_mb']:.0f} MB, "
                f"an N x N bool {n_by_n_bool:.0f} MB (limit {MEMORY_LIMIT_MB:.0f} MB for each, and the traced peak "
                "below one N x N bool array)",
            )
        )
    return out
