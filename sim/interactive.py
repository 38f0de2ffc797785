"""The fold with a person as the user, at the keyboard and mouse of the Bullet window.

The person moves the two user grippers (mouse drag: translation in the cloth plane; keys:
rotation, grasp and release, see :data:`dr_qp_sim.user.HELP_LINE`); the autonomous grippers preserve
symmetry exactly as in the scripted run.  The mapping from events to motion is the pure
function :func:`dr_qp_sim.user.interactive_input`; this module only wires it to a GUI session, so it
needs a display and is not run by the tests.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pybullet as p

import dr_qp

from .cloth import ClothSpec, jaw_width, make_cloth, required_substeps
from .experiment import FoldConfig, _json_default, build_controller
from .grippers import Gripper
from .user import HELP_LINE, interactive_input
from .world import close_world, make_world

__all__ = ["run_interactive"]


def run_interactive(cfg: FoldConfig, out: Path) -> int:
    """Run until the person presses Esc or closes the window; writes ``out/metrics.json``.

    Args:
        cfg: the run's configuration (``gui`` is forced on).
        out: output folder.

    Returns:
        Process exit status (0).
    """
    spec = ClothSpec(side=cfg.side, n=cfg.nodes, **cfg.cloth)
    client = make_world(cfg.dt, required_substeps(spec, cfg.dt), gui=True)
    for flag in (p.COV_ENABLE_KEYBOARD_SHORTCUTS, p.COV_ENABLE_MOUSE_PICKING):
        p.configureDebugVisualizer(flag, 0, physicsClientId=client)
    p.resetDebugVisualizerCamera(1.0, 0.0, 0.0, [0.0, 0.0, spec.top - spec.side / 2], physicsClientId=client)
    cloth = make_cloth(client, spec)
    rest, corners = cloth.rest_points, cloth.corner_nodes
    names = ("top_left", "bottom_left", "top_right", "bottom_right")
    user = [Gripper(client, rest[corners[k]], role="user", cloth=cloth) for k in names[:2]]
    robot = [Gripper(client, rest[corners[k]], role="autonomous", cloth=cloth) for k in names[2:]]
    jaw = jaw_width(spec, robot[0].half_extents)
    for g, corner in zip((*user, *robot), names):
        g.grasp(cloth, nodes=cloth.jaw_nodes(corners[corner], jaw))
    plane = dr_qp.SymmetryPlane.between([g.position for g in user], [g.position for g in robot])
    task = dr_qp.SymmetryTask(rest, plane, gain=cfg.gain, weighting=cfg.weighting)
    controller = build_controller(cfg, cloth, robot)
    p.addUserDebugText(HELP_LINE, [-0.6, 0.0, spec.top + 0.15], textSize=1.0, physicsClientId=client)
    rng = np.random.default_rng(cfg.seed)
    steps = int(round(cfg.control_period / cfg.dt))
    selected, drag = 0, None
    errors: list[list[float]] = []
    t = 0.0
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
            sensed = dr_qp.add_sensing_noise(cloth.positions(), cfg.noise, rng)
            velocity, weights = task.command(sensed)
            cmd = controller.step(sensed, np.stack([g.pose for g in robot]), velocity, weights)
            twist = np.concatenate([ui.linear, ui.angular])
            for _ in range(steps):
                user[selected].apply_twist(twist, cfg.dt)
                for g, tw in zip(robot, cmd.twists):
                    g.apply_twist(tw, cfg.dt)
                p.stepSimulation(physicsClientId=client)
                t += cfg.dt
            errors.append([t, task.error(cloth.positions())])
            time.sleep(max(0.0, cfg.control_period - 0.002))
    finally:
        if p.isConnected(client):
            close_world(client)
    out.mkdir(parents=True, exist_ok=True)
    metrics = {"interactive": True, "cloth_side": cfg.side, "symmetry_error": errors, "sim_time_s": t}
    (out / "metrics.json").write_text(json.dumps(metrics, indent=1, default=_json_default))
    return 0
