"""The fold's scene as shaded polygons in perspective, for the pictures of :mod:`dr_qp_sim.figures`.

Pure numpy (no GPU, no pybullet, no matplotlib): :func:`scene_polygons` turns one recorded
frame into world-space quads with their colours (the cloth's grid squares, the grippers as
boxes, the obstacles, a faint plane of symmetry with a red outline; a triangle is a quad that
repeats a vertex, a line one that repeats two), :class:`Camera` projects them in perspective,
:func:`shade` applies two-sided Lambert shading from the face normals and :func:`draw_list`
sorts everything back to front: the painter's algorithm, one stable sort over every polygon of
the scene, so the cloth, the grippers and the obstacles hide one another (where two layers of
the cloth touch, a square of the one behind can show through).  The same frame gives the same
arrays, bit for bit.

Colours.  While the robot holds the cloth (every phase but :data:`RELEASED_PHASES`) the
user-side cloth is light grey, its back (the side facing +y at rest) darker, and each
autonomous-side square is coloured by the symmetry error of its nodes (the mean over its
autonomous-side nodes of the distance between the node and the mirror image of its user-side
partner, ``frame["errors"]``) on a fixed scale: black at 0, red at :data:`ERROR_SCALE` (10 %) of
the cloth side and beyond.  After the robot lets go the mirror error means nothing any more, and
every square is coloured by the distance of its nodes to the centroid of their four quarter
mates (:func:`quarter_distances`; 0 where the cloth is folded twice): black at 0, magenta at
:data:`QUARTER_SCALE` (20 %) of the side and beyond.  The same scales for every frame and every
run, so a colour means the same distance everywhere.  Autonomous grippers are blue, the user's
grey, obstacles orange; every gripper is drawn again on top, faint and outlined dark
(:func:`gripper_overlay`), so one inside or behind the folded cloth stays visible.  The meshes of
the grippers and the obstacles are :mod:`dr_qp_sim.meshes`'.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

import dr_qp

from .meshes import _BOX_CORNERS, _BOX_FACES, box_triangles, obstacle_mesh, obstacle_triangles, rotation_matrices

__all__ = [
    "Scene",
    "Camera",
    "QUARTER_SCALE",
    "RELEASED_PHASES",
    "quarter_distances",
    "quarter_colours",
    "cloth_colouring",
    "gripper_overlay",
    "DrawList",
    "ERROR_SCALE",
    "error_colours",
    "scene_polygons",
    "shade",
    "draw_list",
    "box_triangles",
    "obstacle_triangles",
    "obstacle_mesh",
    "rotation_matrices",
    "grid_quads",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

ERROR_SCALE: float = 0.10
"""Symmetry error drawn full red, as a fraction of the cloth side (black is 0; larger errors
saturate).  10 % of a 0.5 m side is 5 cm; the fold's limits are 2 % (the first fold and the
re-grasp; 3 % with noise)."""

QUARTER_SCALE: float = 0.20
"""Distance of a node to the centroid of its four quarter mates drawn full magenta, as a
fraction of the cloth side (black is 0, a cloth folded twice; larger distances saturate).  Twice
the mirror error's scale: the fold's rule allows a mean of 10 % (``FoldConfig.quarter_limit``),
which is then the middle of the scale, so a cloth that passes reads dark and one that fails
bright."""

#: The phases after the robot lets go: their frames are coloured by the quarter-mate distance.
RELEASED_PHASES: tuple[str, ...] = ("regrasp_2", "display")

QUARTER_RGB = (0.95, 0.10, 0.85)  # the far end of the quarter-mate scale: magenta, not the mirror error's red
USER_CLOTH_RGB = (0.80, 0.80, 0.80)
#: The back of the user-side cloth (the side that faces +y at rest): a darker grey, so that a
#: flap turned over shows as a change of tone.  (The autonomous side keeps its error colours on
#: both faces: a darker red would read as a smaller error.)
USER_CLOTH_BACK_RGB = (0.58, 0.58, 0.58)
AUTONOMOUS_RGB = (0.12, 0.36, 0.84)  # the blue of the fold.png before 0.5 (#1f5bd6)
USER_GRIPPER_RGB = (0.54, 0.54, 0.54)
OBSTACLE_RGB = (0.85, 0.45, 0.20)  # dr_qp_sim.obstacles.OBSTACLE_RGBA without its alpha
PLANE_RGBA = (1.0, 0.0, 0.0, 0.06)
PLANE_EDGE_RGB = (0.9, 0.0, 0.0)
#: Lowest red of the error scale: a node with no error is black, and a black face shows no
#: shading, so the scale starts at a very dark grey that the shading can still modulate.
BLACK_RGB = (0.16, 0.16, 0.16)


@dataclass(frozen=True, eq=False)
class Scene:
    """What stays the same through a run: the mesh, the sides, the plane, the obstacles.

    Attributes:
        faces: (F, 4) node indices of the cloth's grid squares, counter-clockwise seen from -y
            (:func:`grid_quads`; drawn as quads, so the mesh lines are the grid's, without the
            simulator's diagonals).
        robot_nodes: (M,) indices of the autonomous-side nodes (``SymmetryTask.robot_nodes``).
        user_nodes: (M,) the user-side node paired with each of them.
        plane: the plane of symmetry.
        side: cloth side, m (the error scale is a fraction of it).
        obstacles: (T, 3, 3) world triangles of the run's obstacles, m (:func:`obstacle_mesh` of
            each ``dr_qp.Obstacle``, built once; plain arrays keep a frame picklable, which an
            obstacle's FCL object is not); (0, 3, 3) without ``--obstacle``.
        gripper_half_extents: (3,) half sides of every gripper box, m.
    """

    faces: IntArray
    robot_nodes: IntArray
    user_nodes: IntArray
    plane: dr_qp.SymmetryPlane
    side: float
    obstacles: FloatArray = field(default_factory=lambda: np.zeros((0, 3, 3)))
    gripper_half_extents: FloatArray = field(default_factory=lambda: np.array([0.015, 0.015, 0.005]))


@dataclass(frozen=True)
class Camera:
    """A pinhole camera looking at ``target`` from ``distance`` away.

    Attributes:
        target: (3,) point looked at, m.
        azimuth: turn of the eye about the vertical through ``target``, degrees; 0 is in front
            of the cloth (on -y, looking along +y), positive towards +x (the autonomous side).
        elevation: height of the eye above the horizontal through ``target``, degrees.
        distance: from the eye to ``target``, m (smaller: stronger perspective).
    """

    target: tuple[float, float, float]
    azimuth: float = 150.0
    elevation: float = 30.0
    distance: float = 1.5

    def basis(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Eye position (3,) and the unit right, up and forward vectors (3,) of the view."""
        az, el = np.radians(self.azimuth), np.radians(self.elevation)
        back = np.array([np.sin(az) * np.cos(el), -np.cos(az) * np.cos(el), np.sin(el)])
        eye = np.asarray(self.target, dtype=float) + self.distance * back
        forward = -back
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        return eye, right, up, forward

    def project(self, points: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Screen coordinates and depths of (..., 3) world points.

        Returns:
            ``(uv (..., 2), depth (...,))``: ``uv`` is the point's direction from the eye over
            its depth (tan of the angle off the axis, right and up), ``depth`` its distance
            along the view axis, m.
        """
        eye, right, up, forward = self.basis()
        rel = np.asarray(points, dtype=float) - eye
        depth = rel @ forward
        uv = np.stack([rel @ right, rel @ up], axis=-1) / depth[..., None]
        return uv, depth

    def light(self) -> FloatArray:
        """(3,) unit direction towards the light: over the viewer's left shoulder."""
        _, right, up, forward = self.basis()
        d = -forward + 0.6 * up - 0.4 * right
        return d / np.linalg.norm(d)


@dataclass(frozen=True)
class DrawList:
    """Everything to draw, back to front.

    Attributes:
        polygons: (P, 4, 2) screen quads (a triangle repeats a vertex, a line two).
        facecolors: (P, 4) RGBA.
        edgecolors: (P, 4) RGBA.
        linewidths: (P,) points.
    """

    polygons: FloatArray
    facecolors: FloatArray
    edgecolors: FloatArray
    linewidths: FloatArray


def grid_quads(n: int) -> IntArray:
    """The ``(n - 1)^2`` squares of the ``n x n`` grid as (F, 4) node indices ``(r, c), (r+1, c), (r+1, c+1), (r, c+1)``.

    Node ``row * n + col`` as in :mod:`dr_qp_sim.cloth`; counter-clockwise seen from -y.
    """
    a = (np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None, :]).ravel()
    return np.stack([a, a + n, a + n + 1, a + 1], axis=1).astype(np.intp)


def error_colours(errors: FloatArray, side: float) -> FloatArray:
    """(K, 3) RGB of symmetry errors (K,) in m on the fixed scale: dark at 0, red at ``ERROR_SCALE * side``."""
    t = np.clip(np.asarray(errors, dtype=float) / (ERROR_SCALE * side), 0.0, 1.0)[:, None]
    return (1.0 - t) * np.asarray(BLACK_RGB) + t * np.array([1.0, 0.0, 0.0])


def quarter_distances(points: FloatArray, n: int) -> FloatArray:
    """(n*n,) distance of each node to the centroid of its four quarter mates, m.

    ``points`` (n*n, 3) node positions, m; the mates are :func:`dr_qp_sim.grid.quarter_mates`
    (the node itself among them), so the distance is 0 for every node of a cloth folded twice.
    """
    from .grid import quarter_mates

    x = np.asarray(points, dtype=float)
    return np.asarray(np.linalg.norm(x - x[quarter_mates(n)].mean(axis=1), axis=1), dtype=float)


def quarter_colours(distances: FloatArray, side: float) -> FloatArray:
    """(K, 3) RGB of quarter-mate distances (K,) in m: dark at 0, magenta at ``QUARTER_SCALE * side``."""
    t = np.clip(np.asarray(distances, dtype=float) / (QUARTER_SCALE * side), 0.0, 1.0)[:, None]
    return (1.0 - t) * np.asarray(BLACK_RGB) + t * np.asarray(QUARTER_RGB)


def cloth_colouring(frame: dict[str, Any]) -> str:
    """``"quarter"`` for a frame after the robot let go (:data:`RELEASED_PHASES`), else ``"mirror"``."""
    return "quarter" if frame.get("phase") in RELEASED_PHASES else "mirror"


def _cloth(frame: dict[str, Any], colouring: str | None = None) -> tuple[FloatArray, FloatArray, NDArray[np.bool_]]:
    """Cloth quads (F, 4, 3), their RGB (F, 3) and which are on the user side (F,), grey.

    ``colouring`` ``"mirror"``: the user side grey, the autonomous side on the error scale (a
    square with an autonomous-side node is coloured by the mean error of those nodes);
    ``"quarter"``: every square by the mean quarter-mate distance of its four nodes, and none
    counts as grey user side; None: :func:`cloth_colouring` of the frame.
    """
    scene: Scene = frame["scene"]
    points = np.asarray(frame["points"], dtype=float)
    n = len(points)
    if (colouring or cloth_colouring(frame)) == "quarter":
        side_n = int(round(np.sqrt(n)))
        face = quarter_distances(points, side_n)[scene.faces].mean(axis=1)
        return points[scene.faces], quarter_colours(face, scene.side), np.zeros(len(scene.faces), dtype=bool)
    on_robot = np.zeros(n)
    on_robot[scene.robot_nodes] = 1.0
    error = np.zeros(n)
    error[scene.robot_nodes] = np.asarray(frame["errors"], dtype=float)
    count = on_robot[scene.faces].sum(axis=1)
    face_error = error[scene.faces].sum(axis=1) / np.maximum(count, 1.0)
    rgb = np.where((count > 0)[:, None], error_colours(face_error, scene.side), np.asarray(USER_CLOTH_RGB))
    return points[scene.faces], rgb, count == 0


def _plane(scene: Scene, lo: FloatArray, hi: FloatArray, tiles: int = 8) -> tuple[FloatArray, FloatArray]:
    """The plane of symmetry over the box ``lo``..``hi`` (3,) as tiles (T, 4, 3) and its outline (4, 2, 3).

    Tiles, so that the painter's sort puts each piece of the faint plane in front of or behind
    the cloth where it is.  The plane's in-plane axes are the vertical and the horizontal
    within it (the fold's plane is vertical).
    """
    normal = scene.plane.normal
    across = np.cross([0.0, 0.0, 1.0], normal)
    across = across / np.linalg.norm(across) if np.linalg.norm(across) > 1e-9 else np.array([0.0, 1.0, 0.0])
    vertical = np.cross(normal, across)
    centre = 0.5 * (lo + hi)
    centre = centre - ((centre - scene.plane.point) @ normal) * normal
    half = 0.5 * (hi - lo)
    a = max(float(np.abs(across) @ half), 0.15 * scene.side)  # not a sliver beside a flat cloth
    b = float(np.abs(vertical) @ half)
    s = np.linspace(-1.0, 1.0, tiles + 1)
    grid = centre + s[:, None, None] * a * across + s[None, :, None] * b * vertical  # (tiles+1, tiles+1, 3)
    p00, p10, p01, p11 = grid[:-1, :-1], grid[1:, :-1], grid[:-1, 1:], grid[1:, 1:]
    tiles_xyz = np.stack([p00, p10, p11, p01], axis=-2).reshape(-1, 4, 3)
    corners = grid[[0, -1, -1, 0], [0, 0, -1, -1]]
    outline = np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)
    return tiles_xyz, outline


