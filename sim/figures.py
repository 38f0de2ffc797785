"""Pictures of a fold run: the snapshot strip of the paper's Fig. 1, the error plot, the GIF.

Drawn with matplotlib from the recorded node positions (so the colouring is exact and no GPU
renderer is needed): an oblique view of the cloth with the autonomous-side nodes coloured from
red (far from the mirrored user-side node) to black (close), user-side nodes in light grey, the
plane of symmetry as a red line, the autonomous grippers blue and the user's grey.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LinearSegmentedColormap  # noqa: E402

__all__ = ["fold_strip", "symmetry_plot", "animation", "project"]

RED_TO_BLACK = LinearSegmentedColormap.from_list("red_black", ["black", "red"])
AUTONOMOUS_BLUE = "#1f5bd6"
USER_GREY = "#8a8a8a"
PHASE_COLOURS = ["#f2f2f2", "#e3ecf7", "#f2f2f2", "#e3ecf7", "#f2f2f2"]


def project(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Oblique view from the front and a little to the side: (N, 3) -> screen u, v (m)."""
    x, y, z = points[..., 0], points[..., 1], points[..., 2]
    return x + 0.35 * y, z + 0.2 * y


def _draw(ax: Any, frame: dict[str, Any], robot_nodes: np.ndarray, scale: float, limits: tuple) -> None:
    pts = np.asarray(frame["points"], dtype=float)
    u, v = project(pts)
    mask = np.ones(len(pts), dtype=bool)
    mask[robot_nodes] = False
    ax.scatter(u[mask], v[mask], s=4, c="#c8c8c8", linewidths=0)
    err = np.asarray(frame["errors"], dtype=float)
    order = np.argsort(err)
    ax.scatter(
        u[robot_nodes][order],
        v[robot_nodes][order],
        s=5,
        c=err[order],
        cmap=RED_TO_BLACK,
        vmin=0.0,
        vmax=scale,
        linewidths=0,
    )
    (ulo, uhi), (vlo, vhi) = limits
    ax.plot([0, 0], [vlo, vhi], color="red", lw=1.2)
    for pos, colour in ((frame["user"], USER_GREY), (frame["robot"], AUTONOMOUS_BLUE)):
        gu, gv = project(np.asarray(pos))
        ax.scatter(gu, gv, s=60, marker="s", c=colour, edgecolors="black", linewidths=0.5, zorder=5)
    ax.set_xlim(ulo, uhi)
    ax.set_ylim(vlo, vhi)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(f"t = {frame['t']:.1f} s  ({frame['phase']})", fontsize=8)


def _limits(frames: list[dict[str, Any]]) -> tuple:
    allp = np.concatenate([np.asarray(f["points"], dtype=float) for f in frames])
    u, v = project(allp)
    pad = 0.05
    return (float(u.min() - pad), float(u.max() + pad)), (float(v.min() - pad), float(v.max() + pad))


def _robot_nodes(result: Any) -> np.ndarray:
    n = result.metrics["nodes"]
    col = np.arange(n * n) % n
    return np.flatnonzero(col > (n - 1) // 2)


def _snapshot_frames(frames: list[dict[str, Any]], count: int = 6) -> list[dict[str, Any]]:
    """Frames at the start, during and at the end of each phase, ``count`` in all."""
    wanted = []
    by_phase: dict[str, list[dict[str, Any]]] = {}
    for f in frames:
        by_phase.setdefault(f["phase"], []).append(f)
    picks = [("fold", 0.0), ("fold", 0.5), ("fold", 1.0), ("regrasp_1", 1.0), ("to_plane", 1.0), ("display", 1.0)]
    for name, where in picks[:count]:
        group = by_phase.get(name)
        if group:
            wanted.append(group[min(len(group) - 1, int(where * (len(group) - 1)))])
    return wanted or frames[:: max(1, len(frames) // count)][:count]


def fold_strip(result: Any, path: Path) -> None:
    """The strip of snapshots (like the paper's Fig. 1) as a PNG."""
    frames = _snapshot_frames(result.frames)
    limits = _limits(frames)
    scale = 0.1 * result.metrics["cloth_side"]
    robot = _robot_nodes(result)
    fig, axes = plt.subplots(1, len(frames), figsize=(2.4 * len(frames), 3.0), squeeze=False)
    for ax, frame in zip(axes[0], frames):
        _draw(ax, frame, robot, scale, limits)
    fig.suptitle(f"collaborative fold, {result.metrics['mode']}: success = {result.metrics['success']}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def symmetry_plot(metrics: dict[str, Any], path: Path) -> None:
    """Symmetry error (percent of the side) against time, phases shaded, as a PNG."""
    L = metrics["cloth_side"]
    series = np.array(metrics["symmetry_error"], dtype=float).reshape(-1, 2)
    fig, ax = plt.subplots(figsize=(7.0, 3.2))
    for k, ph in enumerate(metrics["phases"]):
        ax.axvspan(ph["start"], ph["end"], color=PHASE_COLOURS[k % len(PHASE_COLOURS)], zorder=0)
        ax.text(
            0.5 * (ph["start"] + ph["end"]),
            1.0,
            ph["name"],
            transform=ax.get_xaxis_transform(),
            ha="center",
            va="bottom",
            fontsize=7,
        )
    if len(series):
        ax.plot(series[:, 0], 100 * series[:, 1] / L, color="black", lw=1.2, label="symmetry error")
    stretch = np.array(metrics.get("stretch_ratio") or [], dtype=float).reshape(-1, 2)
    if len(stretch):
        ax2 = ax.twinx()
        ax2.plot(stretch[:, 0], 100 * (stretch[:, 1] - 1), color="tab:orange", lw=0.8, label="max stretch")
        ax2.axhline(100 * (metrics["allowed_stretch"] - 1), color="tab:orange", ls="--", lw=0.8)
        ax2.set_ylabel("largest stretch (%)", color="tab:orange")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("symmetry error (% of side)")
    ax.set_ylim(bottom=0)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def animation(result: Any, path: Path, fps: int = 10) -> None:
    """The whole run as an animated GIF (one frame per recorded frame)."""
    import imageio.v2 as imageio

    frames = result.frames
    limits = _limits(frames)
    scale = 0.1 * result.metrics["cloth_side"]
    robot = _robot_nodes(result)
    fig, ax = plt.subplots(figsize=(3.6, 3.6), dpi=80)
    images = []
    for frame in frames:
        ax.clear()
        _draw(ax, frame, robot, scale, limits)
        fig.canvas.draw()
        images.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    imageio.mimsave(path, images, duration=1.0 / fps, loop=0)
