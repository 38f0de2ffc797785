"""The benchmark's input: one realistic, deterministic control tick of the hanging cloth.

Every measurement of a run (every mode, every solver, the straightforward implementation) gets
the very same arrays from :func:`make_scene`, so the numbers are comparable.

The scene (units m, s), for an ``n x n`` cloth of side 0.5 m hanging in the x-z plane with its
top edge at z = 1 (the geometry of ``dr_qp_sim.cloth``, node ``row * n + col``):

* two autonomous grippers at the top-right and bottom-right corners, each grasping the nodes
  within ``max(2.5 cm, 1.05 spacings)`` of its corner (``dr_qp_sim.cloth.default_grasp_radius``);
  the plane of symmetry x = 0 is halfway between them and the user's corners;
* the sensed state: the rest grid sagged out of plane (a 2 cm bulge along y and a 3 mm droop,
  zero at the edges so the four corners stay where the grippers hold them), the user's side
  further displaced as at the start of the fold (up to 3 cm towards -y), small deterministic
  noise (Box-Muller, std 1 % of the node spacing, on the nodes off the border), and six structural pairs on the autonomous side stretched to
  1.12 times their rest length (above the 1.1 trigger: the stretching term and, in the
  constrained QP, six stretching rows are active);
* desired point velocities and row weights from :class:`dr_qp.SymmetryTask` (gain 1/0.03 s, as
  the fold experiment);
* three obstacles: a sphere 7 mm above the top gripper (gamma = exp(-2) = 0.14, a collision
  row), a box 4 cm beside the bottom gripper (within the 5 cm influence distance: queried, a
  row, gamma ~ 1e-15) and a sphere in front of the cloth, out of reach (culled by the broad
  phase).

Nothing here imports pybullet, so a process that runs only the controller stays small.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import dr_qp

__all__ = [
    "SIDE",
    "TOP",
    "FACING_CLOTH",
    "STRETCH",
    "Scene",
    "grid_points",
    "grasp_radius",
    "make_scene",
    "make_controller",
]

SIDE = 0.5
TOP = 1.0
#: Gripper orientation ``(x, y, z, w)`` of ``dr_qp_sim.grippers.FACING_CLOTH`` (90 degrees about x).
FACING_CLOTH = (float(np.sqrt(0.5)), 0.0, 0.0, float(np.sqrt(0.5)))
#: Length over rest length of the over-stretched pairs.
STRETCH = 1.12
#: Gain of the symmetry task, 1/s (``dr_qp_sim.experiment.FoldConfig.gain``).
GAIN = 1.0 / 0.03
#: Fractions (row, col) of the grid where a horizontal structural pair is over-stretched.
_STRETCHED_AT = ((0.3, 0.6), (0.3, 0.85), (0.5, 0.7), (0.7, 0.6), (0.7, 0.85), (0.9, 0.75))


def grid_points(n: int, side: float = SIDE, top: float = TOP) -> np.ndarray:
    """Rest positions (n*n, 3) of ``dr_qp_sim.cloth.grid_points``: ``(-side/2 + col s, 0, top - row s)``."""
    s = side / (n - 1)
    rows, cols = np.divmod(np.arange(n * n), n)
    return np.column_stack([-0.5 * side + cols * s, np.zeros(n * n), top - rows * s]).astype(np.float64)


def grasp_radius(n: int, side: float = SIDE) -> float:
    """``dr_qp_sim.cloth.default_grasp_radius``: 2.5 cm and at least 1.05 node spacings, m."""
    return max(0.025, 1.05 * side / (n - 1))


@dataclass
class Scene:
    """One tick's input for the controller (all arrays float64, m and m/s)."""

    n: int
    rest: np.ndarray  # (N, 3)
    gripper_nodes: list[np.ndarray]  # G = 2 index arrays
    points: np.ndarray  # (N, 3) sensed
    poses: np.ndarray  # (2, 7)
    velocity: np.ndarray  # (N, 3) desired point velocity
    weights: np.ndarray  # (N,)
    obstacles: tuple[dr_qp.Obstacle, ...]
    stretched_pairs: np.ndarray  # (6, 2) the pairs set to STRETCH

    @property
    def n_points(self) -> int:
        """Number of points N."""
        return len(self.rest)


def make_scene(n: int, seed: int = 0) -> Scene:
    """The benchmark tick for an ``n x n`` cloth (deterministic for a given ``seed``)."""
    if n < 5:
        raise ValueError(f"n: expected at least 5 nodes per side, got {n}")
    rest = grid_points(n)
    s = SIDE / (n - 1)
    rows, cols = np.divmod(np.arange(n * n), n)
    u, v = cols / (n - 1), rows / (n - 1)
    bump = np.sin(np.pi * u) * np.sin(np.pi * v)
    x = rest.copy()
    x[:, 1] += 0.02 * bump
    x[:, 2] -= 0.003 * bump
    # the user's side (x < 0) starts folding: it leaves the plane, more so far from x = 0
    user = rest[:, 0] < -1e-9
    x[user, 1] -= 0.03 * (np.abs(rest[user, 0]) / (0.5 * SIDE)) * np.sin(np.pi * v[user])
    rng = np.random.default_rng(seed)
    interior = (rows > 0) & (rows < n - 1) & (cols > 0) & (cols < n - 1)
    x[interior] += 0.01 * s * dr_qp.box_muller(rng, (int(interior.sum()), 3))
    stretched = []
    for fr, fc in _STRETCHED_AT:
        r = int(round(fr * (n - 1)))
        c = min(int(round(fc * (n - 1))), n - 2)
        i, j = r * n + c, r * n + c + 1
        d = x[j] - x[i]
        x[j] = x[i] + d / np.linalg.norm(d) * STRETCH * s
        stretched.append((i, j))
    corners = {"top_left": 0, "top_right": n - 1, "bottom_left": (n - 1) * n, "bottom_right": n * n - 1}
    radius = grasp_radius(n)
    robot_corners = (corners["top_right"], corners["bottom_right"])
    nodes = [np.flatnonzero(np.linalg.norm(rest - rest[k], axis=1) <= radius) for k in robot_corners]
    poses = np.array([[*x[k], *FACING_CLOTH] for k in robot_corners])
    plane = dr_qp.SymmetryPlane.between(rest[[corners["top_left"], corners["bottom_left"]]], rest[list(robot_corners)])
    velocity, weights = dr_qp.SymmetryTask(rest, plane, gain=GAIN).command(x)
    top, bottom = poses[0, :3], poses[1, :3]
    obstacles = (
        # gripper box half-extents (15, 15, 5) mm, local y along world z: top face 15 mm above
        dr_qp.Sphere(position=top + [0.0, 0.0, 0.015 + 0.007 + 0.02], radius=0.02),
        dr_qp.Box(position=bottom + [0.015 + 0.04 + 0.02, 0.0, 0.0], half_extents=(0.02, 0.02, 0.02)),
        dr_qp.Sphere(position=(0.0, -0.15, TOP - 0.5 * SIDE), radius=0.05),
    )
    return Scene(n, rest, nodes, x, poses, velocity, weights, obstacles, np.array(stretched, dtype=np.intp))


def make_controller(scene: Scene, mode: str = "pinv", solver: str | None = None, formulation: str = "paper"):  # type: ignore[no-untyped-def]
    """The library's controller for the scene: defaults (the paper's values, default pair set)."""
    return dr_qp.Controller(scene.rest, scene.gripper_nodes, mode=mode, solver=solver, formulation=formulation)
