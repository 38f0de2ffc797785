"""Sensing noise and the stretching term: noise must not fire it, real over-stretch must."""

from __future__ import annotations

import numpy as np
import pytest

import dr_qp

PAPER_NOISE = 0.00125  # m: 0.25 % of a 0.5 m side


def _grid(n: int = 25, side: float = 0.5) -> np.ndarray:
    """(n^2, 3) rest grid in the x-z plane, node r * n + c."""
    s = np.linspace(-side / 2, side / 2, n)
    x, z = np.meshgrid(s, 1.0 - (s + side / 2))
    return np.stack([x.ravel(), np.zeros(n * n), z.ravel()], axis=1)


def _ticks(controller, points, rng, noise, ticks=150, **kwargs):  # type: ignore[no-untyped-def]
    n = len(points)
    poses = np.array([[*points[a[0]], 0.0, 0.0, 0.0, 1.0] for a in controller.gripper_nodes])
    velocity = np.zeros((n, 3))
    weights = np.ones(n)
    out = []
    for _ in range(ticks):
        sensed = dr_qp.add_sensing_noise(points, noise, rng)
        out.append(controller.step(sensed, poses, velocity, weights, **kwargs))
    return out


def test_noise_baseline_and_filter_factor() -> None:
    alpha, factor = dr_qp.filter_factor(0.01, 0.05)
    assert alpha == pytest.approx(1 - np.exp(-0.2)) and factor == pytest.approx(np.sqrt(alpha / (2 - alpha)))
    # 6 sqrt(2) sigma_f / (lambda - 1): 3.3 cm at the paper's noise, four times that at 4x
    assert dr_qp.noise_baseline(PAPER_NOISE, 1.1, factor) == pytest.approx(0.0335, abs=5e-4)
    assert dr_qp.noise_baseline(4 * PAPER_NOISE, 1.1, factor) == pytest.approx(4 * 0.0335, abs=2e-3)
    assert dr_qp.noise_baseline(0.0) == 0.0
    with pytest.raises(dr_qp.InvalidInputError, match="threshold"):
        dr_qp.noise_baseline(0.001, 1.0)


def test_pair_filter_shrinks_white_noise_by_its_factor() -> None:
    rng = np.random.default_rng(3)
    alpha, factor = dr_qp.filter_factor(0.01, 0.05)
    filt = dr_qp.PairFilter(alpha)
    out = np.array([filt.update(rng.standard_normal((200, 3))).copy() for _ in range(400)])[100:]
    assert out.std() == pytest.approx(factor, rel=0.1)
    filt.reset()
    first = np.ones((2, 3))
    assert np.array_equal(filt.update(first), first)  # after a reset the first sample passes


def test_baseline_pairs_are_straight_chains_that_cover_the_grid() -> None:
    rest = _grid(25)
    spacing = 0.5 / 24
    pairs = dr_qp.baseline_pairs(rest, 3.2 * spacing)
    lengths = dr_qp.pair_lengths(rest, pairs)
    np.testing.assert_allclose(lengths, 4 * spacing, rtol=1e-9)  # 4 links: the first chain >= 3.2 spacings
    d = rest[pairs[:, 1]] - rest[pairs[:, 0]]
    assert np.all((np.abs(d[:, 0]) < 1e-12) | (np.abs(d[:, 2]) < 1e-12))  # along rows or columns
    assert len(pairs) == 2 * 25 * (25 - 4)  # every row and column chain of 4 links, once
    assert set(pairs.ravel()) == set(range(25 * 25))  # every node, corners and grasps included


