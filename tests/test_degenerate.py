"""Degenerate ticks: no target at all, and rank-deficient Jacobians."""

from __future__ import annotations

import numpy as np
import pytest

import dr_qp

from .conftest import make_grid, poses_at

SOLVERS = dr_qp.available_solvers()
MODES = [("pinv", None, "paper")] + [
    ("qp", s, f) for f in ("paper", "constrained") for s in SOLVERS
]  # (mode, solver, formulation)
MODE_IDS = ["pinv"] + [f"{f}-{s}" for f in ("paper", "constrained") for s in SOLVERS]


def _weighted_speed(twists, rotation_weight=1.0 / 20.0):
    return np.hypot(np.linalg.norm(twists[:, :3], axis=1), rotation_weight * np.linalg.norm(twists[:, 3:], axis=1))


@pytest.fixture(scope="module")
def cloth():
    rest = make_grid(6, 6)
    rng = np.random.default_rng(0)
    points = rest + rng.normal(0.0, 0.0005, rest.shape)  # no pair over the 1.1 stretch limit
    velocity = rng.normal(0.0, 0.05, rest.shape)
    return rest, points, velocity


@pytest.mark.parametrize("mode, solver, formulation", MODES, ids=MODE_IDS)
def test_no_target_gives_zero_twists(cloth, mode, solver, formulation):
    rest, points, velocity = cloth
    nodes = [[0, 1], [35]]
    poses = poses_at(points[[0, 35]] + [0.0, 0.0, 0.005])
    ctrl = dr_qp.Controller(rest, nodes, mode=mode, solver=solver, formulation=formulation)
    cmd = ctrl.step(points, poses, velocity, weights=np.zeros(36))
    assert cmd.twists.shape == (2, 6) and cmd.n_rows == 0
    tol = 0.0 if formulation == "paper" else 1e-9  # the constrained QP solves min |x|^2 / 2
    assert np.abs(cmd.twists).max() <= tol
    assert not cmd.fallback_used


# Largest |twist| (m/s, rad/s) the constrained QP returns with no target on a cloth stretched
# 20 % along x: min |x|^2 / 2 under 30 stretching rows "u^T (J_j - J_i) x <= 0", all of them
# active at x = 0.  Interior-point solvers converge slowly at such a degenerate optimum.
# Measured: daqp, quadprog, osqp, proxqp exactly 0; clarabel 3.5e-6; piqp 3.4e-5.
DEGENERATE_TOL = {"clarabel": 3e-5, "piqp": 3e-4, "daqp": 1e-9, "quadprog": 1e-9, "osqp": 1e-9, "proxqp": 1e-9}


@pytest.mark.parametrize("mode, solver, formulation", MODES, ids=MODE_IDS)
def test_no_target_on_a_stretched_cloth_gives_zero_twists_with_the_papers_term(cloth, mode, solver, formulation):
    """The paper's stretching term lives in the task's rows and is weighted out with them; the
    constrained QP has stretching rows, which hold at q = 0 (the preset's rows ask for no more).
    """
    rest, points, velocity = cloth
    points = points * [1.2, 1.0, 1.0]
    nodes = [[0, 1], [35]]
    poses = poses_at(points[[0, 35]] + [0.0, 0.0, 0.005])
    config = dr_qp.ControllerConfig.paper(stretch_limit=1.3)
    ctrl = dr_qp.Controller(rest, nodes, mode=mode, solver=solver, formulation=formulation, config=config)
    cmd = ctrl.step(points, poses, velocity, weights=np.zeros(36))
    if formulation == "paper":
        assert np.abs(cmd.twists).max() == 0.0
    else:
        assert cmd.n_rows == 30  # the x edges
        worst = float(np.abs(cmd.twists).max())
        assert worst <= DEGENERATE_TOL[solver], f"{solver}: largest twist {worst:.3g}"
    assert not cmd.fallback_used


@pytest.mark.parametrize("mode, solver, formulation", MODES, ids=MODE_IDS)
def test_no_target_on_a_stretched_cloth_the_grippers_give_way(cloth, mode, solver, formulation):
    """The defaults' stretching rows have a weight of their own: with every task weight 0 the
    grippers still move so that the over-stretched pairs shorten (as the model predicts it).
    """
    rest, points, velocity = cloth
    points = points * [1.2, 1.0, 1.0]
    nodes = [[0, 1], [35]]
    poses = poses_at(points[[0, 35]] + [0.0, 0.0, 0.005])
    ctrl = dr_qp.Controller(rest, nodes, mode=mode, solver=solver, formulation=formulation)
    cmd = ctrl.step(points, poses, velocity, weights=np.zeros(36))
    assert cmd.stretched_pairs == 30 and not cmd.fallback_used
    ratio = dr_qp.stretch_ratios(points, ctrl.pairs, ctrl.rest_lengths)
    hit = ctrl.pairs[ratio > 1.1]
    rates = dr_qp.separation_rows(points, poses[:, :3], ctrl.distances, hit) @ cmd.twists.ravel()
    assert np.abs(cmd.twists).max() > 1e-3
    assert rates.sum() < -1e-3 and rates.max() <= 1e-6 * np.abs(rates).max()


