"""Pictures of a fold run: the snapshot strip of the paper's Fig. 1, the error plot, the GIF.

``fold.png`` and ``fold.gif`` show the cloth as a shaded mesh in perspective, drawn on the CPU
with matplotlib from the recorded frames (:mod:`dr_qp_sim.render` does the geometry, the
shading and the back-to-front sort; here the polygons become one ``PolyCollection``): the
autonomous side coloured from black (symmetric) to red (its node's distance to the mirrored
user-side node at :data:`~dr_qp_sim.render.ERROR_SCALE`, 10 % of the side, or more), the user
side light grey (its back darker), the plane of symmetry faint red with a red outline, the autonomous grippers
blue, the user's grey, obstacles orange.  One camera direction for the whole run
(:data:`CAMERA_ANGLES`), so the frames compare; the same frames give the same bytes.  ``symmetry.png`` is a plain plot.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from matplotlib.colors import LinearSegmentedColormap  # noqa: E402

from .render import BLACK_RGB, ERROR_SCALE, Camera, draw_list, scene_polygons  # noqa: E402

__all__ = [
    "fold_strip",
    "symmetry_plot",
    "animation",
    "fold_camera",
    "draw_frame",
    "Panel",
    "write_gif",
    "CAMERA_ANGLES",
    "FrameRenderer",
]

RED_TO_BLACK = LinearSegmentedColormap.from_list("red_black", [BLACK_RGB, (1.0, 0.0, 0.0)])
PHASE_COLOURS = ["#f2f2f2", "#e3ecf7", "#f2f2f2", "#e3ecf7", "#f2f2f2"]

#: ``(azimuth, elevation)`` of the camera, degrees (:class:`dr_qp_sim.render.Camera`): from
#: behind (+y) and above the autonomous side.  The first fold turns the bottom half up towards
#: +y, so its flap faces the camera (the user side's front, light grey, over its back, darker);
#: the second fold brings both halves to the plane, bulging away from the camera, so the layers
#: show at the plane.  Seen from the front (-y) the first fold is a flat rectangle half as tall.
CAMERA_ANGLES: tuple[float, float] = (150.0, 30.0)
#: Metadata written into the PNG: none that varies (no time stamp, no software version).
PNG_METADATA: dict[str, Any] = {"Software": None}


def _bounds(frames: list[dict[str, Any]], pad: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """The box (lo (3,), hi (3,), m) around the cloth and the grippers of every frame, padded."""
    pts = np.concatenate([np.concatenate([f["points"], f["user"][:, :3], f["robot"][:, :3]]) for f in frames])
    pts = pts.astype(float)
    return pts.min(axis=0) - pad, pts.max(axis=0) + pad


def fold_camera(frames: list[dict[str, Any]]) -> tuple[Camera, tuple[np.ndarray, np.ndarray]]:
    """The camera that sees every frame (aimed at the middle of their box) and that box."""
    lo, hi = _bounds(frames)
    side = float(frames[0]["scene"].side)
    azimuth, elevation = CAMERA_ANGLES
    centre = 0.5 * (lo + hi)
    return Camera((float(centre[0]), float(centre[1]), float(centre[2])), azimuth, elevation, 3.0 * side), (lo, hi)


def _screen_limits(
    frames: list[dict[str, Any]], camera: Camera, bounds: tuple, aspect: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """(2,) lower and upper screen corners that hold every frame's drawing, with a margin.

    With ``aspect`` (height over width) the smaller side is widened to it, about the middle.
    """
    world = []
    for f in frames:
        geo = scene_polygons(f, bounds)
        world += [geo["solid"][0].reshape(-1, 3), geo["plane"].reshape(-1, 3), geo["outline"].reshape(-1, 3)]
    uv, _ = camera.project(np.concatenate(world))
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    margin = 0.04 * (hi - lo).max()
    lo, hi = lo - margin, hi + margin
    if aspect is not None:
        size = np.maximum(hi - lo, [(hi - lo)[1] / aspect, (hi - lo)[0] * aspect])
        mid = 0.5 * (lo + hi)
        lo, hi = mid - 0.5 * size, mid + 0.5 * size
    return lo, hi


class Panel:
    """One matplotlib axes showing frames through a fixed camera (for the strip and the GIF).

    Args:
        ax: the axes (turned off: no ticks, equal aspect).
        camera: the :class:`~dr_qp_sim.render.Camera`.
        bounds: ``(lo (3,), hi (3,))`` box the plane of symmetry is drawn over, m.
        limits: ``(lo (2,), hi (2,))`` screen corners (:func:`_screen_limits`).

    A 10 cm bar at the bottom left gives the scale at the depth of the box's middle.  The
    drawing is one ``PolyCollection`` that :meth:`show` refills, so a GIF does not rebuild the
    axes for every frame.
    """

    def __init__(self, ax: Any, camera: Camera, bounds: tuple, limits: tuple) -> None:
        self.ax, self.camera, self.bounds = ax, camera, bounds
        self.polys = PolyCollection([], closed=True)
        ax.add_collection(self.polys)
        lo, hi = limits
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_axis_off()
        self.title = ax.set_title("", fontsize=8)
        _scale_bar(ax, camera, 0.5 * (bounds[0] + bounds[1]), limits)

    def show(self, frame: dict[str, Any]) -> None:
        """Draw ``frame`` (replacing what was drawn) and title it with its time and phase."""
        d = draw_list(frame, self.camera, self.bounds)
        self.polys.set_verts(d.polygons)  # one (P, 4, 2) array: matplotlib's fast path
        self.polys.set_facecolor(d.facecolors)
        self.polys.set_edgecolor(d.edgecolors)
        self.polys.set_linewidth(d.linewidths)
        self.title.set_text(f"t = {frame['t']:.1f} s  ({frame['phase']})")


def draw_frame(ax: Any, frame: dict[str, Any], camera: Camera, bounds: tuple, limits: tuple) -> Panel:
    """Draw one frame into a matplotlib axes (a :class:`Panel` showing it)."""
    panel = Panel(ax, camera, bounds, limits)
    panel.show(frame)
    return panel


def _scale_bar(ax: Any, camera: Camera, at: np.ndarray, limits: tuple, length: float = 0.1) -> None:
    """A horizontal bar of ``length`` m (seen at the point ``at``) in the bottom left corner."""
    _, right, _, _ = camera.basis()
    uv, _ = camera.project(np.stack([at, at + length * right]))
    width = float(uv[1, 0] - uv[0, 0])
    lo, hi = limits
    x0, y0 = lo[0] + 0.04 * (hi[0] - lo[0]), lo[1] + 0.04 * (hi[1] - lo[1])
    ax.plot([x0, x0 + width], [y0, y0], color="black", lw=1.5, solid_capstyle="butt")
    ax.text(
        x0 + 0.5 * width, y0 + 0.015 * (hi[1] - lo[1]), f"{100 * length:.0f} cm", ha="center", va="bottom", fontsize=6
    )


def _snapshot_frames(frames: list[dict[str, Any]], count: int = 6) -> list[dict[str, Any]]:
    """Frames at the start, during and at the end of each phase, ``count`` in all."""
    wanted = []
    by_phase: dict[str, list[dict[str, Any]]] = {}
    for f in frames:
        by_phase.setdefault(f["phase"], []).append(f)
    picks = [("fold", 0.0), ("fold", 0.5), ("fold", 1.0), ("to_plane", 0.3), ("to_plane", 1.0), ("display", 1.0)]
    for name, where in picks[:count]:
        group = by_phase.get(name)
        if group:
            wanted.append(group[min(len(group) - 1, int(where * (len(group) - 1)))])
    return wanted or frames[:: max(1, len(frames) // count)][:count]


def _colourbar(fig: Any, rect: list[float], side: float) -> None:
    """The error scale as a small vertical bar: 0 to ERROR_SCALE of the side, in % and cm."""
    cax = fig.add_axes(rect)
    mappable = plt.cm.ScalarMappable(cmap=RED_TO_BLACK, norm=plt.Normalize(0.0, 100 * ERROR_SCALE))
    bar = fig.colorbar(mappable, cax=cax)
    bar.ax.tick_params(labelsize=6)
    bar.set_label(
        f"symmetry error, % of side ({100 * ERROR_SCALE:.0f} % = {100 * ERROR_SCALE * side:.0f} cm)", fontsize=6
    )


def fold_strip(result: Any, path: Path) -> None:
    """The strip of snapshots (like the paper's Fig. 1) as a PNG: six shaded perspective views.

    One camera direction for all (:func:`fold_camera`); each panel is fitted to its own frame,
    with the plane drawn over that frame's cloth, so that the folded cloth at the end is as
    large as the flat one at the start (the 10 cm bars give the scale).
    """
    frames = _snapshot_frames(result.frames)
    camera, _ = fold_camera(result.frames)
    width, aspect = 2.2, 1.25
    fig, axes = plt.subplots(1, len(frames), figsize=(width * len(frames) + 0.7, width * aspect + 0.45), squeeze=False)
    for ax, frame in zip(axes[0], frames):
        bounds = _bounds([frame])
        draw_frame(ax, frame, camera, bounds, _screen_limits([frame], camera, bounds, aspect))
    fig.suptitle(f"collaborative fold, {result.metrics['mode']}: success = {result.metrics['success']}", fontsize=9)
    fig.subplots_adjust(left=0.005, right=1 - 0.85 / fig.get_figwidth(), bottom=0.01, top=0.88, wspace=0.03)
    _colourbar(fig, [1 - 0.6 / fig.get_figwidth(), 0.12, 0.08 / fig.get_figwidth(), 0.66], result.metrics["cloth_side"])
    fig.savefig(path, dpi=110, metadata=PNG_METADATA)
    plt.close(fig)


def symmetry_plot(metrics: dict[str, Any], path: Path) -> None:
    """Symmetry error and largest stretch against time, one axis each, phases shaded, as a PNG.

    Top: the symmetry error (% of the side) with each phase's limit at its end (dotted).
    Bottom: the largest stretch ratio of a structural pair with the allowed stretch (dashed).
    Every line is in a legend.
    """
    L = metrics["cloth_side"]
    series = np.array(metrics["symmetry_error"], dtype=float).reshape(-1, 2)
    stretch = np.array(metrics.get("stretch_ratio") or [], dtype=float).reshape(-1, 2)
    rows = 2 if len(stretch) else 1
    fig, axes = plt.subplots(rows, 1, figsize=(7.0, 2.4 + 1.6 * rows), sharex=True, squeeze=False)
    ax = axes[0, 0]
    for a in axes[:, 0]:
        for k, ph in enumerate(metrics["phases"]):
            a.axvspan(ph["start"], ph["end"], color=PHASE_COLOURS[k % len(PHASE_COLOURS)], zorder=0)
    for ph in metrics["phases"]:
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
    limits = metrics.get("symmetry_limits") or {}
    labelled = False
    for ph in metrics["phases"]:
        if ph["name"] in limits:
            ax.hlines(
                100 * limits[ph["name"]],
                ph["start"],
                ph["end"],
                colors="tab:red",
                linestyles=":",
                lw=1.2,
                label=None if labelled else "limit at the end of the phase",
            )
            labelled = True
    ax.set_ylabel("symmetry error\n(% of side)")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=7, loc="upper left")
    if len(stretch):
        ax2 = axes[1, 0]
        ax2.plot(stretch[:, 0], stretch[:, 1], color="tab:orange", lw=0.8, label="largest stretch ratio")
        allowed = metrics["allowed_stretch"]
        ax2.axhline(allowed, color="tab:orange", ls="--", lw=0.8, label=f"allowed stretch ({allowed:g})")
        ax2.set_ylabel("current / rest\nlength")
        ax2.legend(fontsize=7, loc="upper left")
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def animation(result: Any, path: Path, fps: int = 10) -> None:
    """The whole run as an animated GIF: one frame per recorded frame, one camera and one zoom."""
    frames = result.frames
    camera, bounds = fold_camera(frames)
    fig = plt.figure(figsize=(4.0, 4.0), dpi=80)
    ax = fig.add_axes((0.0, 0.0, 0.84, 0.93))
    panel = Panel(ax, camera, bounds, _screen_limits(frames, camera, bounds, 0.93 / 0.84))
    _colourbar(fig, [0.86, 0.15, 0.03, 0.65], result.metrics["cloth_side"])
    images = []
    for frame in frames:
        panel.show(frame)
        fig.canvas.draw()
        images.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
    plt.close(fig)
    write_gif(images, path, fps)


def write_gif(images: list[np.ndarray], path: Path, fps: int = 10, colours: int = 128) -> None:
    """Write (H, W, 3) uint8 images as a looping GIF with one palette and no dithering.

    One palette (median cut over every tenth image) for all frames, without dithering, keeps
    flat shaded faces flat: the file is about half the size of per-frame palettes with
    dithering, and the same images give the same bytes.
    """
    from PIL import Image

    sample = Image.fromarray(np.concatenate(images[::10], axis=0))
    palette = sample.quantize(colors=colours, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    frames = [Image.fromarray(im).quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=round(1000 / fps), loop=0)


class FrameRenderer:
    """Frames as RGB images, headless (matplotlib's Agg canvas): a Gymnasium environment's ``rgb_array``.

    One camera and one zoom for every image, fitted to the first frame's box grown by ``margin``
    on every side (so the cloth stays in view as it folds), the same picture as ``fold.gif``.

    Args:
        first: the first frame (``dr_qp_sim.scene.frame``).
        size: ``(width, height)`` of the images, pixels.
        margin: how far the box grows on every side, fraction of the cloth side.
    """

    def __init__(self, first: dict[str, Any], size: tuple[int, int] = (320, 320), margin: float = 0.3) -> None:
        lo, hi = _bounds([first])
        grow = margin * float(first["scene"].side)
        bounds = (lo - grow, hi + grow)
        azimuth, elevation = CAMERA_ANGLES
        centre = 0.5 * (bounds[0] + bounds[1])
        side = float(first["scene"].side)
        camera = Camera((float(centre[0]), float(centre[1]), float(centre[2])), azimuth, elevation, 3.0 * side)
        width, height = size
        self.fig = plt.figure(figsize=(width / 80, height / 80), dpi=80)
        ax = self.fig.add_axes((0.0, 0.0, 1.0, 0.93))
        self.panel = Panel(ax, camera, bounds, _screen_limits([first], camera, bounds, 0.93 * height / width))
        self.size = (width, height)

    def render(self, frame: dict[str, Any]) -> np.ndarray:
        """(height, width, 3) uint8 image of ``frame``."""
        self.panel.show(frame)
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        """Free the figure (safe to call twice)."""
        plt.close(self.fig)
