"""Pictures of a fold run: the snapshot strip of the paper's Fig. 1, the error plot, the GIF.

``fold.png`` and ``fold.gif`` show the cloth as a shaded mesh in perspective, drawn on the CPU
with matplotlib from the recorded frames (:mod:`dr_qp_sim.render` does the geometry, the
shading and the back-to-front sort; :mod:`dr_qp_sim.figures_views` the panels, scale bars and
colour bars).  While the robot holds the cloth the autonomous side is coloured from black
(symmetric) to red (its node's distance to the mirrored user-side node at
:data:`~dr_qp_sim.render.ERROR_SCALE`, 10 % of the side, or more) and the user side is light grey
(its back darker); after the robot lets go (phases :data:`~dr_qp_sim.render.RELEASED_PHASES`)
the whole cloth is coloured from black (every node on its four quarter mates: folded twice) to
magenta (:data:`~dr_qp_sim.render.QUARTER_SCALE`, 20 % of the side, or more away from their
centroid).  The plane of symmetry is faint red with a red outline, the autonomous grippers
blue, the user's grey, both outlined on top of the cloth, obstacles orange.

``fold.png``: six snapshots through one camera at one zoom (:func:`fold_camera`; their 10 cm bars
are equal), then the end state enlarged from two sides (:func:`~dr_qp_sim.figures_views.fold_result_views`:
across its layers, and a horizontal cut through the folded stack seen from above), each colour
bar under the panels it colours.  ``fold.gif``: every frame, the camera following the cloth
(:func:`follow_cameras`) at one zoom.  ``symmetry.png``: the symmetry error with each phase's
limit, the phases and the stretch.  The same frames give the same bytes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .figures_views import (  # noqa: E402
    PNG_METADATA,
    Panel,
    _widen,
    colour_bar,
    draw_frame,
    fold_result_views,
    screen_limits,
)
from .render import RELEASED_PHASES, Camera, cloth_colouring  # noqa: E402

__all__ = [
    "fold_strip",
    "fold_result_views",
    "follow_cameras",
    "symmetry_plot",
    "animation",
    "fold_camera",
    "draw_frame",
    "Panel",
    "write_gif",
    "CAMERA_ANGLES",
    "FrameRenderer",
]

PHASE_COLOURS = ["#f2f2f2", "#e3ecf7", "#f2f2f2", "#e3ecf7", "#f2f2f2"]

#: ``(azimuth, elevation)`` of the camera, degrees (:class:`dr_qp_sim.render.Camera`): from
#: behind (+y) and above the autonomous side.  The first fold turns the bottom half up towards
#: +y, so its flap faces the camera (the user side's front, light grey, over its back, darker);
#: the second fold brings both halves to the plane, bulging away from the camera, so the layers
#: show at the plane.  Seen from the front (-y) the first fold is a flat rectangle half as tall.
CAMERA_ANGLES: tuple[float, float] = (150.0, 30.0)
#: Which frames the strip shows: (phase, where in it from 0 (its first frame) to 1 (its last)).
SNAPSHOTS: tuple[tuple[str, float], ...] = (
    ("fold", 0.0),
    ("fold", 0.5),
    ("fold", 1.0),
    ("to_plane", 0.3),
    ("to_plane", 1.0),
    ("display", 1.0),
)
#: Behind a label on a plot, so that a curve under it does not hide it.
LABEL_BOX: dict[str, Any] = {"facecolor": "white", "edgecolor": "none", "alpha": 0.8, "pad": 1.0}
#: Width and height of one panel of the strip, inches (the end's two views are wider).
PANEL_INCHES: tuple[float, float] = (2.0, 2.5)
END_VIEW_WIDTH = 2.6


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


def _snapshot_frames(frames: list[dict[str, Any]], count: int = 6) -> list[dict[str, Any]]:
    """Frames at the start, during and at the end of each phase, ``count`` in all."""
    wanted = []
    by_phase: dict[str, list[dict[str, Any]]] = {}
    for f in frames:
        by_phase.setdefault(f["phase"], []).append(f)
    for name, where in SNAPSHOTS[:count]:
        group = by_phase.get(name)
        if group:
            wanted.append(group[min(len(group) - 1, int(where * (len(group) - 1)))])
    return wanted or frames[:: max(1, len(frames) // count)][:count]


def _bar_inches(panel: Panel) -> float:
    """The length of a panel's 10 cm bar on its figure, inches."""
    ax = panel.ax
    x0, x1 = ax.get_xlim()
    return float(panel.bar_pixels / (x1 - x0) * ax.get_position().width * ax.figure.get_figwidth())