def test_sensing_noise_does_not_fire_the_stretching_term_at_rest() -> None:
    """A 25 x 25 cloth at rest sensed with the paper's noise: a neighbour pair's length has 8.5 %
    noise, so the plain 1.1 trigger fires at random; told the noise, or estimating it (the
    default), the controller does not.
    """
    rest = _grid(25)
    nodes = [[0, 1, 25, 26], [23, 24, 48, 49]]
    kw = {"mode": "qp", "solver": "daqp", "formulation": "constrained"}
    blind = dr_qp.Controller(rest, nodes, noise_estimation=False, **kw)
    told = dr_qp.Controller(rest, nodes, sensing_noise=PAPER_NOISE, **kw)
    undeclared = dr_qp.Controller(rest, nodes, **kw)
    a = _ticks(blind, rest, np.random.default_rng(1), PAPER_NOISE)
    b = _ticks(told, rest, np.random.default_rng(1), PAPER_NOISE)
    c = _ticks(undeclared, rest, np.random.default_rng(1), PAPER_NOISE)
    assert np.mean([t.stretched_pairs > 0 for t in a]) > 0.9  # spurious, almost every tick
    assert sum(t.stretched_pairs for t in b[20:]) == 0 and all(t.n_rows == 0 for t in b[20:])
    # the estimate: within 20 % of the truth after 20 ticks, and then the declared run's pairs
    assert all(abs(t.sensing.noise_estimate / PAPER_NOISE - 1) < 0.2 for t in c[20:])
    assert sum(t.stretched_pairs for t in c[20:]) == 0 and all(t.n_rows == 0 for t in c[20:])


@pytest.mark.parametrize("factor", [1, 4])
def test_real_overstretch_still_fires_under_noise(factor: int) -> None:
    """The same cloth stretched 15 % along x, below the allowed 1.2: with the noise handled, the
    term and the rows fire on every tick once the filter has settled.
    """
    rest = _grid(25)
    nodes = [[0, 1, 25, 26], [23, 24, 48, 49]]
    stretched = rest * [1.15, 1.0, 1.0]
    told = dr_qp.Controller(
        rest, nodes, mode="qp", solver="daqp", formulation="constrained", sensing_noise=factor * PAPER_NOISE
    )
    out = _ticks(told, stretched, np.random.default_rng(2), factor * PAPER_NOISE, ticks=60)
    assert all(c.stretched_pairs > 0.3 * len(told.pairs) and c.n_rows > 0 for c in out[20:])  # about the x half
    assert all(c.max_stretch_ratio > 1.1 for c in out[20:])


def test_chain_threshold() -> None:
    assert dr_qp.chain_threshold(1.1, 1.0) == pytest.approx(1.1)
    assert dr_qp.chain_threshold(1.1, 1.5) == pytest.approx(1 + 0.1 / 1.5)
    assert dr_qp.chain_threshold(1.15, 2.0) == pytest.approx(1.075)
    with pytest.raises(dr_qp.InvalidInputError, match="chain_concentration"):
        dr_qp.ControllerConfig(chain_concentration=0.5)


def test_chains_are_judged_at_their_worst_link() -> None:
    """Under 4x the paper's noise the pairs are chains of links.  A cloth stretched 8.5 % along x
    is below the links' 1.1 trigger, but a chain's worst link strains more than its mean: by
    default (``chain_concentration`` 1.5) the x chains trigger at 1.067, and they fire; judged like
    links (1) they mostly do not.  The default chains are also 1.5 times longer, so that noise
    keeps to half of their smaller margin.
    """
    rest = _grid(25)
    nodes = [[0, 1, 25, 26], [23, 24, 48, 49]]
    stretched = rest * [1.085, 1.0, 1.0]
    noise = 4 * PAPER_NOISE
    default = dr_qp.Controller(rest, nodes, sensing_noise=noise)
    as_links = dr_qp.Controller(rest, nodes, sensing_noise=noise, chain_concentration=1.0)
    assert default.stretch_baseline > 1.4 * as_links.stretch_baseline > 0
    a = _ticks(default, stretched, np.random.default_rng(4), noise, ticks=60)
    b = _ticks(as_links, stretched, np.random.default_rng(4), noise, ticks=60)
    # the x chains are half of the pairs; 1.085 is 1.7 of their noise's deviations over 1.067
    assert np.mean([c.stretched_pairs / len(default.pairs) for c in a[20:]]) > 0.4
    # ... and 0.9 deviations under 1.1 for the shorter chains judged like links
    assert np.mean([c.stretched_pairs / len(as_links.pairs) for c in b[20:]]) < 0.2
    at_rest = _ticks(dr_qp.Controller(rest, nodes, sensing_noise=noise), rest, np.random.default_rng(5), noise)
    assert sum(c.stretched_pairs for c in at_rest[20:]) == 0  # noise alone still does not fire them