@pytest.mark.parametrize("mode, solver, formulation", MODES, ids=MODE_IDS)
def test_grippers_far_from_every_weighted_node_give_a_bounded_answer(cloth, mode, solver, formulation):
    """k = 1e4: exp(-1e4 * 0.05 m) underflows, the weighted rows of J vanish exactly."""
    rest, points, velocity = cloth
    nodes = [[0, 1], [35]]
    poses = poses_at(points[[0, 35]] + [0.0, 0.0, 0.005])
    weights = np.ones(36)
    weights[[0, 1, 35]] = 0.0  # the grasped nodes carry no target
    ctrl = dr_qp.Controller(rest, nodes, mode=mode, solver=solver, formulation=formulation, k_trans=1e4, k_rot=1e4)
    cmd = ctrl.step(points, poses, velocity, weights)
    assert np.all(np.isfinite(cmd.twists))
    assert np.abs(cmd.twists).max() <= 1e-9  # nothing can be moved: stay
    assert not cmd.fallback_used


def _unreachable_cases():
    for k in (100.0, 1e3):
        for (mode, solver, formulation), name in zip(MODES, MODE_IDS):
            yield pytest.param(k, mode, solver, formulation, id=f"k{k:g}-{name}")


@pytest.mark.parametrize("k, mode, solver, formulation", list(_unreachable_cases()))
def test_nearly_unreachable_targets_are_clamped(cloth, k, mode, solver, formulation):
    """The weighted nodes move by exp(-k 0.05 m) or less per unit twist, so equation (1) asks for
    very fast twists; the command must stay finite and within the speed limit.
    """
    rest, points, velocity = cloth
    nodes = [[0, 1], [35]]
    poses = poses_at(points[[0, 35]] + [0.0, 0.0, 0.005])
    weights = np.ones(36)
    weights[[0, 1, 35]] = 0.0
    config = dr_qp.ControllerConfig.paper(k_trans=k, k_rot=k)
    ctrl = dr_qp.Controller(rest, nodes, mode=mode, solver=solver, formulation=formulation, config=config)
    cmd = ctrl.step(points, poses, velocity, weights)
    assert np.all(np.isfinite(cmd.twists))
    assert np.all(_weighted_speed(cmd.twists) <= 0.2 * (1 + 1e-12))
    if formulation == "paper":
        assert cmd.clamped.all()  # the unclamped answer is far above 0.2 m/s
    # damping is on exactly when sigma_min / sigma_max of W^1/2 J is below 1e-4
    sv = np.linalg.svd(np.repeat(np.sqrt(weights), 3)[:, None] * ctrl.jacobian(points, poses), compute_uv=False)
    assert cmd.damped == (sv[-1] / sv[0] < 1e-4)


# Largest |twist_qp - twist_pinv| (m/s, rad/s) at k = 200, 300, 1e3 on this cloth, where the
# unclamped answer of equation (1) is 10 to 1e20 m/s (paper preset).  The least-squares QP's
# variable is the twist over the closed-form answer's size, Jacobi-scaled (dr_qp.scaling), so
# its +-1e4 box never binds.  Measured, paper formulation: 2e-11 to 5e-11 for clarabel, daqp,
# osqp, piqp, quadprog, 2.4e-6 for proxqp.  Constrained formulation (centred on the clamped
# answer, no row binds; the same rule, capped at the speed box): 3e-12 for daqp, osqp, quadprog;
# at k = 200 1.5e-7 clarabel, 9.4e-6 piqp, 6.3e-6 proxqp (rad/s, on rotations of 2.7 rad/s;
# before the cap, scaled by its largest diagonal entry only: 3.8e-5, 2.1e-4, 9.4e-4).  The
# interior-point solvers stop at residuals of ~1e-10 on a Hessian whose smallest eigenvalue is
# 1e-7 of its largest (a one-node gripper's rotation), so their error lies along that weakly
# determined rotation; the tolerances leave 5x for other builds.  With the defaults (rotation
# weighted) every solver is within 1.5e-7.
BIG_ANSWER_TOL = {
    "paper": {"proxqp": 2e-5},  # the others 5e-10
    "constrained": {"clarabel": 1e-6, "piqp": 5e-5, "proxqp": 5e-5},  # the others 5e-10
}


