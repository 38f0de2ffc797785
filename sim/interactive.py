"""The fold with a person as the user, at the keyboard and mouse of the Bullet window.

The person moves the two user grippers (mouse drag: translation in the cloth plane; keys:
rotation, grasp and release, see :data:`dr_qp_sim.user.HELP_LINE`); the autonomous grippers preserve
symmetry exactly as in the scripted run.  The mapping from events to motion is the pure
function :func:`dr_qp_sim.user.interactive_input`; this module only wires it to a GUI session, so it
needs a display and is not run by the tests.

The scene (:func:`build_scene`), one control tick (:func:`control_tick`) and the metrics
(:func:`write_interactive_metrics`) are shared with the browser's user of :mod:`dr_qp_sim.web`.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as p

import dr_qp

from .cloth import Cloth, ClothSpec, required_substeps
from .experiment import FoldConfig, _json_default, build_controller
from .experiment import build_scene as build_fold_scene
from .grippers import Gripper
from .user import HELP_LINE, interactive_input
from .world import close_world, make_world

__all__ = ["run_interactive", "InteractiveScene", "build_scene", "control_tick", "write_interactive_metrics"]


@dataclass
class InteractiveScene:
    """A fold scene whose user is a person: the world, the cloth, the grippers and the controller.

    Attributes:
        client: pybullet client id.
        spec: the cloth's spec.  cloth: the loaded cloth.
        user: the two user grippers (A top-left, B bottom-left).
        robot: the two autonomous grippers.
        task: the symmetry task.  controller: the dr_qp controller of ``robot``.
        obstacles: the controller's obstacles (built in pybullet too).
        rng: the sensing-noise generator.
        t: simulated time, s.  errors: ``[t, symmetry error in m]`` per tick.
    """

    client: int
    spec: ClothSpec
    cloth: Cloth
    user: list[Gripper]
    robot: list[Gripper]
    task: dr_qp.SymmetryTask
    controller: dr_qp.Controller
    obstacles: dr_qp.ObstacleSet
    rng: np.random.Generator
    t: float = 0.0
    errors: list[list[float]] = field(default_factory=list)


def build_scene(cfg: FoldConfig, *, gui: bool) -> InteractiveScene:
    """The fold's world with every gripper on its corner, in a Bullet window or headless.

    The world of the scripted fold (:func:`dr_qp_sim.experiment.build_scene`) and its controller.

    Args:
        cfg: the run's configuration (its ``obstacle`` adds the fold's obstacle).
        gui: open the Bullet window (``p.GUI``) instead of ``p.DIRECT``.

    Returns:
        An :class:`InteractiveScene` at ``t = 0``; close it with :func:`dr_qp_sim.world.close_world`.
    """
    spec = ClothSpec(side=cfg.side, n=cfg.nodes, **cfg.cloth)
    client = make_world(cfg.dt, required_substeps(spec, cfg.dt), gui=gui)
    fold = build_fold_scene(cfg, client, spec)
    controller = build_controller(cfg, fold.cloth, fold.robot)
    rng = np.random.default_rng(cfg.seed)
    user = [fold.user["A"], fold.user["B"]]
    return InteractiveScene(client, spec, fold.cloth, user, fold.robot, fold.task, controller, fold.obstacle_set, rng)


def control_tick(scene: InteractiveScene, cfg: FoldConfig, move_user: Callable[[float], None]) -> np.ndarray:
    """One control tick: sense, command the autonomous grippers, move the user's, step the world.

    Args:
        scene: the scene (its ``t`` and ``errors`` are updated).
        cfg: the run's configuration (``dt``, ``control_period``, ``noise``).
        move_user: called with ``dt`` (s) before each simulator step to move the user grippers.

    Returns:
        (N, 3) true node positions after the tick, m.
    """
    sensed = dr_qp.add_sensing_noise(scene.cloth.positions(), cfg.noise, scene.rng)
    velocity, weights = scene.task.command(sensed)
    poses = np.stack([g.pose for g in scene.robot])
    cmd = scene.controller.step(sensed, poses, velocity, weights, scene.obstacles)
    for _ in range(int(round(cfg.control_period / cfg.dt))):
        move_user(cfg.dt)
        for g, tw in zip(scene.robot, cmd.twists):
            g.apply_twist(tw, cfg.dt)
        p.stepSimulation(physicsClientId=scene.client)
        scene.t += cfg.dt
    x = scene.cloth.positions()
    scene.errors.append([scene.t, scene.task.error(x)])
    return x


def write_interactive_metrics(scene: InteractiveScene, cfg: FoldConfig, out: Path, **extra: Any) -> Path:
    """Write ``out/metrics.json`` of an interactive run (``extra`` keys are added); returns its path."""
    out.mkdir(parents=True, exist_ok=True)
    metrics = {
        "interactive": True,
        "cloth_side": cfg.side,
        "nodes": cfg.nodes,
        "symmetry_error": scene.errors,
        "sim_time_s": scene.t,
        **extra,
    }
    path = out / "metrics.json"
    path.write_text(json.dumps(metrics, indent=1, default=_json_default))
    return path


def run_interactive(cfg: FoldConfig, out: Path) -> int:
    """Run until the person presses Esc or closes the window; writes ``out/metrics.json``.

    Args:
        cfg: the run's configuration (``gui`` is forced on).
        out: output folder.

    Returns:
        Process exit status (0).
    """
    scene = build_scene(cfg, gui=True)
    client, spec, cloth, user = scene.client, scene.spec, scene.cloth, scene.user
    for flag in (p.COV_ENABLE_KEYBOARD_SHORTCUTS, p.COV_ENABLE_MOUSE_PICKING):
        p.configureDebugVisualizer(flag, 0, physicsClientId=client)
    p.resetDebugVisualizerCamera(1.0, 0.0, 0.0, [0.0, 0.0, spec.top - spec.side / 2], physicsClientId=client)
    p.addUserDebugText(HELP_LINE, [-0.6, 0.0, spec.top + 0.15], textSize=1.0, physicsClientId=client)
    selected, drag = 0, None
    try:
        while p.isConnected(client):
            ui = interactive_input(
                p.getKeyboardEvents(client), p.getMouseEvents(client), dragging_from=drag, dt=cfg.control_period
            )
            if ui.quit:
                break
            drag = ui.drag_position
            selected = selected if ui.select is None else ui.select
            if ui.toggle_grasp:
                g = user[selected]
                if g.is_grasping:
                    g.release()
                else:
                    g.grasp(cloth, cfg.grasp_radius)
            twist = np.concatenate([ui.linear, ui.angular])
            control_tick(scene, cfg, lambda dt, g=user[selected], tw=twist: g.apply_twist(tw, dt))
            time.sleep(max(0.0, cfg.control_period - 0.002))
    finally:
        if p.isConnected(client):
            close_world(client)
    write_interactive_metrics(scene, cfg, out)
    return 0