def _as_quads(triangles: FloatArray) -> FloatArray:
    """(T, 3, 3) triangles -> (T, 4, 3) quads with the last vertex repeated (one array for all)."""
    return np.concatenate([triangles, triangles[:, 2:]], axis=1)


def scene_polygons(
    frame: dict[str, Any], bounds: tuple[FloatArray, FloatArray], colouring: str | None = None
) -> dict[str, Any]:
    """The frame's world geometry as quads (a triangle repeats its last vertex), m.

    Args:
        frame: a recorded frame (``dr_qp_sim.experiment``): ``points``, ``errors``, ``user`` and
            ``robot`` poses, ``scene``.
        bounds: ``(lo (3,), hi (3,))`` box that the plane of symmetry is drawn over, m.
        colouring: ``"mirror"``, ``"quarter"`` or None (by the frame's phase, :func:`_cloth`).

    Returns:
        ``{"solid": (quads (P, 4, 3), rgb (P, 3)), "user_cloth": (P,) bool, "plane": quads (T, 4, 3),
        "outline": (L, 2, 3) segments}``: the cloth, the grippers and the obstacles (the user-side
        cloth's quads marked), then the plane's tiles and edges.
    """
    scene: Scene = frame["scene"]
    cloth, cloth_rgb, user_side = _cloth(frame, colouring)
    groups = [(cloth, cloth_rgb)]
    for poses, colour in ((frame["user"], USER_GRIPPER_RGB), (frame["robot"], AUTONOMOUS_RGB)):
        tris = _as_quads(box_triangles(poses, scene.gripper_half_extents))
        groups.append((tris, np.tile(colour, (len(tris), 1))))
    groups.append((_as_quads(scene.obstacles), np.tile(OBSTACLE_RGB, (len(scene.obstacles), 1))))
    plane, outline = _plane(scene, *bounds)
    solid = np.concatenate([g[0] for g in groups])
    return {
        "solid": (solid, np.concatenate([g[1] for g in groups])),
        "user_cloth": np.concatenate([user_side, np.zeros(len(solid) - len(cloth), dtype=bool)]),
        "plane": plane,
        "outline": outline,
    }


