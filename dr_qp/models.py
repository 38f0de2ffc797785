"""Deformation models: how the object's points move when the grippers move.

A model gives the controller what it needs from a Jacobian ``J`` (3N, 6G), ``Pdot = J qdot``
with ``qdot`` the stacked gripper twists ``[v, w]`` (world frame, m/s and rad/s), without the
controller knowing how ``J`` is made:

* :meth:`Model.normal_equations`: ``J^T W J`` (6G, 6G) and ``J^T W b`` (6G,) for row weights
  ``W`` and a target ``b``;
* :meth:`Model.point_rows`: the three rows of ``J`` of some points (the stretching rows need the
  rows of the pairs' ends only);
* :meth:`Model.jacobian` and :meth:`Model.predict`;
* :meth:`Model.observe`: what the points did over the last tick, for a model that learns.

:class:`DiminishingRigidity` is the paper's model.  A model is bound to one object and one set
of grippers by :meth:`Model.bind` (the Controller does it with the rest distances).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from ._validation import FloatArray, IntArray, as_scalar
from .jacobian import fill_jacobian, normal_equations, rigidity_weights

__all__ = [
    "Model",
    "DiminishingRigidity",
    "AdaptiveJacobian",
    "LeastSquaresWindow",
    "translation_response",
    "ExplicitJacobian",
]


@runtime_checkable
class Model(Protocol):
    """What the controller asks of a deformation model (all arrays unchecked, float64)."""

    def bind(self, distances: FloatArray) -> None:
        """Prepare for an object: ``distances`` (N, G), rest distance of each point to each gripper, m."""

    def normal_equations(
        self, points: FloatArray, origins: FloatArray, weights: FloatArray, target: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """``J^T W J`` (6G, 6G) and ``J^T W b`` (6G,) at ``points`` (N, 3) and gripper ``origins`` (G, 3).

        ``weights`` (N,) are the row weights of the points, ``target`` (N, 3) the stacked ``b``.
        """

    def point_rows(self, points: FloatArray, origins: FloatArray, index: IntArray) -> FloatArray:
        """The rows of ``J`` of the points ``index`` (K,): (K, 3, 6G)."""

    def jacobian(self, points: FloatArray, origins: FloatArray) -> FloatArray:
        """The whole (3N, 6G) Jacobian."""

    def predict(self, points: FloatArray, origins: FloatArray, twists: FloatArray) -> FloatArray:
        """Point velocities (N, 3), m/s, for gripper ``twists`` (G, 6)."""

    def observe(self, points_before: FloatArray, points_after: FloatArray, twists: FloatArray, dt: float) -> None:
        """The points moved from ``points_before`` to ``points_after`` (N, 3) while ``twists`` (G, 6) ran for ``dt`` s."""


class DiminishingRigidity:
    """The diminishing-rigidity Jacobian of the paper (a model that does not learn).

    Point ``i`` follows gripper ``g`` with the weights ``a_ig = exp(-k_trans d_ig)`` for
    translation and ``b_ig = exp(-k_rot d_ig)`` for rotation, ``d_ig`` the rest distance:
    ``J_ig = [a_ig I3 | -b_ig [x_i - o_g]x]``.

    Args:
        k_trans: translational rigidity decay, 1/m (the Controller's default: ``config.k_trans``).
        k_rot: rotational rigidity decay, 1/m.
    """

    def __init__(self, k_trans: float = 14.0, k_rot: float = 14.0) -> None:
        self.k_trans = as_scalar("k_trans", k_trans, minimum=0.0)
        self.k_rot = as_scalar("k_rot", k_rot, minimum=0.0)
        self.w_trans: FloatArray = np.zeros((0, 0))
        self.w_rot: FloatArray = np.zeros((0, 0))
        self.response: FloatArray = np.zeros(0)

    def __repr__(self) -> str:
        """``DiminishingRigidity(k_trans=..., k_rot=...)``."""
        return f"DiminishingRigidity(k_trans={self.k_trans:g}, k_rot={self.k_rot:g})"

    def bind(self, distances: FloatArray) -> None:
        """Compute the weights ``exp(-k d)`` (N, G) from the rest distances."""
        self.w_trans = rigidity_weights(distances, self.k_trans)
        self.w_rot = rigidity_weights(distances, self.k_rot)
        #: (N,) ``sum_g exp(-k_trans d_ig)``, :func:`translation_response` (constant: read once)
        self.response = self.w_trans @ np.ones(self.w_trans.shape[1])  # 10x faster than sum(axis=1)

    def normal_equations(
        self, points: FloatArray, origins: FloatArray, weights: FloatArray, target: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """``J^T W J`` and ``J^T W b`` without forming J (:func:`dr_qp.jacobian.normal_equations`)."""
        return normal_equations(points, origins, self.w_trans, self.w_rot, weights, target)

    def point_rows(self, points: FloatArray, origins: FloatArray, index: IntArray) -> FloatArray:
        """The rows of J of the points ``index``: (K, 3, 6G)."""
        g = origins.shape[0]
        return fill_jacobian(
            np.empty((3 * len(index), 6 * g)),
            points.take(index, axis=0),
            origins,
            self.w_trans.take(index, axis=0),
            self.w_rot.take(index, axis=0),
        ).reshape(len(index), 3, 6 * g)

    def jacobian(self, points: FloatArray, origins: FloatArray) -> FloatArray:
        """The (3N, 6G) Jacobian."""
        return fill_jacobian(np.empty((3 * len(points), 6 * len(origins))), points, origins, self.w_trans, self.w_rot)

    def predict(self, points: FloatArray, origins: FloatArray, twists: FloatArray) -> FloatArray:
        """``J qdot`` (N, 3) in O(N G), without forming J."""
        v, w = twists[:, :3], twists[:, 3:]
        omega = self.w_rot @ w  # (N, 3): sum_g b_ig w_g
        out = self.w_trans @ v - self.w_rot @ _cross(w, origins)
        out += _cross(omega, points)
        return out

    def observe(self, points_before: FloatArray, points_after: FloatArray, twists: FloatArray, dt: float) -> None:
        """Nothing: the diminishing-rigidity model does not learn."""


def translation_response(model: Model, points: FloatArray, origins: FloatArray) -> FloatArray:
    """(N,) how far each point follows a common translation of every gripper, by the model.

    The mean over the three axes of the point's velocity along an axis when every gripper moves
    along it at 1 m/s (:meth:`Model.predict`), at least 0: ``sum_g exp(-k d_ig)`` for diminishing
    rigidity (constant, read from its weights), about 1 for a point that moves with the grippers,
    near 0 far from them.  ``ControllerConfig.task_scaling="rigidity"`` scales
    each point's desired velocity by it (docs' theory page, "The loop gain per tick").
    """
    model = getattr(model, "acting", model)  # a model that acts through an arm (ModelSelector): the arm's
    if isinstance(model, DiminishingRigidity):
        return model.response
    if isinstance(model, ExplicitJacobian):  # read from J: the translation columns' own axes
        jac = model.current(points, origins).reshape(len(points), 3, len(origins), 6)
        along = jac[:, [0, 1, 2], :, [0, 1, 2]].sum(axis=2)  # (3, N): axis a's response to all grippers along a
        return np.maximum((along[0] + along[1] + along[2]) / 3.0, 0.0)
    g = len(origins)
    total = np.zeros(len(points))
    for axis in range(3):
        twists = np.zeros((g, 6))
        twists[:, axis] = 1.0
        total += model.predict(points, origins, twists)[:, axis]
    return np.maximum(total / 3.0, 0.0)


def _cross(a: FloatArray, b: FloatArray) -> FloatArray:
    """Row-wise ``a x b`` of (K, 3) arrays (numpy's ``cross`` costs several times more on small rows)."""
    out = np.empty_like(b)
    ax, ay, az = a[:, 0], a[:, 1], a[:, 2]
    bx, by, bz = b[:, 0], b[:, 1], b[:, 2]
    np.subtract(ay * bz, az * by, out=out[:, 0])
    np.subtract(az * bx, ax * bz, out=out[:, 1])
    np.subtract(ax * by, ay * bx, out=out[:, 2])
    return out


class ExplicitJacobian:
    """A model that keeps its Jacobian J (3N, 6G) as an array, started from diminishing rigidity.

    Memory O(N G); the normal equations cost O(N G^2) per tick.
    """

    def __init__(self, k_trans: float = 14.0, k_rot: float = 14.0) -> None:
        self.initial = DiminishingRigidity(k_trans, k_rot)
        self.J: FloatArray | None = None

    def bind(self, distances: FloatArray) -> None:
        """Bind the initial model and forget any learned Jacobian."""
        self.initial.bind(distances)
        self.J = None

    def current(self, points: FloatArray, origins: FloatArray) -> FloatArray:
        """The Jacobian now (3N, 6G): the learned one, or diminishing rigidity's at the first tick."""
        if self.J is None:  # the first tick: the diminishing-rigidity Jacobian there
            self.J = self.initial.jacobian(points, origins)
        return self.J

    def normal_equations(
        self, points: FloatArray, origins: FloatArray, weights: FloatArray, target: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """``J^T W J`` and ``J^T W b`` from the stored J."""
        jac = self.current(points, origins)
        weighted = jac * np.repeat(weights, 3)[:, None]
        return weighted.T @ jac, weighted.T @ target.ravel()

    def point_rows(self, points: FloatArray, origins: FloatArray, index: IntArray) -> FloatArray:
        """The stored rows of the points ``index``: (K, 3, 6G)."""
        jac = self.current(points, origins)
        return jac.reshape(len(points), 3, -1)[index]

    def jacobian(self, points: FloatArray, origins: FloatArray) -> FloatArray:
        """A copy of the stored J."""
        return self.current(points, origins).copy()

    def predict(self, points: FloatArray, origins: FloatArray, twists: FloatArray) -> FloatArray:
        """``J qdot`` (N, 3)."""
        return (self.current(points, origins) @ twists.ravel()).reshape(-1, 3)


class AdaptiveJacobian(ExplicitJacobian):
    """Broyden's update of a Jacobian that starts as the diminishing-rigidity one.

    After every tick, with ``dq`` (6G,) the applied gripper motion (twists times the period, m
    and rad) and ``dP`` (3N,) the sensed motion of the points (m):

        ``J <- J + eta (dP - J dq) dq^T / (dq^T dq)``,

    skipped when ``dq^T dq < min_motion`` (1e-20 in the reference code).  ``eta`` is dimensionless, the fraction of the rank-one
    correction taken per tick: 1 makes ``J dq = dP`` hold exactly after the update (Broyden's
    method), 1e-6 (the reference code's default) moves J a millionth of the way per tick, so
    that noise over a tick barely moves it.  O(N G) per update; no N x N array.

    The update divides the unexplained motion ``dP - J dq`` by ``|dq|``: on a tick on which the
    grippers barely move while the object does (it settles, or another agent moves it), a
    large ``eta`` puts that motion into J at a scale of ``1 / |dq|``.  ``min_motion`` skips
    such ticks (see the docs' Models page for what this does on the fold).

    Args:
        eta: the step fraction, in (0, 1].
        k_trans: decay of the initial diminishing-rigidity Jacobian, 1/m.
        k_rot: its rotational decay, 1/m.
        min_motion: smallest ``dq^T dq`` that updates J, in m^2 and rad^2 (default 1e-20, the
            reference code's; :class:`LeastSquaresWindow` uses 1e-6).
    """

    def __init__(
        self, eta: float = 1e-6, k_trans: float = 14.0, k_rot: float = 14.0, min_motion: float = 1e-20
    ) -> None:
        super().__init__(k_trans, k_rot)
        self.eta = as_scalar("eta", eta, minimum=0.0, strict=True)
        self.min_motion = as_scalar("min_motion", min_motion, minimum=0.0)

    def __repr__(self) -> str:
        """``AdaptiveJacobian(eta=...)``, with ``min_motion`` when it is not the reference's."""
        extra = "" if self.min_motion == 1e-20 else f", min_motion={self.min_motion:g}"
        return f"AdaptiveJacobian(eta={self.eta:g}{extra})"

    def observe(self, points_before: FloatArray, points_after: FloatArray, twists: FloatArray, dt: float) -> None:
        """Broyden's update with ``dq = twists dt`` and ``dP = points_after - points_before``."""
        if self.J is None:
            return
        dq = twists.ravel() * dt
        norm2 = float(dq @ dq)
        if norm2 == 0.0 or norm2 < self.min_motion:
            return
        dp = (points_after - points_before).ravel()
        self.J += np.outer((self.eta / norm2) * (dp - self.J @ dq), dq)


class LeastSquaresWindow(ExplicitJacobian):
    """The Jacobian that best explains the last motions: ``J = dP_buf pinv(dQ_buf)``.

    The buffer holds the last ``window`` ticks (default ``6G + 10``) whose applied motion has
    ``dq^T dq >= 1e-6`` (m^2, rad^2: motions too small to tell the columns apart are skipped).
    Until it holds 6G motions (enough to determine every column) the model is the
    diminishing-rigidity one.

    Args:
        window: ticks kept, or None for ``6G + 10``.
        k_trans: decay of the diminishing-rigidity model used until then, 1/m.
        k_rot: its rotational decay, 1/m.
    """

    def __init__(self, window: int | None = None, k_trans: float = 14.0, k_rot: float = 14.0) -> None:
        super().__init__(k_trans, k_rot)
        if window is not None and (isinstance(window, bool) or not isinstance(window, int) or window < 1):
            from .errors import InvalidInputError

            raise InvalidInputError("window", "None or a number of ticks >= 1", repr(window))
        self.window = window
        self._dp: list[FloatArray] = []
        self._dq: list[FloatArray] = []

    def __repr__(self) -> str:
        """``LeastSquaresWindow(window=...)``."""
        return f"LeastSquaresWindow(window={self.window})"

    def bind(self, distances: FloatArray) -> None:
        """Bind the initial model and empty the buffer."""
        super().bind(distances)
        self._dp, self._dq = [], []

    def observe(self, points_before: FloatArray, points_after: FloatArray, twists: FloatArray, dt: float) -> None:
        """Add the tick's motion to the buffer and refit J once it holds 6G motions."""
        dq = twists.ravel() * dt
        if float(dq @ dq) < 1e-6:
            return
        size = self.window or (len(dq) + 10)
        self._dp.append((points_after - points_before).ravel())
        self._dq.append(dq)
        del self._dp[:-size], self._dq[:-size]
        if len(self._dq) >= len(dq):
            self.J = np.array(self._dp).T @ np.linalg.pinv(np.array(self._dq).T)
