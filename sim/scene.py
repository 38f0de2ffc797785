"""The fold's world: the cloth held by its four corners, the obstacles, the plane, the task and the controller.

:func:`build_scene` loads what a scenario (:mod:`dr_qp_sim.scenarios`) asks for into a pybullet
world and returns it as a :class:`FoldScene`; :func:`frame` is one recorded picture of it (what
:mod:`dr_qp_sim.figures` draws).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import dr_qp
from dr_qp import Controller, SymmetryPlane, SymmetryTask

from .cloth import Cloth, ClothSpec, default_grasp_radius, jaw_width, make_cloth
from .config import FoldConfig
from .grippers import Gripper
from .obstacles import create_obstacle
from .render import Scene, grid_quads, obstacle_mesh

__all__ = ["FoldScene", "build_scene", "build_controller", "default_obstacle", "frame"]


def default_obstacle(side: float, top: float) -> dr_qp.Obstacle:
    """A ball over the autonomous grippers' path to the plane (phase ``to_plane``).

    The autonomous grippers, mirroring the user's top gripper, travel along the top edge from
    ``x = side/2`` towards the plane, drifting 2 to 4 cm towards +y.  The ball (radius 2.5 cm)
    sits halfway, 3 cm in front of the cloth and 2 cm above the top edge: its lowest point is
    5 mm below the top edge, so a gripper going straight (half-height 15 mm) would run 2 cm into
    it.  Its centre is above the path, so the push of equation (2) points down and back and the
    grippers slide under it.  The cloth does not collide with it.
    """
    return dr_qp.Sphere(position=(0.25 * side, 0.03, top + 0.02), radius=0.025)


@dataclass
class FoldScene:
    """The fold's world at its start, as :func:`build_scene` sets it up.

    Attributes:
        cloth: the :class:`dr_qp_sim.cloth.Cloth`.
        user: the user's grippers by name, ``"A"`` (top-left corner) and ``"B"`` (bottom-left).
        robot: the autonomous grippers ``R0`` (top-right corner) and ``R1`` (bottom-right).
        plane: the plane of symmetry between the user's and the autonomous grippers (None in a
            task without a user, :mod:`dr_qp_sim.scenarios.coverage`).
        task: the :class:`dr_qp.SymmetryTask` on the cloth's rest positions, or any task with
            ``command(points) -> (velocity (N, 3), weights (N,))`` and ``error(points) -> float``
            (a :class:`dr_qp.CoverageTask`).
        obstacles: the scenario's obstacles; obstacle_set: them as a :class:`dr_qp.ObstacleSet`.
        user_side: (K,) indices of the user-side nodes at rest.
        corners: the cloth's corner nodes by name.
        user_start: (3,) start position of each user gripper, m; robot_start: of each autonomous one.
        obstacle_bodies: pybullet body id of each obstacle.
        picture: what every recorded frame shares (:class:`dr_qp_sim.render.Scene`).
    """

    cloth: Cloth
    user: dict[str, Gripper]
    robot: list[Gripper]
    plane: SymmetryPlane | None
    task: Any
    obstacles: tuple[dr_qp.Obstacle, ...]
    obstacle_set: dr_qp.ObstacleSet
    user_side: np.ndarray
    corners: dict[str, int]
    user_start: dict[str, np.ndarray]
    robot_start: list[np.ndarray]
    obstacle_bodies: list[int] = field(default_factory=list)
    picture: Scene | None = None


def build_scene(
    cfg: FoldConfig, client: int, spec: ClothSpec, obstacles: Sequence[dr_qp.Obstacle] | None = None
) -> FoldScene:
    """Load the cloth, the four grippers holding its corners and the obstacles into a world.

    Args:
        cfg: the run's configuration (``corner_grasp``, ``gain``, ``weighting``; ``scenario``
            and ``obstacle`` when ``obstacles`` is None).
        client: pybullet client id of a world made by :func:`dr_qp_sim.world.make_world` with
            enough substeps for ``spec``.
        spec: the cloth.
        obstacles: the obstacles (default: the scenario's,
            :meth:`dr_qp_sim.scenarios.base.Scenario.obstacles`).

    Returns:
        The :class:`FoldScene`: every gripper holds its corner, the cloth rests on its grid.
    """
    if obstacles is None:
        from .scenarios import load_scenario

        obstacles = load_scenario(cfg.scenario).obstacles(cfg, spec)
    cloth = make_cloth(client, spec)
    L = spec.side
    corners = cloth.corner_nodes
    rest = cloth.rest_points
    user = {
        "A": Gripper(client, rest[corners["top_left"]], role="user", cloth=cloth, name="A"),
        "B": Gripper(client, rest[corners["bottom_left"]], role="user", cloth=cloth, name="B"),
    }
    robot = [
        Gripper(client, rest[corners["top_right"]], role="autonomous", cloth=cloth, name="R0"),
        Gripper(client, rest[corners["bottom_right"]], role="autonomous", cloth=cloth, name="R1"),
    ]
    # every gripper closes its jaws on the corner it holds (the box's 3 x 3 cm footprint)
    jaw = jaw_width(spec, robot[0].half_extents)
    for g, corner in zip((*user.values(), *robot), ("top_left", "bottom_left", "top_right", "bottom_right")):
        if cfg.corner_grasp == "jaw":
            g.grasp(cloth, nodes=cloth.jaw_nodes(corners[corner], jaw))
        else:
            g.grasp(cloth, default_grasp_radius(spec))
    obstacles = tuple(obstacles)
    obstacle_bodies = [create_obstacle(client, ob, cloth=cloth) for ob in obstacles]
    plane = SymmetryPlane.between([g.position for g in user.values()], [g.position for g in robot])
    task = SymmetryTask(rest, plane, gain=cfg.gain, weighting=cfg.weighting)
    picture = Scene(
        grid_quads(spec.n), task.robot_nodes, task.user_nodes, plane, L, obstacle_mesh(obstacles), robot[0].half_extents
    )
    return FoldScene(
        cloth=cloth,
        user=user,
        robot=robot,
        plane=plane,
        task=task,
        obstacles=obstacles,
        obstacle_set=dr_qp.ObstacleSet(obstacles),
        user_side=np.flatnonzero(plane.signed_distance(rest) < -1e-9),
        corners=corners,
        user_start={k: g.position for k, g in user.items()},
        robot_start=[g.position for g in robot],
        obstacle_bodies=obstacle_bodies,
        picture=picture,
    )


def frame(t: float, phase: str, x: np.ndarray, scene: FoldScene) -> dict[str, Any]:
    """One recorded frame: what :mod:`dr_qp_sim.figures` draws (arrays only, no per-node loop).

    Keys: ``t`` (s), ``phase``, ``points`` (N, 3) float32 m, ``errors`` (M,) float32 m (each
    autonomous-side node's distance to its mirrored user-side node, in ``scene.task.robot_nodes``
    order; None without a symmetry task), ``user`` and ``robot`` (G, 7) gripper poses ``[x, y, z, qx, qy, qz, qw]``, and
    ``scene``, the run's :class:`~dr_qp_sim.render.Scene` (one object shared by every frame).
    """
    return {
        "t": t,
        "phase": phase,
        "points": x.astype(np.float32),
        "errors": scene.task.errors(x).astype(np.float32) if isinstance(scene.task, SymmetryTask) else None,
        "user": np.stack([g.pose for g in scene.user.values()]) if scene.user else np.zeros((0, 7)),
        "robot": np.stack([g.pose for g in scene.robot]),
        "scene": scene.picture,
    }


def build_controller(cfg: FoldConfig, cloth: Any, robot: list[Gripper], *, seed: int | None = None) -> Controller:
    """The fold's controller for the autonomous grippers ``robot`` on ``cloth``.

    The library's defaults, told what a pipeline knows about its own setup: the sensing noise
    (``sensing_noise = cfg.noise``, 0 with ``sensing.undeclared``), the camera's latency
    (``sensing_latency``), the control period, and that it runs in simulated time
    (``solver_time_limit = None``: the simulation waits for the controller, and a wall-clock
    limit made a run depend on the machine's load: an osqp tick of the over-stretch scenario
    took 74 ms on a loaded machine and failed the run); then ``cfg.controller`` on top.
    The stretch pairs are the library's default for that noise (the 4-neighbours of the grid
    without noise).  ``seed`` seeds the model's own draws (default ``cfg.seed``).
    """
    overrides: dict[str, Any] = {
        "sensing_noise": 0.0 if cfg.sensing.undeclared else cfg.noise,
        "sensing_latency": cfg.sensing.latency * cfg.control_period,
        "control_period": cfg.control_period,
        "solver_time_limit": None,
        "model_seed": cfg.seed if seed is None else seed,  # the bandit's draws follow the run's seed
    }
    overrides.update(cfg.controller or {})
    return Controller(  # one configuration for every mode: what a mode does not use is not a mistake
        cloth.rest_points,
        [g.grasped_nodes for g in robot],
        mode=cfg.mode,
        formulation=cfg.formulation,
        solver=cfg.solver,
        model=cfg.model,
        gripper_shapes=dr_qp.GripperShape(tuple(robot[0].half_extents)),
        config=dr_qp.ControllerConfig().replace(**overrides),
    )
