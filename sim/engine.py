"""The one control loop: a :class:`Session` runs a scenario, tick by tick, for every front end.

``Session.tick()`` is the harness's only control tick: the storyboard's events, the sensing,
the symmetry targets, the ``dr_qp`` controller (or a baseline, or an agent's twists), the
simulator steps with the user's motion, the measurements and the blow-up check.  The scripted
run (:func:`dr_qp_sim.experiment.run_fold`, and through it sweeps, ``probe`` and the prediction
study), the Gymnasium environment (:mod:`dr_qp_sim.gym_env`) and the person at the Bullet window
or in the browser (:mod:`dr_qp_sim.interactive`, :mod:`dr_qp_sim.web`) all call it.

What a run is comes from its :class:`~dr_qp_sim.scenarios.base.Scenario`; what it has done so
far is one typed :class:`RunState` (the clock, the phase, the grasps' history, the measured
series).  The controller sees only the sensed cloth, its own grippers' poses and the obstacles,
never the user's grippers.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pybullet as p

import dr_qp
from dr_qp import Controller

from .config import BLOW_UP_SPEED, WORKSPACE, FoldConfig, SimulationBlowUp
from .grippers import Gripper, move_towards
from .scenarios import load_scenario
from .scenarios.base import Scenario, Script
from .scene import FoldScene, build_controller, frame
from .sensing import Sensor
from .state import RunState, Series, TickReport, _LastTick
from .user import Event, Phase
from .world import close_world, make_world

__all__ = [
    "Session",
    "controlled_phases",
    "RunState",
    "Series",
    "TickReport",
    "TickHook",
    "Observer",
    "StopRun",
    "build_controller",
]


class StopRun(Exception):
    """Raised by a tick hook to end a run early (not an error: the metrics say ``stopped``)."""


#: A tick hook: ``hook(t, sensed, robot, twists, controller) -> twists`` is called every control
#: tick with the twists about to be applied (G, 6); it may return others or raise StopRun.
TickHook = Callable[[float, np.ndarray, list[Gripper], np.ndarray, Controller], np.ndarray]

#: An observer: ``observer(t, phase, positions, user, robot)`` with the simulated time (s), the
#: phase's name, the true node positions (N, 3) in m and the user's and the autonomous grippers;
#: it only looks (a viewer), and its return value is ignored.
Observer = Callable[[float, str, np.ndarray, list[Gripper], list[Gripper]], None]

#: Speed of the autonomous grippers leaving the cloth after they released it, m/s.
LEAVE_SPEED = 0.2


def controlled_phases(phases: list[Phase]) -> list[Phase]:
    """The phases up to the last one in which the autonomous grippers are controlled (an episode's)."""
    return phases[: max(k for k, ph in enumerate(phases) if ph.control) + 1]


class Session:
    """One run of a scenario: a pybullet world, its scene and controller, and :meth:`tick`.

    Args:
        cfg: the run's configuration; its ``scenario`` names the :class:`Scenario` (default).
        scenario: the scenario object (default: the registry's ``cfg.scenario``).
        rng: the sensing-noise generator (default ``numpy.random.default_rng(cfg.seed)``).
        model_seed: seed of the controller model's draws (default ``cfg.seed``).
        sensor_seed: seed of the camera's faults' own generator (default ``cfg.seed``).
        controller: build the dr_qp controller (False: the autonomous grippers' twists must be
            given to every controlled tick, as an agent does).
        storyboard: follow the scenario's phases (False: one endless controlled phase,
            ``"interactive"``, with no events: the user is a person).
        until_last_controlled: end the run with the last phase in which the autonomous grippers
            are controlled (a Gymnasium episode).
        record_frames: record a frame every ``cfg.frame_period`` (the figures' input).
        hook: a :data:`TickHook`.  observer: an :data:`Observer`, called once at the start and
            after every tick.
        gui: open the Bullet window (default ``cfg.gui``).
        start: build the world now (False: :meth:`start` does).

    :meth:`close` disconnects the world.
    """

    def __init__(
        self,
        cfg: FoldConfig,
        *,
        scenario: Scenario | None = None,
        rng: np.random.Generator | None = None,
        model_seed: int | None = None,
        sensor_seed: int | None = None,
        controller: bool = True,
        storyboard: bool = True,
        until_last_controlled: bool = False,
        record_frames: bool = True,
        hook: TickHook | None = None,
        observer: Observer | None = None,
        gui: bool | None = None,
        start: bool = True,
    ) -> None:
        self.cfg = cfg
        self.scenario = scenario or load_scenario(cfg.scenario)
        self.spec = self.scenario.object_spec(cfg)
        self.substeps = self.scenario.substeps(self.spec, cfg.dt)
        self.hook, self.observer, self.record_frames = hook, observer, record_frames
        self.rng = np.random.default_rng(cfg.seed) if rng is None else rng
        self._options = {
            "controller": controller,
            "storyboard": storyboard,
            "until_last_controlled": until_last_controlled,
        }
        self._model_seed, self._gui = model_seed, cfg.gui if gui is None else gui
        self._sensor_seed = cfg.seed if sensor_seed is None else sensor_seed
        self.client: int | None = None
        self.scene: FoldScene = None  # type: ignore[assignment]  # set by start()
        self.controller: Controller | None = None
        self.script: Script | None = None
        self.sensor: Sensor | None = None
        self.phases: list[Phase] = []
        self.state = RunState(positions=np.zeros((0, 3)))
        self._sensed: np.ndarray | None = None
        self._sensed_tick = -1
        if start:
            self.start()

    def start(self) -> None:
        """Build the world, the scene and the controller, and start the first phase (once).

        If building fails the world is closed and the error raised; what was built stays
        readable (the metrics of a run that failed at its start).
        """
        if self.client is not None:
            return
        cfg, options = self.cfg, self._options
        self.client = make_world(cfg.dt, self.substeps, gui=self._gui)
        try:
            self.scene = scene = self.scenario.build_scene(cfg, self.client, self.spec)
            self.state = RunState(positions=scene.cloth.positions())
            self.state.initial_grasp_sizes = [len(g.grasped_nodes) for g in (*scene.user.values(), *scene.robot)]
            if options["controller"]:
                self.controller = build_controller(cfg, scene.cloth, scene.robot, seed=self._model_seed)
                self.scenario.stretching_limits(cfg, self.controller)
            self.sensor = Sensor(
                cfg.sensing,
                cfg.noise,
                self.rng,
                self._sensor_seed,
                faces=scene.cloth.faces,
                rest_points=scene.cloth.rest_points,
                client=self.client,
            )
            self.shapes = [dr_qp.GripperShape(tuple(scene.robot[0].half_extents))] * len(scene.robot)
            self.script = self.scenario.script(cfg, self.spec) if options["storyboard"] else None
            phases = self.script.phases() if self.script is not None else [Phase("interactive", math.inf)]
            if options["until_last_controlled"]:
                phases = controlled_phases(phases)
            self.phases = phases
            self._start_phase()
        except BaseException:
            self.close()
            raise
        if self.observer is not None:
            self.observer(0.0, self.phases[0].name, self.state.positions, list(scene.user.values()), scene.robot)

    # ------------------------------------------------------------------ what the session shows

    @property
    def done(self) -> bool:
        """Whether every phase has been run."""
        return bool(self.phases) and self.state.phase_index >= len(self.phases)

    @property
    def phase(self) -> Phase:
        """The phase the next tick belongs to (the last one once the run is over)."""
        return self.phases[min(self.state.phase_index, len(self.phases) - 1)]

    def phase_ticks(self, phase: Phase) -> int:
        """Control ticks in ``phase`` (a very large number for an endless phase)."""
        if math.isinf(phase.duration):
            return 2**62
        return int(round(phase.duration / self.cfg.control_period))

    @property
    def total_time(self) -> float:
        """Simulated time of the whole run, s (the ticks of every phase)."""
        return sum(self.phase_ticks(ph) for ph in self.phases) * self.cfg.control_period

    def sensed(self) -> np.ndarray:
        """(N, 3) what the camera gives at the start of the next tick, m (read once per tick).

        :meth:`dr_qp_sim.sensing.Sensor.read` of the true positions: the configured noise (from
        :attr:`rng`) and faults, NaN rows for unseen nodes.  The controller of the tick tracks
        the same reading (``Controller.track``).
        """
        if self._sensed_tick != self.state.ticks or self._sensed is None:
            assert self.sensor is not None, "start() the session first"
            self._sensed = self.sensor.read(self.state.positions)
            self._sensed_tick = self.state.ticks
        return self._sensed

    def frame(self) -> dict[str, Any]:
        """A frame of the scene now (:func:`dr_qp_sim.scene.frame`)."""
        return frame(self.state.t, self.phase.name, self.state.positions, self.scene)

    # ------------------------------------------------------------------ what the users do

    def grasp(self, who: str, radius: float) -> int:
        """User gripper ``who`` grasps every node within ``radius`` (m) of it; returns how many.

        A grasp that reaches no node holds nothing (the gripper lets go of what it held).
        """
        g, cloth = self.scene.user[who], self.scene.cloth
        if len(cloth.nodes_within(g.position, radius)) == 0:
            g.release()
            return 0
        return len(g.grasp(cloth, radius))

    def release(self, who: str) -> None:
        """User gripper ``who`` lets go."""
        self.scene.user[who].release()
        self.state.released.add(who)

    # ------------------------------------------------------------------ the tick

    def tick(
        self,
        *,
        user_twists: np.ndarray | None = None,
        robot_twists: np.ndarray | None = None,
        move_user: Callable[[float], None] | None = None,
    ) -> TickReport:
        """One control tick of ``control_period``: the harness's only control loop.

        Args:
            user_twists: (2, 6) twists of A and B held over the tick, m/s and rad/s (an agent);
                default: the scripted user follows its phase's paths.
            robot_twists: (2, 6) twists of the autonomous grippers (an agent in dr_qp's place);
                default: the controller's (or the ``cfg.robot`` baseline's).
            move_user: called with ``dt`` (s) before every simulator step to move the user's
                grippers (a person), instead of the script or ``user_twists``.

        Returns:
            A :class:`TickReport`.

        Raises:
            SimulationBlowUp: a node moved faster than :data:`dr_qp_sim.config.BLOW_UP_SPEED` or
                left the workspace; the state keeps the positions before the tick.
            StopRun: the hook ended the run.
        """
        if self.done:
            raise dr_qp.InvalidInputError("tick", "a session whose phases are not all run", "a finished session")
        cfg, st, scene = self.cfg, self.state, self.scene
        phase = self.phase
        tau = st.tick_in_phase * cfg.control_period
        done_events = []
        while st.pending and st.pending[0].time <= tau + 1e-9:
            done_events.append(self._apply_event(st.pending.pop(0)))
        x_true = st.positions  # read at the end of the last tick; events do not move nodes
        active = st.controlled and phase.control
        twists = np.zeros((len(scene.robot), 6))
        controller_s = 0.0
        if active and robot_twists is not None:
            twists = np.asarray(robot_twists, dtype=np.float64)
        elif active and self.controller is not None:
            twists, controller_s = self._command(phase)
        else:
            st.last = None
        t = st.t
        series = st.series
        if scene.obstacles:
            series.obstacle.append([t, self._min_distance()])
        series.error.append([t, scene.task.error(x_true)])
        series.stretch.append([t, float(scene.cloth.stretch(x_true).max())])
        if self.record_frames and t + 1e-9 >= st.next_frame:
            st.frames.append(frame(t, phase.name, x_true, scene))
            st.next_frame += cfg.frame_period
        simulation_s = self._steps(phase, tau, active, twists, user_twists, move_user)
        x_now = scene.cloth.positions()
        speed = float(np.max(np.linalg.norm(x_now - x_true, axis=1))) / cfg.control_period
        if not (math.isfinite(speed) and speed <= BLOW_UP_SPEED and np.abs(x_now).max() < WORKSPACE):
            raise SimulationBlowUp(st.t, speed)
        st.positions = x_now
        st.ticks += 1
        if self.observer is not None:
            self.observer(st.t, phase.name, x_now, list(scene.user.values()), scene.robot)
        st.tick_in_phase += 1
        if st.tick_in_phase >= self.phase_ticks(phase):
            self._end_phase()
        return TickReport(done_events, controller_s, simulation_s)

    def _command(self, phase: Phase) -> tuple[np.ndarray, float]:
        """The controller's twists on this tick's sensed cloth (hook applied), and its wall time, s."""
        cfg, st, scene = self.cfg, self.state, self.scene
        controller = self.controller
        assert controller is not None
        series = st.series
        # the pipeline of the docs' Sensing page: the controller's estimate feeds the task
        sensed = controller.track(self.sensed())
        velocity, weights = scene.task.command(sensed)
        poses = np.stack([g.pose for g in scene.robot])
        if st.last is not None and cfg.robot == "controller":  # the model's one-step prediction
            last = st.last
            predicted = cfg.control_period * controller.predict(np.nan_to_num(last.sensed), last.poses, last.twists)
            moved = sensed - last.sensed
            unseen = np.isnan(moved[:, 0])  # a point unseen now or then tells nothing
            error = dr_qp.prediction_error(
                np.where(unseen[:, None], 0.0, predicted),
                np.where(unseen[:, None], 0.0, moved),
                np.where(unseen, 0.0, last.weights),
            )
            series.prediction.append([st.t, error])
        t0 = time.perf_counter()
        cmd = controller.step(sensed, poses, velocity, weights, scene.obstacle_set)
        elapsed = time.perf_counter() - t0
        series.tick_s.append(elapsed)
        twists = cmd.twists
        series.gamma.append([st.t, *cmd.gamma.tolist()])
        series.fallbacks += int(cmd.fallback_used)
        series.damped_ticks += int(cmd.damped)
        series.stretched_ticks += int(cmd.stretched_pairs > 0)
        series.relaxed_ticks += int(bool(cmd.relaxed_rows))
        if cmd.sensing is not None:
            series.noise_estimate.append([st.t, cmd.sensing.noise_estimate, cmd.sensing.noise])
            series.rejected += cmd.sensing.rejected
            series.unknown_ticks += int(cmd.sensing.unknown > 0)
        series.rotation.append(float(np.abs(twists[:, 3:]).max()))
        if self.hook is not None:
            twists = np.asarray(self.hook(st.t, sensed, scene.robot, twists, controller), dtype=np.float64)
        st.last = _LastTick(sensed, poses, twists, weights)
        return twists, elapsed

    def _steps(
        self,
        phase: Phase,
        tau: float,
        active: bool,
        twists: np.ndarray,
        user_twists: np.ndarray | None,
        move_user: Callable[[float], None] | None,
    ) -> float:
        """The tick's simulator steps: the autonomous grippers, then the user's, then pybullet; its wall time, s."""
        cfg, st, scene = self.cfg, self.state, self.scene
        robot, user = scene.robot, scene.user
        simulation_s = 0.0
        for _ in range(cfg.steps_per_tick):
            if active and cfg.robot in ("mirror", "follow"):
                # the baselines that know the user's grippers: R0 goes with A, R1 with the user
                # gripper that holds the mirror image of its corner (B, then A once B lets go)
                r1_user = "A" if "B" in st.released else "B"
                for g, start_g, who in zip(robot, scene.robot_start, ("A", r1_user)):
                    if cfg.robot == "mirror":
                        target = scene.plane.reflect(user[who].position)
                    else:
                        target = start_g + user[who].position - scene.user_start[who]
                    move_towards(g, target, 2.0 * cfg.user_speed, cfg.dt)
            elif active and cfg.robot == "still":
                pass
            elif active:
                for g, tw in zip(robot, twists):
                    g.apply_twist(tw, cfg.dt)
            elif st.leave_targets is not None:
                for g, target in zip(robot, st.leave_targets):
                    move_towards(g, target, LEAVE_SPEED, cfg.dt)
            if move_user is not None:
                move_user(cfg.dt)
            elif user_twists is not None:
                for g, tw in zip(user.values(), user_twists):
                    g.apply_twist(tw, cfg.dt)
            else:
                for name, g in user.items():
                    motion = phase.motions.get(name)
                    if motion is not None:
                        move_towards(g, motion.position(tau + cfg.dt), 2.0 * cfg.user_speed, cfg.dt)
            t1 = time.perf_counter()
            p.stepSimulation(physicsClientId=self.client)
            elapsed = time.perf_counter() - t1
            st.series.step_s.append(elapsed)
            simulation_s += elapsed
            tau += cfg.dt
            st.t += cfg.dt
        return simulation_s

    # ------------------------------------------------------------------ phases and events

    def _start_phase(self) -> None:
        """Plan the current phase's cloth-dependent motions (the user sees the cloth) and queue its events."""
        st, scene, phase = self.state, self.scene, self.phase
        st.phase_start, st.tick_in_phase = st.t, 0
        if self.script is not None:
            grippers = {k: g.position for k, g in scene.user.items()}
            self.script.plan_dynamic(phase, scene.cloth.positions, scene.user_side, grippers)
        st.pending = list(phase.events)

    def _end_phase(self) -> None:
        """Record the phase that ended; start the next one, or record the run's end."""
        st, scene, phase = self.state, self.scene, self.phase
        st.phases.append({"name": phase.name, "start": st.phase_start, "end": st.t})
        st.phase_end_error[phase.name] = scene.task.error(st.positions)
        if phase.name == self.scenario.final_grasp_phase:
            st.final_grasp = {k: g.grasped_nodes.tolist() for k, g in scene.user.items()}
        st.phase_index += 1
        if not self.done:
            self._start_phase()
            return
        x_end = scene.cloth.positions()
        if self.record_frames:
            st.frames.append(frame(st.t, phase.name, x_end, scene))
        st.corner_positions = {k: x_end[v].tolist() for k, v in scene.corners.items()}

    def _apply_event(self, ev: Event) -> dict[str, Any]:
        """Carry out one storyboard event; returns its record (also appended to the state's events)."""
        st = self.state
        record: dict[str, Any] = {"t": st.t}
        if ev.kind == "grasp":
            record.update(event=f"{ev.who} grasps", nodes=self.grasp(ev.who, ev.radius))
        elif ev.kind == "release" and ev.who == "robot":
            for g in self.scene.robot:
                g.release()
            record["event"] = "autonomous grippers release"
            st.controlled = False
        elif ev.kind == "release":
            self.release(ev.who)
            record["event"] = f"{ev.who} releases"
        elif ev.kind == "leave":  # back, away from the cloth
            st.leave_targets = [g.position + np.array([0.0, -0.15, 0.0]) for g in self.scene.robot]
            st.controlled = False
            return {**record, "event": "autonomous grippers leave"}  # reported, not recorded in the metrics
        else:
            raise dr_qp.InvalidInputError("event", "a grasp, release or leave", repr(ev))
        st.events.append(record)
        return record

    def _min_distance(self) -> float:
        """Smallest signed distance between an autonomous gripper and an obstacle, m (exact FCL)."""
        best = math.inf
        obstacle_set = self.scene.obstacle_set
        for g, shape in zip(self.scene.robot, self.shapes):
            for k, ob in enumerate(obstacle_set.obstacles):
                best = min(best, dr_qp.proximity(shape.fcl_object(g.pose), ob, g.pose[:3], k).distance)
        return best

    def close(self) -> None:
        """Disconnect the world (safe to call twice)."""
        if self.client is not None:
            close_world(self.client)
            self.client = None
