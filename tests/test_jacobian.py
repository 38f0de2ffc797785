"""The diminishing-rigidity Jacobian, its normal equations, and pinv mode's equation (1)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import dr_qp
from dr_qp.jacobian import normal_equations

from .conftest import make_grid, poses_at


def _cloth(seed=0, rows=7, cols=8, noise=0.003):
    rng = np.random.default_rng(seed)
    rest = make_grid(rows, cols)
    nodes = [[0, 1], [cols - 1], [rows * cols - 1, rows * cols - 2]]
    points = rest + rng.normal(0.0, noise, rest.shape)
    origins = np.array([points[a].mean(axis=0) + [0.0, 0.0, 0.01] for a in nodes])
    return rng, rest, nodes, points, origins


def test_skew_is_the_cross_product():
    rng = np.random.default_rng(1)
    r, w = rng.normal(size=(2, 3))
    np.testing.assert_allclose(dr_qp.skew(r) @ w, np.cross(r, w), atol=1e-15)
    np.testing.assert_allclose(dr_qp.skew(r).T, -dr_qp.skew(r))


def test_point_jacobian_is_a_rigid_body_point():
    rng = np.random.default_rng(2)
    p, o, v, w = rng.normal(size=(4, 3))
    jp = dr_qp.point_jacobian(p, o)
    assert jp.shape == (3, 6)
    np.testing.assert_allclose(jp @ np.concatenate([v, w]), v + np.cross(w, p - o), atol=1e-14)


def test_grasped_node_moves_like_a_point_of_its_gripper():
    rng, rest, nodes, points, origins = _cloth()
    d = dr_qp.rest_distances(rest, nodes)
    jac = dr_qp.diminishing_rigidity_jacobian(points, origins, d, 14.0, 14.0)
    assert jac.shape == (3 * len(rest), 6 * len(nodes))
    for g, grasped in enumerate(nodes):
        assert np.all(d[grasped, g] == 0.0)
        q = rng.normal(size=6)
        for i in grasped:
            block = jac[3 * i : 3 * i + 3, 6 * g : 6 * g + 6]
            np.testing.assert_allclose(block @ q, q[:3] + np.cross(q[3:], points[i] - origins[g]), atol=1e-14)


def test_large_k_moves_only_grasped_nodes():
    rng, rest, nodes, points, origins = _cloth()
    d = dr_qp.rest_distances(rest, nodes)
    jac = dr_qp.diminishing_rigidity_jacobian(points, origins, d, 1e4, 1e4)
    q = rng.normal(size=6 * len(nodes))
    moved = np.linalg.norm((jac @ q).reshape(-1, 3), axis=1)
    grasped = np.unique(np.concatenate(nodes))
    free = np.setdiff1d(np.arange(len(rest)), grasped)
    assert np.all(moved[grasped] > 1e-3)
    assert np.all(moved[free] == 0.0)  # exp(-1e4 * 0.05) underflows to 0


def test_pure_translation_moves_each_node_by_its_weight():
    rng, rest, nodes, points, origins = _cloth()
    d = dr_qp.rest_distances(rest, nodes)
    k = 14.0
    jac = dr_qp.diminishing_rigidity_jacobian(points, origins, d, k, k)
    for g in range(len(nodes)):
        v = rng.normal(size=3)
        q = np.zeros(6 * len(nodes))
        q[6 * g : 6 * g + 3] = v
        expected = np.exp(-k * d[:, g])[:, None] * v
        np.testing.assert_allclose((jac @ q).reshape(-1, 3), expected, atol=1e-15)


def test_rotation_columns_decay_with_k_rot_and_translation_with_k_trans():
    rng, rest, nodes, points, origins = _cloth()
    d = dr_qp.rest_distances(rest, nodes)
    jac = dr_qp.diminishing_rigidity_jacobian(points, origins, d, 10.0, 30.0).reshape(len(rest), 3, len(nodes), 6)
    np.testing.assert_allclose(jac[:, 0, :, 0], np.exp(-10.0 * d))
    lever = points[:, None, :] - origins[None, :, :]
    w = rng.normal(size=3)
    rot = np.einsum("nkgc,c->ngk", jac[..., 3:], w)
    np.testing.assert_allclose(rot, np.exp(-30.0 * d)[..., None] * np.cross(w, lever), atol=1e-15)


def test_finite_differences_of_a_rigid_motion_match_the_grasped_rows():
    """Move a gripper (and the nodes it holds, rigidly) along v, w; compare central differences."""
    rng, rest, nodes, points, origins = _cloth()
    d = dr_qp.rest_distances(rest, nodes)
    jac = dr_qp.diminishing_rigidity_jacobian(points, origins, d)
    h = 1e-5
    for g, grasped in enumerate(nodes):
        v, w = rng.normal(size=3), rng.normal(size=3)

        def moved(t, grasped=grasped, g=g, v=v, w=w):
            # the body rotates about its origin o and the origin translates: x(t) = o + v t + R(w t)(x - o)
            return origins[g] + v * t + Rotation.from_rotvec(w * t).apply(points[grasped] - origins[g])

        numeric = (moved(h) - moved(-h)) / (2 * h)
        q = np.zeros(6 * len(nodes))
        q[6 * g : 6 * g + 6] = np.concatenate([v, w])
        predicted = (jac @ q).reshape(-1, 3)[grasped]
        np.testing.assert_allclose(predicted, numeric, atol=1e-9)


def test_controller_jacobian_is_the_library_function():
    _, rest, nodes, points, origins = _cloth()
    ctrl = dr_qp.Controller(rest, nodes, k_trans=9.0, k_rot=17.0)
    expected = dr_qp.diminishing_rigidity_jacobian(points, origins, ctrl.distances, 9.0, 17.0)
    np.testing.assert_array_equal(ctrl.jacobian(points, poses_at(origins)), expected)


def _explicit_normal_equations(points, origins, distances, k_trans, k_rot, weights, target):
    jac = dr_qp.diminishing_rigidity_jacobian(points, origins, distances, k_trans, k_rot)
    w3 = np.repeat(weights, 3)
    return jac.T @ (w3[:, None] * jac), jac.T @ (w3 * target.ravel())


def test_normal_equations_equal_the_explicit_products():
    rng, rest, nodes, points, origins = _cloth()
    d = dr_qp.rest_distances(rest, nodes)
    weights = rng.uniform(0, 1, len(rest))
    target = rng.normal(size=(len(rest), 3))
    hess, grad = normal_equations(points, origins, np.exp(-14 * d), np.exp(-11 * d), weights, target)
    h_ref, g_ref = _explicit_normal_equations(points, origins, d, 14.0, 11.0, weights, target)
    np.testing.assert_allclose(hess, h_ref, rtol=1e-12, atol=1e-14 * np.abs(h_ref).max())
    np.testing.assert_allclose(grad, g_ref, rtol=1e-12, atol=1e-14 * np.abs(g_ref).max())


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(2, 30),
    g=st.integers(1, 4),
    k_trans=st.floats(0.0, 50.0),
    k_rot=st.floats(0.0, 50.0),
)
def test_normal_equations_property(seed, n, g, k_trans, k_rot):
    rng = np.random.default_rng(seed)
    points = rng.uniform(-0.5, 0.5, (n, 3))
    origins = rng.uniform(-0.5, 0.5, (g, 3))
    d = rng.uniform(0.0, 0.5, (n, g))
    weights = rng.uniform(0.0, 2.0, n) * (rng.random(n) < 0.8)
    target = rng.normal(size=(n, 3))
    hess, grad = normal_equations(points, origins, np.exp(-k_trans * d), np.exp(-k_rot * d), weights, target)
    h_ref, g_ref = _explicit_normal_equations(points, origins, d, k_trans, k_rot, weights, target)
    scale_h = max(np.abs(h_ref).max(), 1e-300)
    scale_g = max(np.abs(g_ref).max(), 1e-300)
    np.testing.assert_allclose(hess, h_ref, rtol=0, atol=1e-12 * scale_h)
    np.testing.assert_allclose(grad, g_ref, rtol=0, atol=1e-12 * scale_g)
    np.testing.assert_allclose(hess, hess.T, rtol=0, atol=1e-13 * scale_h)


@pytest.mark.parametrize("stretched", [False, True], ids=["relaxed", "stretched"])
def test_pinv_mode_is_the_weighted_pseudo_inverse(stretched):
    """The paper preset: qdot = (W^1/2 J)^+ W^1/2 (Pdot + Pdot_s), with tiny velocities so that
    the clamp is idle.
    """
    rng, rest, nodes, points, origins = _cloth(seed=3, noise=0.0003)
    if stretched:
        points = points * [1.15, 1.0, 1.0]  # x edges 15 % long: the stretching term acts
        origins = np.array([points[a].mean(axis=0) + [0.0, 0.0, 0.01] for a in nodes])
    ctrl = dr_qp.Controller(rest, nodes, config=dr_qp.ControllerConfig.paper())
    velocity = rng.normal(0.0, 1e-3, points.shape)
    weights = rng.uniform(0.1, 1.0, len(rest))
    cmd = ctrl.step(points, poses_at(origins), velocity, weights)
    assert not cmd.damped and not cmd.clamped.any() and np.all(cmd.gamma == 0)

    correction = dr_qp.stretching_correction(points, ctrl.pairs, ctrl.rest_lengths, 1.1)
    assert np.any(correction != 0) == stretched
    b = (velocity + correction).ravel()
    jac = dr_qp.diminishing_rigidity_jacobian(points, origins, ctrl.distances)
    sw = np.sqrt(np.repeat(weights, 3))
    assert np.linalg.cond(sw[:, None] * jac) < 1e4  # well conditioned
    expected = np.linalg.pinv(sw[:, None] * jac) @ (sw * b)
    np.testing.assert_allclose(cmd.twists.ravel(), expected, rtol=0, atol=1e-9 * np.abs(expected).max())
    if stretched:  # the stretching term changes the answer well beyond that tolerance
        without = np.linalg.pinv(sw[:, None] * jac) @ (sw * velocity.ravel())
        assert np.abs(without - expected).max() > 0.01 * np.abs(expected).max()


def test_unweighted_pinv_mode_is_the_papers_formula():
    rng, rest, nodes, points, origins = _cloth(seed=4, noise=0.001)
    ctrl = dr_qp.Controller(rest, nodes, config=dr_qp.ControllerConfig.paper())
    velocity = rng.normal(0.0, 1e-3, points.shape)
    cmd = ctrl.step(points, poses_at(origins), velocity)
    jac = ctrl.jacobian(points, poses_at(origins))
    expected = np.linalg.pinv(jac) @ velocity.ravel()
    np.testing.assert_allclose(cmd.twists.ravel(), expected, rtol=0, atol=1e-9 * np.abs(expected).max())


@pytest.mark.parametrize("stretched", [False, True], ids=["relaxed", "stretched"])
def test_default_pinv_mode_is_the_regularised_least_squares(stretched):
    """The defaults: min |W^1/2 (J q - r Pdot)|^2 + omega |R q - a|^2 + sum_g s_g l^2 |w_g|^2, with
    r_i = sum_g exp(-k d_ig) each point's rigidity, the rate rows R = u^T (J_j - J_i) and
    rates a = -gain (r - 1.1 l) of the pairs over the trigger, omega = 100 sum(w), and s_g the mean
    translation diagonal of gripper g's normal equations; the rows' curvature adds
    omega (-a) (3 T / r) M^T P M per pair (M = J_j - J_i, P = I - u u^T).
    """
    rng, rest, nodes, points, origins = _cloth(seed=3, noise=0.0003)
    if stretched:
        points = points * [1.15, 1.0, 1.0]
        origins = np.array([points[a].mean(axis=0) + [0.0, 0.0, 0.01] for a in nodes])
    ctrl = dr_qp.Controller(rest, nodes, stretching_gain=0.1)  # 1/s: slow enough that the clamp is idle
    cfg = ctrl.config
    velocity = rng.normal(0.0, 1e-3, points.shape)
    weights = rng.uniform(0.1, 1.0, len(rest))
    cmd = ctrl.step(points, poses_at(origins), velocity, weights)
    assert not cmd.damped and not cmd.clamped.any()
    jac = dr_qp.diminishing_rigidity_jacobian(points, origins, ctrl.distances)
    big_w = np.repeat(weights, 3)
    hess = jac.T @ (big_w[:, None] * jac)
    rigidity = np.exp(-cfg.k_trans * ctrl.distances).sum(axis=1)
    grad = jac.T @ (big_w * (rigidity[:, None] * velocity).ravel())
    ratio = dr_qp.stretch_ratios(points, ctrl.pairs, ctrl.rest_lengths)
    hit = np.flatnonzero(ratio > cfg.stretching_threshold)
    assert (hit.size > 0) == stretched and cmd.stretched_pairs == hit.size
    if stretched:
        rows = dr_qp.separation_rows(points, origins, ctrl.distances, ctrl.pairs[hit])
        lengths = ratio[hit] * ctrl.rest_lengths[hit]
        rates = dr_qp.stretching_rates(lengths, ctrl.rest_lengths[hit], cfg.stretching_threshold, cfg.stretching_gain)
        omega = cfg.stretching_weight * weights.sum()
        hess, grad = hess + omega * rows.T @ rows, grad + omega * rows.T @ rates
        # the rows' curvature: moving across a pair lengthens it by T |P M q|^2 / (2 r) over a tick
        for p, (i, j) in enumerate(ctrl.pairs[hit]):
            m = jac[3 * j : 3 * j + 3] - jac[3 * i : 3 * i + 3]
            u = (points[j] - points[i]) / lengths[p]
            across = m - np.outer(u, u @ m)
            scale = -rates[p] * cfg.control_period * 3.0 / lengths[p]  # a third of the offset per tick
            hess = hess + omega * scale * across.T @ across
    s_g = np.diagonal(hess).reshape(-1, 6)[:, :3].mean(axis=1)
    reg = np.concatenate([np.r_[0.0, 0.0, 0.0, [cfg.rotation_length**2 * s] * 3] for s in s_g])
    expected = np.linalg.solve(hess + np.diag(reg), grad)
    np.testing.assert_allclose(cmd.twists.ravel(), expected, rtol=0, atol=1e-9 * np.abs(expected).max())
    # and it is not the paper's answer: the rotation weight shrinks the angular velocities
    paper = dr_qp.Controller(rest, nodes, config=dr_qp.ControllerConfig.paper())
    paper_twists = paper.step(points, poses_at(origins), velocity, weights).twists
    assert np.abs(cmd.twists[:, 3:]).max() < 0.5 * np.abs(paper_twists[:, 3:]).max()


@pytest.mark.parametrize("mode", ["pinv", "qp"])
def test_speed_clamp_caps_the_weighted_twist_norm(mode):
    """The reference's clamp (the paper preset): point speeds of 5 m/s, every twist is scaled (not
    cut) to |[v, w/20]| = max_speed.
    """
    rng, rest, nodes, points, origins = _cloth(seed=5, noise=0.001)
    velocity = rng.normal(0.0, 5.0, points.shape)
    poses = poses_at(origins)
    paper = dr_qp.ControllerConfig.paper()
    free = dr_qp.Controller(rest, nodes, mode=mode, config=paper, max_speed=1e6).step(points, poses, velocity)
    for max_speed in (0.2, 0.05):
        cmd = dr_qp.Controller(rest, nodes, mode=mode, config=paper, max_speed=max_speed).step(points, poses, velocity)
        norm = np.hypot(np.linalg.norm(cmd.twists[:, :3], axis=1), np.linalg.norm(cmd.twists[:, 3:], axis=1) / 20.0)
        free_norm = np.hypot(
            np.linalg.norm(free.twists[:, :3], axis=1), np.linalg.norm(free.twists[:, 3:], axis=1) / 20.0
        )
        assert np.all(free_norm > max_speed) and cmd.clamped.all()
        np.testing.assert_allclose(norm, max_speed, rtol=1e-12)
        # the clamp comes after the solve: it scales the unclamped answer
        np.testing.assert_allclose(cmd.twists, free.twists * (max_speed / free_norm)[:, None], rtol=1e-5, atol=1e-12)


@pytest.mark.parametrize("mode", ["pinv", "qp"])
def test_speed_limited_least_squares_beats_the_clamp(mode):
    """The default: equation (1) solved within each gripper's speed ball |[v, c w]| <= max_speed,
    c = rotation_length = 0.5 m/rad.  Every twist ends on its ball, and the regularised residual
    is smaller than that of the clamped answer scaled into the same ball; with a slow request both
    are the unlimited answer.
    """
    rng, rest, nodes, points, origins = _cloth(seed=5, noise=0.001)
    velocity = rng.normal(0.0, 5.0, points.shape)
    poses = poses_at(origins)
    weights = rng.uniform(0.1, 1.0, len(rest))
    jac = dr_qp.diminishing_rigidity_jacobian(points, origins, dr_qp.rest_distances(rest, nodes))
    sw = np.sqrt(np.repeat(weights, 3))

    def residual(twists):  # the regularised least-squares objective both answers minimise
        cfg = dr_qp.ControllerConfig()
        h = jac.T @ (sw[:, None] ** 2 * jac)
        s_g = np.diagonal(h).reshape(-1, 6)[:, :3].mean(axis=1)
        reg = np.concatenate([[0.0] * 3 + [cfg.rotation_length**2 * s] * 3 for s in s_g])
        q = twists.ravel()
        return float(np.sum((sw * (jac @ q - velocity.ravel())) ** 2) + q @ (reg * q))

    solver = "quadprog" if mode == "qp" else None
    for max_speed in (0.2, 0.05):
        limited = dr_qp.Controller(rest, nodes, mode=mode, solver=solver, max_speed=max_speed)
        clamped = dr_qp.Controller(rest, nodes, mode=mode, solver=solver, max_speed=max_speed, speed_limit="clamp")
        a = limited.step(points, poses, velocity, weights)
        b = clamped.step(points, poses, velocity, weights)

        def norm(t):  # noqa: B023 - the ball of the speed-limited least squares
            return np.hypot(np.linalg.norm(t[:, :3], axis=1), 0.5 * np.linalg.norm(t[:, 3:], axis=1))

        assert a.clamped.all() and b.clamped.all()
        np.testing.assert_allclose(norm(a.twists), max_speed, rtol=1e-9)
        inside = b.twists * np.minimum(1.0, max_speed / norm(b.twists))[:, None]
        assert residual(a.twists) < residual(inside)
    slow = 1e-4 * velocity
    a = dr_qp.Controller(rest, nodes).step(points, poses, slow, weights)
    b = dr_qp.Controller(rest, nodes, speed_limit="clamp").step(points, poses, slow, weights)
    assert not a.clamped.any() and np.array_equal(a.twists, b.twists)


def test_speed_clamp_leaves_slow_twists_alone():
    rng, rest, nodes, points, origins = _cloth(seed=6, noise=0.001)
    velocity = rng.normal(0.0, 1e-3, points.shape)
    poses = poses_at(origins)
    a = dr_qp.Controller(rest, nodes).step(points, poses, velocity)
    b = dr_qp.Controller(rest, nodes, max_speed=1e6).step(points, poses, velocity)
    assert not a.clamped.any()
    np.testing.assert_array_equal(a.twists, b.twists)
