"""A self-occlusion camera: which cloth nodes a fixed camera sees, by casting a ray to each node.

pybullet 3.2.7 cannot answer this alone: ``rayTestBatch`` and ``getCameraImage`` do not see soft
bodies (a ray through the cloth hits only the rigid bodies behind it; the cloth is absent from the
segmentation mask).  So :func:`visible_nodes` casts one ray from the camera to every node and runs
two tests on it:

1. Rigid bodies (grippers, obstacles), with ``p.rayTestBatch`` (in batches of at most
   ``p.MAX_RAY_INTERSECTION_BATCH_SIZE`` rays).  A node is hidden when a rigid body is hit
   before it, except by the body that contains it (see "Held nodes" below).  Bodies listed in
   ``ignore_bodies`` are looked through: the nearest hit that is not ignored counts, so an
   ignored body does not hide, nor unhide, what is behind it.
2. The cloth's own triangles, with a vectorised Möller–Trumbore test in numpy
   (:func:`ray_triangle_hits`): a node is hidden when a triangle that does not have the node as
   a vertex is hit strictly between the camera and the node, at a fraction ``t`` of the ray in
   ``(eps, 1 - eps)``.  (A node's own triangles could only be hit at the node itself, t = 1;
   leaving them out by index makes that exact, whatever ``eps``.  ``eps`` keeps a node that
   touches another part of the cloth, e.g. two corners brought together, from hiding behind
   it: 1e-6 of a 1 m ray is 1 micrometre.)

Held nodes.  A grasped node sits inside its gripper's box (at its centre: 5 mm behind the face of
a 15 x 15 x 5 mm gripper that faces the cloth's normal), so a ray to it always enters the box
first.  The rule: every ray ends ``margin`` (2 mm) short of its node, so that a node on (or
within 2 mm under) a body's surface facing the camera is seen; and a body that *contains* the
node does not hide it: a node inside a gripper is seen when the first body its ray meets is that
gripper (the ray reaches the jaws that hold it), and hidden when anything else, rigid or cloth,
is in front.  A node outside a body and behind it (a node 1 mm behind a gripper's far face, a
second cloth layer behind the jaws) is hidden.  Containment is tested with a second ray cast
back towards the node from where the line leaves the body's bounding box: it hits the body's far
side only if the node is inside.  This is exact for convex bodies (boxes, spheres: the grippers
and obstacles of this harness); for a concave body a node in one of its pockets may count as
inside.  (The simpler rule, the 2 mm margin alone, would hide every held node: they sit 5 mm
deep.)

Geometry conventions.  A ray that lies in a triangle's plane does not hit it (the test divides by
the sine of the angle between them): a zero-thickness cloth seen exactly edge-on hides nothing.
Triangle edges and vertices count as the triangle (barycentric bounds are inclusive, with a
relative tolerance of 1e-9), so a ray through an edge shared by two triangles hits both and no ray
slips between neighbours.

Speed.  All rays start at the camera, so :func:`ray_triangle_hits` with one shared origin
projects the nodes and the triangles onto a plane facing the rays (a central projection: a ray
hits a triangle in front of the origin only if its end projects inside the triangle's shadow),
buckets the projected triangles' bounding boxes into a grid of about one ray per cell, and runs
Möller–Trumbore only on the (ray, triangle) pairs that share a cell (about 9 per ray on a grid
cloth, whose nodes sit on triangle corners; a node's own triangles are dropped before the test);
triangles that reach behind the origin, and rays more than 87 degrees off the rays' mean
direction, are tested against everything.  Measured on a 2-core machine shared with three other
jobs (load 4), numpy 2.4, pybullet 3.2.7, milliseconds per call as best / median of 30 over two
runs; the cloth hanging flat or folded in half (two layers 1 cm apart), camera
:func:`default_camera`; the rigid test with the four corner grippers and a ball in the world:

    =======  =========  =================  =================  =============  ===============
    nodes    triangles  cloth, flat        cloth, folded      rigid bodies   both, folded
    =======  =========  =================  =================  =============  ===============
    25 x 25  1152       1.0-1.6 / 1.2-1.8  1.2-1.6 / 1.3-1.9  0.6 / 0.6-1.0  1.9-2.2 / 2.2-6
    45 x 45  3872       2.7-3.6 / 3.3-8    3.7 / 5-11         1.9 / 2.3-6.5  5.9-6.1 / 6-20
    =======  =========  =================  =================  =============  ===============

Brute force (every ray against every triangle, broadcast in blocks of 16 rays) took 37 ms and
400 ms.  With ``ignore_bodies`` the rigid test lists every hit along each ray (about twice the
time: 1.0 and 3.6 to 3.9 ms).  Everything is in world coordinates and metres.

NaN rows are the convention for "not seen this tick" (:mod:`dr_qp.sensing` takes rows all NaN as
unseen points): :func:`occlude` blanks the rows that :func:`visible_nodes` found hidden.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dr_qp.errors import InvalidInputError

from .raycast import DEFAULT_EPS, as_float, as_points, describe, ray_triangle_hits

__all__ = [
    "CameraModel",
    "default_camera",
    "ray_triangle_hits",
    "visible_nodes",
    "occlude",
    "DEFAULT_MARGIN",
    "DEFAULT_EPS",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

DEFAULT_MARGIN: float = 0.002
"""How much shorter than the camera-node distance each rigid-body ray is, m (see "Held nodes")."""

_REVERSE_STEP = 1e-3  # m beyond a body's bounding box where the containment ray starts
_SURFACE = 1e-5  # m: a node this close to a body's surface counts as inside it
_MAX_HITS = 64  # hits listed along one ray, at most, when some bodies are ignored


@dataclass(frozen=True)
class CameraModel:
    """A fixed camera: where it is and what it looks at.

    Visibility is purely ray-based (:func:`visible_nodes`): every node in any direction is a
    candidate, there is no field of view or image size.  ``target`` sets the view direction for
    a later field of view and for :attr:`forward`.

    Attributes:
        position: (3,) the camera's optical centre, m (stored as a tuple of floats).
        target: (3,) the point it looks at, m; different from ``position``.

    Raises:
        InvalidInputError: a position or target that is not 3 finite numbers, or a target at
            the position.
    """

    position: tuple[float, float, float]
    target: tuple[float, float, float]

    def __post_init__(self) -> None:
        for name in ("position", "target"):
            value = getattr(self, name)
            try:
                arr = np.asarray(value, dtype=np.float64)
            except (TypeError, ValueError):
                raise InvalidInputError(name, "3 finite numbers (m)", repr(value)) from None
            if arr.shape != (3,) or not np.all(np.isfinite(arr)):
                raise InvalidInputError(name, "3 finite numbers (m)", repr(value))
            object.__setattr__(self, name, tuple(float(x) for x in arr))
        if np.linalg.norm(np.subtract(self.target, self.position)) < 1e-9:
            raise InvalidInputError("target", "a point away from the camera position", repr(self.target))

    @property
    def forward(self) -> FloatArray:
        """(3,) unit vector from ``position`` towards ``target``."""
        d = np.subtract(self.target, self.position)
        return d / np.linalg.norm(d)


def default_camera(rest_points: Any, distance: float = 1.0, height: float = 0.2) -> CameraModel:
    """A camera ``distance`` in front of the cloth's centre and ``height`` above it, looking at the centre.

    "In front" is +y.  The cloth hangs in the x-z plane (:func:`dr_qp_sim.cloth.grid_points`);
    the user stands on +y: their fold carries the bottom-left corner up along a curve that bulges
    towards +y (:mod:`dr_qp_sim.user`: "the cloth folds towards the viewer"), while the autonomous
    grippers, done, leave towards -y, "back, away from the cloth" (:mod:`dr_qp_sim.experiment`).
    The browser view (:func:`dr_qp_sim.web.fold_camera`) looks from +y as well.  From there the
    layer the user folds up is in front and hides the cloth behind it, the occlusion a camera by
    the user would suffer.  A little above (0.2 m at 1 m, 11 degrees down), as a camera at head
    height looks at a cloth held at chest height; still below the top edge (0.95 m for the 1 m top
    of the rest cloth), so the top corners' grippers are seen face on.

    Args:
        rest_points: (N, 3) the cloth's rest positions, m; the camera aims at the centre of their
            bounding box.
        distance: how far in front (+y) of that centre, m; positive.
        height: how far above it (+z), m.

    Returns:
        The camera at ``centre + (0, distance, height)`` looking at ``centre``.

    Raises:
        InvalidInputError: rest points that are not a non-empty finite (N, 3) array, or a
            non-positive distance.
    """
    pts = as_points("rest_points", rest_points)
    if len(pts) == 0:
        raise InvalidInputError("rest_points", "at least one point", "an empty array")
    if not (np.isfinite(distance) and distance > 0):
        raise InvalidInputError("distance", "a positive distance (m)", repr(distance))
    if not np.isfinite(height):
        raise InvalidInputError("height", "a finite height (m)", repr(height))
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    position = centre + np.array([0.0, float(distance), float(height)])
    return CameraModel(tuple(position), tuple(centre))


# --------------------------------------------------------------------------- ray-triangle test


def _incident_faces(faces: IntArray, n_nodes: int) -> IntArray:
    """(N, k) the faces that have node i as a vertex, padded with -1."""
    vertex = faces.ravel()
    face = np.repeat(np.arange(len(faces)), 3)
    order = np.argsort(vertex, kind="stable")
    counts = np.bincount(vertex, minlength=n_nodes)
    width = max(int(counts.max()) if len(counts) else 0, 1)
    slot = np.arange(len(vertex)) - np.repeat(np.cumsum(counts) - counts, counts)
    table = np.full((n_nodes, width), -1, dtype=np.intp)
    table[vertex[order], slot] = face[order]
    return table


# --------------------------------------------------------------------------- visibility


def visible_nodes(
    points: Any,
    faces: Any,
    camera: CameraModel,
    client: int | None = None,
    ignore_bodies: Iterable[int] = (),
    *,
    margin: float = DEFAULT_MARGIN,
    eps: float = DEFAULT_EPS,
) -> BoolArray:
    """Which cloth nodes the camera sees: no rigid body and no cloth triangle in front of them.

    Args:
        points: (N, 3) the cloth's current node positions, m (node i is grid index i).
        faces: (F, 3) int triangles of the cloth, vertex indices into ``points``
            (:func:`dr_qp_sim.cloth.grid_faces`).
        camera: where the rays start (:attr:`CameraModel.position`).
        client: pybullet client id for the rigid-body test; None skips it (pure numpy, no
            pybullet needed).
        ignore_bodies: pybullet body ids the rays pass through (e.g. a ground plane; nothing is
            ignored by default).
        margin: each rigid-body ray stops this far short of its node, m (the module docstring,
            "Held nodes").
        eps: cloth triangles hide a node when hit at a fraction of the ray in ``(eps, 1 - eps)``.

    Returns:
        (N,) bool, True where node i is seen.

    Raises:
        InvalidInputError: points that are not a finite (N, 3) array, faces that are not (F, 3)
            indices into them, or a negative margin.
    """
    pts = as_points("points", points)
    tri = np.asarray(faces)
    if tri.ndim != 2 or tri.shape[1:] != (3,) or (tri.size and not np.issubdtype(tri.dtype, np.integer)):
        raise InvalidInputError("faces", "an int array (F, 3) of vertex indices", describe(tri))
    tri = tri.astype(np.intp)
    if tri.size and (tri.min() < 0 or tri.max() >= len(pts)):
        raise InvalidInputError("faces", f"vertex indices in [0, {len(pts)})", f"{tri.min()} to {tri.max()}")
    if not (np.isfinite(margin) and margin >= 0):
        raise InvalidInputError("margin", "a non-negative distance (m)", repr(margin))
    if not isinstance(camera, CameraModel):
        raise InvalidInputError("camera", "a CameraModel", type(camera).__name__)
    eye = np.asarray(camera.position)
    visible = ~ray_triangle_hits(eye, pts, pts[tri], _incident_faces(tri, len(pts)), eps=eps)
    if client is not None and len(pts):
        visible &= ~_rigid_hidden(client, eye, pts, frozenset(int(b) for b in ignore_bodies), margin)
    return visible


def occlude(points: Any, visible: Any) -> FloatArray:
    """A copy of ``points`` with NaN rows where the node is not seen.

    Args:
        points: (N, 3) node positions, m.
        visible: (N,) bool, True where seen (:func:`visible_nodes`).

    Returns:
        (N, 3) float64: ``points`` where ``visible``, NaN elsewhere.

    Raises:
        InvalidInputError: points that are not (N, 3), or ``visible`` that is not (N,) bool.
    """
    pts = as_float("points", points, (None, 3), finite=False)
    seen = np.asarray(visible)
    if seen.shape != (len(pts),) or seen.dtype != bool:
        raise InvalidInputError("visible", f"a bool array of shape ({len(pts)},)", describe(seen))
    out = pts.copy()
    out[~seen] = np.nan
    return out


# --------------------------------------------------------------------------- pybullet rays


def _rigid_hidden(client: int, eye: FloatArray, pts: FloatArray, ignore: frozenset[int], margin: float) -> BoolArray:
    """(N,) True where a rigid body, other than one containing the node, is hit before the node."""
    import pybullet as p  # here: the cloth test works without pybullet

    rel = pts - eye
    dist = np.linalg.norm(rel, axis=1)
    cast = np.flatnonzero(dist > margin)
    hidden = np.zeros(len(pts), dtype=bool)
    if len(cast) == 0:
        return hidden
    unit = rel[cast] / dist[cast, None]
    stop = pts[cast] - margin * unit
    body, link = _first_hits(client, np.broadcast_to(eye, stop.shape), stop, ignore)
    blocked = np.flatnonzero(body >= 0)
    if len(blocked) == 0:
        return hidden
    # containment: cast back towards the node from beyond the blocking body's bounding box
    inside = np.zeros(len(blocked), dtype=bool)
    starts = np.empty((len(blocked), 3))
    for b, lk in {(int(b), int(lk)) for b, lk in zip(body[blocked], link[blocked])}:
        sel = np.flatnonzero((body[blocked] == b) & (link[blocked] == lk))
        lo, hi = (np.asarray(c, dtype=np.float64) for c in p.getAABB(b, lk, physicsClientId=client))
        q, d = pts[cast[blocked[sel]]], unit[blocked[sel]]
        in_box = np.all((q >= lo - 1e-9) & (q <= hi + 1e-9), axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            exit_t = np.where(np.abs(d) > 1e-12, np.maximum((lo - q) / d, (hi - q) / d), np.inf).min(axis=1)
        exit_t = np.minimum(exit_t, 10.0)  # a plane's box is huge
        inside[sel] = in_box
        starts[sel] = q + (exit_t + _REVERSE_STEP)[:, None] * d
    check = np.flatnonzero(inside)
    contained = np.zeros(len(blocked), dtype=bool)
    if len(check):
        # to just past the node (towards the camera): a node on the body's far surface is inside
        stops = pts[cast[blocked[check]]] - _SURFACE * unit[blocked[check]]
        back_body, back_link = _first_hits(client, starts[check], stops, ignore)
        contained[check] = (back_body == body[blocked[check]]) & (back_link == link[blocked[check]])
    hidden[cast[blocked[~contained]]] = True
    return hidden


def _first_hits(
    client: int, starts: FloatArray, stops: FloatArray, ignore: frozenset[int]
) -> tuple[IntArray, IntArray]:
    """Body id and link index (-1, -1 for none) of each segment's nearest hit that is not in ``ignore``.

    Without ignored bodies one ``rayTestBatch`` (the nearest hit).  With them, pybullet's hits
    are listed one by one (``reportHitNumber`` k = 0, 1, ..., which come in no particular order)
    until none is left, and the nearest one not ignored is kept.  (Casting again from just past
    an ignored hit does not work: a ray that starts within a box's collision margin hits it at
    fraction 0.)
    """
    count = len(stops)
    if not ignore:
        body, link, _ = _cast(client, starts, stops)
        return body, link
    body = np.full(count, -1, dtype=np.intp)
    link = np.full(count, -1, dtype=np.intp)
    nearest = np.full(count, np.inf)
    ignored = np.array(sorted(ignore), dtype=np.intp)
    for k in range(_MAX_HITS):
        hit_body, hit_link, fraction = _cast(client, starts, stops, reportHitNumber=k)
        if np.all(hit_body < 0):
            break
        better = (hit_body >= 0) & ~np.isin(hit_body, ignored) & (fraction < nearest)
        body[better], link[better], nearest[better] = hit_body[better], hit_link[better], fraction[better]
    return body, link


def _cast(client: int, starts: FloatArray, stops: FloatArray, **options: Any) -> tuple[IntArray, IntArray, FloatArray]:
    """``p.rayTestBatch`` in batches of at most ``p.MAX_RAY_INTERSECTION_BATCH_SIZE``: body, link, fraction (R,)."""
    import pybullet as p

    batch = int(getattr(p, "MAX_RAY_INTERSECTION_BATCH_SIZE", 16384))
    results: list[Any] = []
    for lo in range(0, len(stops), batch):
        begin, end = starts[lo : lo + batch].tolist(), stops[lo : lo + batch].tolist()
        results += p.rayTestBatch(begin, end, physicsClientId=client, **options)
    body = np.array([r[0] for r in results], dtype=np.intp)
    link = np.array([r[1] for r in results], dtype=np.intp)
    fraction = np.array([r[2] for r in results], dtype=np.float64)
    return body, link, fraction


# --------------------------------------------------------------------------- input checks
