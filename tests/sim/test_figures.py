"""The fold's pictures: the shaded perspective strip and GIF from recorded frames (small cloths)."""

from __future__ import annotations

import pickle
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import imageio.v2 as imageio
import numpy as np
import pytest
from dr_qp_sim import figures, render
from dr_qp_sim.cloth import grid_points
from dr_qp_sim.experiment import FoldConfig, StopRun, run_fold
from dr_qp_sim.grippers import FACING_CLOTH
from dr_qp_sim.render import ERROR_SCALE, Scene, draw_list, error_colours, grid_quads, obstacle_mesh, scene_polygons

import dr_qp

N, SIDE, TOP = 7, 0.5, 1.0


def _scene(obstacles: tuple[Any, ...] = ()) -> tuple[Scene, dr_qp.SymmetryTask]:
    rest = grid_points(N, SIDE, TOP)
    plane = dr_qp.SymmetryPlane(point=(0.0, 0.0, 0.0), normal=(1.0, 0.0, 0.0))
    task = dr_qp.SymmetryTask(rest, plane)
    scene = Scene(grid_quads(N), task.robot_nodes, task.user_nodes, plane, SIDE, obstacle_mesh(obstacles))
    return scene, task


def _frame(points: np.ndarray, scene: Scene, task: dr_qp.SymmetryTask, t: float = 0.0, phase: str = "fold") -> dict:
    corners = points[[0, (N - 1) * N]], points[[N - 1, N * N - 1]]
    pose = lambda p: np.c_[p, np.tile(FACING_CLOTH, (len(p), 1))]  # noqa: E731
    return {
        "t": t,
        "phase": phase,
        "points": points.astype(np.float32),
        "errors": task.errors(points).astype(np.float32),
        "user": pose(corners[0]),
        "robot": pose(corners[1]),
        "scene": scene,
    }


def _folding_frames(obstacles: tuple[Any, ...] = (), count: int = 8) -> SimpleNamespace:
    """A 7 x 7 cloth whose bottom rolls up towards +y, symmetrically, over ``count`` frames."""
    scene, task = _scene(obstacles)
    rest = grid_points(N, SIDE, TOP)
    frames = []
    for k in range(count):
        angle = np.pi * k / (count - 1)
        x = rest.copy()
        below = TOP - x[:, 2]  # distance down from the top edge, m
        lower = below > SIDE / 2
        arc = below[lower] - SIDE / 2
        x[lower, 1] = np.sin(angle * arc / (SIDE / 2)) * SIDE / 4
        x[lower, 2] = TOP - SIDE / 2 - np.sin(angle * arc / (SIDE / 2)) * arc
        frames.append(_frame(x, scene, task, t=0.5 * k, phase="fold" if k < count - 1 else "display"))
    metrics = {"mode": "pinv", "success": True, "cloth_side": SIDE}
    return SimpleNamespace(frames=frames, metrics=metrics)


def test_the_strip_and_the_gif_have_the_expected_size(tmp_path: Path) -> None:
    result = _folding_frames()
    figures.fold_strip(result, tmp_path / "fold.png")
    figures.animation(result, tmp_path / "fold.gif")
    strip = imageio.imread(tmp_path / "fold.png")
    panels = len(figures._snapshot_frames(result.frames))
    assert strip.shape[:2] == (round(110 * (2.2 * 1.25 + 0.45)), round(110 * (2.2 * panels + 0.7)))
    assert strip.std() > 5
    gif = imageio.mimread(tmp_path / "fold.gif")
    assert len(gif) == len(result.frames) and gif[0].shape[:2] == (320, 320)
    assert not np.array_equal(gif[0], gif[-1])


def test_the_pictures_are_the_same_bytes_every_time(tmp_path: Path) -> None:
    result = _folding_frames()
    for k in (1, 2):
        figures.fold_strip(result, tmp_path / f"fold{k}.png")
        figures.animation(result, tmp_path / f"fold{k}.gif")
        figures.symmetry_plot({"cloth_side": SIDE, "phases": [], "symmetry_error": []}, tmp_path / "other.png")
    assert (tmp_path / "fold1.png").read_bytes() == (tmp_path / "fold2.png").read_bytes()
    assert (tmp_path / "fold1.gif").read_bytes() == (tmp_path / "fold2.gif").read_bytes()
    # a frame that went through pickle (a stored run) draws the same picture
    again = SimpleNamespace(frames=pickle.loads(pickle.dumps(result.frames)), metrics=result.metrics)
    figures.fold_strip(again, tmp_path / "fold3.png")
    assert (tmp_path / "fold3.png").read_bytes() == (tmp_path / "fold1.png").read_bytes()


def test_the_error_scale_runs_from_dark_to_red_at_its_limit() -> None:
    errors = np.array([0.0, 0.5, 1.0, 3.0]) * ERROR_SCALE * SIDE
    rgb = error_colours(errors, SIDE)
    np.testing.assert_allclose(rgb[0], render.BLACK_RGB)
    np.testing.assert_allclose(rgb[2], [1.0, 0.0, 0.0])
    np.testing.assert_allclose(rgb[3], [1.0, 0.0, 0.0])  # saturates
    assert rgb[0, 0] < rgb[1, 0] < rgb[2, 0]


