"""The collaborative fold as a Gymnasium environment: ``dr_qp/CollabFold-v0``.

One episode is the part of the storyboard (:mod:`dr_qp_sim.user`) in which the autonomous
grippers are controlled: the phases ``fold``, ``regrasp_1`` and ``to_plane`` (13.5 s at the
default phase time; the hand-over ``regrasp_2`` and ``display`` that follow are not part of it).
One step is one control tick (``control_period``, 0.01 s: two simulator steps).

Who acts (``agent``):

* ``"user"`` (default): the agent moves the user's grippers ``A`` and ``B``; dr_qp keeps the
  cloth symmetric with the autonomous grippers, exactly as in :func:`dr_qp_sim.experiment.run_fold`
  (the controller sees the same noisy cloth as the agent).
* ``"robot"``: the agent moves the autonomous grippers ``R0`` and ``R1`` in dr_qp's place; the
  user follows the scripted storyboard.

Action: ``Box(-1, 1, (12,), float64)``, the twists ``[vx, vy, vz, wx, wy, wz]`` of the agent's two
grippers (world frame) in units of their speed limits: component-wise times
``(v, v, v, w, w, w)``, and then the linear velocity's norm clipped to ``v`` and the angular
velocity's to ``w``.  The user's limits are the storyboard's, ``v = FoldConfig.user_speed``
(0.18 m/s; the storyboard's paths peak at 0.165 to 0.18 m/s) and ``w = 1 rad/s`` (the
harness's turn rate, :func:`dr_qp_sim.grippers.move_towards`; the storyboard does not turn).  The
autonomous grippers' are the controller's, ``v = ControllerConfig.max_speed`` (0.2 m/s) and
``w = v / max(rotation_speed_weight, rotation_length)`` (0.4 rad/s).  A twist is held over the
tick.

Grasps and releases are the storyboard's, on its clock: at ``regrasp_1`` + 0.2 s ``A`` grasps
every node within 4.7 cm, at + 0.4 s ``B`` releases, at + 4.2 s ``B`` grasps every node within
3.5 cm, wherever the agent has put the grippers (a grasp that reaches no node holds nothing).
The agent only moves; the observation's ``time`` tells it the clock.

Observation: a ``Dict`` of float64 boxes: ``points`` (N, 3), the sensed node positions, m (the
true ones plus the configured noise, ``FoldConfig.noise``, drawn from the generator that
``reset(seed=...)`` seeds); ``grippers`` (4, 7), the poses ``[x, y, z, qx, qy, qz, qw]`` of
``A``, ``B``, ``R0``, ``R1`` (m, unit quaternion); ``time`` (1,), the time since the episode's
start, s.

Reward: ``-symmetry_error``, the negative mean distance between each autonomous-side node and the
mirror image of its user-side partner, m (:meth:`dr_qp.SymmetryTask.error`, on the true
positions).  The ``info`` and the end of an episode are described in the docs' Gymnasium page
(``docs/gym.md``) and in :meth:`CollabFoldEnv.step`.

Registration: gymnasium 1.x loads no plugin entry points (its ``gymnasium.envs`` plugin system
was removed in 1.0), so ``import gymnasium`` alone does not know the id.  Either
``gymnasium.make("dr_qp_sim.gym_env:dr_qp/CollabFold-v0")`` (gymnasium imports the module, which
registers the id) or ``import dr_qp_sim.gym_env`` and then ``gymnasium.make("dr_qp/CollabFold-v0")``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import gymnasium as gym
import numpy as np
import pybullet as p
from gymnasium import spaces

import dr_qp

from .cloth import ClothSpec, grid_faces, required_substeps
from .experiment import FoldConfig, FoldScene, _make_script, build_controller, build_scene
from .grippers import move_towards
from .sensing import Sensor
from .user import Event, Phase
from .world import close_world, make_world

__all__ = ["ENV_ID", "AGENTS", "CollabFoldEnv", "StoryboardPolicy", "DrQPPolicy", "register_envs", "USER_ANGULAR_SPEED"]

ENV_ID = "dr_qp/CollabFold-v0"
"""The id under which :func:`register_envs` registers :class:`CollabFoldEnv`."""

AGENTS = ("user", "robot")
"""Which side the agent drives: the user's grippers (dr_qp drives the autonomous ones) or the
autonomous grippers (the user follows the storyboard)."""

USER_ANGULAR_SPEED = 1.0
"""Largest angular speed of a user gripper, rad/s (the harness's ``move_towards`` default)."""

WORKSPACE = 5.0
"""Bound of every observed coordinate, m; a node beyond it ends the episode as a blow-up."""

BLOW_UP_SPEED = 20.0
"""Node speed above which the simulation counts as blown up, m/s (as in ``run_fold``)."""

_GRIPPERS = ("A", "B", "R0", "R1")


def register_envs() -> None:
    """Register ``dr_qp/CollabFold-v0`` with gymnasium (once; importing this module does it)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="dr_qp_sim.gym_env:CollabFoldEnv")


class CollabFoldEnv(gym.Env[dict[str, np.ndarray], np.ndarray]):
    """The collaborative fold, one control tick per step (see the module docstring).

    Args:
        agent: ``"user"`` (the agent drives the user's grippers, dr_qp the autonomous ones) or
            ``"robot"`` (the agent replaces dr_qp; the user follows the storyboard).
        render_mode: None (the environment does not render; ``gui=True`` opens the Bullet window).
        **config: fields of :class:`dr_qp_sim.experiment.FoldConfig` (``nodes``, ``noise``,
            ``mode``, ``solver``, ``obstacle``, ...).  ``scenario`` must be ``"fold"`` and
            ``robot`` ``"controller"``; ``seed`` is not used (the noise and the bandit's draws come from
            ``reset(seed=...)``).

    Attributes:
        config: the :class:`FoldConfig`.
        agent: as given.
        time_limit: the episode's length, s (the controlled phases of the storyboard).
        max_ticks: the same in steps.
        speed_limits: ``(v, w)`` of the agent's grippers, m/s and rad/s.
        timings: wall time of the last step's parts, s: ``controller_s`` (the dr_qp tick; 0 with
            ``agent="robot"``) and ``simulation_s`` (the pybullet steps).  Not in ``info``, which
            is a function of the seed and the actions.
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, agent: str = "user", render_mode: str | None = None, **config: Any) -> None:
        if agent not in AGENTS:
            raise dr_qp.InvalidInputError("agent", "one of " + ", ".join(map(repr, AGENTS)), repr(agent))
        if render_mode is not None:
            raise dr_qp.InvalidInputError(
                "render_mode", "None (no render modes; gui=True opens the Bullet window)", repr(render_mode)
            )
        known = {f.name for f in dataclasses.fields(FoldConfig)}
        for name in sorted(set(config) - known):
            raise dr_qp.InvalidInputError(
                name, "a FoldConfig field (nodes, noise, mode, solver, ...)", repr(config[name])
            )
        config.setdefault("gif", False)
        cfg = FoldConfig(**config)
        if cfg.scenario != "fold":
            raise dr_qp.InvalidInputError("scenario", "'fold' (the storyboard of the environment)", repr(cfg.scenario))
        if cfg.robot != "controller":
            raise dr_qp.InvalidInputError("robot", "'controller' (agent='robot' replaces dr_qp)", repr(cfg.robot))
        self.config = cfg
        self.agent = agent
        self.render_mode = None
        self._spec = ClothSpec(side=cfg.side, n=cfg.nodes, **cfg.cloth)
        self._substeps = required_substeps(self._spec, cfg.dt)
        self._steps_per_tick = int(round(cfg.control_period / cfg.dt))
        phases = self._episode_phases()
        self._phase_ticks = [int(round(ph.duration / cfg.control_period)) for ph in phases]
        self.max_ticks = sum(self._phase_ticks)
        self.time_limit = self.max_ticks * cfg.control_period
        if agent == "user":
            self.speed_limits = (float(cfg.user_speed), USER_ANGULAR_SPEED)
        else:
            ccfg = dr_qp.ControllerConfig(**cfg.controller)
            v = float(ccfg.max_speed)
            self.speed_limits = (v, v / max(ccfg.rotation_speed_weight, ccfg.rotation_length))
        v, w = self.speed_limits
        self._scale = np.array([v, v, v, w, w, w], dtype=np.float64)
        n = cfg.nodes * cfg.nodes
        self.action_space = spaces.Box(-1.0, 1.0, (12,), np.float64)
        self.observation_space = spaces.Dict(
            {
                "points": spaces.Box(-WORKSPACE, WORKSPACE, (n, 3), np.float64),
                "grippers": spaces.Box(-WORKSPACE, WORKSPACE, (4, 7), np.float64),
                "time": spaces.Box(0.0, np.float64(self.time_limit + 1.0), (1,), np.float64),
            }
        )
        self._client: int | None = None
        self._done = True

    # ----------------------------------------------------------------- the storyboard

    def _episode_phases(self) -> list[Phase]:
        """The storyboard's phases up to the last one in which the autonomous side is controlled."""
        script = _make_script(self.config, self._spec.side, self._spec.top)
        phases = script.phases()
        last = max(k for k, ph in enumerate(phases) if ph.control)
        out = phases[: last + 1]
        self._script = script
        return out

    @property
    def phase(self) -> Phase:
        """The storyboard phase the next step belongs to."""
        return self._phases[min(self._phase_index, len(self._phases) - 1)]

    def storyboard_twists(self) -> np.ndarray:
        """The user's twists the storyboard asks for over the next tick, (2, 6) m/s and rad/s.

        Each user gripper with a motion in the phase heads for where its path is at the end of
        the tick, at most at the user's speed limit; the others hold still.
        """
        self._check_running()
        period = self.config.control_period
        tau = self._tick_in_phase * period
        out = np.zeros((2, 6))
        for k, name in enumerate(("A", "B")):
            motion = self.phase.motions.get(name)
            if motion is not None:
                out[k, :3] = (motion.position(tau + period) - self._scene.user[name].position) / period
        return self._limit(out, (float(self.config.user_speed), USER_ANGULAR_SPEED))

    def storyboard_action(self) -> np.ndarray:
        """The storyboard's user twists as an action (``agent="user"``), (12,) float64."""
        if self.agent != "user":
            raise dr_qp.InvalidInputError(
                "agent", "'user' (the storyboard moves the user's grippers)", repr(self.agent)
            )
        return self.twists_to_action(self.storyboard_twists())

    def twists_to_action(self, twists: Any) -> np.ndarray:
        """(2, 6) twists of the agent's grippers (m/s, rad/s) -> (12,) action in [-1, 1]."""
        tw = np.asarray(twists, dtype=np.float64)
        if tw.shape != (2, 6) or not np.all(np.isfinite(tw)):
            raise dr_qp.InvalidInputError("twists", "(2, 6) finite twists [v, w] (m/s, rad/s)", f"shape {tw.shape}")
        return np.clip(tw / self._scale, -1.0, 1.0).astype(np.float64).ravel()

    def action_to_twists(self, action: Any) -> np.ndarray:
        """(12,) action -> (2, 6) twists of the agent's grippers, m/s and rad/s, within the limits."""
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (12,) or not np.all(np.isfinite(a)):
            raise dr_qp.InvalidInputError(
                "action",
                "(12,) finite numbers in [-1, 1]: two twists [vx, vy, vz, wx, wy, wz] in units of the speed limits",
                f"shape {a.shape}" if a.shape != (12,) else repr(a.tolist()),
            )
        return self._limit(np.clip(a, -1.0, 1.0).reshape(2, 6) * self._scale, self.speed_limits)

    @staticmethod
    def _limit(twists: np.ndarray, limits: tuple[float, float]) -> np.ndarray:
        """Clip each twist's linear and angular velocity norms to ``limits`` (m/s, rad/s)."""
        out = twists.copy()
        for part, limit in ((slice(0, 3), limits[0]), (slice(3, 6), limits[1])):
            norm = np.linalg.norm(out[:, part], axis=1, keepdims=True)
            out[:, part] *= np.minimum(1.0, limit / np.maximum(norm, 1e-300))
        return out

    # ----------------------------------------------------------------- Gymnasium API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Start an episode: a fresh world, the cloth at rest held by its four corners.

        Args:
            seed: seeds the noise generator (``self.np_random``); the same seed and the same
                actions give the same episode, bit for bit.
            options: none are known (None or ``{}``).

        Returns:
            ``(observation, info)``.
        """
        super().reset(seed=seed)
        if options:
            raise dr_qp.InvalidInputError("options", "None or {} (no reset options)", repr(options))
        self.close()
        cfg = self.config
        self._client = make_world(cfg.dt, self._substeps, gui=cfg.gui)
        self._scene: FoldScene = build_scene(cfg, self._client, self._spec)
        scene = self._scene
        # the controller's own draws (the bandit's) from the episode's generator too
        model_seed = int(self.np_random.integers(2**31))
        self._controller = (
            build_controller(dataclasses.replace(cfg, seed=model_seed), scene.cloth, scene.robot)
            if self.agent == "user"
            else None
        )
        self._phases = self._episode_phases()
        self._phase_index = 0
        self._tick_in_phase = 0
        self._tick = 0
        self._phase_end: dict[str, float] = {}
        self._rest_robot = scene.cloth.rest_points[scene.task.robot_nodes]
        self._x = scene.cloth.positions()
        self._start_phase()
        # the camera's faults draw from a generator of their own (no draw without a fault, so an
        # episode without one is the same as before)
        fault_seed = int(self.np_random.integers(2**31)) if cfg.sensing.faulty else 0
        self._sensor = Sensor(
            cfg.sensing,
            cfg.noise,
            self.np_random,
            fault_seed,
            faces=grid_faces(self._spec.n),
            rest_points=scene.cloth.rest_points,
            client=self._client,
        )
        self._sensed = self._sense(self._x, None)
        self._done = False
        self.timings = {"controller_s": 0.0, "simulation_s": 0.0}
        info = self._info(self._x, [])
        return self._observation(), info

    def _sense(self, x: np.ndarray, last: np.ndarray | None) -> np.ndarray:
        """What the camera gives of ``x`` (kept for the controller, NaN rows unseen), and the observation's points.

        The observation holds a point the camera did not see at its last observed value (at its
        true position on the first tick), so that it stays in its space.
        """
        self._raw = self._sensor.read(x)
        unseen = np.isnan(self._raw[:, 0])
        if not unseen.any():
            return self._raw
        fill = x if last is None else last
        return np.where(unseen[:, None], fill, self._raw)

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """One control tick: the storyboard's events, the twists over the tick, the cloth sensed.

        Args:
            action: (12,) in [-1, 1], the twists of the agent's two grippers in units of their
                speed limits (the module docstring).

        Returns:
            ``(observation, reward, terminated, truncated, info)``.  ``terminated`` on success
            (``info["success"]``: the four corners within ``corner_tolerance`` of the side of one
            another, the symmetry error within the ``to_plane`` limit, and every finished
            phase within its limit), on over-stretch (a structural pair longer than
            ``allowed_stretch`` times its rest length) or on a simulation blow-up; ``truncated``
            at the end of ``to_plane`` (``time_limit``).
        """
        self._check_running()
        twists = self.action_to_twists(action)
        cfg, scene = self.config, self._scene
        tau = self._tick_in_phase * cfg.control_period
        events = []
        while self._events and self._events[0].time <= tau + 1e-9:
            events.append(self._apply_event(self._events.pop(0)))
        t0 = time.perf_counter()
        if self._controller is not None:
            user_twists = twists
            estimate = self._controller.track(self._raw)  # the pipeline of docs' Sensing page
            velocity, weights = scene.task.command(estimate)
            poses = np.stack([g.pose for g in scene.robot])
            robot_twists = self._controller.step(estimate, poses, velocity, weights, scene.obstacle_set).twists
        else:
            user_twists = None
            robot_twists = twists
        controller_s = time.perf_counter() - t0
        simulation_s = 0.0
        clock = tau  # phase time, advanced step by step as run_fold does
        for _ in range(self._steps_per_tick):
            for g, tw in zip(scene.robot, robot_twists):
                g.apply_twist(tw, cfg.dt)
            if user_twists is not None:
                for g, tw in zip(scene.user.values(), user_twists):
                    g.apply_twist(tw, cfg.dt)
            else:  # the scripted user of run_fold: on its path at every simulator step
                for name, g in scene.user.items():
                    motion = self.phase.motions.get(name)
                    if motion is not None:
                        move_towards(g, motion.position(clock + cfg.dt), 2.0 * cfg.user_speed, cfg.dt)
            t1 = time.perf_counter()
            p.stepSimulation(physicsClientId=self._client)
            simulation_s += time.perf_counter() - t1
            clock += cfg.dt
        x_now = scene.cloth.positions()
        speed = float(np.max(np.linalg.norm(x_now - self._x, axis=1))) / cfg.control_period
        blow_up = not (math.isfinite(speed) and speed <= BLOW_UP_SPEED and np.abs(x_now).max() < WORKSPACE)
        if not blow_up:
            self._x = x_now
        self._tick += 1
        self._tick_in_phase += 1
        if self._tick_in_phase >= self._phase_ticks[self._phase_index]:
            self._phase_end[self.phase.name] = scene.task.error(self._x) / self._spec.side
            self._phase_index += 1
            self._tick_in_phase = 0
            if self._phase_index < len(self._phases):
                self._start_phase()
        self._sensed = self._sense(self._x, self._sensed)
        self.timings = {"controller_s": controller_s, "simulation_s": simulation_s}
        info = self._info(self._x, events)
        info["simulation_blow_up"] = blow_up
        terminated = bool(info["success"] or info["overstretched"] or blow_up)
        truncated = bool(not terminated and self._tick >= self.max_ticks)
        self._done = terminated or truncated
        return self._observation(), -info["symmetry_error"], terminated, truncated, info

    def close(self) -> None:
        """Disconnect the episode's pybullet world (safe to call twice)."""
        if self._client is not None:
            close_world(self._client)
            self._client = None
        self._done = True

    # ----------------------------------------------------------------- internals

    def _check_running(self) -> None:
        if self._client is None or self._done:
            raise gym.error.ResetNeeded("call reset() before step() (and after an episode ended)")

    def _start_phase(self) -> None:
        """Plan the phase's cloth-dependent motions (as the scripted user does) and queue its events."""
        phase, scene = self.phase, self._scene
        grippers = {k: g.position for k, g in scene.user.items()}
        self._script.plan_dynamic(phase, scene.cloth.positions, scene.user_side, grippers)
        self._events: list[Event] = list(phase.events)

    def _apply_event(self, ev: Event) -> str:
        """Carry out a user's grasp or release of the storyboard; returns what happened."""
        scene = self._scene
        g = scene.user[ev.who]
        if ev.kind == "grasp":
            if len(scene.cloth.nodes_within(g.position, ev.radius)) == 0:
                g.release()
                return f"{ev.who} grasps 0 nodes"
            return f"{ev.who} grasps {len(g.grasp(scene.cloth, ev.radius))} nodes"
        if ev.kind == "release":
            g.release()
            return f"{ev.who} releases"
        raise dr_qp.InvalidInputError("event", "a user's grasp or release in a controlled phase", repr(ev))

    def _observation(self) -> dict[str, np.ndarray]:
        scene = self._scene
        poses = np.stack([g.pose for g in (*scene.user.values(), *scene.robot)])
        bound = np.float64(WORKSPACE)
        return {
            "points": np.clip(self._sensed, -bound, bound).astype(np.float64),
            "grippers": np.clip(poses, -bound, bound).astype(np.float64),
            "time": np.array([self._tick * self.config.control_period], dtype=np.float64),
        }

    def _info(self, x: np.ndarray, events: list[str]) -> dict[str, Any]:
        cfg, scene = self.config, self._scene
        side = self._spec.side
        error = scene.task.error(x)
        reference = float(
            np.linalg.norm(scene.plane.reflect(x[scene.task.user_nodes]) - self._rest_robot, axis=1).mean()
        )
        corners = x[list(scene.corners.values())]
        spread = float(np.linalg.norm(corners[:, None, :] - corners[None, :, :], axis=2).max())
        stretch = float(scene.cloth.stretch(x).max())
        limits = cfg.limits
        phases_ok = all(v <= limits.get(k, math.inf) for k, v in self._phase_end.items())
        success = spread <= cfg.corner_tolerance * side and error <= limits["to_plane"] * side and phases_ok
        collisions, contacts, distance = self._contacts()
        return {
            "symmetry_error": error,
            "symmetry_error_fraction": error / side,
            "performance": -error,
            "reference_performance": -reference,
            "normalized_performance": 1.0 - error / max(reference, 1e-12),
            "max_stretch": stretch,
            "overstretched": stretch > cfg.allowed_stretch,
            "collisions": collisions,
            "gripper_contacts": contacts,
            "min_obstacle_distance": distance,
            "corner_spread": spread,
            "success": bool(success),
            "phase_end_symmetry": dict(self._phase_end),
            "phase": self.phase.name if self._phase_index < len(self._phases) else "end",
            "time": self._tick * cfg.control_period,
            "events": events,
            "grasped_nodes": [len(g.grasped_nodes) for g in (*scene.user.values(), *scene.robot)],
        }

    def _contacts(self) -> tuple[int, int, float]:
        """Contacts and the obstacle distance.

        Returns:
            ``(gripper-obstacle pairs in contact, gripper-gripper pairs in contact, smallest
            distance between an autonomous gripper and an obstacle in m, inf without obstacles)``.
        """
        scene, client = self._scene, self._client
        grippers = [*scene.user.values(), *scene.robot]
        collisions = 0
        distance = math.inf
        for ob in scene.obstacle_bodies:
            for g in grippers:
                pts = p.getClosestPoints(g.body_id, ob, 1.0, physicsClientId=client)
                d = min((c[8] for c in pts), default=math.inf)
                collisions += int(d <= 0.0)
                if g in scene.robot:
                    distance = min(distance, d)
        contacts = 0
        for i in range(len(grippers)):
            for j in range(i + 1, len(grippers)):
                contacts += int(
                    len(p.getClosestPoints(grippers[i].body_id, grippers[j].body_id, 0.0, physicsClientId=client)) > 0
                )
        return collisions, contacts, distance


