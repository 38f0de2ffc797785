"""A run's ``metrics.json``: what :func:`run_metrics` makes of a :class:`~dr_qp_sim.engine.Session`'s state."""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Any

import numpy as np

import dr_qp

from .engine import RunState, Series, Session
from .grid import quarter_mates
from .scenarios.base import Outcome

__all__ = ["run_metrics", "phase_symmetry", "value_at", "fold_quality", "largest_distance", "END_WINDOW"]


def run_metrics(
    session: Session, wall: float, error: BaseException | None, mirror: dict[str, Any] | None = None
) -> dict[str, Any]:
    """The metrics of a run (what ``metrics.json`` holds), also of one that failed or was stopped.

    Args:
        session: the run's session (its world may be closed).
        wall: the run's wall time, s.
        error: what ended the run early (None: it ran to its end or a hook stopped it).
        mirror: the mirror baseline's ``fold_quality`` on the same scene
            (:func:`dr_qp_sim.reference.mirror_fold_quality`; None: not measured).

    Returns:
        The metrics dict: success and its checks (the scenario's rule,
        :meth:`dr_qp_sim.scenarios.base.Scenario.checks`), the symmetry error by phase (fractions
        of the side) and over time (m), the stretch, the obstacle distance, gamma, the
        prediction error, the corners, grasps, phases, events, timings and the configuration.
    """
    cfg, st, scenario = session.cfg, session.state, session.scenario
    rec = st.series
    L = cfg.side
    # a task without a plane (a coverage task) records its own error (task_metrics), not a symmetry error
    err = [] if session.scene is not None and session.scene.plane is None else rec.error
    phase_end = {ph["name"]: value_at(err, ph["end"]) for ph in st.phases}
    symmetry = phase_symmetry(err, st.phases, L)
    controlled_end = next((ph["end"] for ph in st.phases if ph["name"] == "to_plane"), None)
    final_error = value_at(err, controlled_end) if controlled_end is not None else (err[-1][1] if err else None)
    max_stretch = max((s for _, s in rec.stretch), default=None)
    corners = st.corner_positions
    spread = None
    if corners:
        spread = largest_distance(np.array(list(corners.values())))
    complete = error is None and not st.stopped and len(st.phases) == len(session.phases) > 0
    limits = scenario.symmetry_limits(cfg)
    symmetry_ok = {k: symmetry.get(k, {}).get("end_mean", math.inf) <= v for k, v in limits.items()}
    quality = (
        None
        if st.positions is None or not any(ph.name == "display" for ph in session.phases)
        else {"time": st.t, **fold_quality(st.positions, cfg.nodes, L, session.spec.collision_margin)}
    )
    task = scenario.task_metrics(session)
    outcome = Outcome(
        complete,
        max_stretch,
        spread,
        L,
        {k: v["end_mean"] for k, v in symmetry.items()},
        quarter_error=None if quality is None else quality["quarter_error"],
        mirror_quarter_error=None if mirror is None else mirror["quarter_error"],
        task=task,
    )
    checks = scenario.checks(cfg, outcome)
    min_obstacle = (
        min((d for _, d in rec.obstacle), default=None) if session.scenario.obstacles(cfg, session.spec) else None
    )
    controller = session.controller
    controller_cfg = controller.config.to_dict() if controller is not None else {}
    return {
        "success": bool(all(checks.values())),
        "success_checks": checks,
        "error": None if error is None else f"{type(error).__name__}: {error}",
        "stopped": st.stopped,
        "scenario": cfg.scenario,
        "mode": cfg.label,
        "robot": cfg.robot,
        "solver": None if controller is None else controller.solver,
        "cloth_side": L,
        "nodes": cfg.nodes,
        "noise": cfg.noise,
        "seed": cfg.seed,
        "phase_symmetry": symmetry,
        "symmetry_limits": limits,
        "symmetry_within_limits": symmetry_ok,
        "final_symmetry_error": final_error,
        "final_symmetry_error_fraction": None if final_error is None else final_error / L,
        "phase_end_symmetry_error": phase_end,
        "phase1_symmetry_error_fraction": None if phase_end.get("fold") is None else phase_end["fold"] / L,
        "symmetry_error": [[round(t, 4), e] for t, e in err],
        "max_stretch_ratio": max_stretch,
        "allowed_stretch": cfg.allowed_stretch,
        "stretch_ratio": [[round(t, 4), s] for t, s in rec.stretch[::5]],
        "stretching_avoidance": bool(controller_cfg.get("stretching_avoidance", True)),
        "collision_avoidance": bool(controller_cfg.get("collision_avoidance", True)),
        "sensing": _sensing_summary(session),
        "stretched_ticks": rec.stretched_ticks,
        "relaxed_ticks": rec.relaxed_ticks,
        "stretch_pairs": None if controller is None else len(controller.pairs),
        "min_obstacle_distance": min_obstacle,
        "max_gamma": max((max(g[1:]) for g in rec.gamma), default=0.0),
        "gamma": [[round(g[0], 4), *g[1:]] for g in rec.gamma[::5]],
        "max_angular_speed": max(rec.rotation, default=0.0),
        "prediction_error": _prediction_summary(rec, st),
        "corner_spread": spread,
        "corner_spread_fraction": None if spread is None else spread / L,
        "fold_quality": quality,
        "mirror_fold_quality": None if mirror is None else {k: v for k, v in mirror.items() if k != "cached"},
        "quarter_limit": cfg.quarter_limit,
        "mirror_ratio": cfg.mirror_ratio,
        "corner_positions": corners,
        "initial_grasp_sizes": st.initial_grasp_sizes,
        "final_grasp_sizes": {k: len(v) for k, v in st.final_grasp.items()},
        "phases": st.phases,
        "events": st.events,
        "controller_tick_ms": 1e3 * float(np.median(rec.tick_s)) if rec.tick_s else None,
        "sim_step_ms": 1e3 * float(np.median(rec.step_s)) if rec.step_s else None,
        "controller_ticks": len(rec.tick_s),
        "damped_ticks": rec.damped_ticks,
        "fallback_ticks": rec.fallbacks,
        "sim_time_s": st.t,
        "wall_time_s": wall,
        "substeps": session.substeps,
        "config": {**asdict(cfg), "controller_config": controller_cfg or None},
        "versions": {"dr_qp": dr_qp.__version__, "pybullet": _pybullet_version(), "numpy": np.__version__},
        **task,
    }


