"""The drawing pieces of the fold's pictures: panels, scale bars, colour bars, the end state's two views.

:class:`Panel` shows frames through a camera in a matplotlib axes (one ``PolyCollection``
refilled per frame); :func:`colour_bar` draws one of the two colour scales small
(:data:`~dr_qp_sim.render.ERROR_SCALE`, the mirror error, black to red; and
:data:`~dr_qp_sim.render.QUARTER_SCALE`, the distance to the four quarter mates, black to
magenta); :func:`fold_result_views` draws one final cloth state from two sides, coloured by the
quarter-mate distance, from nothing but its node positions.  :mod:`dr_qp_sim.figures` builds
``fold.png`` and ``fold.gif`` from them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import LineCollection, PolyCollection  # noqa: E402
from matplotlib.colors import LinearSegmentedColormap  # noqa: E402

import dr_qp  # noqa: E402

from .render import (  # noqa: E402
    BLACK_RGB,
    ERROR_SCALE,
    QUARTER_RGB,
    QUARTER_SCALE,
    Camera,
    Scene,
    draw_list,
    grid_quads,
    quarter_colours,
    quarter_distances,
    scene_polygons,
)

__all__ = [
    "Panel",
    "draw_frame",
    "colour_bar",
    "fold_result_views",
    "result_cameras",
    "result_frame",
    "horizontal_cut",
    "screen_limits",
]

RED_TO_BLACK = LinearSegmentedColormap.from_list("red_black", [BLACK_RGB, (1.0, 0.0, 0.0)])
MAGENTA_TO_BLACK = LinearSegmentedColormap.from_list("magenta_black", [BLACK_RGB, QUARTER_RGB])
#: Metadata written into the PNG: none that varies (no time stamp, no software version).
PNG_METADATA: dict[str, Any] = {"Software": None}
#: A gripper's orientation when only its position is given: the jaws facing the hanging cloth
#: (``dr_qp_sim.grippers.FACING_CLOTH``, not imported: that module loads pybullet).
_FACING_CLOTH = (float(np.sqrt(0.5)), 0.0, 0.0, float(np.sqrt(0.5)))


def screen_limits(
    frames: list[dict[str, Any]],
    camera: Camera,
    bounds: tuple | list[tuple],
    aspect: float | None = None,
    *,
    plane: bool = True,
    margin: float = 0.04,
    bar_room: float = 0.07,
) -> tuple[np.ndarray, np.ndarray]:
    """(2,) lower and upper screen corners that hold every frame's drawing, with a margin.

    ``bounds`` ``(lo (3,), hi (3,))`` m, the box the plane of symmetry is drawn over (held in
    view only with ``plane``), or one such box per frame; ``margin`` a fraction of the larger
    extent, ``bar_room`` of the height added below for the scale bar.  With ``aspect`` (height
    over width) the smaller side is widened to it, about the middle.
    """
    boxes = bounds if isinstance(bounds, list) else [bounds] * len(frames)
    world = []
    for f, box in zip(frames, boxes):
        geo = scene_polygons(f, box)
        world.append(geo["solid"][0].reshape(-1, 3))
        if plane:
            world += [geo["plane"].reshape(-1, 3), geo["outline"].reshape(-1, 3)]
    uv, _ = camera.project(np.concatenate(world))
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    pad = margin * (hi - lo).max()
    lo, hi = lo - pad, hi + pad
    lo[1] -= bar_room * (hi - lo)[1]
    return _widen(lo, hi, aspect)


def _widen(lo: np.ndarray, hi: np.ndarray, aspect: float | None) -> tuple[np.ndarray, np.ndarray]:
    """The screen box ``lo``..``hi`` (2,) widened about its middle to ``aspect`` (height / width)."""
    if aspect is None:
        return lo, hi
    size = np.maximum(hi - lo, [(hi - lo)[1] / aspect, (hi - lo)[0] * aspect])
    mid = 0.5 * (lo + hi)
    return mid - 0.5 * size, mid + 0.5 * size


class Panel:
    """One matplotlib axes showing frames through a camera (for the strip, the GIF, the end views).

    Args:
        ax: the axes (turned off: no ticks, equal aspect).
        camera: the :class:`~dr_qp_sim.render.Camera` (:meth:`show` may aim another).
        bounds: ``(lo (3,), hi (3,))`` box the plane of symmetry is drawn over, m.
        limits: ``(lo (2,), hi (2,))`` screen corners (:func:`screen_limits`).
        plane: draw the plane of symmetry.
        colouring: the cloth's colours, ``"mirror"``, ``"quarter"`` or None (by each frame's
            phase, :func:`dr_qp_sim.render.cloth_colouring`).

    A 10 cm bar at the bottom left gives the scale at the camera's target (the middle of the
    box); panels with the same limits and camera distance have the same bar.  The drawing is
    one ``PolyCollection`` that :meth:`show` refills, so a GIF does not rebuild the axes for
    every frame.
    """

    def __init__(
        self,
        ax: Any,
        camera: Camera,
        bounds: tuple,
        limits: tuple,
        *,
        plane: bool = True,
        colouring: str | None = None,
    ) -> None:
        self.ax, self.camera, self.bounds = ax, camera, bounds
        self.plane, self.colouring = plane, colouring
        self.polys = PolyCollection([], closed=True)
        ax.add_collection(self.polys)
        lo, hi = limits
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_axis_off()
        self.title = ax.set_title("", fontsize=8)
        self.bar_pixels = _scale_bar(ax, camera, np.asarray(camera.target, dtype=float), limits)

    def show(self, frame: dict[str, Any], camera: Camera | None = None, title: str | None = None) -> None:
        """Draw ``frame`` (replacing what was drawn), through ``camera`` if given (it stays).

        The title is ``title`` or the frame's time and phase.
        """
        if camera is not None:
            self.camera = camera
        d = draw_list(frame, self.camera, self.bounds, colouring=self.colouring, plane=self.plane)
        self.polys.set_verts(d.polygons)  # one (P, 4, 2) array: matplotlib's fast path
        self.polys.set_facecolor(d.facecolors)
        self.polys.set_edgecolor(d.edgecolors)
        self.polys.set_linewidth(d.linewidths)
        self.title.set_text(title if title is not None else f"t = {frame['t']:.1f} s  ({frame['phase']})")


def draw_frame(ax: Any, frame: dict[str, Any], camera: Camera, bounds: tuple, limits: tuple) -> Panel:
    """Draw one frame into a matplotlib axes (a :class:`Panel` showing it)."""
    panel = Panel(ax, camera, bounds, limits)
    panel.show(frame)
    return panel


def _scale_bar(ax: Any, camera: Camera, at: np.ndarray, limits: tuple, length: float = 0.1) -> float:
    """A horizontal bar of ``length`` m (seen at the point ``at``) in the bottom left corner.

    Returns its length in screen units (the axes' data units).
    """
    _, right, _, _ = camera.basis()
    uv, _ = camera.project(np.stack([at, at + length * right]))
    width = float(uv[1, 0] - uv[0, 0])
    lo, hi = limits
    x0, y0 = lo[0] + 0.04 * (hi[0] - lo[0]), lo[1] + 0.03 * (hi[1] - lo[1])
    ax.plot([x0, x0 + width], [y0, y0], color="black", lw=1.5, solid_capstyle="butt")
    ax.text(
        x0 + 0.5 * width, y0 + 0.012 * (hi[1] - lo[1]), f"{100 * length:.0f} cm", ha="center", va="bottom", fontsize=6
    )
    return width


def colour_bar(fig: Any, rect: list[float] | tuple[float, ...], kind: str, side: float, fontsize: float = 6.0) -> Any:
    """One colour scale as a small horizontal bar in ``rect`` (figure fraction), labelled, in %.

    ``kind`` ``"mirror"``: the symmetry error, 0 to :data:`~dr_qp_sim.render.ERROR_SCALE` of the
    side; ``"quarter"``: the distance to the four quarter mates, 0 to
    :data:`~dr_qp_sim.render.QUARTER_SCALE`.  ``side`` m (the label gives the top in cm).
    Returns the bar's axes.
    """
    scale, cmap, what = (
        (ERROR_SCALE, RED_TO_BLACK, "mirror error")
        if kind == "mirror"
        else (QUARTER_SCALE, MAGENTA_TO_BLACK, "distance to the 4 mates")
    )
    cax = fig.add_axes(rect)
    ticks = np.linspace(0, 100 * scale, 3)
    mappable = plt.cm.ScalarMappable(cmap=cmap, norm=plt.Normalize(0.0, 100 * scale))
    bar = fig.colorbar(mappable, cax=cax, orientation="horizontal", ticks=ticks)
    bar.ax.tick_params(labelsize=fontsize - 0.5, length=2, pad=1)
    bar.outline.set_linewidth(0.4)
    bar.ax.set_xticklabels([f"{v:g} %" for v in ticks])
    bar.ax.set_title(
        f"{what}, % of the side ({100 * scale:g} % = {100 * scale * side:.0f} cm)", fontsize=fontsize, pad=2
    )
    return cax


def _layer_axes(x: np.ndarray) -> tuple[np.ndarray, float]:
    """The folded stack's horizontal normal (2,) (the direction its layers pile up, seen from above) and its azimuth."""
    c = x - x.mean(axis=0)
    horizontal = c[:, :2]
    _, vectors = np.linalg.eigh(horizontal.T @ horizontal)
    normal = vectors[:, 0]  # the horizontal direction of least spread: across the layers
    if normal[0] + 1e-9 * normal[1] < 0:  # one sign, whatever eigh returns: seen from +x
        normal = -normal
    return normal, float(np.degrees(np.arctan2(normal[0], -normal[1])))


def result_cameras(positions: np.ndarray, distance: float = 4.0) -> tuple[Camera, Camera]:
    """The two cameras of :func:`fold_result_views`: face-on and from above, ``distance`` m away.

    Both aimed at the middle of the cloth's box.  The folded cloth hangs from its corners, its
    layers upright; the face-on camera looks across them (horizontally along the direction of
    least horizontal spread, elevation 10 degrees), the one above looks down (89 degrees) on the
    horizontal cut, turned so that the layers pile up from the bottom of its picture (where the
    face-on camera stands) to the top.  Far away (nearly parallel projection), so the two show
    the cloth at one scale.
    """
    x = np.asarray(positions, dtype=float)
    _, azimuth = _layer_axes(x)
    mid = 0.5 * (x.min(axis=0) + x.max(axis=0))
    target = (float(mid[0]), float(mid[1]), float(mid[2]))
    return Camera(target, azimuth, 10.0, distance), Camera(target, azimuth, 89.0, distance)


def _poses(p: np.ndarray | None) -> np.ndarray:
    """(G, 7) gripper poses from (G, 3) positions (facing the cloth) or (G, 7) poses; (0, 7) for None."""
    if p is None:
        return np.zeros((0, 7))
    p = np.asarray(p, dtype=float)
    if p.ndim == 1:
        p = p[None]
    return p if p.shape[1] == 7 else np.c_[p, np.tile(_FACING_CLOTH, (len(p), 1))]


def result_frame(
    positions: np.ndarray, n: int, side: float, user: np.ndarray | None = None, robot: np.ndarray | None = None
) -> dict[str, Any]:
    """A frame (as :func:`dr_qp_sim.scene.frame` records) of a cloth state known by its positions only.

    ``positions`` (n*n, 3) m; ``user``, ``robot`` (G, 3) gripper positions or (G, 7) poses, m.
    Its phase is ``"display"`` (coloured by the quarter-mate distance); no obstacles.
    """
    x = np.asarray(positions, dtype=float)
    empty = np.zeros(0, dtype=np.intp)
    plane = dr_qp.SymmetryPlane(point=(0.0, 0.0, 0.0), normal=(1.0, 0.0, 0.0))  # not drawn
    scene = Scene(grid_quads(n), empty, empty, plane, float(side))
    return {
        "t": float("nan"),
        "phase": "display",
        "points": x,
        "errors": np.zeros(0),
        "user": _poses(user),
        "robot": _poses(robot),
        "scene": scene,
    }


def horizontal_cut(positions: np.ndarray, n: int, height: float) -> tuple[np.ndarray, np.ndarray]:
    """Where the horizontal plane ``z = height`` (m) cuts the cloth: segments and their quarter distances.

    ``positions`` (n*n, 3) m.  Each grid square is split into two triangles; a triangle with
    nodes on both sides of the plane gives one segment between the crossings of its edges.

    Returns:
        ``(segments (S, 2, 3) m, distances (S,) m)``: the distance to the four quarter mates
        (:func:`dr_qp_sim.render.quarter_distances`) interpolated at the two ends, averaged.
    """
    x = np.asarray(positions, dtype=float)
    quads = grid_quads(n)
    tri = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])  # (T, 3)
    d = quarter_distances(x, n)
    h = x[tri, 2] - height  # (T, 3)
    a, b = tri, np.roll(tri, -1, axis=1)  # the edges (0, 1), (1, 2), (2, 0)
    ha, hb = h, np.roll(h, -1, axis=1)
    cross = (ha < 0) != (hb < 0)  # (T, 3)
    keep = cross.sum(axis=1) == 2
    t = np.where(cross, ha / np.where(cross, ha - hb, 1.0), 0.0)[..., None]  # (T, 3, 1)
    points = x[a] + t * (x[b] - x[a])  # (T, 3, 3)
    values = d[a] + t[..., 0] * (d[b] - d[a])  # (T, 3)
    order = np.argsort(~cross, axis=1, kind="stable")[:, :2]  # the two crossed edges first
    rows = np.arange(len(tri))[:, None]
    seg, val = points[rows, order][keep], values[rows, order][keep]
    return seg, val.mean(axis=1)


