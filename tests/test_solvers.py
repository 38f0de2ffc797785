"""Every installed QP solver against pinv mode, and the constrained QP's rows at its answer.

The instances are seeded random small cloths (conftest.random_instance): 6x6 to 10x10 grids,
2-3 grippers grasping 1-3 nodes each, random weights and point velocities, optionally a sphere
just above one gripper so that gamma > 0 and equation (2)'s projection QP runs too.
"""

from __future__ import annotations

import fcl
import numpy as np
import pytest
import qpsolvers

import dr_qp

from .conftest import random_instance

SOLVERS = dr_qp.available_solvers()
SEEDS = range(10)

# Largest |twist_qp - twist_pinv| (any component, m/s or rad/s) each solver may leave, in the
# paper formulation and in the constrained one when no row binds.  Measured on SEEDS (with and
# without obstacle) at dr_qp's default SOLVER_TOLERANCES:
#   paper:        clarabel, daqp, piqp, quadprog 2.9e-9; proxqp 3.8e-8; osqp 7.1e-7
#   constrained:  daqp, quadprog 7.5e-10; clarabel 2.8e-9; piqp 2.8e-8; proxqp 1.1e-7; osqp 2.4e-7
# Each tolerance is 7x to 40x the worst of the two, and none is above 1e-5.  The largest errors
# are in angular velocities of grippers holding a single node (weakly determined rotation).
# Over 400 other seeds the worst seen was 8e-8 for the exact solvers (the 1e-12 relative
# qp_regularization on ill-conditioned columns), 5e-6 for proxqp and 1.6e-5 for osqp (constrained,
# seed 24): osqp and proxqp stop at absolute residuals of about 1e-9 on a problem whose gradient is
# O(1e-4), so their error relative to the answer is about 1e-5.
TWIST_TOL = {
    "clarabel": 1e-7,
    "daqp": 1e-7,
    "quadprog": 1e-7,
    "piqp": 5e-7,
    "proxqp": 5e-6,
    "osqp": 5e-6,
}

# Largest violation (m/s, rad/s for angular bounds) of a constrained-QP row or speed bound at
# the solution, in the rows' own (unnormalised) units.  Measured on SEEDS: quadprog 3e-17,
# daqp 6e-17 (but 6e-8 on a variant of the stretching case: daqp's default primal_tol is 1e-6,
# so it is not exact to round-off and gets that tolerance), clarabel and piqp satisfied strictly
# (interior point), proxqp 8e-11, osqp 6e-10.
ROW_TOL = {
    "clarabel": 1e-9,
    "daqp": 1e-6,
    "piqp": 1e-9,
    "quadprog": 1e-12,
    "osqp": 1e-8,
    "proxqp": 1e-8,
}

MAX_SPEED = 0.2  # the default ControllerConfig.max_speed, m/s
MAX_ANGULAR = MAX_SPEED / (1.0 / 20.0)  # the default bound on each angular component, rad/s


def _step(inst, velocity=None, points=None, **kwargs):
    ctrl = dr_qp.Controller(inst.rest, inst.nodes, **kwargs)
    cmd = ctrl.step(
        inst.points if points is None else points,
        inst.poses,
        inst.velocity if velocity is None else velocity,
        inst.weights,
        inst.obstacles,
    )
    return ctrl, cmd


def test_every_solver_has_a_tolerance():
    """A newly installed solver must get a measured tolerance before it is compared."""
    assert set(SOLVERS) <= set(TWIST_TOL) and set(SOLVERS) <= set(ROW_TOL)
    assert all(tol <= 1e-5 for tol in TWIST_TOL.values())


@pytest.mark.parametrize("obstacle", [False, True], ids=["free", "obstacle"])
@pytest.mark.parametrize("solver", SOLVERS)
def test_paper_qp_equals_pinv(solver, obstacle):
    worst = 0.0
    for seed in SEEDS:
        inst = random_instance(seed, obstacle=obstacle)
        # a large speed limit: the clamp scales both answers and would shrink their difference
        _, ref = _step(inst, max_speed=1e3)
        _, cmd = _step(inst, mode="qp", solver=solver, max_speed=1e3)
        assert cmd.solver == solver and cmd.mode == "qp" and cmd.formulation == "paper"
        assert not ref.clamped.any() and not ref.damped
        if obstacle:
            g = inst.obstacle_gripper
            assert ref.gamma[g] > 0.01
            assert f"projection[{g}]" in cmd.problems
            np.testing.assert_allclose(cmd.gamma, ref.gamma)
        else:
            assert np.all(ref.gamma == 0.0)
        worst = max(worst, float(np.abs(cmd.twists - ref.twists).max()))
    assert worst <= TWIST_TOL[solver], f"{solver}: largest twist difference {worst:.3g}"


