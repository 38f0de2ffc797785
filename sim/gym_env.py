"""The scenarios with a user as Gymnasium environments: ``dr_qp/CollabFold-v0`` (the fold) and the others.

Each registered scenario with a user (:data:`dr_qp_sim.scenarios.GYM_SCENARIOS`) is an id
``dr_qp/<Name>-v0`` (:data:`ENV_IDS`): ``dr_qp/CollabFold-v0`` the fold, ``dr_qp/Overstretch-v0``
the over-stretch scenario, ``dr_qp/CollabFoldObstacle-v0`` the fold with the obstacle (the coverage tasks have no user).  A step is one
:meth:`dr_qp_sim.engine.Session.tick`, the harness's own control tick.  What follows describes
the fold; another scenario has its own phases and success rule.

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
``reset(seed=...)`` seeds; with the camera's faults of ``FoldConfig.sensing``, what
:meth:`dr_qp_sim.sensing.Sensor.read` gives, an unseen node held at its last observed value);
``grippers`` (4, 7), the poses ``[x, y, z, qx, qy, qz, qw]`` of
``A``, ``B``, ``R0``, ``R1`` (m, unit quaternion); ``time`` (1,), the time since the episode's
start, s.

Rendering: ``render_mode="rgb_array"`` makes :meth:`ScenarioEnv.render` return a (320, 320, 3) uint8 picture of
the scene now, drawn on the CPU as ``fold.gif`` is (:class:`dr_qp_sim.figures.FrameRenderer`): no display is needed.

Reward: ``-symmetry_error``, the negative mean distance between each autonomous-side node and the mirror image
of its user-side partner, m (:meth:`dr_qp.SymmetryTask.error`, on the true positions).  The ``info`` and the
end of an episode are described in the docs' Gymnasium page (``docs/gym.md``) and in :meth:`CollabFoldEnv.step`.

Registration: gymnasium 1.x loads no plugin entry points (its ``gymnasium.envs`` plugin system
was removed in 1.0), so ``import gymnasium`` alone does not know the id.  Either
``gymnasium.make("dr_qp_sim.gym_env:dr_qp/CollabFold-v0")`` (gymnasium imports the module, which
registers every id) or ``import dr_qp_sim.gym_env`` and then ``gymnasium.make("dr_qp/CollabFold-v0")``.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
import pybullet as p
from gymnasium import spaces

import dr_qp

from .cloth import required_substeps
from .config import BLOW_UP_SPEED, WORKSPACE, FoldConfig, SimulationBlowUp
from .engine import Session, controlled_phases
from .metrics import fold_quality, largest_distance
from .scenarios import GYM_SCENARIOS, gym_id, load_scenario
from .scenarios.base import Outcome
from .scene import FoldScene
from .user import Phase

__all__ = [
    "ENV_ID",
    "ENV_IDS",
    "AGENTS",
    "ScenarioEnv",
    "CollabFoldEnv",
    "StoryboardPolicy",
    "DrQPPolicy",
    "register_envs",
    "USER_ANGULAR_SPEED",
    "WORKSPACE",
    "BLOW_UP_SPEED",
]

ENV_ID = gym_id("fold")
"""The fold's id, ``dr_qp/CollabFold-v0`` (:class:`CollabFoldEnv`)."""

ENV_IDS: dict[str, str] = {name: gym_id(name) for name in GYM_SCENARIOS}
"""The id of every registered scenario that is an environment (:data:`dr_qp_sim.scenarios.GYM_SCENARIOS`), by name."""

AGENTS = ("user", "robot")
"""Which side the agent drives: the user's grippers (dr_qp drives the autonomous ones) or the
autonomous grippers (the user follows the storyboard)."""

USER_ANGULAR_SPEED = 1.0
"""Largest angular speed of a user gripper, rad/s (the harness's ``move_towards`` default)."""

RENDER_SIZE = (320, 320)
"""``(width, height)`` of a rendered picture, pixels."""


