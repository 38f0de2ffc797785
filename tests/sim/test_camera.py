"""The self-occlusion camera: Möller–Trumbore by hand, a flat and a folded cloth, boxes and grippers in pybullet."""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
import pybullet as p
import pytest
from dr_qp_sim import camera as camera_module
from dr_qp_sim.camera import CameraModel, default_camera, occlude, ray_triangle_hits, visible_nodes
from dr_qp_sim.cloth import ClothSpec, grid_faces, grid_points, make_cloth, required_substeps
from dr_qp_sim.grippers import Gripper
from dr_qp_sim.world import DEFAULT_DT, close_world, make_world

from dr_qp import InvalidInputError

N = 25
S = 0.5 / (N - 1)  # node spacing, m
MID = (N - 1) // 2  # the fold row
FACES = grid_faces(N)
FLAT = grid_points(N)  # x-z plane, y = 0, z from 1.0 (row 0) down to 0.5
ROWS, COLS = np.divmod(np.arange(N * N), N)
FRONT = CameraModel((0.0, 1.0, 0.85), (0.0, 0.0, 0.75))


def folded(gap: float = 0.01) -> np.ndarray:
    """The cloth folded in half as the user folds it: the bottom half turned up in front (+y).

    Rows 0..MID stay at y = 0 (row MID is the crease); row r > MID goes to the height of row
    2 MID - r, ``gap`` in front.  The front layer covers z from row MID - 1 up to the top edge.
    """
    pts = FLAT.copy()
    bottom = ROWS > MID
    pts[bottom, 2] = 2 * FLAT[MID * N, 2] - FLAT[bottom, 2]
    pts[bottom, 1] = gap
    return pts


# ----------------------------------------------------------------------------- Möller–Trumbore by hand

