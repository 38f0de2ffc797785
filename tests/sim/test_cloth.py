"""Cloth: grid numbering, OBJ order, mirror-symmetric mesh, stable hanging, small stretch, symmetry."""

from __future__ import annotations

import os
import tempfile

import numpy as np
import pybullet as p
import pytest
from dr_qp_sim.cloth import (
    STABILITY_LIMIT,
    ClothSpec,
    grid_faces,
    grid_points,
    make_cloth,
    mesh_edges,
    mirror_nodes,
    required_substeps,
    stability_ratio,
    structural_pairs,
    write_obj,
)
from dr_qp_sim.grippers import Gripper
from dr_qp_sim.soft_body import _index_map
from dr_qp_sim.world import DEFAULT_DT, DEFAULT_SUBSTEPS, close_world, make_world, step_parameters

N_SMALL = 15
DT = DEFAULT_DT


def _world(spec: ClothSpec) -> int:
    return make_world(dt=DT, substeps=required_substeps(spec, DT))


def _hang(spec: ClothSpec, corners: tuple[str, ...], seconds: float) -> dict:
    """Hang a cloth from corner grippers; record positions, the largest node speed and stretch."""
    client = _world(spec)
    try:
        cloth = make_cloth(client, spec)
        x0 = cloth.positions()
        for name in corners:
            Gripper(client, cloth.rest_points[cloth.corner_nodes[name]]).grasp(cloth)
        prev = x0
        speeds, stretch, finite = [], [], True
        for _ in range(int(round(seconds / DT))):
            p.stepSimulation(physicsClientId=client)
            x = cloth.positions()
            finite &= bool(np.all(np.isfinite(x)))
            speeds.append(float(np.max(np.linalg.norm(x - prev, axis=1)) / DT))
            stretch.append(float(cloth.stretch(x).max()))
            prev = x
        return {
            "cloth": cloth,
            "x0": x0,
            "x": prev,
            "speeds": np.array(speeds),
            "stretch": np.array(stretch),
            "finite": finite,
        }
    finally:
        close_world(client)


@pytest.fixture(scope="module")
def hanging() -> dict:
    """A 15 x 15 cloth hanging for 2 s from four corner grippers (default grasp radius)."""
    return _hang(ClothSpec(n=N_SMALL), ("top_left", "top_right", "bottom_left", "bottom_right"), 2.0)


# ----------------------------------------------------------------------------- geometry


def test_grid_numbering_and_corners() -> None:
    n, side, top = 5, 0.5, 1.0
    x = grid_points(n, side, top)
    s = side / (n - 1)
    for i in range(n * n):
        row, col = divmod(i, n)
        np.testing.assert_allclose(x[i], [-side / 2 + col * s, 0.0, top - row * s], atol=1e-15)
    np.testing.assert_allclose(x[0], [-0.25, 0, 1.0])  # top-left, user side
    np.testing.assert_allclose(x[n - 1], [0.25, 0, 1.0])  # top-right
    np.testing.assert_allclose(x[(n - 1) * n], [-0.25, 0, 0.5])  # bottom-left
    np.testing.assert_allclose(x[n * n - 1], [0.25, 0, 0.5])  # bottom-right


@pytest.mark.parametrize("n", [5, 15, 25])
def test_mesh_edges_are_grid_pairs_plus_one_diagonal_per_square(n: int) -> None:
    faces = grid_faces(n)
    assert faces.shape == (2 * (n - 1) ** 2, 3)
    edges = {tuple(e) for e in mesh_edges(faces)}
    pairs = {tuple(e) for e in structural_pairs(n)}
    assert len(pairs) == 2 * n * (n - 1)
    assert pairs <= edges
    diagonals = edges - pairs
    assert len(diagonals) == (n - 1) ** 2
    for a, b in diagonals:
        (ra, ca), (rb, cb) = divmod(a, n), divmod(b, n)
        assert abs(ra - rb) == 1 and abs(ca - cb) == 1


@pytest.mark.parametrize("n", [5, 15, 25, 45])
def test_triangulation_is_mirror_symmetric(n: int) -> None:
    mirror = mirror_nodes(n)
    edges = {tuple(e) for e in mesh_edges(grid_faces(n))}
    mirrored = {tuple(sorted((int(mirror[a]), int(mirror[b])))) for a, b in edges}
    assert mirrored == edges
    faces = {frozenset(f) for f in grid_faces(n).tolist()}
    assert {frozenset(int(mirror[v]) for v in f) for f in faces} == faces


def test_uniform_diagonals_are_not_symmetric() -> None:
    n = 15
    mirror = mirror_nodes(n)
    edges = {tuple(e) for e in mesh_edges(grid_faces(n, "uniform"))}
    mirrored = {tuple(sorted((int(mirror[a]), int(mirror[b])))) for a, b in edges}
    assert mirrored != edges


def test_write_obj_keeps_vertex_order() -> None:
    x = grid_points(4)
    faces = grid_faces(4)
    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "grid.obj")
        write_obj(path, x, faces)
        with open(path, encoding="ascii") as f:
            lines = f.read().splitlines()
    v = np.array([[float(t) for t in line.split()[1:]] for line in lines if line.startswith("v ")])
    fl = np.array([[int(t) for t in line.split()[1:]] for line in lines if line.startswith("f ")])
    np.testing.assert_allclose(v, x, atol=1e-9)
    np.testing.assert_array_equal(fl - 1, faces)
    assert sum(line.startswith("o ") or line.startswith("g ") for line in lines) == 1