def _views(frame: dict[str, Any], axes: tuple[Any, Any], aspect: float) -> list[Panel]:
    """Draw the face-on view and the cut of ``frame`` into ``axes``, one screen scale for both."""
    x = np.asarray(frame["points"], dtype=float)
    n = int(round(np.sqrt(len(x))))
    side = float(frame["scene"].side)
    cameras = result_cameras(x)
    bounds = (x.min(axis=0), x.max(axis=0))
    height = 0.5 * (bounds[0][2] + bounds[1][2])
    segments, dist = horizontal_cut(x, n, height)
    face_lo, face_hi = screen_limits([frame], cameras[0], bounds, plane=False, margin=0.08)
    cut_uv = cameras[1].project(segments.reshape(-1, 3))[0] if len(segments) else np.zeros((1, 2))
    span = max(float((face_hi - face_lo).max()), float(np.ptp(cut_uv, axis=0).max()) * 1.3)
    # one zoom: both views' boxes as large as the larger, each about its own middle
    panels = []
    for ax, cam, mid in zip(axes, cameras, (0.5 * (face_lo + face_hi), 0.5 * (cut_uv.min(0) + cut_uv.max(0)))):
        limits = _widen(mid - 0.5 * span, mid + 0.5 * span, aspect)
        panels.append(Panel(ax, cam, bounds, limits, plane=False, colouring="quarter"))
    panels[0].show(frame, title="across its layers")
    level = cameras[0].project(np.array([[*cameras[0].target[:2], height]]))[0][0, 1]
    panels[0].ax.axhline(level, color="0.35", lw=0.6, ls=(0, (4, 3)), zorder=3)
    panels[0].ax.text(panels[0].ax.get_xlim()[1], level, "cut ", fontsize=6, color="0.35", ha="right", va="bottom")
    panels[1].title.set_text("cut at mid-height, from above")
    panels[1].ax.text(
        0.5,
        0.99,
        "(the other view looks from this one's bottom edge)",
        transform=panels[1].ax.transAxes,
        fontsize=5.5,
        color="0.4",
        ha="center",
        va="top",
    )
    uv = cameras[1].project(segments)[0] if len(segments) else np.zeros((0, 2, 2))
    lines = LineCollection(uv, colors=quarter_colours(dist, side), linewidths=1.6, capstyle="round")
    panels[1].ax.add_collection(lines)
    return panels


