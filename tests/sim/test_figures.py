"""The fold's pictures: the shaded perspective strip and GIF from recorded frames (small cloths)."""

from __future__ import annotations

import pickle
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import imageio.v2 as imageio
import matplotlib.pyplot as plt
import numpy as np
import pytest
from dr_qp_sim import figures, figures_views, render
from dr_qp_sim.cloth import grid_points
from dr_qp_sim.experiment import FoldConfig, StopRun, run_fold
from dr_qp_sim.grippers import FACING_CLOTH
from dr_qp_sim.render import ERROR_SCALE, Scene, draw_list, error_colours, grid_quads, obstacle_mesh, scene_polygons
from matplotlib.collections import PolyCollection

import dr_qp

N, SIDE, TOP = 9, 0.5, 1.0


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


def _phase(k: int, count: int) -> str:
    """The phase of frame ``k`` of ``count``: the fold, the move to the plane, then the robot lets go."""
    return "fold" if k < count // 2 else "to_plane" if k < count - 2 else "regrasp_2" if k < count - 1 else "display"


def _folding_frames(obstacles: tuple[Any, ...] = (), count: int = 8) -> SimpleNamespace:
    """A 9 x 9 cloth whose bottom rolls up towards +y, symmetrically, over ``count`` frames."""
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
        frames.append(_frame(x, scene, task, t=0.5 * k, phase=_phase(k, count)))
    metrics = {"mode": "pinv", "success": True, "cloth_side": SIDE}
    return SimpleNamespace(frames=frames, metrics=metrics)


def test_the_strip_and_the_gif_have_the_expected_size(tmp_path: Path) -> None:
    result = _folding_frames()
    figures.fold_strip(result, tmp_path / "fold.png")
    figures.animation(result, tmp_path / "fold.gif")
    strip = imageio.imread(tmp_path / "fold.png")
    w, h = figures.PANEL_INCHES
    panels = len(figures._snapshot_frames(result.frames))
    assert strip.shape[0] == round(110 * (h + 0.62 + 0.5))
    assert strip.shape[1] == round(110 * (2 * 0.05 + panels * w + 0.35 + 2 * figures.END_VIEW_WIDTH))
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


def _double_folded(n: int = N, gap: float = 0.0) -> np.ndarray:
    """(n*n, 3) a cloth folded twice: every node on its three quarter mates (4 layers ``gap`` apart, m)."""
    rows, cols = np.divmod(np.arange(n * n), n)
    u, v = cols / (n - 1), rows / (n - 1)
    layer = 2 * (u > 0.5) + (v > 0.5)
    a, b = np.minimum(u, 1 - u), np.minimum(v, 1 - v)
    return np.c_[(layer - 1.5) * gap, (0.5 - a) * SIDE - SIDE / 4, TOP - b * SIDE]


def test_every_snapshot_has_one_camera_and_one_zoom() -> None:
    fig, panels, views = figures._strip_figure(_folding_frames())
    try:
        assert len(panels) == 6 and len(views) == 2
        assert len({p.camera for p in panels}) == 1  # one camera (a frozen dataclass: equal by value)
        assert len({(p.ax.get_xlim(), p.ax.get_ylim()) for p in panels}) == 1  # one zoom
        inches = [figures._bar_inches(p) for p in panels]
        np.testing.assert_allclose(inches, inches[0], rtol=1e-12)  # the 10 cm bars are equal
        # the end's two views: one scale of their own, the same for both
        assert figures._bar_inches(views[0]) == pytest.approx(figures._bar_inches(views[1]), rel=1e-9)
    finally:
        plt.close(fig)