def test_an_asymmetric_node_colours_its_squares_red_and_only_them() -> None:
    scene, task = _scene()
    x = grid_points(N, SIDE, TOP)
    node = 2 * N + N - 1  # row 2, on the autonomous edge: two squares touch it
    x[node, 1] += 4 * ERROR_SCALE * SIDE  # far out of the plane: its error is 4 times the scale
    frame = _frame(x, scene, task)
    quads, rgb = scene_polygons(frame, figures._bounds([frame]))["solid"]
    cloth_rgb = rgb[: len(scene.faces)]
    touching = np.any(scene.faces == node, axis=1)
    robot_square = np.isin(scene.faces, scene.robot_nodes).any(axis=1)
    assert touching.sum() == 2
    # a square with one node at 4x the scale among up to 4 autonomous-side nodes: full red
    assert np.all(cloth_rgb[touching] == (1.0, 0.0, 0.0))
    others = cloth_rgb[robot_square & ~touching]  # symmetric (to float32 rounding): the dark end
    np.testing.assert_allclose(others, np.broadcast_to(render.BLACK_RGB, others.shape), atol=1e-6)
    assert np.all(cloth_rgb[~robot_square] == render.USER_CLOTH_RGB)


def test_the_user_side_stays_grey_whatever_its_error() -> None:
    scene, task = _scene()
    x = grid_points(N, SIDE, TOP)
    x[0, 1] += 0.2  # a user-side corner out of place: its autonomous partner gets the error
    frame = _frame(x, scene, task)
    _, rgb = scene_polygons(frame, figures._bounds([frame]))["solid"]
    user_square = ~np.isin(scene.faces, scene.robot_nodes).any(axis=1)
    assert np.all(rgb[: len(scene.faces)][user_square] == render.USER_CLOTH_RGB)
    partner = scene.robot_nodes[scene.user_nodes == 0]
    assert rgb[: len(scene.faces)][np.any(scene.faces == partner, axis=1)][:, 0].min() == 1.0


def test_the_back_of_the_user_side_is_a_darker_grey_so_a_turned_flap_shows() -> None:
    scene, task = _scene()
    frame = _frame(grid_points(N, SIDE, TOP), scene, task)
    frame["user"] = frame["robot"] = np.zeros((0, 7))
    bounds = figures._bounds([frame])
    user_squares = int((~np.isin(scene.faces, scene.robot_nodes).any(axis=1)).sum())
    for azimuth, seen in ((0.0, render.USER_CLOTH_RGB), (180.0, render.USER_CLOTH_BACK_RGB)):
        camera = render.Camera(target=(0.0, 0.0, TOP - SIDE / 2), azimuth=azimuth, elevation=0.0, distance=1.5)
        d = draw_list(frame, camera, bounds)
        lit = d.facecolors[:, 0] / seen[0]  # a flat cloth faces the camera: one shading for all
        grey = np.flatnonzero((np.ptp(d.facecolors[:, :3], axis=1) < 1e-12) & (d.facecolors[:, 0] > 0.25))
        assert len(grey) == user_squares, azimuth
        np.testing.assert_allclose(lit[grey], lit[grey[0]], rtol=1e-12)
        assert 0.45 <= lit[grey[0]] <= 1.0


def _orange_pixels(image: np.ndarray) -> int:
    rgb = image[..., :3].astype(float)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    return int(np.sum((r > 90) & (g > 0.4 * r) & (g < 0.65 * r) & (b < 0.35 * r)))


def test_obstacles_are_drawn_when_there_are_some(tmp_path: Path) -> None:
    ball = dr_qp.Sphere(position=(0.25 * SIDE, 0.03, TOP + 0.02), radius=0.025)
    box = dr_qp.Box(position=(-0.2, 0.05, TOP - 0.3), half_extents=(0.02, 0.02, 0.02))
    figures.fold_strip(_folding_frames(), tmp_path / "without.png")
    figures.fold_strip(_folding_frames((ball, box)), tmp_path / "with.png")
    assert _orange_pixels(imageio.imread(tmp_path / "without.png")) == 0
    assert _orange_pixels(imageio.imread(tmp_path / "with.png")) > 200
    assert len(obstacle_mesh((ball, box))) == len(obstacle_mesh((ball,))) + 12