def fold_result_views(
    positions: np.ndarray,
    n: int,
    side: float,
    out: tuple[Any, Any] | str | Path | None = None,
    *,
    title: str = "",
    user: np.ndarray | None = None,
    robot: np.ndarray | None = None,
) -> list[Panel]:
    """One final cloth state from two sides, coloured by each node's distance to its four quarter mates.

    Args:
        positions: (n*n, 3) node positions, m (node ``row * n + col``, :mod:`dr_qp_sim.grid`).
        n: nodes per side.
        side: the cloth's side, m (the colour scale is 0 to
            :data:`~dr_qp_sim.render.QUARTER_SCALE` of it).
        out: a pair of matplotlib axes to draw into, or the path of a PNG to write (two views,
            the title and the colour bar; the same positions give the same bytes), or None (a
            figure of its own, left open: ``panels[0].ax.figure``).
        title: over the two views (PNG or own figure only).
        user: the user's grippers, (G, 3) positions or (G, 7) poses ``[x, y, z, qx, qy, qz, qw]``,
            m (drawn grey, outlined on top of the cloth); None: none.
        robot: the autonomous grippers, the same way (drawn blue).

    Returns:
        The two :class:`Panel` s, at one scale, each with a 10 cm bar (:func:`result_cameras`):
        the cloth looking across its layers (nearly horizontally; a dashed line marks the cut),
        and the cut through it at mid-height (:func:`horizontal_cut`) seen from above, where the
        layers of the folded stack show as lines side by side.  Black is folded (every node on
        its mates), magenta :data:`~dr_qp_sim.render.QUARTER_SCALE` (20 %) of the side or more away.
    """
    frame = result_frame(positions, n, side, user, robot)
    if out is not None and not isinstance(out, (str, Path)):
        return _views(frame, out, aspect=_aspect(out[0]))
    fig = plt.figure(figsize=(4.4, 2.9), dpi=110)
    axes = (fig.add_axes((0.01, 0.16, 0.48, 0.72)), fig.add_axes((0.51, 0.16, 0.48, 0.72)))
    panels = _views(frame, axes, aspect=_aspect(axes[0]))
    fig.suptitle(title, fontsize=8)
    colour_bar(fig, (0.3, 0.07, 0.4, 0.03), "quarter", float(side))
    if out is not None:
        fig.savefig(out, metadata=PNG_METADATA)
        plt.close(fig)
    return panels


def _aspect(ax: Any) -> float:
    """Height over width of an axes on its figure, in inches."""
    fig = ax.figure
    box = ax.get_position()
    return float(box.height * fig.get_figheight() / (box.width * fig.get_figwidth()))
