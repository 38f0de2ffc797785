"""What a real camera gives, and what the controller makes of it: the point tracker.

A pipeline passes the points its camera and tracker give.  They are noisy (1 to 5 mm per
coordinate is usual for a tracked RGB-D point, and nobody may say how noisy), some jump for one
frame (a depth camera's flying pixels at edges), some are not seen (NaN rows: the inner layer of
a folded cloth, points behind a gripper), frames are late (a camera and tracker are 30 to 60 ms
old) and some repeat (a tracker that gives its last answer again).  :class:`PointTracker` keeps
one estimate of every point per tick from that, with the model's prediction of what the sent
twists did:

* **unseen** (NaN) rows are predicted from the model for up to ``unseen_horizon`` s, then
  unknown: an unknown point leaves the task and the stretching pairs;
* **outliers**: a seen point farther from its prediction than the gate (``outlier_gate``
  robust standard deviations of the tick-to-tick residuals, and at least a quarter of the rest
  spacing) is not believed for that frame; a jump that the next frame confirms is real motion
  and is taken;
* **noise** is estimated online (:class:`NoiseEstimate`) from how each point's offset to its
  neighbours changes from tick to tick, and used as if it had been declared;
* **latency** (``sensing_latency``): the estimate is carried forward over it with the model and
  the twists the controller sent since the frame was taken, and with each point's own recent
  motion that those twists do not explain (the user's hand, the object settling), averaged over
  ``drift_time``;
* **stale** frames (the last one's bytes repeated) bring nothing new: the estimate is the frame as it
  is (the fold measured them harmless), and neither the gate nor the estimates learn from it;
* the **model's gain** (actual over predicted motion, one scalar, :class:`GainEstimate`) is
  measured online; the controller scales its Jacobian by it, so the loop gain per tick is what
  the task asked for, whatever the object does (docs' Sensing page).

All of it is vectorised over the points (no Python loop over nodes).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from ._validation import BoolArray, FloatArray, IntArray, as_array
from .errors import InvalidInputError
from .estimates import (
    SAMPLE,
    GainEstimate,
    NoiseEstimate,
    fast_median,
    neighbour_table,
    noise_floor,
    noise_from_differences,  # noqa: F401  (importable from here, as before)
)
from .geometry import row_norms

__all__ = ["PointTracker", "TrackerReport", "as_sensed"]
# NoiseEstimate, GainEstimate, noise_from_differences and noise_floor live in dr_qp.estimates and
# stay importable from here (imported above).


def as_sensed(name: str, value: object, n: int | None = None) -> FloatArray:
    """(n, 3) sensed points (any number with ``n=None``): finite rows, or NaN rows for points not seen this tick.

    A row with some but not all coordinates NaN, or an infinite entry, is refused: a camera
    either saw a point or did not.
    """
    arr = as_array(name, value, (n, 3), finite=False)
    if np.isfinite(arr).all():  # every point seen: one pass
        return arr
    if np.isinf(arr).any():
        bad = np.argwhere(np.isinf(arr))
        raise InvalidInputError(
            name,
            "finite rows, or NaN rows for unseen points",
            f"{len(bad)} infinite entries, first at index {tuple(bad[0])}",
        )
    nan = np.isnan(arr)
    partial = nan.any(axis=1) & ~nan.all(axis=1)
    if partial.any():
        rows = np.flatnonzero(partial)
        raise InvalidInputError(
            name,
            "finite rows, or rows all NaN for unseen points",
            f"{len(rows)} partly NaN rows, first at index ({int(rows[0])},)",
        )
    return arr


@dataclass(frozen=True)
class TrackerReport:
    """What the point tracker made of one tick's sensed points.

    Attributes:
        noise: the sensing noise the controller used, m per coordinate (declared, or the
            estimate; 0 below :func:`noise_floor`).
        noise_estimate: the online estimate, m (NaN before three frames).
        seen: points with a finite row this tick.
        rejected: seen points taken for outliers (farther from their prediction than the gate).
        predicted: unseen or rejected points whose estimate is the model's prediction.
        unknown: points without an estimate (never seen, or unseen longer than the horizon):
            out of the task and the stretching pairs.
        stale: the frame repeated the last one.
        model_gain: the model's measured gain (1 when not estimated).
        gate: the outlier gate this tick, m.
    """

    noise: float
    noise_estimate: float
    seen: int
    rejected: int
    predicted: int
    unknown: int
    stale: bool
    model_gain: float
    gate: float

    def to_dict(self) -> dict[str, float | int | bool]:
        """Plain dict (for a metrics file)."""
        return dict(self.__dict__)


class PointTracker:
    """One estimate per point per tick from what a camera gives (see the module's docstring).

    The controller owns one (:attr:`dr_qp.Controller.tracker`); it calls :meth:`update` with
    the sensed points and :meth:`sent` with the predicted motion of the twists it sends.

    Args:
        n_points: N.
        links: (P, 2) the object's neighbour links (for the noise estimate).
        spacing: the object's median rest spacing, m (the gate's floor, the noise floor).
        period: control period, s.
        threshold: the stretching trigger (for :func:`noise_floor`).
        declared_noise: the pipeline's own noise, m (0: estimate it).
        estimate_noise: estimate the noise online when none is declared.
        outlier_gate: the gate in robust standard deviations of the residual (None: no gating).
        latency: how old a frame is when it arrives, s.
        unseen_horizon: how long an unseen point is predicted, s.
        estimate_gain: measure the model's gain online.
        noise_time: time constant of the noise estimate's average, s.
        gain_time: the gain estimate's forgetting time, s.
        rest_points: (N, 3) the object at rest, m: each point's rest distance to its nearest
            neighbour sets the spatial test of a point that has no prediction (the first frame,
            a point seen again after the horizon); None uses ``spacing`` for every point.
        drift_time: with a latency, the time constant, s, over which each point's motion that
            the sent twists do not explain (the user's hand, the object's own swing) is averaged
            to carry the frame forward; 0: only the twists (0.1 s: chosen on tuning seeds 1 and
            2 of the fold at 15 x 15, docs' Sensing page).
    """

    def __init__(
        self,
        n_points: int,
        links: IntArray,
        spacing: float,
        period: float,
        threshold: float,
        *,
        declared_noise: float = 0.0,
        estimate_noise: bool = True,
        outlier_gate: float | None = 6.0,
        latency: float = 0.0,
        unseen_horizon: float = 0.05,
        estimate_gain: bool = True,
        noise_time: float = 0.5,
        gain_time: float = 0.5,
        rest_points: FloatArray | None = None,
        drift_time: float = 0.1,
    ) -> None:
        self.n = n_points
        self._drift_keep = math.exp(-period / drift_time) if drift_time > 0 else 1.0
        self.spacing = spacing
        self.period = period
        self.floor = noise_floor(spacing, threshold)
        self.declared = declared_noise
        self.estimate_noise = estimate_noise
        self.outlier_gate = outlier_gate
        self.lag = int(round(latency / period))
        self.horizon = max(1, int(round(unseen_horizon / period)))
        self.estimate_gain = estimate_gain
        self.noise_keep = math.exp(-period / noise_time)
        self.noise_estimate = NoiseEstimate(n_points, links, self.noise_keep)
        self._table, self._real = neighbour_table(n_points, links)
        self._reach = self._spatial_reach(rest_points, spacing)
        # prior: 10 % of the reference speed (0.2 m/s) at every point, for one forgetting time
        prior = n_points * (0.02 * period) ** 2 * (gain_time / period)
        self.gain = GainEstimate(period, gain_time, prior)
        self.reset()

    def reset(self) -> None:
        """Forget every estimate (e.g. after a re-grasp, or when the camera restarts)."""
        self.frame: FloatArray | None = None  # the estimate at the newest frame's time (N, 3)
        self.known = np.zeros(self.n, dtype=bool)
        self.believed = np.zeros(self.n, dtype=bool)  # seen this tick and not rejected
        self.age = np.zeros(self.n, dtype=np.intp)  # ticks since each point was last believed
        self.last_raw: FloatArray | None = None
        self._motions: deque[FloatArray] = deque(maxlen=self.lag + 1)  # predicted motion of sent twists
        self._drift: FloatArray | None = None  # unexplained motion per tick (N, 3), with a latency
        self.noise_estimate.reset()
        self._resid_scale = math.nan
        self.gain.reset()
        self.report = TrackerReport(self.declared, math.nan, 0, 0, 0, self.n, False, 1.0, math.inf)

    def _spatial_reach(self, rest: FloatArray | None, spacing: float) -> FloatArray:
        """(N,) farthest a point without a prediction may be from its nearest seen neighbour, m.

        1.5 times its rest distance to its nearest neighbour (a pair stretched by half) plus a
        quarter of the spacing for the noise; a point without neighbours is never refused.
        """
        if rest is None:
            nearest = np.full(self.n, spacing)
        else:
            d = row_norms((rest[self._table] - rest[:, None, :]).reshape(-1, 3)).reshape(self._table.shape)
            nearest = np.where(self._real, d, np.inf).min(axis=1)
        return np.where(np.isfinite(nearest), 1.5 * nearest + 0.25 * spacing, np.inf)

    def _spatial_outliers(self, raw: FloatArray, fresh: BoolArray) -> BoolArray:
        """(N,) the ``fresh`` points (seen, no prediction) farther from every seen neighbour than their reach.

        A camera's flying pixel jumps several spacings: without a prediction to compare with, it
        is told from the cloth by being far from all its neighbours (a real point is within a
        stretched spacing of at least one).  Neighbours unseen this frame do not count.
        """
        idx = np.flatnonzero(fresh)
        nbr = self._table[idx]
        d = row_norms((raw[nbr] - raw[idx, None, :]).reshape(-1, 3)).reshape(nbr.shape)
        d = np.where(self._real[idx] & np.isfinite(d), d, np.inf)
        out = np.zeros(self.n, dtype=bool)
        nearest = d.min(axis=1)
        out[idx] = np.isfinite(nearest) & (nearest > self._reach[idx])
        return out

    @property
    def noise(self) -> float:
        """The sensing noise to use now, m: declared, or the estimate (0 below the floor)."""
        if self.declared > 0 or not self.estimate_noise or not math.isfinite(self.noise_estimate.variance):
            return self.declared
        sigma = math.sqrt(self.noise_estimate.variance)
        return sigma if sigma > self.floor else 0.0

    def sent(self, motion: FloatArray) -> None:
        """The model's predicted motion (N, 3), m, of the twists sent this tick (over one period)."""
        self._motions.append(motion)

    def _frame_motion(self) -> FloatArray | None:
        """Predicted motion between the last frame and this one: the twists sent ``lag`` ticks ago."""
        if len(self._motions) <= self.lag:
            return None
        return self._motions[0]

    @property
    def carried(self) -> BoolArray:
        """(N,) the points with an estimate that only the model carries (unseen past the horizon)."""
        if self.frame is None or bool(self.known.all()):
            return np.zeros(self.n, dtype=bool)
        return ~self.known & ~np.isnan(self.frame[:, 0])

    def update(self, raw: FloatArray) -> tuple[FloatArray, FloatArray]:
        """The estimate now from this tick's sensed points.

        Args:
            raw: (N, 3) sensed points, NaN rows for unseen ones (checked by :func:`as_sensed`).

        Returns:
            ``(points (N, 3), known (N,) bool)``: the estimate of every point now (carried over
            the latency), and which points have one; unknown rows hold the rest-free fill the
            caller chose (they are the previous estimate, or NaN before any).
        """
        seen = ~np.isnan(raw[:, 0])
        odd = None
        if self.outlier_gate is not None and not self.known.all():  # points without a prediction
            odd = self._spatial_outliers(raw, seen & ~self.known)
            if odd.any():  # not believed this frame: as if unseen
                raw = np.where(odd[:, None], np.nan, raw)
                seen &= ~odd
            else:
                odd = None
        everything = bool(seen.all())  # the common case: every point seen (no NaN to mind)
        last = self.last_raw
        # a stale frame repeats the last one's bytes (NaN rows included): compared as integers,
        # 6x cheaper than array_equal(equal_nan=True); the first rows decide at once for a new one
        stale = (
            last is not None
            and raw[:4].tobytes() == last[:4].tobytes()
            and np.array_equal(raw.view(np.int64), last.view(np.int64))
        )
        motion = self._frame_motion()
        predicted = self._predicted(raw, seen, everything, motion)
        rejected = np.zeros(self.n, dtype=bool)
        gate = math.inf
        if stale:  # nothing new: the estimate is the frame as given, and nothing is learnt from it
            new = raw.copy() if everything else np.where(seen[:, None], raw, predicted)
            believed = seen
        else:
            new, believed, gate = self._believe(raw, seen, everything, predicted, motion, rejected)
        if odd is not None:
            rejected |= odd
        if self.lag and stale and self._drift is not None:  # nothing seen moving: the drift fades
            self._drift *= self._drift_keep
        elif self.lag and motion is not None:
            self._learn_drift(new - predicted, believed & self.believed & self.known)
        every = self._age_and_know(believed, everything, new)
        now = new
        if self.lag:  # carry the frame over the latency with the twists sent since
            ahead = list(self._motions)[1:] if len(self._motions) > self.lag else list(self._motions)
            if ahead:
                now = new + self.gain.value * np.sum(ahead, axis=0)
            if self._drift is not None:
                now = now + self.lag * self._drift
        var = self.noise_estimate.variance
        self.report = TrackerReport(
            noise=self.noise,
            noise_estimate=math.sqrt(var) if math.isfinite(var) else math.nan,
            seen=self.n if everything else int(seen.sum()),
            rejected=int(rejected.sum()),
            predicted=0 if every else int((self.known & ~believed).sum()),
            unknown=0 if every else int((~self.known).sum()),
            stale=bool(stale),
            model_gain=self.gain.value,
            gate=gate,
        )
        return now, self.known.copy()

    def _learn_drift(self, residual: FloatArray, ok: BoolArray) -> None:
        """Average the points' motion per tick that the sent twists do not explain (N, 3), m.

        ``residual``: this frame less its prediction; ``ok``: the points believed in both frames.
        """
        if self._drift_keep >= 1.0:
            return
        if self._drift is None:
            self._drift = np.zeros((self.n, 3))
        self._drift[ok] += (1.0 - self._drift_keep) * (residual[ok] - self._drift[ok])

    def _predicted(self, raw: FloatArray, seen: BoolArray, everything: bool, motion: FloatArray | None) -> FloatArray:
        """Where the model puts every point now: the last frame moved by the twists sent."""
        if self.frame is None:
            return raw if everything else np.where(seen[:, None], raw, np.nan)
        if motion is None:
            return self.frame
        gain = self.gain.value
        return self.frame + (motion if gain == 1.0 else gain * motion)

    def _believe(
        self,
        raw: FloatArray,
        seen: BoolArray,
        everything: bool,
        predicted: FloatArray,
        motion: FloatArray | None,
        rejected: BoolArray,
    ) -> tuple[FloatArray, BoolArray, float]:
        """A new frame: the outliers gated (marked in ``rejected``), the estimates learnt.

        Returns ``(the frame's estimate (N, 3), the believed points (N,), the gate, m)``.
        """
        last = self.last_raw
        gate = math.inf
        residual = raw - predicted  # NaN where unseen or unknown
        common = everything and bool(self.known.all())  # every point seen and known
        if not common:
            residual = np.nan_to_num(residual)
        dist = row_norms(residual)
        comparable = seen if common else seen & self.known
        if self.outlier_gate is not None and (common or comparable.any()):
            gate = self._gate(dist if common else dist[comparable])
            suspects = np.flatnonzero(dist > gate) if common else np.flatnonzero(comparable & (dist > gate))
            if suspects.size and last is not None:  # a jump that the last frame saw too is real motion
                moved = np.nan_to_num(raw[suspects] - last[suspects], nan=np.inf)
                suspects = suspects[row_norms(moved) > gate]
            rejected[suspects] = True
        any_rejected = bool(rejected.any())
        believed = seen & ~rejected if any_rejected else seen
        copy = raw.copy()
        new = copy if everything and not any_rejected else np.where(believed[:, None], raw, predicted)
        self._learn(raw, believed, comparable, motion)
        self.last_raw = copy
        return new, believed, gate

    def _age_and_know(self, believed: BoolArray, everything: bool, new: FloatArray) -> bool:
        """Each point's age and whether it is known, the frame kept; True when every point was believed."""
        every = bool(believed.all())
        if every:  # the common case: every point seen and believed
            self.age.fill(0)
            self.known = believed.copy()
        else:
            self.age = np.where(believed, 0, self.age + 1)
            self.known = believed | (self.known & (self.age <= self.horizon))
        self.believed = believed
        if not everything:
            self.known &= ~np.isnan(new[:, 0])
        self.frame = new
        return every

    def _gate(self, dist: FloatArray) -> float:
        """The outlier gate, m: ``outlier_gate`` robust standard deviations of the residual norms.

        The scale is the residual's per-coordinate standard deviation (the median norm of a
        spread sample of about :data:`SAMPLE` residuals over 1.54, the median of a 3-D Gaussian
        norm in sigmas), averaged over time; never below a quarter of the rest spacing, so that a
        clean, fast motion is not gated.
        """
        tick_scale = fast_median(dist[:: max(1, len(dist) // SAMPLE)]) / 1.5382
        if math.isfinite(self._resid_scale):
            self._resid_scale = self.noise_keep * self._resid_scale + (1 - self.noise_keep) * tick_scale
        else:
            self._resid_scale = tick_scale
        assert self.outlier_gate is not None
        return max(self.outlier_gate * math.sqrt(3.0) * self._resid_scale, 0.25 * self.spacing)

    def _learn(self, raw: FloatArray, believed: BoolArray, comparable: BoolArray, motion: FloatArray | None) -> None:
        """Update the noise and gain estimates from a new frame."""
        if self.estimate_noise:
            self.noise_estimate.update(raw, believed)
        # a point's motion over the tick: believed now and in the last frame (the step from an
        # outlier back to the cloth is no motion; a 10 cm one in the sum swamps every real one)
        if not (self.estimate_gain and motion is not None and self.last_raw is not None):
            return
        ok = believed & comparable & self.believed
        if ok.any():
            step = raw - self.last_raw
            use = ok & ~np.isnan(step[:, 0])
            self.gain.update(step[use], motion[use])
