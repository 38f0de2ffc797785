"""Collision geometry through python-fcl: obstacles, gripper shapes, proximity, equation (2).

An obstacle is a small frozen description (shape parameters and a pose).  The same description
is what a simulator uses to create the obstacle (see ``sim/obstacles.py``), so the controller's
picture of the world and the simulator's cannot disagree.

Conventions: metres; poses are a position ``(3,)`` and a quaternion ``(x, y, z, w)`` as pybullet
and scipy write them.  python-fcl wants ``(w, x, y, z)`` and full box side lengths; both
conversions happen in :func:`fcl_transform` and :meth:`Box.fcl_geometry`, nowhere else.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import fcl
import numpy as np
from scipy.spatial import ConvexHull

from ._validation import FloatArray, as_array, as_points, as_quaternion, as_scalar
from .errors import InvalidInputError
from .jacobian import rigid_point_jacobian

__all__ = [
    "Obstacle",
    "Box",
    "Sphere",
    "Cylinder",
    "Capsule",
    "ConvexMesh",
    "GripperShape",
    "Proximity",
    "ObstacleSet",
    "proximity",
    "collision_gamma",
    "gamma_of",
    "avoid_obstacle",
    "fcl_transform",
    "avoid_rigid",
]

_IDENTITY_Q = (0.0, 0.0, 0.0, 1.0)


def fcl_transform(position: FloatArray, quaternion_xyzw: FloatArray) -> fcl.Transform:
    """python-fcl transform from a position and an ``(x, y, z, w)`` quaternion."""
    x, y, z, w = quaternion_xyzw
    return fcl.Transform(np.array([w, x, y, z], dtype=np.float64), np.asarray(position, dtype=np.float64))


@dataclass(frozen=True, eq=False)
class Obstacle:
    """Base class: a rigid obstacle at a fixed pose.

    Attributes:
        position: (3,) world position of the shape's centre, m.
        quaternion: (4,) orientation ``(x, y, z, w)``.
    """

    position: Any = (0.0, 0.0, 0.0)
    quaternion: Any = _IDENTITY_Q
    _object: Any = field(init=False, repr=False, compare=False, default=None)

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", as_array("position", self.position, (3,)))
        object.__setattr__(self, "quaternion", as_quaternion("quaternion", self.quaternion))
        self._check()
        obj = fcl.CollisionObject(self.fcl_geometry(), fcl_transform(self.position, self.quaternion))
        object.__setattr__(self, "_object", obj)

    def _check(self) -> None:  # pragma: no cover - overridden
        pass

    def fcl_geometry(self) -> Any:
        """The python-fcl geometry of the shape in its own frame."""
        raise NotImplementedError

    @property
    def fcl_object(self) -> fcl.CollisionObject:
        """The python-fcl collision object at the obstacle's pose (built once)."""
        return self._object

    def aabb(self) -> tuple[FloatArray, FloatArray]:
        """World axis-aligned bounding box ``(lower (3,), upper (3,))``, m, from the bounding radius."""
        r = self.bounding_radius()
        return self.position - r, self.position + r

    def bounding_radius(self) -> float:  # pragma: no cover - overridden
        """Radius of a sphere about the origin of the shape that contains it, m."""
        raise NotImplementedError


@dataclass(frozen=True, eq=False)
class Box(Obstacle):
    """Box with ``half_extents`` (3,) in m, as pybullet's ``GEOM_BOX`` takes them."""

    half_extents: Any = (0.05, 0.05, 0.05)

    def _check(self) -> None:
        he = as_array("half_extents", self.half_extents, (3,))
        if np.any(he <= 0):
            raise InvalidInputError("half_extents", "three positive half side lengths (m)", repr(he.tolist()))
        object.__setattr__(self, "half_extents", he)

    def fcl_geometry(self) -> Any:
        """The shape as an FCL geometry."""
        sides = 2.0 * self.half_extents  # fcl.Box takes full side lengths
        return fcl.Box(*sides)

    def bounding_radius(self) -> float:
        """Radius of a sphere about the origin of the shape that contains it, m."""
        return float(np.linalg.norm(self.half_extents))


@dataclass(frozen=True, eq=False)
class Sphere(Obstacle):
    """Sphere of ``radius`` m."""

    radius: float = 0.05

    def _check(self) -> None:
        object.__setattr__(self, "radius", as_scalar("radius", self.radius, minimum=0.0, strict=True))

    def fcl_geometry(self) -> Any:
        """The shape as an FCL geometry."""
        return fcl.Sphere(self.radius)

    def bounding_radius(self) -> float:
        """Radius of a sphere about the origin of the shape that contains it, m."""
        return self.radius


@dataclass(frozen=True, eq=False)
class _Round(Obstacle):
    """Shared fields of the shapes with a ``radius`` and a ``length`` (m) along local z."""

    radius: float = 0.05
    length: float = 0.1

    def _check(self) -> None:
        object.__setattr__(self, "radius", as_scalar("radius", self.radius, minimum=0.0, strict=True))
        object.__setattr__(self, "length", as_scalar("length", self.length, minimum=0.0, strict=True))


