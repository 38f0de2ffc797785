"""A run's typed state: :class:`RunState` (what a :class:`~dr_qp_sim.engine.Session` has done so far) and its :class:`Series`."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .user import Event

__all__ = ["RunState", "Series", "TickReport"]


@dataclass
class Series:
    """What a run measured, tick by tick: ``[t, value...]`` rows (t in s, at the tick's start) and counts.

    Attributes:
        error: symmetry error, m.  stretch: largest stretch ratio.  gamma: each gripper's gamma.
        obstacle: smallest gripper-obstacle distance, m.  prediction: the model's one-step
            prediction error.  tick_s: the controller's wall time per tick, s.  step_s: per
            simulator step, s.  rotation: largest |w| commanded per tick, rad/s.
        fallbacks, damped_ticks, stretched_ticks, relaxed_ticks: ticks on which the controller
            fell back, damped, saw an over-stretched pair, relaxed rows.
        noise_estimate: the tracker's ``[t, estimated noise, noise used]``, m.  rejected: points
            its outlier gate rejected.  unknown_ticks: ticks with a point it could not place.
    """

    error: list[list[float]] = field(default_factory=list)
    stretch: list[list[float]] = field(default_factory=list)
    gamma: list[list[float]] = field(default_factory=list)
    obstacle: list[list[float]] = field(default_factory=list)
    prediction: list[list[float]] = field(default_factory=list)
    tick_s: list[float] = field(default_factory=list)
    step_s: list[float] = field(default_factory=list)
    rotation: list[float] = field(default_factory=list)
    fallbacks: int = 0
    damped_ticks: int = 0
    stretched_ticks: int = 0
    relaxed_ticks: int = 0
    noise_estimate: list[list[float]] = field(default_factory=list)
    rejected: int = 0
    unknown_ticks: int = 0


@dataclass
class _LastTick:
    """The controller's inputs and output of the previous tick (for the one-step prediction)."""

    sensed: np.ndarray
    poses: np.ndarray
    twists: np.ndarray
    weights: np.ndarray


@dataclass
class RunState:
    """Everything a run has done so far: one object, updated by :meth:`Session.tick`.

    Attributes:
        t: simulated time, s.  ticks: control ticks done.
        phase_index: the current phase's index (``len(phases)`` once the run is over).
        tick_in_phase: ticks done in the current phase.  phase_start: its start time, s.
        positions: (N, 3) true node positions at the end of the last tick, m.
        controlled: whether the autonomous grippers are still controlled (False once they released).
        leave_targets: where the autonomous grippers head once they leave, m (None before).
        released: the user grippers that have released their grasp at least once.
        pending: the current phase's events still to come.
        phases: the finished phases, ``{"name", "start", "end"}`` (s).
        phase_end_error: symmetry error at the end of each finished phase, m.
        events: what happened, ``{"t", "event"[, "nodes"]}``.
        frames: the recorded frames (:func:`dr_qp_sim.scene.frame`).  next_frame: the next one's time, s.
        series: the measured :class:`Series`.
        initial_grasp_sizes: nodes held by A, B, R0, R1 at the start.
        final_grasp: the user's grasped nodes at the end of the scenario's ``final_grasp_phase``.
        corner_positions: the corners' positions at the end, m.
        stopped: a hook ended the run early.
    """

    positions: np.ndarray
    t: float = 0.0
    ticks: int = 0
    phase_index: int = 0
    tick_in_phase: int = 0
    phase_start: float = 0.0
    controlled: bool = True
    leave_targets: list[np.ndarray] | None = None
    released: set[str] = field(default_factory=set)
    pending: list[Event] = field(default_factory=list)
    phases: list[dict[str, Any]] = field(default_factory=list)
    phase_end_error: dict[str, float] = field(default_factory=dict)
    events: list[dict[str, Any]] = field(default_factory=list)
    frames: list[dict[str, Any]] = field(default_factory=list)
    next_frame: float = 0.0
    series: Series = field(default_factory=Series)
    initial_grasp_sizes: list[int] = field(default_factory=list)
    final_grasp: dict[str, list[int]] = field(default_factory=dict)
    corner_positions: dict[str, list[float]] | None = None
    stopped: bool = False
    last: _LastTick | None = None


@dataclass(frozen=True)
class TickReport:
    """What one tick did: the events it carried out, and the wall time of the controller and the simulator, s."""

    events: list[dict[str, Any]]
    controller_s: float
    simulation_s: float
