"""Stretching: the paper's term ``Pdot_s``, its rate form, the constrained rows, noise handling.

For every pair (i, j) of a pair set with rest length ``l_ij`` and current length
``r_ij = |x_j - x_i|``, a pair is *over-stretched* once ``r_ij > threshold * l_ij``.

* The paper's term (:func:`stretching_correction`): ``c = 0.5 (r_ij - l_ij)(x_j - x_i)`` is added
  to the desired velocity of point i and subtracted from point j.  It has units of m^2; the
  paper's equation (1) adds it to the task's desired point velocities, in the task's rows.
* The rate form (:func:`separation_rows`, :func:`stretching_rates`): every over-stretched pair
  gets a row of its own, ``u_ij^T (J_j - J_i) qdot = -gain (r_ij - threshold l_ij)``: the pair's
  predicted rate of lengthening, asked to bring it back to the trigger length at ``gain`` (1/s).
  The same pull along the pair as the paper's term, in m/s, with a weight of its own.
* The constrained QP's rows use the same ``u_ij^T (J_j - J_i)``, as a velocity damper.

Noise: a sensed pair length carries about ``sqrt(2) sigma`` of noise (``sigma`` per coordinate),
``sqrt(2) sigma / l`` relative.  :class:`PairFilter` low-passes the sensed pair vectors and
:func:`noise_baseline` gives the shortest pair whose filtered length noise stays well inside the
margin between rest length and trigger; :func:`dr_qp.baseline_pairs` builds such a pair set.
No Python loop over pairs or nodes.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ._validation import FloatArray, IntArray, as_array, as_lengths, as_pairs, as_points, as_scalar
from .errors import InvalidInputError
from .jacobian import fill_jacobian, rigidity_weights

__all__ = [
    "stretching_correction",
    "stretch_ratios",
    "separation_rows",
    "stretching_rates",
    "noise_baseline",
    "chain_threshold",
    "filter_factor",
    "PairFilter",
    "StretchPairs",
    "add_pair_correction",
]


def stretch_ratios(points: FloatArray, pairs: IntArray, rest_lengths: FloatArray) -> FloatArray:
    """Current over rest length (P,) of each pair; unchecked."""
    return np.linalg.norm(points[pairs[:, 1]] - points[pairs[:, 0]], axis=1) / rest_lengths


def add_pair_correction(
    n: int, diff: FloatArray, excess: FloatArray, i: IntArray, j: IntArray, out: FloatArray | None = None
) -> FloatArray:
    """``0.5 excess (x_j - x_i)`` added at i and subtracted at j (N, 3); unchecked.

    ``diff`` (H, 3) and ``excess`` (H,) of the over-stretched pairs only, ends ``i``, ``j`` (H,).
    """
    out = np.zeros((n, 3)) if out is None else out
    c = 0.5 * excess[:, None] * diff
    if len(c) <= 64:  # a few pairs: np.add.at is cheap to call (and slow per element)
        np.add.at(out, i, c)
        np.subtract.at(out, j, c)
        return out
    for axis in range(3):  # three coordinates, not a loop over nodes
        out[:, axis] += np.bincount(i, c[:, axis], n) - np.bincount(j, c[:, axis], n)
    return out


def stretching_correction(points: Any, pairs: Any, rest_lengths: Any, threshold: float = 1.1) -> FloatArray:
    """The paper's ``Pdot_s``: desired point motion that pulls over-stretched pairs together.

    Args:
        points: (N, 3) current positions, m.
        pairs: (P, 2) node index pairs (mesh edges, k-ring pairs or all pairs).
        rest_lengths: (P,) rest length of each pair, m.
        threshold: trigger ratio lambda (>= 1): a pair contributes once
            ``r_ij > threshold * l_ij`` (reference 1.1 in its accuracy tests).

    Returns:
        (N, 3) correction, m^2 (the paper's term; multiply by a gain in 1/(m s) for a
        velocity).  It sums to zero over the object and, to first order, shortens each
        over-stretched pair.
    """
    x = as_points("points", points)
    p = as_pairs("pairs", pairs, len(x))
    lengths = as_lengths("rest_lengths", rest_lengths, len(p))
    threshold = as_scalar("threshold", threshold, minimum=1.0)
    diff = x[p[:, 1]] - x[p[:, 0]]
    length = np.linalg.norm(diff, axis=1)
    hit = np.flatnonzero(length > threshold * lengths)
    return add_pair_correction(len(x), diff[hit], length[hit] - lengths[hit], p[hit, 0], p[hit, 1])


def _separation_rows(
    points: FloatArray,
    origins: FloatArray,
    w_trans: FloatArray,
    w_rot: FloatArray,
    i: IntArray,
    j: IntArray,
    unit: FloatArray,
) -> FloatArray:
    """``u^T (J_j - J_i)`` (H, 6G) for pairs (i, j) with unit vectors ``unit`` (H, 3); unchecked.

    Only the Jacobian rows of the pairs' ends are formed: (6H, 6G), never the full (3N, 6G).
    """
    g = origins.shape[0]
    ends = np.concatenate([i, j])
    j3 = fill_jacobian(
        np.empty((3 * len(ends), 6 * g)),
        points.take(ends, axis=0),
        origins,
        w_trans.take(ends, axis=0),
        w_rot.take(ends, axis=0),
    ).reshape(len(ends), 3, 6 * g)
    return pair_separation_rows(j3, unit)


def pair_separation_rows(end_rows: FloatArray, unit: FloatArray) -> FloatArray:
    """``u^T (J_j - J_i)`` (H, 6G) from the Jacobian rows of the pairs' ends; unchecked.

    Args:
        end_rows: (2H, 3, 6G) the rows of the first ends (i) then of the second ends (j), as a
            model's ``point_rows`` gives them.
        unit: (H, 3) unit vectors from i to j.
    """
    h = len(unit)
    return separation_from_relative(end_rows[h:] - end_rows[:h], unit)


def separation_from_relative(relative: FloatArray, unit: FloatArray) -> FloatArray:
    """``u^T (J_j - J_i)`` (H, 6G) from the pairs' relative rows ``J_j - J_i`` (H, 3, 6G); unchecked."""
    return np.einsum("pk,pkc->pc", unit, relative)


