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
    rows = dr_qp.CollisionLimit(ctrl.config).rows(tick)
    assert rows.labels == ("collision[1,0]",)
    p = tick.nearest[1]
    jp = dr_qp.point_jacobian(p.point_on_gripper, tick.origins[1])
    np.testing.assert_allclose(rows.matrix[0, 6:], -p.normal @ jp, atol=1e-15)
    assert not rows.matrix[0, :6].any()
    assert rows.rhs[0] == pytest.approx((p.distance - 0.005) / 0.1)


def test_a_stretching_row_is_the_pairs_separation_rate():
    ctrl, tick = _tick(stretch=1.2)
    rows = dr_qp.StretchLimit(ctrl.config).rows(tick)
    hit = tick.stretched
    assert len(rows.labels) == hit.size == 20  # the x edges of a 5 x 5 grid
    np.testing.assert_array_equal(rows.matrix, tick.separation)
    np.testing.assert_allclose(rows.rhs, 100.0 * (1.15 * ctrl.rest_lengths[hit] - tick.pair_length[hit]))


def test_the_speed_box_and_its_labels():
    lb, ub, labels = dr_qp.SpeedLimit(dr_qp.ControllerConfig()).bounds(2, np.arange(12))
    np.testing.assert_array_equal(ub, np.tile([0.2, 0.2, 0.2, 4.0, 4.0, 4.0], 2))
    np.testing.assert_array_equal(lb, -ub)
    assert labels[0] == "speed[0].vx" and labels[-1] == "speed[1].wz"


def test_assembled_rows_are_unit_and_ask_for_at_most_the_speed_limit():
    box = dr_qp.Box(position=[0.2, 0.2, -0.005 + 0.02 - 0.05], half_extents=[0.05, 0.05, 0.05])  # gripper 1 sunk 20 mm
    ctrl, tick = _tick([box], stretch=1.2)
    limits = [dr_qp.CollisionLimit(ctrl.config), dr_qp.StretchLimit(ctrl.config)]
    G, h, labels = assemble(limits, tick, np.arange(12), max_speed=0.2)
    assert labels[0] == "collision[1,0]" and labels[1].startswith("stretch[") and len(labels) == 21
    np.testing.assert_allclose(np.linalg.norm(G, axis=1), 1.0)
    assert h.min() == -0.2  # the sunk gripper's row asks for the fastest retreat the bounds allow
    empty = assemble([], tick, np.arange(12), 0.2)
    assert empty[0].shape == (0, 12) and empty[2] == []