UNIT = np.array([[[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [0.0, 1.0, 1.0]]])  # in the plane z = 1


def _hits(origin, end, triangles=UNIT, **kwargs) -> bool:
    return bool(ray_triangle_hits(np.asarray(origin, float), np.array([end], float), triangles, **kwargs)[0])


def test_triangle_between_the_ends_is_hit():
    assert _hits([0.2, 0.2, 0.0], [0.2, 0.2, 2.0])
    assert _hits([0.2, 0.2, 2.0], [0.2, 0.2, 0.0])  # from either side: no back-face culling
    assert _hits([0.0, 0.0, 0.0], [0.5, 0.5, 3.0])  # oblique, through (1/6, 1/6, 1)


def test_triangle_behind_the_end_or_the_origin_is_missed():
    assert not _hits([0.2, 0.2, 0.0], [0.2, 0.2, 0.9])  # ends short of the plane
    assert not _hits([0.2, 0.2, 1.5], [0.2, 0.2, 3.0])  # starts beyond it
    assert not _hits([0.2, 0.2, 0.0], [0.2, 0.2, 1.0])  # ends on it: t = 1 is not strictly between
    assert not _hits([0.2, 0.2, 1.0], [0.2, 0.2, 2.0])  # starts on it: t = 0


def test_triangle_beside_the_ray_is_missed():
    assert not _hits([0.6, 0.6, 0.0], [0.6, 0.6, 2.0])  # past the hypotenuse
    assert not _hits([-0.01, 0.2, 0.0], [-0.01, 0.2, 2.0])  # 1 cm left of an edge


def test_edges_and_vertices_belong_to_the_triangle():
    square = np.array(
        [
            [[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 1.0, 1.0]],
            [[0.0, 0.0, 1.0], [1.0, 1.0, 1.0], [0.0, 1.0, 1.0]],
        ]
    )
    through_diagonal = ([0.3, 0.3, 0.0], [0.3, 0.3, 2.0])
    assert _hits(*through_diagonal, triangles=square[:1]) and _hits(*through_diagonal, triangles=square[1:])
    assert _hits([0.5, 0.0, 0.0], [0.5, 0.0, 2.0], triangles=square[:1])  # an outer edge
    assert _hits([1.0, 1.0, 0.0], [1.0, 1.0, 2.0], triangles=square[:1])  # a vertex
    # an oblique ray through the shared diagonal cannot slip between the two triangles
    rng = np.random.default_rng(3)
    s = rng.uniform(0.05, 0.95, 200)
    ends = np.column_stack([s, s, np.full_like(s, 1.0)]) * 2.0 - np.array([0.3, -0.1, 0.0])
    origin = np.array([0.3, -0.1, 0.0])  # the segments cross z = 1 at (s, s)
    assert np.all(ray_triangle_hits(origin, ends, square))


def test_a_ray_parallel_to_the_plane_misses_it():
    assert not _hits([0.2, 0.2, 0.5], [0.2, 5.0, 0.5])  # beside the plane
    assert not _hits([-1.0, 0.2, 1.0], [2.0, 0.2, 1.0])  # in the plane, across the triangle


def test_excluded_triangles_are_ignored_and_only_they():
    two = np.concatenate([UNIT, UNIT + [0.0, 0.0, 0.5]])  # planes z = 1 and z = 1.5
    origin, ends = np.zeros(3), np.array([[0.2, 0.2, 2.0], [0.2, 0.2, 1.2]])
    assert ray_triangle_hits(origin, ends, two).tolist() == [True, True]
    assert ray_triangle_hits(origin, ends, two, np.array([[0, -1], [0, -1]])).tolist() == [True, False]
    assert ray_triangle_hits(origin, ends, two, np.array([[0, 1], [1, -1]])).tolist() == [False, True]
    mask = np.array([[True, False], [False, False]])
    assert ray_triangle_hits(origin, ends, two, mask).tolist() == [True, True]
    mask[0, 1] = True
    assert ray_triangle_hits(origin, ends, two, mask).tolist() == [False, True]


def _reference(origins: np.ndarray, ends: np.ndarray, triangles: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """One segment and one triangle at a time, in plain floats: the plane's crossing, then the signs of three areas."""

    def sub(a, b):
        return (a[0] - b[0], a[1] - b[1], a[2] - b[2])

    def dot(a, b):
        return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]

    def cross(a, b):
        return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])

    tris = [tuple(map(tuple, t)) for t in np.asarray(triangles, float).tolist()]
    normals = [cross(sub(b, a), sub(c, a)) for a, b, c in tris]
    out = np.zeros(len(ends), dtype=bool)
    for r, (o, e) in enumerate(zip(np.asarray(origins, float).tolist(), np.asarray(ends, float).tolist())):
        d = sub(e, o)
        for (a, b, c), n in zip(tris, normals):
            denom = dot(n, d)
            if abs(denom) < 1e-12:
                continue
            t = dot(n, sub(a, o)) / denom
            if not eps < t < 1 - eps:
                continue
            x = (o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2])
            signs = [dot(cross(sub(q1, q0), sub(x, q0)), n) for q0, q1 in ((a, b), (b, c), (c, a))]
            if min(signs) >= 0 or max(signs) <= 0:
                out[r] = True
                break
    return out


@pytest.mark.parametrize(("spread", "size", "ahead"), [(0.6, 0.15, 2.0), (1.0, 0.4, 0.0)], ids=["ahead", "all-round"])
def test_culled_hits_agree_with_a_plain_reference(spread, size, ahead):
    """Random triangles in front of one origin, and all round it (rays and triangles behind it are tested densely)."""
    rng = np.random.default_rng(7)
    centres = rng.normal(0.0, spread, (120, 3)) + [0.0, 0.0, ahead]
    triangles = centres[:, None, :] + rng.normal(0.0, size, (120, 3, 3))
    ends = rng.normal(0.0, spread, (150, 3)) + [0.0, 0.0, ahead]
    origin = np.zeros(3)
    expected = _reference(np.tile(origin, (len(ends), 1)), ends, triangles)
    assert 20 < expected.sum() < 140  # neither trivial nor saturated
    assert np.array_equal(ray_triangle_hits(origin, ends, triangles), expected)
    # one origin per ray (the block-culled path) answers the same
    origins = rng.normal(0.0, 0.3, ends.shape)
    assert np.array_equal(ray_triangle_hits(origins, ends, triangles), _reference(origins, ends, triangles))


