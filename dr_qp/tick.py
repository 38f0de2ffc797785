"""One control tick's state.

What the sensors and the model say (:class:`Tick`, frozen, computed once; what is needed only by
some consumers, the stretched pairs' rows, on first use: :class:`TickQueries`) and what the tick
did (:class:`TickRecord`, filled by the formulation).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._validation import FloatArray, IntArray
from .proximity_queries import Proximity
from .stretching import separation_from_relative

__all__ = ["Tick", "TickRecord", "TickQueries"]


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
        proximities: per gripper, the obstacles within the influence distance (nearest first;
            empty when ``collision_avoidance`` is off).
        nearest: per gripper, the nearest of them or None.
        distance: (G,) distance to the nearest obstacle (``inf`` when none), m; measured also
            when ``collision_avoidance`` is off.
        gamma: (G,) equation (2)'s blend factor.
        hessian: (6G, 6G) the objective's Hessian (:mod:`dr_qp.objective`): ``J^T W J`` plus the
            stretching rates' rows (``stretching_form="rates"``), with ``J`` scaled by the
            model's measured gain (``gain_estimation``); in a :class:`dr_qp.Command`'s tick,
            also the terms of your own and the rotation weight.
        gradient: (6G,) ``J^T W b`` plus theirs.
        pairs: (P, 2) the stretch pairs of this tick (they follow the sensing noise).
        rest_lengths: (P,) their rest lengths, m.
        strain_scale: how many times their mean strain their worst link strains: 1 for
            neighbour links, ``chain_concentration`` for the chains under noise; they are judged
            at :func:`dr_qp.chain_threshold` of the trigger and of the constrained QP's limit.
        queries: the :class:`TickQueries` that compute :attr:`separation` on first use.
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
    proximities: Sequence[Sequence[Proximity]]
    nearest: Sequence[Proximity | None]
    distance: FloatArray
    gamma: FloatArray
    hessian: FloatArray
    gradient: FloatArray
    pairs: IntArray | None = None
    rest_lengths: FloatArray | None = None
    strain_scale: float = 1.0
    queries: TickQueries | None = field(default=None, repr=False, compare=False)

    @property
    def n_grippers(self) -> int:
        """Number of grippers G."""
        return len(self.origins)

    @property
    def separation(self) -> FloatArray | None:
        """(H, 6G) ``u^T (J_j - J_i)`` of the stretched pairs: their rate of lengthening per unit twist.

        Computed from the tick's model on first use (the stretching term in the rates form,
        the constrained QP's stretching rows) and kept; None when no pair is stretched, or when
        nothing asked for it before the tick ended (:meth:`TickQueries.seal`).
        """
        return None if self.queries is None else self.queries.separation(self)

    @property
    def relative_rows(self) -> FloatArray | None:
        """(H, 3, 6G) ``J_j - J_i`` of the stretched pairs: their ends' relative velocity per unit twist.

        :attr:`separation` is each pair's unit vector times these rows; the stretching term's
        curvature (:class:`dr_qp.objective.Stretching`) needs the rest.  Computed on first use
        with :attr:`separation` and kept; None as it is.
        """
        return None if self.queries is None else self.queries.relative_rows(self)


class TickQueries:
    """What a tick computes on first use, from its model, and keeps for the rest of the tick.

    Args:
        model: the tick's model (:mod:`dr_qp.models`); a model that picks among arms has picked
            this tick's arm by the time the rows are asked for (the task's term comes first).
        gain: the model's measured gain (1 without ``gain_estimation``): J is scaled by it.
    """

    def __init__(self, model: Any, gain: float = 1.0) -> None:
        self.model = model
        self.gain = float(gain)
        self._separation: FloatArray | None = None
        self._relative: FloatArray | None = None
        self._asked = False
        self._sealed = False

    def separation(self, tick: Tick) -> FloatArray | None:
        """The stretched pairs' separation rows (H, 6G) of ``tick`` (:attr:`Tick.separation`)."""
        self._compute(tick)
        return self._separation

    def relative_rows(self, tick: Tick) -> FloatArray | None:
        """The stretched pairs' ``J_j - J_i`` (H, 3, 6G) of ``tick`` (:attr:`Tick.relative_rows`)."""
        self._compute(tick)
        return self._relative

    def _compute(self, tick: Tick) -> None:
        if self._asked or self._sealed:
            return
        self._asked = True
        hit = tick.stretched
        if not hit.size or tick.pairs is None:
            return
        unit = tick.pair_vector[hit] / tick.pair_length[hit, None]
        ends = np.concatenate([tick.pairs[hit, 0], tick.pairs[hit, 1]])
        end_rows = self.model.point_rows(tick.points, tick.origins, ends)
        h = len(hit)
        relative = end_rows[h:] - end_rows[:h]
        rows = separation_from_relative(relative, unit)
        self._separation = rows if self.gain == 1.0 else self.gain * rows
        self._relative = relative if self.gain == 1.0 else self.gain * relative

    def seal(self) -> None:
        """The tick is over: nothing more is computed (the model may have moved on to another arm)."""
        self._sealed = True


@dataclass
class TickRecord:
    """What one tick did, filled while it runs and turned into the frozen Command at the end.

    Attributes:
        deadline: ``time.perf_counter()`` by which the tick's QPs must be solved, or None.
        time_limit: the seconds that deadline allows (``solver_time_limit``), or None.
        timings: seconds per stage (see :class:`dr_qp.Command`).
        problems: the QPs solved, by label.
        problem_scales: (n,) per label, the scale of each QP's variable (``x = scale * y``).
        active, n_rows, damped, fallback_reason, relaxed, least_violation_only: as in
            :class:`dr_qp.Command`.
        limited: (G,) bool, grippers the speed-limited least squares put at the limit.
    """

    deadline: float | None = None
    time_limit: float | None = None
    timings: dict[str, float] = field(default_factory=dict)
    problems: dict[str, Any] = field(default_factory=dict)
    problem_scales: dict[str, FloatArray] = field(default_factory=dict)
    active: list[str] = field(default_factory=list)
    n_rows: int = 0
    damped: bool = False
    fallback_reason: str | None = None
    relaxed: dict[str, float] = field(default_factory=dict)
    least_violation_only: bool = False
    limited: Any = None

    @classmethod
    def starting(cls, started: float, time_limit: float | None, n_grippers: int) -> TickRecord:
        """A tick's record at ``time.perf_counter()`` = ``started``, its QPs due within ``time_limit`` s (None: no limit)."""
        record = cls(deadline=None if time_limit is None else started + time_limit, time_limit=time_limit)
        record.limited = np.zeros(n_grippers, dtype=bool)
        return record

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
