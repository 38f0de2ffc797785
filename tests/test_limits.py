"""dr_qp.limits: each limit's rows, and their assembly."""

from __future__ import annotations

import numpy as np
import pytest

import dr_qp
from dr_qp.limits import assemble

from .conftest import make_grid, poses_at


def _tick(obstacles=(), stretch=1.0, **params):
    rest = make_grid(5, 5)
    points = rest * [stretch, 1.0, 1.0]
    nodes = [[0], [24]]
    poses = poses_at(points[[0, 24]] + [0.0, 0.0, 0.005])
    ctrl = dr_qp.Controller(rest, nodes, mode="qp", solver="quadprog", formulation="constrained", **params)
    cmd = ctrl.step(points, poses, np.zeros_like(points), obstacles=obstacles)
    return ctrl, cmd.tick


def test_a_collision_row_is_minus_n_transpose_the_point_jacobian():
    box = dr_qp.Box(position=[0.2, 0.2, -0.003 - 0.05], half_extents=[0.05, 0.05, 0.05])  # 3 mm under gripper 1
    ctrl, tick = _tick([box])
    rows = dr_qp.CollisionLimit.from_config(ctrl.config).rows(tick)
    assert rows.labels == ("collision[1,0]",)
    p = tick.nearest[1]
    jp = dr_qp.point_jacobian(p.point_on_gripper, tick.origins[1])
    np.testing.assert_allclose(rows.matrix[0, 6:], -p.normal @ jp, atol=1e-15)
    assert not rows.matrix[0, :6].any()
    assert rows.rhs[0] == pytest.approx((p.distance - 0.005) / 0.1)


def test_a_stretching_row_is_the_pairs_separation_rate():
    ctrl, tick = _tick(stretch=1.2)
    rows = dr_qp.StretchLimit.from_config(ctrl.config).rows(tick)
    hit = tick.stretched
    assert len(rows.labels) == hit.size == 20  # the x edges of a 5 x 5 grid
    np.testing.assert_array_equal(rows.matrix, tick.separation)
    np.testing.assert_allclose(rows.rhs, 100.0 * (1.15 * ctrl.rest_lengths[hit] - tick.pair_length[hit]))


def test_the_speed_box_and_its_labels():
    lb, ub, labels = dr_qp.SpeedLimit.from_config(dr_qp.ControllerConfig()).bounds(2, np.arange(12))
    np.testing.assert_array_equal(ub, np.tile([0.2, 0.2, 0.2, 4.0, 4.0, 4.0], 2))
    np.testing.assert_array_equal(lb, -ub)
    assert labels[0] == "speed[0].vx" and labels[-1] == "speed[1].wz"


def test_assembled_rows_are_unit_and_ask_for_at_most_the_speed_limit():
    box = dr_qp.Box(position=[0.2, 0.2, -0.005 + 0.02 - 0.05], half_extents=[0.05, 0.05, 0.05])  # gripper 1 sunk 20 mm
    ctrl, tick = _tick([box], stretch=1.2)
    limits = [dr_qp.CollisionLimit.from_config(ctrl.config), dr_qp.StretchLimit.from_config(ctrl.config)]
    G, h, labels = assemble(limits, tick, np.arange(12), max_speed=0.2)
    assert labels[0] == "collision[1,0]" and labels[1].startswith("stretch[") and len(labels) == 21
    np.testing.assert_allclose(np.linalg.norm(G, axis=1), 1.0)
    assert h.min() == -0.2  # the sunk gripper's row asks for the fastest retreat the bounds allow
    empty = assemble([], tick, np.arange(12), 0.2)
    assert empty[0].shape == (0, 12) and empty[2] == []


def _pulled_cloth(factor=1.3):
    """A 6 x 6 cloth pulled 30 % wider, its two top corners held: every horizontal pair over 1.167."""
    rest = make_grid(6, 6)
    nodes = [[30], [35]]
    x = rest * np.array([factor, 1.0, 1.0])
    return rest, nodes, x, poses_at(x[[30, 35]])


def test_the_stretching_cone_has_no_rows_until_the_object_is_over_stretched():
    rest, nodes, _, _ = _pulled_cloth()
    ctrl = dr_qp.Controller(rest, nodes, mode="qp", solver="daqp", formulation="constrained")
    cmd = ctrl.step(rest, poses_at(rest[[30, 35]]), np.zeros_like(rest))
    assert len(dr_qp.StretchingCone(nodes).rows(cmd.tick).rhs) == 0


def test_the_stretching_cone_keeps_each_grasp_moving_into_the_object():
    rest, nodes, x, poses = _pulled_cloth()
    outward = np.zeros_like(rest)
    outward[:, 0] = np.sign(x[:, 0] - x[:, 0].mean()) * 0.1  # pull the sides further apart
    outward[:, 2] = 0.05  # and lift: a wish the cones leave room for
    cone = dr_qp.StretchingCone(nodes, cos_threshold=0.75, factor=1.167)
    kw = {"mode": "qp", "solver": "daqp", "formulation": "constrained", "stretching_avoidance": False}
    free = dr_qp.Controller(rest, nodes, limits=[], **kw).step(x, poses, outward)
    held = dr_qp.Controller(rest, nodes, limits=[cone], **kw).step(x, poses, outward)
    rows = cone.rows(held.tick)
    assert rows.labels[:4] == ("cone[0,0]", "cone[0,1]", "cone[0,2]", "cone[0,3]") and len(rows.rhs) == 8
    q = held.twists.reshape(-1)
    assert np.max(rows.matrix @ free.twists.reshape(-1)) > 1e-3  # the free answer leaves the cones
    assert np.all(rows.matrix @ q <= 1e-7)  # the held one stays inside every face
    # the left grasp (node 30, at x = 0) may move only towards +x, into the cloth
    assert held.twists[0, 0] >= -1e-7 and free.twists[0, 0] < -1e-3
    assert held.twists[:, 2].min() > 1e-3  # still lifting


def test_the_stretching_cone_checks_its_arguments_and_the_grasps():
    with pytest.raises(dr_qp.InvalidInputError, match="cos_threshold"):
        dr_qp.StretchingCone([[0]], cos_threshold=1.0)
    rest, nodes, x, poses = _pulled_cloth()
    ctrl = dr_qp.Controller(rest, nodes, mode="qp", solver="daqp", formulation="constrained")
    tick = ctrl.step(x, poses, np.zeros_like(rest)).tick
    with pytest.raises(dr_qp.InvalidInputError, match="gripper_nodes"):
        dr_qp.StretchingCone([[0]]).rows(tick)
