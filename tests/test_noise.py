"""Sensing noise: Box-Muller normals from a seeded generator's uniform draws."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

import dr_qp

N = 100_000


def test_same_seed_same_draws_different_seeds_differ():
    a = dr_qp.box_muller(np.random.default_rng(42), (1000, 3))
    b = dr_qp.box_muller(np.random.default_rng(42), (1000, 3))
    c = dr_qp.box_muller(np.random.default_rng(43), (1000, 3))
    np.testing.assert_array_equal(a, b)
    assert a.shape == (1000, 3)
    assert np.mean(a != c) > 0.99
    np.testing.assert_array_equal(dr_qp.box_muller(7, 10), dr_qp.box_muller(np.random.default_rng(7), 10))


@pytest.mark.parametrize("size", [N, N + 1])
def test_draws_are_the_box_muller_transform_of_the_uniform_draws(size):
    z = dr_qp.box_muller(np.random.default_rng(3), size)
    gen = np.random.default_rng(3)
    half = (size + 1) // 2
    u1 = 1.0 - gen.random(half)
    u2 = gen.random(half)
    radius = np.sqrt(-2.0 * np.log(u1))
    expected = np.concatenate([radius * np.cos(2 * np.pi * u2), radius * np.sin(2 * np.pi * u2)])[:size]
    np.testing.assert_array_equal(z, expected)


def test_standard_normal_statistics():
    z = dr_qp.box_muller(np.random.default_rng(0), N)
    assert abs(z.mean()) < 5 / np.sqrt(N)
    assert abs(z.std() - 1.0) < 5 / np.sqrt(2 * N)
    assert abs(stats.skew(z)) < 5 * np.sqrt(6 / N)
    assert abs(stats.kurtosis(z)) < 5 * np.sqrt(24 / N)
    assert stats.kstest(z, "norm").pvalue > 1e-3
    assert np.all(np.isfinite(z))
    # the cosine and sine halves are independent normals too
    half = N // 2
    assert abs(np.corrcoef(z[:half], z[half:])[0, 1]) < 5 / np.sqrt(half)


def test_add_sensing_noise_statistics_and_reproducibility():
    points = np.random.default_rng(1).uniform(-1, 1, (N // 3, 3))
    std = 0.00125  # the paper's 0.25 % of a 0.5 m cloth
    assert dr_qp.PAPER_NOISE_FRACTION * 0.5 == pytest.approx(std)
    noisy = dr_qp.add_sensing_noise(points, std, np.random.default_rng(5))
    again = dr_qp.add_sensing_noise(points, std, np.random.default_rng(5))
    other = dr_qp.add_sensing_noise(points, std, np.random.default_rng(6))
    np.testing.assert_array_equal(noisy, again)
    assert np.mean(noisy != other) > 0.99
    err = (noisy - points).ravel()
    assert abs(err.mean()) < 5 * std / np.sqrt(err.size)
    assert abs(err.std() / std - 1.0) < 5 / np.sqrt(2 * err.size)
    for axis in range(3):  # every coordinate gets noise of the same spread
        assert abs((noisy - points)[:, axis].std() / std - 1.0) < 0.03
    # the noise is std times the Box-Muller draws of the same generator
    np.testing.assert_array_equal(noisy, points + std * dr_qp.box_muller(np.random.default_rng(5), points.shape))


def test_generator_advances_between_ticks_and_even_without_noise():
    points = np.zeros((10, 3))
    gen = np.random.default_rng(9)
    first = dr_qp.add_sensing_noise(points, 0.01, gen)
    second = dr_qp.add_sensing_noise(points, 0.01, gen)
    assert not np.array_equal(first, second)
    silent, loud = np.random.default_rng(11), np.random.default_rng(11)
    out = dr_qp.add_sensing_noise(points + 1.0, 0.0, silent)
    np.testing.assert_array_equal(out, points + 1.0)
    dr_qp.add_sensing_noise(points, 0.01, loud)
    assert silent.random() == loud.random()  # both advanced by the same number of draws


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda: dr_qp.add_sensing_noise(np.zeros((4, 3)), -0.1, 0), "std"),
        (lambda: dr_qp.add_sensing_noise(np.zeros((4, 2)), 0.1, 0), "points"),
        (lambda: dr_qp.add_sensing_noise(np.full((4, 3), np.nan), 0.1, 0), "points"),
        (lambda: dr_qp.add_sensing_noise(np.zeros((4, 3)), 0.1, "seed"), "rng"),
        (lambda: dr_qp.box_muller(1.5, 3), "rng"),
    ],
)
def test_bad_input_names_the_argument(call, name):
    with pytest.raises(dr_qp.InvalidInputError) as info:
        call()
    assert info.value.argument == name
    assert isinstance(info.value, ValueError)
