"""Rows for the task's points that the camera lost: they hold those points still.

A point unseen for longer than ``ControllerConfig.unseen_horizon`` has no target the controller
can trust (its mate on the other side may be hidden too, and the model's estimate of it drifts).
Dropping its row altogether leaves the grippers near it unwatched: on the camera-occluded fold
a gripper whose grasp lies in the hidden back layer answered the far, seen points alone, which it
barely moves, at the speed limit, and travelled 11 cm in a phase in which it should have held
still (docs' Sensing page, "Unseen points").  So such a point keeps a row with desired velocity
0 and a weight of ``unseen_hold`` times the median of the task's weights: what the controller
cannot see, it does not disturb.  Its Jacobian row is taken at the model's carried estimate.
"""

from __future__ import annotations

import numpy as np

from ._validation import BoolArray, FloatArray

__all__ = ["UnseenRows"]


class UnseenRows:
    """The rows of the lost points of a task; build once, call :meth:`fill` every tick.

    Args:
        n_points: N.
        hold: weight of a lost point's row relative to the median positive task weight
            (``ControllerConfig.unseen_hold``); 0 drops lost points from the task.

    Attributes:
        tasked: (N,) the points the task has weighted since the last :meth:`reset`: only they
            can be lost (the other side's points have no row to keep).
    """

    def __init__(self, n_points: int, hold: float) -> None:
        self.hold = float(hold)
        self.tasked: BoolArray = np.zeros(n_points, dtype=bool)

    def reset(self) -> None:
        """Forget which points the task weighted (a re-grasp, a new task)."""
        self.tasked.fill(False)

    def fill(
        self, weights: FloatArray, velocity: FloatArray, points: FloatArray, carried: BoolArray
    ) -> tuple[FloatArray, FloatArray]:
        """The task's weights (N,) and velocities (N, 3) with the lost points' rows added.

        Args:
            weights: (N,) the task's weights (0 for the points without an estimate).
            velocity: (N, 3) the task's desired velocities, m/s.
            points: (N, 3) the estimate, m (the model's carried estimate for lost points).
            carried: (N,) the points only the model carries (``PointTracker.carried``).
        """
        seen = weights > 0
        self.tasked |= seen
        if self.hold <= 0 or not carried.any():
            return weights, velocity
        lost = carried & self.tasked
        if not lost.any() or not seen.any():
            return weights, velocity
        weights = np.where(lost, self.hold * float(np.median(weights[seen])), weights)
        velocity = np.where(lost[:, None], 0.0, velocity)
        return weights, velocity
