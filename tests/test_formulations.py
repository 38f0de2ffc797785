"""dr_qp.formulations: each formulation on a Controller's tick, and equation (2)'s blend."""

from __future__ import annotations

import numpy as np

import dr_qp
from dr_qp.formulations import QPRunner, equation_two
from dr_qp.least_squares import LeastSquares
from dr_qp.tick import TickRecord

from .conftest import make_grid, poses_at


def _tick(obstacles=()):
    rest = make_grid(5, 5)
    rng = np.random.default_rng(2)
    velocity = rng.normal(0.0, 0.01, rest.shape)
    poses = poses_at(rest[[0, 24]] + [0.0, 0.0, 0.005])
    ctrl = dr_qp.Controller(rest, [[0], [24]])
    return ctrl, ctrl.step(rest, poses, velocity, obstacles=obstacles)


def test_pinv_and_the_paper_qp_agree_on_the_same_tick():
    box = dr_qp.Box(position=[0.2, 0.2, -0.005 - 0.004 - 0.05], half_extents=[0.05, 0.05, 0.05])
    ctrl, cmd = _tick([box])
    ls = LeastSquares.from_config(ctrl.config, 2)
    pinv = dr_qp.Pinv(ls, ctrl.config.push_speed).solve(cmd.tick, TickRecord())
    record = TickRecord()
    paper = dr_qp.PaperQP(
        LeastSquares.from_config(ctrl.config, 2), QPRunner.from_config("quadprog", ctrl.config)
    ).solve(cmd.tick, record)
    np.testing.assert_allclose(paper, pinv, atol=1e-9)
    np.testing.assert_array_equal(pinv.reshape(2, 6), cmd.twists)  # what the Controller commanded
    assert set(record.problems) == {"least_squares", "projection[1]"}


def test_with_gamma_one_the_nearest_point_moves_at_the_push_velocity():
    box = dr_qp.Box(position=[0.2, 0.2, -0.005 - 0.05], half_extents=[0.05, 0.05, 0.05])  # 5 mm, d_min
    ctrl, cmd = _tick([box])
    tick = cmd.tick
    assert tick.gamma[1] == 1.0
    out = equation_two(np.zeros(12), tick, 0.2, TickRecord())
    p = tick.nearest[1]
    jp = dr_qp.point_jacobian(p.point_on_gripper, tick.origins[1])
    np.testing.assert_allclose(jp @ out[6:], 0.2 * p.normal, atol=1e-12)
    assert not out[:6].any()  # gripper 0 has no obstacle near