def largest_distance(points: np.ndarray) -> float:
    """The largest distance between two of the points (K, 3), m (the corners' spread)."""
    return float(np.linalg.norm(points[:, None] - points[None], axis=2).max())


#: ``layers``' tolerance: 1.5 cloth thicknesses (twice the soft body's collision margin), at least this, m
LAYER_TOLERANCE = 0.01


def fold_quality(positions: np.ndarray, n: int, side: float, collision_margin: float) -> dict[str, float]:
    """How well the cloth is folded twice: the double fold's quality at the end of a run.

    Args:
        positions: (n*n, 3) node positions, m.
        n: nodes per side.
        side: the cloth's side, m.
        collision_margin: the soft body's collision margin, m.

    Returns:
        ``quarter_error``: the mean over nodes of the distance from each node to the centroid of
        its four mates (:func:`dr_qp_sim.grid.quarter_mates`), as a fraction of the side (0 for
        a perfect double fold); ``corner_spread``: the largest distance between two corners, as
        a fraction of the side; ``layers``: the fraction of nodes within ``max(1.5 thickness,
        1 cm)`` of their mates' centroid (the folded stack's mid-surface there), with the
        thickness twice the collision margin.
    """
    x = np.asarray(positions, dtype=np.float64)
    mates = quarter_mates(n)
    centre = x[mates].mean(axis=1)
    dist = np.linalg.norm(x - centre, axis=1)
    corners = x[[0, n - 1, n * (n - 1), n * n - 1]]
    spread = largest_distance(corners)
    tolerance = max(1.5 * 2.0 * collision_margin, LAYER_TOLERANCE)
    return {
        "quarter_error": float(dist.mean() / side),
        "corner_spread": spread / side,
        "layers": float(np.mean(dist <= tolerance)),
        "layer_tolerance": tolerance,
    }


