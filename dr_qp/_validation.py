"""Input checks at the library's boundary.

Every public function coerces and checks its inputs once, here, and raises
:class:`~dr_qp.errors.InvalidInputError` naming the argument, the expected form and what came.
Inside a control tick the arrays are then trusted.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import InvalidInputError

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
IntArray = NDArray[np.intp]


def describe(value: Any) -> str:
    """Short description of a value for an error message: shape and dtype for arrays."""
    if isinstance(value, np.ndarray):
        return f"array of shape {value.shape} and dtype {value.dtype}"
    if isinstance(value, (list, tuple)):
        try:
            arr = np.asarray(value)
            if arr.dtype != object:
                return f"{type(value).__name__} of shape {arr.shape}"
        except (ValueError, TypeError):
            pass
        return f"{type(value).__name__} of length {len(value)}"
    return repr(value) if len(repr(value)) < 80 else type(value).__name__


def as_array(name: str, value: Any, shape: tuple[int | None, ...], *, finite: bool = True) -> FloatArray:
    """Coerce ``value`` to a float64 array of ``shape`` (``None`` is any length).

    Raises:
        InvalidInputError: wrong number of dimensions or length, non-numeric, or (with
            ``finite``) NaN or infinite entries.
    """
    # called several times per control tick: the fast path is one asarray, one shape comparison
    # and one isfinite; the messages are only formatted on failure
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidInputError(name, f"a numeric array of shape {_shape_text(shape)}", describe(value)) from None
    if arr.shape != shape and (
        arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape))
    ):
        raise InvalidInputError(name, f"an array of shape {_shape_text(shape)}", describe(arr))
    if finite and not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))
        raise InvalidInputError(
            name, "finite values", f"{len(bad)} NaN or infinite entries, first at index {tuple(bad[0])}"
        )
    return arr


def _shape_text(shape: tuple[int | None, ...]) -> str:
    """``(3, *)`` for ``(3, None)``; a 1-D shape as numpy writes it, ``(N,)``."""
    dims = ["*" if s is None else str(s) for s in shape]
    return "(" + ", ".join(dims) + ("," if len(dims) == 1 else "") + ")"


def as_points(name: str, value: Any, n: int | None = None) -> FloatArray:
    """An (n, 3) float array of finite point coordinates in metres."""
    return as_array(name, value, (n, 3))


def as_scalar(name: str, value: Any, *, minimum: float | None = None, strict: bool = False) -> float:
    """A finite float, optionally at least (or, with ``strict``, above) ``minimum``."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InvalidInputError(name, "a real number", describe(value)) from None
    if not np.isfinite(x):
        raise InvalidInputError(name, "a finite real number", repr(value))
    if minimum is not None and (x < minimum or (strict and x == minimum)):
        op = ">" if strict else ">="
        raise InvalidInputError(name, f"a number {op} {minimum}", repr(value))
    return x


def as_index_sets(name: str, value: Any, n: int) -> list[IntArray]:
    """A sequence of non-empty sets of distinct node indices in ``[0, n)``."""
    if isinstance(value, np.ndarray) and value.ndim == 2:
        value = list(value)
    if not isinstance(value, Sequence) or isinstance(value, (str, bytes)) or len(value) == 0:
        raise InvalidInputError(name, "a non-empty sequence of sequences of node indices", describe(value))
    out: list[IntArray] = []
    for g, nodes in enumerate(value):
        arr = np.asarray(nodes)
        if arr.ndim != 1 or arr.size == 0:
            raise InvalidInputError(f"{name}[{g}]", "a non-empty 1-D sequence of node indices", describe(arr))
        if not np.issubdtype(arr.dtype, np.integer):
            raise InvalidInputError(f"{name}[{g}]", "integer node indices", f"dtype {arr.dtype}")
        if arr.min() < 0 or arr.max() >= n:
            raise InvalidInputError(
                f"{name}[{g}]", f"node indices in [0, {n})", f"indices from {arr.min()} to {arr.max()}"
            )
        if np.unique(arr).size != arr.size:
            raise InvalidInputError(f"{name}[{g}]", "distinct node indices", "duplicated indices")
        out.append(arr.astype(np.intp))
    return out


def as_pairs(name: str, value: Any, n: int) -> IntArray:
    """A (P, 2) array of node index pairs in ``[0, n)`` with distinct ends."""
    arr = np.asarray(value)
    if arr.size == 0:
        return np.zeros((0, 2), dtype=np.intp)
    if arr.ndim != 2 or arr.shape[1] != 2 or not np.issubdtype(arr.dtype, np.integer):
        raise InvalidInputError(name, "an integer array of shape (P, 2)", describe(arr))
    if arr.min() < 0 or arr.max() >= n:
        raise InvalidInputError(name, f"node indices in [0, {n})", f"indices from {arr.min()} to {arr.max()}")
    if np.any(arr[:, 0] == arr[:, 1]):
        raise InvalidInputError(name, "pairs of two different nodes", "a pair (i, i)")
    return arr.astype(np.intp)


def as_quaternion(name: str, value: Any) -> FloatArray:
    """A unit quaternion ``(x, y, z, w)``; normalised, error if (near) zero."""
    q = as_array(name, value, (4,))
    norm = float(np.linalg.norm(q))
    if norm < 1e-9:
        raise InvalidInputError(name, "a non-zero quaternion (x, y, z, w)", repr(q.tolist()))
    return q / norm


def as_lengths(name: str, value: Any, p: int) -> FloatArray:
    """``value`` as (p,) positive lengths, m."""
    arr = as_array(name, value, (p,))
    if np.any(arr <= 0):
        raise InvalidInputError(name, "positive rest lengths (m)", f"minimum {arr.min()}")
    return arr


def check_choice(name: str, value: Any, choices: Sequence[str]) -> str:
    """``value`` must be one of ``choices``."""
    if value not in choices:
        raise InvalidInputError(name, "one of " + ", ".join(repr(c) for c in choices), repr(value))
    return str(value)
