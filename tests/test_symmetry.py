"""The symmetry task: mirror pairing, reflected targets, errors, velocities and weights."""

from __future__ import annotations

import numpy as np
import pytest

import dr_qp

from .conftest import SPACING, make_grid


def _task(rows=8, cols=8, **kwargs):
    rest = make_grid(rows, cols, plane="xz")
    centre = 0.5 * (cols - 1) * SPACING
    plane = dr_qp.SymmetryPlane(point=[centre, 0.0, 0.0], normal=[1.0, 0.0, 0.0])
    return rest, plane, dr_qp.SymmetryTask(rest, plane, **kwargs)


def test_plane_reflects_and_measures_signed_distance():
    plane = dr_qp.SymmetryPlane(point=[1.0, 2.0, 3.0], normal=[0.0, 0.0, 2.0])
    np.testing.assert_allclose(plane.normal, [0.0, 0.0, 1.0])
    x = np.array([[0.0, 0.0, 5.0], [4.0, 4.0, 1.0]])
    np.testing.assert_allclose(plane.signed_distance(x), [2.0, -2.0])
    np.testing.assert_allclose(plane.reflect(x), [[0.0, 0.0, 1.0], [4.0, 4.0, 5.0]])
    np.testing.assert_allclose(plane.reflect(plane.reflect(x)), x)
    np.testing.assert_allclose(plane.reflect(np.array([1.0, 1.0, 4.0])), [1.0, 1.0, 2.0])


def test_plane_between_two_point_sets():
    user = np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 0.0]])
    robot = np.array([[0.35, 0.0, 0.5], [0.35, 0.0, 0.0]])
    plane = dr_qp.SymmetryPlane.between(user, robot)
    np.testing.assert_allclose(plane.point, [0.175, 0.0, 0.25])
    np.testing.assert_allclose(plane.normal, [1.0, 0.0, 0.0])  # towards the autonomous side
    np.testing.assert_allclose(plane.reflect(user), robot, atol=1e-15)


@pytest.mark.parametrize("cols", [8, 7, 10])
def test_mirror_pairing_of_a_symmetric_grid(cols):
    rows = 6
    rest, plane, task = _task(rows, cols)
    r, c = np.divmod(task.robot_nodes, cols)
    assert np.all(c > (cols - 1) / 2)  # the autonomous side is x > centre
    np.testing.assert_array_equal(task.user_nodes, r * cols + (cols - 1 - c))
    assert len(task.robot_nodes) == rows * (cols // 2)
    if cols % 2:  # the middle column lies on the plane: on neither side
        middle = np.arange(rows) * cols + cols // 2
        assert not set(middle) & set(task.robot_nodes) and not set(middle) & set(task.user_nodes)


def test_targets_are_reflections_of_the_sensed_user_side():
    rest, plane, task = _task()
    rng = np.random.default_rng(0)
    points = rest + rng.normal(0.0, 0.01, rest.shape)
    targets = task.targets(points)
    np.testing.assert_allclose(targets, plane.reflect(points[task.user_nodes]), atol=1e-15)
    # the reflection keeps y and z and mirrors x about the plane
    np.testing.assert_allclose(targets[:, 1:], points[task.user_nodes, 1:], atol=1e-15)
    np.testing.assert_allclose(targets[:, 0] + points[task.user_nodes, 0], 2 * plane.point[0], atol=1e-15)


def test_error_of_a_mirrored_configuration_is_zero():
    rest, plane, task = _task()
    rng = np.random.default_rng(1)
    points = rest + rng.normal(0.0, 0.02, rest.shape)  # any shape of the user side ...
    points[task.robot_nodes] = plane.reflect(points[task.user_nodes])  # ... mirrored
    assert task.error(points) == pytest.approx(0.0, abs=1e-15)
    velocity, weights = task.command(points)
    np.testing.assert_allclose(velocity, 0.0, atol=1e-14)
    np.testing.assert_allclose(weights, 0.0, atol=1e-15)
    # and breaking the symmetry by moving one robot-side node 3 cm gives exactly that error
    points[task.robot_nodes[5]] += [0.0, 0.03, 0.0]
    errors = task.errors(points)
    assert errors[5] == pytest.approx(0.03) and np.all(np.delete(errors, 5) < 1e-15)
    assert task.error(points) == pytest.approx(0.03 / len(task.robot_nodes))


@pytest.mark.parametrize("weighting", ["error", "uniform"])
def test_command_velocity_and_weights(weighting):
    rest, plane, task = _task(gain=4.0, weighting=weighting)
    rng = np.random.default_rng(2)
    points = rest + rng.normal(0.0, 0.01, rest.shape)
    velocity, weights = task.command(points)
    user_side = np.setdiff1d(np.arange(len(rest)), task.robot_nodes)
    assert np.all(weights[user_side] == 0.0) and np.all(velocity[user_side] == 0.0)
    err = task.targets(points) - points[task.robot_nodes]
    np.testing.assert_allclose(velocity[task.robot_nodes], 4.0 * err, atol=1e-15)
    expected = np.linalg.norm(err, axis=1) if weighting == "error" else np.ones(len(err))
    np.testing.assert_allclose(weights[task.robot_nodes], expected, atol=1e-15)


def test_command_speed_clamp():
    rest, plane, task = _task(gain=10.0, max_speed=0.05)
    points = rest.copy()
    points[task.user_nodes[0]] += [0.0, 0.1, 0.0]  # 10 cm error: 1 m/s before the clamp
    points[task.user_nodes[1]] += [0.0, 0.001, 0.0]  # 1 mm: 1 cm/s, untouched
    velocity, _ = task.command(points)
    v = velocity[task.robot_nodes]
    assert np.linalg.norm(v[0]) == pytest.approx(0.05)
    np.testing.assert_allclose(v[0] / np.linalg.norm(v[0]), [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(v[1], [0.0, 0.01, 0.0], atol=1e-12)


def test_bad_symmetry_input():
    rest = make_grid(4, 4, plane="xz")
    with pytest.raises(dr_qp.InvalidInputError, match="normal"):
        dr_qp.SymmetryPlane(point=[0.0, 0.0, 0.0], normal=[0.0, 0.0, 0.0])
    with pytest.raises(dr_qp.InvalidInputError, match="plane"):
        dr_qp.SymmetryTask(rest, "x = 0")
    far = dr_qp.SymmetryPlane(point=[-1.0, 0.0, 0.0], normal=[1.0, 0.0, 0.0])
    with pytest.raises(dr_qp.InvalidInputError, match="rest_points: expected points on both sides"):
        dr_qp.SymmetryTask(rest, far)
    plane = dr_qp.SymmetryPlane(point=[0.075, 0.0, 0.0], normal=[1.0, 0.0, 0.0])
    with pytest.raises(dr_qp.InvalidInputError, match="gain"):
        dr_qp.SymmetryTask(rest, plane, gain=0.0)
    with pytest.raises(dr_qp.InvalidInputError, match="weighting"):
        dr_qp.SymmetryTask(rest, plane, weighting="distance")
    task = dr_qp.SymmetryTask(rest, plane)
    with pytest.raises(dr_qp.InvalidInputError, match=r"points: expected an array of shape \(16, 3\)"):
        task.command(rest[:-1])