#: the window at a phase's end over which ``end_mean`` and ``end_swing`` are taken, s
END_WINDOW = 0.2


def phase_symmetry(error: list[list[float]], phases: list[dict[str, Any]], side: float) -> dict[str, dict[str, float]]:
    """Symmetry error at the end of each phase, and its maximum and mean over it, fractions of the side.

    ``end`` is the value at the phase's last tick; ``end_mean`` and ``end_swing`` are the mean and
    the max - min over its last :data:`END_WINDOW` s (a loop that oscillates shows in the swing,
    and one sample of it does not decide the end).

    Args:
        error: ``[t, error in m]`` rows, t at each tick's start (s).
        phases: ``{"name", "start", "end"}`` of the finished phases (s).
        side: the cloth's side, m.
    """
    out: dict[str, dict[str, float]] = {}
    times = np.array([e[0] for e in error]) if error else np.zeros(0)
    values = np.array([e[1] for e in error]) if error else np.zeros(0)
    for ph in phases:
        inside = (times >= ph["start"] - 1e-9) & (times < ph["end"] - 1e-9)
        end = value_at(error, ph["end"])
        if end is None or not inside.any():
            continue
        window = values[inside & (times > ph["end"] - END_WINDOW - 1e-9)]
        out[ph["name"]] = {
            "end": end / side,
            "max": float(values[inside].max()) / side,
            "mean": float(values[inside].mean()) / side,
            "end_mean": float(window.mean()) / side,
            "end_swing": float(window.max() - window.min()) / side,
        }
    return out


def _prediction_summary(rec: Series, st: RunState) -> dict[str, Any]:
    """Median relative error of the model's one-step prediction, overall and per phase."""
    pred = [(t, e) for t, e in rec.prediction if math.isfinite(e)]
    per_phase = {}
    for ph in st.phases:
        vals = [e for t, e in pred if ph["start"] - 1e-9 <= t < ph["end"] - 1e-9]
        if vals:
            per_phase[ph["name"]] = float(np.median(vals))
    return {
        "median": float(np.median([e for _, e in pred])) if pred else None,
        "per_phase": per_phase,
        "series": [[round(t, 4), e] for t, e in pred[::5]],
    }


def _sensing_summary(session: Session) -> dict[str, Any]:
    """The ``sensing`` block: the camera's faults, what they did, and what the controller made of them."""
    rec = session.state.series
    sensor = session.sensor
    out: dict[str, Any] = sensor.summary() if sensor is not None else {}
    est = np.array([e for _, e, _ in rec.noise_estimate], dtype=float)
    used = np.array([u for _, _, u in rec.noise_estimate], dtype=float)
    finite = est[np.isfinite(est)]
    out["noise_estimate"] = (
        {
            "median": float(np.median(finite)),
            "p5": float(np.percentile(finite, 5)),
            "p95": float(np.percentile(finite, 95)),
        }
        if finite.size
        else None
    )
    out["noise_used_max"] = float(used.max()) if used.size else None
    out["rejected_points"] = rec.rejected
    out["ticks_with_unknown_points"] = rec.unknown_ticks
    out.pop("latency_s", None)
    return out


def value_at(series: list[list[float]], t: float | None) -> float | None:
    """The value of the last ``[t, value]`` row recorded before ``t`` (None for an empty series or t)."""
    if not series or t is None:
        return None
    times = np.array([s[0] for s in series])
    k = int(np.clip(np.searchsorted(times, t - 1e-9) - 1, 0, len(series) - 1))
    return float(series[k][1])


def _pybullet_version() -> str:
    from importlib.metadata import version

    try:
        return version("pybullet")
    except Exception:  # pragma: no cover
        return "unknown"
