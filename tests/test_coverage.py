"""dr_qp.CoverageTask against the reference's coverage written out by hand on a tiny case."""

from __future__ import annotations

import numpy as np
import pytest

import dr_qp


def _case():
    points = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    cover = np.array(
        [
            [0.0, 0.005, 0.0],  # nearest 0 at 5 mm: covered (threshold 1 cm)
            [0.0, 0.5, 0.0],  # nearest 0 at 0.5 m
            [1.0, 0.0, 0.2],  # nearest 1 at 0.2 m
            [1.0, 0.0, -0.3],  # nearest 1 at 0.3 m
            [2.0, 0.01, 0.0],  # nearest 2 at exactly the threshold: in the error, not in the delta
        ]
    )
    return points, cover


def test_error_and_command_are_the_references_by_hand():
    points, cover = _case()
    task = dr_qp.CoverageTask(cover, threshold=0.01, gain=2.0)
    # error: the distances >= threshold, summed
    assert task.error(points) == pytest.approx(0.5 + 0.2 + 0.3 + 0.01)
    velocity, weights = task.command(points)
    # point 0: delta (0, 0.5, 0); point 1: (0, 0, 0.2) + (0, 0, -0.3); point 2: none (not > threshold)
    np.testing.assert_allclose(velocity, 2.0 * np.array([[0.0, 0.5, 0.0], [0.0, 0.0, -0.1], [0.0, 0.0, 0.0]]))
    np.testing.assert_allclose(weights, [0.5, 0.3, 0.0])  # the largest distance of each point's


def test_unseen_points_are_nobodys_nearest():
    points, cover = _case()
    task = dr_qp.CoverageTask(cover, threshold=0.01, gain=1.0)
    seen = points.copy()
    seen[1] = np.nan  # point 1 unseen: its cover points go to the nearest seen point
    velocity, weights = task.command(seen)
    assert weights[1] == 0.0 and not velocity[1].any()
    dist, k = task.nearest(seen)
    assert 1 not in k
    np.testing.assert_allclose(dist[2], np.linalg.norm(cover[2] - points[0]))
    everything_unseen = np.full_like(points, np.nan)
    assert np.isnan(task.error(everything_unseen))
    velocity, weights = task.command(everything_unseen)
    assert not velocity.any() and not weights.any()


def test_covered_is_zero_error_and_no_command():
    points, _ = _case()
    task = dr_qp.CoverageTask(points + [0.0, 0.001, 0.0], threshold=0.002)
    assert task.error(points) == 0.0
    velocity, weights = task.command(points)
    assert not velocity.any() and not weights.any()


def test_bad_input_names_the_argument():
    with pytest.raises(dr_qp.InvalidInputError, match="cover_points"):
        dr_qp.CoverageTask(np.zeros((3, 2)), threshold=0.01)
    with pytest.raises(dr_qp.InvalidInputError, match="threshold"):
        dr_qp.CoverageTask(np.zeros((3, 3)), threshold=-1.0)
    with pytest.raises(dr_qp.InvalidInputError, match="points"):
        dr_qp.CoverageTask(np.zeros((3, 3)), threshold=0.01).command(np.zeros((3, 3)) + [[np.nan, 0.0, 0.0]])


def test_the_controller_moves_the_rope_towards_its_cover_points():
    """A 10-point rope held at one end, cover points 5 cm above: the gripper goes up."""
    rest = np.stack([np.linspace(0.0, 0.3, 10), np.zeros(10), np.zeros(10)], axis=1)
    task = dr_qp.CoverageTask(rest + [0.0, 0.0, 0.05], threshold=0.01, gain=10.0)
    ctrl = dr_qp.Controller(rest, [[0]], k_trans=10.0, k_rot=10.0)
    velocity, weights = task.command(rest)
    cmd = ctrl.step(rest, np.array([[*rest[0], 0, 0, 0, 1]]), velocity, weights)
    assert cmd.twists[0, 2] > 0.1 and abs(cmd.twists[0, 0]) < 0.2 * cmd.twists[0, 2]