@pytest.mark.parametrize("obstacle", [False, True], ids=["free", "far-obstacle"])
@pytest.mark.parametrize("solver", SOLVERS)
def test_constrained_without_active_rows_equals_pinv(solver, obstacle):
    worst = 0.0
    for seed in SEEDS:
        # slow, barely perturbed cloth; an obstacle 3 to 4.5 cm away: inside a 5 cm influence
        # distance (its collision row exists) but gamma = exp(-25) or less in pinv mode
        inst = random_instance(seed, obstacle=obstacle, obstacle_gap=(0.03, 0.045), noise=0.0005, speed=0.005)
        _, ref = _step(inst, collision_influence=0.05)
        _, cmd = _step(inst, mode="qp", solver=solver, formulation="constrained", collision_influence=0.05)
        assert cmd.formulation == "constrained" and cmd.solver == solver
        assert cmd.max_stretch_ratio < 1.1  # nothing over-stretched: no stretching row
        assert not ref.clamped.any()
        assert np.abs(ref.twists[:, :3]).max() < 0.5 * MAX_SPEED
        assert np.abs(ref.twists[:, 3:]).max() < 0.5 * MAX_ANGULAR
        assert cmd.active_rows == ()
        assert (cmd.n_rows >= 1) if obstacle else (cmd.n_rows == 0)
        worst = max(worst, float(np.abs(cmd.twists - ref.twists).max()))
    assert worst <= TWIST_TOL[solver], f"{solver}: largest twist difference {worst:.3g}"


def _gripper_proximity(ctrl, pose, obstacle):
    obj = ctrl.gripper_shapes[0].fcl_object()
    x, y, z, w = pose[3:]
    obj.setTransform(fcl.Transform(np.array([w, x, y, z]), pose[:3]))  # fcl wants (w, x, y, z)
    return dr_qp.proximity(obj, obstacle)


@pytest.mark.parametrize("solver", SOLVERS)
def test_constrained_collision_row_holds(solver):
    """Driving the cloth up into a sphere 6 to 12 mm above a gripper: the damper row binds."""
    cfg = dr_qp.ControllerConfig()
    worst = -np.inf
    for seed in SEEDS:
        inst = random_instance(seed, obstacle=True, obstacle_gap=(0.006, 0.012), noise=0.0005, speed=0.005)
        velocity = inst.velocity + [0.0, 0.0, 0.1]
        ctrl, cmd = _step(inst, velocity=velocity, mode="qp", solver=solver, formulation="constrained")
        g = inst.obstacle_gripper
        assert f"collision[{g},0]" in cmd.active_rows
        prox = _gripper_proximity(ctrl, inst.poses[g], inst.obstacles[0])
        assert prox.distance > cfg.min_distance
        jp = dr_qp.point_jacobian(prox.point_on_gripper, inst.poses[g, :3])
        lhs = prox.normal @ jp @ cmd.twists[g]
        rhs = -(prox.distance - cfg.min_distance) / cfg.collision_horizon
        worst = max(worst, rhs - lhs)
        # without the obstacle, that point would approach it faster than the row allows
        free = dr_qp.Controller(inst.rest, inst.nodes).step(inst.points, inst.poses, velocity, inst.weights)
        assert prox.normal @ jp @ free.twists[g] < rhs - 1e-3
    assert worst <= ROW_TOL[solver], f"{solver}: largest collision row violation {worst:.3g} m/s"


