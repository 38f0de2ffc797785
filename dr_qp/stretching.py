"""The stretching term ``Pdot_s`` of equation (1) and the stretching rows of the constrained QP.

For every pair (i, j) with rest length ``l_ij`` and current length ``r_ij = |x_j - x_i|``, when
``r_ij > threshold * l_ij`` the correction ``c = 0.5 (r_ij - l_ij)(x_j - x_i)`` is added to point
i and subtracted from point j (DESIGN.md section 1; the reference used threshold 1.1 to 1.17 for
cloth).  The accumulation uses ``np.bincount``: no Python loop over pairs or nodes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._validation import FloatArray, IntArray, as_pairs, as_points, as_scalar
from .geometry import _as_lengths

__all__ = ["stretching_correction", "stretch_ratios", "overstretched"]


def stretch_ratios(points: FloatArray, pairs: IntArray, rest_lengths: FloatArray) -> FloatArray:
    """Current over rest length (P,) of each pair; unchecked."""
    return np.linalg.norm(points[pairs[:, 1]] - points[pairs[:, 0]], axis=1) / rest_lengths


def overstretched(points: FloatArray, pairs: IntArray, rest_lengths: FloatArray, threshold: float) -> IntArray:
    """Indices of the pairs whose ratio exceeds ``threshold``; unchecked."""
    return np.flatnonzero(stretch_ratios(points, pairs, rest_lengths) > threshold)


def _correction(points: FloatArray, pairs: IntArray, rest_lengths: FloatArray, threshold: float) -> FloatArray:
    """Unchecked stretching correction (N, 3)."""
    n = len(points)
    diff = points[pairs[:, 1]] - points[pairs[:, 0]]
    length = np.linalg.norm(diff, axis=1)
    hit = np.flatnonzero(length > threshold * rest_lengths)
    out = np.zeros((n, 3))
    if hit.size == 0:
        return out
    c = 0.5 * (length[hit] - rest_lengths[hit])[:, None] * diff[hit]
    i, j = pairs[hit, 0], pairs[hit, 1]
    for axis in range(3):  # three coordinates, not a loop over nodes
        out[:, axis] = np.bincount(i, c[:, axis], n) - np.bincount(j, c[:, axis], n)
    return out


def stretching_correction(points: Any, pairs: Any, rest_lengths: Any, threshold: float = 1.1) -> FloatArray:
    """Desired point motion that pulls over-stretched pairs together (the paper's ``Pdot_s``).

    Args:
        points: (N, 3) current positions, m.
        pairs: (P, 2) node index pairs (mesh edges, k-ring pairs or all pairs).
        rest_lengths: (P,) rest length of each pair, m.
        threshold: trigger ratio lambda (>= 1): a pair contributes once
            ``r_ij > threshold * l_ij`` (reference 1.1 in its accuracy tests).

    Returns:
        (N, 3) correction; it sums to zero over the object and, to first order, shortens each
        over-stretched pair.
    """
    x = as_points("points", points)
    p = as_pairs("pairs", pairs, len(x))
    lengths = _as_lengths("rest_lengths", rest_lengths, len(p))
    threshold = as_scalar("threshold", threshold, minimum=1.0)
    return _correction(x, p, lengths, threshold)
