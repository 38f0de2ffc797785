"""The fold with a person as the user, at the keyboard and mouse of the Bullet window.

The person moves the two user grippers (mouse drag: translation in the cloth plane; keys:
rotation, grasp and release, see :data:`dr_qp_sim.user.HELP_LINE`); the autonomous grippers preserve
symmetry exactly as in the scripted run.  The mapping from events to motion is the pure
function :func:`dr_qp_sim.user.interactive_input`; this module only wires it to a GUI session, so it
needs a display and is not run by the tests.

The scene (:func:`build_scene`, a :class:`~dr_qp_sim.engine.Session` without a storyboard), one
control tick (:func:`control_tick`, the session's own tick) and the metrics
(:func:`write_interactive_metrics`) are shared with the browser's user of :mod:`dr_qp_sim.web`.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as p

import dr_qp

from .cloth import Cloth, ClothSpec
from .config import FoldConfig
from .engine import Session
from .grippers import Gripper
from .outputs import json_default
from .user import HELP_LINE, interactive_input

__all__ = ["run_interactive", "InteractiveScene", "build_scene", "control_tick", "write_interactive_metrics"]


@dataclass
class InteractiveScene:
    """A fold whose user is a person: a :class:`~dr_qp_sim.engine.Session` without a storyboard.

    Attributes:
        session: the session (one endless controlled phase, ``"interactive"``; no events).

    The other attributes read the session: ``client``, ``spec``, ``cloth``, ``user`` (A and B),
    ``robot``, ``task``, ``controller``, ``obstacles`` (the obstacle set), ``t`` (simulated
    time, s) and ``errors`` (``[t, symmetry error in m]`` per tick, t at the tick's start).
    """

    session: Session

    @property
    def client(self) -> int:
        """The pybullet client id."""
        assert self.session.client is not None
        return self.session.client

    @property
    def spec(self) -> ClothSpec:
        """The cloth's spec."""
        return self.session.spec

    @property
    def cloth(self) -> Cloth:
        """The cloth."""
        return self.session.scene.cloth

    @property
    def user(self) -> list[Gripper]:
        """The two user grippers, A (top-left) and B (bottom-left)."""
        return list(self.session.scene.user.values())

    @property
    def robot(self) -> list[Gripper]:
        """The two autonomous grippers."""
        return self.session.scene.robot

    @property
    def task(self) -> dr_qp.SymmetryTask:
        """The symmetry task."""
        return self.session.scene.task

    @property
    def controller(self) -> dr_qp.Controller | None:
        """The dr_qp controller of the autonomous grippers."""
        return self.session.controller

    @property
    def obstacles(self) -> dr_qp.ObstacleSet:
        """The controller's obstacles (built in pybullet too)."""
        return self.session.scene.obstacle_set

    @property
    def t(self) -> float:
        """Simulated time, s."""
        return self.session.state.t

    @property
    def errors(self) -> list[list[float]]:
        """``[t, symmetry error in m]`` per tick."""
        return self.session.state.series.error

    def toggle_grasp(self, k: int, radius: float) -> None:
        """User gripper ``k`` (0: A, 1: B) releases, or grasps within ``radius`` (m) if it holds nothing."""
        name = self.user[k].name
        if self.user[k].is_grasping:
            self.session.release(name)
        else:
            self.session.grasp(name, radius)


def build_scene(cfg: FoldConfig, *, gui: bool) -> InteractiveScene:
    """The scenario's world with every gripper on its corner, in a Bullet window or headless.

    Args:
        cfg: the run's configuration (its ``scenario`` and ``obstacle`` give the obstacles).
        gui: open the Bullet window (``p.GUI``) instead of ``p.DIRECT``.

    Returns:
        An :class:`InteractiveScene` at ``t = 0``; close it with :func:`dr_qp_sim.world.close_world`.
    """
    return InteractiveScene(Session(cfg, storyboard=False, record_frames=False, gui=gui))


def control_tick(scene: InteractiveScene, cfg: FoldConfig, move_user: Callable[[float], None]) -> np.ndarray:
    """One control tick (:meth:`dr_qp_sim.engine.Session.tick`) with the person's motion.

    Args:
        scene: the scene.
        cfg: the run's configuration (the session's).
        move_user: called with ``dt`` (s) before each simulator step to move the user grippers.

    Returns:
        (N, 3) true node positions after the tick, m.
    """
    scene.session.tick(move_user=move_user)
    return scene.session.state.positions


def write_interactive_metrics(scene: InteractiveScene, cfg: FoldConfig, out: Path, **extra: Any) -> Path:
    """Write ``out/metrics.json`` of an interactive run (``extra`` keys are added); returns its path."""
    out.mkdir(parents=True, exist_ok=True)
    metrics = {
        "interactive": True,
        "scenario": cfg.scenario,
        "cloth_side": cfg.side,
        "nodes": cfg.nodes,
        "symmetry_error": scene.errors,
        "sim_time_s": scene.t,
        "events": scene.session.state.events,
        **extra,
    }
    path = out / "metrics.json"
    path.write_text(json.dumps(metrics, indent=1, default=json_default))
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
    client, spec, user = scene.client, scene.spec, scene.user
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
                scene.toggle_grasp(selected, cfg.grasp_radius)
            twist = np.concatenate([ui.linear, ui.angular])
            control_tick(scene, cfg, lambda dt, g=user[selected], tw=twist: g.apply_twist(tw, dt))
            time.sleep(max(0.0, cfg.control_period - 0.002))
    finally:
        scene.session.close()
    write_interactive_metrics(scene, cfg, out)
    return 0