# ----------------------------------------------------------------------------- loading


def test_positions_at_start_equal_rest_points() -> None:
    spec = ClothSpec(n=N_SMALL)
    client = _world(spec)
    try:
        cloth = make_cloth(client, spec)
        assert cloth.index_map is None  # pybullet 3.2.7 keeps the OBJ's vertex order
        x = cloth.positions()
        assert x.shape == (N_SMALL * N_SMALL, 3)
        np.testing.assert_allclose(x, cloth.rest_points, atol=1e-6)
        np.testing.assert_allclose(cloth.grid_rest_lengths, spec.spacing, rtol=1e-12)
        assert cloth.corner_nodes == {
            "top_left": 0,
            "top_right": N_SMALL - 1,
            "bottom_left": (N_SMALL - 1) * N_SMALL,
            "bottom_right": N_SMALL * N_SMALL - 1,
        }
    finally:
        close_world(client)


def test_index_map_undoes_a_reordering() -> None:
    """If pybullet ever reorders the OBJ's vertices, node i is still grid node i."""
    rest = grid_points(5)
    order = np.random.default_rng(3).permutation(len(rest))
    raw = rest[order] + 1e-8  # what getMeshData would return, float noise included
    index = _index_map(raw, rest, tol=1e-6)
    assert index is not None
    np.testing.assert_allclose(raw[index], rest, atol=1e-6)
    assert _index_map(rest + 1e-8, rest, tol=1e-6) is None
    with pytest.raises(RuntimeError, match="vertices"):
        _index_map(raw[:-1], rest, tol=1e-6)
    with pytest.raises(RuntimeError, match="match"):
        _index_map(raw + 0.01, rest, tol=1e-6)


def test_unstable_time_step_is_refused() -> None:
    spec = ClothSpec(n=25)
    client = make_world(dt=DT, substeps=1)
    try:
        with pytest.raises(ValueError, match="substeps"):
            make_cloth(client, spec)
    finally:
        close_world(client)


def test_gravity_must_be_set_before_loading() -> None:
    client = make_world(dt=DT, substeps=4)
    try:
        p.setGravity(0, 0, 0, physicsClientId=client)
        with pytest.raises(ValueError, match="gravity"):
            make_cloth(client, ClothSpec(n=5))
    finally:
        close_world(client)


@pytest.mark.parametrize("n", [15, 25, 45])
def test_required_substeps_respect_the_limit(n: int) -> None:
    spec = ClothSpec(n=n)
    k = required_substeps(spec, DT)
    assert stability_ratio(spec, DT, k) <= STABILITY_LIMIT
    assert k == 1 or stability_ratio(spec, DT, k - 1) > STABILITY_LIMIT


def test_world_defaults_suit_the_default_cloth() -> None:
    client = make_world()
    try:
        assert step_parameters(client) == pytest.approx((DEFAULT_DT, DEFAULT_SUBSTEPS))
        assert DEFAULT_SUBSTEPS == required_substeps(ClothSpec(), DEFAULT_DT)
    finally:
        close_world(client)


# ----------------------------------------------------------------------------- hanging


def test_hanging_cloth_is_stable(hanging: dict) -> None:
    assert hanging["finite"]
    assert np.all(np.isfinite(hanging["x"]))
    assert hanging["speeds"].max() < 1.0  # m/s: no explosion, no ringing
    assert hanging["speeds"][-120:].max() < 0.01  # settled within 1.5 s


def test_gravity_stretch_below_five_percent(hanging: dict) -> None:
    # the largest structural stretch at any time of the 2 s, transient included
    assert hanging["stretch"].max() < 1.05
    assert hanging["cloth"].stretch(hanging["x"]).max() < 1.05


def test_settled_cloth_is_symmetric(hanging: dict) -> None:
    cloth, x = hanging["cloth"], hanging["x"]
    n = cloth.n
    xr = x.reshape(n, n, 3)
    mirrored = xr[:, ::-1] * np.array([-1.0, 1.0, 1.0])
    err = float(np.linalg.norm(xr - mirrored, axis=2).mean())
    assert err == pytest.approx(cloth.symmetry_error(x))
    assert err < 0.01 * cloth.spec.side
    assert np.max(np.abs(x - hanging["x0"])) > 1e-3  # it did sag: the check is not vacuous


def test_mirrored_mesh_hangs_more_symmetrically_than_uniform_diagonals() -> None:
    corners = ("top_left", "top_right")
    mirrored = _hang(ClothSpec(n=N_SMALL), corners, 1.5)
    uniform = _hang(ClothSpec(n=N_SMALL, diagonals="uniform"), corners, 1.5)
    e_m = mirrored["cloth"].symmetry_error(mirrored["x"])
    e_u = uniform["cloth"].symmetry_error(uniform["x"])
    assert e_m < 0.01 * 0.5
    assert e_m < 0.1 * e_u
