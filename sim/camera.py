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

DEFAULT_EPS: float = 1e-6
"""A triangle hides a node when hit at a fraction ``t`` of the ray in ``(eps, 1 - eps)``."""

_BARY_TOL = 1e-9  # inclusive barycentric bounds: edges and vertices belong to the triangle
_PARALLEL = 1e-12  # |sin| of the ray-plane angle below which a ray counts as lying in the plane
_PAIR_BLOCK = 8192  # (ray, triangle) pairs evaluated at once (larger temporaries are slower: malloc -> mmap)
_RAYS_PER_CELL = 1.0  # target rays per bucket cell of the projected grid
_MAX_CELLS = 512  # cells per side of the projected grid, at most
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
    pts = _points("rest_points", rest_points)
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


def ray_triangle_hits(
    origins: Any, ends: Any, triangles: Any, exclude: Any = None, *, eps: float = DEFAULT_EPS
) -> BoolArray:
    """Which segments ``origin -> end`` cross a triangle strictly between their ends (Möller–Trumbore).

    Ray r is the segment ``o_r + t (end_r - o_r)``, ``t`` in ``(eps, 1 - eps)`` (a fraction of its
    length).  A triangle's edges and vertices belong to it; a ray in a triangle's plane misses it.
    With one shared origin the (ray, triangle) pairs are culled by projecting onto a plane facing
    the rays and bucketing (the module docstring); with one origin per ray they are culled by the
    bounding box of each block of 64 consecutive rays (group rays that are close together).

    Args:
        origins: (3,) one origin for all rays, or (R, 3) one per ray, m.
        ends: (R, 3) the rays' end points, m.
        triangles: (T, 3, 3) triangle ``k``'s vertices ``triangles[k, 0..2]``, m.
        exclude: triangles each ray ignores: None; an int array (R, k) of triangle indices,
            padded with -1; or a bool mask (R, T), True where ray r ignores triangle t.
        eps: the fraction of the ray at each end where hits do not count, in ``[0, 0.5)``.

    Returns:
        (R,) bool, True where the ray hits at least one triangle it does not exclude.

    Raises:
        InvalidInputError: arrays of the wrong shape, non-finite values, an exclusion of the
            wrong shape or with indices out of range, or an ``eps`` outside ``[0, 0.5)``.
    """
    end = _points("ends", ends)
    r_count = len(end)
    shared = np.shape(origins) == (3,)
    org = _as_float("origins", origins, (3,) if shared else (r_count, 3))
    tri = _as_float("triangles", triangles, (None, 3, 3))
    if not (np.isfinite(eps) and 0.0 <= eps < 0.5):
        raise InvalidInputError("eps", "a fraction in [0, 0.5)", repr(eps))
    ex = _exclusion(exclude, r_count, len(tri))
    if r_count == 0 or len(tri) == 0:
        return np.zeros(r_count, dtype=bool)
    ray_idx, tri_idx = _projected_pairs(org, end, tri) if shared else _block_pairs(org, end, tri)
    hits = np.zeros(r_count, dtype=bool)
    for lo in range(0, len(ray_idx), _PAIR_BLOCK):
        ri, ti = ray_idx[lo : lo + _PAIR_BLOCK], tri_idx[lo : lo + _PAIR_BLOCK]
        if ex is not None:  # first: for a cloth most candidates are a node's own triangles
            keep = ~_excluded(ex, ri, ti)
            ri, ti = ri[keep], ti[keep]
        hit = _moller_trumbore(org[None, :] if shared else org[ri], end[ri], tri[ti], eps)
        hits[ri[hit]] = True
    return hits


def _moller_trumbore(o: FloatArray, e: FloatArray, tri: FloatArray, eps: float) -> BoolArray:
    """(P,) hit of pair p: segment ``o[p] -> e[p]`` (o may broadcast) against triangle ``tri[p]`` (P, 3, 3)."""
    # component by component: np.cross and einsum on (P, 3) arrays cost several times more
    ox, oy, oz = np.broadcast_to(o, e.shape).T
    dx, dy, dz = (e - o).T
    v0x, v0y, v0z = tri[:, 0].T
    ax, ay, az = (tri[:, 1] - tri[:, 0]).T  # edge 1
    bx, by, bz = (tri[:, 2] - tri[:, 0]).T  # edge 2
    px, py, pz = dy * bz - dz * by, dz * bx - dx * bz, dx * by - dy * bx  # d x edge 2
    det = ax * px + ay * py + az * pz
    # det = -d . (edge1 x edge2) = |d| |n| sin(angle between the ray and the plane)
    nx, ny, nz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx
    scale2 = (dx * dx + dy * dy + dz * dz) * (nx * nx + ny * ny + nz * nz)
    ok = det * det > (_PARALLEL * _PARALLEL) * scale2
    inv = np.divide(1.0, det, out=np.zeros_like(det), where=ok)
    tx, ty, tz = ox - v0x, oy - v0y, oz - v0z
    u = (tx * px + ty * py + tz * pz) * inv
    qx, qy, qz = ty * az - tz * ay, tz * ax - tx * az, tx * ay - ty * ax  # (o - v0) x edge 1
    v = (dx * qx + dy * qy + dz * qz) * inv
    t = (bx * qx + by * qy + bz * qz) * inv
    return ok & (u >= -_BARY_TOL) & (v >= -_BARY_TOL) & (u + v <= 1.0 + _BARY_TOL) & (t > eps) & (t < 1.0 - eps)


