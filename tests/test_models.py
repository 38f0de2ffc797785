"""dr_qp.models: the diminishing-rigidity model against its explicit Jacobian."""

from __future__ import annotations

import numpy as np
import pytest

import dr_qp

from .conftest import make_grid


def _bound(k_trans=12.0, k_rot=7.0):
    rest = make_grid(4, 5)
    nodes = [[0, 1], [19]]
    model = dr_qp.DiminishingRigidity(k_trans, k_rot)
    model.bind(dr_qp.rest_distances(rest, [np.array(n) for n in nodes]))
    rng = np.random.default_rng(1)
    points = rest + rng.normal(0.0, 0.01, rest.shape)
    origins = points[[0, 19]] + [0.0, 0.0, 0.005]
    return model, rest, nodes, points, origins, rng


def test_the_jacobian_is_the_papers():
    model, rest, nodes, points, origins, _ = _bound()
    d = dr_qp.rest_distances(rest, [np.array(n) for n in nodes])
    np.testing.assert_array_equal(
        model.jacobian(points, origins), dr_qp.diminishing_rigidity_jacobian(points, origins, d, 12.0, 7.0)
    )


def test_normal_equations_point_rows_and_prediction_follow_from_the_jacobian():
    model, _, _, points, origins, rng = _bound()
    jac = model.jacobian(points, origins)
    weights = rng.uniform(0.0, 1.0, len(points))
    target = rng.normal(size=points.shape)
    hess, grad = model.normal_equations(points, origins, weights, target)
    w3 = np.repeat(weights, 3)
    np.testing.assert_allclose(hess, jac.T @ (w3[:, None] * jac), atol=1e-12)
    np.testing.assert_allclose(grad, jac.T @ (w3 * target.ravel()), atol=1e-12)
    index = np.array([3, 7, 7, 0])
    np.testing.assert_array_equal(model.point_rows(points, origins, index), jac.reshape(len(points), 3, -1)[index])
    twists = rng.normal(size=(2, 6))
    np.testing.assert_allclose(
        model.predict(points, origins, twists), (jac @ twists.ravel()).reshape(-1, 3), atol=1e-12
    )


def test_the_model_does_not_learn_and_is_a_model():
    model, _, _, points, origins, _ = _bound()
    before = model.jacobian(points, origins)
    model.observe(points, points + 0.01, np.ones((2, 6)), 0.01)
    np.testing.assert_array_equal(model.jacobian(points, origins), before)
    assert isinstance(model, dr_qp.Model) and "k_trans=12" in repr(model)


def _one_point():
    """One point 0.1 m from one gripper: J is 3 x 6."""
    rest = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]])
    d = dr_qp.rest_distances(rest, [np.array([0])])
    return rest, d


def test_broyden_update_by_hand():
    rest, d = _one_point()
    model = dr_qp.AdaptiveJacobian(eta=0.25, k_trans=10.0, k_rot=10.0)
    model.bind(d)
    origins = rest[[0]]
    j0 = model.jacobian(rest, origins)  # the diminishing-rigidity start
    dt = 0.01
    twists = np.array([[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]])  # dq = [0.01, 0, 0, 0, 0, 0]
    moved = rest + [[0.0, 0.0, 0.0], [0.004, 0.002, 0.0]]
    model.observe(rest, moved, twists, dt)
    # only column 0 changes: J[:, 0] += eta (dP - J[:, 0] dt) / dt
    expected = j0.copy()
    dp = (moved - rest).ravel()
    expected[:, 0] += 0.25 * (dp - j0[:, 0] * dt) / dt
    np.testing.assert_allclose(model.jacobian(rest, origins), expected, atol=1e-15)
    model.observe(rest, moved, np.full((1, 6), 1e-12), dt)  # dq^T dq = 6e-28 < 1e-20: skipped
    np.testing.assert_allclose(model.jacobian(rest, origins), expected, atol=1e-15)


