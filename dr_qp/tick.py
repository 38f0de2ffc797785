"""One control tick's state.

What the sensors and the model say (:class:`Tick`, frozen, computed once) and what the tick did
(:class:`TickRecord`, filled by the formulation).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from ._validation import FloatArray, IntArray
from .proximity_queries import Proximity

__all__ = ["Tick", "TickRecord"]


@dataclass(frozen=True)
class Tick:
    """Everything a formulation reads, computed once per tick by :meth:`dr_qp.Controller.step`.

    Attributes:
        points: (N, 3) sensed point positions, m.
        poses: (G, 7) gripper poses ``[x, y, z, qx, qy, qz, qw]`` (unit quaternions).
        origins: (G, 3) gripper positions, m.
        velocity: (N, 3) desired point velocities ``Pdot``, m/s, as the least squares uses them
            (scaled by the model's rigidity of each point with ``task_scaling="rigidity"``).
        weights: (N,) row weights.
        target: (N, 3) the least squares' right-hand side: ``Pdot``, plus the paper's stretching
            correction ``Pdot_s`` when ``stretching_form="paper"``.
        pair_vector: (P, 3) ``x_j - x_i`` of the stretch pairs as the controller sees them
            (low-pass filtered under sensing noise), m.
        pair_length: (P,) their lengths, m.
        pair_ratio: (P,) length over rest length.
        stretched: (H,) indices of the pairs over ``stretching_threshold``.
        separation: (H, 6G) ``u^T (J_j - J_i)`` of the stretched pairs (their rate of
            lengthening per unit twist), or None when no part of the tick needs it.
        proximities: per gripper, the obstacles within the influence distance (nearest first;
            empty when ``collision_avoidance`` is off).
        nearest: per gripper, the nearest of them or None.
        distance: (G,) distance to the nearest obstacle (``inf`` when none), m; measured also
            when ``collision_avoidance`` is off.
        gamma: (G,) equation (2)'s blend factor.
        hessian: (6G, 6G) ``J^T W J`` plus the stretching rates' rows (``stretching_form="rates"``),
            with ``J`` scaled by the model's measured gain (``gain_estimation``).
        gradient: (6G,) ``J^T W b`` plus theirs.
        pairs: (P, 2) the stretch pairs of this tick (they follow the sensing noise).
        rest_lengths: (P,) their rest lengths, m.
    """

    points: FloatArray
    poses: FloatArray
    origins: FloatArray
    velocity: FloatArray
    weights: FloatArray
    target: FloatArray
    pair_vector: FloatArray
    pair_length: FloatArray
    pair_ratio: FloatArray
    stretched: IntArray
    separation: FloatArray | None
    proximities: Sequence[Sequence[Proximity]]
    nearest: Sequence[Proximity | None]
    distance: FloatArray
    gamma: FloatArray
    hessian: FloatArray
    gradient: FloatArray
    pairs: IntArray | None = None
    rest_lengths: FloatArray | None = None

    @property
    def n_grippers(self) -> int:
        """Number of grippers G."""
        return len(self.origins)


@dataclass
class TickRecord:
    """What one tick did, filled while it runs and turned into the frozen Command at the end.

    Attributes:
        deadline: ``time.perf_counter()`` by which the tick's QPs must be solved, or None.
        timings: seconds per stage (see :class:`dr_qp.Command`).
        problems: the QPs solved, by label.
        active, n_rows, damped, fallback_reason, relaxed, least_violation_only: as in
            :class:`dr_qp.Command`.
        limited: (G,) bool, grippers the speed-limited least squares put at the limit.
    """

    deadline: float | None = None
    timings: dict[str, float] = field(default_factory=dict)
    problems: dict[str, Any] = field(default_factory=dict)
    active: list[str] = field(default_factory=list)
    n_rows: int = 0
    damped: bool = False
    fallback_reason: str | None = None
    relaxed: dict[str, float] = field(default_factory=dict)
    least_violation_only: bool = False
    limited: Any = None

    def timed(self, stage: str) -> _Stage:
        """A ``with`` block whose seconds are added to ``timings[stage]``."""
        return _Stage(self.timings, stage)


class _Stage:
    """The timer of :meth:`TickRecord.timed` (a class, not a generator: it runs several times a tick)."""

    __slots__ = ("timings", "stage", "start")

    def __init__(self, timings: dict[str, float], stage: str) -> None:
        self.timings = timings
        self.stage = stage
        self.start = 0.0

    def __enter__(self) -> None:
        self.start = time.perf_counter()

    def __exit__(self, *exc: object) -> None:
        self.timings[self.stage] = self.timings.get(self.stage, 0.0) + time.perf_counter() - self.start
