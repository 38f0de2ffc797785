"""The straightforward NumPy implementation of pinv mode: what a user would otherwise write.

It follows the paper and docs/theory.md line by line, with no attention to speed:

* the dense (3N, 6G) diminishing-rigidity Jacobian, assembled block by block in Python loops
  over points and grippers;
* the stretching term over the same pairs, in plain vectorised NumPy (``np.add.at``);
* equation (1) with ``numpy.linalg.pinv`` of the row-weighted Jacobian;
* equation (2) per gripper with ``numpy.linalg.pinv`` of ``J_p``, the nearest obstacle found by
  querying python-fcl for every obstacle (no broad phase);
* the same speed clamp as the library (``|[v, w / 20]| <= 0.2 m/s``).

It computes the same twists as ``Controller(config=ControllerConfig.paper())`` in pinv mode
(the library's preset of the paper's equations) on any well-conditioned tick (the library damps ill-conditioned ones; this does not).  Obstacles beyond
the library's 5 cm influence distance are not skipped here: their gamma is below
``exp(-45) = 3e-20``, so the answers still agree far below 1e-9.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import fcl
import numpy as np

__all__ = ["NaiveController"]


def _skew(r: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -r[2], r[1]], [r[2], 0.0, -r[0]], [-r[1], r[0], 0.0]])


class NaiveController:
    """Pinv mode, written the obvious way.

    Args:
        rest_points: (N, 3) rest positions, m.
        gripper_nodes: G sequences of grasped node indices.
        pairs: (P, 2) stretching pairs (pass the library's, so both use the same set).
        k_trans, k_rot, threshold, beta, min_distance, push_speed, max_speed,
        rotation_speed_weight: the reference values, as in ``dr_qp.ControllerConfig``.
        half_extents: gripper box half-extents, m.
    """

    def __init__(
        self,
        rest_points: np.ndarray,
        gripper_nodes: Sequence[Sequence[int]],
        pairs: np.ndarray,
        *,
        k_trans: float = 14.0,
        k_rot: float = 14.0,
        threshold: float = 1.1,
        beta: float = 1000.0,
        min_distance: float = 0.005,
        push_speed: float = 0.2,
        max_speed: float = 0.2,
        rotation_speed_weight: float = 1.0 / 20.0,
        half_extents: tuple[float, float, float] = (0.015, 0.015, 0.005),
    ) -> None:
        rest = np.asarray(rest_points, dtype=float)
        # d_ig = min over the grasped nodes a of |rest_a - rest_i|
        self.distances = np.stack(
            [np.linalg.norm(rest[:, None, :] - rest[list(a)][None, :, :], axis=2).min(axis=1) for a in gripper_nodes],
            axis=1,
        )
        self.pairs = np.asarray(pairs)
        self.rest_lengths = np.linalg.norm(rest[self.pairs[:, 1]] - rest[self.pairs[:, 0]], axis=1)
        self.k_trans, self.k_rot, self.threshold = k_trans, k_rot, threshold
        self.beta, self.min_distance, self.push_speed = beta, min_distance, push_speed
        self.max_speed, self.rotation_speed_weight = max_speed, rotation_speed_weight
        self.grippers = [
            fcl.CollisionObject(fcl.Box(*(2.0 * np.asarray(half_extents))), fcl.Transform()) for _ in gripper_nodes
        ]
        self.timings: dict[str, float] = {}

    def step(self, points, poses, velocity, weights, obstacles) -> np.ndarray:  # type: ignore[no-untyped-def]
        """Twists (G, 6) for one tick; ``self.timings`` gets the parts, s."""
        t_start = time.perf_counter()
        n, g = len(points), len(poses)

        t0 = time.perf_counter()
        diff = points[self.pairs[:, 1]] - points[self.pairs[:, 0]]
        length = np.linalg.norm(diff, axis=1)
        over = length > self.threshold * self.rest_lengths
        c = 0.5 * (length[over] - self.rest_lengths[over])[:, None] * diff[over]
        stretch = np.zeros((n, 3))
        np.add.at(stretch, self.pairs[over, 0], c)
        np.subtract.at(stretch, self.pairs[over, 1], c)
        t_stretch = time.perf_counter() - t0

        t0 = time.perf_counter()
        jac = np.zeros((3 * n, 6 * g))
        for i in range(n):
            for k in range(g):
                a = np.exp(-self.k_trans * self.distances[i, k])
                b = np.exp(-self.k_rot * self.distances[i, k])
                jac[3 * i : 3 * i + 3, 6 * k : 6 * k + 3] = a * np.eye(3)
                jac[3 * i : 3 * i + 3, 6 * k + 3 : 6 * k + 6] = -b * _skew(points[i] - poses[k, :3])
        t_jac = time.perf_counter() - t0

        t0 = time.perf_counter()
        sw = np.sqrt(np.repeat(weights, 3))
        qdot = np.linalg.pinv(sw[:, None] * jac) @ (sw * (velocity + stretch).reshape(-1))
        t_solve = time.perf_counter() - t0

        t0 = time.perf_counter()
        twists = qdot.reshape(g, 6).copy()
        request = fcl.DistanceRequest(enable_nearest_points=True, enable_signed_distance=True)
        for k in range(g):
            x, y, z, w = poses[k, 3:]
            self.grippers[k].setTransform(fcl.Transform(np.array([w, x, y, z]), np.array(poses[k, :3])))
            best = None
            for ob in obstacles:
                result = fcl.DistanceResult()
                d = fcl.distance(self.grippers[k], ob.fcl_object, request, result)
                if best is None or d < best[0]:
                    best = (d, np.array(result.nearest_points[0]), np.array(result.nearest_points[1]))
            if best is None:
                continue
            d, p_g, p_o = best
            gamma = min(1.0, np.exp(-self.beta * (d - self.min_distance)))
            normal = (p_g - p_o) if d >= 0 else (p_o - p_g)
            normal = normal / np.linalg.norm(normal)
            jp = np.hstack([np.eye(3), -_skew(p_g - poses[k, :3])])
            jp_pinv = np.linalg.pinv(jp)
            q = twists[k].copy()
            projected = jp_pinv @ (self.push_speed * normal) + (np.eye(6) - jp_pinv @ jp) @ q
            twists[k] = gamma * projected + (1.0 - gamma) * q
        t_coll = time.perf_counter() - t0

        for k in range(g):
            speed = np.sqrt(np.sum(twists[k, :3] ** 2) + self.rotation_speed_weight**2 * np.sum(twists[k, 3:] ** 2))
            if speed > self.max_speed:
                twists[k] *= self.max_speed / speed
        self.timings = {
            "stretching": t_stretch,
            "jacobian": t_jac,
            "solve": t_solve,
            "collision": t_coll,
            "total": time.perf_counter() - t_start,
        }
        return twists
