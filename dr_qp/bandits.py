"""Multi-armed bandits that pick a model during a task, and the model that wraps them.

The arms are models (:mod:`dr_qp.models`; the reference set and every arm's answer on a tick
are in :mod:`dr_qp.arms`, and stay importable from here); the reward of a tick is the drop in
task error it brought (McConachie and Berenson, "Estimating Model Utility for Deformable Object
Manipulation Using Multiarmed Bandit Methods").  Each bandit has ``select() -> arm`` and
``update(arm, reward)``; every random draw comes from the generator it is given.

* :class:`UCB1Normal`: Auer et al.'s UCB1-Normal, for rewards of unknown variance;
* :class:`KFMANB`: the Kalman-filter bandit with Thompson sampling, whose arm estimates forget
  (process noise) as the object and the task change;
* :class:`KFMANDB`: the same with correlated arms: arms whose commands agree share what a
  reward says (it needs every arm's command every tick, :func:`dr_qp.arms.arm_answers`);
* :class:`ModelSelector`: a model for the Controller that acts with the arm a bandit picks and
  lets every arm observe every tick.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ._validation import FloatArray, IntArray, as_scalar, describe
from .arms import arm_answers, reference_arms  # noqa: F401  (importable from here, as before)
from .config import ControllerConfig
from .errors import InvalidInputError
from .models import AdaptiveJacobian, ExplicitJacobian, Model

__all__ = ["Bandit", "CommandBandit", "UCB1Normal", "KFMANB", "KFMANDB", "ModelSelector"]
# reference_arms and arm_answers live in dr_qp.arms and stay importable from here (imported above)


@runtime_checkable
class Bandit(Protocol):
    """What :class:`ModelSelector` asks of a bandit over its arms."""

    def select(self) -> int:
        """The arm to act with this tick."""

    def update(self, arm: int, reward: float) -> None:
        """The reward the last tick's arm earned."""


@runtime_checkable
class CommandBandit(Bandit, Protocol):
    """A bandit that also compares the arms' commands (:class:`KFMANDB`)."""

    needs_commands: bool

    def set_commands(self, commands: FloatArray) -> None:
        """(A, 6G) every arm's command on the tick whose reward comes next."""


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


class KFMANDB:
    """KF-MANB with correlated arms (McConachie and Berenson's KF-MANDB).

    The arms' rewards are one random walk with a full covariance ``P``, prior ``1e6 I``.  The
    process noise couples arms whose suggested commands point the same way:
    ``Q = 0.1 sigma^2 (rho C + (1 - rho) I)``, with ``C`` the cosine similarity of the arms'
    commands on the tick being rewarded (:meth:`set_commands`; identity until the first call).
    On each update ``P <- P + Q``, then the Kalman update for the observation of the pulled arm
    with noise ``o = 0.01 sigma^2``: ``K = P[:, j] / (P[j, j] + o)``, ``m <- m + K (r - m_j)``,
    ``P <- P - K P[j, :]``; then ``sigma <- max(1e-10, 0.9 sigma + 0.1 |r|)`` as in
    :class:`KFMANB`.  ``select`` draws ``N(m, P)`` and
    picks the largest (the posterior is :class:`KFMANB`'s when ``rho = 0``).

    Args:
        n_arms: number of arms.
        rho: weight of the commands' similarity in the process noise, in [0, 1] (reference 0.9).
        rng: the random generator (a seed or ``numpy.random.Generator``).
    """

    #: :class:`ModelSelector` gives this bandit every arm's command each tick.
    needs_commands = True

    def __init__(self, n_arms: int, rho: float = 0.9, rng: Any = 0) -> None:
        k = _n_arms(n_arms)
        self.rho = as_scalar("rho", rho, minimum=0.0)
        if self.rho > 1.0:
            raise InvalidInputError("rho", "a number in [0, 1]", repr(rho))
        self.mean = np.zeros(k)
        self.cov = np.eye(k) * 1e6
        self.similarity = np.eye(k)
        self.sigma = 1.0
        self.rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)

    def set_commands(self, commands: FloatArray) -> None:
        """The arms' suggested commands (A, D) of the tick that the next update rewards."""
        a = np.asarray(commands, dtype=np.float64)
        if a.ndim != 2 or len(a) != len(self.mean) or not np.isfinite(a).all():
            raise InvalidInputError("commands", f"a finite ({len(self.mean)}, D) array", describe(commands))
        norm = np.linalg.norm(a, axis=1)
        unit = np.divide(a, norm[:, None], out=np.zeros_like(a), where=norm[:, None] > 0)
        c = unit @ unit.T
        np.fill_diagonal(c, 1.0)  # an arm that suggests no motion is like itself only
        self.similarity = c

    def select(self) -> int:
        """The arm with the largest Thompson draw from the joint posterior, ``m + L z``.

        ``L`` is the Cholesky factor of ``P`` (an eigendecomposition when ``P`` is only
        semi-definite), ``z`` a standard normal draw.
        """
        z = self.rng.standard_normal(len(self.mean))
        try:
            factor = np.linalg.cholesky(self.cov)
        except np.linalg.LinAlgError:
            lam, vec = np.linalg.eigh(self.cov)
            factor = vec * np.sqrt(np.maximum(lam, 0.0))
        return int(np.argmax(self.mean + factor @ z))

    def update(self, arm: int, reward: float) -> None:
        """The correlated Kalman update for ``reward`` of ``arm``."""
        q, o = 0.1 * self.sigma**2, 0.01 * self.sigma**2
        k = len(self.mean)
        p = self.cov + q * (self.rho * self.similarity + (1.0 - self.rho) * np.eye(k))
        gain = p[:, arm] / (p[arm, arm] + o)
        self.mean = self.mean + gain * (reward - self.mean[arm])
        p = p - np.outer(gain, p[arm, :])
        self.cov = 0.5 * (p + p.T)
        self.sigma = max(1e-10, 0.9 * self.sigma + 0.1 * abs(reward))


