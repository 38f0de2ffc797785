"""Collision avoidance, equation (2): the blend factor gamma and the projection of a gripper's twist.

The shapes are in :mod:`dr_qp.shapes` (the obstacles, :class:`~dr_qp.shapes.GripperShape`,
:func:`~dr_qp.shapes.fcl_transform`) and the distance queries in :mod:`dr_qp.proximity_queries`
(:class:`~dr_qp.proximity_queries.Proximity`, :func:`~dr_qp.proximity_queries.proximity`,
:class:`~dr_qp.proximity_queries.ObstacleSet`); they stay importable from here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ._validation import FloatArray, as_array, as_scalar
from .errors import InvalidInputError
from .jacobian import rigid_point_jacobian
from .proximity_queries import ObstacleSet, Proximity, proximity  # noqa: F401  (importable from here, as before)
from .shapes import (  # noqa: F401  (importable from here, as before)
    Box,
    Capsule,
    ConvexMesh,
    Cylinder,
    GripperShape,
    Obstacle,
    Sphere,
    describe_len,
    fcl_transform,
)

if TYPE_CHECKING:  # pragma: no cover
    from .config import ControllerConfig

__all__ = ["Gamma", "collision_gamma", "gamma_of", "avoid_obstacle", "avoid_rigid"]
# the shapes (dr_qp.shapes) and the distance queries (dr_qp.proximity_queries) stay importable
# from here (imported above)


@dataclass(frozen=True)
class Gamma:
    """Equation (2)'s gamma per gripper, and how far obstacles are queried for it.

    Args:
        beta: gamma's decay, 1/m (``ControllerConfig.beta``).
        min_distance: ``d_min``, m, where gamma is 1.
        influence: obstacles farther than this, m, get no query, no gamma and no collision row
            (:meth:`dr_qp.ControllerConfig.influence_distance`).
        on: False (``collision_avoidance=False``, an ablation): gamma is 0 and no obstacle is
            near, while the distances are still measured.
    """

    beta: float = 1000.0
    min_distance: float = 0.005
    influence: float = 0.025
    on: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "beta", as_scalar("beta", self.beta, minimum=0.0))
        object.__setattr__(self, "min_distance", as_scalar("min_distance", self.min_distance, minimum=0.0))
        object.__setattr__(self, "influence", float(self.influence))

    @classmethod
    def from_config(cls, config: ControllerConfig) -> Gamma:
        """The gamma of a controller's configuration."""
        return cls(config.beta, config.min_distance, config.influence_distance(), config.collision_avoidance)

    def __call__(self, distance: FloatArray) -> FloatArray:
        """(G,) gamma of the nearest obstacles' distances (G,) m (0 when off)."""
        gamma = gamma_of(distance, self.beta, self.min_distance)
        return gamma if self.on else np.zeros_like(gamma)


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
