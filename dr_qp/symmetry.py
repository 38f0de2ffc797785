"""The symmetry task of the collaboration: targets for the robot's side from the user's side.

A static plane halfway between the user's and the autonomous grippers.  Each autonomous-side
node r is paired once, at rest, with the user-side node h nearest to r's mirror image; the target
of r is the reflection of the *sensed* ``x_h``.  The controller never sees the user's grippers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ._validation import FloatArray, IntArray, as_array, as_points, as_scalar, check_choice
from .errors import InvalidInputError
from .sensing import as_sensed

__all__ = ["SymmetryPlane", "SymmetryTask"]


@dataclass(frozen=True)
class SymmetryPlane:
    """The plane ``{x : n . (x - point) = 0}``; ``normal`` points to the autonomous side.

    Attributes:
        point: (3,) a point of the plane, m.
        normal: (3,) unit normal (normalised on construction), towards the autonomous side.
    """

    point: Any
    normal: Any

    def __post_init__(self) -> None:
        p = as_array("point", self.point, (3,))
        n = as_array("normal", self.normal, (3,))
        norm = float(np.linalg.norm(n))
        if norm < 1e-12:
            raise InvalidInputError("normal", "a non-zero vector (3,)", repr(n.tolist()))
        object.__setattr__(self, "point", p)
        object.__setattr__(self, "normal", n / norm)

    @classmethod
    def between(cls, user_points: Any, autonomous_points: Any) -> SymmetryPlane:
        """The plane halfway between two point sets (e.g. the grippers at the start).

        Args:
            user_points: (U, 3) user-side points (their centroid is mirrored onto...)
            autonomous_points: (A, 3) ...the autonomous side's centroid.
        """
        u = as_points("user_points", user_points).mean(axis=0)
        a = as_points("autonomous_points", autonomous_points).mean(axis=0)
        if np.linalg.norm(a - u) < 1e-12:
            raise InvalidInputError("autonomous_points", "a centroid distinct from the user's", "the same centroid")
        return cls(0.5 * (u + a), a - u)

    def signed_distance(self, points: FloatArray) -> FloatArray:
        """(N,) signed distance of (N, 3) points, positive on the autonomous side, m."""
        return (np.asarray(points) - self.point) @ self.normal

    def reflect(self, points: Any) -> FloatArray:
        """Mirror images (N, 3) of (N, 3) points (or (3,) of a (3,) point)."""
        x = np.asarray(points, dtype=np.float64)
        d = (x - self.point) @ self.normal
        return x - 2.0 * d[..., None] * self.normal


class SymmetryTask:
    """Targets, desired point velocities and row weights that keep the object symmetric.

    Build once from the rest configuration; call every tick with the sensed points.

    Args:
        rest_points: (N, 3) rest positions, m.
        plane: the :class:`SymmetryPlane`.
        gain: desired velocity per metre of error, 1/s: ``Pdot_r = gain (target - x_r)``.
            The reference used no gain beyond the speed clamp; correcting the whole error in one
            tick oscillated in a prototype, a few ticks did not, so pick ``gain`` around
            ``1 / (3 * control period)``.
        weighting: ``"error"`` weights each row by ``|target - x_r|`` (the reference),
            ``"uniform"`` gives every autonomous-side node weight 1.
        side_tolerance: nodes within this distance of the plane (m) belong to neither side.
        max_speed: optional clamp of each desired point speed, m/s.

    Attributes:
        robot_nodes: (M,) indices of the autonomous-side nodes.
        user_nodes: (M,) index of the user-side node paired with each of them.
    """

    def __init__(
        self,
        rest_points: Any,
        plane: SymmetryPlane,
        *,
        gain: float = 10.0,
        weighting: str = "error",
        side_tolerance: float = 1e-9,
        max_speed: float | None = None,
    ) -> None:
        x = as_points("rest_points", rest_points)
        if not isinstance(plane, SymmetryPlane):
            raise InvalidInputError("plane", "a dr_qp.SymmetryPlane", type(plane).__name__)
        self.plane = plane
        self.n_points = len(x)
        self.gain = as_scalar("gain", gain, minimum=0.0, strict=True)
        self.weighting = check_choice("weighting", weighting, ("error", "uniform"))
        self.max_speed = None if max_speed is None else as_scalar("max_speed", max_speed, minimum=0.0, strict=True)
        side = plane.signed_distance(x)
        tol = as_scalar("side_tolerance", side_tolerance, minimum=0.0)
        robot = np.flatnonzero(side > tol)
        user = np.flatnonzero(side < -tol)
        if robot.size == 0 or user.size == 0:
            raise InvalidInputError(
                "rest_points",
                "points on both sides of the plane",
                f"{robot.size} autonomous-side, {user.size} user-side",
            )
        from scipy.spatial import cKDTree  # lazily: scipy is slow to import

        _, k = cKDTree(x[user]).query(plane.reflect(x[robot]))
        self.robot_nodes: IntArray = robot
        self.user_nodes: IntArray = user[k]

    def targets(self, points: Any) -> FloatArray:
        """(M, 3) targets of the autonomous-side nodes: reflections of the paired user-side nodes.

        ``points`` (N, 3) may have NaN rows (not seen); a target whose user-side node was not
        seen is NaN.
        """
        x = as_sensed("points", points, self.n_points)
        return self.plane.reflect(x[self.user_nodes])

    def errors(self, points: Any) -> FloatArray:
        """(M,) distance of each autonomous-side node to its target, m (NaN where either is unseen)."""
        x = as_sensed("points", points, self.n_points)
        return np.linalg.norm(self.plane.reflect(x[self.user_nodes]) - x[self.robot_nodes], axis=1)

    def error(self, points: Any) -> float:
        """Symmetry error: mean distance between autonomous-side nodes and their targets, m.

        Over the pairs seen on both sides; NaN when none is.
        """
        e = self.errors(points)
        e = e[~np.isnan(e)]
        return float(e.mean()) if e.size else float("nan")

    def command(self, points: Any) -> tuple[FloatArray, FloatArray]:
        """Desired point velocity and weights for the controller.

        Args:
            points: (N, 3) sensed positions, m; NaN rows for points not seen this tick (or the
                estimate of :meth:`dr_qp.Controller.track`, NaN where it has none).

        Returns:
            ``(point_velocity (N, 3) m/s, weights (N,))``; user-side nodes get zero velocity
            and weight 0, and so does an autonomous-side node when it or its user-side mate
            was not seen (no target, or no point to move towards it).
        """
        x = as_sensed("points", points, self.n_points)
        err = self.plane.reflect(x[self.user_nodes]) - x[self.robot_nodes]
        err[np.isnan(err[:, 0])] = 0.0
        vel = self.gain * err
        if self.max_speed is not None:
            speed = np.linalg.norm(vel, axis=1, keepdims=True)
            vel *= np.minimum(1.0, self.max_speed / np.maximum(speed, 1e-300))
        velocity = np.zeros((self.n_points, 3))
        velocity[self.robot_nodes] = vel
        weights = np.zeros(self.n_points)
        weights[self.robot_nodes] = np.linalg.norm(err, axis=1) if self.weighting == "error" else 1.0
        if self.weighting == "uniform":
            weights[self.robot_nodes[~np.isfinite(x[self.robot_nodes, 0] + x[self.user_nodes, 0])]] = 0.0
        return velocity, weights
