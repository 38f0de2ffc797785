"""dr_qp.controller: the Controller's seams (any model, any limit) and the Command it returns."""

from __future__ import annotations

import dataclasses
import re
import warnings

import numpy as np
import pytest

import dr_qp
from dr_qp.limits import Rows

from .conftest import make_grid, poses_at

MODES = [
    ("pinv", None, "paper"),
    ("qp", "quadprog", "paper"),
    ("qp", "quadprog", "constrained"),
    ("qp", "osqp", "constrained"),
]


def _scene():
    rest = make_grid(6, 6)
    rng = np.random.default_rng(3)
    points = rest + rng.normal(0.0, 0.0005, rest.shape)
    velocity = rng.normal(0.0, 0.002, rest.shape)  # slow: far from the speed limit
    nodes = [[0], [35]]
    poses = poses_at(points[[0, 35]] + [0.0, 0.0, 0.005])
    return rest, nodes, points, poses, velocity


class Stiffer(dr_qp.DiminishingRigidity):
    """A model whose points move twice as far per unit twist: every twist must halve."""

    def normal_equations(self, points, origins, weights, target):
        hess, grad = super().normal_equations(points, origins, weights, target)
        return 4.0 * hess, 2.0 * grad

    def point_rows(self, points, origins, index):
        return 2.0 * super().point_rows(points, origins, index)

    def jacobian(self, points, origins):
        return 2.0 * super().jacobian(points, origins)

    def predict(self, points, origins, twists):
        return 2.0 * super().predict(points, origins, twists)


@pytest.mark.parametrize("mode, solver, formulation", MODES)
def test_any_model_drives_every_mode_and_formulation(mode, solver, formulation):
    rest, nodes, points, poses, velocity = _scene()
    base = dr_qp.Controller(rest, nodes, mode=mode, solver=solver, formulation=formulation)
    twice = dr_qp.Controller(rest, nodes, mode=mode, solver=solver, formulation=formulation, model=Stiffer(14, 14))
    a = base.step(points, poses, velocity)
    b = twice.step(points, poses, velocity)
    assert not a.clamped.any()
    np.testing.assert_allclose(b.twists, a.twists / 2.0, rtol=0, atol=1e-7 * np.abs(a.twists).max())
    np.testing.assert_allclose(twice.jacobian(points, poses), 2.0 * base.jacobian(points, poses))


class NoClimbing:
    """A limit the library does not have: gripper 0 may not move up (``vz <= 0``)."""

    def rows(self, tick):
        row = np.zeros((1, 6 * tick.n_grippers))
        row[0, 2] = 1.0
        return Rows(row, np.zeros(1), ("workspace[0]",))


def test_a_new_limit_is_a_new_class_and_nothing_else():
    rest, nodes, points, poses, _ = _scene()
    up = np.tile([0.0, 0.0, 0.05], (36, 1))
    free = dr_qp.Controller(rest, nodes, mode="qp", solver="quadprog", formulation="constrained")
    held = dr_qp.Controller(
        rest, nodes, mode="qp", solver="quadprog", formulation="constrained", limits=[*free.limits, NoClimbing()]
    )
    assert free.step(points, poses, up).twists[0, 2] > 1e-3
    cmd = held.step(points, poses, up)
    assert cmd.twists[0, 2] <= 1e-9 and "workspace[0]" in cmd.active_rows
    assert cmd.twists[1, 2] > 1e-3  # the other gripper still climbs


def test_the_default_limits_are_collision_and_stretching():
    rest, nodes, *_ = _scene()
    ctrl = dr_qp.Controller(rest, nodes, mode="qp", solver="quadprog", formulation="constrained")
    # the stretching rows come from the stretching term itself (one object gives both)
    assert [type(limit).__name__ for limit in ctrl.limits] == ["CollisionLimit", "Stretching"]
    assert isinstance(ctrl.limits[1], dr_qp.terms.Term) and isinstance(ctrl.limits[1], dr_qp.limits.Limit)


@pytest.mark.parametrize(
    "kwargs, argument", [({"model": "rigid"}, "model"), ({"limits": [object()]}, "limits")], ids=["model", "limits"]
)
def test_a_model_or_limit_of_the_wrong_kind_is_named(kwargs, argument):
    rest, nodes, *_ = _scene()
    with pytest.raises(dr_qp.InvalidInputError) as info:
        dr_qp.Controller(rest, nodes, **kwargs)
    assert info.value.argument == argument


def test_the_command_carries_its_frozen_tick():
    rest, nodes, points, poses, velocity = _scene()
    cmd = dr_qp.Controller(rest, nodes).step(points, poses, velocity)
    tick = cmd.tick
    assert isinstance(tick, dr_qp.Tick)
    assert tick.hessian.shape == (12, 12) and tick.gradient.shape == (12,)
    assert tick.pair_ratio.shape == tick.pair_length.shape and tick.n_grippers == 2
    np.testing.assert_array_equal(tick.points, points)
    with pytest.raises(dataclasses.FrozenInstanceError):
        tick.gamma = np.ones(2)  # type: ignore[misc]
    assert set(cmd.timings) >= {"stretching", "jacobian", "collision", "build", "solve", "total"}
    assert cmd.total_time >= cmd.solve_time >= 0.0


