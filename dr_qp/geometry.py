"""Rest-configuration geometry: gripper distances and the pair sets of the stretching terms.

Nothing here builds an N x N array: distances go through a k-d tree (Euclidean) or a sparse
graph (geodesic), and pair sets are lists of index pairs.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ._validation import FloatArray, IntArray, as_index_sets, as_pairs, as_points, as_scalar
from .errors import InvalidInputError

__all__ = [
    "rest_distances",
    "pair_lengths",
    "grid_edge_pairs",
    "mesh_edge_pairs",
    "k_ring_pairs",
    "all_pairs",
    "neighbour_pairs",
    "spanning_pairs",
    "baseline_pairs",
    "row_norms",
]

_ONES3 = np.ones(3)


def row_norms(vectors: FloatArray) -> FloatArray:
    """(K,) Euclidean norms of the rows of (K, 3) vectors, unchecked (the tick's hot path).

    ``sqrt((v * v) @ 1)``: three times faster than ``einsum("ij,ij->i")`` and ``norm(axis=1)``
    on a few thousand rows; NaN rows give NaN.
    """
    return np.sqrt((vectors * vectors) @ _ONES3)


def rest_distances(rest_points: Any, gripper_nodes: Sequence[Any], edges: Any = None) -> FloatArray:
    """Distance from every point to every gripper's grasped nodes, on the rest configuration.

    ``d_ig = min over a in A_g of dist_rest(a, i)``.

    Args:
        rest_points: (N, 3) rest positions, m.
        gripper_nodes: G sequences of node indices grasped by each gripper.
        edges: optional (E, 2) mesh edges.  ``None`` (default, the reference implementation):
            Euclidean distance between rest positions, equal to the along-cloth distance for a
            flat cloth.  Given: graph-geodesic distance over the edges weighted by their rest
            lengths (scipy's csgraph Dijkstra), for objects that are not flat at rest; a node
            not connected to a gripper's nodes gets ``inf`` distance (zero influence).

    Returns:
        (N, G) distances, m.
    """
    from scipy.sparse import coo_matrix  # lazily: scipy is slow to import
    from scipy.sparse.csgraph import dijkstra
    from scipy.spatial import cKDTree

    x = as_points("rest_points", rest_points)
    nodes = as_index_sets("gripper_nodes", gripper_nodes, len(x))
    if edges is None:
        return np.stack([cKDTree(x[a]).query(x)[0] for a in nodes], axis=1)
    e = as_pairs("edges", edges, len(x))
    if len(e) == 0:
        raise InvalidInputError("edges", "at least one mesh edge for geodesic distances", "no edges")
    w = np.linalg.norm(x[e[:, 1]] - x[e[:, 0]], axis=1)
    # csgraph treats explicit zeros as missing edges: keep coincident nodes connected
    w = np.maximum(w, 1e-12)
    graph = coo_matrix((w, (e[:, 0], e[:, 1])), shape=(len(x), len(x))).tocsr()
    return np.stack([dijkstra(graph, directed=False, indices=a, min_only=True) for a in nodes], axis=1)


def pair_lengths(points: Any, pairs: Any) -> FloatArray:
    """Lengths |x_j - x_i| (P,) in m of the pairs (P, 2) on points (N, 3)."""
    x = as_points("points", points)
    p = as_pairs("pairs", pairs, len(x))
    return np.linalg.norm(x[p[:, 1]] - x[p[:, 0]], axis=1)


def grid_edge_pairs(rows: int, cols: int, diagonals: bool = False) -> IntArray:
    """4-neighbour pairs of a row-major grid (node ``r * cols + c``), optionally with both diagonals.

    Args:
        rows: number of grid rows (>= 1).
        cols: number of grid columns (>= 1).
        diagonals: also pair (r, c) with (r+1, c+1) and (r+1, c-1).

    Returns:
        (P, 2) node index pairs.
    """
    for name, v in (("rows", rows), ("cols", cols)):
        if int(v) != v or v < 1:
            raise InvalidInputError(name, "a positive integer", repr(v))
    idx = np.arange(rows * cols).reshape(rows, cols)
    parts = [
        np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], axis=1),
        np.stack([idx[:-1, :].ravel(), idx[1:, :].ravel()], axis=1),
    ]
    if diagonals:
        parts.append(np.stack([idx[:-1, :-1].ravel(), idx[1:, 1:].ravel()], axis=1))
        parts.append(np.stack([idx[:-1, 1:].ravel(), idx[1:, :-1].ravel()], axis=1))
    return np.concatenate(parts).astype(np.intp)


def mesh_edge_pairs(faces: Any) -> IntArray:
    """Unique undirected edges (P, 2), smaller index first, of a triangle mesh ``faces`` (F, 3)."""
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3 or not np.issubdtype(f.dtype, np.integer):
        raise InvalidInputError("faces", "an integer array of shape (F, 3)", f"shape {f.shape}, dtype {f.dtype}")
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e = np.sort(e, axis=1)
    return np.unique(e, axis=0).astype(np.intp)


def k_ring_pairs(edges: Any, k: int, n_nodes: int | None = None) -> IntArray:
    """Pairs of nodes at most ``k`` edges apart on the mesh graph (P, 2), smaller index first.

    Args:
        edges: (E, 2) mesh edges.
        k: ring size (1 gives the edges themselves).
        n_nodes: number of nodes (default: one more than the largest index).
    """
    from scipy.sparse import coo_matrix  # lazily: scipy is slow to import

    e = np.asarray(edges)
    n = int(e.max()) + 1 if n_nodes is None else int(n_nodes)
    e = as_pairs("edges", e, n)
    if int(k) != k or k < 1:
        raise InvalidInputError("k", "a positive integer", repr(k))
    a = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)).tocsr()
    a = ((a + a.T) > 0).astype(np.int8)
    reach = a.copy()
    power = a.copy()
    for _ in range(int(k) - 1):
        power = ((power @ a) > 0).astype(np.int8)
        reach = ((reach + power) > 0).astype(np.int8)
    upper = coo_matrix(reach)
    keep = upper.row < upper.col
    return np.stack([upper.row[keep], upper.col[keep]], axis=1).astype(np.intp)


def all_pairs(n_nodes: int) -> IntArray:
    """Every pair i < j of ``n_nodes`` nodes (P = n(n-1)/2, 2): the original reference's set.

    Quadratic in the number of nodes: meant for small objects.
    """
    if int(n_nodes) != n_nodes or n_nodes < 2:
        raise InvalidInputError("n_nodes", "an integer >= 2", repr(n_nodes))
    i, j = np.triu_indices(int(n_nodes), k=1)
    return np.stack([i, j], axis=1).astype(np.intp)


def neighbour_pairs(rest_points: Any, factor: float = 1.2) -> IntArray:
    """Pairs of points closer at rest than ``factor`` times their local spacing.

    The default pair set when no mesh is given.  A point's local spacing is the distance to its
    nearest neighbour; a pair (i, j) is kept when its rest length is at most ``factor`` times the
    larger of the two points' spacings.  On a regular grid factor 1.2 keeps the 4-neighbours
    (the reference's later code) and 1.5 adds both diagonals; on a mesh whose spacing varies,
    every point still gets a pair (at least the one to its nearest neighbour).  The pairs also
    connect the object: the edges of a minimum spanning tree of the rest points
    (:func:`spanning_pairs`) are always among them.  Without them, points that come in tight
    clusters (a rope's cross-sections, 3 mm across and 4 cm apart) get only the pairs inside each
    cluster, and nothing watches the object's stretch between them (measured on the harness's
    rope: no pair along it, while it stretched 41 %).  On a regular grid the tree's edges are
    4-neighbours, so the set does not change.  Built with a k-d tree (no N x N array).

    Args:
        rest_points: (N, 3) rest positions, m.
        factor: radius as a multiple of the local spacing (> 1).

    Returns:
        (P, 2) pairs, smaller index first, sorted.
    """
    from scipy.spatial import cKDTree  # lazily: scipy is slow to import

    x = as_points("rest_points", rest_points)
    factor = as_scalar("factor", factor, minimum=1.0, strict=True)
    if len(x) < 2:
        return np.zeros((0, 2), dtype=np.intp)
    tree = cKDTree(x)
    nn = tree.query(x, k=2)[0][:, 1]
    if np.any(nn <= 0):
        raise InvalidInputError("rest_points", "distinct rest positions", "coincident points")
    candidates = tree.query_pairs(factor * float(nn.max()), output_type="ndarray")
    if len(candidates) == 0:
        return np.zeros((0, 2), dtype=np.intp)
    length = np.linalg.norm(x[candidates[:, 1]] - x[candidates[:, 0]], axis=1)
    local = factor * np.maximum(nn[candidates[:, 0]], nn[candidates[:, 1]])
    pairs = np.sort(candidates[length <= local * (1.0 + 1e-12)], axis=1)
    pairs = np.unique(np.concatenate([pairs, spanning_pairs(x, tree)]), axis=0)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))].astype(np.intp)


def spanning_pairs(rest_points: Any, tree: Any = None, neighbours: int = 12) -> IntArray:
    """The edges (N - 1, 2) of a minimum spanning tree of the rest points (N, 3), smaller index first.

    The tree of the graph of each point's ``neighbours`` nearest points (Euclidean lengths,
    scipy's ``minimum_spanning_tree``); where that graph falls into pieces, the nearest pair of
    points between two pieces joins them, until one piece is left.  ``tree``: a ``cKDTree`` of the
    points, if one is at hand.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components, minimum_spanning_tree
    from scipy.spatial import cKDTree

    x = np.asarray(rest_points, dtype=np.float64)
    n = len(x)
    if n < 2:
        return np.zeros((0, 2), dtype=np.intp)
    tree = cKDTree(x) if tree is None else tree
    k = min(n, neighbours + 1)
    dist, idx = tree.query(x, k=k)
    rows = np.repeat(np.arange(n), k - 1)
    edges = [np.column_stack([rows, idx[:, 1:].ravel()])]
    lengths = [dist[:, 1:].ravel()]
    while True:  # join the pieces of the neighbour graph, nearest pair first (rarely more than once)
        graph = coo_matrix((np.concatenate(lengths), tuple(np.concatenate(edges).T)), shape=(n, n))
        pieces, label = connected_components(graph, directed=False)
        if pieces == 1:
            break
        inside = np.flatnonzero(label == label[0])
        d, j = cKDTree(x[label != label[0]]).query(x[inside])
        a = int(np.argmin(d))
        edges.append(np.array([[inside[a], np.flatnonzero(label != label[0])[j[a]]]]))
        lengths.append(np.array([d[a]]))
    mst = minimum_spanning_tree(graph).tocoo()
    return np.sort(np.column_stack([mst.row, mst.col]), axis=1).astype(np.intp)


def baseline_pairs(rest_points: Any, baseline: float, pairs: Any = None) -> IntArray:
    """Straight chains of neighbour links about ``baseline`` long: the stretch pairs for noisy sensing.

    A sensed pair length's relative noise falls as ``1 / length``, so under sensing noise the
    stretching term watches pairs several spacings long instead of neighbours
    (:func:`dr_qp.noise_baseline` gives the length).  From every neighbour link ``(i, j)``, in
    both directions, the chain is continued through the neighbour most nearly straight ahead
    until it is at least ``baseline`` long; its two ends form a pair.  Every node then starts a
    chain in every direction of its links (on a grid: a row and a column chain through each
    node), so the pairs cover the object densely, grasps included, and a chain's ratio is the
    mean stretch of its links.

    Args:
        rest_points: (N, 3) rest positions, m.
        baseline: shortest pair length, m (> 0).
        pairs: (P, 2) neighbour links to build the chains from (default
            :func:`neighbour_pairs`).

    Returns:
        (Q, 2) pairs, smaller index first, sorted, each at least ``baseline`` long at rest (a
        chain that reaches the boundary first is dropped).
    """
    x = as_points("rest_points", rest_points)
    baseline = as_scalar("baseline", baseline, minimum=0.0, strict=True)
    links = neighbour_pairs(x) if pairs is None else as_pairs("pairs", pairs, len(x))
    if len(links) == 0:
        return np.zeros((0, 2), dtype=np.intp)
    neighbours: list[list[int]] = [[] for _ in range(len(x))]
    for i, j in links.tolist():  # build time only, once per controller
        neighbours[i].append(j)
        neighbours[j].append(i)
    out = set()
    for i, j in np.concatenate([links, links[:, ::-1]]).tolist():
        start, prev, cur = i, i, j
        while np.linalg.norm(x[cur] - x[start]) < baseline:
            ahead = x[cur] - x[prev]
            options = [k for k in neighbours[cur] if k != prev]
            if not options:
                break
            cos = [
                float(np.dot(x[k] - x[cur], ahead)) / (np.linalg.norm(x[k] - x[cur]) * np.linalg.norm(ahead))
                for k in options
            ]
            best = int(np.argmax(cos))
            if cos[best] < 0.9:  # no neighbour straight ahead: the chain ends at the boundary
                break
            prev, cur = cur, options[best]
        if np.linalg.norm(x[cur] - x[start]) >= baseline * (1.0 - 1e-9):
            out.add((min(start, cur), max(start, cur)))
    if not out:
        return np.zeros((0, 2), dtype=np.intp)
    result = np.array(sorted(out), dtype=np.intp)
    return result
