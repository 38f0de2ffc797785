"""What one control tick produced: the :class:`Command` that :meth:`dr_qp.Controller.step` returns.

:func:`assemble_command` makes it from the tick, the twists and what the tick did (its
:class:`dr_qp.tick.TickRecord`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._validation import FloatArray
from .scaling import in_twists
from .sensing import TrackerReport
from .tick import Tick, TickRecord

__all__ = ["Command", "assemble_command"]


@dataclass(frozen=True)
class Command:
    """What one control tick produced.

    Attributes:
        twists: (G, 6) gripper twists ``[vx, vy, vz, wx, wy, wz]``, world frame, m/s and rad/s.
        gamma: (G,) equation (2)'s blend factor per gripper (0 without obstacles; in the
            constrained formulation it is reported but the collision rows do the work).
        obstacle_distance: (G,) signed distance of each gripper to its nearest obstacle within
            the influence distance, m (``inf`` when none).
        mode, formulation, solver: what was run (``solver`` is None in pinv mode).
        active_rows: labels of the constraint rows that bind at the solution, e.g.
            ``"speed[1].vx"``, ``"collision[0,2]"`` (gripper 0, obstacle 2), ``"stretch[17,18]"``.
        n_rows: number of inequality rows the constrained QP had (0 otherwise).
        damped: whether Tikhonov damping was switched on (ill-conditioned Jacobian).
        clamped: (G,) bool, whether the speed limit acted on that gripper's twist (the
            speed-limited least squares put it at the limit, or the clamp scaled it).
        fallback_used: the QP failed and the pinv answer was used (``config.fallback="pinv"``).
        fallback_reason: the solver's failure when ``fallback_used``.
        max_stretch_ratio: largest current / rest length over the pair set, as the controller
            saw it (sensed points; low-pass filtered when ``sensing_noise > 0``).
        stretched_pairs: number of pairs over the stretching trigger this tick (they enter the
            stretching term and the constrained QP's stretching rows).
        relaxed_rows: labels and violations (in the rows' units after normalisation, m/s, above
            1e-7) of the constrained QP's rows that the command does not hold: the rows could
            not all hold together (within the speed limit), and each gave way by its least
            violation.
        least_violation_only: with relaxed rows, the solver could not resolve the QP within the
            relaxed rows (a sliver, often one point, that defeats iterative solvers), and the
            twist is the least-violation answer, the one nearest to the task's answer within
            ``1e-6`` of the objective's weight (:data:`dr_qp.qp.VIOLATION_REGULARIZATION`).
        timings: seconds spent in ``jacobian``, ``stretching``, ``collision``, ``build``,
            ``solve`` and ``total``.
        problems: the ``qpsolvers.Problem`` of each QP solved this tick, by label, over the
            scaled variable ``y = x / scale`` that the solver saw (:mod:`dr_qp.scaling`).
        problem_scales: ``scale`` (n,) of each of those problems, by label: a twist ``x``
            (m/s, rad/s) is ``scale * y``, so a row ``G_y y <= h`` reads ``(G_y / scale) x <= h``
            and a bound ``lb_y`` is ``scale * lb_y`` in m/s.
        tick: the :class:`dr_qp.Tick` the command was computed from (points, pair geometry,
            proximities, the least-squares terms).
        model: the model that acted, e.g. ``"DiminishingRigidity(k_trans=14, k_rot=14)"`` (for
            a :class:`dr_qp.bandits.ModelSelector`, the arm the bandit picked).
        sensing: what the point tracker made of the sensed points: the noise used and its
            online estimate, the points seen, rejected as outliers, predicted and unknown, the
            model's measured gain (:class:`dr_qp.sensing.TrackerReport`).
    """

    twists: FloatArray
    gamma: FloatArray
    obstacle_distance: FloatArray
    mode: str
    formulation: str | None
    solver: str | None
    active_rows: tuple[str, ...] = ()
    n_rows: int = 0
    damped: bool = False
    clamped: Any = None
    fallback_used: bool = False
    fallback_reason: str | None = None
    max_stretch_ratio: float = float("nan")
    stretched_pairs: int = 0
    relaxed_rows: dict[str, float] = field(default_factory=dict)
    least_violation_only: bool = False
    timings: dict[str, float] = field(default_factory=dict)
    problems: dict[str, Any] = field(default_factory=dict)
    problem_scales: dict[str, FloatArray] = field(default_factory=dict)
    tick: Tick | None = None
    model: str = ""
    sensing: TrackerReport | None = None

    def twist_problem(self, label: str) -> Any:
        """``problems[label]`` over the twists (m/s, rad/s) instead of the solver's scaled variable.

        Its minimiser is the solved twist (over the solved columns), its rows and bounds read in
        m/s (:func:`dr_qp.scaling.in_twists`).  Raises ``KeyError`` for a label not solved.
        """
        problem = self.problems[label]
        scale = self.problem_scales.get(label)
        return problem if scale is None else in_twists(problem, scale)

    @property
    def build_time(self) -> float:
        """Seconds spent assembling QPs."""
        return self.timings.get("build", 0.0)

    @property
    def solve_time(self) -> float:
        """Seconds spent in the solver (or the pseudo-inverse in pinv mode)."""
        return self.timings.get("solve", 0.0)

    @property
    def total_time(self) -> float:
        """Seconds for the whole tick."""
        return self.timings.get("total", 0.0)


def assemble_command(
    tick: Tick,
    twists: FloatArray,
    clamped: Any,
    record: TickRecord,
    started: float,
    labels: tuple[str, str, str | None, str],
    sensing: TrackerReport,
) -> Command:
    """The :class:`Command` of one tick: its twists (G, 6) and ``clamped`` (G,), and what ``record`` says the tick did.

    Args:
        tick: the tick the twists were computed from.
        twists: (G, 6) the twists sent.
        clamped: (G,) bool, the grippers the speed limit acted on.
        record: what the tick did; its timings get ``total`` (since ``started``) and zeros for
            the stages that did not run.
        started: ``time.perf_counter()`` when the tick started.
        labels: ``(mode, formulation, solver, model)``: the controller's mode, its formulation
            (the command's is None in pinv mode), its solver (None outside QP mode) and the
            acting model's ``repr``.
        sensing: the tracker's report.
    """
    mode, formulation, solver, model = labels
    if tick.queries is not None:  # the tick is over: what it did not compute stays uncomputed
        tick.queries.seal()
    timings = record.timings
    timings["total"] = time.perf_counter() - started
    for key in ("build", "solve"):
        timings.setdefault(key, 0.0)
    return Command(
        twists=twists,
        gamma=tick.gamma,
        obstacle_distance=tick.distance,
        mode=mode,
        formulation=None if mode == "pinv" else formulation,
        solver=solver if mode == "qp" else None,
        active_rows=tuple(record.active),
        n_rows=record.n_rows,
        damped=record.damped,
        clamped=clamped,
        fallback_used=record.fallback_reason is not None,
        fallback_reason=record.fallback_reason,
        max_stretch_ratio=_nanmax(tick.pair_ratio),
        stretched_pairs=int(tick.stretched.size),
        relaxed_rows=record.relaxed,
        least_violation_only=record.least_violation_only,
        timings=timings,
        problems=record.problems,
        problem_scales=record.problem_scales,
        tick=tick,
        model=model,
        sensing=sensing,
    )


def _nanmax(values: FloatArray) -> float:
    """The largest non-NaN value, or NaN when there is none."""
    return float(np.fmax.reduce(values)) if values.size else float("nan")  # fmax skips NaN