@dataclass(frozen=True, eq=False)
class Cylinder(_Round):
    """Cylinder of ``radius`` m and total ``length`` m along its local z axis."""

    def fcl_geometry(self) -> Any:
        """The shape as an FCL geometry."""
        return fcl.Cylinder(self.radius, self.length)

    def bounding_radius(self) -> float:
        """Radius of a sphere about the origin of the shape that contains it, m."""
        return float(np.hypot(self.radius, 0.5 * self.length))


@dataclass(frozen=True, eq=False)
class Capsule(_Round):
    """Capsule: a segment of ``length`` m along local z swept by a sphere of ``radius`` m."""

    def fcl_geometry(self) -> Any:
        """The shape as an FCL geometry."""
        return fcl.Capsule(self.radius, self.length)

    def bounding_radius(self) -> float:
        """Radius of a sphere about the origin of the shape that contains it, m."""
        return self.radius + 0.5 * self.length


@dataclass(frozen=True, eq=False)
class ConvexMesh(Obstacle):
    """Convex polytope: ``vertices`` (V, 3) in the obstacle frame, m.

    The faces are the convex hull of the vertices (scipy's Qhull), so any point cloud of a
    convex body will do.
    """

    vertices: Any = ((0, 0, 0), (0.1, 0, 0), (0, 0.1, 0), (0, 0, 0.1))
    #: (F, 3) the hull's triangles, outward (computed from the vertices)
    faces: Any = field(init=False, repr=False, compare=False, default=None)

    def _check(self) -> None:
        v = as_points("vertices", self.vertices)
        if len(v) < 4:
            raise InvalidInputError("vertices", "at least 4 points spanning a volume", describe_len(v))
        try:
            hull = ConvexHull(v)
        except Exception as exc:  # scipy raises QhullError for flat point sets
            raise InvalidInputError("vertices", "points spanning a volume", f"a degenerate set ({exc})") from None
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", _outward_faces(v, hull))

    def fcl_geometry(self) -> Any:
        """The shape as an FCL geometry."""
        faces = self.faces
        flat = np.hstack([np.full((len(faces), 1), 3), faces]).ravel().astype(np.int32)
        return fcl.Convex(self.vertices, len(faces), flat)

    def bounding_radius(self) -> float:
        """Radius of a sphere about the origin of the shape that contains it, m."""
        return float(np.max(np.linalg.norm(self.vertices, axis=1)))


def describe_len(v: FloatArray) -> str:
    return f"{len(v)} points"


def _outward_faces(vertices: FloatArray, hull: ConvexHull) -> np.ndarray:
    """Hull triangles ordered counter-clockwise seen from outside (as FCL's Convex expects)."""
    faces = hull.simplices.copy()
    centre = vertices[hull.vertices].mean(axis=0)
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    normal = np.cross(b - a, c - a)
    flip = np.einsum("ij,ij->i", normal, a - centre) < 0
    faces[flip] = faces[flip][:, ::-1]
    return faces


@dataclass(frozen=True)
class GripperShape:
    """Collision shape of a gripper in its own frame: a box of ``half_extents`` (3,) m.

    Default 15 x 15 x 5 mm half-extents: the reference scene's small box grippers (the reference scene, docs/folding.md).
    """

    half_extents: tuple[float, float, float] = (0.015, 0.015, 0.005)

    def __post_init__(self) -> None:
        he = as_array("half_extents", self.half_extents, (3,))
        if np.any(he <= 0):
            raise InvalidInputError("half_extents", "three positive half side lengths (m)", repr(he.tolist()))
        object.__setattr__(self, "half_extents", tuple(float(x) for x in he))

    def fcl_object(self, pose: Any = None) -> fcl.CollisionObject:
        """A new python-fcl object of this shape.

        Args:
            pose: optional (7,) ``[x, y, z, qx, qy, qz, qw]``; default the origin (move it with
                ``setTransform``).
        """
        obj = fcl.CollisionObject(fcl.Box(*(2.0 * np.asarray(self.half_extents))), fcl.Transform())
        if pose is not None:
            arr = as_array("pose", pose, (7,))
            obj.setTransform(fcl_transform(arr[:3], as_quaternion("pose", arr[3:])))
        return obj

    def bounding_radius(self) -> float:
        """Radius of a sphere about the origin of the shape that contains it, m."""
        return float(np.linalg.norm(self.half_extents))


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


def gamma_of(distance: Any, beta: float, min_distance: float) -> FloatArray:
    """Equation (2)'s blend factor for an array of distances; unchecked (the tick's kernel).

    ``min(1, exp(-beta (d - d_min)))``, 0 where ``d`` is ``inf`` (no obstacle), for any beta >= 0
    (``beta = 0``: 1 wherever there is an obstacle).
    """
    d = np.asarray(distance, dtype=np.float64)
    finite = np.isfinite(d)
    out = np.zeros(d.shape)
    out[finite] = np.minimum(1.0, np.exp(-beta * (d[finite] - min_distance)))
    return out


