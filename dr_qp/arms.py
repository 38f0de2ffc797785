"""The bandit's arms: the reference set of 60 models, and every arm's answer on one tick.

:func:`reference_arms` is the arm set of McConachie and Berenson's experiments; the bandits that
choose among arms, and the model that acts with the chosen one, are in :mod:`dr_qp.bandits`.
:func:`arm_answers` solves equation (1) for every arm at once (what KF-MANDB compares), with the
controller's rotation and damping rules (:mod:`dr_qp.least_squares`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ._validation import FloatArray
from .config import ControllerConfig
from .jacobian import assembly_maps
from .least_squares import Damping, damped_solve, rotation_weighted
from .models import AdaptiveJacobian, DiminishingRigidity, Model

__all__ = ["reference_arms", "arm_answers"]


def reference_arms(min_motion: float = 1e-20) -> list[Model]:
    """The reference set of 60 arms.

    Diminishing rigidity with ``k_trans, k_rot`` in {0, 4, ..., 24} /m (49 arms), then adaptive
    Jacobians with ``eta`` in {1e-10, 1e-9, ..., 1} (11 arms).

    Args:
        min_motion: the adaptive arms' ``min_motion`` (:class:`dr_qp.AdaptiveJacobian`;
            default 1e-20, the reference code's).
    """
    ks = range(0, 25, 4)
    arms: list[Model] = [DiminishingRigidity(kt, kr) for kt in ks for kr in ks]
    arms += [AdaptiveJacobian(eta=10.0**e, min_motion=min_motion) for e in range(-10, 1)]
    return arms


def arm_answers(
    models: Sequence[Model],
    points: FloatArray,
    origins: FloatArray,
    weights: FloatArray,
    target: FloatArray,
    config: ControllerConfig | None = None,
) -> FloatArray:
    """Every arm's answer to equation (1) on one tick: (A, 6G) twists, batched over the arms.

    The weighted least squares of the task ``min |W^1/2 (J q - b)|^2 + sum_g s_g l^2 |w_g|^2``
    with the controller's rules for rotation (``rotation``, ``l = rotation_length``) and damping
    (``damping_threshold``, ``damping``): :mod:`dr_qp.least_squares`; without the stretching rows
    and the speed limit; what KF-MANDB compares and what a log of the arms records.  The
    diminishing-rigidity arms share their distances and exponentials: one product over the
    points gives the normal equations of all of them (O(N G^2 K), K distinct gains), and the
    small systems are solved in one batched call.  Other models give their normal equations one
    by one.

    Args:
        models: the arms (bound to the object).
        points: (N, 3) sensed points, m.
        origins: (G, 3) gripper positions, m.
        weights: (N,) row weights.
        target: (N, 3) desired point velocities, m/s.
        config: the controller's configuration (default ``ControllerConfig()``).

    Returns:
        (A, 6G) the arms' twists ``[v, w]`` per gripper, m/s and rad/s.
    """
    cfg = ControllerConfig() if config is None else config
    g = len(origins)
    hess = np.empty((len(models), 6 * g, 6 * g))
    grad = np.empty((len(models), 6 * g))
    # exactly the library's model (a subclass may change its Jacobian): the batched path
    pairs = [
        (i, m) for i, m in enumerate(models) if isinstance(m, DiminishingRigidity) and type(m) is DiminishingRigidity
    ]
    dr = [i for i, _ in pairs]
    dr_set = set(dr)
    if pairs:
        hess[dr], grad[dr] = _dr_normal_equations([m for _, m in pairs], points, origins, weights, target)
    for i, model in enumerate(models):  # the others one by one (a batched product was no faster)
        if i not in dr_set:
            hess[i], grad[i] = model.normal_equations(points, origins, weights, target)
    # the controller's rules (dr_qp.least_squares): rotation weight, rotation mode, damping
    damping = Damping.from_config(cfg)
    if cfg.rotation == "none":  # translation-only least squares
        keep = np.add.outer(6 * np.arange(g), np.arange(3)).ravel()
        out = np.zeros_like(grad)
        out[:, keep] = damped_solve(hess[:, keep][:, :, keep], grad[:, keep], damping)
        return out
    out = damped_solve(rotation_weighted(hess, g, cfg.rotation_length), grad, damping)
    if cfg.rotation == "discard":  # the full answer, translation applied
        out.reshape(len(models), g, 6)[:, :, 3:] = 0.0
    return out


def _dr_normal_equations(
    arms: Sequence[DiminishingRigidity],
    points: FloatArray,
    origins: FloatArray,
    weights: FloatArray,
    target: FloatArray,
) -> tuple[FloatArray, FloatArray]:
    """The normal equations (D, 6G, 6G) and (D, 6G) of diminishing-rigidity arms from one product.

    The arms share their distances: the rows ``a_g`` per distinct ``k_trans``, ``b_g r_g`` per
    distinct ``k_rot`` and the target are stacked once, one weighted product over the points
    gives every gain pair's blocks, and each arm's are gathered (:func:`dr_qp.jacobian.assembly_maps`).
    """
    n, g = len(points), len(origins)
    k_t = sorted({m.k_trans for m in arms})
    k_r = sorted({m.k_rot for m in arms})
    by_t = {k: next(m for m in arms if m.k_trans == k) for k in k_t}
    by_r = {k: next(m for m in arms if m.k_rot == k) for k in k_r}
    r = np.ascontiguousarray(points.T)[None, :, :] - origins[:, :, None]  # (G, 3, N)
    rows = np.empty((len(k_t) * g + len(k_r) * 3 * g + 3, n))  # a_g per k_trans, b_g r_g per k_rot, b
    for j, k in enumerate(k_t):
        rows[j * g : (j + 1) * g] = by_t[k].w_trans.T
    base = len(k_t) * g
    for j, k in enumerate(k_r):
        np.multiply(
            r, by_r[k].w_rot.T[:, None, :], out=rows[base + 3 * g * j : base + 3 * g * (j + 1)].reshape(g, 3, n)
        )
    rows[-3:] = target.T
    nt, width = len(k_t) * g, len(rows)
    product = (rows[:-3] * weights) @ rows.T  # one product for every gain
    h_idx, h_sign, g_idx, g_sign = assembly_maps(g)
    # each arm's (4G, 4G + 3) block of the product, gathered for all arms at once
    a = np.array([k_t.index(m.k_trans) * g for m in arms])
    b = np.array([nt + k_r.index(m.k_rot) * 3 * g for m in arms])
    sel = np.concatenate([a[:, None] + np.arange(g), b[:, None] + np.arange(3 * g)], axis=1)  # (D, 4G)
    cols = np.concatenate([sel, np.broadcast_to(np.arange(width - 3, width), (len(arms), 3))], axis=1)
    flat = product[sel[:, :, None], cols[:, None, :]].reshape(len(arms), -1)
    flat = np.concatenate([flat, np.zeros((len(arms), 1))], axis=1)
    hess = (flat[:, h_idx[0]] * h_sign[0] + flat[:, h_idx[1]] * h_sign[1]).reshape(len(arms), 6 * g, 6 * g)
    grad = flat[:, g_idx[0]] * g_sign[0] + flat[:, g_idx[1]] * g_sign[1]
    return hess, grad
