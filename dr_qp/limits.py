"""Limits of the constrained formulation: each gives its rows ``G q <= h`` (or bounds) from the tick.

A limit is any object with ``rows(tick) -> Rows`` over all 6G twist columns, with one label per
row; :class:`dr_qp.constrained.ConstrainedQP` assembles whatever limits it is given
(:func:`assemble`), so a new limit is a new class and nothing else changes:

* :class:`SpeedLimit`: the box ``|v_k| <= max_speed``, ``|w_k| <= max_speed / rotation_speed_weight``
  (bounds, ``speed[g].vx`` ...);
* :class:`CollisionLimit`: a velocity damper per gripper and nearby obstacle (``collision[g,k]``);
* :class:`StretchLimit`: a velocity damper per over-stretched pair (``stretch[i,j]``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from ._validation import FloatArray, IntArray
from .config import ControllerConfig
from .tick import Tick

__all__ = ["Rows", "Limit", "SpeedLimit", "CollisionLimit", "StretchLimit", "assemble"]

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
    """

    def __init__(self, config: ControllerConfig) -> None:
        self.max_speed = config.max_speed
        self.rotation_speed_weight = config.rotation_speed_weight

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
    """

    def __init__(self, config: ControllerConfig) -> None:
        self.min_distance = config.min_distance
        self.horizon = config.collision_horizon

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
        config: the controller's configuration.
    """

    def __init__(self, config: ControllerConfig) -> None:
        self.gain = config.stretching_gain
        self.limit = config.stretch_limit

    def rows(self, tick: Tick) -> Rows:
        """One row per pair of ``tick.stretched``."""
        hit = tick.stretched
        if not hit.size or tick.separation is None or tick.pairs is None or tick.rest_lengths is None:
            return Rows.empty(6 * tick.n_grippers)
        limit = self.limit * tick.rest_lengths[hit]
        rhs = self.gain * (limit - tick.pair_length[hit])
        i, j = tick.pairs[hit, 0], tick.pairs[hit, 1]
        labels = tuple(f"stretch[{a},{b}]" for a, b in zip(i.tolist(), j.tolist()))
        return Rows(tick.separation, rhs, labels)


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
