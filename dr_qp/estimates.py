"""Online estimates from a stream of sensed points: the sensing noise and the model's gain.

:class:`NoiseEstimate` measures white sensing noise from how each point's offset to its
neighbours changes from tick to tick; :class:`GainEstimate` measures how much the object moves
per unit of the motion the model predicts.  :class:`dr_qp.sensing.PointTracker` uses both (docs'
Sensing page).  All of it is vectorised over the points.
"""

from __future__ import annotations

import math

import numpy as np

from ._validation import BoolArray, FloatArray, IntArray

__all__ = [
    "NoiseEstimate",
    "GainEstimate",
    "noise_from_differences",
    "noise_floor",
    "neighbour_table",
    "fast_median",
    "SAMPLE",
    "NOISE_STRIDE",
    "MAD_TO_STD",
]

#: Points at most in the noise estimate's and the outlier gate's robust scales (spread over the object).
SAMPLE = 256

#: The noise estimate looks at two consecutive frames out of this many.
NOISE_STRIDE = 4

#: The normal distribution's ratio of standard deviation to median absolute value.
MAD_TO_STD = 1.482602218505602


def fast_median(values: FloatArray) -> float:
    """The median of a non-empty 1-D array (``np.partition``: half ``np.median``'s cost on a few hundred)."""
    k = len(values) // 2
    if len(values) % 2:
        return float(np.partition(values, k)[k])
    part = np.partition(values, (k - 1, k))
    return 0.5 * float(part[k - 1] + part[k])


def noise_from_differences(differences: FloatArray, variance_factor: FloatArray | float = 1.0) -> float:
    """Robust standard deviation of white sensing noise per coordinate from differences of it, m.

    ``differences`` are linear combinations of the noise whose variance is ``variance_factor``
    times ``sigma^2`` (for example 2 (1 + 1/d) for the change over one tick of a point's
    offset from the mean of its d neighbours, :class:`NoiseEstimate`).  Each is divided by the
    square root of its factor, and the median absolute value makes the estimate robust to the
    few that something else moved (a crease that forms, an outlier):
    ``1.4826 median |d / sqrt(f)|``.

    Args:
        differences: (K,) or (K, 3), m (NaN entries ignored).
        variance_factor: scalar or (K,) factor of each row.

    Returns:
        The estimate, m (0 for no data).
    """
    d = np.asarray(differences, dtype=np.float64)
    f = np.sqrt(np.asarray(variance_factor, dtype=np.float64))
    d = np.abs(d / (f[:, None] if d.ndim == 2 and f.ndim == 1 else f)).ravel()
    d = d[np.isfinite(d)]
    if d.size == 0:
        return 0.0
    return MAD_TO_STD * fast_median(d)


def neighbour_table(n_points: int, links: IntArray) -> tuple[IntArray, BoolArray]:
    """Each point's linked neighbours as a padded index table.

    Args:
        n_points: N.
        links: (P, 2) point index pairs.

    Returns:
        ``(table (N, W), real (N, W))``: row i lists i's neighbours, padded with i itself up to
        the largest degree W (at least 1); ``real`` marks the entries that are neighbours.
    """
    links = np.asarray(links, dtype=np.intp).reshape(-1, 2)
    ends = np.concatenate([links, links[:, ::-1]])  # both directions
    ends = ends[np.argsort(ends[:, 0], kind="stable")]
    degree = np.bincount(ends[:, 0], minlength=n_points)
    width = max(1, int(degree.max()) if len(ends) else 1)
    start = np.concatenate([[0], np.cumsum(degree)[:-1]])
    slot = np.arange(len(ends)) - start[ends[:, 0]]
    table = np.tile(np.arange(n_points)[:, None], (1, width))
    table[ends[:, 0], slot] = ends[:, 1]
    real = np.zeros(table.shape, dtype=bool)
    real[ends[:, 0], slot] = True
    return table, real


