"""dr_qp.terms: objective terms of your own, in every mode, checked at the boundary."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import dr_qp
from dr_qp.terms import Term, TwistTarget

from .conftest import make_grid, poses_at


def _scene():
    rest = make_grid(6, 6)
    nodes = [[0], [35]]
    poses = poses_at(rest[[0, 35]])
    rng = np.random.default_rng(5)
    velocity = rng.normal(0.0, 0.01, rest.shape)
    return rest, nodes, poses, velocity


MODES = [("pinv", None, "paper"), ("qp", "daqp", "paper"), ("qp", "daqp", "constrained")]


@pytest.mark.parametrize("mode, solver, formulation", MODES)
def test_a_twist_target_term_is_the_least_squares_with_its_objective_added(mode, solver, formulation):
    rest, nodes, poses, velocity = _scene()
    ref = np.full((2, 6), 0.01)
    term = TwistTarget(ref, weight=2.0, relative=False)
    kw = {"mode": mode, "solver": solver, "formulation": formulation, "rotation_length": 0.0}
    plain = dr_qp.Controller(rest, nodes, **kw).step(rest, poses, velocity)
    with_term = dr_qp.Controller(rest, nodes, terms=[term], **kw).step(rest, poses, velocity)
    tick = plain.tick
    expected = np.linalg.solve(tick.hessian + 2.0 * np.eye(12), tick.gradient + 2.0 * ref.ravel())
    assert not with_term.clamped.any()
    np.testing.assert_allclose(with_term.twists.ravel(), expected, rtol=1e-6, atol=1e-9)
    assert np.abs(with_term.twists - plain.twists).max() > 1e-4  # the term moved the answer


def test_a_heavy_twist_target_pulls_every_gripper_onto_its_reference():
    rest, nodes, poses, velocity = _scene()
    ref = np.array([[0.01, 0.0, -0.02, 0.0, 0.0, 0.0], [0.0, 0.03, 0.0, 0.0, 0.0, 0.0]])
    cmd = dr_qp.Controller(rest, nodes, terms=[TwistTarget(ref, weight=1e6)]).step(rest, poses, velocity)
    np.testing.assert_allclose(cmd.twists, ref, atol=1e-5)


class _Bad:
    def __init__(self, out):
        self.out = out

    def objective(self, tick):
        return self.out


@pytest.mark.parametrize(
    "out, match",
    [
        ((np.eye(6), np.zeros(12)), r"terms\[_Bad\]\.H.*\(12, 12\)"),
        ((np.triu(np.ones((12, 12))), np.zeros(12)), r"terms\[_Bad\]\.H.*symmetric"),
        ((np.eye(12), np.full(12, np.nan)), r"terms\[_Bad\]\.c"),
        (None, r"terms\[_Bad\].*objective\(tick\) -> \(H, c\)"),
    ],
)
def test_a_bad_term_names_itself_and_what_it_should_give(out, match):
    rest, nodes, poses, velocity = _scene()
    ctrl = dr_qp.Controller(rest, nodes, terms=[_Bad(out)])
    with pytest.raises(dr_qp.InvalidInputError, match=match):
        ctrl.step(rest, poses, velocity)


def test_terms_must_be_terms():
    rest, nodes, _, _ = _scene()
    assert isinstance(TwistTarget(np.zeros((2, 6))), Term)
    with pytest.raises(dr_qp.InvalidInputError, match="terms"):
        dr_qp.Controller(rest, nodes, terms=[object()])


def _stretched_step(**kw):
    rest, nodes, poses, velocity = _scene()
    pulled = rest * np.array([1.25, 1.0, 1.0])  # 25 % wider: every horizontal pair over the trigger
    ctrl = dr_qp.Controller(rest, nodes, **kw)
    return ctrl, ctrl.step(pulled, poses_at(pulled[[0, 35]]), velocity)


def test_the_ticks_objective_is_the_sum_of_the_librarys_terms():
    from dr_qp.objective import PointTask, RotationWeight, Stretching

    ctrl, cmd = _stretched_step()
    tick = cmd.tick
    assert cmd.stretched_pairs > 0 and tick.separation is not None
    parts = [PointTask().objective(tick), Stretching.from_config(ctrl.config).objective(tick)]
    hess, grad = sum(p[0] for p in parts), sum(p[1] for p in parts)
    assert np.abs(parts[1][0]).max() > 0  # the stretching term acted
    rot, _ = RotationWeight(ctrl.config.rotation_length).objective(dataclasses.replace(tick, hessian=hess))
    np.testing.assert_allclose(tick.hessian, hess + rot, rtol=1e-12, atol=0)
    np.testing.assert_allclose(tick.gradient, grad, rtol=1e-12, atol=0)


def test_the_stretched_pairs_rows_are_computed_only_when_something_asks():
    _, cmd = _stretched_step(stretching_form="paper")  # pinv, the paper's form: no rows needed
    assert cmd.stretched_pairs > 0 and cmd.tick.separation is None
    _, cmd = _stretched_step(stretching_form="paper", mode="qp", solver="daqp", formulation="constrained")
    assert cmd.tick.separation is not None and cmd.tick.separation.shape == (cmd.stretched_pairs, 12)


def test_the_stretching_term_takes_its_own_parameters_and_reads_a_config_the_same_way():
    from dr_qp.objective import Stretching

    cfg = dr_qp.ControllerConfig(stretching_gain=40.0, stretching_weight=3.0, stretching_threshold=1.05)
    own = Stretching("rates", 40.0, 3.0, 1.05, cfg.stretch_limit)
    read = Stretching.from_config(cfg)
    assert (own.form, own.gain, own.weight, own.threshold) == (read.form, read.gain, read.weight, read.threshold)
    assert not Stretching(gain=0.0).in_objective  # no gain, no term
    with pytest.raises(dr_qp.InvalidInputError, match="form"):
        Stretching(form="linear")
    with pytest.raises(dr_qp.InvalidInputError, match="threshold"):
        Stretching(threshold=0.9)


def test_the_qp_runner_takes_its_own_parameters():
    from dr_qp.qp_runner import QPRunner

    cfg = dr_qp.ControllerConfig(fallback="pinv", warm_start=False)
    runner = QPRunner.from_config("daqp", cfg)
    assert (runner.fallback, runner.warm_start) == ("pinv", False)
    with pytest.raises(dr_qp.InvalidInputError, match="fallback"):
        QPRunner("daqp", fallback="closed-form")


def test_the_least_squares_takes_its_own_parameters():
    from dr_qp.least_squares import Damping, LeastSquares

    cfg = dr_qp.ControllerConfig(
        rotation="discard",
        rotation_length=0.3,
        max_speed=0.1,
        speed_limit="clamp",
        damping=1e-2,
        damping_threshold=1e-3,
    )
    read = LeastSquares.from_config(cfg, 2)
    own = LeastSquares(
        2, rotation="discard", rotation_length=0.3, max_speed=0.1, speed_limit="clamp", damping=Damping(1e-3, 1e-2)
    )
    for ls in (read, own):
        assert (ls.rotation_mode, ls.rotation_length, ls.max_speed, ls.speed_limit) == ("discard", 0.3, 0.1, "clamp")
        assert ls.damping == Damping(1e-3, 1e-2) and len(ls.columns) == 6
    twists = np.array([[0.3, 0.0, 0.0, 0.0, 0.0, 0.0], [0.05, 0.0, 0.0, 0.0, 0.0, 0.0]])
    assert own.clamp(twists).tolist() == [True, False] and twists[0, 0] == pytest.approx(0.1)  # its own limit
    # the defaults are the configuration's defaults
    default, from_default = LeastSquares(2), LeastSquares.from_config(dr_qp.ControllerConfig(), 2)
    for name in ("rotation_mode", "rotation_length", "max_speed", "speed_limit", "damping", "qp_regularization"):
        assert getattr(default, name) == getattr(from_default, name), name
    with pytest.raises(dr_qp.InvalidInputError, match="rotation"):
        LeastSquares(2, rotation="some")
    with pytest.raises(dr_qp.InvalidInputError, match="max_speed"):
        LeastSquares(2, max_speed=0.0)
    with pytest.raises(dr_qp.InvalidInputError, match="threshold"):
        Damping(threshold=-1.0)


def test_gamma_and_the_tick_builder_take_their_own_parameters():
    from dr_qp.collision import Gamma, gamma_of

    cfg = dr_qp.ControllerConfig(beta=200.0, min_distance=0.01, collision_avoidance=False)
    gamma = Gamma.from_config(cfg)
    assert (gamma.beta, gamma.min_distance, gamma.influence, gamma.on) == (200.0, 0.01, cfg.influence_distance(), False)
    d = np.array([0.005, 0.02, np.inf])
    assert np.all(gamma(d) == 0.0)  # the ablation: gamma is 0 whatever the distance
    np.testing.assert_array_equal(Gamma(200.0, 0.01)(d), gamma_of(d, 200.0, 0.01))
    default = Gamma.from_config(dr_qp.ControllerConfig())
    assert (Gamma().beta, Gamma().min_distance, Gamma().influence) == pytest.approx(
        (default.beta, default.min_distance, default.influence)
    )
    with pytest.raises(dr_qp.InvalidInputError, match="beta"):
        Gamma(beta=-1.0)
    # a controller's builder reads its configuration into its own parameters
    rest = np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0], [0.1, 0.0, 0.0]])
    ctrl = dr_qp.Controller(rest, [[0]], task_scaling="none", beta=200.0, stretching_avoidance=False)
    builder = ctrl._builder
    assert (builder.task_scaling, builder.stretching_avoidance, builder.gamma.beta) == ("none", False, 200.0)
    with pytest.raises(dr_qp.InvalidInputError, match="task_scaling"):
        type(builder)(builder.stretch, builder.tracker, builder.grippers, builder.stretching, task_scaling="some")