@pytest.mark.parametrize("preset", ["paper", "defaults"])
@pytest.mark.parametrize("k", [200.0, 300.0, 1e3], ids=lambda k: f"k{k:g}")
@pytest.mark.parametrize("formulation", FORMULATIONS := ("paper", "constrained"))
@pytest.mark.parametrize("solver", SOLVERS)
def test_the_qp_returns_pinvs_clamped_twist_for_any_size_of_answer(cloth, preset, k, formulation, solver):
    """Equation (1)'s answer is ~1e20 m/s at k = 1e3: the QP still returns pinv's clamped twist
    (before: the +-1e4 box bound, and osqp returned a box corner, +-0.115 in every component).
    """
    rest, points, velocity = cloth
    nodes = [[0, 1], [35]]
    poses = poses_at(points[[0, 35]] + [0.0, 0.0, 0.005])
    weights = np.ones(36)
    weights[[0, 1, 35]] = 0.0
    config = dr_qp.ControllerConfig.paper(k_trans=k, k_rot=k) if preset == "paper" else None
    # the defaults with the desired velocities as given: rigidity scaling would shrink the far
    # points' velocities by exp(-k d) and with them the answer this test is about
    params = {} if preset == "paper" else {"k_trans": k, "k_rot": k, "task_scaling": "none"}
    pinv = dr_qp.Controller(rest, nodes, mode="pinv", config=config, **params)
    expected = pinv.step(points, poses, velocity, weights)
    ctrl = dr_qp.Controller(rest, nodes, mode="qp", solver=solver, formulation=formulation, config=config, **params)
    cmd = ctrl.step(points, poses, velocity, weights)
    assert not cmd.fallback_used and expected.clamped.all()  # the answer is far above the limit
    tol = BIG_ANSWER_TOL[formulation].get(solver, 5e-10) if preset == "paper" else 1.5e-6
    diff = float(np.abs(cmd.twists - expected.twists).max())
    assert diff <= tol, f"{solver} {formulation} k={k:g}: twist differs from pinv by {diff:.3g}"
    if formulation == "paper":  # the box is never active: the answer is inside it by far
        y = cmd.problems["least_squares"]
        assert np.abs(np.linalg.solve(_dense(y.P), -y.q)).max() < 1e2


def _dense(m):
    return m.toarray() if hasattr(m, "toarray") else np.asarray(m)


@pytest.mark.parametrize("mode, solver, formulation", MODES, ids=MODE_IDS)
def test_two_grippers_at_the_same_place_holding_the_same_nodes(cloth, mode, solver, formulation):
    """Identical columns: J^T W J is singular, damping switches on, the answer is split evenly
    (the paper preset, whose Tikhonov answer is checked against the explicit Jacobian).
    """
    rest, points, velocity = cloth
    velocity = 0.01 * velocity  # slow: the clamp does not act
    nodes = [[0, 1], [0, 1], [35]]
    poses = poses_at(points[[0, 0, 35]] + [0.0, 0.0, 0.005])
    config = dr_qp.ControllerConfig.paper()
    ctrl = dr_qp.Controller(rest, nodes, mode=mode, solver=solver, formulation=formulation, config=config)
    cmd = ctrl.step(points, poses, velocity)
    assert cmd.max_stretch_ratio < 1.1 and cmd.active_rows == ()
    assert cmd.damped
    assert np.all(np.isfinite(cmd.twists)) and not cmd.clamped.any()
    assert np.all(_weighted_speed(cmd.twists) <= 0.2)
    np.testing.assert_allclose(cmd.twists[0], cmd.twists[1], rtol=0, atol=1e-9)
    # Tikhonov: (J^T J + (1e-3 sigma_max)^2 I)^-1 J^T b, from the explicit Jacobian
    jac = ctrl.jacobian(points, poses)
    correction = dr_qp.stretching_correction(points, ctrl.pairs, ctrl.rest_lengths, 1.1)
    b = (velocity + correction).ravel()
    sigma_max = np.linalg.svd(jac, compute_uv=False)[0]
    expected = np.linalg.solve(jac.T @ jac + (1e-3 * sigma_max) ** 2 * np.eye(18), jac.T @ b)
    tol = 1e-12 if mode == "pinv" else 1e-5
    np.testing.assert_allclose(cmd.twists.ravel(), expected, rtol=0, atol=tol * max(1.0, np.abs(expected).max()))


def test_damping_stays_off_for_a_well_conditioned_jacobian(cloth):
    rest, points, velocity = cloth
    nodes = [[0, 1], [5], [35]]
    poses = poses_at(points[[0, 5, 35]] + [0.0, 0.0, 0.005])
    cmd = dr_qp.Controller(rest, nodes).step(points, poses, 0.01 * velocity)
    assert not cmd.damped
    # and only just: grippers 1 mm apart are still exact, coincident ones are damped
    near = poses.copy()
    near[1, :3] = near[0, :3] + [0.001, 0.0, 0.0]
    cmd = dr_qp.Controller(rest, [[0, 1], [0, 1], [35]]).step(points, near, 0.01 * velocity)
    sv = np.linalg.svd(dr_qp.Controller(rest, [[0, 1], [0, 1], [35]]).jacobian(points, near), compute_uv=False)
    assert cmd.damped == (sv[-1] / sv[0] < 1e-4)
