"""Distance queries through python-fcl: a gripper against an obstacle, and against a set of them.

:func:`proximity` gives the signed distance, the nearest points and the push normal between a
gripper and one obstacle (:mod:`dr_qp.shapes`); :class:`ObstacleSet` culls a set of obstacles
with their bounding boxes and queries the rest, nearest first; :class:`GripperQueries` runs
those queries for every gripper at its pose each tick.  Equation (2) turns the nearest distance
into its blend factor (:mod:`dr_qp.collision`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ._validation import FloatArray
from .errors import InvalidInputError
from .lazy import lazy_module
from .shapes import GripperShape, Obstacle, fcl_transform

if TYPE_CHECKING:  # pragma: no cover
    import fcl
else:  # imported on first use (dr_qp.lazy): 11 ms of ``import dr_qp``, needed once a shape is built
    fcl = lazy_module("fcl")

__all__ = ["Proximity", "proximity", "ObstacleSet", "GripperQueries"]


@dataclass(frozen=True)
class Proximity:
    """Result of one gripper-obstacle distance query (all in world frame, m).

    Attributes:
        distance: signed distance, negative when the shapes penetrate.
        point_on_gripper: (3,) nearest (or deepest) point of the gripper.
        point_on_obstacle: (3,) nearest (or deepest) point of the obstacle.
        normal: (3,) unit vector pointing from the obstacle towards the gripper, the direction
            in which moving ``point_on_gripper`` increases the distance.
        obstacle: index of the obstacle in the set that was queried.
    """

    distance: float
    point_on_gripper: FloatArray
    point_on_obstacle: FloatArray
    normal: FloatArray
    obstacle: int = 0


def proximity(
    gripper: fcl.CollisionObject, obstacle: Obstacle, gripper_position: FloatArray | None = None, index: int = 0
) -> Proximity:
    """Signed distance, nearest points and push normal between a gripper and an obstacle.

    Args:
        gripper: python-fcl object of the gripper, already at its pose.
        obstacle: a :class:`Obstacle`.
        gripper_position: (3,) gripper origin, used for the normal when the nearest points
            coincide (exact touching); defaults to the object's translation.
        index: recorded as :attr:`Proximity.obstacle`.

    Returns:
        A :class:`Proximity`.  The normal points from the obstacle's point to the gripper's
        point, flipped when the shapes penetrate (then that difference points inwards).
    """
    request = fcl.DistanceRequest(enable_nearest_points=True, enable_signed_distance=True)
    result = fcl.DistanceResult()  # a fresh result per query: a reused one keeps its old minimum
    d = float(fcl.distance(gripper, obstacle.fcl_object, request, result))
    p_g = np.array(result.nearest_points[0], dtype=np.float64)
    p_o = np.array(result.nearest_points[1], dtype=np.float64)
    diff = p_g - p_o
    if d < 0:
        diff = -diff
    norm = float(np.linalg.norm(diff))
    if norm < 1e-9:
        centre = gripper.getTranslation() if gripper_position is None else gripper_position
        diff = np.asarray(centre, dtype=np.float64) - obstacle.position
        norm = float(np.linalg.norm(diff))
        if norm < 1e-12:
            diff, norm = np.array([0.0, 0.0, 1.0]), 1.0
    return Proximity(d, p_g, p_o, diff / norm, index)


class ObstacleSet:
    """A static set of obstacles with a broad phase for one-to-many proximity queries.

    The broad phase is the obstacles' world bounding boxes, held as arrays: a query culls with
    one vectorised test every obstacle whose box is farther than ``max_distance`` from the
    gripper's bounding sphere, then runs the exact FCL query on the rest.  For the nearest
    obstacle only, :meth:`nearest` uses FCL's ``DynamicAABBTreeCollisionManager``.

    Args:
        obstacles: a sequence of :class:`Obstacle`.
    """

    def __init__(self, obstacles: Sequence[Obstacle] = ()) -> None:
        obstacles = tuple(obstacles)
        for k, ob in enumerate(obstacles):
            if not isinstance(ob, Obstacle):
                raise InvalidInputError(
                    f"obstacles[{k}]",
                    "a dr_qp obstacle (Box, Sphere, Cylinder, Capsule, ConvexMesh)",
                    type(ob).__name__,
                )
        self.obstacles = obstacles
        if obstacles:
            boxes = [ob.aabb() for ob in obstacles]
            self._lower = np.array([b[0] for b in boxes])
            self._upper = np.array([b[1] for b in boxes])
        else:
            self._lower = self._upper = np.zeros((0, 3))
        self._manager: Any = None

    def __len__(self) -> int:
        return len(self.obstacles)

    def candidates(self, position: FloatArray, radius: float, max_distance: float) -> np.ndarray:
        """Indices of obstacles whose bounding box is within ``max_distance`` of a sphere.

        Args:
            position: (3,) sphere centre, m.
            radius: sphere radius, m.
            max_distance: largest gap to a bounding box, m.
        """
        gap = np.maximum(self._lower - position, 0.0) + np.maximum(position - self._upper, 0.0)
        return np.flatnonzero(np.linalg.norm(gap, axis=1) - radius <= max_distance)

    def query(
        self, gripper: fcl.CollisionObject, position: FloatArray, radius: float, max_distance: float = np.inf
    ) -> list[Proximity]:
        """Exact proximity to every obstacle that the broad phase cannot rule out.

        Args:
            gripper: python-fcl object of the gripper at its pose.
            position: (3,) gripper origin, m.
            radius: gripper bounding radius, m.
            max_distance: obstacles farther than this (m) are skipped.

        Returns:
            One :class:`Proximity` per remaining obstacle, nearest first.
        """
        found = [
            proximity(gripper, self.obstacles[k], position, int(k))
            for k in self.candidates(position, radius, max_distance)
        ]
        found = [p for p in found if p.distance <= max_distance]
        return sorted(found, key=lambda p: p.distance)

    def nearest(self, gripper: fcl.CollisionObject) -> float:
        """Distance from the gripper to the nearest obstacle with FCL's broad-phase manager (m)."""
        if not self.obstacles:
            return float("inf")
        if self._manager is None:
            self._manager = fcl.DynamicAABBTreeCollisionManager()
            self._manager.registerObjects([ob.fcl_object for ob in self.obstacles])
            self._manager.setup()
        data = fcl.DistanceData(request=fcl.DistanceRequest(enable_signed_distance=True))
        self._manager.distance(gripper, data, fcl.defaultDistanceCallback)
        return float(data.result.min_distance)


class GripperQueries:
    """The grippers' python-fcl objects and bounding radii, and their queries against the obstacles.

    Args:
        shapes: one :class:`dr_qp.GripperShape` per gripper.
    """

    def __init__(self, shapes: Sequence[GripperShape]) -> None:
        self.objects = [s.fcl_object() for s in shapes]  # one FCL object per gripper, moved every tick
        self.radii = np.array([s.bounding_radius() for s in shapes])

    def query(self, poses: FloatArray, obstacle_set: ObstacleSet, max_distance: float) -> list[list[Proximity]]:
        """Per gripper at ``poses`` (G, 7): the obstacles within ``max_distance`` (m), nearest first."""
        if len(obstacle_set) == 0:
            return [[] for _ in range(len(self.objects))]
        out = []
        for gi, obj in enumerate(self.objects):
            obj.setTransform(fcl_transform(poses[gi, :3], poses[gi, 3:]))
            out.append(obstacle_set.query(obj, poses[gi, :3], float(self.radii[gi]), max_distance))
        return out