@pytest.mark.parametrize(
    "shape",
    [
        dr_qp.Sphere(position=(0.1, 0.2, 0.3), radius=0.05),
        dr_qp.Box(position=(0.1, 0.2, 0.3), half_extents=(0.01, 0.02, 0.03), quaternion=(0, 0, 0.3826834, 0.9238795)),
        dr_qp.Cylinder(position=(0.1, 0.2, 0.3), radius=0.02, length=0.1),
        dr_qp.Capsule(position=(0.1, 0.2, 0.3), radius=0.02, length=0.1),
        dr_qp.ConvexMesh(position=(0.1, 0.2, 0.3), vertices=[(0, 0, 0), (0.1, 0, 0), (0, 0.1, 0), (0, 0, 0.1)]),
    ],
    ids=lambda s: type(s).__name__,
)
def test_each_obstacle_mesh_lies_on_its_shape(shape: Any) -> None:
    import fcl

    vertices = render.obstacle_triangles(shape).reshape(-1, 3)
    probes = [fcl.CollisionObject(fcl.Sphere(1e-4), fcl.Transform(v)) for v in vertices[:: max(1, len(vertices) // 40)]]
    distance = np.array([dr_qp.proximity(probe, shape).distance for probe in probes])
    assert np.all(np.abs(distance) < 1e-3), distance  # every vertex on the shape's surface


def test_the_camera_looks_at_its_target_from_its_distance() -> None:
    camera = render.Camera(target=(0.1, 0.2, 0.3), azimuth=40.0, elevation=25.0, distance=1.5)
    uv, depth = camera.project(np.array([[0.1, 0.2, 0.3]]))
    np.testing.assert_allclose(uv, 0.0, atol=1e-12)
    assert depth[0] == pytest.approx(1.5)
    eye, right, up, forward = camera.basis()
    np.testing.assert_allclose(np.linalg.norm(eye - [0.1, 0.2, 0.3]), 1.5)
    np.testing.assert_allclose([right @ up, up @ forward, forward @ right], 0.0, atol=1e-12)
    assert right[2] == pytest.approx(0.0) and up[2] > 0  # level horizon, up is up


@pytest.mark.parametrize("azimuth", [0.0, 180.0])
def test_the_painter_draws_what_is_nearer_the_camera_last(azimuth: float) -> None:
    scene, task = _scene()
    frame = _frame(grid_points(N, SIDE, TOP), scene, task)
    frame["robot"][:, 1] = -0.1  # the autonomous grippers 10 cm in front of the cloth (on -y)
    frame["user"] = np.zeros((0, 7))  # and no grey boxes: everything grey is cloth
    camera = render.Camera(target=(0.0, 0.0, TOP - SIDE / 2), azimuth=azimuth, elevation=10.0, distance=1.5)
    d = draw_list(frame, camera, figures._bounds([frame]))
    assert d.polygons.shape[1:] == (4, 2) and len(d.polygons) == len(d.facecolors) == len(d.linewidths)
    blue = np.flatnonzero((d.facecolors[:, 2] > 1.5 * d.facecolors[:, 0]) & (d.facecolors[:, 3] == 1))
    grey = np.flatnonzero((np.ptp(d.facecolors[:, :3], axis=1) < 1e-9) & (d.facecolors[:, 3] == 1))
    assert len(blue) == 24 and len(grey) == len(scene.faces)
    if azimuth == 0.0:  # seen from -y: the grippers in front, drawn after the cloth
        assert blue.min() > grey.max()
    else:  # seen from behind: they are behind the cloth
        assert blue.max() < grey.min()


def _short_run(**config: Any) -> Any:
    """A real 7 x 7 fold in pybullet DIRECT, stopped after 0.3 s of task time."""

    def stop(t: float, sensed: Any, robot: Any, twists: np.ndarray, controller: Any) -> np.ndarray:
        if t > 0.3:
            raise StopRun
        return twists

    return run_fold(FoldConfig(nodes=N, frame_period=0.1, **config), progress=False, hook=stop)


def test_a_real_run_records_what_the_pictures_need(tmp_path: Path) -> None:
    result = _short_run(obstacle=True)
    frame = result.frames[-1]
    scene = frame["scene"]
    assert all(f["scene"] is scene for f in result.frames)  # one shared object, not a copy per frame
    assert frame["points"].shape == (N * N, 3) and frame["errors"].shape == scene.robot_nodes.shape
    assert frame["user"].shape == frame["robot"].shape == (2, 7)
    assert scene.faces.shape == ((N - 1) ** 2, 4) and len(scene.obstacles) > 0
    assert np.all(scene.plane.signed_distance(grid_points(N, SIDE, TOP)[scene.robot_nodes]) > 0)
    figures.fold_strip(result, tmp_path / "fold.png")
    assert _orange_pixels(imageio.imread(tmp_path / "fold.png")) > 50


def test_two_runs_of_the_same_fold_draw_the_same_bytes(tmp_path: Path) -> None:
    for k in (1, 2):
        result = _short_run()
        figures.fold_strip(result, tmp_path / f"fold{k}.png")
        figures.animation(result, tmp_path / f"fold{k}.gif")
    assert (tmp_path / "fold1.png").read_bytes() == (tmp_path / "fold2.png").read_bytes()
    assert (tmp_path / "fold1.gif").read_bytes() == (tmp_path / "fold2.gif").read_bytes()