def separation_rows(
    points: Any,
    gripper_positions: Any,
    distances: Any,
    pairs: Any,
    k_trans: float = 14.0,
    k_rot: float = 14.0,
) -> FloatArray:
    """Predicted rate of lengthening of each pair per unit gripper twist.

    Row p is ``u_p^T (J_j - J_i)`` with ``u_p = (x_j - x_i) / |x_j - x_i|`` and ``J_i`` the
    (3, 6G) rows of point i in the diminishing-rigidity Jacobian: ``rows @ qdot`` is
    ``d|x_j - x_i|/dt`` as the model predicts it, m/s.

    Args:
        points: (N, 3) current positions, m.
        gripper_positions: (G, 3) gripper origins, m.
        distances: (N, G) rest distances (:func:`dr_qp.rest_distances`), m.
        pairs: (P, 2) node index pairs (distinct points now).
        k_trans: translational rigidity decay, 1/m.
        k_rot: rotational rigidity decay, 1/m.

    Returns:
        (P, 6G) rows.
    """
    x = as_points("points", points)
    o = as_points("gripper_positions", gripper_positions)
    d = as_array("distances", distances, (len(x), len(o)), finite=False)
    p = as_pairs("pairs", pairs, len(x))
    k_trans = as_scalar("k_trans", k_trans, minimum=0.0)
    k_rot = as_scalar("k_rot", k_rot, minimum=0.0)
    diff = x[p[:, 1]] - x[p[:, 0]]
    length = np.linalg.norm(diff, axis=1)
    if np.any(length <= 0):
        raise InvalidInputError("pairs", "pairs of points distinct now", "a pair of coincident points")
    unit = diff / length[:, None]
    return _separation_rows(
        x, o, rigidity_weights(d, k_trans), rigidity_weights(d, k_rot), p[:, 0].copy(), p[:, 1].copy(), unit
    )


def stretching_rates(lengths: Any, rest_lengths: Any, threshold: float, gain: float) -> FloatArray:
    """Desired rate of lengthening of each pair, m/s: ``-gain (r - threshold l)`` over the trigger, else 0.

    Args:
        lengths: (P,) current (or filtered) lengths, m.
        rest_lengths: (P,) rest lengths, m.
        threshold: trigger ratio (>= 1).
        gain: 1/s.

    Returns:
        (P,) rates (<= 0), m/s.
    """
    r = as_array("lengths", lengths, (None,))
    rest = as_lengths("rest_lengths", rest_lengths, len(r))
    threshold = as_scalar("threshold", threshold, minimum=1.0)
    gain = as_scalar("gain", gain, minimum=0.0)
    return -gain * np.maximum(r - threshold * rest, 0.0)


def filter_factor(control_period: float, time_constant: float) -> tuple[float, float]:
    """Step ``alpha`` of an exponential filter and the factor by which it shrinks white noise.

    ``y <- y + alpha (x - y)`` with ``alpha = 1 - exp(-control_period / time_constant)``; the
    standard deviation of filtered white noise is ``sqrt(alpha / (2 - alpha))`` times the input's.

    Returns:
        ``(alpha, noise_factor)``.
    """
    alpha = 1.0 - math.exp(-float(control_period) / float(time_constant))
    return alpha, math.sqrt(alpha / (2.0 - alpha))


