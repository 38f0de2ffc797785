"""Shared fixtures of the dr_qp test suite: synthetic cloths, poses and random controller instances.

Nothing here imports pybullet: every object is a grid of points moved by numpy.  The helpers are
plain functions exposed through session-scoped fixtures, so hypothesis tests can use them too.
"""

from __future__ import annotations

import os
import tempfile

# No wall-clock limit on the QPs by default in the tests: a loaded machine (CI) must not turn a
# 105 ms scheduling hiccup into a failed tick.  The tests of the limit set it themselves.
os.environ.setdefault("DR_QP_SOLVER_TIME_LIMIT", "none")
# The mirror baselines the fold is judged against are measured afresh in a folder of this session:
# a test never reads what another run of the harness (or an older harness) left in ~/.cache.
os.environ["DR_QP_CACHE"] = tempfile.mkdtemp(prefix="dr_qp-test-cache-")

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest

import dr_qp

SPACING = 0.05  # m between neighbouring grid nodes


def make_grid(rows: int, cols: int, spacing: float = SPACING, plane: str = "xy") -> np.ndarray:
    """(rows * cols, 3) flat grid, row-major (node ``r * cols + c``), first node at the origin.

    ``plane="xy"``: column index along x, row index along y.  ``plane="xz"``: column along x,
    row along z (a hanging cloth).
    """
    r, c = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    a = c.ravel() * spacing
    b = r.ravel() * spacing
    zero = np.zeros_like(a)
    if plane == "xy":
        return np.stack([a, b, zero], axis=1).astype(float)
    if plane == "xz":
        return np.stack([a, zero, b], axis=1).astype(float)
    raise ValueError(plane)


def poses_at(positions: Any, quaternions: Any = None) -> np.ndarray:
    """(G, 7) poses ``[x, y, z, qx, qy, qz, qw]`` (identity orientation unless given)."""
    p = np.atleast_2d(np.asarray(positions, dtype=float))
    q = np.tile([0.0, 0.0, 0.0, 1.0], (len(p), 1)) if quaternions is None else np.atleast_2d(quaternions)
    return np.hstack([p, q])


@dataclass
class Instance:
    """One control tick's input for a random small cloth."""

    rest: np.ndarray
    nodes: list[list[int]]
    points: np.ndarray
    poses: np.ndarray
    velocity: np.ndarray
    weights: np.ndarray
    obstacles: tuple = ()
    obstacle_gripper: int | None = None
    info: dict = field(default_factory=dict)


def random_instance(
    seed: int,
    *,
    obstacle: bool = False,
    obstacle_gap: tuple[float, float] = (0.002, 0.009),
    noise: float = 0.003,
    speed: float = 0.02,
) -> Instance:
    """A random tick: 6x6 to 10x10 grid, 2-3 grippers grasping 1-3 nodes each, random weights
    and point velocities; with ``obstacle`` a sphere above one gripper whose gap to the gripper's
    box lies in ``obstacle_gap`` (m), so that gamma = exp(-1000 (gap - 0.005)) is in (0, 1].
    """
    rng = np.random.default_rng(seed)
    rows, cols = (int(v) for v in rng.integers(6, 11, size=2))
    rest = make_grid(rows, cols)
    n = len(rest)
    n_grippers = int(rng.integers(2, 4))
    order = rng.permutation(n)
    nodes, start = [], 0
    for _ in range(n_grippers):
        m = int(rng.integers(1, 4))
        nodes.append(sorted(int(i) for i in order[start : start + m]))
        start += m
    points = rest + rng.normal(0.0, noise, rest.shape)
    # gripper box (half height 5 mm) centred 5 mm above its grasped nodes
    positions = np.array([points[a].mean(axis=0) + [0.0, 0.0, 0.005] for a in nodes])
    poses = poses_at(positions)
    velocity = rng.normal(0.0, speed, (n, 3))
    weights = rng.uniform(0.2, 1.0, n)
    obstacles: tuple = ()
    which = None
    if obstacle:
        which = int(rng.integers(n_grippers))
        gap = float(rng.uniform(*obstacle_gap))
        radius = 0.02
        top = positions[which] + [0.0, 0.0, 0.005]  # top face of the gripper box
        obstacles = (dr_qp.Sphere(position=top + [0.0, 0.0, gap + radius], radius=radius),)
    return Instance(rest, nodes, points, poses, velocity, weights, obstacles, which, {"rows": rows, "cols": cols})


@pytest.fixture(scope="session")
def grid():
    """``grid(rows, cols, spacing=0.05, plane="xy")`` -> (N, 3) row-major flat grid."""
    return make_grid


@pytest.fixture(scope="session")
def poses():
    """``poses(positions, quaternions=None)`` -> (G, 7) gripper poses."""
    return poses_at


@pytest.fixture(scope="session")
def instance():
    """``instance(seed, obstacle=False, ...)`` -> a random :class:`Instance`."""
    return random_instance
