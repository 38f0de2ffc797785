"""Ray-triangle tests in numpy: which rays from a point hit a triangle mesh before their ends.

Möller–Trumbore on (ray, triangle) pairs, with the pairs culled first when all rays share their
origin (a central projection onto a plane facing the rays, bucketed in a grid); the conventions
(edges and vertices belong to a triangle, a ray in a triangle's plane does not hit it) and the
measured speed are in :mod:`dr_qp_sim.camera`, which uses it for the cloth's self-occlusion.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from dr_qp.errors import InvalidInputError

__all__ = ["ray_triangle_hits", "as_float", "as_points", "describe", "DEFAULT_EPS"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]
BoolArray = NDArray[np.bool_]

DEFAULT_EPS: float = 1e-6
"""A triangle hides a node when hit at a fraction ``t`` of the ray in ``(eps, 1 - eps)``."""

_BARY_TOL = 1e-9  # inclusive barycentric bounds: edges and vertices belong to the triangle
_PARALLEL = 1e-12  # |sin| of the ray-plane angle below which a ray counts as lying in the plane
_PAIR_BLOCK = 8192  # (ray, triangle) pairs evaluated at once (larger temporaries are slower: malloc -> mmap)
_RAYS_PER_CELL = 1.0  # target rays per bucket cell of the projected grid
_MAX_CELLS = 512  # cells per side of the projected grid, at most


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
    end = as_points("ends", ends)
    r_count = len(end)
    shared = np.shape(origins) == (3,)
    org = as_float("origins", origins, (3,) if shared else (r_count, 3))
    tri = as_float("triangles", triangles, (None, 3, 3))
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
        raise InvalidInputError("exclude", f"an int array ({r_count}, k) of triangle indices", describe(ex))
    if ex.size and (ex.min() < -1 or ex.max() >= t_count):
        raise InvalidInputError("exclude", f"triangle indices in [0, {t_count}) or -1", f"{ex.min()} to {ex.max()}")
    return ("index", ex.astype(np.intp))


def _excluded(ex: tuple[str, Any], rays: IntArray, tris: IntArray) -> BoolArray:
    kind, arr = ex
    if kind == "mask":
        return arr[rays, tris]
    return np.any(arr[rays] == tris[:, None], axis=1)


def describe(arr: Any) -> str:
    """Shape and dtype of an array, for an error message."""
    a = np.asarray(arr)
    return f"array of shape {a.shape} and dtype {a.dtype}"


def as_float(name: str, value: Any, shape: tuple[int | None, ...], *, finite: bool = True) -> FloatArray:
    """A float array of ``shape`` (None: any length), or ``InvalidInputError`` naming ``name``."""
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


def as_points(name: str, value: Any) -> FloatArray:
    """A finite (K, 3) float array, or ``InvalidInputError`` naming ``name``."""
    return as_float(name, value, (None, 3))
