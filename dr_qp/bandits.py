"""Multi-armed bandits that pick a model during a task, and the model that wraps them.

The arms are models (:mod:`dr_qp.models`); the reward of a tick is the drop in task error it
brought (McConachie and Berenson, "Estimating Model Utility for Deformable Object Manipulation
Using Multiarmed Bandit Methods").  Each bandit has ``select() -> arm`` and
``update(arm, reward)``; every random draw comes from the generator it is given.

* :class:`UCB1Normal`: Auer et al.'s UCB1-Normal, for rewards of unknown variance;
* :class:`KFMANB`: the Kalman-filter bandit with Thompson sampling, whose arm estimates forget
  (process noise) as the object and the task change;
* :class:`ModelSelector`: a model for the Controller that acts with the arm a bandit picks and
  lets every arm observe every tick.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ._validation import FloatArray, IntArray
from .errors import InvalidInputError
from .models import AdaptiveJacobian, DiminishingRigidity, Model

__all__ = ["UCB1Normal", "KFMANB", "ModelSelector", "reference_arms"]


def _n_arms(n_arms: Any) -> int:
    if isinstance(n_arms, bool) or not isinstance(n_arms, int) or n_arms < 1:
        raise InvalidInputError("n_arms", "a number of arms >= 1", repr(n_arms))
    return n_arms


class UCB1Normal:
    """UCB1-Normal (Auer, Cesa-Bianchi and Fischer 2002).

    Explore any arm pulled fewer than ``8 ln(n + 1)`` times, or fewer than twice (``n`` pulls in
    all; the least pulled first); otherwise pick the arm maximising ``mean_j + sqrt(16 var_j ln n / n_j)``, with
    ``var_j`` the unbiased sample variance of its rewards.

    Args:
        n_arms: number of arms.
    """

    def __init__(self, n_arms: int) -> None:
        k = _n_arms(n_arms)
        self.pulls = np.zeros(k, dtype=np.int64)
        self.sums = np.zeros(k)
        self.squares = np.zeros(k)

    def select(self) -> int:
        """The arm to pull next."""
        n = int(self.pulls.sum())
        # an arm needs two rewards for a variance
        starved = np.flatnonzero(self.pulls < max(2.0, 8.0 * math.log(n + 1.0)))
        if starved.size:
            return int(starved[np.argmin(self.pulls[starved])])
        mean = self.sums / self.pulls
        var = np.maximum(self.squares - self.pulls * mean * mean, 0.0) / (self.pulls - 1)
        return int(np.argmax(mean + np.sqrt(16.0 * var * math.log(n) / self.pulls)))

    def update(self, arm: int, reward: float) -> None:
        """Record ``reward`` for ``arm``."""
        self.pulls[arm] += 1
        self.sums[arm] += reward
        self.squares[arm] += reward * reward


class KFMANB:
    """Kalman-filter multi-armed bandit with Thompson sampling (Granmo and Berg 2010).

    Each arm's reward is a random walk estimated by a Kalman filter, prior ``N(0, 1e6)``.  With
    the reward scale ``sigma`` (1 at the start), process noise ``q = 0.1 sigma^2`` and
    observation noise ``o = 0.01 sigma^2``: on each update the arms not pulled get ``v += q``,
    the pulled arm ``m <- ((v + q) r + o m) / (v + q + o)`` and ``v <- (v + q) o / (v + q + o)``;
    then ``sigma <- max(1e-10, 0.9 sigma + 0.1 |r|)``.  ``select`` draws ``N(m_j, v_j)`` for every
    arm and picks the largest.

    Args:
        n_arms: number of arms.
        rng: the random generator (a seed or ``numpy.random.Generator``).
    """

    def __init__(self, n_arms: int, rng: Any = 0) -> None:
        k = _n_arms(n_arms)
        self.mean = np.zeros(k)
        self.var = np.full(k, 1e6)
        self.sigma = 1.0
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)

    def select(self) -> int:
        """The arm with the largest Thompson draw."""
        return int(np.argmax(self.rng.normal(self.mean, np.sqrt(self.var))))

    def update(self, arm: int, reward: float) -> None:
        """The Kalman update of every arm for ``reward`` of ``arm``."""
        q, o = 0.1 * self.sigma**2, 0.01 * self.sigma**2
        v = self.var[arm] + q
        self.mean[arm] = (v * reward + o * self.mean[arm]) / (v + o)
        pulled = v * o / (v + o)
        self.var += q
        self.var[arm] = pulled
        self.sigma = max(1e-10, 0.9 * self.sigma + 0.1 * abs(reward))


def reference_arms() -> list[Model]:
    """The reference set of 60 arms.

    Diminishing rigidity with ``k_trans, k_rot`` in {0, 4, ..., 24} /m (49 arms), then adaptive
    Jacobians with ``eta`` in {1e-10, 1e-9, ..., 1} (11 arms).
    """
    ks = range(0, 25, 4)
    arms: list[Model] = [DiminishingRigidity(kt, kr) for kt in ks for kr in ks]
    arms += [AdaptiveJacobian(eta=10.0**e) for e in range(-10, 1)]
    return arms


class ModelSelector:
    """A model that acts with the arm a bandit picks, tick by tick.

    Every tick, the reward of the last tick's arm is the drop of the task error it brought, the
    error measured as ``|W^1/2 b|`` of the least squares' target ``b`` (the desired point
    velocities, proportional to the task error for a proportional task such as
    :class:`dr_qp.SymmetryTask`); then the bandit picks the arm for this tick.  Every arm observes
    every tick's motion, so an adaptive arm learns also while another one acts.

    Args:
        models: the arms.
        bandit: a bandit over ``len(models)`` arms (default ``KFMANB`` with seed 0).
    """

    def __init__(self, models: Sequence[Model], bandit: Any = None) -> None:
        self.models = list(models)
        if not self.models or not all(isinstance(m, Model) for m in self.models):
            raise InvalidInputError("models", "a non-empty sequence of dr_qp models", repr(models))
        self.bandit = KFMANB(len(self.models)) if bandit is None else bandit
        self.active = 0
        self._last_error: float | None = None
        self.history: list[int] = []

    def __repr__(self) -> str:
        """The acting arm, e.g. ``ModelSelector(arm 12: DiminishingRigidity(...))``."""
        return f"ModelSelector(arm {self.active}: {self.models[self.active]!r})"

    def bind(self, distances: FloatArray) -> None:
        """Bind every arm."""
        for model in self.models:
            model.bind(distances)
        self._last_error = None

    def normal_equations(
        self, points: FloatArray, origins: FloatArray, weights: FloatArray, target: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Reward the last arm, pick this tick's, and give its normal equations."""
        error = float(np.sqrt(np.sum(weights * np.einsum("ij,ij->i", target, target))))
        if self._last_error is not None:
            self.bandit.update(self.active, self._last_error - error)
        self._last_error = error
        self.active = self.bandit.select()
        self.history.append(self.active)
        return self.models[self.active].normal_equations(points, origins, weights, target)

    def point_rows(self, points: FloatArray, origins: FloatArray, index: IntArray) -> FloatArray:
        """The acting arm's rows."""
        return self.models[self.active].point_rows(points, origins, index)

    def jacobian(self, points: FloatArray, origins: FloatArray) -> FloatArray:
        """The acting arm's Jacobian."""
        return self.models[self.active].jacobian(points, origins)

    def predict(self, points: FloatArray, origins: FloatArray, twists: FloatArray) -> FloatArray:
        """The acting arm's prediction."""
        return self.models[self.active].predict(points, origins, twists)

    def observe(self, points_before: FloatArray, points_after: FloatArray, twists: FloatArray, dt: float) -> None:
        """Every arm observes the tick."""
        for model in self.models:
            model.observe(points_before, points_after, twists, dt)
