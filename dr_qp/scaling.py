"""How the formulations scale their QPs, so that the solvers see entries and answers of order 1: one rule.

Every QP of a tick is solved for ``y = x / (d size)`` (:class:`VariableScaling`): ``d`` is the
Jacobi scaling of its Hessian (:func:`jacobi_scaling`: the scaled Hessian has a unit diagonal),
capped where the QP bounds the variable, and ``size`` the largest entry of an estimate of the
scaled answer (:func:`answer_size`: ``y`` then has entries of order 1, whatever k, so the
solvers' tolerances are relative to the answer).  Rows ``G x <= h`` become ``(G d size) y <= h``,
so their right-hand sides, and how far a row is violated, keep their units.  The paper QP's
least squares (unbounded), the constrained QP and its slowest-twist QPs (the speed box) use it;
the projection QP of equation (2) has the identity as its Hessian (``d = 1``), so it scales by
``size`` alone.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ._validation import FloatArray

__all__ = ["VariableScaling", "jacobi_scaling", "answer_size", "in_twists"]


def jacobi_scaling(h: FloatArray) -> FloatArray:
    """``diag(h)^-1/2`` (1 where the diagonal is not positive): the Jacobi scaling of a QP's variable."""
    diag = h.diagonal()
    return 1.0 / np.sqrt(np.where(diag > 0.0, diag, 1.0))


def answer_size(x: FloatArray) -> float:
    """Scale of a QP's variable: the largest entry of an estimate of its answer, at least 1.

    A QP is solved for ``x / size``; below 1 (m/s, rad/s) it is left as it is, since the
    solvers' absolute tolerances are then already small next to the speed limit.
    """
    top = float(np.abs(x).max()) if x.size else 0.0  # the methods: np.max costs 3 us a call
    return top if math.isfinite(top) and top > 1.0 else 1.0


class VariableScaling:
    """The variable ``y = x / s`` of a QP with Hessian ``H`` (the module's one rule).

    ``s = d' size``, ``d' = min(diag(H)^-1/2, bound / size)``: the Jacobi scaling times the size
    of the estimate (:func:`answer_size` of ``estimate / d``), capped so that no variable is
    stretched past its bound (a bounded variable then spans at most ``[-1, 1]``).  The
    objective is divided by ``size^2 m``, ``m`` the largest diagonal of ``D' H D'``: 1, and not
    applied, without a bound (the Jacobi-scaled Hessian has a unit diagonal) or when ``size > 1``
    (the column that sets the size is within its bound, so keeps its unit diagonal).

    Without a bound (the least squares, whose answer can be 1e20 m/s at k = 1e3) this is the
    Jacobi scaling.  With the speed box (the constrained QP) the cap acts on the weakly
    determined columns: Jacobi-scaled, a one-node gripper's rotation at k = 200 got bounds 1e6
    times narrower than the others', and clarabel's answer was 2.3 rad/s off
    (``tests/test_degenerate.py``).

    Args:
        hessian: (n, n) the QP's Hessian ``H``.
        estimate: (n,) an estimate of its answer ``x`` (the closed form, or the reference of
            the constrained QP), in the variable's units (m/s, rad/s).
        bound: (n,) the largest ``|x|`` the QP allows (its box), or None.

    Attributes:
        d: (n,) ``d'``; size: the largest entry of ``estimate / diag(H)^-1/2``, at least 1;
        m: the objective's normalisation.
    """

    def __init__(self, hessian: FloatArray, estimate: FloatArray, bound: FloatArray | None = None) -> None:
        d = jacobi_scaling(hessian)
        self.size = answer_size(estimate / d)
        self.m = 1.0
        if bound is not None and d.size:
            d = np.minimum(d, bound / self.size)
            # with size > 1 the column that sets it is within its bound (an estimate inside the
            # box), so it keeps its unit diagonal: m is 1 to rounding, and is left at 1
            if self.size == 1.0:
                top = float((hessian.diagonal() * (d * d)).max())
                self.m = top if top > 0 else 1.0
        self.d = d
        self.scale = d * self.size  #: (n,) ``d' size``: ``x = scale * y`` (``Command.problem_scales``)

    def hessian(self, h: FloatArray) -> FloatArray:
        """(n, n) ``D' H D' / m``: the Hessian of ``y`` (the objective divided by ``size^2 m``)."""
        out = h * np.outer(self.d, self.d)
        return out if self.m == 1.0 else out / self.m

    def gradient(self, g: FloatArray) -> FloatArray:
        """(n,) ``D' g / (size m)``: the linear term of ``y`` for ``1/2 x^T H x - g^T x``."""
        out = self.d * g / self.size
        return out if self.m == 1.0 else out / self.m

    def point(self, x: FloatArray) -> FloatArray:
        """(n,) ``x`` in the scaled variable (a reference, a bound, a fallback answer)."""
        return x / self.scale

    def rows(self, g: FloatArray) -> FloatArray:
        """(m, n) rows over ``y`` with the same right-hand sides: ``G D' size``."""
        return g * self.scale

    def back(self, y: FloatArray) -> FloatArray:
        """(n,) the answer ``x`` of a solved ``y``."""
        return self.scale * y


def in_twists(problem: Any, scale: FloatArray) -> Any:
    """A solved problem (``Command.problems[label]``) over the twists themselves, m/s and rad/s.

    The solver saw ``y = x / scale`` (``Command.problem_scales[label]``); the problem returned
    is the same QP over ``x``, its objective divided by the same constant: its minimiser is the
    twist, its rows ``G x <= h`` have the same ``h``, its bounds are the speed box.  Sparse
    matrices stay sparse.
    """
    import qpsolvers  # lazily: pinv mode never needs it
    import scipy.sparse as sp

    s = np.asarray(scale, dtype=float)
    inv = 1.0 / s

    def columns(m: Any) -> Any:  # m @ diag(1 / scale)
        if m is None:
            return None
        return (m @ sp.diags(inv)).tocsc() if sp.issparse(m) else np.asarray(m) * inv

    p = problem.P
    p = (sp.diags(inv) @ p @ sp.diags(inv)).tocsc() if sp.issparse(p) else np.asarray(p) * np.outer(inv, inv)
    lb = None if problem.lb is None else np.asarray(problem.lb) * s
    ub = None if problem.ub is None else np.asarray(problem.ub) * s
    q = np.asarray(problem.q) * inv
    return qpsolvers.Problem(p, q, columns(problem.G), problem.h, columns(problem.A), problem.b, lb, ub)