class ModelSelector:
    """A model that acts with the arm a bandit picks, tick by tick.

    Every tick, the reward of the last tick's arm is the drop of the task error it brought, the
    error measured as ``|W^1/2 b|`` of the least squares' target ``b`` (the desired point
    velocities, proportional to the task error for a proportional task such as
    :class:`dr_qp.SymmetryTask`); then the bandit picks the arm for this tick.  Every arm observes
    every tick's motion, so an adaptive arm learns also while another one acts.

    A bandit with ``needs_commands`` (:class:`KFMANDB`) gets every arm's command each tick
    (:func:`dr_qp.arms.arm_answers`, with the controller's rotation and damping rules), and the
    commands of the tick whose reward it is given.

    Args:
        models: the arms.
        bandit: a bandit over ``len(models)`` arms (default ``KFMANB`` with seed 0).
        config: the controller's configuration, whose rules those commands follow (default
            ``ControllerConfig()``; the Controller passes its own).
    """

    def __init__(
        self, models: Sequence[Model], bandit: Bandit | None = None, config: ControllerConfig | None = None
    ) -> None:
        self.models = list(models)
        if not self.models or not all(isinstance(m, Model) for m in self.models):
            raise InvalidInputError("models", "a non-empty sequence of dr_qp models", repr(models))
        if bandit is not None and not isinstance(bandit, Bandit):
            raise InvalidInputError("bandit", "a bandit with select() and update(arm, reward)", describe(bandit))
        self.bandit: Bandit = KFMANB(len(self.models)) if bandit is None else bandit
        self.active = 0
        self._last_error: float | None = None
        self.history: list[int] = []
        # the Broyden arms, updated in one batched step: their Jacobians are views of one array
        self._broyden = [m for m in self.models if type(m) is AdaptiveJacobian]
        self._explicit = [m for m in self.models if isinstance(m, ExplicitJacobian)]
        self._stack: FloatArray | None = None
        self._views: list[FloatArray] = []
        self._step: FloatArray = np.empty(0)  # the update's buffer, (6G, 3N)
        self._wants: tuple[Bandit | None, bool] = (None, False)  # (bandit, whether it needs every arm's command)
        if config is not None and not isinstance(config, ControllerConfig):
            raise InvalidInputError("config", "a dr_qp.ControllerConfig or None", type(config).__name__)
        self.config = ControllerConfig() if config is None else config
        self._commands: FloatArray | None = None  # every arm's command on the last tick
        self._reported: float | None = None  # the task error reported for this tick
        self._reporting = False  # the pipeline reports its task's error (the reference's reward)

    def __repr__(self) -> str:
        """The acting arm, e.g. ``ModelSelector(arm 12: DiminishingRigidity(...))``."""
        return f"ModelSelector(arm {self.active}: {self.models[self.active]!r})"

    def report_error(self, error: float) -> None:
        """The task's own error now (before this tick's ``Controller.step``): reward with its drop.

        The reference (smmap) rewards an arm with the drop of the task's error over its tick.
        Once a pipeline reports it (``CoverageTask.error`` or ``SymmetryTask.error`` of the
        sensed points, any unit), every reward is its drop; a tick without a report gives no
        reward.  Without reports the reward is the drop of ``|W^1/2 b|`` (the class docstring).
        """
        value = float(error)
        if not np.isfinite(value):
            raise InvalidInputError("error", "a finite task error", repr(error))
        self._reported, self._reporting = value, True

    def bind(self, distances: FloatArray) -> None:
        """Bind every arm."""
        for model in self.models:
            model.bind(distances)
        self._last_error = None
        self._commands = None

    def normal_equations(
        self, points: FloatArray, origins: FloatArray, weights: FloatArray, target: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """Reward the last arm, pick this tick's, and give its normal equations."""
        self._start(points, origins)
        if self._reporting:  # the task's own error, or nothing to reward with on this tick
            error: float | None = self._reported
            self._reported = None
        else:
            error = float(np.sqrt(np.sum(weights * np.einsum("ij,ij->i", target, target))))
        bandit = self.bandit
        if self._wants[0] is not bandit:  # a Protocol's isinstance costs 25 us: once per bandit
            self._wants = (bandit, isinstance(bandit, CommandBandit) and bool(bandit.needs_commands))
        wants = self._wants[1]
        if self._last_error is not None and error is not None:
            if wants and self._commands is not None:
                assert isinstance(bandit, CommandBandit)
                bandit.set_commands(self._commands)
            self.bandit.update(self.active, self._last_error - error)
        self._last_error = error
        if wants:
            self._commands = arm_answers(self.models, points, origins, weights, target, self.config)
        self.active = self.bandit.select()
        self.history.append(self.active)
        return self.acting.normal_equations(points, origins, weights, target)

    @property
    def acting(self) -> Model:
        """The arm that acts this tick (:func:`dr_qp.models.translation_response` reads it)."""
        return self.models[self.active]

    def point_rows(self, points: FloatArray, origins: FloatArray, index: IntArray) -> FloatArray:
        """The acting arm's rows."""
        return self.acting.point_rows(points, origins, index)

    def jacobian(self, points: FloatArray, origins: FloatArray) -> FloatArray:
        """The acting arm's Jacobian."""
        return self.acting.jacobian(points, origins)

    def predict(self, points: FloatArray, origins: FloatArray, twists: FloatArray) -> FloatArray:
        """The acting arm's prediction."""
        return self.acting.predict(points, origins, twists)

    def _start(self, points: FloatArray, origins: FloatArray) -> None:
        """Give every explicit-Jacobian arm its Jacobian at the first tick, acting or not.

        Otherwise an arm would start (and learn) only once it is first picked.
        """
        for model in self._explicit:
            model.current(points, origins)  # the model's own start (a no-op once it has one)

    def _broyden_stack(self) -> FloatArray | None:
        """The Broyden arms' Jacobians, transposed, as one (A, 6G, 3N) array whose slices' transposes the arms hold.

        Transposed, a rank-one update runs along rows of 3N entries instead of 6G: 3 times
        faster at 45 x 45 (the update was 1.7 ms of the bandit's 3.2 ms tick).
        """
        arms = self._broyden
        held = [m.J for m in arms]
        if len(arms) < 2 or any(j is None for j in held) or len({j.shape for j in held if j is not None}) > 1:
            return None
        if self._stack is None or any(j is not view for j, view in zip(held, self._views)):
            # (re)built when a J was replaced; C-ordered (np.stack of the transposes keeps their order)
            self._stack = np.ascontiguousarray(np.stack([j.T for j in held if j is not None]))
            self._views = [s.T for s in self._stack]  # (3N, 6G) each, Fortran-ordered
            self._step = np.empty(self._stack.shape[1:])
            for m, view in zip(arms, self._views):
                m.J = view
        return self._stack

    def observe(self, points_before: FloatArray, points_after: FloatArray, twists: FloatArray, dt: float) -> None:
        """Every arm observes the tick; the Broyden arms' updates in one batched step.

        The batched step is each arm's :meth:`dr_qp.AdaptiveJacobian.observe`,
        ``J_a <- J_a + eta_a (dP - J_a dq) dq^T / (dq^T dq)``, for all arms at once: one
        (A, 3N, 6G) product and one update instead of A small ones.
        """
        stack = self._broyden_stack()
        batched = set(map(id, self._broyden)) if stack is not None else set()
        if stack is not None:
            dq = twists.ravel() * dt
            norm2 = float(dq @ dq)
            eta = np.array([m.eta if 0 < norm2 >= m.min_motion else 0.0 for m in self._broyden]) / max(norm2, 1e-300)
            if eta.any():
                dp = (points_after - points_before).ravel()
                residual = (dp - dq @ stack) * eta[:, None]  # (A, 3N)
                step = self._step
                for a in np.flatnonzero(eta):  # arm by arm, in one buffer: no (A, 6G, 3N) temporary
                    np.multiply(dq[:, None], residual[a], out=step)
                    stack[a] += step
        for model in self.models:
            if id(model) not in batched:
                model.observe(points_before, points_after, twists, dt)
