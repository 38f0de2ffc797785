"""Static pybullet obstacles built from the controller's own obstacle descriptions.

:func:`create_obstacle` takes a ``dr_qp.shapes`` obstacle (``Box``, ``Sphere``,
``Cylinder``, ``Capsule``, ``ConvexMesh``: frozen dataclasses with a position, an ``(x, y, z, w)``
quaternion and shape parameters) and builds the same shape at the same pose in pybullet, so the
controller's FCL picture of the world and the simulator's cannot disagree.

Shape conventions (checked against FCL distances in ``tests/sim/test_obstacles.py``):

* ``Box.half_extents`` are pybullet's ``halfExtents`` as they are (FCL takes full sides).
* ``Cylinder.length`` is the total length along local z, pybullet's cylinder ``height``.
* ``Capsule.length`` is the length of the cylindrical segment (FCL's convention; the capsule's
  total length is ``length + 2 radius``).  pybullet's collision ``height`` of a capsule is the
  same segment length (a measured fact: a point on the axis ``length/2 + radius + d`` from the
  centre is ``d`` away), so it is passed unchanged.  (Its *visual* capsule takes ``length``.)
* ``ConvexMesh.vertices`` are written to a small OBJ; ``GEOM_MESH`` makes their convex hull.

Margins.  Bullet's convex shapes carry a collision margin (1 mm here), and pybullet's distance
query (``getClosestPoints``) includes it.  Spheres and capsules are exact.  Boxes and cylinders
keep their margin inside the shape, so faces are exact and edges and corners are rounded with a
1 mm radius: distances towards a corner come out up to ``(sqrt(3) - 1) mm = 0.73 mm`` longer
than FCL's (between two boxes, e.g. a gripper and a box obstacle, up to twice that).  A convex hull's
margin (1 mm, :data:`CONVEX_MARGIN`) lies outside it: the hull is shrunk by the margin before it
is loaded (:func:`shrink_convex`), so its faces are exact again and only its edges and corners
are rounded inwards.  Measured agreement with FCL (a 1 cm sphere 1 to 30 cm away): within 0.75 mm
for every shape.

Cloth contact.  With ``cloth=...`` an obstacle does not touch the cloth unless
``cloth_contact=True`` (``setCollisionFilterPair``).  The obstacles of the fold experiment stand
in the way of the autonomous *grippers*, which the controller steers around them through FCL;
contact with the cloth would change the task, and costs time (docs/folding.md, the simulator: contact multiplies
the step time by 5 to 7; here a 5 cm sphere pressed 1 cm into a hanging 15 x 15 cloth doubled
it).  Cloth contact itself is stable with the default cloth (that sphere: the cloth wraps it at
the 2 mm collision margin, node speeds stay below 0.6 m/s, stretch 1.1 %); turn it on for
scenes where the cloth should drape over an obstacle.  Without ``cloth`` no filter is set
(pybullet's default: everything collides).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import pybullet as p
from scipy.spatial import ConvexHull, HalfspaceIntersection

if TYPE_CHECKING:
    from .cloth import Cloth

__all__ = ["create_obstacle", "create_obstacles", "shrink_convex", "OBSTACLE_RGBA", "CONVEX_MARGIN"]

CONVEX_MARGIN: float = 0.001
"""Collision margin pybullet adds around a ``GEOM_MESH`` convex hull, m (measured: its distances
to a convex hull come out 1.0 mm shorter than FCL's; the hull is shrunk by this before loading)."""

OBSTACLE_RGBA: tuple[float, float, float, float] = (0.85, 0.45, 0.2, 0.8)
"""Orange, slightly transparent."""


def _shape_kind(obstacle: Any) -> str:
    """Name of the obstacle's class, checked against the supported ones."""
    kind = type(obstacle).__name__
    if kind not in {"Box", "Sphere", "Cylinder", "Capsule", "ConvexMesh"}:
        raise TypeError(
            f"obstacle: expected a dr_qp.collision Box, Sphere, Cylinder, Capsule or ConvexMesh, got {kind}"
        )
    return kind


def shrink_convex(vertices: np.ndarray, margin: float) -> np.ndarray:
    """Vertices of the convex hull with every face moved inwards by ``margin``.

    pybullet inflates a convex-hull shape by its collision margin; the shrunken hull inflated
    again has the original faces (its edges and corners are rounded, inside the original).

    Parameters
    ----------
    vertices : ndarray, shape (V, 3)
        Points whose convex hull is the shape, m.
    margin : float
        Inward offset, m.

    Returns:
    -------
    ndarray, shape (W, 3)
        Vertices of the shrunken hull; the original hull's vertices if it is too thin to shrink.
    """
    hull = ConvexHull(vertices)
    if margin <= 0:
        return vertices[hull.vertices]
    # hull.equations rows [n, c] with n.x + c <= 0 inside and |n| = 1: moving a face inwards adds margin
    halfspaces = hull.equations.copy()
    halfspaces[:, 3] += margin
    centre = vertices[hull.vertices].mean(axis=0)
    if np.max(halfspaces[:, :3] @ centre + halfspaces[:, 3]) >= -1e-9:
        return vertices[hull.vertices]
    points = HalfspaceIntersection(halfspaces, centre).intersections
    return np.unique(np.round(points, 12), axis=0)


def _write_points_obj(path: str, vertices: np.ndarray) -> None:
    """An OBJ of the points and their hull triangles (GEOM_MESH takes the hull of the ``v`` lines)."""
    hull = ConvexHull(vertices)
    with open(path, "w", encoding="ascii") as f:
        f.write("o obstacle\n")
        for x, y, z in vertices:
            f.write(f"v {x:.9f} {y:.9f} {z:.9f}\n")
        for a, b, c in hull.simplices + 1:
            f.write(f"f {a} {b} {c}\n")


def create_obstacle(
    client: int,
    obstacle: Any,
    *,
    rgba: Sequence[float] = OBSTACLE_RGBA,
    cloth: Cloth | None = None,
    cloth_contact: bool = False,
) -> int:
    """Build a static (mass 0) pybullet body from a ``dr_qp.shapes`` obstacle.

    Parameters
    ----------
    client : int
        pybullet client id.
    obstacle : dr_qp.shapes.Box, Sphere, Cylinder, Capsule or ConvexMesh
        Shape and pose (``position`` (3,) m, ``quaternion`` (4,) ``(x, y, z, w)``).
    rgba : sequence of 4 float
        Colour of the visual shape.
    cloth : Cloth, optional
        The cloth whose contact with this obstacle ``cloth_contact`` decides.
    cloth_contact : bool
        Let the cloth collide with the obstacle (default off: see the module docstring).

    Returns:
    -------
    int
        pybullet body id.
    """
    kind = _shape_kind(obstacle)
    position = np.asarray(obstacle.position, dtype=np.float64)
    quaternion = np.asarray(obstacle.quaternion, dtype=np.float64)
    colour = list(rgba)
    cid = client
    where = {"physicsClientId": client}
    if kind == "Box":
        he = np.asarray(obstacle.half_extents, dtype=np.float64).tolist()
        col = p.createCollisionShape(p.GEOM_BOX, halfExtents=he, physicsClientId=cid)
        vis = p.createVisualShape(p.GEOM_BOX, halfExtents=he, rgbaColor=colour, physicsClientId=cid)
    elif kind == "Sphere":
        r = float(obstacle.radius)
        col = p.createCollisionShape(p.GEOM_SPHERE, radius=r, physicsClientId=cid)
        vis = p.createVisualShape(p.GEOM_SPHERE, radius=r, rgbaColor=colour, physicsClientId=cid)
    elif kind == "Cylinder":
        r, length = float(obstacle.radius), float(obstacle.length)
        col = p.createCollisionShape(p.GEOM_CYLINDER, radius=r, height=length, physicsClientId=cid)
        vis = p.createVisualShape(p.GEOM_CYLINDER, radius=r, length=length, rgbaColor=colour, **where)
    elif kind == "Capsule":
        r, length = float(obstacle.radius), float(obstacle.length)
        # collision "height" = segment length (FCL's length); the visual takes "length" for the same thing
        col = p.createCollisionShape(p.GEOM_CAPSULE, radius=r, height=length, physicsClientId=cid)
        vis = p.createVisualShape(p.GEOM_CAPSULE, radius=r, length=length, rgbaColor=colour, **where)
    else:  # ConvexMesh
        vertices = np.asarray(obstacle.vertices, dtype=np.float64)
        with tempfile.TemporaryDirectory(prefix="dr_qp_obstacle_") as folder:
            col_path = os.path.join(folder, "convex_collision.obj")
            vis_path = os.path.join(folder, "convex_visual.obj")
            _write_points_obj(col_path, shrink_convex(vertices, CONVEX_MARGIN))
            _write_points_obj(vis_path, vertices[ConvexHull(vertices).vertices])
            col = p.createCollisionShape(p.GEOM_MESH, fileName=col_path, physicsClientId=cid)
            vis = p.createVisualShape(p.GEOM_MESH, fileName=vis_path, rgbaColor=colour, physicsClientId=cid)
    if col < 0:
        raise RuntimeError(f"pybullet could not create the collision shape of {obstacle!r}")
    body = p.createMultiBody(
        baseMass=0.0,
        baseCollisionShapeIndex=col,
        baseVisualShapeIndex=vis,
        basePosition=position.tolist(),
        baseOrientation=quaternion.tolist(),
        physicsClientId=cid,
    )
    if cloth is not None:
        p.setCollisionFilterPair(body, cloth.body_id, -1, -1, int(bool(cloth_contact)), physicsClientId=cid)
    return body


def create_obstacles(client: int, obstacles: Sequence[Any], **options: Any) -> list[int]:
    """:func:`create_obstacle` for each obstacle; returns the body ids in order."""
    return [create_obstacle(client, ob, **options) for ob in obstacles]
