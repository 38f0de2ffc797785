"""Equation (1)'s weighted least squares: its matrices, conditioning, exact answer and speed limit.

Shared by every formulation, so that pinv mode and the QPs solve the identical problem:
:class:`LeastSquares` holds what does not change from tick to tick (the solved columns, the
speed metric) and the speed limit's multipliers of the last tick (a warm start).  Every
formulation starts the same way: the tick's problem (:meth:`LeastSquares.problem`) and its
closed-form answers (:meth:`LeastSquares.closed_form`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ._validation import BoolArray, FloatArray, IntArray, as_scalar, check_choice
from .config import ROTATION_CHOICES, SPEED_LIMITS, ControllerConfig
from .tick import Tick, TickRecord

__all__ = [
    "LeastSquares",
    "Damping",
    "Conditioning",
    "SPEED_ITERATIONS",
    "rotation_weighted",
    "rotation_diagonal",
    "tikhonov",
    "damped_solve",
    "SpeedNorm",
    "TickProblem",
    "ClosedForm",
]

#: Largest number of Newton steps of the speed-limited least squares (a tick needs 3 to 6).
SPEED_ITERATIONS = 30
#: Newton steps that take each gripper's multiplier on its own (the derivative's diagonal) before the
#: grippers' coupling too: 3 to 6 suffice on the fold's two grippers; three at the limit on one cloth
#: (a random tick of the property tests) took more than 30 and left the answer 1e-6 over the limit.
SPEED_DIAGONAL_ITERATIONS = 10

#: ``(eigenvalues, eigenvectors, largest eigenvalue, Tikhonov term or None)`` of a Hessian.
Conditioning = tuple[FloatArray, FloatArray, float, "float | None"]


class TickProblem(NamedTuple):
    """One tick's least squares ``min 1/2 q^T H q - g^T q`` over the solved columns (:meth:`LeastSquares.problem`).

    Attributes:
        hess: ``H`` with the rotation weight; grad: ``g``; cond: the conditioning of ``H``.
    """

    hess: FloatArray
    grad: FloatArray
    cond: Conditioning


class ClosedForm(NamedTuple):
    """The closed-form answers of a tick's least squares (:meth:`LeastSquares.closed_form`).

    Attributes:
        full: the exact answer (damped when ill-conditioned) over the solved columns.
        exact: its applied columns (:meth:`LeastSquares.reduce`).
        limited: ``exact`` within the speed limit (:meth:`LeastSquares.speed_limited`).
        mu: the speed limit's diagonal added to ``H``, or None when the limit did not act.
    """

    full: FloatArray
    exact: FloatArray
    limited: FloatArray
    mu: FloatArray | None


class SpeedNorm:
    """Each gripper's speed ``|[v_g, c w_g]|`` over some of the twist's columns: the one definition.

    Args:
        weight: ``c``, m/rad (the clamp's ``rotation_speed_weight``; the trust region's larger
            ``max(rotation_speed_weight, rotation_length)``).
        n_grippers: G.
        columns: the columns of the stacked (6G,) twist that the vectors hold (default all).

    Attributes:
        metric: (n,) the squared weight of each column; owner: (n,) its gripper; per: columns
            per gripper.
    """

    def __init__(self, weight: float, n_grippers: int, columns: IntArray | None = None) -> None:
        full = np.tile([1.0, 1.0, 1.0] + [weight * weight] * 3, n_grippers)
        self.columns = np.arange(6 * n_grippers) if columns is None else np.asarray(columns)
        self.metric = full[self.columns]
        self.n_grippers = n_grippers
        self.per = len(self.columns) // n_grippers
        self.owner = np.repeat(np.arange(n_grippers), self.per)

    def __call__(self, q: FloatArray) -> FloatArray:
        """(G,) the speeds of ``q``: (n,) over the columns, or twists (G, 6) when the columns are all 6G."""
        if q.ndim == 2:  # (G, 6) twists: one product, no reductions
            return np.sqrt((q * q) @ self.metric[:6])
        return np.sqrt((self.metric * q * q).reshape(self.n_grippers, self.per).sum(axis=1))


def rotation_diagonal(hess: FloatArray, n_grippers: int, rotation_length: float) -> FloatArray:
    """(..., 6G) the rotation weight's diagonal: ``s_g l^2`` on gripper g's angular columns, 0 elsewhere.

    ``s_g`` is the mean of ``hess``'s translation diagonal for gripper g and ``l`` the
    ``rotation_length`` (m): the controller's rule (:attr:`dr_qp.ControllerConfig.rotation_length`,
    :class:`dr_qp.objective.RotationWeight`), batched over any leading axes (the bandit's arms).
    """
    g = n_grippers
    diag = np.diagonal(hess, axis1=-2, axis2=-1).reshape(*hess.shape[:-2], g, 6)
    add = np.zeros(diag.shape)
    # the mean of the three translation entries, summed in order as mean() does (bit for bit)
    mean = (diag[..., 0] + diag[..., 1] + diag[..., 2]) / 3.0
    add[..., 3:] = (rotation_length**2 * mean)[..., None]
    return add.reshape(*hess.shape[:-2], 6 * g)


def rotation_weighted(hess: FloatArray, n_grippers: int, rotation_length: float) -> FloatArray:
    """``hess`` (..., 6G, 6G) plus the rotation weight ``s_g l^2 |w_g|^2`` of every gripper (:func:`rotation_diagonal`).

    A copy; ``hess`` itself when ``l`` is 0.
    """
    if rotation_length <= 0:
        return hess
    out = hess.copy()
    idx = np.arange(hess.shape[-1])
    out[..., idx, idx] += rotation_diagonal(hess, n_grippers, rotation_length)
    return out


@dataclass(frozen=True)
class Damping:
    """The damping rule of equation (1), in one place: the controller's and every bandit arm's.

    Args:
        threshold: ``damping_threshold``: damped when ``sigma_min / sigma_max`` of ``W^1/2 J``
            is below it (0: never).
        factor: ``damping``: the Tikhonov term is ``(factor sigma_max)^2``.

    The defaults are :class:`~dr_qp.config.ControllerConfig`'s (:meth:`from_config`).
    """

    threshold: float = 1e-4
    factor: float = 1e-3

    def __post_init__(self) -> None:
        object.__setattr__(self, "threshold", as_scalar("threshold", self.threshold, minimum=0.0))
        object.__setattr__(self, "factor", as_scalar("factor", self.factor, minimum=0.0))

    @classmethod
    def from_config(cls, config: ControllerConfig) -> Damping:
        """The damping rule of a controller's configuration (``damping_threshold``, ``damping``)."""
        return cls(config.damping_threshold, config.damping)

    def term(self, lam_min: float, lam_max: float) -> float:
        """:func:`tikhonov` for one system, in floats (every tick: no arrays), to the same bits."""
        ill = lam_max > 1e-300 and math.sqrt(max(lam_min, 0.0) / max(lam_max, 1e-300)) < self.threshold
        return (self.factor**2) * lam_max if ill else 0.0


def tikhonov(lam_min: FloatArray | float, lam_max: FloatArray | float, damping: Damping) -> FloatArray:
    """The Tikhonov term ``(factor sigma_max)^2`` where ``sqrt(lam_min / lam_max) < threshold``, else 0.

    ``lam_min``, ``lam_max``: the extreme eigenvalues of ``J^T W J`` (scalars or (A,));
    ``damping``: the rule (:class:`Damping`); :meth:`Damping.term` is the same for one system.
    """
    lo = np.maximum(np.asarray(lam_min, dtype=np.float64), 0.0)
    hi = np.asarray(lam_max, dtype=np.float64)
    ill = (hi > 1e-300) & (np.sqrt(lo / np.maximum(hi, 1e-300)) < damping.threshold)
    return np.where(ill, (damping.factor**2) * hi, 0.0)


def damped_solve(hess: FloatArray, grad: FloatArray, damping: Damping) -> FloatArray:
    """``H^-1 g`` for a batch (A, n, n) and (A, n), damped by ``damping`` (:func:`tikhonov`).

    The rule needs the eigenvalues, and a batched ``eigh`` is slow, so the batch is screened
    first: ``|H|_F |H^-1|_F`` is at least the condition number of ``H`` and at most ``n`` times
    it, so a system whose estimate is below ``damping_threshold^-2`` is well conditioned and its
    answer is the plain solve; only the others (and all, if a solve fails) go through ``eigh``.
    """
    solved = np.empty_like(grad)
    screened = np.ones(len(hess), dtype=bool)
    try:
        inverse = np.linalg.inv(hess)
    except np.linalg.LinAlgError:  # a singular system: every one takes the exact path
        inverse = None
    if inverse is not None:
        estimate = np.linalg.norm(hess, axis=(1, 2)) * np.linalg.norm(inverse, axis=(1, 2))
        limit = np.inf if damping.threshold == 0 else damping.threshold**-2  # 0: never damped
        screened = ~(estimate < limit)  # NaN screened too
        solved[~screened] = np.einsum("ajk,ak->aj", inverse[~screened], grad[~screened])
    if screened.any():
        lam, vec = np.linalg.eigh(hess[screened])
        lam_max = np.maximum(lam[:, -1], 1e-300)
        delta = tikhonov(lam[:, 0], lam_max, damping)
        denominator = np.where(delta[:, None] > 0, np.maximum(lam, 0.0) + delta[:, None], lam)
        some = (lam[:, -1] > 1e-300)[:, None]  # H = 0 (no weighted point) answers 0, as LeastSquares.exact
        coef = np.divide(np.einsum("ajk,aj->ak", vec, grad[screened]), denominator, out=np.zeros_like(lam), where=some)
        solved[screened] = np.einsum("ajk,ak->aj", vec, coef)
    return solved


class LeastSquares:
    """Equation (1) for one controller: ``min 1/2 q^T H q - g^T q`` over the solved columns.

    Args:
        n_grippers: G.
        rotation: ``"full"``, ``"discard"`` or ``"none"``: which columns are solved and applied
            (:attr:`dr_qp.ControllerConfig.rotation`).
        rotation_length: ``l`` of the rotation weight, m (0: none).
        rotation_speed_weight: the clamp's ``c`` in ``|[v, c w]| <= max_speed``, m/rad.
        max_speed: the grippers' speed limit, m/s.
        speed_limit: ``"trust-region"`` (the speed-limited least squares) or ``"clamp"``.
        damping: the damping rule (:class:`Damping`).
        qp_regularization: ``eps`` of the QP Hessian's ``eps lambda_max I`` when not damped.

    The defaults are :class:`~dr_qp.config.ControllerConfig`'s; :meth:`from_config` reads a
    configuration.
    """

    def __init__(
        self,
        n_grippers: int,
        *,
        rotation: str = "full",
        rotation_length: float = 0.5,
        rotation_speed_weight: float = 0.05,
        max_speed: float = 0.2,
        speed_limit: str = "trust-region",
        damping: Damping | None = None,
        qp_regularization: float = 0.0,
    ) -> None:
        self.n_grippers = g = int(n_grippers)
        self.rotation_mode = check_choice("rotation", rotation, ROTATION_CHOICES)
        self.rotation_length = as_scalar("rotation_length", rotation_length, minimum=0.0)
        self.max_speed = as_scalar("max_speed", max_speed, minimum=0.0, strict=True)
        self.speed_limit = check_choice("speed_limit", speed_limit, SPEED_LIMITS)
        self.damping = Damping() if damping is None else damping
        self.qp_regularization = as_scalar("qp_regularization", qp_regularization, minimum=0.0)
        weight = as_scalar("rotation_speed_weight", rotation_speed_weight, minimum=0.0, strict=True)
        self.translation = np.add.outer(6 * np.arange(g), np.arange(3)).ravel()
        self.columns = np.arange(6 * g) if self.rotation_mode == "full" else self.translation
        self.speed_mu: FloatArray | None = None  # the speed limit's multipliers of the last tick
        # its metric over the solved columns: an angular velocity counts at the lever arm
        # rotation_length (at least the clamp's 1/20 m/rad): with 1/20 a rotation looked ten times
        # cheaper than the model trusts it, and under sensing noise the limited answer spun the
        # grippers (measured: 3.7 rad/s)
        self.speed_norm = SpeedNorm(max(weight, self.rotation_length), g, self.columns)
        #: the clamp's norm over all 6G columns, and over the solved ones
        self.clamp_norm = SpeedNorm(weight, g)
        self.solved_clamp_norm = SpeedNorm(weight, g, self.columns)

    @classmethod
    def from_config(cls, config: ControllerConfig, n_grippers: int) -> LeastSquares:
        """Equation (1) of a controller's configuration, for ``n_grippers`` grippers."""
        return cls(
            n_grippers,
            rotation=config.rotation,
            rotation_length=config.rotation_length,
            rotation_speed_weight=config.rotation_speed_weight,
            max_speed=config.max_speed,
            speed_limit=config.speed_limit,
            damping=Damping.from_config(config),
            qp_regularization=config.qp_regularization,
        )

    def reset(self) -> None:
        """Forget the speed limit's multipliers (a warm start)."""
        self.speed_mu = None

    def matrices(self, hess: FloatArray, grad: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Hessian (with the rotation weight of ``rotation_length``) and gradient of a least squares.

        Over all 6G columns, or over the 3G translation columns when ``rotation="none"``: the
        rules of :meth:`problem` for a Hessian without the rotation weight (a bandit's arm).
        """
        if self.rotation_mode != "none":  # + s_g l^2 |w_g|^2 per gripper
            hess = rotation_weighted(hess, self.n_grippers, self.rotation_length)
        return self.solved(hess, grad)

    def solved(self, hess: FloatArray, grad: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``hess`` and ``grad`` over the solved columns (the translation ones when ``rotation="none"``)."""
        if self.rotation_mode == "none":
            return hess[np.ix_(self.translation, self.translation)], grad[self.translation]
        return hess, grad

    def problem(self, tick: Tick) -> TickProblem:
        """The tick's least squares over the solved columns, and its conditioning.

        ``tick.hessian`` and ``tick.gradient`` hold every term of the objective, the rotation
        weight included (:mod:`dr_qp.objective`).
        """
        hess, grad = self.solved(tick.hessian, tick.gradient)
        return TickProblem(hess, grad, self.conditioning(hess))

    def closed_form(self, problem: TickProblem, record: TickRecord) -> ClosedForm:
        """What every formulation starts from: the exact answer, its applied columns, and those within the speed limit."""
        hess, grad, cond = problem
        full = self.exact(hess, grad, record, cond)
        exact = self.reduce(full)
        limited, mu = self.speed_limited(hess, grad, exact, cond, record)
        return ClosedForm(full, exact, limited, mu)

    def conditioning(self, hess: FloatArray) -> Conditioning:
        """Eigen-decomposition of ``hess`` and the Tikhonov term when it is ill-conditioned.

        Returns ``(lam, vec, lam_max, delta)``: ``delta = (damping sigma_max)^2`` when
        ``sigma_min / sigma_max`` is below ``damping_threshold``, else None.
        """
        lam, vec = np.linalg.eigh(hess)
        lam_max = float(lam[-1]) if lam.size else 0.0
        term = self.damping.term(float(lam[0]), lam_max) if lam.size else 0.0
        return lam, vec, lam_max, term if term > 0 else None

    def exact(
        self, hess: FloatArray, grad: FloatArray, record: TickRecord, cond: Conditioning | None = None
    ) -> FloatArray:
        """Pseudo-inverse answer ``(J^T W J)^+ J^T W b``, damped when ill-conditioned."""
        lam, vec, lam_max, delta = self.conditioning(hess) if cond is None else cond
        if lam_max <= 1e-300:
            return np.zeros(len(grad))
        if delta is not None:
            record.damped = True
            return vec @ ((vec.T @ grad) / (np.maximum(lam, 0.0) + delta))
        return vec @ ((vec.T @ grad) / lam)

    def speed_limited(
        self, hess: FloatArray, grad: FloatArray, exact: FloatArray, cond: Conditioning, record: TickRecord
    ) -> tuple[FloatArray, FloatArray | None]:
        """The least-squares answer within each gripper's speed ball (``speed_limit="trust-region"``).

        ``min 1/2 q^T H q - g^T q`` s.t. ``|[v_g, c w_g]| <= max_speed`` per gripper, with
        ``c = max(rotation_speed_weight, rotation_length)`` (m/rad): the
        optimality conditions are ``(H + sum_g mu_g D_g) q = g`` with one multiplier
        ``mu_g >= 0`` per gripper, positive only for grippers at the limit.  Newton steps on
        ``1/|q_g|_D - 1/max_speed`` (the secular equation of trust-region methods, nearly linear
        in ``mu``) find them in a few 6G x 6G solves.  Unlike the clamp, which scales a too-fast
        answer as a whole, the limited answer keeps the motion that matters most: a heavily
        weighted row (an over-stretched pair) is served first.

        Returns:
            ``(q, mu)`` with ``mu`` (n,) the diagonal added to the Hessian, or ``(exact, None)``
            when the answer is within the limit, the clamp is configured, or rotation is
            ``"discard"`` (the solved and applied columns differ).
        """
        if self.speed_limit != "trust-region" or self.rotation_mode == "discard":
            return exact, None
        norms = self.speed_norm
        d, owner = norms.metric, norms.owner
        vmax = self.max_speed
        n = norms(exact)
        if np.all(n <= vmax * (1.0 + 1e-12)):
            return exact, None
        record.limited = np.zeros(self.n_grippers, dtype=bool)
        _, _, lam_max, delta = cond
        base = hess if delta is None else hess + delta * np.eye(len(hess))  # no 6G x 6G eye when undamped
        # warm start from the last limited tick: consecutive ticks need nearly the same multipliers
        mu = self.speed_mu.copy() if self.speed_mu is not None and np.any(self.speed_mu > 0) else np.zeros(n.shape)
        for iteration in range(SPEED_ITERATIONS):  # Newton on the secular equation, all grippers at once
            inverse = np.linalg.inv(base + np.diag(mu[owner] * d))  # 6G x 6G, SPD: one call, two uses
            q = inverse @ grad
            n = norms(q)
            if np.all(np.abs(n - vmax)[mu > 0] <= 1e-10 * vmax) and np.all(n <= vmax * (1.0 + 1e-10)):
                break
            coupled = iteration >= SPEED_DIAGONAL_ITERATIONS
            mu = _secular_step(inverse, q, n, mu, d, owner, vmax, lam_max, coupled)
        else:  # not converged: the answer of the last multipliers, so that a QP given them finds it
            q = np.linalg.solve(base + np.diag(mu[owner] * d), grad)
            n = norms(q)
        self.speed_mu = mu
        record.limited = (n >= vmax * (1.0 - 1e-9)) | (mu > 0)
        return q, mu[owner] * d

    def qp_hessian(self, hess: FloatArray, record: TickRecord, cond: Conditioning | None = None) -> FloatArray:
        """The Hessian a QP solver gets: damped exactly as pinv mode, else with ``eps I``."""
        _, _, lam_max, delta = self.conditioning(hess) if cond is None else cond
        if lam_max <= 1e-300:
            return np.zeros_like(hess)
        if delta is not None:
            record.damped = True
            return hess + delta * np.eye(len(hess))
        if self.qp_regularization == 0.0:  # the default: nothing to add (and no 6G x 6G to build)
            return hess
        return hess + self.qp_regularization * lam_max * np.eye(len(hess))

    def reduce(self, x: FloatArray) -> FloatArray:
        """The applied columns of a least-squares answer: its translation part for ``"discard"``."""
        return x[self.translation] if self.rotation_mode == "discard" else x

    def clamped(self, x: FloatArray) -> FloatArray:
        """The speed clamp of :meth:`clamp` applied to an answer over the solved columns."""
        if self.rotation_mode == "full":  # the columns are the twists
            twists = x.reshape(self.n_grippers, 6).copy()
            self.clamp(twists)
            return twists.reshape(-1)
        twists = np.zeros((self.n_grippers, 6))
        twists.reshape(-1)[self.columns] = x
        self.clamp(twists)
        return twists.reshape(-1)[self.columns]

    def clamp(self, twists: FloatArray) -> BoolArray:
        """Scale each twist (G, 6) so that ``|[v, rotation_speed_weight w]| <= max_speed`` (in place); (G,) which were."""
        norm = self.clamp_norm(twists)
        factor = np.minimum(1.0, self.max_speed / np.maximum(norm, 1e-300))
        twists *= factor[:, None]
        return factor < 1.0


def _secular_step(
    inverse: FloatArray,
    q: FloatArray,
    n: FloatArray,
    mu: FloatArray,
    d: FloatArray,
    owner: IntArray,
    vmax: float,
    lam_max: float,
    coupled: bool,
) -> FloatArray:
    """One Newton step of the speed limit's multipliers ``mu`` (G,) on ``phi = 1/n - 1/vmax``.

    ``inverse`` is ``(H + D(mu))^-1`` (n, n), ``q`` its answer, ``n`` (G,) the grippers' speeds.
    ``dq/dmu_h = -inverse D_h q``.  With ``coupled`` the step solves with the whole (G, G)
    derivative over the active grippers, else with its diagonal (each gripper on its own).
    """
    n_grippers = len(n)
    active = (n > vmax) | (mu > 0)
    rhs = np.zeros((len(q), n_grippers))
    rhs[np.arange(len(q)), owner] = d * q
    dq = -(inverse @ rhs)
    phi = 1.0 / n - 1.0 / vmax
    if coupled and np.count_nonzero(active) > 1:
        own = owner[None, :] == np.arange(n_grippers)[:, None]  # (G, n)
        dphi = -(own.astype(float) @ ((d * q)[:, None] * dq)) / (n**3)[:, None]  # dphi_g / dmu_h
        a = np.flatnonzero(active)
        try:
            delta = np.linalg.solve(dphi[np.ix_(a, a)], -phi[a])
        except np.linalg.LinAlgError:
            delta = None
        if delta is not None and np.all(np.isfinite(delta)):
            out = mu.copy()
            out[a] = np.maximum(mu[a] + delta, 0.0)
            return out
    dn = np.einsum("i,i,ig->g", d, q, dq * (owner[:, None] == np.arange(n_grippers))) / n
    dphi_diag = -dn / n**2
    safe = np.where(dphi_diag > 0, dphi_diag, 1.0)
    step = np.where(dphi_diag > 0, mu - phi / safe, 2.0 * mu + 1e-12 * lam_max)
    return np.where(active, np.maximum(step, 0.0), mu)
