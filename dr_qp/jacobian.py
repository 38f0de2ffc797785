"""The diminishing-rigidity Jacobian and the rigid point Jacobian.

Twists are ``[vx, vy, vz, wx, wy, wz]``: linear velocity of the gripper origin and angular
velocity, both in the world frame (m/s, rad/s).  Point vectors are stacked
``[x0, y0, z0, x1, ...]``, so a Jacobian has 3N rows and 6G columns.

For point i and gripper g, with ``d_ig`` the rest-configuration distance,

    J_ig = [ exp(-k_trans d_ig) I3  |  -exp(-k_rot d_ig) [x_i - o_g]x ]

and ``-[r]x w = w x r``: a grasped point (d = 0) moves exactly like a point of the gripper.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from ._validation import FloatArray, IntArray, as_array, as_points, as_scalar
from .errors import InvalidInputError

__all__ = [
    "diminishing_rigidity_jacobian",
    "point_jacobian",
    "rigidity_weights",
    "skew",
    "assembly_maps",
    "rigid_point_jacobian",
]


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
        points: (N, 3), m.
        gripper_positions: (G, 3), m.
        w_trans: (N, G) ``exp(-k_trans d)``.
        w_rot: (N, G) ``exp(-k_rot d)``.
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
    return rigid_point_jacobian(p - o)


def rigid_point_jacobian(r: FloatArray) -> FloatArray:
    """Unchecked ``[I3 | -[r]x]`` (3, 6) for the lever arm ``r = p - o`` (3,).

    The kernel of :func:`point_jacobian` and of the controller's equation (2).
    """
    rx, ry, rz = r.tolist()
    return np.array([[1.0, 0.0, 0.0, 0.0, rz, -ry], [0.0, 1.0, 0.0, -rz, 0.0, rx], [0.0, 0.0, 1.0, ry, -rx, 0.0]])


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

    where ``a = exp(-k_trans d)``, ``b = exp(-k_rot d)`` and ``r_ig = x_i - o_g``.  All of them
    are entries of one matrix product ``(A W) [A | b]^T`` with the 4G rows ``a_g`` and
    ``b_g r_g`` of A (N columns, one per point), picked and signed by a precomputed index map
    (:func:`assembly_maps`): O(N G^2) work and O(N G) memory, one pass over the points.
    """
    n, g = w_trans.shape
    m4 = 4 * g
    rows = np.empty((m4 + 3, n))  # a_g, b_g r_g (g-major), then the three rows of b
    rows[:g] = w_trans.T
    br = rows[g:m4].reshape(g, 3, n)
    np.subtract(np.ascontiguousarray(points.T)[None, :, :], gripper_positions[:, :, None], out=br)
    br *= w_rot.T[:, None, :]
    rows[m4:] = target.T
    flat = np.empty(m4 * (m4 + 3) + 1)  # the product, then a 0 that unused map slots point at
    flat[-1] = 0.0
    np.matmul(rows[:m4] * weights, rows.T, out=flat[:-1].reshape(m4, m4 + 3))
    h_idx, h_sign, g_idx, g_sign = assembly_maps(g)
    hess = flat[h_idx[0]] * h_sign[0] + flat[h_idx[1]] * h_sign[1]
    grad = flat[g_idx[0]] * g_sign[0] + flat[g_idx[1]] * g_sign[1]
    return hess.reshape(6 * g, 6 * g), grad


