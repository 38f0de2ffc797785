"""Sensing noise: zero-mean Gaussian noise by the Box-Muller transform from a seeded generator.

The paper adds Gaussian noise to every sensed node coordinate (std 2.5 cm on a cloth of length
10 Bullet units, i.e. 0.25 % of the cloth side).  The normal draws come from the generator's
*uniform* draws through the Box-Muller transform, as the reference did, so a run is reproduced
exactly from its seed.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._validation import FloatArray, as_array, as_scalar
from .errors import InvalidInputError

__all__ = ["box_muller", "add_sensing_noise", "PAPER_NOISE_FRACTION"]

#: Paper's sensing noise as a fraction of the cloth side (2.5 cm on a 10 m cloth).
PAPER_NOISE_FRACTION = 0.0025


def _generator(rng: Any) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (int, np.integer)):
        return np.random.default_rng(rng)
    raise InvalidInputError("rng", "a numpy.random.Generator or an integer seed", type(rng).__name__)


def box_muller(rng: Any, shape: tuple[int, ...] | int) -> FloatArray:
    """Standard normal draws of ``shape`` from uniform draws by the Box-Muller transform.

    ``z0 = sqrt(-2 ln u1) cos(2 pi u2)``, ``z1 = sqrt(-2 ln u1) sin(2 pi u2)`` with u1 in (0, 1].

    Args:
        rng: a ``numpy.random.Generator`` (or an integer seed for a new one).
        shape: output shape.

    Returns:
        Array of ``shape`` of independent N(0, 1) samples.
    """
    gen = _generator(rng)
    shape = (shape,) if isinstance(shape, (int, np.integer)) else tuple(shape)
    size = int(np.prod(shape))
    half = (size + 1) // 2
    u1 = 1.0 - gen.random(half)  # (0, 1]: log is finite
    u2 = gen.random(half)
    radius = np.sqrt(-2.0 * np.log(u1))
    angle = 2.0 * np.pi * u2
    z = np.concatenate([radius * np.cos(angle), radius * np.sin(angle)])[:size]
    return z.reshape(shape)


def add_sensing_noise(points: Any, std: float, rng: Any) -> FloatArray:
    """Sensed points: ``points`` plus Box-Muller Gaussian noise of standard deviation ``std``.

    Args:
        points: (N, 3) true positions, m.
        std: noise standard deviation per coordinate, m (0 returns a copy).
        rng: a seeded ``numpy.random.Generator``; it is advanced even when ``std`` is 0 so that
            runs with and without noise draw the same later numbers.

    Returns:
        (N, 3) noisy positions, m.
    """
    x = as_array("points", points, (None, 3))
    std = as_scalar("std", std, minimum=0.0)
    return x + std * box_muller(rng, x.shape)