def _quality_text(metrics: dict[str, Any]) -> str:
    """``quarter error 7.4 % (limit 10 %)`` from the metrics, or "" without ``fold_quality``."""
    quality = metrics.get("fold_quality") or {}
    if quality.get("quarter_error") is None:
        return ""
    limit = metrics.get("quarter_limit")
    tail = f" (limit {100 * limit:g} %)" if limit is not None else ""
    return f"; mean distance to the 4 mates at the end {100 * quality['quarter_error']:.1f} % of the side{tail}"


def fold_strip(result: Any, path: Path) -> None:
    """The strip of snapshots (like the paper's Fig. 1) as a PNG, then the end state enlarged.

    ``result``: ``frames`` (recorded frames, :func:`dr_qp_sim.scene.frame`) and ``metrics``
    (``mode``, ``success``, ``cloth_side``; ``fold_quality`` and ``quarter_limit`` if known).
    """
    fig, _, _ = _strip_figure(result)
    fig.savefig(path, dpi=110, metadata=PNG_METADATA)
    plt.close(fig)


def _strip_figure(result: Any) -> tuple[Any, list[Panel], list[Panel]]:
    """The figure of :func:`fold_strip`, its snapshot panels and its two end views (none if the run did not end).

    Six shaded perspective views (:func:`_snapshot_frames`) through one camera at one zoom
    (:func:`fold_camera`, the screen box that holds all six): the 10 cm bars are equal and the
    cloth's size and place compare from panel to panel.  When the run reached the phases after
    the robot let go, two more panels show its last frame larger, at one scale of their own
    (:func:`~dr_qp_sim.figures_views.fold_result_views`: across its layers, and a cut through
    the folded stack from above), with the zoom in their heading.  Under the panels coloured by
    the mirror error its colour bar, under those coloured by the quarter-mate distance its own.
    """
    frames = _snapshot_frames(result.frames)
    last = result.frames[-1]
    ends = last["phase"] in RELEASED_PHASES
    camera, _ = fold_camera(result.frames)
    boxes = [_bounds([f]) for f in frames]  # the plane drawn over each frame's own cloth
    side = float(result.metrics["cloth_side"])
    w, h = PANEL_INCHES
    gap, edge, top, bottom = 0.35, 0.05, 0.62, 0.5
    widths = [w] * len(frames) + ([END_VIEW_WIDTH] * 2 if ends else [])
    count = len(widths)
    lefts = list(edge + np.cumsum([0.0, *widths[:-1]]) + gap * (np.arange(count) >= len(frames)))
    fig_w, fig_h = lefts[-1] + widths[-1] + edge, h + top + bottom
    fig = plt.figure(figsize=(fig_w, fig_h))
    axes = [fig.add_axes((x / fig_w, bottom / fig_h, wk / fig_w, h / fig_h)) for x, wk in zip(lefts, widths)]
    limits = screen_limits(frames, camera, boxes, h / w)
    panels = [draw_frame(ax, frame, camera, box, limits) for ax, frame, box in zip(axes, frames, boxes)]
    views: list[Panel] = []
    kinds = [cloth_colouring(f) for f in frames]
    groups = {"mirror": [k for k, c in enumerate(kinds) if c == "mirror"]}
    groups["quarter"] = [k for k, c in enumerate(kinds) if c == "quarter"]
    if ends:
        n = int(round(np.sqrt(len(last["points"]))))
        views = fold_result_views(last["points"], n, side, (axes[-2], axes[-1]), user=last["user"], robot=last["robot"])
        zoom = _bar_inches(views[0]) / _bar_inches(panels[0])
        middle = (lefts[-1]) / fig_w
        fig.text(middle, 1 - 0.2 / fig_h, f"the end, {zoom:.1f} \u00d7 larger", ha="center", va="top", fontsize=8.5)
        groups["quarter"] += [count - 2, count - 1]
    for kind, members in groups.items():
        if members:
            x0, x1 = lefts[members[0]], lefts[members[-1]] + widths[members[-1]]
            length = min(1.8, 0.8 * (x1 - x0))
            mid = 0.5 * (x0 + x1)
            colour_bar(fig, ((mid - 0.5 * length) / fig_w, 0.17 / fig_h, length / fig_w, 0.07 / fig_h), kind, side)
    title = f"collaborative fold, {result.metrics['mode']}: success = {result.metrics['success']}"
    fig.suptitle(
        title + _quality_text(result.metrics),
        x=0.5 * (lefts[0] + lefts[len(frames) - 1] + w) / fig_w,
        y=1 - 0.06 / fig_h,
        fontsize=9,
    )
    return fig, panels, views


