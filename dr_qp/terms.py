"""Objective terms of your own: a term adds ``1/2 q^T H q - c^T q`` to equation (1)'s least squares.

The least squares of a tick is ``min_q 1/2 q^T H q - g^T q`` over the stacked gripper twists
``q`` (6G,) ``[v, w]`` per gripper (m/s, rad/s), with ``H = J^T W J`` and ``g = J^T W b`` from the
task's rows (and the stretching rates' rows, :class:`dr_qp.tick.Tick`).  A :class:`Term` adds
its own ``(H_t, c_t)``, in the same units (those of ``J^T W J``: the task's weights times m^2
of point motion per unit twist), every tick, to every mode and formulation, before the rotation
weight and the speed limit: it is part of the problem that pinv mode and the QPs solve alike.
Pass terms to :class:`dr_qp.Controller` as ``terms=[...]``, as you pass limits.  pink and mink
give every task ``compute_qp_objective`` in the same way.

:class:`TwistTarget` is a term of the library: a pull of each gripper's twist towards a
reference twist (a nominal motion, or the last command for smoothness).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np

from ._validation import FloatArray, as_array, as_scalar
from .errors import InvalidInputError
from .tick import Tick

__all__ = ["Term", "TwistTarget", "term_objective", "add_terms"]


@runtime_checkable
class Term(Protocol):
    """What the controller asks of an objective term."""

    def objective(self, tick: Tick) -> tuple[FloatArray, FloatArray]:
        """``(H (6G, 6G) symmetric positive semi-definite, c (6G,))`` of ``1/2 q^T H q - c^T q`` this tick."""


def term_objective(term: Term, tick: Tick) -> tuple[FloatArray, FloatArray]:
    """``term.objective(tick)``, checked: shapes, finite values and symmetry, with the term named."""
    n = 6 * tick.n_grippers
    name = type(term).__name__
    try:
        hess, grad = term.objective(tick)
    except (TypeError, ValueError) as exc:  # a term that does not return a pair
        raise InvalidInputError(f"terms[{name}]", "objective(tick) -> (H, c)", f"{type(exc).__name__}: {exc}") from exc
    hess = as_array(f"terms[{name}].H", hess, (n, n))
    grad = as_array(f"terms[{name}].c", grad, (n,))
    if not np.allclose(hess, hess.T, rtol=1e-10, atol=1e-12 * max(1.0, float(np.abs(hess).max()))):
        raise InvalidInputError(f"terms[{name}].H", "a symmetric (6G, 6G) matrix", "an asymmetric one")
    return hess, grad


def add_terms(tick: Tick, terms: Sequence[Term], last: Any = None) -> Tick:
    """The tick with the terms' objectives added to its ``hessian`` and ``gradient`` (``tick`` itself without terms).

    Every term sees the tick as it came in (:func:`term_objective`, checked).  ``last``: the
    library's rotation weight (:class:`dr_qp.objective.RotationWeight`) or None, which sees the
    sum and is added last, in place.
    """
    if terms:
        hessian, gradient = tick.hessian, tick.gradient
        for own in terms:  # the terms of your own see the tick; their objectives add up
            h, c = term_objective(own, tick)
            hessian, gradient = hessian + h, gradient + c
        tick = dataclasses.replace(tick, hessian=hessian, gradient=gradient)
    return tick if last is None else last.add_to(tick)


class TwistTarget:
    """``weight/2 |q - q_ref|^2``: each gripper's twist pulled towards a reference twist.

    Args:
        reference: (G, 6) the reference twists ``[v, w]`` (m/s, rad/s), or a callable
            ``reference(tick) -> (G, 6)`` (e.g. the last command, for smooth motion).
        weight: the pull, in the least squares' units per (m/s)^2: relative to ``J^T W J``,
            whose scale is the sum of the task's weights times the model's rigidity squared.
        relative: if True (default), ``weight`` is relative to the mean translation diagonal of
            the tick's ``J^T W J`` (so that ``weight = 1`` weighs a unit twist error as much as
            the task's rows weigh a unit point error), else absolute.
    """

    def __init__(self, reference: Any, weight: float = 0.1, *, relative: bool = True) -> None:
        self.reference = reference
        self.weight = as_scalar("weight", weight, minimum=0.0)
        self.relative = bool(relative)

    def objective(self, tick: Tick) -> tuple[FloatArray, FloatArray]:
        """``(w I, w q_ref)``."""
        g = tick.n_grippers
        ref = self.reference(tick) if callable(self.reference) else self.reference
        q_ref = as_array("reference", ref, (g, 6)).reshape(-1)
        w = self.weight
        if self.relative:
            diag = np.diagonal(tick.hessian).reshape(g, 6)[:, :3]
            w *= float(diag.mean()) if diag.size else 0.0
        return w * np.eye(6 * g), w * q_ref