class NoiseEstimate:
    """Online estimate of white sensing noise from how each point's offset to its neighbours changes.

    A point's offset from the mean of its neighbours, ``x_i - mean_j x_j`` (a graph Laplacian
    over the object's links), does not move when the object translates, and changes slowly as
    it bends; its change over one tick is almost only noise, of variance ``2 (1 + 1/d_i)
    sigma^2`` for ``d_i`` neighbours.  The robust scale of those changes
    (:func:`noise_from_differences`) is averaged over ``time_constant``.  Measured on a
    noise-free 25 x 25 fold, while the cloth swung in a limit cycle: at most 0.03 mm, where the
    second difference in time of the points gave up to 0.66 mm; with 1.25 and 5 mm of noise the
    estimate was within 13 % of the truth on every tick.

    The estimate is taken on a fixed sample of at most :data:`SAMPLE` points spread over the
    object (a robust scale of 768 numbers is within a few percent of one of all), on two
    consecutive frames of every :data:`NOISE_STRIDE` (the average spans 50 ticks), so that it
    costs the same at any object size and little per tick.

    Args:
        n_points: N.
        links: (P, 2) the object's neighbour links.
        keep: the average's factor per tick, ``exp(-period / time_constant)``.
    """

    def __init__(self, n_points: int, links: IntArray, keep: float) -> None:
        table, real = neighbour_table(n_points, links)
        degree = real.sum(axis=1)
        sample = np.unique(np.linspace(0, n_points - 1, min(n_points, SAMPLE)).round().astype(np.intp))
        sample = sample[degree[sample] > 0]
        self.sample = sample
        self.neighbours = table[sample]  # (S, width)
        self.real = real[sample]
        self.inv = 1.0 / degree[sample]
        self.own = 1.0 + self.inv * (~self.real).sum(axis=1)  # 1 + pads / degree
        self._all = np.ones(len(sample), dtype=bool)
        self.factor = 2.0 * (1.0 + self.inv)
        self.keep = keep**NOISE_STRIDE  # one update per stride
        self.reset()

    def reset(self) -> None:
        """Forget the last offsets and the average."""
        self._frame = 0
        self._offset: FloatArray | None = None
        self._valid: BoolArray | None = None
        self.variance = math.nan

    def update(self, points: FloatArray, believed: BoolArray) -> float:
        """One more frame (N, 3), with the points to believe (N,); returns the estimate, m (NaN before two)."""
        phase = self._frame % NOISE_STRIDE
        self._frame += 1
        if phase > 1:  # between two looks
            return math.sqrt(self.variance) if math.isfinite(self.variance) else math.nan
        if phase == 0:
            self._offset = None
        # x_i - mean_j x_j; a pad is the point itself, so the pads' sum is taken back out
        total = points[self.neighbours[:, 0]]
        for k in range(1, self.neighbours.shape[1]):
            total = total + points[self.neighbours[:, k]]
        offset = self.own[:, None] * points[self.sample] - self.inv[:, None] * total
        if believed.all():  # the common case
            valid = self._all
        else:
            valid = believed[self.sample] & (believed[self.neighbours] | ~self.real).all(axis=1)
        if self._offset is not None and self._valid is not None:
            both = valid & self._valid
            if both.sum() >= 3:
                sigma = noise_from_differences(offset[both] - self._offset[both], self.factor[both])
                var = sigma * sigma
                self.variance = (
                    var if not math.isfinite(self.variance) else self.keep * self.variance + (1 - self.keep) * var
                )
        self._offset, self._valid = offset, valid
        return math.sqrt(self.variance) if math.isfinite(self.variance) else math.nan


def noise_floor(spacing: float, threshold: float) -> float:
    """Sensing noise below which it cannot trigger the stretching term on neighbour pairs, m.

    Six standard deviations of a neighbour pair's unfiltered length noise, ``6 sqrt(2) sigma``,
    within half the margin ``(threshold - 1) spacing``: ``sigma <= (threshold - 1) spacing /
    (12 sqrt(2))`` (0.12 mm on a 25 x 25, 0.5 m cloth at trigger 1.1).  An estimate below it is
    treated as no noise, so that a clean sensor gives the noise-free controller exactly.
    """
    return (threshold - 1.0) * spacing / (12.0 * math.sqrt(2.0))


class GainEstimate:
    """The model's gain: how much the object moves per unit of predicted motion (one scalar).

    ``g = (sum <dx_seen, dx_pred> + c) / (sum |dx_pred|^2 + c)``, exponentially forgotten with
    time constant ``time_constant`` (s), with a prior of weight ``c`` at 1 so that an object at
    rest leaves the model as it is.  Sensing noise in ``dx_seen`` averages out of the numerator;
    the estimate is clipped to ``[1 / clip, clip]``.

    Args:
        period: control period, s.
        time_constant: forgetting time, s.
        prior: ``c``, m^2 of predicted motion per tick that count as one observation of gain 1.
        clip: largest factor either way.
    """

    def __init__(self, period: float, time_constant: float, prior: float, clip: float = 4.0) -> None:
        self.keep = math.exp(-period / time_constant)
        self.prior = prior
        self.clip = clip
        self.reset()

    def reset(self) -> None:
        """Forget everything: the gain is 1 again."""
        self._num = 0.0
        self._den = 0.0
        self.value = 1.0

    def update(self, seen: FloatArray, predicted: FloatArray) -> float:
        """One more tick: ``seen`` and ``predicted`` (K, 3) point motions over it, m."""
        self._num = self.keep * self._num + float(np.einsum("ij,ij->", seen, predicted))
        self._den = self.keep * self._den + float(np.einsum("ij,ij->", predicted, predicted))
        c = self.prior
        self.value = float(np.clip((self._num + c) / (self._den + c), 1.0 / self.clip, self.clip))
        return self.value
