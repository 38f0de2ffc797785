"""The stretching term Pdot_s of equation (1)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import dr_qp

from .conftest import make_grid, poses_at


def _grid_pairs(rows=5, cols=6):
    rest = make_grid(rows, cols)
    pairs = dr_qp.grid_edge_pairs(rows, cols)
    return rest, pairs, dr_qp.pair_lengths(rest, pairs)


def test_zero_when_nothing_exceeds_the_trigger():
    rest, pairs, lengths = _grid_pairs()
    rng = np.random.default_rng(0)
    assert np.all(dr_qp.stretching_correction(rest, pairs, lengths, 1.1) == 0.0)
    # 9 % uniform stretch, below the 1.1 trigger; compression never triggers
    for scale in (1.09, 0.5):
        assert np.all(dr_qp.stretching_correction(rest * scale, pairs, lengths, 1.1) == 0.0)
    moved = rest + rng.normal(0.0, 1e-4, rest.shape)
    assert np.all(dr_qp.stretching_correction(moved, pairs, lengths, 1.1) == 0.0)


def test_trigger_is_strict_and_uses_the_threshold():
    points = np.array([[0.0, 0.0, 0.0], [1.25, 0.0, 0.0]])  # exactly 1.25 rest lengths
    pairs, lengths = np.array([[0, 1]]), np.array([1.0])
    assert np.all(dr_qp.stretching_correction(points, pairs, lengths, 1.25) == 0.0)  # at: no
    assert np.all(dr_qp.stretching_correction(points, pairs, lengths, 1.3) == 0.0)
    out = dr_qp.stretching_correction(points, pairs, lengths, 1.2)
    # c = 0.5 (r - l)(x_j - x_i) = 0.5 * 0.25 * [1.25, 0, 0], added to i and subtracted from j
    np.testing.assert_allclose(out, [[0.15625, 0.0, 0.0], [-0.15625, 0.0, 0.0]], atol=1e-15)
    points = np.array([[0.0, 0.0, 0.0], [1.2, 0.0, 0.0]])
    just_over = points * (1.1 * (1 + 1e-9) / 1.2)
    assert np.any(dr_qp.stretching_correction(just_over, pairs, lengths, 1.1) != 0.0)


def test_sums_to_zero_and_shortens_an_isolated_stretched_pair():
    rest, pairs, lengths = _grid_pairs()
    points = rest.copy()
    points[29, 0] += 0.01  # the last node of the last row: its edge to node 28 is 20 % long
    out = dr_qp.stretching_correction(points, pairs, lengths, 1.1)
    nonzero = np.flatnonzero(np.any(out != 0.0, axis=1))
    assert nonzero.tolist() == [28, 29]
    np.testing.assert_allclose(out.sum(axis=0), 0.0, atol=1e-16)
    x_i, x_j = points[28], points[29]
    r, rest_length = np.linalg.norm(x_j - x_i), 0.05
    u = (x_j - x_i) / r
    rate = u @ (out[29] - out[28])  # d/dt |x_j - x_i| along the correction
    assert rate < 0
    assert rate == pytest.approx(-(r - rest_length) * r, rel=1e-12)


def test_every_over_stretched_pair_shortens_when_pulled_uniformly():
    """Uniform 20 % stretch along x: every x edge over the trigger; the correction moves its two
    ends towards each other (to first order each pair shortens or, inside, keeps its length).
    """
    rest, pairs, lengths = _grid_pairs()
    points = rest * [1.2, 1.0, 1.0]
    out = dr_qp.stretching_correction(points, pairs, lengths, 1.1)
    diff = points[pairs[:, 1]] - points[pairs[:, 0]]
    u = diff / np.linalg.norm(diff, axis=1, keepdims=True)
    rate = np.einsum("pk,pk->p", u, out[pairs[:, 1]] - out[pairs[:, 0]])
    hit = dr_qp.stretch_ratios(points, pairs, lengths) > 1.1
    assert hit.sum() == 5 * 5  # the x edges
    # the edges at the two ends of each row shorten; interior edges are pulled both ways
    assert np.all(rate[hit] <= 1e-15) and np.any(rate[hit] < -1e-6)
    np.testing.assert_allclose(out.sum(axis=0), 0.0, atol=1e-15)


@settings(max_examples=80, deadline=None)
@given(
    points=hnp.arrays(np.float64, st.tuples(st.integers(2, 12), st.just(3)), elements=st.floats(-1.0, 1.0)),
    data=st.data(),
    threshold=st.floats(1.0, 2.0),
)
def test_correction_sums_to_zero_for_any_points_and_pairs(points, data, threshold):
    n = len(points)
    p = data.draw(st.integers(1, 20))
    i = data.draw(hnp.arrays(np.int64, p, elements=st.integers(0, n - 1)))
    offset = data.draw(hnp.arrays(np.int64, p, elements=st.integers(1, n - 1)))
    pairs = np.stack([i, (i + offset) % n], axis=1)
    lengths = data.draw(hnp.arrays(np.float64, p, elements=st.floats(0.01, 1.0)))
    out = dr_qp.stretching_correction(points, pairs, lengths, threshold)
    assert out.shape == (n, 3)
    np.testing.assert_allclose(out.sum(axis=0), 0.0, atol=1e-12)
    # linear and angular momentum-free to first order: the correction is a sum of opposite
    # forces along each pair's line, so sum x_i x c_i vanishes too
    np.testing.assert_allclose(np.cross(points, out).sum(axis=0), 0.0, atol=1e-12)
    # a pair contributes only when over the trigger
    ratio = dr_qp.stretch_ratios(points, pairs, lengths)
    touched = np.unique(pairs[ratio > threshold])
    untouched = np.setdiff1d(np.arange(n), touched)
    assert np.all(out[untouched] == 0.0)


def test_controller_stretching_gain_scales_the_term():
    """pinv mode is linear in b = Pdot + gain * Pdot_s (the paper's form, in the task's rows) and
    in the rates' gain (the default form): gain 2 doubles the stretching part.
    """
    rest = make_grid(6, 6)
    nodes = [[0, 1], [34, 35]]
    rng = np.random.default_rng(7)
    points = rest * [1.2, 1.0, 1.0]
    poses = poses_at(points[[0, 35]] + [0.0, 0.0, 0.01])
    velocity = rng.normal(0.0, 1e-3, points.shape)
    for form, unit in (("paper", 1.0), ("rates", 0.01)):  # 1/(m s) and 1/s; slow: no clamp
        config = dr_qp.ControllerConfig(stretching_form=form, rotation_length=0.0 if form == "paper" else 0.5)
        q = {
            gain: dr_qp.Controller(rest, nodes, config=config, stretching_gain=gain * unit)
            .step(points, poses, velocity)
            .twists
            for gain in (0.0, 1.0, 2.0)
        }
        assert np.abs(q[1.0] - q[0.0]).max() > 1e-4, form
        if form == "paper":
            np.testing.assert_allclose(q[2.0] - q[0.0], 2.0 * (q[1.0] - q[0.0]), atol=1e-12)
        # a higher trigger switches it off
        off = dr_qp.Controller(rest, nodes, config=config, stretching_threshold=1.3).step(points, poses, velocity)
        np.testing.assert_allclose(off.twists, q[0.0], atol=1e-15)
        assert off.stretched_pairs == 0


def test_rates_term_is_linear_in_its_rates_and_its_curvature_in_the_gain(monkeypatch):
    """The rates form adds omega R^T R to the Hessian (gain-independent) and omega R^T a to the
    gradient, a linear in the gain; its curvature adds a Hessian linear in the gain too, zero for
    a control period of 0.  Without the curvature the answer is affine in the gain.
    """
    from dr_qp.objective import Stretching

    rest = make_grid(6, 6)
    nodes = [[0, 1], [34, 35]]
    points = rest * [1.2, 1.0, 1.0]
    points[:, 1] += 0.002 * np.sin(7.0 * points[:, 0])  # pairs out of line: a curvature to see
    poses = poses_at(points[[0, 35]] + [0.0, 0.0, 0.01])
    velocity = np.random.default_rng(7).normal(0.0, 1e-3, points.shape)
    tick = dr_qp.Controller(rest, nodes).step(points, poses, velocity).tick
    h = {g: Stretching(gain=g).objective(tick) for g in (1.0, 2.0, 3.0)}
    flat = {g: Stretching(gain=g, control_period=0.0).objective(tick) for g in (1.0, 2.0, 3.0)}
    np.testing.assert_allclose(flat[1.0][0], flat[3.0][0], rtol=1e-12)  # R^T R: no gain in it
    np.testing.assert_allclose(flat[3.0][1] - flat[2.0][1], flat[2.0][1] - flat[1.0][1], rtol=1e-9, atol=1e-15)
    curvature = {g: h[g][0] - flat[g][0] for g in h}
    assert np.abs(curvature[1.0]).max() > 1e-3 * np.abs(flat[1.0][0]).max()
    np.testing.assert_allclose(curvature[3.0], 3.0 * curvature[1.0], rtol=1e-9, atol=1e-15)
    assert np.linalg.eigvalsh(curvature[1.0]).min() > -1e-12 * np.abs(curvature[1.0]).max()  # PSD
    n = 6 * len(nodes)
    monkeypatch.setattr(Stretching, "curvature", lambda self, tick, sep, excess, length: np.zeros((n, n)))
    q = [
        dr_qp.Controller(rest, nodes, stretching_gain=g).step(points, poses, velocity).twists
        for g in (0.01, 0.02, 0.03)
    ]
    assert np.abs(q[1] - q[0]).max() > 1e-4
    np.testing.assert_allclose(q[2] - q[1], q[1] - q[0], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(
    "args, name",
    [
        ((np.zeros((3, 3)), [[0, 3]], [1.0]), "pairs"),
        ((np.zeros((3, 3)), [[1, 1]], [1.0]), "pairs"),
        ((np.zeros((3, 3)), [[0, 1]], [1.0, 2.0]), "rest_lengths"),
        ((np.zeros((3, 3)), [[0, 1]], [0.0]), "rest_lengths"),
        ((np.zeros((3, 2)), [[0, 1]], [1.0]), "points"),
    ],
)
def test_bad_input_names_the_argument(args, name):
    with pytest.raises(dr_qp.InvalidInputError) as info:
        dr_qp.stretching_correction(*args)
    assert info.value.argument == name and str(info.value).startswith(name)


def test_threshold_below_one_is_rejected():
    with pytest.raises(dr_qp.InvalidInputError, match="threshold"):
        dr_qp.stretching_correction(np.zeros((2, 3)), [[0, 1]], [1.0], 0.9)
