"""A rope as a pybullet mass-spring soft body: a thin triangular tube with an axis, grasped like the cloth.

Construction.  pybullet loads soft bodies from triangle meshes only, so the rope is a thin tube
of ``M + 1`` cross-sections (``M = segments``) ``spacing = length / M`` apart, each with 4 nodes:
node ``4 i`` on the axis and ``4 i + 1 .. 4 i + 3`` at the corners of an equilateral triangle of
side ``width`` around it (:func:`rope_points`).  Every mesh edge is a spring; the triangles
(:func:`rope_faces`) are the tube's three sides (one zigzag diagonal per quad), a disc of three
triangles in each cross-section (the spokes that keep the axis node in the middle; the end discs
are the end caps) and one fin triangle per segment in the plane y = 0 that makes the axis link.
The corners' triangle and the triangulated sides make a rigid truss (a thin beam: bending
needs the corner links to stretch on one side and shorten on the other, by
``width / sqrt(3)`` times the curvature), and the axis chain runs along its neutral line, so the
axis links (:func:`rope_pairs`, the structural pairs) measure the rope's own stretch free of
bending.  (A tube without the axis, measured first, has no such pair: where the ends are clamped
its corner links stretch 3 to 5.5 % from bending alone.)  A gripper holding ``end_nodes`` (the
four nodes of an end cross-section) clamps the end's position and direction, as a real gripper
does.  The controller's points are all the nodes; :meth:`Rope.centreline` is the rope a figure
draws.  The mass is spread evenly over the ``4 (M + 1)`` nodes.

Settings (pybullet 3.2.7, measured on a 2-core machine; dt = 1/240 s throughout, the rope held by
two kinematic box grippers of :mod:`dr_qp_sim.grippers` that anchor its end cross-sections).

* Springs ``k = 800`` N/m per link (:data:`DEFAULT_ROPE_STIFFNESS`), damping 0.1 N s/m in all
  directions (as the cloth), no bending springs (``springBendingStiffness = 0``: the truss is
  already stiff enough; a rope should be floppy).  The rope's stiffness ``EA`` is about
  ``7 k spacing`` (120 N, from the tension and stretch of the rope hanging from both ends
  below): at a fixed ``k`` a finer rope is softer.
* Stability.  The cloth's rule (:func:`dr_qp_sim.cloth.stability_ratio`, ``k h^2 / m_node`` with
  ``h = dt / substeps``) holds, but the rope goes wrong earlier than the cloth (which explodes at
  1.2).  With 2 cm spacing it was right up to 0.72 (hanging from both ends: 0.57 to 0.72, also
  held by one end and draped up to 0.67); at 0.74 and 0.77 it settled, with no warning, into a
  wrong state whose axis links are alternately 6 % longer and 6 % shorter (the same at 1, 2
  and 3 s), and at 0.78 it exploded.  The limit is not the ratio alone: 1 cm spacing was still
  right at 0.98, a 35 g rope at 0.81.  :func:`make_rope` therefore refuses a ratio above
  :data:`ROPE_STABILITY_LIMIT` = 0.6 and :func:`rope_substeps` gives the substeps it accepts;
  for the default rope ``required_substeps(spec, 1/240)`` gives the same 7 (ratio 0.57).
* Surprises: a wrong state that looks settled (above); ``useFaceContact`` made no difference
  to a rope lying on a cylinder (identical positions with 0 and 1).

Measured with the default ``RopeSpec()`` (0.5 m, 24 segments of 2.08 cm, 100 nodes, 5 mm, 50 g,
k = 800, 7 substeps):

* Hanging from both ends held at their rest positions 0.5 m apart (the rope straight at the
  start, so it can sag only by stretching), 3 s: largest axis stretch 1.92 % in the first
  second as it drops, 1.03 % settled (mean 0.87 %); the middle sags 2.9 cm, what a taut string
  that stretches 0.87 % sags (``sqrt(3 L^2 e / 8)``).  The corner links, which also bend at the
  clamped ends, span -0.5 % to +2.8 %.
* Then both grippers move apart at 0.2 m/s each by 5 % of the length (10 % in all): the axis
  stretch is 11.2 % at the end of the move and settles within 1 s to 9.9 to 10.1 %, even along
  the rope (the rope is straight and taut, so it has to stretch by the 10 %: no explosion, no
  localisation at the grippers).
* Cantilever (one end held, horizontal, the rope straight at the start): after 2 s the tip has
  dropped 0.988 of the length (0.95 to 0.99 over the second second, still swinging); settled
  0.991 from 3 s on, the tip 1.8 cm beyond the clamp: the rope curls down within a few cm of
  the clamp and hangs straight down, as a rope without bending stiffness does (drop 1.0).
* Drape: both ends brought to 0.3 m apart at the same height (0.2 m/s each) and held 3 s: a U
  whose sag is 18.15 cm, the catenary's of length 0.5 m over 0.3 m is 18.14 cm; the middle of
  the rope lies 0.6 mm from the catenary, the mean distance is 9.6 mm and the largest 17 mm,
  next to the grippers (a catenary's ends are steep, the clamped rope leaves the grippers
  horizontally).  Axis stretch 0.17 %; the rope stays within 1.6 mm of the plane y = 0.
* Cost per ``stepSimulation``: 0.75 to 1.0 ms hanging still or with a gripper moving, 2.0 to
  2.5 ms while the rope lies on a static cylinder; ``positions()`` 0.02 to 0.035 ms.

Other resolutions and stiffnesses (the same tests; hanging stretch settled, axis links):

    ========  ======  =====  ========  ==========  ==========  =============
    segments  k N/m   nodes  substeps  stretch     cantilever  ms per step
    ========  ======  =====  ========  ==========  ==========  =============
    12        800     52     5         0.59 %      0.996       0.4 / 0.5
    24        400     100    5         1.64 %      0.989       0.7 / 0.8
    24        800     100    7         1.03 %      0.988       0.8 / 1.0
    24        1600    100    10        0.63 %      0.975       1.3 to 1.5
    48        800     196    10        1.74 %      0.927       2.0 / 2.4
    48        1600    196    14        1.07 %      0.926       2.6 / 3.0
    ========  ======  =====  ========  ==========  ==========  =============

(substeps from :func:`rope_substeps`; cantilever: tip drop / length after 2 s; time: hanging
still / a gripper moving.)  A 1 cm width instead of 5 mm: stretch 0.96 %, cantilever 0.972.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pybullet as p
from numpy.typing import NDArray

from dr_qp.errors import InvalidInputError

from .cloth import required_substeps
from .grid import mesh_edges
from .soft_body import check_world, load_soft_body
from .world import step_parameters

__all__ = [
    "RopeSpec",
    "Rope",
    "make_rope",
    "rope_points",
    "rope_faces",
    "rope_pairs",
    "fibre_pairs",
    "SECTION_NODES",
    "DEFAULT_ROPE_STIFFNESS",
    "ROPE_STABILITY_LIMIT",
    "rope_substeps",
]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.intp]

SECTION_NODES: int = 4
"""Nodes per cross-section: one on the axis, then the corners of an equilateral triangle around it."""

DEFAULT_ROPE_STIFFNESS: float = 800.0
"""Per-link spring stiffness of the default rope, N/m (see the module docstring)."""

ROPE_STABILITY_LIMIT: float = 0.6
"""Largest ``(k + k_bend) h^2 / m_node`` :func:`make_rope` accepts (the rope goes wrong from ~0.74; module docstring)."""


@dataclass(frozen=True)
class RopeSpec:
    """Parameters of the rope.

    At rest the rope is straight and horizontal along x, centred at ``x = 0``, on ``y = 0`` at
    height ``height``: cross-section ``i`` (``0 .. segments``) lies in the plane
    ``x = -length/2 + i * spacing``.

    Attributes:
        length: Rope length, m.
        segments: Number of segments along the rope (``segments + 1`` cross-sections); 24 gives
            2.08 cm spacing, and an even number puts a cross-section at x = 0 and makes the mesh
            its own mirror image.
        width: Side of the triangular cross-section, m (the rope's thickness, collision margin aside).
        mass: Total mass, kg, spread evenly over the ``4 (segments + 1)`` nodes.
        height: Height of the rope's axis at rest, m.
        elastic_stiffness: Per-link spring stiffness k, N/m (``springElasticStiffness``).
        damping_stiffness: Per-link damping, N s/m (``springDampingStiffness``).
        damp_all_directions: Damp the full relative velocity of linked nodes
            (``springDampingAllDirections``).
        bending_stiffness: Bending spring stiffness, N/m (``springBendingStiffness``; pybullet adds
            springs between nodes two links apart unless it is exactly 0).
        friction: Contact friction coefficient (``frictionCoeff``).
        collision_margin: Soft-body collision margin, m (``collisionMargin``).
        self_collision: Rope-rope collision (``useSelfCollision``).
        rgba: Render colour.
    """

    length: float = 0.5
    segments: int = 24
    width: float = 0.005
    mass: float = 0.05
    height: float = 1.0
    elastic_stiffness: float = DEFAULT_ROPE_STIFFNESS
    damping_stiffness: float = 0.1
    damp_all_directions: bool = True
    bending_stiffness: float = 0.0
    friction: float = 0.5
    collision_margin: float = 0.002
    self_collision: bool = False
    rgba: tuple[float, float, float, float] = (0.85, 0.35, 0.15, 1.0)

    def __post_init__(self) -> None:
        seg = self.segments
        if isinstance(seg, bool) or not isinstance(seg, (int, np.integer)) or seg < 1:
            raise InvalidInputError("segments", "an integer >= 1 segments along the rope", f"{self.segments!r}")
        for name in ("length", "width", "mass", "elastic_stiffness", "damping_stiffness"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InvalidInputError(name, "a positive finite number", f"{value!r}")
        for name in ("bending_stiffness", "friction", "collision_margin"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise InvalidInputError(name, "a non-negative finite number", f"{value!r}")
        if not (isinstance(self.height, (int, float)) and math.isfinite(self.height)):
            raise InvalidInputError("height", "a finite height (m)", f"{self.height!r}")
        if self.width >= self.spacing:
            raise InvalidInputError(
                "width", f"a cross-section side below the spacing {self.spacing:.4g} m (a thin rope)", f"{self.width!r}"
            )
        rgba = np.asarray(self.rgba, dtype=np.float64)
        if rgba.shape != (4,) or not np.all((rgba >= 0) & (rgba <= 1)):
            raise InvalidInputError("rgba", "four numbers in [0, 1]", f"{self.rgba!r}")

    @property
    def sections(self) -> int:
        """Number of cross-sections, ``segments + 1``."""
        return int(self.segments) + 1

    @property
    def num_nodes(self) -> int:
        """Number of nodes, ``4 (segments + 1)``."""
        return SECTION_NODES * self.sections

    @property
    def spacing(self) -> float:
        """Rest distance between neighbouring cross-sections (the structural pairs), m."""
        return self.length / int(self.segments)

    @property
    def node_mass(self) -> float:
        """Mass of one node, kg."""
        return self.mass / self.num_nodes


# --------------------------------------------------------------------------- geometry


def rope_points(spec: RopeSpec) -> FloatArray:
    """Rest positions of the nodes, node ``4 i + j`` = node ``j`` of cross-section ``i``.

    Node ``j = 0`` of a cross-section is on the axis ``(x_i, 0, height)``, ``x_i = -length/2 + i
    spacing``; corner ``j = 1, 2, 3`` lies at angle ``90 + 120 (j - 1)`` degrees in the y-z plane
    (counter-clockwise seen from +x: corner 1 on top) at distance ``width / sqrt(3)`` from the
    axis, so the corners form an equilateral triangle of side ``width`` centred on the axis.

    Returns:
        ndarray, shape (4 (segments + 1), 3): m.
    """
    m, r = spec.sections, spec.width / math.sqrt(3.0)
    section, j = np.divmod(np.arange(SECTION_NODES * m), SECTION_NODES)
    angle = 0.5 * math.pi + 2.0 * math.pi * (j - 1) / 3.0
    radius = np.where(j == 0, 0.0, r)
    x = -0.5 * spec.length + section * spec.spacing
    return np.column_stack([x, radius * np.cos(angle), spec.height + radius * np.sin(angle)]).astype(np.float64)


def rope_faces(segments: int) -> IntArray:
    """Triangles: the tube's sides, a disc in each cross-section and a fin along the axis.

    * Sides: the quad between corners ``c`` and ``c'`` of segment ``i`` is split along
      ``(i, c)-(i+1, c')`` for even ``i`` and along ``(i, c')-(i+1, c)`` for odd ``i``: the
      diagonals zigzag instead of winding round the rope as a helix of one handedness.
    * Discs: the three triangles (axis, corner, next corner) of each cross-section: the spokes
      that hold the axis node in the middle (the end discs are the rope's end caps).
    * Fin: one triangle per segment in the vertical plane y = 0, (axis i, axis i+1, top corner
      of cross-section i) for even ``i`` and of cross-section ``i + 1`` for odd ``i``: it makes the
      axis link, whose length is the rope's stretch, and a diagonal that ties the axis to the tube.

    For an even ``segments`` the mesh is its own mirror image across x = 0 (a cross-section's
    mirror image is cross-section ``segments - i``).  The sides and end caps wind
    counter-clockwise seen from outside.

    Returns:
        ndarray of int, shape (10 segments + 3, 3).
    """
    k = SECTION_NODES
    faces: list[tuple[int, int, int]] = []
    for i in range(segments + 1):
        o = i * k
        for c in range(1, 4):
            c2 = c % 3 + 1
            faces.append((o, o + c2, o + c) if i == 0 else (o, o + c, o + c2))
    for i in range(segments):
        o, q = i * k, (i + 1) * k
        for c in range(1, 4):
            c2 = c % 3 + 1
            a, b, d, e = o + c, o + c2, q + c, q + c2
            faces += [(a, b, e), (a, e, d)] if i % 2 == 0 else [(a, b, d), (b, e, d)]
        faces.append((o, q, o + 1) if i % 2 == 0 else (o, q, q + 1))
    return np.array(faces, dtype=np.intp)


def rope_pairs(segments: int) -> IntArray:
    """Structural pairs: the axis links, axis node of cross-section ``i`` with that of ``i + 1``.

    Their length is the rope's own length, free of bending (the corners' links stretch and
    shorten by ``width / sqrt(3)`` times the curvature where the rope bends).

    Returns:
        ndarray of int, shape (segments, 2): ``(4 i, 4 (i + 1))``; rest length ``spacing``.
    """
    first = SECTION_NODES * np.arange(segments, dtype=np.intp)
    return np.column_stack([first, first + SECTION_NODES])


def fibre_pairs(segments: int) -> IntArray:
    """The corners' links along the rope: corner ``c`` of cross-section ``i`` with corner ``c`` of ``i + 1``.

    Returns:
        ndarray of int, shape (3 segments, 2); rest length ``spacing``.
    """
    corners = (SECTION_NODES * np.arange(segments, dtype=np.intp)[:, None] + np.arange(1, 4)).ravel()
    return np.column_stack([corners, corners + SECTION_NODES])


# --------------------------------------------------------------------------- the rope body


class Rope:
    """A loaded rope: its pybullet body and its mesh lists.  Build it with :func:`make_rope`.

    A *point* (what :meth:`positions` returns and the controller sees) is a simulation node:
    node ``4 i`` is on the axis of cross-section ``i`` (``i = 0`` at ``x = -length/2``) and
    ``4 i + 1 .. 4 i + 3`` are its corners (:func:`rope_points`).  :meth:`centreline` gives the
    rope's axis, the mean of each cross-section's four nodes.

    Attributes:
        client: pybullet client id.
        body_id: pybullet body id of the soft body.
        spec: the :class:`RopeSpec`.
        rest_points: (N, 3) rest positions, m (``N = 4 (segments + 1)``).
        faces: (F, 3) int triangles (the OBJ's faces).
        edges: (E, 2) int unique mesh edges (the springs).
        grid_pairs: (P, 2) int structural pairs along the rope, the axis links (:func:`rope_pairs`,
            ``P = segments``): what :meth:`stretch` measures.
        fibre_pairs: (3 segments, 2) int the corners' links along the rope (:func:`fibre_pairs`).
        grid_rest_lengths: (P,) their rest lengths, m (all ``spacing``).
        end_nodes: ``{"left": (4,) nodes of cross-section 0 (x = -length/2), "right": (4,) of the last}``.
        sections: (M + 1, 3) int nodes of each cross-section.
        index_map: ``None`` when pybullet keeps the OBJ's vertex order; otherwise (N,) the
            simulation vertex holding node i.
    """

    def __init__(self, client: int, body_id: int, spec: RopeSpec, index_map: IntArray | None) -> None:
        self.client = client
        self.body_id = body_id
        self.spec = spec
        self.rest_points = rope_points(spec)
        self.faces = rope_faces(int(spec.segments))
        self.edges = mesh_edges(self.faces)
        self.grid_pairs = rope_pairs(int(spec.segments))
        self.grid_rest_lengths = self.rest_lengths(self.grid_pairs)
        self.fibre_pairs = fibre_pairs(int(spec.segments))
        self.sections = np.arange(spec.num_nodes, dtype=np.intp).reshape(-1, SECTION_NODES)
        self.end_nodes = {"left": self.sections[0].copy(), "right": self.sections[-1].copy()}
        self.index_map = index_map

    @property
    def num_nodes(self) -> int:
        """N = 4 (segments + 1)."""
        return self.spec.num_nodes

    def rest_lengths(self, pairs: Any) -> FloatArray:
        """Rest distances (P,) of node pairs (P, 2), m."""
        pairs = np.asarray(pairs, dtype=np.intp).reshape(-1, 2)
        return np.linalg.norm(self.rest_points[pairs[:, 1]] - self.rest_points[pairs[:, 0]], axis=1)

    def positions(self) -> FloatArray:
        """Current node positions (N, 3), m, world frame; row i is node i."""
        _, verts = p.getMeshData(self.body_id, -1, flags=p.MESH_DATA_SIMULATION_MESH, physicsClientId=self.client)
        raw = np.asarray(verts, dtype=np.float64)
        return raw if self.index_map is None else raw[self.index_map]

    def centreline(self, positions: FloatArray | None = None) -> FloatArray:
        """The rope's axis (M + 1, 3), m: the mean of each cross-section's nodes."""
        x = self.positions() if positions is None else np.asarray(positions, dtype=np.float64)
        return x[self.sections].mean(axis=1)

    def stretch(self, positions: FloatArray | None = None, pairs: Any = None) -> FloatArray:
        """Length ratio (P,) ``current / rest`` of node pairs (default: the structural pairs)."""
        x = self.positions() if positions is None else np.asarray(positions, dtype=np.float64)
        if pairs is None:
            pairs, rest = self.grid_pairs, self.grid_rest_lengths
        else:
            pairs = np.asarray(pairs, dtype=np.intp).reshape(-1, 2)
            rest = self.rest_lengths(pairs)
        return np.linalg.norm(x[pairs[:, 1]] - x[pairs[:, 0]], axis=1) / rest

    def nodes_within(self, centre: Any, radius: float, positions: FloatArray | None = None) -> IntArray:
        """Nodes (K,) within ``radius`` m of a point (3,) (current positions unless given)."""
        x = self.positions() if positions is None else np.asarray(positions, dtype=np.float64)
        d = np.linalg.norm(x - np.asarray(centre, dtype=np.float64), axis=1)
        return np.flatnonzero(d <= radius)


def rope_substeps(spec: RopeSpec, dt: float) -> int:
    """Smallest number of substeps per ``dt`` (s) that :func:`make_rope` accepts for this rope (``>= 1``).

    :func:`dr_qp_sim.cloth.required_substeps` with the rope's limit :data:`ROPE_STABILITY_LIMIT`.
    """
    return required_substeps(spec, dt, limit=ROPE_STABILITY_LIMIT)


def make_rope(client: int, spec: RopeSpec | None = None, *, check_stability: bool = True) -> Rope:
    """Load the rope into a world made by :func:`dr_qp_sim.world.make_world` (gravity set).

    Args:
        client: pybullet client id.
        spec: default ``RopeSpec()``.
        check_stability: raise :class:`~dr_qp.errors.InvalidInputError` (a ``ValueError``) if the
            world's internal step is too long for the springs (``stability_ratio`` above
            :data:`ROPE_STABILITY_LIMIT`); the message names the substeps needed (:func:`rope_substeps`).

    Returns:
        The :class:`Rope`.
    """
    spec = RopeSpec() if spec is None else spec
    dt, _ = step_parameters(client)
    check_world(
        client,
        spec,
        limit=ROPE_STABILITY_LIMIT if check_stability else math.inf,
        need=rope_substeps(spec, dt),
        what="rope",
        why="dr_qp_sim.rope.rope_substeps; above k h^2 / m_node ~ 0.74 the rope's springs ring or explode",
    )
    rest = rope_points(spec)
    body, index_map = load_soft_body(client, rest, rope_faces(int(spec.segments)), spec, "rope")
    return Rope(client, body, spec, index_map)
