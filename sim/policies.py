"""Policies for the Gymnasium environments of :mod:`dr_qp_sim.gym_env`: the storyboard's user, and dr_qp itself."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

import dr_qp

from .gym_env import ScenarioEnv
from .scene import build_controller

__all__ = ["StoryboardPolicy", "DrQPPolicy"]


class StoryboardPolicy:
    """The scripted storyboard as a policy for ``agent="user"``: the user's twists of the script.

    Args:
        env: a :class:`ScenarioEnv` (or a wrapper of one) with ``agent="user"``.

    Call it with the observation (ignored: the storyboard reads the environment's clock and,
    at a phase's start, the cloth, as the scripted user of ``run_fold`` does).
    """

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        unwrapped = env.unwrapped
        if not isinstance(unwrapped, ScenarioEnv) or unwrapped.agent != "user":
            raise dr_qp.InvalidInputError("env", "a dr_qp_sim environment with agent='user'", repr(unwrapped))
        self.env = unwrapped

    def __call__(self, observation: Any = None) -> np.ndarray:
        """(12,) action: the storyboard's twists of ``A`` and ``B`` for the next tick."""
        return self.env.storyboard_action()


class DrQPPolicy:
    """dr_qp's controller as a policy for ``agent="robot"``: what ``run_fold`` commands.

    Built after ``reset`` (it takes the nodes the autonomous grippers hold); with it the
    environment runs the harness's fold (the user's storyboard, dr_qp's twists).

    Args:
        env: a :class:`ScenarioEnv` (or a wrapper of one) with ``agent="robot"``, reset.
    """

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        unwrapped = env.unwrapped
        if not isinstance(unwrapped, ScenarioEnv) or unwrapped.agent != "robot":
            raise dr_qp.InvalidInputError("env", "a dr_qp_sim environment with agent='robot'", repr(unwrapped))
        unwrapped._check_running()
        self.env = unwrapped
        scene = unwrapped._scene
        self.controller = build_controller(unwrapped.config, scene.cloth, scene.robot)

    def __call__(self, observation: dict[str, np.ndarray]) -> np.ndarray:
        """(12,) action: the controller's twists on the observed cloth and autonomous grippers' poses."""
        scene = self.env._scene
        points = np.asarray(observation["points"], dtype=np.float64)
        velocity, weights = scene.task.command(points)
        poses = np.asarray(observation["grippers"], dtype=np.float64)[2:]
        cmd = self.controller.step(points, poses, velocity, weights, scene.obstacle_set)
        return self.env.twists_to_action(cmd.twists)