@lru_cache(maxsize=16)
def assembly_maps(g: int) -> tuple[IntArray, FloatArray, IntArray, FloatArray]:
    """Where each entry of ``J^T W J`` and ``J^T W b`` sits in :func:`normal_equations`' product.

    The product P (4G, 4G + 3) has rows and columns ``A(g) = g`` (``a_g``), ``R(g, k) = G + 3g + k``
    (``b_g r_gk``) and, for columns only, ``4G + l`` (component l of ``b``).  Every entry of the Hessian and
    of the gradient is a sum of at most two signed entries of P:

    * ``H[(g, k), (h, k)] = P[A(g), A(h)]`` (translation-translation, ``s0 I3``);
    * ``H[(g, k), (h, 3 + l)] = H[(h, 3 + l), (g, k)] = (-[s]x)[k, l]``, ``s_j = P[A(g), R(h, j)]``;
    * ``H[(g, 3 + k), (h, 3 + l)] = delta_kl tr(M) - M[l, k]`` with ``M[j, i] = P[R(g, j), R(h, i)]``
      (the diagonal written as the sum of the two other diagonal entries of M);
    * ``grad[(g, k)] = P[A(g), 4G + k]``, ``grad[(g, 3 + k)] = (sum_j b_g r_gj x b_j)_k``.

    Below the diagonal the map repeats the entry above it (P is symmetric only to round-off).
    Returns ``(h_idx (2, 36 G^2), h_sign, g_idx (2, 6G), g_sign)``: indices into the flattened
    product followed by one zero (index ``4G (4G + 3)``), and the signs.
    """
    width = 4 * g + 3
    zero = 4 * g * width
    size = 6 * g
    h_idx = np.full((2, size, size), zero, dtype=np.intp)
    h_sign = np.zeros((2, size, size))

    def put(term: int, row: int, col: int, p_row: int, p_col: int, sign: float) -> None:
        h_idx[term, row, col] = p_row * width + p_col
        h_sign[term, row, col] = sign

    # -[s]x = [[0, s2, -s1], [-s2, 0, s0], [s1, -s0, 0]]: (row, col, component of s, sign)
    minus_skew = ((0, 1, 2, 1.0), (0, 2, 1, -1.0), (1, 0, 2, -1.0), (1, 2, 0, 1.0), (2, 0, 1, 1.0), (2, 1, 0, -1.0))
    for a in range(g):
        for b in range(g):
            for k in range(3):
                put(0, 6 * a + k, 6 * b + k, a, b, 1.0)
            for k, c, j, sign in minus_skew:
                put(0, 6 * a + k, 6 * b + 3 + c, a, g + 3 * b + j, sign)
                put(0, 6 * b + 3 + c, 6 * a + k, a, g + 3 * b + j, sign)
            for k in range(3):
                for c in range(3):
                    if k == c:
                        j1, j2 = (j for j in range(3) if j != k)
                        put(0, 6 * a + 3 + k, 6 * b + 3 + k, g + 3 * a + j1, g + 3 * b + j1, 1.0)
                        put(1, 6 * a + 3 + k, 6 * b + 3 + k, g + 3 * a + j2, g + 3 * b + j2, 1.0)
                    else:
                        put(0, 6 * a + 3 + k, 6 * b + 3 + c, g + 3 * a + c, g + 3 * b + k, -1.0)
    # the lower triangle repeats the upper one: the Hessian is exactly symmetric, so that solvers
    # reading either triangle (eigh the lower, osqp the upper) see the same matrix
    lower = np.tril_indices(size, -1)
    for term in range(2):
        h_idx[term][lower] = h_idx[term].T[lower]
        h_sign[term][lower] = h_sign[term].T[lower]
    g_idx = np.full((2, size), zero, dtype=np.intp)
    g_sign = np.zeros((2, size))
    for a in range(g):
        for k in range(3):
            g_idx[0, 6 * a + k] = a * width + 4 * g + k
            g_sign[0, 6 * a + k] = 1.0
        for k, (i, j) in enumerate(((1, 2), (2, 0), (0, 1))):  # (r x b)_k = r_i b_j - r_j b_i
            g_idx[:, 6 * a + 3 + k] = ((g + 3 * a + i) * width + 4 * g + j, (g + 3 * a + j) * width + 4 * g + i)
            g_sign[:, 6 * a + 3 + k] = (1.0, -1.0)
    for arr in (h_idx, h_sign, g_idx, g_sign):
        arr.flags.writeable = False
    return h_idx.reshape(2, -1), h_sign.reshape(2, -1), g_idx, g_sign
