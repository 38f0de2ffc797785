"""The cloth's square grid, pure numpy: node positions at rest, the mirror-symmetric triangulation, pairs.

The geometry of :mod:`dr_qp_sim.cloth` (its docstring): node ``row * n + col`` rests at
``(-L/2 + col s, 0, top - row s)``; :mod:`dr_qp_sim.cloth` re-exports every name.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from dr_qp.errors import InvalidInputError

__all__ = ["grid_points", "grid_faces", "mesh_edges", "structural_pairs", "mirror_nodes", "write_obj"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]


def grid_points(n: int, side: float = 0.5, top: float = 1.0, plane: str = "xz") -> FloatArray:
    """Rest positions of the ``n x n`` grid, node ``row * n + col``.

    Args:
        n: nodes per side.
        side: the side, m.
        top: the height of row 0 (``"xz"``) or of the whole grid (``"xy"``), m.
        plane: ``"xz"`` (the fold's cloth, hanging) or ``"xy"`` (flat, the coverage tasks' cloth).

    Returns:
    -------
    ndarray, shape (n*n, 3)
        ``(-side/2 + col s, 0, top - row s)`` in m (``"xz"``) or ``(-side/2 + col s, row s, top)``
        (``"xy"``), ``s = side / (n - 1)``.
    """
    s = side / (n - 1)
    rows, cols = np.divmod(np.arange(n * n), n)
    zero = np.zeros(n * n)
    if plane == "xy":
        return np.column_stack([-0.5 * side + cols * s, rows * s, zero + top]).astype(np.float64)
    return np.column_stack([-0.5 * side + cols * s, zero, top - rows * s]).astype(np.float64)


def quarter_mates(n: int) -> IntArray:
    """(n*n, 4) each node's four mates of a double fold: ``(r, c)``, ``(r, n-1-c)``, ``(n-1-r, c)``, ``(n-1-r, n-1-c)``.

    In rest coordinates ``(u, v)``: ``(u, v)``, ``(1-u, v)``, ``(u, 1-v)``, ``(1-u, 1-v)``; a cloth
    folded twice, in half and in half again, puts every node on its three mates.
    """
    rows, cols = np.divmod(np.arange(n * n), n)
    flip_r, flip_c = n - 1 - rows, n - 1 - cols
    return np.column_stack([rows * n + cols, rows * n + flip_c, flip_r * n + cols, flip_r * n + flip_c])


def grid_faces(n: int, diagonals: str = "mirrored") -> IntArray:
    """Triangulation of the grid, mirror-symmetric by default.

    Square ``(r, c)`` (nodes ``a = (r, c)``, ``b = (r, c+1)``, ``d = (r+1, c)``,
    ``e = (r+1, c+1)``) is split along ``a-e`` on the user side (``c < (n-2)/2``) and along
    ``b-d`` on the autonomous side, so that the mirror ``col -> n-1-col`` maps the mesh onto
    itself.  For even ``n`` the middle column of squares alternates by row.

    Parameters
    ----------
    n : int
        Nodes per side.
    diagonals : {"mirrored", "uniform"}
        ``"uniform"`` splits every square along ``a-e`` (not symmetric; for comparisons only).

    Returns:
    -------
    ndarray of int, shape (2 (n-1)^2, 3)
        Vertex indices of each triangle, counter-clockwise seen from -y (the same winding for
        every triangle).
    """
    if diagonals not in ("mirrored", "uniform"):
        raise InvalidInputError("diagonals", "'mirrored' or 'uniform'", f"{diagonals!r}")
    faces = []
    for r in range(n - 1):
        for c in range(n - 1):
            a, b = r * n + c, r * n + c + 1
            d, e = a + n, b + n
            mirror_c = n - 2 - c
            if diagonals == "uniform" or c < mirror_c:
                main = True
            elif c > mirror_c:
                main = False
            else:  # the middle square of an even grid: its own mirror image
                main = r % 2 == 0
            if main:  # diagonal a-e
                faces += [(a, d, e), (a, e, b)]
            else:  # diagonal b-d
                faces += [(a, d, b), (b, d, e)]
    return np.array(faces, dtype=np.intp).reshape(-1, 3)


def mesh_edges(faces: IntArray) -> IntArray:
    """Unique undirected edges of a triangle mesh.

    Parameters
    ----------
    faces : ndarray of int, shape (F, 3)

    Returns:
    -------
    ndarray of int, shape (E, 2)
        Each edge once, as ``(low, high)``, sorted.
    """
    faces = np.asarray(faces, dtype=np.intp)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    e.sort(axis=1)
    return np.unique(e, axis=0)


def structural_pairs(n: int) -> IntArray:
    """4-neighbour pairs of the grid: horizontal then vertical neighbours.

    Returns:
    -------
    ndarray of int, shape (2 n (n-1), 2)
        ``(i, j)`` with ``i < j``; rest length ``side / (n - 1)`` each.
    """
    idx = np.arange(n * n).reshape(n, n)
    horizontal = np.column_stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()])
    vertical = np.column_stack([idx[:-1, :].ravel(), idx[1:, :].ravel()])
    return np.concatenate([horizontal, vertical]).astype(np.intp)


def mirror_nodes(n: int) -> IntArray:
    """Index of each node's mirror image across x = 0: ``(r, c) -> (r, n-1-c)``.

    Returns:
    -------
    ndarray of int, shape (n*n,)
    """
    idx = np.arange(n * n).reshape(n, n)
    return idx[:, ::-1].ravel().copy()


def write_obj(path: str, points: FloatArray, faces: IntArray) -> None:
    """Write a single-group OBJ: one ``v`` line per point in order, then 1-based ``f`` lines."""
    with open(path, "w", encoding="ascii") as f:
        f.write("# dr_qp cloth grid\no cloth\n")
        for x, y, z in np.asarray(points, dtype=np.float64):
            f.write(f"v {x:.9f} {y:.9f} {z:.9f}\n")
        for a, b, c in np.asarray(faces, dtype=np.intp) + 1:
            f.write(f"f {a} {b} {c}\n")


# --------------------------------------------------------------------------- stability
