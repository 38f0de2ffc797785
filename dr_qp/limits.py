"""Limits of the constrained formulation: each gives its rows ``G q <= h`` (or bounds) from the tick.

A limit is any object with ``rows(tick) -> Rows`` over all 6G twist columns, with one label per
row; :class:`dr_qp.constrained.ConstrainedQP` assembles whatever limits it is given
(:func:`assemble`), so a new limit is a new class and nothing else changes:

* :class:`SpeedLimit`: the box ``|v_k| <= max_speed``, ``|w_k| <= max_speed / rotation_speed_weight``
  (bounds, ``speed[g].vx`` ...);
* :class:`CollisionLimit`: a velocity damper per gripper and nearby obstacle (``collision[g,k]``);
* :class:`StretchLimit`: a velocity damper per over-stretched pair (``stretch[i,j]``);
* :class:`StretchingCone`: smmap's stretching constraint, the grasp of each gripper moving within a
  cone about its stretching vector while the object is over-stretched (``cone[g,k]``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ._validation import FloatArray, IntArray, as_index_sets, as_scalar
from .config import ControllerConfig
from .errors import InvalidInputError
from .stretching import chain_threshold
from .tick import Tick

__all__ = ["Rows", "Limit", "SpeedLimit", "CollisionLimit", "StretchLimit", "StretchingCone", "assemble"]

BOUND_NAMES = ("vx", "vy", "vz", "wx", "wy", "wz")


@dataclass(frozen=True)
class Rows:
    """Inequality rows ``matrix q <= rhs`` over the 6G twist columns.

    Attributes:
        matrix: (m, 6G).
        rhs: (m,), in the rows' units (m/s for the dampers).
        labels: m labels, e.g. ``"collision[1,0]"``.
    """

    matrix: FloatArray
    rhs: FloatArray
    labels: tuple[str, ...]

    @classmethod
    def empty(cls, n_columns: int) -> Rows:
        """No rows."""
        return cls(np.zeros((0, n_columns)), np.zeros(0), ())


@runtime_checkable
class Limit(Protocol):
    """A set of inequality rows the constrained QP must hold, computed from the tick."""

    def rows(self, tick: Tick) -> Rows:
        """The rows of this tick (possibly none)."""


class SpeedLimit:
    """The speed box of every gripper: ``|v_k| <= max_speed``, ``|w_k| <= max_speed / rotation_speed_weight``.

    It contains each gripper's speed ball ``|[v, rotation_speed_weight w]| <= max_speed``, which
    the formulation holds after the QP (see :class:`dr_qp.constrained.ConstrainedQP`).

    Args:
        max_speed: m/s (``ControllerConfig.max_speed``, reference 0.2).
        rotation_speed_weight: m/rad (``ControllerConfig.rotation_speed_weight``, reference 1/20).
    """

    def __init__(self, max_speed: float = 0.2, rotation_speed_weight: float = 1.0 / 20.0) -> None:
        self.max_speed = as_scalar("max_speed", max_speed, minimum=0.0, strict=True)
        self.rotation_speed_weight = as_scalar("rotation_speed_weight", rotation_speed_weight, minimum=0.0, strict=True)

    @classmethod
    def from_config(cls, config: ControllerConfig) -> SpeedLimit:
        """The speed box of a controller's configuration."""
        return cls(config.max_speed, config.rotation_speed_weight)

    def bounds(self, n_grippers: int, columns: IntArray) -> tuple[FloatArray, FloatArray, list[str]]:
        """``(lb, ub, labels)`` over the solved ``columns``."""
        one = np.array([self.max_speed] * 3 + [self.max_speed / self.rotation_speed_weight] * 3)
        ub = np.tile(one, n_grippers)[columns]
        every = [f"speed[{g}].{BOUND_NAMES[k]}" for g in range(n_grippers) for k in range(6)]
        return -ub, ub, [every[c] for c in columns]


