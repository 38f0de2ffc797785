"""How the formulations scale their QPs, so that the solvers see entries and answers of order 1.

Three rules: the whole problem divided by its largest diagonal entry (:func:`hessian_scale`), the
Jacobi scaling of the variable (:func:`jacobi_scaling`), and the variable divided by the size of
an estimate of the answer (:func:`answer_size`).
"""

from __future__ import annotations

import numpy as np

from ._validation import FloatArray

__all__ = ["hessian_scale", "jacobi_scaling", "answer_size"]


def hessian_scale(h: FloatArray) -> float:
    """Largest diagonal entry: the QP is divided by it so solvers see entries of order 1."""
    return float(np.max(np.abs(np.diag(h)))) if h.size else 0.0


def jacobi_scaling(h: FloatArray) -> FloatArray:
    """``diag(h)^-1/2`` (1 where the diagonal is not positive): the Jacobi scaling of a QP's variable."""
    diag = np.diagonal(h)
    return 1.0 / np.sqrt(np.where(diag > 0.0, diag, 1.0))


def answer_size(x: FloatArray) -> float:
    """Scale of a QP's variable: the largest entry of an estimate of its answer, at least 1.

    A QP is solved for ``x / size``; below 1 (m/s, rad/s) it is left as it is, since the
    solvers' absolute tolerances are then already small next to the speed limit.
    """
    top = float(np.max(np.abs(x))) if x.size else 0.0
    return top if np.isfinite(top) and top > 1.0 else 1.0