def test_ray_triangle_hits_checks_its_input():
    ends = np.ones((2, 3))
    with pytest.raises(InvalidInputError, match="ends"):
        ray_triangle_hits(np.zeros(3), np.ones((2, 2)), UNIT)
    with pytest.raises(InvalidInputError, match="origins"):
        ray_triangle_hits(np.zeros((3, 3)), ends, UNIT)
    with pytest.raises(InvalidInputError, match="triangles"):
        ray_triangle_hits(np.zeros(3), ends, np.zeros((1, 3)))
    with pytest.raises(InvalidInputError, match="exclude"):
        ray_triangle_hits(np.zeros(3), ends, UNIT, np.array([[0], [1]]))  # index 1 of 1 triangle
    with pytest.raises(InvalidInputError, match="exclude"):
        ray_triangle_hits(np.zeros(3), ends, UNIT, np.zeros((2, 2), dtype=bool))
    with pytest.raises(InvalidInputError, match="eps"):
        ray_triangle_hits(np.zeros(3), ends, UNIT, eps=0.5)
    assert ray_triangle_hits(np.zeros(3), ends, np.zeros((0, 3, 3))).tolist() == [False, False]


# ----------------------------------------------------------------------------- the cloth hiding itself


def test_a_flat_cloth_facing_the_camera_is_all_visible():
    assert visible_nodes(FLAT, FACES, FRONT).sum() == N * N
    assert visible_nodes(FLAT, FACES, default_camera(FLAT)).sum() == N * N
    back = CameraModel((0.1, -1.0, 0.6), (0.0, 0.0, 0.75))  # from behind: no thickness, all seen
    assert visible_nodes(FLAT, FACES, back).sum() == N * N


@pytest.mark.parametrize("camera", [FRONT, default_camera(FLAT)], ids=["front", "default"])
def test_the_folded_cloth_from_the_front_shows_only_its_front_layer(camera):
    seen = visible_nodes(folded(), FACES, camera)
    # the bottom half folded up in front (rows MID+1..) and the crease row are seen; the top
    # half, 1 cm behind, is hidden to its edges (the rays cross the front layer inside it)
    assert seen.sum() == (N - MID) * N == 325
    assert np.array_equal(seen, ROWS >= MID)


def test_the_folded_cloth_from_behind_shows_the_other_layer():
    seen = visible_nodes(folded(), FACES, CameraModel((0.0, -1.0, 0.85), (0.0, 0.0, 0.75)))
    assert seen.sum() == (MID + 1) * N
    assert np.array_equal(seen, ROWS <= MID)


def test_edge_on_nothing_is_hidden():
    # in the flat cloth's own plane: every ray lies in every triangle's plane and hits none
    side = CameraModel((-1.5, 0.0, 0.75), (0.0, 0.0, 0.75))
    assert visible_nodes(FLAT, FACES, side).sum() == N * N
    # in the gap between the folded layers: the rays run between them and over the crease
    between = CameraModel((-1.5, 0.005, 0.875), (0.0, 0.005, 0.875))
    assert visible_nodes(folded(), FACES, between).sum() == N * N


