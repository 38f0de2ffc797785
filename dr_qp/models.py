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

__all__ = ["Model", "DiminishingRigidity"]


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

    def __repr__(self) -> str:
        """``DiminishingRigidity(k_trans=..., k_rot=...)``."""
        return f"DiminishingRigidity(k_trans={self.k_trans:g}, k_rot={self.k_rot:g})"

    def bind(self, distances: FloatArray) -> None:
        """Compute the weights ``exp(-k d)`` (N, G) from the rest distances."""
        self.w_trans = rigidity_weights(distances, self.k_trans)
        self.w_rot = rigidity_weights(distances, self.k_rot)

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
        return self.w_trans @ v + np.cross(omega, points) - self.w_rot @ np.cross(w, origins)

    def observe(self, points_before: FloatArray, points_after: FloatArray, twists: FloatArray, dt: float) -> None:
        """Nothing: the diminishing-rigidity model does not learn."""