def _limit(
    ax: Any, value: float, start: float, end: float, colour: str, text: str, window: float, below: bool = False
) -> None:
    """One limit (value in %) over a phase: dotted over it, solid over the last ``window`` s, labelled above it (or below)."""
    ax.hlines(value, start, end, colors=colour, linestyles=":", lw=1.0, zorder=3)
    ax.hlines(value, max(start, end - window), end, colors=colour, lw=2.4, zorder=3)
    ax.annotate(
        text,
        (start, value),
        xytext=(2, -3 if below else 2),
        textcoords="offset points",
        fontsize=6.5,
        color=colour,
        va="top" if below else "bottom",
    )


def symmetry_plot(metrics: dict[str, Any], path: Path) -> None:
    """Symmetry error and largest stretch against time, one axis each, phases shaded and named, as a PNG.

    Top, one axis in % of the side: the symmetry error (grey after the robot lets go, where it
    no longer counts), each phase's limit (``symmetry_limits``) drawn over its phase, dotted,
    and solid over the last :data:`~dr_qp_sim.metrics.END_WINDOW` s where it is judged, with the
    phase's end (``phase_symmetry[...]["end_mean"]``) as a dot; after the robot lets go, the
    mean distance to the four quarter mates at the end (``fold_quality``) with its limit
    (``quarter_limit``).  Bottom: the largest stretch ratio of a structural pair with the
    allowed stretch (dashed).  A dashed line marks where the robot lets go.
    """
    fig = _symmetry_figure(metrics)
    fig.savefig(path, dpi=110, metadata=PNG_METADATA)
    plt.close(fig)