def shade(quads: FloatArray, rgb: FloatArray, light: FloatArray, ambient: float = 0.45) -> FloatArray:
    """Lambert shading, two-sided: (P, 4, 3) quads and (P, 3) RGB -> (P, 3) RGB.

    ``rgb * (ambient + (1 - ambient) |n . light|)`` with ``n`` the unit normal of the quad (the
    cross product of its diagonals; of the triangle for a quad that repeats a vertex), two-sided
    because a cloth has two sides, both lit.
    """
    normal = np.cross(quads[:, 2] - quads[:, 0], quads[:, 3] - quads[:, 1])
    length = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = normal / np.maximum(length, 1e-300)
    lit = ambient + (1.0 - ambient) * np.abs(normal @ light)
    return np.clip(rgb * lit[:, None], 0.0, 1.0)


def draw_list(
    frame: dict[str, Any],
    camera: Camera,
    bounds: tuple[FloatArray, FloatArray],
    *,
    colouring: str | None = None,
    plane: bool = True,
    overlay: bool = True,
) -> DrawList:
    """The frame seen by ``camera``: shaded polygons, the faint plane and its red outline, back to front.

    Where the camera sees the back of the user-side cloth it is drawn darker
    (:data:`USER_CLOTH_BACK_RGB`).  ``colouring`` as :func:`scene_polygons`; ``plane=False``
    leaves the plane of symmetry out; ``overlay`` draws the grippers again on top
    (:func:`gripper_overlay`), after everything else.
    """
    geo = scene_polygons(frame, bounds, colouring)
    solid, rgb = geo["solid"]
    eye = camera.basis()[0]
    normal = np.cross(solid[:, 2] - solid[:, 0], solid[:, 3] - solid[:, 1])  # towards -y at rest
    back = geo["user_cloth"] & (np.einsum("pi,pi->p", normal, eye - solid.mean(axis=1)) < 0)
    rgb = np.where(back[:, None], np.asarray(USER_CLOTH_BACK_RGB), rgb)
    face_rgba = np.concatenate([shade(solid, rgb, camera.light()), np.ones((len(solid), 1))], axis=1)
    edge_rgba = face_rgba.copy()
    edge_rgba[:, :3] = 0.7 * edge_rgba[:, :3] + 0.3 * 0.45  # the mesh lines: darker on light faces, lighter on dark
    tiles = geo["plane"] if plane else np.zeros((0, 4, 3))
    segs = geo["outline"] if plane else np.zeros((0, 2, 3))
    # a line is a triangle with a repeated vertex, the outline's long edges split so that
    # each piece sorts at its own depth
    lines = _as_quads(_split_segments(segs, 12))
    world = np.concatenate([solid, tiles, lines])
    facecolors = np.concatenate(
        [face_rgba, np.tile(PLANE_RGBA, (len(tiles), 1)), np.zeros((len(lines), 4))],
    )
    edgecolors = np.concatenate(
        [edge_rgba, np.zeros((len(tiles), 4)), np.tile([*PLANE_EDGE_RGB, 1.0], (len(lines), 1))],
    )
    widths = np.concatenate([np.full(len(solid), 0.3), np.zeros(len(tiles)), np.full(len(lines), 1.2)])
    uv, depth = camera.project(world)
    order = np.argsort(-depth.mean(axis=1), kind="stable")
    drawn = DrawList(uv[order], facecolors[order], edgecolors[order], widths[order])
    if not overlay:
        return drawn
    extra = gripper_overlay(frame, camera)
    return DrawList(
        *(np.concatenate([a, b]) for a, b in zip(_fields(drawn), _fields(extra))),
    )