def test_min_motion_skips_the_ticks_whose_gripper_motion_is_too_small():
    rest, d = _one_point()
    model = dr_qp.AdaptiveJacobian(eta=0.5, k_trans=10.0, k_rot=10.0, min_motion=1e-6)
    model.bind(d)
    origins = rest[[0]]
    j0 = model.jacobian(rest, origins)
    moved = rest + [[0.0, 0.0, 0.0], [0.0, 0.003, 0.0]]
    model.observe(rest, moved, np.array([[0.05, 0.0, 0.0, 0.0, 0.0, 0.0]]), 0.01)  # dq^T dq = 2.5e-7
    np.testing.assert_array_equal(model.jacobian(rest, origins), j0)
    model.observe(rest, moved, np.array([[0.2, 0.0, 0.0, 0.0, 0.0, 0.0]]), 0.01)  # 4e-6: updated
    expected = j0.copy()
    expected[:, 0] += 0.5 * ((moved - rest).ravel() - j0[:, 0] * 0.002) / 0.002
    np.testing.assert_allclose(model.jacobian(rest, origins), expected, atol=1e-15)
    assert repr(model) == "AdaptiveJacobian(eta=0.5, min_motion=1e-06)"
    with pytest.raises(dr_qp.InvalidInputError, match="min_motion"):
        dr_qp.AdaptiveJacobian(min_motion=-1.0)


def test_a_full_broyden_step_explains_the_motion():
    rest, d = _one_point()
    model = dr_qp.AdaptiveJacobian(eta=1.0)
    model.bind(d)
    origins = rest[[0]]
    model.jacobian(rest, origins)
    twists = np.array([[0.1, -0.2, 0.05, 0.3, 0.0, -0.1]])
    moved = rest + np.random.default_rng(0).normal(0.0, 0.001, rest.shape)
    model.observe(rest, moved, twists, 0.02)
    np.testing.assert_allclose(model.predict(rest, origins, twists) * 0.02, moved - rest, atol=1e-15)


def _synthetic_object(seed=0):
    """A linear object whose true Jacobian is not the model's: the diminishing-rigidity one of a
    stiffer cloth (k = 6) with its rotation columns a fifth of it.
    """
    rest = make_grid(4, 4)
    nodes = [np.array([0]), np.array([15])]
    d = dr_qp.rest_distances(rest, nodes)
    truth = dr_qp.DiminishingRigidity(6.0, 6.0)
    truth.bind(d)
    origins = rest[[0, 15]] + [0.0, 0.0, 0.005]
    j_true = truth.jacobian(rest, origins)
    j_true[:, [3, 4, 5, 9, 10, 11]] *= 0.2
    return rest, d, origins, j_true, np.random.default_rng(seed)


@pytest.mark.parametrize("make", [lambda: dr_qp.AdaptiveJacobian(eta=0.5), lambda: dr_qp.LeastSquaresWindow()])
def test_a_learning_model_predicts_better_over_the_ticks(make):
    rest, d, origins, j_true, rng = _synthetic_object()
    model = make()
    model.bind(d)
    errors = []
    for _ in range(60):
        twists = rng.normal(0.0, 0.05, (2, 6))
        dp = (j_true @ twists.ravel() * 0.01).reshape(-1, 3)
        predicted = model.predict(rest, origins, twists) * 0.01
        errors.append(dr_qp.prediction_error(predicted, dp))
        model.observe(rest, rest + dp, twists, 0.01)
    assert errors[0] > 0.3  # the diminishing-rigidity start is wrong here
    assert np.mean(errors[-10:]) < 0.2 * errors[0]


def test_the_least_squares_window_fits_a_linear_object_exactly_and_skips_tiny_motions():
    rest, d, origins, j_true, rng = _synthetic_object(1)
    model = dr_qp.LeastSquaresWindow(window=20)
    model.bind(d)
    j0 = model.jacobian(rest, origins)
    model.observe(rest, rest, np.full((2, 6), 1e-3), 0.01)  # dq^T dq = 1.2e-9 < 1e-6: skipped
    np.testing.assert_array_equal(model.jacobian(rest, origins), j0)
    for _ in range(12):  # 6G motions determine every column
        twists = rng.normal(0.0, 1.0, (2, 6))
        model.observe(rest, rest + (j_true @ twists.ravel() * 0.01).reshape(-1, 3), twists, 0.01)
    np.testing.assert_allclose(model.jacobian(rest, origins), j_true, atol=1e-10)