def test_after_the_robot_lets_go_the_cloth_is_coloured_by_the_distance_to_its_four_mates() -> None:
    scene, task = _scene()
    folded = _double_folded()
    assert np.all(render.quarter_distances(folded, N) == 0.0)
    for phase in render.RELEASED_PHASES:
        _, rgb = scene_polygons(
            _frame(folded, scene, task, phase=phase), figures._bounds([_frame(folded, scene, task)])
        )["solid"]
        assert np.all(rgb[: len(scene.faces)] == render.BLACK_RGB), phase  # folded twice: black, both sides
    # before it lets go the same cloth has the mirror colours: the user side grey
    _, rgb = scene_polygons(
        _frame(folded, scene, task, phase="to_plane"), figures._bounds([_frame(folded, scene, task)])
    )["solid"]
    assert np.any(np.all(rgb[: len(scene.faces)] == render.USER_CLOTH_RGB, axis=1))
    # a flat cloth after the release: its corners are a side's diagonal from their mates' centroid, magenta
    flat = _frame(grid_points(N, SIDE, TOP), scene, task, phase="display")
    _, rgb = scene_polygons(flat, figures._bounds([flat]))["solid"]
    corner_square = np.any(scene.faces == 0, axis=1)
    np.testing.assert_allclose(rgb[: len(scene.faces)][corner_square][0], render.QUARTER_RGB)
    middle = render.quarter_distances(grid_points(N, SIDE, TOP), N)[N * N // 2]
    assert middle == 0.0  # the centre node is its own four mates


def test_the_quarter_scale_runs_from_dark_to_magenta_at_its_limit() -> None:
    d = np.array([0.0, 0.5, 1.0, 2.0]) * render.QUARTER_SCALE * SIDE
    rgb = render.quarter_colours(d, SIDE)
    np.testing.assert_allclose(rgb[0], render.BLACK_RGB)
    np.testing.assert_allclose(rgb[2:], [render.QUARTER_RGB] * 2)
    assert rgb[0, 0] < rgb[1, 0] < rgb[2, 0]


def _blue_pixels(image: np.ndarray) -> int:
    rgb = image[..., :3].astype(float)
    return int(np.sum((rgb[..., 2] > 1.6 * rgb[..., 0] + 20) & (rgb[..., 2] > 1.3 * rgb[..., 1])))


def test_a_gripper_behind_the_cloth_stays_visible(tmp_path: Path) -> None:
    scene, task = _scene()
    frame = _frame(grid_points(N, SIDE, TOP), scene, task)
    frame["robot"][:, :3] = [[0.1, 0.05, TOP - 0.2], [0.15, 0.05, TOP - 0.3]]  # 5 cm behind the cloth (on +y)
    frame["user"] = np.zeros((0, 7))
    camera = render.Camera(target=(0.0, 0.0, TOP - SIDE / 2), azimuth=0.0, elevation=5.0, distance=1.5)
    bounds = figures._bounds([frame])
    counts = []
    for overlay in (False, True):
        d = draw_list(frame, camera, bounds, overlay=overlay)
        fig = plt.figure(figsize=(3, 3), dpi=80)
        ax = fig.add_axes((0, 0, 1, 1))
        ax.add_collection(PolyCollection(d.polygons, facecolors=d.facecolors, edgecolors=d.edgecolors))
        lo, hi = d.polygons.reshape(-1, 2).min(axis=0), d.polygons.reshape(-1, 2).max(axis=0)
        ax.set_xlim(lo[0], hi[0]), ax.set_ylim(lo[1], hi[1])
        fig.canvas.draw()
        counts.append(_blue_pixels(np.asarray(fig.canvas.buffer_rgba())))
        plt.close(fig)
        if overlay:  # drawn last, after every cloth square, faint and outlined
            faint = np.flatnonzero(d.facecolors[:, 3] == render.OVERLAY_ALPHA)
            assert len(faint) > 0 and faint.min() == len(d.polygons) - len(faint)
    assert counts[0] == 0 and counts[1] > 20, counts


def test_the_symmetry_plot_draws_each_limit_over_its_phase_and_names_the_phases() -> None:
    phases = [
        {"name": "fold", "start": 0.0, "end": 4.5},
        {"name": "regrasp_1", "start": 4.5, "end": 9.0},
        {"name": "to_plane", "start": 9.0, "end": 13.5},
        {"name": "regrasp_2", "start": 13.5, "end": 15.5},
        {"name": "display", "start": 15.5, "end": 17.75},
    ]
    t = np.arange(0.0, 17.75, 0.05)
    metrics = {
        "cloth_side": SIDE,
        "phases": phases,
        "symmetry_error": np.c_[t, 0.002 + 0.05 * (t > 9)].tolist(),
        "symmetry_limits": {"fold": 0.02, "regrasp_1": 0.03},
        "phase_symmetry": {"fold": {"end_mean": 0.004}, "regrasp_1": {"end_mean": 0.004}},
        "fold_quality": {"quarter_error": 0.07},
        "quarter_limit": 0.1,
        "stretch_ratio": np.c_[t, 1.05 + 0 * t].tolist(),
        "allowed_stretch": 1.2,
    }
    fig = figures._symmetry_figure(metrics)
    try:
        ax = fig.axes[0]
        assert len(fig.axes) == 2 and ax.get_ylabel() == "% of the side"  # one % axis, one stretch axis
        segments = [
            (round(float(seg[0, 1]), 9), float(seg[0, 0]), float(seg[1, 0]))
            for coll in ax.collections
            for seg in coll.get_segments()
            if len(seg) == 2 and seg[0, 1] == seg[1, 1]
        ]
        for name, start, end, value in (
            ("fold", 0.0, 4.5, 2.0),
            ("regrasp_1", 4.5, 9.0, 3.0),
            ("display", 15.5, 17.75, 10.0),
        ):
            assert (value, start, end) in segments, name  # each limit spans its own phase
        assert not any(start >= 9.0 and end <= 13.5 for _, start, end in segments)  # the move to the plane: none
        texts = {txt.get_text() for txt in ax.texts}
        assert {p["name"] for p in phases} <= texts
        assert {"fold limit 2 %", "regrasp_1 limit 3 %", "4-mate limit 10 %", "no limit"} <= texts
        assert any("lets go" in txt for txt in texts)
    finally:
        plt.close(fig)


def _translating_frames(count: int = 12, travel: float = 0.4) -> SimpleNamespace:
    """A flat 9 x 9 cloth sliding ``travel`` m towards +x over ``count`` frames (0.5 s apart)."""
    scene, task = _scene()
    rest = grid_points(N, SIDE, TOP)
    frames = [_frame(rest + [travel * k / (count - 1), 0.0, 0.0], scene, task, t=0.5 * k) for k in range(count)]
    return SimpleNamespace(frames=frames, metrics={"mode": "pinv", "success": True, "cloth_side": SIDE})


def _dark_centroid(image: np.ndarray) -> np.ndarray:
    """(2,) column and row of the mean of the image's dark pixels (the cloth: black autonomous side)."""
    rows, cols = np.nonzero(image[..., :3].max(axis=-1) < 70)
    return np.array([cols.mean(), rows.mean()])


def test_the_gif_camera_follows_the_cloth(tmp_path: Path) -> None:
    result = _translating_frames()
    cameras = figures.follow_cameras(result.frames)
    targets = np.array([c.target for c in cameras])
    centres = np.array([f["points"].mean(axis=0) for f in result.frames])
    assert np.all(np.diff(targets[:, 0]) > 0)  # it moves with the cloth, smoothly
    np.testing.assert_allclose(targets[3:-3], centres[3:-3], atol=0.01)  # and keeps it in the middle
    assert len({(c.azimuth, c.elevation, c.distance) for c in cameras}) == 1  # one direction, one zoom
    figures.animation(result, tmp_path / "fold.gif")
    gif = imageio.mimread(tmp_path / "fold.gif")
    width = gif[0].shape[1]
    drift = np.abs(_dark_centroid(gif[-1]) - _dark_centroid(gif[0]))
    # the cloth slides 0.4 m (80 % of its side) but stays put on the screen
    assert drift[0] < 0.1 * width, drift
    fig, panel, bars, _ = figures._gif_figure(result)
    try:
        for bar in bars.values():  # the colour bars are small
            box = bar.get_position()
            assert box.width * box.height < 0.02
    finally:
        plt.close(fig)


def test_the_final_state_views_need_only_positions(tmp_path: Path) -> None:
    folded = _double_folded(gap=0.005)
    for k in (1, 2):
        figures.fold_result_views(folded, N, SIDE, tmp_path / f"end{k}.png", title="folded")
    assert (tmp_path / "end1.png").read_bytes() == (tmp_path / "end2.png").read_bytes()
    image = imageio.imread(tmp_path / "end1.png")
    assert image.std() > 5
    fig, axes = plt.subplots(1, 2)
    try:
        panels = figures.fold_result_views(folded, N, SIDE, (axes[0], axes[1]), user=folded[:1], robot=folded[[N - 1]])
        assert [p.ax for p in panels] == list(axes)
        assert panels[0].bar_pixels == pytest.approx(panels[1].bar_pixels)  # one scale
    finally:
        plt.close(fig)
    # the cut through the middle of the stack meets its four layers, each 5 mm from the next,
    # and says how far apart they are (at most 1.5 gaps from their mates' centroid)
    segments, distances = figures_views.horizontal_cut(folded, N, TOP - SIDE / 4 - 1e-3)
    layers = np.unique(np.round(segments[..., 0], 6))
    assert np.all(np.isin([-0.0075, -0.0025, 0.0025, 0.0075], layers))
    assert np.all(segments[..., 2] == pytest.approx(TOP - SIDE / 4 - 1e-3))
    assert 0 < distances.max() <= 1.5 * 0.005 + 1e-9