def collision_gamma(distance: float, beta: float, min_distance: float) -> float:
    """Blend factor of equation (2): ``min(1, exp(-beta (distance - min_distance)))``.

    Args:
        distance: gripper-obstacle distance d_g, m (``inf`` when there is no obstacle: gamma 0).
        beta: decay rate, 1/m (reference: 1000 for cloth, 200 for rope; 0: no decay, gamma is 1
            at any finite distance).
        min_distance: d_min, m, the distance at and below which gamma is 1 (reference 0.005).

    Returns:
        gamma in [0, 1].
    """
    beta = as_scalar("beta", beta, minimum=0.0)
    min_distance = as_scalar("min_distance", min_distance)
    try:
        d = float(distance)
    except (TypeError, ValueError):
        raise InvalidInputError("distance", "a real number (m)", repr(distance)) from None
    if np.isnan(d):
        raise InvalidInputError("distance", "a real number (m), not NaN", "nan")
    return float(gamma_of(d, beta, min_distance))


def avoid_obstacle(qdot: Any, point_jac: Any, push_velocity: Any, gamma: float) -> FloatArray:
    """Equation (2) for one gripper.

    ``q' = gamma (J_p^+ xdot_p + (I - J_p^+ J_p) qdot) + (1 - gamma) qdot``

    Args:
        qdot: (6,) the gripper's twist from equation (1), ``[v, w]`` in m/s and rad/s.
        point_jac: (3, 6) ``J_p`` of the gripper point nearest to the obstacle
            (:func:`dr_qp.point_jacobian`).
        push_velocity: (3,) desired velocity of that point, m/s (push speed times the normal).
        gamma: blend factor in [0, 1] (:func:`collision_gamma`).

    Returns:
        (6,) the blended twist.
    """
    q = as_array("qdot", qdot, (6,))
    jp = as_array("point_jac", point_jac, (3, 6))
    xp = as_array("push_velocity", push_velocity, (3,))
    gamma = as_scalar("gamma", gamma, minimum=0.0)
    if gamma > 1.0:
        raise InvalidInputError("gamma", "a number in [0, 1]", repr(gamma))
    lever = _rigid_lever(jp)
    # a rigid J_p (what point_jacobian gives, and what the controller uses): the closed form the
    # controller calls; any other J_p of full row rank: the pseudo-inverse formula
    projected = avoid_rigid(q, lever, xp) if lever is not None else _project(q, jp, xp)
    return gamma * projected + (1.0 - gamma) * q


def _rigid_lever(jp: FloatArray) -> FloatArray | None:
    """``r`` if ``jp`` is ``[I3 | -[r]x]`` (to round-off), else None."""
    r = np.array([jp[1, 5], -jp[0, 5], jp[0, 4]])
    if np.allclose(jp, rigid_point_jacobian(r), rtol=0.0, atol=1e-15):
        return r
    return None


def _project(q: FloatArray, jp: FloatArray, xp: FloatArray) -> FloatArray:
    """Unchecked projection ``J_p^+ xp + (I - J_p^+ J_p) q`` for a ``J_p`` of full row rank."""
    jp_pinv = jp.T @ np.linalg.inv(jp @ jp.T)
    return jp_pinv @ xp + q - jp_pinv @ (jp @ q)


def avoid_rigid(q: FloatArray, r: FloatArray, xp: FloatArray) -> FloatArray:
    """Unchecked projection of equation (2) for ``J_p = [I3 | -[r]x]``, in closed form (no blend).

    ``J_p^+ xp + (I - J_p^+ J_p) q = q + J_p^T (J_p J_p^T)^-1 (xp - J_p q)`` with
    ``J_p q = v + w x r``, ``J_p J_p^T = (1 + |r|^2) I - r r^T`` whose inverse is
    ``(I + r r^T) / (1 + |r|^2)``, and ``J_p^T y = [y, r x y]``: what :func:`_project` computes,
    in a few float operations instead of an inverse and four products.

    Args:
        q: (6,) twist ``[v, w]``, or (3,) a translation-only twist (then ``J_p = I3`` and the
            answer is ``xp``).
        r: (3,) lever arm from the gripper origin to the point, m.
        xp: (3,) desired velocity of the point, m/s.
    """
    if len(q) == 3:
        return np.array(xp, dtype=np.float64)
    vx, vy, vz, wx, wy, wz = q.tolist()
    rx, ry, rz = r.tolist()
    px, py, pz = xp.tolist()
    ex = px - (vx + wy * rz - wz * ry)  # e = xp - J_p q
    ey = py - (vy + wz * rx - wx * rz)
    ez = pz - (vz + wx * ry - wy * rx)
    k = 1.0 / (1.0 + rx * rx + ry * ry + rz * rz)
    s = rx * ex + ry * ey + rz * ez
    yx, yy, yz = (ex + rx * s) * k, (ey + ry * s) * k, (ez + rz * s) * k
    return np.array(
        [vx + yx, vy + yy, vz + yz, wx + (ry * yz - rz * yy), wy + (rz * yx - rx * yz), wz + (rx * yy - ry * yx)]
    )
