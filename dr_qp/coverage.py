"""The coverage task of the diminishing-rigidity benchmarks: cover a set of points with the object.

The task of the rope-around-a-cylinder and cloth-over-a-table experiments of the Berenson group's
reference code, UM-ARM-Lab's smmap (``src/task_specification.cpp``:
``CalculateErrorWithTheshold`` and ``CalculateObjectErrorCorrectionDeltaWithThreshold``):

* for each cover point, the nearest object point is found;
* the error is the sum over cover points of that distance, counted only where it is at least
  the threshold;
* each cover point farther than the threshold adds ``cover point - nearest point`` to its nearest
  point's desired delta, and that point's weight is the largest such distance.

The library's departures: the desired delta is a velocity (``gain`` times the delta, 1/s), as the
symmetry task's, and points not seen this tick (NaN rows) are never anybody's nearest point (their
velocity and weight are 0).  The reference measures Euclidean distance; a geodesic coverage around
obstacles (the reference's Dijkstra variant) is not implemented.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._validation import FloatArray, IntArray, as_points, as_scalar
from .sensing import as_sensed

__all__ = ["CoverageTask"]


class CoverageTask:
    """Desired point velocities and weights that bring the object over a set of cover points.

    Args:
        cover_points: (C, 3) the points to cover, m.
        threshold: distance below which a cover point counts as covered, m (the reference: 0.01
            for the rope around a cylinder, 0.002 for the cloth tasks).
        gain: desired velocity per metre of delta, 1/s (``1 / (3 * control period)`` is the
            symmetry task's choice on the fold: 33 /s at 100 Hz).

    Attributes:
        cover_points: (C, 3) as given.
    """

    def __init__(self, cover_points: Any, threshold: float, gain: float = 10.0) -> None:
        self.cover_points = as_points("cover_points", cover_points)
        self.threshold = as_scalar("threshold", threshold, minimum=0.0)
        self.gain = as_scalar("gain", gain, minimum=0.0, strict=True)

    def nearest(self, points: Any) -> tuple[FloatArray, IntArray]:
        """Each cover point's distance to its nearest seen point (C,), m, and that point's index (C,).

        ``points`` (N, 3), NaN rows for points not seen; with no point seen the distances are
        ``inf`` and the indices -1.
        """
        return self._nearest(as_sensed("points", points))

    def _nearest(self, x: FloatArray) -> tuple[FloatArray, IntArray]:
        """:meth:`nearest` of checked points."""
        seen = np.flatnonzero(~np.isnan(x[:, 0]))
        if seen.size == 0:
            c = len(self.cover_points)
            return np.full(c, np.inf), np.full(c, -1, dtype=np.intp)
        from scipy.spatial import cKDTree  # lazily: scipy is slow to import

        dist, k = cKDTree(x[seen]).query(self.cover_points)
        return np.asarray(dist, dtype=np.float64), seen[np.asarray(k, dtype=np.intp)]

    def error(self, points: Any) -> float:
        """The coverage error: the sum of the distances to the nearest point that are at least the threshold, m.

        NaN when no point is seen.
        """
        dist, _ = self._nearest(as_sensed("points", points))
        if not np.isfinite(dist).any():
            return float("nan")
        return float(dist[dist >= self.threshold].sum())

    def command(self, points: Any) -> tuple[FloatArray, FloatArray]:
        """Desired point velocity and weights for the controller.

        Args:
            points: (N, 3) sensed positions, m; NaN rows for points not seen.

        Returns:
            ``(point_velocity (N, 3) m/s, weights (N,))``: ``gain`` times the sum of
            ``cover point - point`` over the uncovered cover points a point is nearest to, and
            the largest of those distances as its weight (0 elsewhere).
        """
        x = as_sensed("points", points)
        n = len(x)
        velocity = np.zeros((n, 3))
        weights = np.zeros(n)
        dist, k = self._nearest(x)
        far = np.flatnonzero((dist > self.threshold) & (k >= 0))
        if far.size == 0:
            return velocity, weights
        owner = k[far]
        delta = self.cover_points[far] - x[owner]
        for axis in range(3):  # three coordinates, not a loop over points
            velocity[:, axis] = np.bincount(owner, delta[:, axis], n)
        velocity *= self.gain
        np.maximum.at(weights, owner, dist[far])
        return velocity, weights