def test_the_folded_cloth_from_the_side_hides_what_its_front_layer_covers():
    eye = np.array([-1.0, 0.3, 0.875])  # 73 degrees off the normal, on the user's side
    pts = folded()
    seen = visible_nodes(pts, FACES, CameraModel(tuple(eye), (0.0, 0.0, 0.875)))
    # a back-layer node is hidden when its ray crosses the front layer's plane (y = 0.01) inside
    # the front layer's rectangle (x in [-0.25, 0.25], z from row MID - 1 to the top)
    t = (eye[1] - 0.01) / eye[1]
    cross = eye + t * (pts - eye)
    inside = (np.abs(cross[:, 0]) <= 0.25) & (cross[:, 2] >= FLAT[(MID - 1) * N, 2]) & (cross[:, 2] <= 1.0)
    expected_hidden = (ROWS < MID) & inside
    assert np.array_equal(~seen, expected_hidden)
    # the two columns nearest the camera are seen past the front layer's edge
    assert (~seen).sum() == MID * (N - 2) == 276
    assert np.all(seen[ROWS >= MID])


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_crumpled_cloth_agrees_with_a_node_by_node_reference(seed):
    rng = np.random.default_rng(seed)
    n = 9
    faces = grid_faces(n)
    pts = grid_points(n) + rng.normal(0.0, [0.02, 0.06, 0.02], (n * n, 3))
    eye = np.array([0.0, 0.0, 0.75]) + rng.normal(0.0, 0.4, 3) + [0.0, 1.0, 0.0]
    seen = visible_nodes(pts, faces, CameraModel(tuple(eye), (0.0, 0.0, 0.75)))
    expected = np.array(
        [not _reference(eye[None], pts[i : i + 1], pts[faces[~np.any(faces == i, axis=1)]])[0] for i in range(n * n)]
    )
    assert np.array_equal(seen, expected)
    assert 0 < (~seen).sum() < n * n // 2
    # a node's own triangles are excluded by index, not only by eps: eps = 0 answers the same
    assert np.array_equal(visible_nodes(pts, faces, CameraModel(tuple(eye), (0.0, 0.0, 0.75)), eps=0.0), seen)


def test_the_cloth_test_is_fast():
    pts = folded()
    visible_nodes(pts, FACES, FRONT)
    best = min(_timed(lambda: visible_nodes(pts, FACES, FRONT)) for _ in range(5))
    assert best < 0.020  # measured about 1 ms at 25 x 25 (module docstring)


def _timed(f) -> float:
    t0 = time.perf_counter()
    f()
    return time.perf_counter() - t0


def test_visible_nodes_checks_its_input():
    with pytest.raises(InvalidInputError, match="points"):
        visible_nodes(np.full((4, 3), np.nan), np.zeros((0, 3), int), FRONT)
    with pytest.raises(InvalidInputError, match="faces"):
        visible_nodes(FLAT, FACES + N * N, FRONT)
    with pytest.raises(InvalidInputError, match="faces"):
        visible_nodes(FLAT, FACES.astype(float), FRONT)
    with pytest.raises(InvalidInputError, match="camera"):
        visible_nodes(FLAT, FACES, (0.0, 1.0, 0.75))
    with pytest.raises(InvalidInputError, match="margin"):
        visible_nodes(FLAT, FACES, FRONT, margin=-0.001)


# ----------------------------------------------------------------------------- camera model and occlusion


def test_camera_model_validates_and_is_frozen():
    cam = CameraModel([0, 1, 2], np.array([0.0, 0.0, 2.0]))
    assert cam.position == (0.0, 1.0, 2.0) and isinstance(cam.position[0], float)
    assert np.allclose(cam.forward, [0.0, -1.0, 0.0])
    same = CameraModel((0.0, 1.0, 2.0), (0.0, 0.0, 2.0))
    assert cam == same and hash(cam) == hash(same)
    with pytest.raises(AttributeError):
        cam.position = (0.0, 0.0, 0.0)  # type: ignore[misc]
    for bad in ([0.0, 1.0], [0.0, np.nan, 1.0], "abc"):
        with pytest.raises(InvalidInputError, match="position") as info:
            CameraModel(bad, (0.0, 0.0, 0.0))  # type: ignore[arg-type]
        assert info.value.argument == "position"
    with pytest.raises(InvalidInputError, match="target"):
        CameraModel((1.0, 1.0, 1.0), (1.0, 1.0, 1.0))


def test_default_camera_is_a_metre_in_front_of_the_centre_and_a_little_above():
    cam = default_camera(FLAT)
    assert np.allclose(cam.target, [0.0, 0.0, 0.75])
    assert np.allclose(cam.position, [0.0, 1.0, 0.95])  # +y: the side the user folds towards
    assert cam.forward[1] < -0.95 and cam.forward[2] < 0  # facing the cloth, looking slightly down
    assert np.allclose(default_camera(FLAT, distance=2.0, height=0.0).position, [0.0, 2.0, 0.75])
    with pytest.raises(InvalidInputError, match="rest_points"):
        default_camera(np.zeros((0, 3)))
    with pytest.raises(InvalidInputError, match="distance"):
        default_camera(FLAT, distance=0.0)