@pytest.mark.parametrize("mode", [("pinv", None, "paper"), ("qp", "daqp", "constrained")], ids=["pinv", "qp"])
def test_rigidity_scaling_returns_a_common_motion_with_loop_gain_one(mode):
    """Every point off by the same vector e: the scaled task moves the grippers by e (a taut object
    comes back with loop gain exactly ``gain * T``); as given, the far rows ask for more.
    """
    mode, solver, formulation = mode
    rest = make_grid(6, 6)
    nodes = [[0], [35]]
    poses = poses_at(rest[[0, 35]])
    error = np.array([0.004, -0.002, 0.003])  # m/s asked of every point
    velocity = np.tile(error, (36, 1))
    answers = {}
    for scaling in ("rigidity", "none"):
        ctrl = dr_qp.Controller(
            rest, nodes, mode=mode, solver=solver, formulation=formulation, rotation="none", task_scaling=scaling
        )
        answers[scaling] = ctrl.step(rest, poses, velocity).twists[:, :3]
    np.testing.assert_allclose(answers["rigidity"], np.tile(error, (2, 1)), rtol=1e-6)
    assert np.all(np.linalg.norm(answers["none"], axis=1) > 1.5 * np.linalg.norm(error))


def test_translation_response_is_the_rigidity_for_any_model():
    """The generic path (the model's predict) gives diminishing rigidity's own sum_g e^{-k d}."""
    rest = make_grid(6, 6)
    ctrl = dr_qp.Controller(rest, [[0], [35]], model="adaptive")
    origins = rest[[0, 35]]
    ctrl.model.current(rest, origins)  # nothing learned: J is diminishing rigidity's
    expected = np.exp(-ctrl.config.k_trans * ctrl.distances).sum(axis=1)
    np.testing.assert_allclose(dr_qp.models.translation_response(ctrl.model, rest, origins), expected, rtol=1e-12)
    dr = dr_qp.Controller(rest, [[0], [35]]).model
    np.testing.assert_allclose(dr_qp.models.translation_response(dr, rest, origins), expected, rtol=1e-12)


def test_a_bad_task_scaling_names_the_choices():
    with pytest.raises(dr_qp.InvalidInputError, match="task_scaling.*'rigidity', 'none'"):
        dr_qp.ControllerConfig(task_scaling="error")


def test_limits_are_refused_where_no_formulation_honours_them():
    rest, nodes, points, poses, velocity = _scene()
    for kw in ({"mode": "pinv"}, {"mode": "qp", "solver": "quadprog", "formulation": "paper"}):
        with pytest.raises(dr_qp.InvalidInputError, match="limits.*formulation='constrained'"):
            dr_qp.Controller(rest, nodes, limits=[], **kw)


def test_a_limit_appended_later_applies_from_the_next_tick():
    rest, nodes, points, poses, velocity = _scene()
    velocity = np.tile([0.0, 0.0, 0.01], (36, 1))  # every point up

    class NoClimb:
        def rows(self, tick):
            g = tick.n_grippers
            m = np.zeros((g, 6 * g))
            m[np.arange(g), 6 * np.arange(g) + 2] = 1.0
            return Rows(m, np.zeros(g), [f"noclimb[{k}]" for k in range(g)])

    ctrl = dr_qp.Controller(rest, nodes, mode="qp", solver="quadprog", formulation="constrained")
    assert ctrl.step(points, poses, velocity).twists[:, 2].min() > 1e-3
    ctrl.limits.append(NoClimb())
    assert ctrl.step(points, poses, velocity).twists[:, 2].max() <= 1e-6


def test_model_parameters_with_a_model_object_are_warned_about():
    rest, nodes, *_ = _scene()
    with pytest.warns(UserWarning, match="k_trans ignored"):
        dr_qp.Controller(rest, nodes, model=dr_qp.DiminishingRigidity(10.0, 10.0), k_trans=20.0)


@pytest.mark.parametrize(
    "kwargs, said",
    [
        ({"fallback": "pinv"}, "fallback (QP mode only)"),
        ({"formulation": "constrained"}, "formulation='constrained' (QP mode only)"),
        ({"mode": "qp", "solver": "daqp", "stretch_limit": 1.2}, "stretch_limit (the constrained formulation only)"),
        ({"stretching_form": "paper", "stretching_weight": 5.0}, "stretching_weight (the stretching term's rates form"),
        ({"sensing_noise": 0.001, "noise_estimation": False}, "noise_estimation (only without a declared"),
    ],
)
def test_a_parameter_that_does_nothing_in_the_setup_is_warned_about(kwargs, said):
    rest, nodes, *_ = _scene()
    with pytest.warns(UserWarning, match=re.escape(said)):
        dr_qp.Controller(rest, nodes, **kwargs)


def test_a_parameter_that_acts_is_not_warned_about():
    rest, nodes, *_ = _scene()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dr_qp.Controller(
            rest, nodes, mode="qp", solver="daqp", formulation="constrained", stretch_limit=1.2, fallback="pinv"
        )
        dr_qp.Controller(rest, nodes, config=dr_qp.ControllerConfig(fallback="pinv"))  # a shared config: no warning
