"""Obstacles and gripper shapes: small frozen descriptions, each with its python-fcl geometry.

An obstacle is a shape's parameters and a pose.  The same description is what a simulator uses
to create the obstacle (see ``sim/obstacles.py``), so the controller's picture of the world and
the simulator's cannot disagree.  The distance queries between them are in
:mod:`dr_qp.proximity_queries`, equation (2) in :mod:`dr_qp.collision`.

Conventions: metres; poses are a position ``(3,)`` and a quaternion ``(x, y, z, w)`` as pybullet
and scipy write them.  python-fcl wants ``(w, x, y, z)`` and full box side lengths; both
conversions happen in :func:`fcl_transform` and :meth:`Box.fcl_geometry`, nowhere else.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from ._validation import FloatArray, as_array, as_points, as_quaternion, as_scalar
from .errors import InvalidInputError
from .lazy import lazy_module

if TYPE_CHECKING:  # pragma: no cover
    import fcl
else:  # imported on first use (dr_qp.lazy): 11 ms of ``import dr_qp``, needed once a shape is built
    fcl = lazy_module("fcl")

__all__ = [
    "Obstacle",
    "Box",
    "Sphere",
    "Cylinder",
    "Capsule",
    "ConvexMesh",
    "GripperShape",
    "fcl_transform",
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
            from scipy.spatial import ConvexHull  # lazily: scipy is slow to import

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


def _outward_faces(vertices: FloatArray, hull: Any) -> np.ndarray:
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