def test_occlude_blanks_the_hidden_rows_of_a_copy():
    pts = folded()
    seen = visible_nodes(pts, FACES, FRONT)
    out = occlude(pts, seen)
    assert np.isnan(out).any(axis=1).sum() == 300 and np.array_equal(np.isnan(out).all(axis=1), ~seen)
    assert np.array_equal(out[seen], pts[seen]) and not np.isnan(pts).any()
    with pytest.raises(InvalidInputError, match="visible"):
        occlude(pts, seen[:-1])
    with pytest.raises(InvalidInputError, match="visible"):
        occlude(pts, seen.astype(int))


# ----------------------------------------------------------------------------- rigid bodies (pybullet)


@pytest.fixture
def client() -> Iterator[int]:
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(physicsClientId=cid)


def _box(client: int, centre, half_extents) -> int:
    shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=list(half_extents), physicsClientId=client)
    return p.createMultiBody(0.0, shape, basePosition=list(centre), physicsClientId=client)


def _through_box(eye: np.ndarray, pts: np.ndarray, centre, half, margin: float = 0.002) -> np.ndarray:
    """Whether the segment eye -> (node - margin) meets an axis-aligned box (slab test)."""
    d = pts - eye
    d = d - margin * d / np.linalg.norm(d, axis=1, keepdims=True)
    lo, hi = np.subtract(centre, half), np.add(centre, half)
    with np.errstate(divide="ignore"):
        t1, t2 = (lo - eye) / d, (hi - eye) / d
    near = np.minimum(t1, t2).max(axis=1)
    far = np.maximum(t1, t2).min(axis=1)
    return (near <= far) & (near < 1.0) & (far > 0.0)


def test_a_box_between_the_camera_and_the_cloth_hides_exactly_the_nodes_behind_it(client):
    eye = np.array([0.0, 1.0, 0.75])
    cam = CameraModel(tuple(eye), (0.0, 0.0, 0.75))
    centre, half = (0.0, 0.5, 0.75), (0.046, 0.01, 0.046)  # shadow on the cloth: 0.090 to 0.094 m half-side
    box = _box(client, centre, half)
    seen = visible_nodes(FLAT, FACES, cam, client)
    expected_hidden = _through_box(eye, FLAT, centre, half)
    assert np.array_equal(~seen, expected_hidden)
    assert (~seen).sum() == 81  # 9 x 9: |x|, |z - 0.75| <= 4 spacings (0.083 m), 5 (0.104 m) outside
    assert np.array_equal(~seen, (np.abs(COLS - MID) <= 4) & (np.abs(ROWS - MID) <= 4))
    # looked through when ignored; without pybullet nothing rigid is tested
    assert visible_nodes(FLAT, FACES, cam, client, ignore_bodies=[box]).all()
    assert visible_nodes(FLAT, FACES, cam).all()


@pytest.mark.parametrize("box_first", [True, False])
def test_an_ignored_body_does_not_unhide_what_is_behind_it(client, box_first):
    """Two ignored plates across every ray, before and behind a box; pybullet lists hits in no set order."""
    eye = np.array([0.0, 1.0, 0.75])
    cam = CameraModel(tuple(eye), (0.0, 0.0, 0.75))
    box = ((0.0, 0.5, 0.75), (0.046, 0.01, 0.046))
    if box_first:
        _box(client, *box)
    plates = [_box(client, (0.0, y, 0.75), (0.5, 0.005, 0.5)) for y in (0.8, 0.3)]
    if not box_first:
        _box(client, *box)
    assert not visible_nodes(FLAT, FACES, cam, client).any()
    assert not visible_nodes(FLAT, FACES, cam, client, ignore_bodies=plates[:1]).any()
    assert (~visible_nodes(FLAT, FACES, cam, client, ignore_bodies=plates)).sum() == 81