class CollisionLimit:
    """Collision velocity dampers: ``-n^T J_p q_g <= (d - d_min) / T`` per gripper and nearby obstacle.

    The gap to each obstacle within the influence distance may close at most at the rate that
    brings it to ``min_distance`` over ``collision_horizon`` T; below ``d_min`` the gripper must
    leave.  ``J_p = [I3 | -[r]x]`` is the rigid Jacobian of the gripper's nearest point
    (``r = p - o``), so a row is ``[-n, n x r]`` in the gripper's six columns.

    Args:
        min_distance: ``d_min``, m (``ControllerConfig.min_distance``, reference 5 mm).
        horizon: ``T``, s (``ControllerConfig.collision_horizon``).
    """

    def __init__(self, min_distance: float = 0.005, horizon: float = 0.1) -> None:
        self.min_distance = as_scalar("min_distance", min_distance, minimum=0.0)
        self.horizon = as_scalar("horizon", horizon, minimum=0.0, strict=True)

    @classmethod
    def from_config(cls, config: ControllerConfig) -> CollisionLimit:
        """The collision rows of a controller's configuration."""
        return cls(config.min_distance, config.collision_horizon)

    def rows(self, tick: Tick) -> Rows:
        """One row per gripper and obstacle of ``tick.proximities``."""
        ncols = 6 * tick.n_grippers
        rows: list[FloatArray] = []
        rhs: list[float] = []
        labels: list[str] = []
        for gi, found in enumerate(tick.proximities):  # per gripper and nearby obstacle
            for p in found:
                row = np.zeros(ncols)
                nx, ny, nz = p.normal.tolist()
                rx, ry, rz = (p.point_on_gripper - tick.origins[gi]).tolist()
                row[6 * gi : 6 * gi + 6] = (-nx, -ny, -nz, ny * rz - nz * ry, nz * rx - nx * rz, nx * ry - ny * rx)
                rows.append(row)
                rhs.append((p.distance - self.min_distance) / self.horizon)
                labels.append(f"collision[{gi},{p.obstacle}]")
        if not rows:
            return Rows.empty(ncols)
        return Rows(np.array(rows), np.array(rhs), tuple(labels))


class StretchLimit:
    """Stretching velocity dampers: ``u^T (J_j - J_i) q <= gain (stretch_limit l - r)`` per stretched pair.

    Between the trigger (``stretching_threshold``) and ``stretch_limit`` a pair may still
    lengthen, ever more slowly; above the limit it must shorten at ``stretching_gain`` (1/s)
    times its excess.  The rows are the tick's separation rows (:attr:`dr_qp.Tick.separation`),
    over the pairs the controller uses that tick (:attr:`dr_qp.Tick.pairs`: they follow the
    sensing noise).

    Args:
        gain: 1/s (``ControllerConfig.stretching_gain``).
        limit: the stretch a pair must come back under (``ControllerConfig.stretch_limit``).
    """

    def __init__(self, gain: float = 100.0, limit: float = 1.15) -> None:
        self.gain = as_scalar("gain", gain, minimum=0.0)
        self.limit = as_scalar("limit", limit, minimum=1.0)

    @classmethod
    def from_config(cls, config: ControllerConfig) -> StretchLimit:
        """The stretching rows of a controller's configuration."""
        return cls(config.stretching_gain, config.stretch_limit)

    def rows(self, tick: Tick) -> Rows:
        """One row per pair of ``tick.stretched``."""
        hit = tick.stretched
        if not hit.size or tick.separation is None or tick.pairs is None or tick.rest_lengths is None:
            return Rows.empty(6 * tick.n_grippers)
        limit = chain_threshold(self.limit, tick.strain_scale) * tick.rest_lengths[hit]
        rhs = self.gain * (limit - tick.pair_length[hit])
        i, j = tick.pairs[hit, 0], tick.pairs[hit, 1]
        labels = tuple(f"stretch[{a},{b}]" for a, b in zip(i.tolist(), j.tolist()))
        return Rows(tick.separation, rhs, labels)