@pytest.mark.parametrize("solver", SOLVERS)
def test_constrained_stretch_rows_hold(solver):
    """The last column of the cloth pulled 8 mm out (its edges to the next column 16 % long) and
    driven further out: every pair over the trigger may lengthen at most at
    ``gain (stretch_limit l - r)`` (or must shorten at the speed limit, if that is less), so these
    pairs (over the 1.15 limit) must shorten.
    """
    cfg = dr_qp.ControllerConfig()
    worst = -np.inf
    n_active = 0
    for seed in SEEDS:
        inst = random_instance(seed, noise=0.0005, speed=0.005)
        points = inst.points.copy()
        last = np.flatnonzero(inst.rest[:, 0] == inst.rest[:, 0].max())
        points[last, 0] += 0.008
        grasp = int(last[len(last) // 2])  # gripper 0 holds the middle of that column
        inst.nodes = [[grasp]] + [[a for a in nodes if a != grasp] or [0] for nodes in inst.nodes[1:]]
        inst.poses[:, :3] = [points[a].mean(axis=0) + [0.0, 0.0, 0.005] for a in inst.nodes]
        velocity = inst.velocity.copy()
        velocity[last, 0] += 0.15
        # without the stretching term in the objective, so that the rows alone hold the pairs
        ctrl, cmd = _step(
            inst,
            velocity=velocity,
            points=points,
            mode="qp",
            solver=solver,
            formulation="constrained",
            constrained_stretching_term=False,
        )
        ratio = dr_qp.stretch_ratios(points, ctrl.pairs, ctrl.rest_lengths)
        hit = np.flatnonzero(ratio > cfg.stretching_threshold)
        assert hit.size > 0 and cmd.n_rows == hit.size == cmd.stretched_pairs
        assert not cmd.relaxed_rows
        n_active += any(label.startswith("stretch[") for label in cmd.active_rows)
        jac = ctrl.jacobian(points, inst.poses).reshape(len(points), 3, -1)
        i, j = ctrl.pairs[hit, 0], ctrl.pairs[hit, 1]
        u = points[j] - points[i]
        length = np.linalg.norm(u, axis=1)
        u /= length[:, None]
        bound = cfg.stretching_gain * (cfg.stretch_limit * ctrl.rest_lengths[hit] - length)
        # d/dt |x_j - x_i| as J predicts it: the QP's own answer holds every (normalised) row,
        # which asks for at most the speed limit as a retreat ...
        rows = np.einsum("pk,pkc->pc", u, jac[j] - jac[i])
        scale = np.linalg.norm(rows, axis=1)
        limit = np.maximum(bound / scale, -cfg.max_speed)
        solution = qpsolvers.solve_problem(cmd.twist_problem("constrained"), solver, **dr_qp.qp.solver_options(solver))
        worst = max(worst, float((rows @ solution.x / scale - limit).max()))
        # ... and the speed clamp after it only scales the twist: the pairs that must shorten do
        rate = rows @ cmd.twists.ravel()
        assert np.all(rate[limit < 0] < 0)
        # the paper's equations (1) and (2) without the rows would lengthen some of these pairs
        _, ref = _step(inst, velocity=velocity, points=points, config=dr_qp.ControllerConfig.paper())
        assert (np.einsum("pk,pkc,c->p", u, jac[j] - jac[i], ref.twists.ravel()) - bound).max() > 1e-4
    # a row counts as active within 1e-6 of its bound: the iterative solvers may stop just short
    assert n_active >= len(SEEDS) - 2
    assert worst <= ROW_TOL[solver], f"{solver}: largest stretching row violation {worst:.3g} m/s"


@pytest.mark.parametrize("solver", SOLVERS)
def test_constrained_speed_limit_equals_pinv_clamp(solver):
    """Desired point speeds of about 1 m/s: the speed limit acts, and acts as in pinv mode.

    The constrained QP is centred on pinv mode's speed-limited answer, so with no collision or
    stretching row it returns that answer (the bounds, a box around the speed ball, then never
    bind); every twist respects both the norm limit and the bounds.
    """
    bound = np.array([MAX_SPEED] * 3 + [MAX_ANGULAR] * 3)
    clamped = 0
    for seed in SEEDS:
        inst = random_instance(seed, noise=0.0005, speed=0.05)
        velocity = inst.velocity + [1.0, -0.5, 0.3]
        _, ref = _step(inst, velocity=velocity, mode="pinv")
        _, cmd = _step(inst, velocity=velocity, mode="qp", solver=solver, formulation="constrained")
        problem = cmd.twist_problem("constrained")
        np.testing.assert_allclose(problem.ub, np.tile(bound, len(inst.nodes)))
        np.testing.assert_array_equal(problem.lb, -problem.ub)  # in m/s: the bounds times their scale
        speed = np.hypot(np.linalg.norm(cmd.twists[:, :3], axis=1), np.linalg.norm(cmd.twists[:, 3:], axis=1) / 20)
        assert speed.max() <= MAX_SPEED * (1 + 1e-12)
        assert np.all(np.abs(cmd.twists) <= bound)
        assert all(not label.startswith(("collision", "stretch")) for label in cmd.active_rows)
        np.testing.assert_allclose(cmd.twists, ref.twists, rtol=0, atol=TWIST_TOL[solver])
        clamped += int(np.any(ref.clamped))
    assert clamped >= len(SEEDS) // 2  # the limit really acted