def test_rays_are_cast_in_batches_of_at_most_the_pybullet_limit(client, monkeypatch):
    eye = np.array([0.0, 1.0, 0.75])
    cam = CameraModel(tuple(eye), (0.0, 0.0, 0.75))
    _box(client, (0.05, 0.5, 0.7), (0.03, 0.01, 0.05))
    whole = visible_nodes(FLAT, FACES, cam, client)
    sizes = []
    real = p.rayTestBatch

    def spy(starts, stops, **kwargs):
        sizes.append(len(starts))
        return real(starts, stops, **kwargs)

    monkeypatch.setattr(p, "MAX_RAY_INTERSECTION_BATCH_SIZE", 100)
    monkeypatch.setattr(p, "rayTestBatch", spy)
    assert np.array_equal(visible_nodes(FLAT, FACES, cam, client), whole)
    assert max(sizes) == 100 and sizes[:7] == [100] * 6 + [25]
    assert 0 < (~whole).sum() < N * N


def test_a_node_held_inside_a_gripper_is_seen_and_one_behind_it_is_not(client):
    cam = default_camera(FLAT)
    corner = FLAT[0]  # the top-left corner, (-0.25, 0, 1.0)
    gripper = Gripper(client, corner)  # the reference's 15 x 15 x 5 mm box, thin along y
    ahead = np.array([0.0, 1.0, 0.0])  # towards the camera's side
    pts = np.array(
        [
            corner,  # held, at the box's centre (5 mm inside its face)
            corner + 0.005 * ahead,  # on the face towards the camera
            corner + 0.0035 * ahead,  # 1.5 mm under that face: within the margin
            corner - 0.004 * ahead,  # inside, 1 mm before the far face
            corner - 0.006 * ahead,  # 1 mm behind the far face
            corner - 0.01 * ahead,  # a second cloth layer, 1 cm behind the jaws
            FLAT[1],  # the next node of the edge (2.1 cm away: beside the box)
        ]
    )
    no_faces = np.zeros((0, 3), dtype=int)
    assert visible_nodes(pts, no_faces, cam, client).tolist() == [True, True, True, True, False, False, True]
    # anything else in front hides the held node: another box ...
    blocker = _box(client, corner + 0.2 * (np.array(cam.position) - corner), (0.01, 0.01, 0.01))
    assert visible_nodes(pts, no_faces, cam, client).tolist() == [False] * 6 + [True]
    p.removeBody(blocker, physicsClientId=client)
    # ... or a cloth layer: a triangle 1 cm in front of the held node
    layer = np.vstack([pts[:1], corner + [[-0.05, 0.01, -0.05], [0.05, 0.01, -0.05], [0.0, 0.01, 0.05]]])
    assert visible_nodes(layer, np.array([[1, 2, 3]]), cam, client).tolist() == [False, True, True, True]
    # seen from behind, the held node is seen through its own gripper too
    back = CameraModel((-0.25, -1.0, 1.1), tuple(corner))
    assert visible_nodes(pts, no_faces, back, client).tolist() == [True, True, True, True, True, True, True]
    assert gripper.body_id >= 0


def test_a_cloth_hanging_from_four_grippers_is_all_seen():
    """The real scene: pybullet's rays pass through the soft body, and the held corners are seen."""
    spec = ClothSpec(n=15)
    cid = make_world(dt=DEFAULT_DT, substeps=required_substeps(spec, DEFAULT_DT))
    try:
        cloth = make_cloth(cid, spec)
        for node in cloth.corner_nodes.values():
            Gripper(cid, cloth.rest_points[node], cloth=cloth).grasp(cloth)
        for _ in range(24):
            p.stepSimulation(physicsClientId=cid)
        pts = cloth.positions()
        cam = default_camera(cloth.rest_points)
        assert visible_nodes(pts, cloth.faces, cam, cid).sum() == spec.n**2
        # a box halfway to the middle still hides the middle
        _box(cid, 0.5 * (np.array(cam.position) + [0.0, 0.0, 0.75]), (0.05, 0.01, 0.05))
        hidden = ~visible_nodes(pts, cloth.faces, cam, cid)
        assert 0 < hidden.sum() < 30 and hidden[(spec.n // 2) * spec.n + spec.n // 2]
    finally:
        close_world(cid)


def test_camera_module_does_not_need_pybullet_for_the_cloth_test():
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(camera_module))
    top_level = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    assert not any("pybullet" in ast.unparse(n) for n in top_level)
