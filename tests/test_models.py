"""dr_qp.models: the diminishing-rigidity model against its explicit Jacobian."""

from __future__ import annotations

import numpy as np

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
