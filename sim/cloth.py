"""The hanging square cloth: grid, mirror-symmetric triangulation, pybullet mass-spring body.

Geometry (fixed; other code depends on it).  A square of side ``L`` hangs vertically in the
x-z plane (y = 0 at rest) with its top edge at ``z = top``; ``n x n`` nodes, spacing
``s = L / (n - 1)``.  Node ``i = row * n + col``; row 0 is the top row, col 0 is at
``x = -L/2`` (the user's side), so node i rests at ``(-L/2 + col s, 0, top - row s)``.  The
plane of symmetry is ``x = 0``; the autonomous side is ``x > 0``.  Corners: top-left 0,
top-right ``n-1``, bottom-left ``(n-1) n``, bottom-right ``n^2 - 1``.

Triangulation.  Each grid square is split by one diagonal, and the diagonal's direction flips
at the plane x = 0, so the mesh is the mirror image of itself (``col -> n-1-col``).  For an
even ``n`` the middle column of squares is its own mirror image and no single diagonal is
symmetric: those squares alternate direction row by row (nearly symmetric); use an odd ``n``.
Measured settled asymmetry (mean distance between node (r, c) and the mirror image of node
(r, n-1-c), as a fraction of the side, 3 s after release; hung from two or four corners):

    =====  ================  =========================
    n      mirrored (this)   all diagonals one way
    =====  ================  =========================
    15     < 1e-9            0.15 % (4 corners), 0.7 % (2 corners)
    25     < 1e-9            0.5 % (4 corners), 1.0 % (2 corners)
    45     0.17 % (4)        (not measured)
    =====  ================  =========================

(An earlier prototype with other settings measured 3.3 % one way and 0.3 to 0.7 % mirrored.)

Simulation settings (pybullet 3.2.7 mass-spring cloth, measured on a 2-core machine).

* Springs: every mesh edge is a spring of ``springElasticStiffness`` k (N/m, per link).  In a
  square grid this is a membrane whose tension per unit width per unit strain is about k N/m
  whatever the resolution, so the material does not change with ``n`` and k is kept constant
  in ``n``: ``DEFAULT_ELASTIC_STIFFNESS = 300``.  What grows with ``n`` is the strain at a point
  load: a corner held by one node carries a quarter of the weight through two or three links,
  and that strain grows roughly like ``(n - 1) / k``.  Grasping all nodes within a physical
  radius (the reference grasps 1.5 to 3 cm; :func:`default_grasp_radius`, 2.5 cm) spreads the
  load over a patch of fixed size.
* Damping: ``springDampingStiffness = 0.1`` N s/m per link with
  ``springDampingAllDirections=1`` (damps the full relative velocity of linked nodes, not only
  along the link; implicit, so it does not limit the step).  With damping along the links only,
  a hanging cloth never settles (a slow in-plane mode still swings at 0.3 m/s after 3 s); with
  all directions it settles in about 0.6 s.  More damping costs time (the implicit solve
  iterates longer: damping 1.0 doubled the step time at n = 25).
* Bending springs off (``springBendingStiffness = 0``): cloth folds freely, and in a folding
  test (k = 200, n = 15) bending 5 to 20 N/m raised the largest transient stretch from 11 % to
  29 %.
* Stability: elastic forces are explicit, so the internal step ``h = dt / substeps`` must keep
  ``(k + k_bend) h^2 / m_node`` below about 1 (measured at n = 15 while hanging and folding:
  stable at 1.2, ringing at 1.5, exploding at 1.8; with damping along the links only it
  exploded at 1.4 to 1.7).  :func:`required_substeps` keeps it at or below
  ``STABILITY_LIMIT = 0.75``.  Node mass is ``mass / n^2``, so the substeps grow linearly in
  ``n``: 4, 7 and 12 at n = 15, 25, 45 with ``dt = 1/240`` s.

Measured with these defaults: a cloth hanging for 3 s from four corner grippers (``dt = 1/240``,
default grasp radius: 3, 3 and 6 nodes per corner); stretch is the largest structural (4-neighbour)
length over rest length minus 1; time is the mean wall time of one ``stepSimulation`` over the
first second (hanging still / one gripper moving at 0.2 m/s), ``positions()`` excluded:

    =====  ========  =================  ======================  ==================
    n      substeps  stretch (grasp)    stretch (1 node/corner) ms per step
    =====  ========  =================  ======================  ==================
    15     4         0.85 %             1.7 %                   1.0 / 1.1
    25     7         1.6 %              4.3 %                   6.0 / 6.0
    45     12        3.1 %              7.6 %                   57 / 71
    =====  ========  =================  ======================  ==================

(k = 200 gave 1.3 %, 2.4 % and 4.6 % with the grasp radius; 40 gave 18 %, docs/folding.md, the simulator.)
``positions()`` (``getMeshData``) costs 0.05, 0.16 and 0.6 ms.  The cost of one internal step
grows faster than the node count (0.25, 0.86, 4.8 ms): the implicit damping solve iterates more
on finer grids.  A cloth folded onto its bottom corners (all its weight on two grasps)
stretches more: 4 to 5 % settled, up to 16 % transiently at n = 25 while folding at 0.2 m/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pybullet as p
from numpy.typing import NDArray

from dr_qp.errors import InvalidInputError

from .grid import grid_faces, grid_points, mesh_edges, mirror_nodes, structural_pairs, write_obj
from .soft_body import check_world, load_soft_body, stability_ratio
from .world import step_parameters

__all__ = [
    "ClothSpec",
    "Cloth",
    "make_cloth",
    "grid_points",
    "grid_faces",
    "mesh_edges",
    "structural_pairs",
    "mirror_nodes",
    "required_substeps",
    "stability_ratio",
    "default_grasp_radius",
    "jaw_width",
    "write_obj",
    "DEFAULT_ELASTIC_STIFFNESS",
    "STABILITY_LIMIT",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

DEFAULT_ELASTIC_STIFFNESS: float = 300.0
"""Per-link spring stiffness, N/m (see the module docstring for why it is constant in n)."""

STABILITY_LIMIT: float = 0.75
"""Largest ``(k + k_bend) h^2 / m_node`` that :func:`required_substeps` allows (explodes above ~1.2)."""


@dataclass(frozen=True)
class ClothSpec:
    """Parameters of the hanging cloth.

    Attributes:
    ----------
    side : float
        Side length L of the square, m.  Reference scene: 0.5 m (the reference scene, docs/folding.md).
    n : int
        Nodes per side (n x n nodes).  Default 25 (a fast scene); the reference used 45.
    mass : float
        Total mass, kg, spread evenly over the nodes.  Reference: 0.1 kg (the reference scene, docs/folding.md).
    top : float
        Height of the top edge, m.
    elastic_stiffness : float
        Per-link spring stiffness k, N/m (``springElasticStiffness``).  200 keeps the
        structural stretch of a cloth hanging from its four corners below 5 % (measured, see
        the module docstring); 40 stretched 18 % (docs/folding.md, the simulator).
    damping_stiffness : float
        Per-link damping, N s/m (``springDampingStiffness``; 0 explodes, docs/folding.md, the simulator).
    damp_all_directions : bool
        Damp the full relative velocity of linked nodes (``springDampingAllDirections``); off,
        the hanging cloth keeps swinging for many seconds.
    bending_stiffness : float
        Bending spring stiffness, N/m (``springBendingStiffness``; pybullet adds bending springs
        unless it is exactly 0).  Small: cloth folds easily.
    friction : float
        Contact friction coefficient (``frictionCoeff``; pybullet's default 0 is frictionless).
    collision_margin : float
        Soft-body collision margin, m (``collisionMargin``; pybullet's 0.02 m default is too
        large for a 0.5 m cloth with 2 cm node spacing).
    self_collision : bool
        Cloth-cloth collision (``useSelfCollision``); off by default: it costs about 7 times
        the step time at 40 x 40 nodes (docs/folding.md, the simulator).
    diagonals : {"mirrored", "uniform"}
        Triangulation (:func:`grid_faces`).  ``"uniform"`` (all diagonals one way) is only for
        showing what the mirrored mesh buys: settled asymmetry 0.15 to 1 % of the side instead
        of 0 (measured, n = 15 and 25).
    rgba : tuple of 4 float
        Render colour.
    plane : {"xz", "xy"}
        The plane the cloth rests in (:func:`dr_qp_sim.grid.grid_points`): ``"xz"``, hanging
        (the fold, the geometry above), or ``"xy"``, flat at height ``top`` with row 0 at
        ``y = 0`` and the rows going to +y (the coverage tasks' cloth, held by two corners).
    """

    side: float = 0.5
    n: int = 25
    mass: float = 0.1
    top: float = 1.0
    elastic_stiffness: float = DEFAULT_ELASTIC_STIFFNESS
    damping_stiffness: float = 0.1
    damp_all_directions: bool = True
    bending_stiffness: float = 0.0
    friction: float = 0.5
    collision_margin: float = 0.002
    self_collision: bool = False
    diagonals: str = "mirrored"
    rgba: tuple[float, float, float, float] = (0.95, 0.9, 0.8, 1.0)
    plane: str = "xz"

    def __post_init__(self) -> None:
        if int(self.n) != self.n or self.n < 2:
            raise InvalidInputError("n", "an integer >= 2 nodes per side", f"{self.n!r}")
        for name in ("side", "mass", "elastic_stiffness", "damping_stiffness"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InvalidInputError(name, "a positive finite number", f"{value!r}")
        if self.plane not in ("xz", "xy"):
            raise InvalidInputError("plane", "'xz' (hanging) or 'xy' (flat)", f"{self.plane!r}")
        if self.diagonals not in ("mirrored", "uniform"):
            raise InvalidInputError("diagonals", "'mirrored' or 'uniform'", f"{self.diagonals!r}")
        for name in ("bending_stiffness", "friction", "collision_margin"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise InvalidInputError(name, "a non-negative finite number", f"{value!r}")

    @property
    def spacing(self) -> float:
        """Rest distance between 4-neighbours, m."""
        return self.side / (self.n - 1)

    @property
    def node_mass(self) -> float:
        """Mass of one node, kg."""
        return self.mass / (self.n * self.n)


# --------------------------------------------------------------------------- grid and mesh


def required_substeps(spec: Any, dt: float, limit: float = STABILITY_LIMIT) -> int:
    """Smallest number of substeps that keeps :func:`stability_ratio` at or below ``limit``.

    Parameters
    ----------
    spec : ClothSpec
    dt : float
        Outer time step, s.
    limit : float
        Largest allowed ratio (default :data:`STABILITY_LIMIT`).

    Returns:
    -------
    int
        ``>= 1``.
    """
    k = spec.elastic_stiffness + spec.bending_stiffness
    return max(1, math.ceil(dt * math.sqrt(k / (spec.node_mass * limit)) - 1e-9))


def jaw_width(spec: ClothSpec, half_extents: Any = (0.015, 0.015, 0.005)) -> float:
    """Side of the square a corner gripper's jaws close on, m.

    The gripper box's in-plane footprint (twice its larger in-plane half-extent: 3 cm for the
    reference's 15 x 15 x 5 mm box), and at least 1.05 node spacings so that a coarse cloth's
    grasp still holds the corner's neighbours.  Measured effect on the model's prediction gain:
    see the docs' folding page.
    """
    he = np.asarray(half_extents, dtype=np.float64)
    return max(2.0 * float(max(he[0], he[1])), 1.05 * spec.spacing)


def default_grasp_radius(spec: ClothSpec) -> float:
    """Grasp radius for a corner gripper, m: 2.5 cm, and at least 1.05 node spacings.

    The reference grasped all nodes within 1.5 to 3 cm (the reference scene, docs/folding.md).  2.5 cm takes the corner
    and its two 4-neighbours at n = 25 (s = 2.08 cm) and six nodes at n = 45; at n = 15
    (s = 3.6 cm) the floor of 1.05 s takes the corner and its two neighbours.
    """
    return max(0.025, 1.05 * spec.spacing)


# --------------------------------------------------------------------------- the cloth body


class Cloth:
    """A loaded cloth: its pybullet body and its own mesh lists.

    Build it with :func:`make_cloth`.

    Attributes:
    ----------
    client : int
        pybullet client id.
    body_id : int
        pybullet body id of the soft body.
    spec : ClothSpec
    n : int
        Nodes per side.
    rest_points : ndarray, shape (N, 3)
        Rest positions, m (``N = n^2``).
    faces : ndarray of int, shape (F, 3)
        Triangles (the OBJ's faces).
    edges : ndarray of int, shape (E, 2)
        Unique mesh edges: 4-neighbours plus one diagonal per square.
    grid_pairs : ndarray of int, shape (P, 2)
        4-neighbour (structural) pairs.
    grid_rest_lengths : ndarray, shape (P,)
        Rest lengths of ``grid_pairs``, m.
    mirror : ndarray of int, shape (N,)
        Mirror node of each node across x = 0.
    corner_nodes : dict of str to int
        ``top_left``, ``top_right``, ``bottom_left``, ``bottom_right``.
    index_map : ndarray of int, shape (N,) or None
        ``None`` when pybullet keeps the OBJ's vertex order (it does in 3.2.7); otherwise the
        simulation-mesh vertex that holds grid node i.
    """

    def __init__(self, client: int, body_id: int, spec: ClothSpec, index_map: IntArray | None) -> None:
        n = spec.n
        self.client = client
        self.body_id = body_id
        self.spec = spec
        self.n = n
        self.rest_points = grid_points(n, spec.side, spec.top, spec.plane)
        self.faces = grid_faces(n, spec.diagonals)
        self.edges = mesh_edges(self.faces)
        self.grid_pairs = structural_pairs(n)
        self.grid_rest_lengths = self.rest_lengths(self.grid_pairs)
        self.mirror = mirror_nodes(n)
        self.corner_nodes = {
            "top_left": 0,
            "top_right": n - 1,
            "bottom_left": (n - 1) * n,
            "bottom_right": n * n - 1,
        }
        self.index_map = index_map

    @property
    def num_nodes(self) -> int:
        """N = n^2."""
        return self.n * self.n

    def rest_lengths(self, pairs: Any) -> FloatArray:
        """Rest distances of node pairs.

        Parameters
        ----------
        pairs : array_like of int, shape (P, 2)

        Returns:
        -------
        ndarray, shape (P,)
            m.
        """
        pairs = np.asarray(pairs, dtype=np.intp).reshape(-1, 2)
        return np.linalg.norm(self.rest_points[pairs[:, 1]] - self.rest_points[pairs[:, 0]], axis=1)

    def _raw_positions(self) -> FloatArray:
        flags = p.MESH_DATA_SIMULATION_MESH
        _, verts = p.getMeshData(self.body_id, -1, flags=flags, physicsClientId=self.client)
        return np.asarray(verts, dtype=np.float64)

    def positions(self) -> FloatArray:
        """Current node positions, node i = grid node i.

        Returns:
        -------
        ndarray, shape (N, 3)
            m, world frame.
        """
        raw = self._raw_positions()
        return raw if self.index_map is None else raw[self.index_map]

    def stretch(self, positions: FloatArray | None = None, pairs: Any = None) -> FloatArray:
        """Length ratio ``current / rest`` of node pairs (default: the structural pairs).

        Returns:
        -------
        ndarray, shape (P,)
        """
        x = self.positions() if positions is None else np.asarray(positions, dtype=np.float64)
        if pairs is None:
            pairs, rest = self.grid_pairs, self.grid_rest_lengths
        else:
            pairs = np.asarray(pairs, dtype=np.intp).reshape(-1, 2)
            rest = self.rest_lengths(pairs)
        return np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1) / rest

    def symmetry_error(self, positions: FloatArray | None = None) -> float:
        """Mean distance between each node and the mirror image of its mirror node, m.

        ``mean_i |x_i - M x_mirror(i)|`` with ``M`` the reflection ``x -> -x``; 0 for a cloth
        symmetric about the plane x = 0.
        """
        x = self.positions() if positions is None else np.asarray(positions, dtype=np.float64)
        reflected = x[self.mirror] * np.array([-1.0, 1.0, 1.0])
        return float(np.linalg.norm(x - reflected, axis=1).mean())

    def jaw_nodes(self, corner: int, width: float) -> IntArray:
        """Nodes inside the square of side ``width`` (m) at a corner of the cloth, at rest.

        The square lies in the cloth's plane with the corner node at one of its corners: the
        region a gripper holding the corner closes its jaws on (:func:`jaw_width`).
        """
        d = np.abs(self.rest_points - self.rest_points[corner])
        across = 1 if self.spec.plane == "xy" else 2  # the cloth's second in-plane axis
        return np.flatnonzero((d[:, 0] <= width + 1e-9) & (d[:, across] <= width + 1e-9))

    def nodes_within(self, centre: Any, radius: float, positions: FloatArray | None = None) -> IntArray:
        """Nodes within ``radius`` m of a point (current positions unless given)."""
        x = self.positions() if positions is None else np.asarray(positions, dtype=np.float64)
        d = np.linalg.norm(x - np.asarray(centre, dtype=np.float64), axis=1)
        return np.flatnonzero(d <= radius)


def make_cloth(client: int, spec: ClothSpec | None = None, *, check_stability: bool = True) -> Cloth:
    """Load the cloth into a world made by :func:`dr_qp_sim.world.make_world`.

    The world must already be a deformable world with gravity set (``make_world`` /
    ``reset_world`` do both): pybullet reads gravity when the cloth is loaded.

    Parameters
    ----------
    client : int
        pybullet client id.
    spec : ClothSpec, optional
        Default ``ClothSpec()``.
    check_stability : bool
        Raise ``ValueError`` if the world's internal step is too long for the springs
        (:func:`stability_ratio` above 1); the message names the substeps needed.

    Returns:
    -------
    Cloth
    """
    spec = ClothSpec() if spec is None else spec
    dt, _ = step_parameters(client)
    check_world(
        client,
        spec,
        limit=1.0 if check_stability else math.inf,
        need=required_substeps(spec, dt),
        what="cloth",
        why="dr_qp_sim.cloth.required_substeps; explicit springs explode above k h^2 / m_node ~ 1.2",
    )
    rest = grid_points(spec.n, spec.side, spec.top, spec.plane)
    body, index_map = load_soft_body(client, rest, grid_faces(spec.n, spec.diagonals), spec, "cloth")
    return Cloth(client, body, spec, index_map)