def noise_baseline(sensing_noise: float, threshold: float = 1.1, noise_factor: float = 1.0) -> float:
    """Shortest pair whose sensed length noise cannot trigger the stretching term, m.

    A pair of rest length ``l`` has a sensed-length noise of ``sqrt(2) sigma_f / l`` relative to
    its length (``sigma_f = noise_factor * sensing_noise`` after filtering).  The baseline makes
    three standard deviations of it at most half the margin between rest length and trigger:
    ``l >= 6 sqrt(2) sigma_f / (threshold - 1)``.  With the paper's noise on a 0.5 m cloth
    (1.25 mm), the default filter (factor 0.31) and trigger 1.1: 3.3 cm.

    Args:
        sensing_noise: standard deviation per coordinate, m (>= 0).
        threshold: trigger ratio (> 1).
        noise_factor: how much the length filter shrinks the noise (:func:`filter_factor`).

    Returns:
        The baseline length, m (0 without noise).
    """
    sensing_noise = as_scalar("sensing_noise", sensing_noise, minimum=0.0)
    threshold = as_scalar("threshold", threshold, minimum=1.0, strict=True)
    noise_factor = as_scalar("noise_factor", noise_factor, minimum=0.0)
    return 6.0 * math.sqrt(2.0) * noise_factor * sensing_noise / (threshold - 1.0)


def chain_threshold(ratio: float, strain_scale: float) -> float:
    """Ratio of a pair at which its worst link reaches ``ratio``: ``1 + (ratio - 1) / strain_scale``.

    ``strain_scale``: how many times the pair's mean strain its worst link strains.

    A chain of links (the stretch pairs under sensing noise, :func:`dr_qp.baseline_pairs`)
    measures the mean strain of its links, and a cloth's strain gathers in the links at the edge
    of a grasp: 1.6 to 1.8 times the chain's mean, measured in the fold's over-stretch scenario
    at 25 x 25 and 5 mm of noise (docs' theory page, "Sensing noise").
    """
    return 1.0 + (float(ratio) - 1.0) / float(strain_scale)


class PairFilter:
    """Exponential low-pass filter of the sensed pair vectors ``x_j - x_i`` (P, 3).

    Filtering the vectors, not only their lengths, also steadies the directions ``u_ij`` that the
    stretching rows act along: with noisy directions, rows that agree on shortening a pair
    disagree at random about the other directions, and the grippers drift.

    Args:
        alpha: step in (0, 1] (1: no filtering); :func:`filter_factor` gives it from a time
            constant.

    The first :meth:`update` after construction or :meth:`reset` returns its input.
    """

    def __init__(self, alpha: float) -> None:
        self.alpha = as_scalar("alpha", alpha, minimum=0.0, strict=True)
        #: ticks a row may be away and still continue from its filtered value: one time constant
        self.memory = max(1, int(round(1.0 / self.alpha)))
        self.reset()

    def reset(self) -> None:
        """Forget the filtered vectors (e.g. after a re-grasp or a jump in sensing)."""
        self._state: FloatArray | None = None
        self._away: np.ndarray | None = None
        self._samples = 0

    @property
    def settled(self) -> bool:
        """Whether the filter has had :attr:`memory` samples (one time constant) since it started.

        Before, its output still carries most of one raw sample's noise, which the stretch pairs'
        baseline (:func:`noise_baseline`) does not allow for.
        """
        return self._samples >= self.memory

    def update(self, sample: FloatArray, valid: np.ndarray | None = None) -> FloatArray:
        """Filtered vectors after one more sample, same shape (e.g. (P, 3)), m.

        ``valid`` (P,) bool marks the rows sensed this tick (both ends of a pair seen); the
        others keep their filtered value.  A row that comes back after at most :attr:`memory`
        ticks continues from it (restarting from one raw sample would hand the stretching term
        unfiltered noise: with 10 % of the points unseen at random, a fifth of the pairs each
        tick); after longer it starts again from its sample.
        """
        if self._state is None or self._state.shape != sample.shape:
            self._samples = 0
            self._state = np.array(sample, dtype=np.float64)
            self._away = None if valid is None else np.where(valid, 0, self.memory + 1)
        elif valid is None and self._away is None:
            self._state += self.alpha * (sample - self._state)
        else:
            now = np.ones(len(sample), dtype=bool) if valid is None else valid
            away = np.zeros(len(sample), dtype=np.intp) if self._away is None else self._away
            step = np.where(now, np.where(away <= self.memory, self.alpha, 1.0), 0.0)
            self._state += step[:, None] * (sample - self._state)
            self._away = None if valid is None else np.where(now, 0, away + 1)
        self._samples += 1
        return self._state


