"""Rest-configuration geometry: gripper distances (Euclidean and geodesic) and pair sets."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import dr_qp

from .conftest import SPACING, make_grid


def _as_set(pairs):
    return {tuple(sorted(map(int, p))) for p in pairs}


def _triangulated_grid(rows, cols):
    idx = np.arange(rows * cols).reshape(rows, cols)
    a, b = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    c, d = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    return np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])


def test_euclidean_rest_distances_are_the_nearest_grasped_node():
    rest = make_grid(6, 7)
    nodes = [[0, 8], [41], [20, 21, 22]]
    d = dr_qp.rest_distances(rest, nodes)
    assert d.shape == (42, 3)
    brute = np.stack([np.linalg.norm(rest[:, None] - rest[a][None], axis=2).min(axis=1) for a in nodes], axis=1)
    np.testing.assert_allclose(d, brute, atol=1e-15)
    for g, a in enumerate(nodes):
        assert np.all(d[a, g] == 0.0)


def test_geodesic_agrees_with_euclidean_along_grid_axes_and_exceeds_it_off_axis():
    rows, cols = 6, 7
    rest = make_grid(rows, cols)
    corner = 0
    euclid = dr_qp.rest_distances(rest, [[corner]])[:, 0]
    geo = dr_qp.rest_distances(rest, [[corner]], edges=dr_qp.grid_edge_pairs(rows, cols))[:, 0]
    r, c = np.divmod(np.arange(rows * cols), cols)
    on_axis = (r == 0) | (c == 0)
    np.testing.assert_allclose(geo[on_axis], euclid[on_axis], atol=1e-12)
    np.testing.assert_allclose(geo, SPACING * (r + c), atol=1e-12)  # Manhattan over 4-neighbours
    assert np.all(geo[~on_axis] > euclid[~on_axis] + 1e-6)
    # with both diagonals the graph distance along the main diagonal is Euclidean again
    diag = dr_qp.rest_distances(rest, [[corner]], edges=dr_qp.grid_edge_pairs(rows, cols, diagonals=True))[:, 0]
    on_diagonal = r == c
    np.testing.assert_allclose(diag[on_diagonal], euclid[on_diagonal], atol=1e-12)
    assert np.all(diag <= geo + 1e-15) and np.all(diag >= euclid - 1e-12)


def test_geodesic_exceeds_euclidean_on_a_curved_strip():
    """A 2 x 21 strip bent into a half cylinder of radius 0.1 m: along-cloth is the arc."""
    n, radius = 21, 0.1
    theta = np.linspace(0.0, np.pi, n)
    arc = np.stack([radius * np.cos(theta), np.zeros(n), radius * np.sin(theta)], axis=1)
    rest = np.concatenate([arc, arc + [0.0, 0.02, 0.0]])
    edges = np.concatenate([[[i, i + 1] for i in range(n - 1)], [[n + i, n + i + 1] for i in range(n - 1)]])
    edges = np.concatenate([edges, [[i, n + i] for i in range(n)]])
    geo = dr_qp.rest_distances(rest, [[0]], edges=edges)[:, 0]
    euclid = dr_qp.rest_distances(rest, [[0]])[:, 0]
    chord = 2 * radius * np.sin(np.pi / (2 * (n - 1)))
    assert geo[n - 1] == pytest.approx((n - 1) * chord, rel=1e-12)  # ~ pi r
    assert euclid[n - 1] == pytest.approx(2 * radius, rel=1e-12)
    assert np.all(geo[1:n] > euclid[1:n] - 1e-15) and geo[n - 1] > 1.5 * euclid[n - 1]
    # a Controller built with geodesic=True uses these distances
    ctrl = dr_qp.Controller(rest, [[0], [n - 1]], edges=edges, geodesic=True)
    np.testing.assert_allclose(ctrl.distances[:, 0], geo)
    assert ctrl.distances[0, 1] == pytest.approx((n - 1) * chord)


def test_geodesic_distance_of_an_unconnected_node_is_infinite():
    rest = make_grid(1, 4)
    edges = np.array([[0, 1], [1, 2]])  # node 3 is not connected
    d = dr_qp.rest_distances(rest, [[0]], edges=edges)[:, 0]
    np.testing.assert_allclose(d[:3], [0.0, SPACING, 2 * SPACING])
    assert d[3] == np.inf
    # the Jacobian accepts that output: the node gets zero influence, for every k (also k = 0,
    # where exp(-0 * inf) would be NaN)
    for k in (14.0, 0.0):
        jac = dr_qp.diminishing_rigidity_jacobian(rest, rest[:1], d[:, None], k, k)
        assert np.all(np.isfinite(jac)) and np.all(jac[9:] == 0.0)
        np.testing.assert_allclose(jac[[0, 3, 6], 0], np.exp(-k * d[:3]))
        ctrl = dr_qp.Controller(rest, [[0]], edges=edges, geodesic=True, k_trans=k, k_rot=k)
        cmd = ctrl.step(rest, [[*rest[0], 0.0, 0.0, 0.0, 1.0]], np.tile([0.0, 0.0, 0.01], (4, 1)))
        assert np.all(np.isfinite(cmd.twists))
    with pytest.raises(dr_qp.InvalidInputError, match="distances"):
        dr_qp.diminishing_rigidity_jacobian(rest, rest[:1], np.where(np.isinf(d), np.nan, d)[:, None])


@pytest.mark.parametrize("rows, cols", [(1, 5), (4, 4), (6, 9)])
def test_grid_edge_pair_counts(rows, cols):
    four = dr_qp.grid_edge_pairs(rows, cols)
    assert len(four) == rows * (cols - 1) + (rows - 1) * cols
    assert len(_as_set(four)) == len(four)
    rest = make_grid(rows, cols)
    np.testing.assert_allclose(dr_qp.pair_lengths(rest, four), SPACING)
    eight = dr_qp.grid_edge_pairs(rows, cols, diagonals=True)
    assert len(eight) == len(four) + 2 * (rows - 1) * (cols - 1)
    lengths = dr_qp.pair_lengths(rest, eight)
    assert np.all(np.isclose(lengths, SPACING) | np.isclose(lengths, SPACING * np.sqrt(2)))
    if rows > 1 and cols > 1:  # the default neighbour set of a regular grid is the 4-neighbours
        assert _as_set(dr_qp.neighbour_pairs(rest)) == _as_set(four)
        assert _as_set(dr_qp.neighbour_pairs(rest, factor=1.5)) == _as_set(eight)


def test_mesh_edge_pairs_of_a_triangulated_grid():
    rows, cols = 5, 6
    faces = _triangulated_grid(rows, cols)
    edges = dr_qp.mesh_edge_pairs(faces)
    assert len(faces) == 2 * (rows - 1) * (cols - 1)
    # Euler: V - E + F = 1 for a disc
    assert rows * cols - len(edges) + len(faces) == 1
    assert np.all(edges[:, 0] < edges[:, 1]) and len(_as_set(edges)) == len(edges)
    assert _as_set(dr_qp.grid_edge_pairs(rows, cols)) <= _as_set(edges)


def test_k_ring_pairs_match_graph_distance():
    rows, cols = 4, 5
    edges = dr_qp.grid_edge_pairs(rows, cols)
    assert _as_set(dr_qp.k_ring_pairs(edges, 1)) == _as_set(edges)
    r, c = np.divmod(np.arange(rows * cols), cols)
    for k in (2, 3):
        expected = {
            (i, j) for i, j in itertools.combinations(range(rows * cols), 2) if abs(r[i] - r[j]) + abs(c[i] - c[j]) <= k
        }
        pairs = dr_qp.k_ring_pairs(edges, k)
        assert _as_set(pairs) == expected and len(pairs) == len(expected)
    path = np.array([[i, i + 1] for i in range(9)])
    assert len(dr_qp.k_ring_pairs(path, 2)) == 9 + 8
    assert len(dr_qp.k_ring_pairs(path, 2, n_nodes=12)) == 9 + 8  # isolated extra nodes add none


@pytest.mark.parametrize("n", [2, 3, 17])
def test_all_pairs_count(n):
    pairs = dr_qp.all_pairs(n)
    assert len(pairs) == n * (n - 1) // 2
    assert np.all(pairs[:, 0] < pairs[:, 1]) and len(_as_set(pairs)) == len(pairs)
    assert pairs.min() == 0 and pairs.max() == n - 1


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda: dr_qp.grid_edge_pairs(0, 3), "rows"),
        (lambda: dr_qp.grid_edge_pairs(3, 2.5), "cols"),
        (lambda: dr_qp.all_pairs(1), "n_nodes"),
        (lambda: dr_qp.mesh_edge_pairs(np.zeros((3, 4), dtype=int)), "faces"),
        (lambda: dr_qp.mesh_edge_pairs(np.zeros((3, 3))), "faces"),
        (lambda: dr_qp.k_ring_pairs([[0, 1], [1, 2]], 0), "k"),
        (lambda: dr_qp.rest_distances(make_grid(2, 2), [[0, 4]]), "gripper_nodes[0]"),
        (lambda: dr_qp.rest_distances(make_grid(2, 2), [[0]], edges=np.zeros((0, 2), dtype=int)), "edges"),
        (lambda: dr_qp.pair_lengths(make_grid(2, 2), [[0, 1, 2]]), "pairs"),
        (lambda: dr_qp.neighbour_pairs(make_grid(2, 2), factor=1.0), "factor"),
    ],
)
def test_bad_input_names_the_argument(call, name):
    with pytest.raises(dr_qp.InvalidInputError) as info:
        call()
    assert info.value.argument == name
    assert str(info.value).startswith(f"{name}: expected")


def test_neighbour_pairs_leave_no_point_without_a_pair_on_a_graded_mesh() -> None:
    """Spacing doubling across the mesh (0.5 to 1 cm): a global radius left half the points
    without a pair; the local spacing gives every point one.
    """
    xs = np.cumsum(np.concatenate([[0.0], np.linspace(0.005, 0.01, 20)]))
    gx, gz = np.meshgrid(xs, xs)
    rest = np.stack([gx.ravel(), np.zeros(gx.size), gz.ravel()], axis=1)
    pairs = dr_qp.neighbour_pairs(rest)
    assert set(pairs.ravel()) == set(range(len(rest)))
    # on a regular grid it is still the 4-neighbours
    grid = make_grid(5, 5)
    assert len(dr_qp.neighbour_pairs(grid)) == 2 * 5 * 4


def test_neighbour_pairs_connect_clustered_points():
    # a rope's cross-sections: four points 3 mm apart, 4 cm between sections
    sections = np.arange(6)[:, None] * np.array([0.04, 0.0, 0.0])
    ring = np.array([[0.0, 0.0, 0.0], [0.0, 0.003, 0.0], [0.0, -0.0015, 0.0026], [0.0, -0.0015, -0.0026]])
    x = (sections[:, None, :] + ring[None]).reshape(-1, 3)
    pairs = dr_qp.geometry.neighbour_pairs(x)
    lengths = np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1)
    assert np.sum(lengths > 0.03) == 5  # one link between each two sections: the spanning tree's
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    graph = coo_matrix((np.ones(len(pairs)), tuple(pairs.T)), shape=(len(x), len(x)))
    assert connected_components(graph, directed=False)[0] == 1
    tree = dr_qp.geometry.spanning_pairs(x)
    assert len(tree) == len(x) - 1 and {tuple(p) for p in tree} <= {tuple(p) for p in pairs}


def test_neighbour_pairs_of_a_grid_are_its_four_neighbours_with_the_spanning_tree():
    x = np.stack(np.meshgrid(np.arange(7) * 0.02, np.arange(5) * 0.02, [0.0], indexing="ij"), -1).reshape(-1, 3)
    pairs = dr_qp.geometry.neighbour_pairs(x)
    lengths = np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1)
    assert len(pairs) == 6 * 5 + 7 * 4 and np.allclose(lengths, 0.02)
