"""The pictures of a coverage task (:mod:`dr_qp_sim.scenarios.coverage`): a 3D strip, the error, a GIF.

* ``task.png``: six moments of the run, one camera and one box for every panel: the object (the
  cloth's triangles, or the rope's centre line), the obstacles (orange, see-through), the
  autonomous grippers (blue boxes) and the cover points, coloured by their distance to the
  nearest node (:func:`cover_colours`: green at 0, yellow at the success level, red at twice it).
* ``task_error.png``: the task error per cover point over time (mm), with the success level (the
  object's ideal placement plus the threshold, :meth:`CoverageScenario.ideal_error`) and the
  task's maximum time.
* ``task.gif``: the whole run with the strip's camera, one image per recorded frame.

matplotlib's 3D axes draw each collection in one piece, so the pictures draw in a fixed order
instead of by depth: the obstacle (see-through), the object, the grippers, and the cover points
on top, so that every cover point shows, also under the cloth.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402

from .meshes import box_triangles  # noqa: E402

__all__ = ["TaskPicture", "cover_colours", "task_strip", "task_error_plot", "task_animation", "write_task_figures"]

OBJECT_RGB = (0.93, 0.87, 0.74)
OBSTACLE_RGBA = (0.85, 0.45, 0.2, 0.25)
GRIPPER_RGB = (0.2, 0.4, 0.85)


@dataclass(frozen=True)
class TaskPicture:
    """What every frame of a coverage run shares (a frame's ``"scene"``).

    Attributes:
        faces: (F, 3) the object's triangles (a cloth), or None.
        sections: (M, K) node indices of each cross-section of a rope (its centre line is their
            mean), or None.
        cover_points: (C, 3) m.  threshold: the task's coverage threshold, m.
        obstacles: (T, 3, 3) the obstacles' triangles, m.  half_extents: (3,) a gripper's box, m.
        success_level: the task error per cover point that succeeds, m.
    """

    faces: np.ndarray | None
    sections: np.ndarray | None
    cover_points: np.ndarray
    threshold: float
    obstacles: np.ndarray
    half_extents: np.ndarray
    success_level: float


def _distances(picture: TaskPicture, points: np.ndarray) -> np.ndarray:
    """(C,) each cover point's distance to the nearest node, m."""
    from scipy.spatial import cKDTree

    dist, _ = cKDTree(points).query(picture.cover_points)
    return np.asarray(dist, dtype=float)


def cover_colours(distances: np.ndarray, level: float) -> np.ndarray:
    """(C, 3) a cover point's colour: green at 0, yellow at the success level, red at twice it and beyond."""
    from matplotlib import colormaps

    return np.asarray(colormaps["RdYlGn_r"](np.clip(distances / (2.0 * level), 0.0, 1.0)))[:, :3]


def _bounds(frames: list[dict[str, Any]]) -> tuple[np.ndarray, np.ndarray]:
    """One cube that holds every frame's object and grippers, the obstacles and the cover points."""
    pic: TaskPicture = frames[0]["scene"]
    stacks = [f["points"] for f in frames] + [f["robot"][:, :3] for f in frames]
    stacks += [pic.cover_points, pic.obstacles.reshape(-1, 3)]
    allp = np.concatenate(stacks)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    centre, half = 0.5 * (lo + hi), 0.5 * float((hi - lo).max()) + 0.02
    return centre - half, centre + half


def _draw(ax: Any, frame: dict[str, Any], bounds: tuple[np.ndarray, np.ndarray]) -> None:
    """One frame on a 3D axes."""
    pic: TaskPicture = frame["scene"]
    x = np.asarray(frame["points"], dtype=float)
    ax.cla()
    ax.computed_zorder = False  # drawn in order: the obstacle, the object, the grippers, the cover points
    if len(pic.obstacles):
        ax.add_collection3d(Poly3DCollection(pic.obstacles, facecolor=OBSTACLE_RGBA, edgecolor="none"))
    if pic.faces is not None:
        ax.add_collection3d(
            Poly3DCollection(x[pic.faces], facecolor=OBJECT_RGB, edgecolor=(0.5, 0.45, 0.35, 0.3), linewidth=0.2)
        )
    if pic.sections is not None:
        line = x[pic.sections].mean(axis=1)
        ax.plot(line[:, 0], line[:, 1], line[:, 2], color=(0.55, 0.35, 0.15), linewidth=3.0)
    for pose in frame["robot"]:
        ax.add_collection3d(Poly3DCollection(box_triangles(pose, pic.half_extents), facecolor=GRIPPER_RGB))
    dist = _distances(pic, x)
    c = pic.cover_points
    ax.scatter(c[:, 0], c[:, 1], c[:, 2], c=cover_colours(dist, pic.success_level), s=7, depthshade=False)
    lo, hi = bounds
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_box_aspect((1, 1, 1), zoom=1.25)
    ax.view_init(elev=22, azim=-58)
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_zticks([])
    ax.set_title(
        f"t = {frame['t']:.1f} s: {1e3 * dist.mean():.1f} mm, {int(np.sum(dist < pic.threshold))}/{len(dist)} within "
        f"{1e3 * pic.threshold:g} mm",
        fontsize=8,
    )


def task_strip(result: Any, path: Path, count: int = 6) -> None:
    """``task.png``: :data:`count` moments of the run, evenly spaced, the last one the end."""
    frames = result.frames
    picks = [frames[int(round(k))] for k in np.linspace(0, len(frames) - 1, min(count, len(frames)))]
    bounds = _bounds(frames)
    columns = min(3, len(picks))
    rows = -(-len(picks) // columns)
    fig = plt.figure(figsize=(3.3 * columns, 3.1 * rows + 0.4))
    for k, frame in enumerate(picks):
        _draw(fig.add_subplot(rows, columns, k + 1, projection="3d"), frame, bounds)
    m = result.metrics
    fig.suptitle(
        f"{m.get('scenario')}, {m.get('mode')}: task error {_mm(m.get('final_task_error_per_point'))} per cover "
        f"point at the end (success at most {_mm(frames[0]['scene'].success_level)}); each panel: the mean "
        "distance of a cover point to its nearest node\ncover points by that distance: green 0, yellow at the "
        "success level, red at twice it",
        fontsize=8,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _mm(value: float | None) -> str:
    return "n/a" if value is None else f"{1e3 * value:.1f} mm"


def task_error_plot(metrics: dict[str, Any], path: Path) -> None:
    """``task_error.png``: the task error per cover point over time, the success level and the maximum time."""
    series = np.array(metrics.get("task_error") or [[0.0, np.nan]], dtype=float)
    count = max(1, int(metrics.get("cover_points") or 1))
    fig, ax = plt.subplots(figsize=(6.0, 3.0))
    ax.plot(series[:, 0], 1e3 * series[:, 1] / count, color="k", linewidth=1.2, label="task error per cover point")
    level = metrics.get("success_level")
    if level is not None:
        ax.axhline(1e3 * level, color="g", linestyle="--", linewidth=1.0, label="success level")
    if metrics.get("max_time") is not None:
        ax.axvline(metrics["max_time"], color="0.5", linestyle=":", linewidth=1.0, label="the task's maximum time")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("error per cover point (mm)")
    ax.set_ylim(bottom=0.0)
    ax.set_title(f"{metrics.get('scenario')}, {metrics.get('mode')}", fontsize=9)
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def task_animation(result: Any, path: Path, fps: int = 10) -> None:
    """``task.gif``: every recorded frame with the strip's camera and box."""
    from .figures import write_gif

    bounds = _bounds(result.frames)
    fig = plt.figure(figsize=(3.6, 3.6))
    ax = fig.add_subplot(1, 1, 1, projection="3d")
    images = []
    for frame in result.frames:
        _draw(ax, frame, bounds)
        fig.canvas.draw()
        images.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    write_gif(images, path, fps)


def write_task_figures(result: Any, out: Path, *, gif: bool = True) -> None:
    """``task.png``, ``task_error.png`` and (with ``gif``) ``task.gif`` in ``out``."""
    task_strip(result, out / "task.png")
    task_error_plot(result.metrics, out / "task_error.png")
    if gif:
        task_animation(result, out / "task.gif")