def _symmetry_figure(metrics: dict[str, Any]) -> Any:
    """The figure of :func:`symmetry_plot`."""
    L = metrics["cloth_side"]
    window = 0.2  # dr_qp_sim.metrics.END_WINDOW (not imported: that module loads the engine)
    series = np.array(metrics["symmetry_error"], dtype=float).reshape(-1, 2)
    stretch = np.array(metrics.get("stretch_ratio") or [], dtype=float).reshape(-1, 2)
    phases = metrics["phases"]
    rows = 2 if len(stretch) else 1
    fig, axes = plt.subplots(rows, 1, figsize=(7.0, 2.6 + 1.5 * rows), sharex=True, squeeze=False)
    ax = axes[0, 0]
    released = next((ph["start"] for ph in phases if ph["name"] in RELEASED_PHASES), None)
    for a in axes[:, 0]:
        for k, ph in enumerate(phases):
            a.axvspan(ph["start"], ph["end"], color=PHASE_COLOURS[k % len(PHASE_COLOURS)], zorder=0, lw=0)
        if released is not None:
            a.axvline(released, color="0.3", ls="--", lw=0.8, zorder=1)
    for ph in phases:
        mid = 0.5 * (ph["start"] + ph["end"])
        ax.text(mid, 1.01, ph["name"], transform=ax.get_xaxis_transform(), ha="center", va="bottom", fontsize=7)
    limits = metrics.get("symmetry_limits") or {}
    for ph in phases if limits else ():  # the phases the robot holds the cloth in, without a limit
        if ph["name"] not in limits and (released is None or ph["end"] <= released + 1e-9):
            mid = 0.5 * (ph["start"] + ph["end"])
            ax.text(
                mid,
                0.97,
                "no limit",
                transform=ax.get_xaxis_transform(),
                ha="center",
                va="top",
                fontsize=6.5,
                bbox=LABEL_BOX,
            )
    if released is not None:
        ax.text(
            released, 0.97, " robot lets go", transform=ax.get_xaxis_transform(), fontsize=6.5, va="top", bbox=LABEL_BOX
        )
    if len(series):
        held = series[:, 0] <= (released if released is not None else np.inf)
        ax.plot(series[held, 0], 100 * series[held, 1] / L, color="black", lw=1.2, label="symmetry error")
        if not held.all():
            after = np.flatnonzero(~held)
            after = np.r_[after[0] - 1, after] if after[0] > 0 else after
            ax.plot(
                series[after, 0],
                100 * series[after, 1] / L,
                color="0.6",
                lw=1.0,
                label="symmetry error after it (not judged)",
            )
    ends = metrics.get("phase_symmetry") or {}
    for ph in phases:
        name = ph["name"]
        if name in limits:
            _limit(
                ax,
                100 * limits[name],
                ph["start"],
                ph["end"],
                "tab:red",
                f"{name} limit {100 * limits[name]:g} %",
                window,
            )
            end = (ends.get(name) or {}).get("end_mean")
            if end is not None:
                ax.plot([ph["end"]], [100 * end], "o", color="tab:red", ms=3.5, zorder=4)
    if limits:
        ax.plot([], [], "o-", color="tab:red", ms=3.5, lw=2.4, label=f"limit, judged over a phase's last {window:g} s")
    quality = (metrics.get("fold_quality") or {}).get("quarter_error")
    last = phases[-1] if phases else None
    if quality is not None and last is not None:
        colour = "#c010b0"
        limit = metrics.get("quarter_limit")
        if limit is not None:
            _limit(ax, 100 * limit, last["start"], last["end"], colour, f"4-mate limit {100 * limit:g} %", 0.0, True)
        ax.plot(
            [last["end"]],
            [100 * quality],
            "D",
            color=colour,
            ms=4,
            zorder=4,
            label="distance to the 4 mates at the end (mean)",
        )
        mirror = (metrics.get("mirror_fold_quality") or {}).get("quarter_error")
        if mirror is not None:
            ax.plot(
                [last["end"]],
                [100 * mirror],
                "D",
                mfc="none",
                color=colour,
                ms=6,
                zorder=4,
                label="the same, mirror baseline",
            )
    ax.set_ylabel("% of the side")
    ax.set_ylim(bottom=0)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=6.5, loc="upper left", framealpha=0.9)
    if len(stretch):
        ax2 = axes[1, 0]
        ax2.plot(stretch[:, 0], stretch[:, 1], color="tab:orange", lw=0.8, label="largest stretch ratio")
        allowed = metrics["allowed_stretch"]
        ax2.axhline(allowed, color="tab:orange", ls="--", lw=0.8, label=f"allowed stretch ({allowed:g})")
        ax2.set_ylabel("current / rest\nlength")
        ax2.legend(fontsize=6.5, loc="upper left")
    axes[-1, 0].set_xlabel("time (s)")
    fig.tight_layout()
    return fig


