"""The diminishing-rigidity Jacobian and the rigid point Jacobian.

Twists are ``[vx, vy, vz, wx, wy, wz]``: linear velocity of the gripper origin and angular
velocity, both in the world frame (m/s, rad/s).  Point vectors are stacked
``[x0, y0, z0, x1, ...]``, so a Jacobian has 3N rows and 6G columns.

For point i and gripper g, with ``d_ig`` the rest-configuration distance,

    J_ig = [ exp(-k_trans d_ig) I3  |  -exp(-k_rot d_ig) [x_i - o_g]x ]

and ``-[r]x w = w x r``: a grasped point (d = 0) moves exactly like a point of the gripper.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._validation import FloatArray, as_array, as_points, as_scalar
from .errors import InvalidInputError

__all__ = ["diminishing_rigidity_jacobian", "point_jacobian", "rigidity_weights", "skew"]


def skew(r: Any) -> FloatArray:
    """Skew matrices ``[r]x`` with ``[r]x w = r x w``: (3,) -> (3, 3), (..., 3) -> (..., 3, 3)."""
    r = np.asarray(r, dtype=np.float64)
    out = np.zeros(r.shape[:-1] + (3, 3))
    out[..., 0, 1], out[..., 0, 2] = -r[..., 2], r[..., 1]
    out[..., 1, 0], out[..., 1, 2] = r[..., 2], -r[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -r[..., 1], r[..., 0]
    return out


def rigidity_weights(distances: FloatArray, k: float) -> FloatArray:
    """``exp(-k d)`` elementwise: (N, G) distances in m, k in 1/m.

    An infinite distance (a node not connected to the gripper's nodes, geodesic distances)
    has weight 0 for every k, including k = 0 where ``exp(-0 * inf)`` would be NaN.
    """
    distances = np.asarray(distances, dtype=np.float64)
    out = np.zeros_like(distances)
    finite = np.isfinite(distances)
    out[finite] = np.exp(-k * distances[finite])
    return out


def fill_jacobian(
    out: FloatArray, points: FloatArray, gripper_positions: FloatArray, w_trans: FloatArray, w_rot: FloatArray
) -> FloatArray:
    """Write the diminishing-rigidity Jacobian into ``out`` (3N, 6G); unchecked, no node loop.

    Args:
        out: (3N, 6G) array to fill (every entry is written).
        points: (N, 3).  gripper_positions: (G, 3).
        w_trans, w_rot: (N, G) ``exp(-k_trans d)`` and ``exp(-k_rot d)``.
    """
    n, g = w_trans.shape
    j4 = out.reshape(n, 3, g, 6)
    r = points[:, None, :] - gripper_positions[None, :, :]  # (N, G, 3)
    br = w_rot[:, :, None] * r
    j4[:, 0, :, 0], j4[:, 0, :, 1], j4[:, 0, :, 2] = w_trans, 0.0, 0.0
    j4[:, 1, :, 0], j4[:, 1, :, 1], j4[:, 1, :, 2] = 0.0, w_trans, 0.0
    j4[:, 2, :, 0], j4[:, 2, :, 1], j4[:, 2, :, 2] = 0.0, 0.0, w_trans
    # -[r]x w = w x r
    j4[:, 0, :, 3], j4[:, 0, :, 4], j4[:, 0, :, 5] = 0.0, br[..., 2], -br[..., 1]
    j4[:, 1, :, 3], j4[:, 1, :, 4], j4[:, 1, :, 5] = -br[..., 2], 0.0, br[..., 0]
    j4[:, 2, :, 3], j4[:, 2, :, 4], j4[:, 2, :, 5] = br[..., 1], -br[..., 0], 0.0
    return out


def diminishing_rigidity_jacobian(
    points: Any, gripper_positions: Any, distances: Any, k_trans: float = 14.0, k_rot: float = 14.0
) -> FloatArray:
    """The diminishing-rigidity Jacobian of the paper.

    Args:
        points: (N, 3) current point positions, m.
        gripper_positions: (G, 3) current gripper origins, m.
        distances: (N, G) rest-configuration distances from each point to each gripper's
            grasped nodes, m (:func:`dr_qp.rest_distances`).
        k_trans: translational decay, 1/m (reference: 14 for cloth, 10 for rope).
        k_rot: rotational decay, 1/m (same reference values).

    Returns:
        (3N, 6G) Jacobian mapping stacked gripper twists to stacked point velocities.
    """
    x = as_points("points", points)
    o = as_points("gripper_positions", gripper_positions)
    # +inf is what rest_distances gives a node not connected to a gripper (zero influence)
    d = as_array("distances", distances, (len(x), len(o)), finite=False)
    if np.any(np.isnan(d)):
        raise InvalidInputError("distances", "non-negative distances (m), +inf allowed", "NaN entries")
    if np.any(d < 0):
        raise InvalidInputError("distances", "non-negative distances (m), +inf allowed", f"minimum {d.min()}")
    k_trans = as_scalar("k_trans", k_trans, minimum=0.0)
    k_rot = as_scalar("k_rot", k_rot, minimum=0.0)
    out = np.empty((3 * len(x), 6 * len(o)))
    return fill_jacobian(out, x, o, rigidity_weights(d, k_trans), rigidity_weights(d, k_rot))


def point_jacobian(point: Any, gripper_position: Any) -> FloatArray:
    """Jacobian of a point rigidly attached to a gripper: ``[I3 | -[p - o]x]``.

    Args:
        point: (3,) world position of the point, m.
        gripper_position: (3,) gripper origin, m.

    Returns:
        (3, 6) matrix with ``J @ [v, w] = v + w x (p - o)``.
    """
    p = as_array("point", point, (3,))
    o = as_array("gripper_position", gripper_position, (3,))
    return np.hstack([np.eye(3), -skew(p - o)])


def normal_equations(
    points: FloatArray,
    gripper_positions: FloatArray,
    w_trans: FloatArray,
    w_rot: FloatArray,
    weights: FloatArray,
    target: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """``J^T W J`` (6G, 6G) and ``J^T W b`` (6G,) without forming the (3N, 6G) Jacobian.

    The blocks follow from the structure of J (unchecked inputs; shapes as in
    :func:`fill_jacobian`, ``weights`` (N,), ``target`` (N, 3) the stacked ``b``):

    * translation-translation: ``sum_i w_i a_ig a_ih I3``;
    * translation-rotation: ``-[sum_i w_i a_ig b_ih r_ih]x``;
    * rotation-rotation: ``tr(M_gh) I3 - M_gh^T`` with ``M_gh = sum_i w_i b_ig b_ih r_ig r_ih^T``;
    * gradient: ``sum_i w_i a_ig b_i`` and ``sum_i w_i b_ig r_ig x b_i``,

    where ``a = exp(-k_trans d)``, ``b = exp(-k_rot d)`` and ``r_ig = x_i - o_g``.  Each is one
    (N x small) matrix product: O(N G^2) work and O(N G) memory.
    """
    n, g = w_trans.shape
    r = points[:, None, :] - gripper_positions[None, :, :]  # (N, G, 3)
    br = (w_rot[:, :, None] * r).reshape(n, 3 * g)  # b_ig r_ig, (N, 3G)
    wa = weights[:, None] * w_trans  # (N, G)
    wbr = weights[:, None] * br
    s0 = w_trans.T @ wa  # (G, G)
    s1 = (wa.T @ br).reshape(g, g, 3)  # sum w a_g b_h r_h
    m = (br.T @ wbr).reshape(g, 3, g, 3).transpose(0, 2, 1, 3)  # (G, G, 3, 3) M_gh
    hess = np.zeros((g, 6, g, 6))
    eye = np.eye(3)
    hess[:, :3, :, :3] = s0[:, None, :, None] * eye[None, :, None, :]
    tr = -skew(s1)  # (G, G, 3, 3) block (g, h)
    hess[:, :3, :, 3:] = tr.transpose(0, 2, 1, 3)
    hess[:, 3:, :, :3] = tr.transpose(1, 3, 0, 2)
    rr = np.trace(m, axis1=2, axis2=3)[:, :, None, None] * eye - m.transpose(0, 1, 3, 2)
    hess[:, 3:, :, 3:] = rr.transpose(0, 2, 1, 3)
    grad = np.zeros((g, 6))
    grad[:, :3] = wa.T @ target
    c = (wbr.T @ target).reshape(g, 3, 3)  # C_g[k, l] = sum w b_g r_gk b_l
    grad[:, 3] = c[:, 1, 2] - c[:, 2, 1]
    grad[:, 4] = c[:, 2, 0] - c[:, 0, 2]
    grad[:, 5] = c[:, 0, 1] - c[:, 1, 0]
    return hess.reshape(6 * g, 6 * g), grad.reshape(6 * g)