class StoryboardPolicy:
    """The scripted storyboard as a policy for ``agent="user"``: the user's twists of the script.

    Args:
        env: a :class:`CollabFoldEnv` (or a wrapper of one) with ``agent="user"``.

    Call it with the observation (ignored: the storyboard reads the environment's clock and,
    at a phase's start, the cloth, as the scripted user of ``run_fold`` does).
    """

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        unwrapped = env.unwrapped
        if not isinstance(unwrapped, CollabFoldEnv) or unwrapped.agent != "user":
            raise dr_qp.InvalidInputError("env", "a CollabFoldEnv with agent='user'", repr(unwrapped))
        self.env = unwrapped

    def __call__(self, observation: Any = None) -> np.ndarray:
        """(12,) action: the storyboard's twists of ``A`` and ``B`` for the next tick."""
        return self.env.storyboard_action()


class DrQPPolicy:
    """dr_qp's controller as a policy for ``agent="robot"``: what ``run_fold`` commands.

    Built after ``reset`` (it takes the nodes the autonomous grippers hold); with it the
    environment runs the harness's fold (the user's storyboard, dr_qp's twists).

    Args:
        env: a :class:`CollabFoldEnv` (or a wrapper of one) with ``agent="robot"``, reset.
    """

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        unwrapped = env.unwrapped
        if not isinstance(unwrapped, CollabFoldEnv) or unwrapped.agent != "robot":
            raise dr_qp.InvalidInputError("env", "a CollabFoldEnv with agent='robot'", repr(unwrapped))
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


register_envs()