def _fields(d: DrawList) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    return d.polygons, d.facecolors, d.edgecolors, d.linewidths


#: each box face as a quad of :data:`_BOX_CORNERS` (the two triangles of :data:`_BOX_FACES`)
_BOX_QUADS = np.concatenate([_BOX_FACES[0::2], _BOX_FACES[1::2, 2:]], axis=1)
#: fill opacity and outline of the grippers drawn on top
OVERLAY_ALPHA = 0.45
OVERLAY_EDGE_RGBA = (0.05, 0.05, 0.05, 0.9)


def gripper_overlay(frame: dict[str, Any], camera: Camera) -> DrawList:
    """The grippers again, to be drawn over everything: their faces towards the camera, faint, outlined.

    Each box's faces that face the camera (they tile its silhouette without overlap) filled with
    the gripper's colour at :data:`OVERLAY_ALPHA` and edged dark: a gripper in view looks as
    before with a crisp outline, one inside or behind the cloth shows through it.  Far faces
    first, so the fills stack the same way every time.
    """
    scene: Scene = frame["scene"]
    groups = [(frame["user"], USER_GRIPPER_RGB), (frame["robot"], AUTONOMOUS_RGB)]
    poses = np.concatenate([np.asarray(p, dtype=float).reshape(-1, 7) for p, _ in groups])
    rgb = np.concatenate([np.tile(c, (len(np.asarray(p).reshape(-1, 7)), 1)) for p, c in groups])
    local = _BOX_CORNERS * np.asarray(scene.gripper_half_extents, dtype=float)
    corners = np.einsum("gij,vj->gvi", rotation_matrices(poses[:, 3:]), local) + poses[:, None, :3]  # (G, 8, 3)
    quads = corners[:, _BOX_QUADS]  # (G, 6, 4, 3)
    centre = quads.mean(axis=2)  # (G, 6, 3)
    outward = centre - poses[:, None, :3]
    eye = camera.basis()[0]
    front = np.einsum("gfi,gfi->gf", outward, eye - centre) > 0
    world = quads[front]
    colours = np.repeat(rgb, 6, axis=0)[front.ravel()]
    uv, depth = camera.project(world)
    order = np.argsort(-depth.mean(axis=1), kind="stable")
    face = np.concatenate([colours, np.full((len(colours), 1), OVERLAY_ALPHA)], axis=1)
    edge = np.tile(OVERLAY_EDGE_RGBA, (len(colours), 1))
    return DrawList(uv[order], face[order], edge[order], np.full(len(colours), 0.5))


def _split_segments(segments: FloatArray, pieces: int) -> FloatArray:
    """(L, 2, 3) segments -> (L * pieces, 3, 3) degenerate triangles ``(a, b, b)`` along them."""
    s = np.linspace(0.0, 1.0, pieces + 1)[None, :, None]
    a, b = segments[:, :1], segments[:, 1:]
    points = a + s * (b - a)  # (L, pieces + 1, 3)
    start, end = points[:, :-1], points[:, 1:]
    return np.stack([start, end, end], axis=2).reshape(-1, 3, 3)
