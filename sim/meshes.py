"""Triangle meshes of what the pictures draw besides the cloth: the gripper boxes and the obstacles.

Pure numpy (and scipy's convex hull for a ``dr_qp.ConvexMesh``), world coordinates in m; used by
:mod:`dr_qp_sim.render`, which re-exports every name.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import ConvexHull

__all__ = ["box_triangles", "obstacle_triangles", "obstacle_mesh", "rotation_matrices"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


def rotation_matrices(quaternions: FloatArray) -> FloatArray:
    """(..., 3, 3) rotation matrices of (..., 4) unit quaternions ``(x, y, z, w)``."""
    q = np.asarray(quaternions, dtype=float)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
        ],
        axis=-2,
    )


_BOX_CORNERS = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
_BOX_FACES = np.array(
    [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4]]
    + [[1, 5, 7], [1, 7, 3]]
)


def box_triangles(poses: FloatArray, half_extents: FloatArray) -> FloatArray:
    """World triangles of boxes: (G, 7) poses and (3,) half sides (m) -> (G * 12, 3, 3), m."""
    poses = np.asarray(poses, dtype=float).reshape(-1, 7)
    local = _BOX_CORNERS * np.asarray(half_extents, dtype=float)  # (8, 3)
    corners = np.einsum("gij,vj->gvi", rotation_matrices(poses[:, 3:]), local) + poses[:, None, :3]
    return corners[:, _BOX_FACES].reshape(-1, 3, 3)


def _sphere_mesh(rings: int = 8, segments: int = 16) -> tuple[FloatArray, IntArray]:
    """A UV sphere of radius 1: vertices (V, 3) and triangles (T, 3)."""
    theta = np.linspace(0.0, np.pi, rings + 1)
    phi = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    t, ph = np.meshgrid(theta, phi, indexing="ij")
    v = np.stack([np.sin(t) * np.cos(ph), np.sin(t) * np.sin(ph), np.cos(t)], axis=-1).reshape(-1, 3)
    r, s = np.meshgrid(np.arange(rings), np.arange(segments), indexing="ij")
    a = r * segments + s
    b = r * segments + (s + 1) % segments
    c, d = a + segments, b + segments
    faces = np.concatenate([np.stack([a, c, b], -1).reshape(-1, 3), np.stack([b, c, d], -1).reshape(-1, 3)])
    return v, faces


def _local_mesh(obstacle: Any) -> tuple[FloatArray, IntArray]:
    """Vertices (V, 3, in the obstacle's frame, m) and triangles (T, 3) of one obstacle."""
    kind = type(obstacle).__name__
    if kind == "Sphere":
        v, f = _sphere_mesh()
        return v * obstacle.radius, f
    if kind == "Box":
        return _BOX_CORNERS * obstacle.half_extents, _BOX_FACES
    if kind == "Cylinder":
        return _cylinder_mesh(obstacle.radius, obstacle.length)
    if kind == "Capsule":
        v, f = _sphere_mesh(rings=9)
        v = v * obstacle.radius
        v[:, 2] += np.sign(np.round(v[:, 2], 12)) * 0.5 * obstacle.length  # the halves apart
        return v, f
    if kind == "ConvexMesh":
        v = np.asarray(obstacle.vertices, dtype=float)
        return v, ConvexHull(v).simplices
    raise TypeError(f"obstacle: cannot draw a {kind}")


def _cylinder_mesh(radius: float, length: float, segments: int = 16) -> tuple[FloatArray, IntArray]:
    """A cylinder along z, centred: vertices (2 segments + 2, 3) and triangles (4 segments, 3)."""
    phi = np.linspace(0.0, 2 * np.pi, segments, endpoint=False)
    ring = np.stack([radius * np.cos(phi), radius * np.sin(phi)], axis=-1)
    h = 0.5 * length
    v = np.concatenate([np.c_[ring, np.full(segments, -h)], np.c_[ring, np.full(segments, h)], [[0, 0, -h], [0, 0, h]]])
    s = np.arange(segments)
    t = (s + 1) % segments
    top, bottom = 2 * segments + 1, 2 * segments
    faces = np.concatenate(
        [
            np.stack([s, t, t + segments], -1),
            np.stack([s, t + segments, s + segments], -1),
            np.stack([np.full(segments, bottom), t, s], -1),
            np.stack([np.full(segments, top), s + segments, t + segments], -1),
        ]
    )
    return v, faces


def obstacle_mesh(obstacles: Any) -> FloatArray:
    """World triangles (T, 3, 3) of a sequence of ``dr_qp`` obstacles, m ((0, 3, 3) for none)."""
    return np.concatenate([np.zeros((0, 3, 3)), *(obstacle_triangles(ob) for ob in obstacles)])


def obstacle_triangles(obstacle: Any) -> FloatArray:
    """World triangles (T, 3, 3) of a ``dr_qp`` obstacle (Sphere, Box, Cylinder, Capsule, ConvexMesh), m."""
    v, f = _local_mesh(obstacle)
    world = v @ rotation_matrices(obstacle.quaternion).T + np.asarray(obstacle.position, dtype=float)
    return world[f]