def follow_cameras(frames: list[dict[str, Any]], smoothing: float = 0.5) -> list[Camera]:
    """One camera per frame aimed at the cloth's centre, smoothed in time, all from one side and distance.

    The target is the mean node position of each frame, averaged over the frames with a
    Gaussian weight in time (standard deviation ``smoothing`` s), so the camera glides instead
    of shaking; direction :data:`CAMERA_ANGLES`, distance three cloth sides (so one zoom).
    """
    centres = np.stack([np.asarray(f["points"], dtype=float).mean(axis=0) for f in frames])  # (F, 3)
    t = np.array([float(f["t"]) for f in frames])
    weight = np.exp(-0.5 * ((t[:, None] - t[None, :]) / smoothing) ** 2)
    target = (weight / weight.sum(axis=1, keepdims=True)) @ centres
    azimuth, elevation = CAMERA_ANGLES
    distance = 3.0 * float(frames[0]["scene"].side)
    return [Camera((float(c[0]), float(c[1]), float(c[2])), azimuth, elevation, distance) for c in target]


def _follow_limits(frames: list[dict[str, Any]], cameras: list[Camera], aspect: float) -> tuple:
    """Screen corners (2,) that hold every frame's cloth and grippers seen by its own camera."""
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for f, cam in zip(frames, cameras):
        pts = np.concatenate([f["points"], f["user"][:, :3], f["robot"][:, :3]]).astype(float)
        uv, _ = cam.project(pts)
        lo, hi = np.minimum(lo, uv.min(axis=0)), np.maximum(hi, uv.max(axis=0))
    pad = 0.06 * (hi - lo).max()
    lo, hi = lo - pad, hi + pad
    lo[1] -= 0.07 * (hi - lo)[1]  # room for the scale bar
    return _widen(lo, hi, aspect)


def _gif_figure(result: Any) -> tuple[Any, Panel, dict[str, Any], list[Camera]]:
    """The figure of :func:`animation`, its panel, its colour bars by colouring and one camera per frame."""
    frames = result.frames
    cameras = follow_cameras(frames)
    _, bounds = fold_camera(frames)
    fig = plt.figure(figsize=(4.0, 4.0), dpi=80)
    rect = (0.0, 0.13, 1.0, 0.8)
    ax = fig.add_axes(rect)
    panel = Panel(ax, cameras[0], bounds, _follow_limits(frames, cameras, rect[3] / rect[2]))
    side = float(result.metrics["cloth_side"])
    bars = {kind: colour_bar(fig, (0.25, 0.05, 0.5, 0.022), kind, side, 7.0) for kind in ("mirror", "quarter")}
    return fig, panel, bars, cameras


def animation(result: Any, path: Path, fps: int = 10) -> None:
    """The whole run as an animated GIF: one image per recorded frame, the camera following the cloth.

    :func:`follow_cameras` re-aims the camera at the cloth, at one zoom that keeps every frame's
    cloth and grippers in view (its 10 cm bar holds for all); under the picture the colour
    bar of the frame's colouring (the mirror error, then the distance to the four mates).
    """
    fig, panel, bars, cameras = _gif_figure(result)
    images = []
    for frame, camera in zip(result.frames, cameras):
        kind = cloth_colouring(frame)
        for name, bar in bars.items():
            bar.set_visible(name == kind)
        panel.show(frame, camera)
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
        self.panel = Panel(ax, camera, bounds, screen_limits([first], camera, bounds, 0.93 * height / width))
        self.size = (width, height)

    def render(self, frame: dict[str, Any]) -> np.ndarray:
        """(height, width, 3) uint8 image of ``frame``."""
        self.panel.show(frame)
        self.fig.canvas.draw()
        return np.asarray(self.fig.canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        """Free the figure (safe to call twice)."""
        plt.close(self.fig)