def register_envs() -> None:
    """Register every scenario's id with gymnasium (once; importing this module does it)."""
    for name, env_id in ENV_IDS.items():
        if env_id not in gym.registry:
            entry = "dr_qp_sim.gym_env:CollabFoldEnv" if name == "fold" else "dr_qp_sim.gym_env:ScenarioEnv"
            gym.register(id=env_id, entry_point=entry, kwargs={} if name == "fold" else {"scenario": name})


class ScenarioEnv(gym.Env[dict[str, np.ndarray], np.ndarray]):
    """A scenario, one control tick per step (see the module docstring).

    Args:
        scenario: the scenario's name (:data:`dr_qp_sim.scenarios.SCENARIO_NAMES`).
        agent: ``"user"`` (the agent drives the user's grippers, dr_qp the autonomous ones) or
            ``"robot"`` (the agent replaces dr_qp; the user follows the storyboard).
        render_mode: None or ``"rgb_array"`` (:meth:`render` returns a picture; ``gui=True``
            opens the Bullet window either way).
        **config: fields of :class:`dr_qp_sim.config.FoldConfig` (``nodes``, ``noise``,
            ``mode``, ``solver``, ``obstacle``, ...).  ``robot`` must be ``"controller"``;
            ``seed`` is not used (the noise and the bandit's draws come from ``reset(seed=...)``).

    Attributes:
        config: the :class:`FoldConfig`.
        agent: as given.
        time_limit: the episode's length, s (the controlled phases of the storyboard).
        max_ticks: the same in steps.
        substeps: pybullet's internal steps per simulator step (:func:`dr_qp_sim.cloth.required_substeps`).
        speed_limits: ``(v, w)`` of the agent's grippers, m/s and rad/s.
        timings: wall time of the last step's parts, s: ``controller_s`` (the dr_qp tick; 0 with
            ``agent="robot"``) and ``simulation_s`` (the pybullet steps).  Not in ``info``, which
            is a function of the seed and the actions.
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self, scenario: str = "fold", agent: str = "user", render_mode: str | None = None, **config: Any
    ) -> None:
        if agent not in AGENTS:
            raise dr_qp.InvalidInputError("agent", "one of " + ", ".join(map(repr, AGENTS)), repr(agent))
        if render_mode not in (None, "rgb_array"):
            raise dr_qp.InvalidInputError(
                "render_mode", "None or 'rgb_array' (gui=True opens the Bullet window)", repr(render_mode)
            )
        known = {f.name for f in dataclasses.fields(FoldConfig)} - {"scenario"}
        for name in sorted(set(config) - known):
            raise dr_qp.InvalidInputError(
                name, "a FoldConfig field (nodes, noise, mode, solver, ...)", repr(config[name])
            )
        config.setdefault("gif", False)
        cfg = FoldConfig(scenario=scenario, **config)
        if cfg.robot != "controller":
            raise dr_qp.InvalidInputError("robot", "'controller' (agent='robot' replaces dr_qp)", repr(cfg.robot))
        self.config = cfg
        self.agent = agent
        self.render_mode = render_mode
        self.scenario = load_scenario(scenario)
        self._spec = cfg.cloth_spec()
        self.substeps = self._substeps = required_substeps(self._spec, cfg.dt)
        phases = controlled_phases(self.scenario.script(cfg, self._spec).phases())
        self._phase_ticks = [int(round(ph.duration / cfg.control_period)) for ph in phases]
        self.max_ticks = sum(self._phase_ticks)
        self.time_limit = self.max_ticks * cfg.control_period
        if agent == "user":
            self.speed_limits = (float(cfg.user_speed), USER_ANGULAR_SPEED)
        else:
            ccfg = dr_qp.ControllerConfig(**(cfg.controller or {}))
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
        self._session: Session | None = None
        self._renderer: Any = None
        self._done = True

    # ----------------------------------------------------------------- the storyboard

    @property
    def _scene(self) -> FoldScene:
        """The episode's scene (after ``reset``)."""
        self._check_session()
        assert self._session is not None
        return self._session.scene

    @property
    def _client(self) -> int | None:
        return None if self._session is None else self._session.client

    @property
    def phase(self) -> Phase:
        """The storyboard phase the next step belongs to."""
        self._check_session()
        assert self._session is not None
        return self._session.phase

    def storyboard_twists(self) -> np.ndarray:
        """The user's twists the storyboard asks for over the next tick, (2, 6) m/s and rad/s.

        Each user gripper with a motion in the phase heads for where its path is at the end of
        the tick, at most at the user's speed limit; the others hold still.
        """
        self._check_running()
        assert self._session is not None
        period = self.config.control_period
        tau = self._session.state.tick_in_phase * period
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
        # the controller's own draws (the bandit's) from the episode's generator too
        model_seed = int(self.np_random.integers(2**31))
        # the camera's faults draw from a generator of their own (no draw without a fault, so an
        # episode without one is the same as before)
        fault_seed = int(self.np_random.integers(2**31)) if self.config.sensing.faulty else 0
        self._session = Session(
            self.config,
            scenario=self.scenario,
            rng=self.np_random,
            model_seed=model_seed,
            sensor_seed=fault_seed,
            controller=self.agent == "user",
            until_last_controlled=True,
            record_frames=False,
        )
        scene = self._session.scene
        self._rest_robot = scene.cloth.rest_points[scene.task.robot_nodes]
        self._ticks = 0
        self._points = self._sense(None)
        self._done = False
        self.timings = {"controller_s": 0.0, "simulation_s": 0.0}
        return self._observation(), self._info([])

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        """One control tick (:meth:`dr_qp_sim.engine.Session.tick`): the storyboard's events, the twists over the tick, the cloth sensed.

        Args:
            action: (12,) in [-1, 1], the twists of the agent's two grippers in units of their
                speed limits (the module docstring).

        Returns:
            ``(observation, reward, terminated, truncated, info)``.  ``terminated`` on success
            (``info["success"]``: the scenario's success rule,
            :meth:`dr_qp_sim.scenarios.base.Scenario.checks`, as if the episode ended now, in
            a scenario that ends on success: the fold), on over-stretch (a structural pair
            longer than ``allowed_stretch`` times its rest length) or on a simulation blow-up;
            ``truncated`` at the end of the episode's last phase (``time_limit``).
        """
        self._check_running()
        assert self._session is not None
        twists = self.action_to_twists(action)
        session = self._session
        blow_up = False
        try:
            if self.agent == "user":
                report = session.tick(user_twists=twists)
            else:
                report = session.tick(robot_twists=twists)
            events, timings = report.events, (report.controller_s, report.simulation_s)
        except SimulationBlowUp:
            blow_up, events, timings = True, [], (0.0, 0.0)
        self._ticks += 1
        self._points = self._sense(self._points)  # the reading the next tick's controller tracks
        self.timings = {"controller_s": timings[0], "simulation_s": timings[1]}
        info = self._info([_describe(e) for e in events])
        info["simulation_blow_up"] = blow_up
        goal = info["success"] and self.scenario.ends_on_success
        terminated = bool(goal or info["overstretched"] or blow_up)
        truncated = bool(not terminated and self._ticks >= self.max_ticks)
        self._done = terminated or truncated
        return self._observation(), -info["symmetry_error"], terminated, truncated, info

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """(320, 320, 3) uint8 picture of the scene now with ``render_mode="rgb_array"`` (else None)."""
        if self.render_mode is None:
            return None
        self._check_session()
        assert self._session is not None
        frame = self._session.frame()
        if self._renderer is None:
            from .figures import FrameRenderer

            self._renderer = FrameRenderer(frame, RENDER_SIZE)
        image: np.ndarray = self._renderer.render(frame)
        return image

    def close(self) -> None:
        """Disconnect the episode's pybullet world (safe to call twice)."""
        if self._session is not None:
            self._session.close()
            self._session = None
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._done = True

    # ----------------------------------------------------------------- internals

    def _check_session(self) -> None:
        if self._session is None:
            raise gym.error.ResetNeeded("call reset() first")

    def _check_running(self) -> None:
        if self._session is None or self._done:
            raise gym.error.ResetNeeded("call reset() before step() (and after an episode ended)")

    def _sense(self, last: np.ndarray | None) -> np.ndarray:
        """The observation's points: the camera's reading for the next tick (:meth:`dr_qp_sim.engine.Session.sensed`).

        A point the camera did not see holds its last observed value (its true position on the
        first tick), so that the observation stays in its space; the controller tracks the
        reading itself, NaN rows and all.
        """
        assert self._session is not None
        raw = self._session.sensed()
        unseen = np.isnan(raw[:, 0])
        if not unseen.any():
            return raw
        fill = self._session.state.positions if last is None else last
        return np.where(unseen[:, None], fill, raw)

    def _observation(self) -> dict[str, np.ndarray]:
        assert self._session is not None
        scene = self._session.scene
        poses = np.stack([g.pose for g in (*scene.user.values(), *scene.robot)])
        bound = np.float64(WORKSPACE)
        return {
            "points": np.clip(self._points, -bound, bound).astype(np.float64),
            "grippers": np.clip(poses, -bound, bound).astype(np.float64),
            "time": np.array([self._ticks * self.config.control_period], dtype=np.float64),
        }

    def _info(self, events: list[str]) -> dict[str, Any]:
        assert self._session is not None
        session, cfg = self._session, self.config
        scene, st = session.scene, session.state
        x = st.positions
        side = self._spec.side
        error = scene.task.error(x)
        reference = float(
            np.linalg.norm(scene.plane.reflect(x[scene.task.user_nodes]) - self._rest_robot, axis=1).mean()
        )
        spread = largest_distance(x[list(scene.corners.values())])
        stretch = float(scene.cloth.stretch(x).max())
        phase_end = {k: v / side for k, v in st.phase_end_error.items()}
        now = dict(phase_end) if session.done else {**phase_end, session.phase.name: error / side}
        most = max([stretch, *(s for _, s in st.series.stretch)])
        quarter = fold_quality(x, cfg.nodes, side, self._spec.collision_margin)["quarter_error"]
        checks = self.scenario.checks(cfg, Outcome(True, most, spread, side, now, quarter, at_end=False))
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
            "quarter_error": quarter,
            "success": bool(all(checks.values())),
            "success_checks": checks,
            "phase_end_symmetry": phase_end,
            "phase": "end" if session.done else session.phase.name,
            "time": self._ticks * cfg.control_period,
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
        distance = float("inf")
        for ob in scene.obstacle_bodies:
            for g in grippers:
                pts = p.getClosestPoints(g.body_id, ob, 1.0, physicsClientId=client)
                d = min((c[8] for c in pts), default=float("inf"))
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


class CollabFoldEnv(ScenarioEnv):
    """The collaborative fold, ``dr_qp/CollabFold-v0`` (:class:`ScenarioEnv` of the ``"fold"`` scenario).

    Args:
        agent: ``"user"`` or ``"robot"``.  render_mode: None or ``"rgb_array"``.
        **config: fields of :class:`dr_qp_sim.config.FoldConfig`; ``scenario`` must be ``"fold"``.
    """

    def __init__(self, agent: str = "user", render_mode: str | None = None, **config: Any) -> None:
        scenario = config.pop("scenario", "fold")
        if scenario != "fold":
            raise dr_qp.InvalidInputError(
                "scenario", "'fold' (the storyboard of this environment; ScenarioEnv takes the others)", repr(scenario)
            )
        super().__init__("fold", agent, render_mode, **config)


def _describe(event: dict[str, Any]) -> str:
    """An event record as ``info["events"]`` gives it: ``"A grasps 4 nodes"``, ``"B releases"``."""
    if "nodes" in event:
        return f"{event['event']} {event['nodes']} nodes"
    return str(event["event"])


from .policies import DrQPPolicy, StoryboardPolicy  # noqa: E402 (they take this module's environments)

register_envs()