class StretchingCone:
    """smmap's stretching constraint: while over-stretched, each grasp moves within a cone into the object.

    The reference (UM-ARM-Lab's smmap, ``LeastSquaresControllerWithStretchingConstraint``) asks,
    once any node pair is longer than ``factor`` times its rest length, that the motion of each
    gripper's grasp point stay within a cone of half-angle ``arccos(cos_threshold)`` about the
    gripper's *stretching vector*, the direction from its grasp into the object, written as the
    four faces of a pyramid: ``n_k^T (v_g + w_g x (r_g - o_g)) <= 0``.  Here the pairs are the
    tick's stretch pairs (:attr:`dr_qp.Tick.pairs`), the grasp point ``r_g`` is the mean of the
    gripper's nodes, and its stretching vector the mean of ``x_j - x_i`` over the pairs from a
    grasped node ``i`` to a node ``j`` outside the grasp (the reference weighs chosen node pairs
    by hand).  The faces are tangent to the cone: ``n_k = cos(theta) e_k - sin(theta) d`` for the
    unit stretching vector ``d`` and ``e_k`` in ``{+-p1, +-p2}``, orthonormal to it.

    Args:
        gripper_nodes: G sequences of the nodes each gripper holds (as given to the controller).
        cos_threshold: cosine of the cone's half-angle (reference: 0.55 for the rope around a
            cylinder, 0.75 for the cloth on the table).
        factor: a pair longer than this times its rest length makes the object over-stretched
            (reference: 1.2 rope, 1.167 cloth).
    """

    def __init__(self, gripper_nodes: object, cos_threshold: float = 0.75, factor: float = 1.167) -> None:
        self._grasped = as_index_sets("gripper_nodes", gripper_nodes, int(np.iinfo(np.intp).max))
        self.cos_threshold = as_scalar("cos_threshold", cos_threshold, minimum=0.0)
        if self.cos_threshold >= 1.0:
            raise InvalidInputError("cos_threshold", "a cosine in [0, 1)", repr(cos_threshold))
        self.factor = as_scalar("factor", factor, minimum=1.0)

    def rows(self, tick: Tick) -> Rows:
        """Four rows per gripper while a pair is over ``factor``; none otherwise."""
        ncols = 6 * tick.n_grippers
        ratio = tick.pair_ratio
        if tick.pairs is None or not ratio.size or not bool(np.nanmax(ratio) > self.factor):
            return Rows.empty(ncols)
        sin_t = float(np.sqrt(max(0.0, 1.0 - self.cos_threshold**2)))
        rows, labels = [], []
        if len(self._grasped) != tick.n_grippers or max(int(g.max()) for g in self._grasped) >= len(tick.points):
            raise InvalidInputError(
                "StretchingCone.gripper_nodes",
                f"{tick.n_grippers} grasps of nodes below {len(tick.points)}",
                f"{len(self._grasped)} grasps up to node {max(int(g.max()) for g in self._grasped)}",
            )
        for g, grasped in enumerate(self._grasped):  # one gripper at a time, not per node
            d = self._direction(tick, grasped)
            if d is None:
                continue
            p1 = np.cross(d, np.eye(3)[int(np.argmin(np.abs(d)))])
            p1 /= np.linalg.norm(p1)
            p2 = np.cross(d, p1)
            arm = tick.points[grasped].mean(axis=0) - tick.origins[g]  # the grasp point from the origin
            for k, e in enumerate((p1, -p1, p2, -p2)):
                n = self.cos_threshold * e - sin_t * d
                row = np.zeros(ncols)
                row[6 * g : 6 * g + 3] = n
                row[6 * g + 3 : 6 * g + 6] = np.cross(arm, n)  # n . (w x r) = w . (r x n)
                rows.append(row)
                labels.append(f"cone[{g},{k}]")
        if not rows:
            return Rows.empty(ncols)
        return Rows(np.array(rows), np.zeros(len(rows)), tuple(labels))

    @staticmethod
    def _direction(tick: Tick, grasped: IntArray) -> FloatArray | None:
        """The unit stretching vector (3,) of a grasp: from its nodes into the object; None without pairs leaving it."""
        assert tick.pairs is not None
        inside = np.zeros(len(tick.points), dtype=bool)
        inside[grasped] = True
        a, b = inside[tick.pairs[:, 0]], inside[tick.pairs[:, 1]]
        vec = tick.pair_vector  # x_j - x_i
        total = vec[a & ~b].sum(axis=0) - vec[b & ~a].sum(axis=0)
        norm = float(np.linalg.norm(total))
        return None if norm < 1e-12 else total / norm


def assemble(
    limits: list[Limit], tick: Tick, columns: IntArray, max_speed: float
) -> tuple[FloatArray, FloatArray, list[str]]:
    """The rows of every limit over the solved ``columns``, normalised: ``(G, h, labels)``.

    Each row is scaled to unit norm (the feasible set does not change; rows in different units
    become comparable for the solver).  A row that vanishes is dropped unless its right-hand side
    is negative (then it is infeasible and the solver says so).  A right-hand side below
    ``-max_speed`` is raised to it: a unit row can always be met within the speed bounds at
    ``-max_speed``, so a damper that asks for more (a gripper deep inside ``d_min``, a pair far
    over the limit) asks for that much.
    """
    parts = [limit.rows(tick) for limit in limits]
    parts = [p for p in parts if len(p.rhs)]
    if not parts:
        return np.zeros((0, len(columns))), np.zeros(0), []
    g_mat = np.concatenate([p.matrix for p in parts])[:, columns]
    h_vec = np.concatenate([p.rhs for p in parts])
    labels = [lab for p in parts for lab in p.labels]
    norms = np.linalg.norm(g_mat, axis=1)
    keep = norms > 1e-12
    keep |= h_vec < 0
    norms = np.where(norms > 1e-12, norms, 1.0)
    g_mat, h_vec = g_mat[keep] / norms[keep, None], h_vec[keep] / norms[keep]
    h_vec = np.maximum(h_vec, -max_speed)
    return g_mat, h_vec, [lab for lab, k in zip(labels, keep) if k]