class StretchPairs:
    """The stretch pairs for the sensing noise at hand, switched as an online noise estimate moves.

    Under noise the pairs must be long enough that noise cannot trigger the stretching term
    (:func:`noise_baseline`); without it they are the neighbour links.  An estimated noise
    changes over a run, so the pair set is chosen from baselines quantised to whole rest
    spacings (each built once, :func:`dr_qp.baseline_pairs`), longer as soon as the noise asks
    for it and shorter only once the noise has fallen to 3/4 of what the current set needs.
    Each switch restarts the pair filter.

    A chain's mean strain hides how much more its worst link strains, so chains are judged at
    :func:`chain_threshold` with ``strain_scale = concentration``: they trigger earlier, and are
    ``concentration`` times longer than :func:`noise_baseline` so that noise still takes at most
    half of their smaller margin.

    Args:
        rest_points: (N, 3) rest positions, m.
        links: (P, 2) the neighbour links (the pairs without noise).
        threshold: stretching trigger ratio.
        alpha: the pair filter's step; noise_factor: how much it shrinks noise
            (:func:`filter_factor`).
        fixed: always use ``links`` (the caller chose the pairs); only the filter follows the noise.
        concentration: how many times a chain's mean strain its worst link strains
            (``ControllerConfig.chain_concentration``; 1 judges chains like links).

    Attributes:
        pairs: (P, 2) the pairs in use; rest_lengths: (P,) theirs, m; i, j: (P,) their ends.
        strain_scale: ``concentration`` when the pairs are chains, else 1.
        filter: the :class:`PairFilter` of the pair vectors (None without noise).
    """

    def __init__(
        self,
        rest_points: FloatArray,
        links: IntArray,
        threshold: float,
        alpha: float,
        noise_factor: float,
        *,
        fixed: bool = False,
        concentration: float = 1.0,
    ) -> None:
        self.fixed = fixed
        self.concentration = as_scalar("concentration", concentration, minimum=1.0)
        self.rest_points = rest_points
        self.links = links
        self.threshold = threshold
        self.alpha = alpha
        self.noise_factor = noise_factor
        lengths = np.linalg.norm(rest_points[links[:, 1]] - rest_points[links[:, 0]], axis=1)
        self.spacing = float(np.median(lengths)) if len(lengths) else 0.0
        self._sets: dict[float, tuple[IntArray, FloatArray]] = {}
        self.baseline = 0.0
        self.noise = -1.0
        self.filter: PairFilter | None = None
        self.use(0.0, exact=True)

    def _chained(self, baseline: float) -> bool:
        """Whether pairs of this baseline (m) are chains of links rather than the links."""
        return baseline > 1.2 * self.spacing

    @property
    def strain_scale(self) -> float:
        """``concentration`` when the pairs in use are chains of links, else 1."""
        return self.concentration if self._chained(self.baseline) else 1.0

    def _pairs_for(self, baseline: float) -> tuple[IntArray, FloatArray]:
        if baseline not in self._sets:
            from .geometry import baseline_pairs

            pairs = baseline_pairs(self.rest_points, baseline, self.links) if self._chained(baseline) else self.links
            rest = np.linalg.norm(self.rest_points[pairs[:, 1]] - self.rest_points[pairs[:, 0]], axis=1)
            self._sets[baseline] = (pairs, rest)
        return self._sets[baseline]

    def use(self, noise: float, *, exact: bool = False) -> bool:
        """Choose the pair set for ``noise`` (m), exactly its baseline with ``exact``; True when it changed."""
        if noise == self.noise:
            return False
        need = noise_baseline(noise, self.threshold, self.noise_factor) if noise > 0 and not self.fixed else 0.0
        need = need * self.concentration if self._chained(need) else 0.0
        if not exact and need > 0:
            need = math.ceil(need / self.spacing) * self.spacing
        changed = self.noise < 0
        if exact or need > self.baseline or need < 0.75 * self.baseline:
            changed = changed or need != self.baseline
            self.baseline = need
        self.noise = noise
        want_filter = noise > 0
        if changed or want_filter != (self.filter is not None):
            self.filter = PairFilter(self.alpha) if want_filter else None
            changed = True
        pairs, rest = self._pairs_for(self.baseline)
        self.pairs, self.rest_lengths = pairs, rest
        self.i = np.ascontiguousarray(pairs[:, 0])
        self.j = np.ascontiguousarray(pairs[:, 1])
        return changed