def _projected_pairs(o: FloatArray, ends: FloatArray, tri: FloatArray) -> tuple[IntArray, IntArray]:
    """Candidate (ray, triangle) pairs for rays from one origin: bucketing on a plane facing the rays."""
    rel = ends - o
    length = np.sqrt(np.einsum("ij,ij->i", rel, rel))
    unit = np.divide(rel, length[:, None], out=np.zeros_like(rel), where=length[:, None] > 0)
    axis = unit.sum(axis=0)
    norm = np.linalg.norm(axis)
    r_all, t_all = np.arange(len(ends)), np.arange(len(tri))
    if norm < 1e-9:  # rays all round: no plane faces them all
        return _dense(r_all, t_all)
    w = axis / norm
    helper = np.array([1.0, 0.0, 0.0]) if abs(w[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    a_dir = np.cross(w, helper)
    a_dir /= np.linalg.norm(a_dir)
    b_dir = np.cross(w, a_dir)
    frame = np.stack([a_dir, b_dir, w])  # rows: the plane's two axes, then the normal
    # a ray, or every vertex of a triangle, is projectable when well in front of the origin: within
    # 87 degrees of the axis (cos > 0.05)
    ray_a, ray_b, ray_w = frame @ rel.T
    ray_ok = ray_w > 0.05 * length
    tri_ok = np.ones(len(tri), dtype=bool)
    tri_uv = []
    for k in range(3):  # the three vertices, (3, T) each
        vk = tri[:, k] - o
        pa, pb, pw = frame @ vk.T
        tri_ok &= pw > 0.05 * np.sqrt(np.einsum("ij,ij->i", vk, vk))
        tri_uv.append((pa, pb, pw))
    bad_rays, bad_tris = np.flatnonzero(~ray_ok), np.flatnonzero(~tri_ok)
    good_rays, good_tris = np.flatnonzero(ray_ok), np.flatnonzero(tri_ok)
    parts = [_dense(bad_rays, t_all), _dense(good_rays, bad_tris)]
    if len(good_rays) and len(good_tris):
        pw = ray_w[good_rays]
        u, v = ray_a[good_rays] / pw, ray_b[good_rays] / pw
        tu = [pa[good_tris] / pw_[good_tris] for pa, _, pw_ in tri_uv]
        tv = [pb[good_tris] / pw_[good_tris] for _, pb, pw_ in tri_uv]
        box = (np.minimum.reduce(tu), np.maximum.reduce(tu), np.minimum.reduce(tv), np.maximum.reduce(tv))
        rays, tris = _bucket_pairs(u, v, box)
        parts.append((good_rays[rays], good_tris[tris]))
    ray_idx = np.concatenate([pr[0] for pr in parts])
    tri_idx = np.concatenate([pr[1] for pr in parts])
    return ray_idx, tri_idx


def _bucket_pairs(
    u: FloatArray, v: FloatArray, box: tuple[FloatArray, FloatArray, FloatArray, FloatArray]
) -> tuple[IntArray, IntArray]:
    """(point, box) index pairs of points ``(u, v)`` (R,) each inside boxes ``(u_lo, u_hi, v_lo, v_hi)`` (T,) each.

    Points are bucketed into a grid of about :data:`_RAYS_PER_CELL` per cell over their bounding
    box; each box is listed in the cells it overlaps and paired with their points.
    """
    u_lo, u_hi, v_lo, v_hi = box
    pad = 1e-7 * np.maximum(u_hi - u_lo, v_hi - v_lo) + 1e-15  # a point on a box's edge stays in
    u_lo, u_hi, v_lo, v_hi = u_lo - pad, u_hi + pad, v_lo - pad, v_hi + pad
    u0, u1, v0, v1 = u.min(), u.max(), v.min(), v.max()
    side = int(np.clip(np.ceil(np.sqrt(len(u) / _RAYS_PER_CELL)), 1, _MAX_CELLS))
    su, sv = side / max(u1 - u0, 1e-12), side / max(v1 - v0, 1e-12)  # cells per unit
    # the points' cells, sorted
    pcell = np.minimum(((v - v0) * sv).astype(np.intp), side - 1) * side
    pcell += np.minimum(((u - u0) * su).astype(np.intp), side - 1)
    order = np.argsort(pcell, kind="stable")
    counts = np.bincount(pcell, minlength=side * side)
    first = np.cumsum(counts) - counts
    # the cells each box overlaps (boxes beside every point are dropped)
    kept = np.flatnonzero((u_hi >= u0) & (u_lo <= u1) & (v_hi >= v0) & (v_lo <= v1))
    i0 = np.clip(np.floor((u_lo[kept] - u0) * su).astype(np.intp), 0, side - 1)
    i1 = np.clip(np.floor((u_hi[kept] - u0) * su).astype(np.intp), 0, side - 1)
    j0 = np.clip(np.floor((v_lo[kept] - v0) * sv).astype(np.intp), 0, side - 1)
    j1 = np.clip(np.floor((v_hi[kept] - v0) * sv).astype(np.intp), 0, side - 1)
    nx = i1 - i0 + 1
    per_box = nx * (j1 - j0 + 1)
    owner = np.repeat(np.arange(len(kept)), per_box)
    dj, di = np.divmod(np.arange(len(owner)) - np.repeat(np.cumsum(per_box) - per_box, per_box), nx[owner])
    bcell = (j0[owner] + dj) * side + i0[owner] + di
    per_cell = counts[bcell]
    full = per_cell > 0
    owner, bcell, per_cell = owner[full], bcell[full], per_cell[full]
    # each (box, cell) with the points of that cell
    pair_box = kept[np.repeat(owner, per_cell)]
    offset = np.repeat(first[bcell] - (np.cumsum(per_cell) - per_cell), per_cell)
    pair_point = order[np.arange(len(pair_box)) + offset]
    pu, pv = u[pair_point], v[pair_point]
    inside = (pu >= u_lo[pair_box]) & (pu <= u_hi[pair_box]) & (pv >= v_lo[pair_box]) & (pv <= v_hi[pair_box])
    return pair_point[inside], pair_box[inside]


def _block_pairs(o: FloatArray, ends: FloatArray, tri: FloatArray, block: int = 64) -> tuple[IntArray, IntArray]:
    """Candidate pairs for rays with their own origins: triangles meeting each ray block's bounding box."""
    seg_lo, seg_hi = np.minimum(o, ends), np.maximum(o, ends)
    tri_lo, tri_hi = tri.min(axis=1), tri.max(axis=1)
    rays, tris = [], []
    for b in range(0, len(ends), block):
        lo, hi = seg_lo[b : b + block].min(axis=0), seg_hi[b : b + block].max(axis=0)
        near = np.flatnonzero(np.all((tri_hi >= lo) & (tri_lo <= hi), axis=1))
        r, t = _dense(np.arange(b, min(b + block, len(ends))), near)
        rays.append(r)
        tris.append(t)
    return np.concatenate(rays), np.concatenate(tris)


def _dense(rays: IntArray, tris: IntArray) -> tuple[IntArray, IntArray]:
    """Every pair of ``rays`` and ``tris``."""
    return np.repeat(rays, len(tris)).astype(np.intp), np.tile(tris, len(rays)).astype(np.intp)


def _exclusion(exclude: Any, r_count: int, t_count: int) -> tuple[str, Any] | None:
    if exclude is None:
        return None
    ex = np.asarray(exclude)
    if ex.dtype == bool:
        if ex.shape != (r_count, t_count):
            raise InvalidInputError("exclude", f"a bool mask of shape ({r_count}, {t_count})", f"shape {ex.shape}")
        return ("mask", ex)
    if ex.ndim != 2 or len(ex) != r_count or not np.issubdtype(ex.dtype, np.integer):
        raise InvalidInputError("exclude", f"an int array ({r_count}, k) of triangle indices", _describe(ex))
    if ex.size and (ex.min() < -1 or ex.max() >= t_count):
        raise InvalidInputError("exclude", f"triangle indices in [0, {t_count}) or -1", f"{ex.min()} to {ex.max()}")
    return ("index", ex.astype(np.intp))


def _excluded(ex: tuple[str, Any], rays: IntArray, tris: IntArray) -> BoolArray:
    kind, arr = ex
    if kind == "mask":
        return arr[rays, tris]
    return np.any(arr[rays] == tris[:, None], axis=1)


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
    pts = _points("points", points)
    tri = np.asarray(faces)
    if tri.ndim != 2 or tri.shape[1:] != (3,) or (tri.size and not np.issubdtype(tri.dtype, np.integer)):
        raise InvalidInputError("faces", "an int array (F, 3) of vertex indices", _describe(tri))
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
    pts = _as_float("points", points, (None, 3), finite=False)
    seen = np.asarray(visible)
    if seen.shape != (len(pts),) or seen.dtype != bool:
        raise InvalidInputError("visible", f"a bool array of shape ({len(pts)},)", _describe(seen))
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


def _describe(arr: Any) -> str:
    a = np.asarray(arr)
    return f"array of shape {a.shape} and dtype {a.dtype}"


def _as_float(name: str, value: Any, shape: tuple[int | None, ...], *, finite: bool = True) -> FloatArray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidInputError(name, "a numeric array", type(value).__name__) from None
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        text = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise InvalidInputError(name, f"an array of shape {text}", f"shape {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        raise InvalidInputError(name, "finite values", f"{int(np.sum(~np.isfinite(arr)))} NaN or infinite entries")
    return arr


def _points(name: str, value: Any) -> FloatArray:
    return _as_float(name, value, (None, 3))
