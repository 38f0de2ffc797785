"""The collaborative fold of the paper (Fig. 1), end to end in pybullet.

Per control tick: sense the cloth (simulation mesh + Box-Muller noise), build the symmetry
targets, call the ``dr_qp`` controller (pinv or QP, any formulation and solver), apply the
twists to the autonomous grippers over the simulator steps of the tick, and step the world.
The user follows the storyboard of :mod:`dr_qp_sim.user`.  The controller sees only the noisy cloth,
its own grippers' poses and the obstacles, never the user's grippers.

:func:`run_fold` returns a :class:`FoldResult` and, given a folder, writes ``metrics.json``,
``fold.png``, ``symmetry.png`` and ``fold.gif`` there, also when the run fails (the metrics then
carry the error and what was recorded up to it).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pybullet as p

import dr_qp
from dr_qp import Controller, SymmetryPlane, SymmetryTask

from .cloth import ClothSpec, default_grasp_radius, grid_faces, jaw_width, make_cloth, required_substeps
from .grippers import Gripper, move_towards
from .obstacles import create_obstacle
from .render import Scene, grid_quads, obstacle_mesh
from .sensing import SensingConfig, Sensor
from .user import PHASE_NAMES, OverstretchScript, UserScript
from .world import close_world, make_world

__all__ = [
    "FoldConfig",
    "FoldResult",
    "SimulationBlowUp",
    "StopRun",
    "TickHook",
    "Observer",
    "run_fold",
    "build_controller",
    "build_scene",
    "FoldScene",
    "default_obstacle",
    "write_outputs",
    "MODE_CHOICES",
    "SCENARIOS",
    "ROBOTS",
]

#: Modes as the command line names them: pinv, or QP with one of the two formulations.
MODE_CHOICES = ("pinv", "qp-paper", "qp-constrained")

#: What the user does: the paper's storyboard, or pulling its side further than the cloth allows.
SCENARIOS = ("fold", "overstretch")

#: Who drives the autonomous grippers: dr_qp, or a baseline (mirror the user's grippers, follow
#: their motion, or stand still).
ROBOTS = ("controller", "mirror", "follow", "still")


class SimulationBlowUp(dr_qp.DrQPError):
    """The simulation produced non-finite or absurd node speeds; the run stops.

    Attributes:
        time: simulated time of the detection, s.  speed: largest node speed seen, m/s.
    """

    def __init__(self, time: float, speed: float) -> None:
        self.time, self.speed = time, speed
        super().__init__(f"simulation blew up at t = {time:.3f} s: largest node speed {speed:.3g} m/s")


@dataclass(frozen=True)
class FoldConfig:
    """Everything a fold run depends on.  Units: m, s.

    Attributes:
        scenario: ``"fold"`` (the paper's storyboard, :class:`dr_qp_sim.user.UserScript`) or
            ``"overstretch"`` (the user pulls its side further than the cloth allows,
            :class:`dr_qp_sim.user.OverstretchScript`).
        nodes: nodes per cloth side (the reference scene: 45; default 25 runs a fold in well
            under a minute on two cores).
        side: cloth side, m (reference 0.5).
        mode: ``"pinv"`` or ``"qp"``.  formulation: ``"paper"`` or ``"constrained"`` (QP mode).
        solver: QP solver name (None: osqp).
        model: the controller's model by name (``dr_qp.Controller(model=...)``): ``"dr"``
            (diminishing rigidity with ``controller``'s k), ``"adaptive"``, ``"least-squares"``
            or ``"bandit"`` (the reference 60 arms with KF-MANB), ``"bandit-kfmandb"`` (with KF-MANDB).
        noise: sensing noise standard deviation per coordinate, m (the paper: 0.25 % of the
            side, :data:`dr_qp.PAPER_NOISE_FRACTION`).  The controller is told it
            (``ControllerConfig.sensing_noise``), as a pipeline knows its own sensor.
        seed: seed of the noise generator and of the model's draws (the bandit's, ``model_seed``).
        obstacle: put an obstacle on the autonomous grippers' mirrored path.
        dt: simulator step, s; control_period: control tick, s (a multiple of dt: the
            reference controlled every few simulator steps at 100 Hz).
        gain: symmetry gain, 1/s: desired point velocity = gain * (target - x).  1/(3 ticks):
            correcting the whole error in one tick oscillated in a prototype.
        allowed_stretch: largest allowed current/rest length of a structural pair: the fold
            fails if any pair ever exceeds it.
        corner_tolerance: the fold succeeds only if the four original corners end within this
            fraction of the side of one another.
        symmetry_limits: largest symmetry error (fraction of the side) allowed at the end of
            each phase in which the autonomous grippers hold the cloth; None: the defaults of
            :meth:`default_symmetry_limits` (the first fold and the re-grasp 2 %, the move to
            the plane 6 %; with sensing noise 3 % and 8 %).
        controller: overrides of :class:`dr_qp.ControllerConfig` on top of the library's
            defaults.  Default: this cloth's rigidity decay ``k_trans = k_rot = 20`` /m instead of
            the reference cloth's 14, chosen on tuning seeds 1 to 3 and confirmed on held-out
            seeds 100 to 119 (25 x 25, pinv; docs' folding page): with 20 the run without noise
            met every limit (14: the move to the plane ended at 6.6 %, above 6 %), and the corners
            ended together in 38 of 40 noisy runs (14: 29 of 40).
        cloth: overrides of :class:`dr_qp_sim.cloth.ClothSpec` (default: none).
        robot: ``"controller"`` (dr_qp drives the autonomous grippers) or a baseline that knows
            what the controller may not, the user's grippers: ``"mirror"`` moves each autonomous
            gripper to the mirror image of the user gripper holding the mirror of its corner (how
            much symmetry the grasps themselves allow), ``"follow"`` moves it by the same
            displacement as that user gripper, ``"still"`` keeps it where it is.
        corner_grasp: how each gripper holds its corner at the start: ``"jaw"`` (the nodes inside
            the gripper box's 3 x 3 cm footprint over the corner, :func:`dr_qp_sim.cloth.jaw_width`;
            4 nodes at 25 x 25, 9 at 45 x 45) or ``"radius"`` (every node within 2.5 cm of the
            corner, the harness before the jaw grasp: 3 nodes at 25 x 25).
        phase_time: duration of a moving phase, s (the paper's 4.5 s).
        user_speed: the scripted user's speed limit, m/s.
        weighting: row weights of the symmetry task: ``"error"`` (the reference: each row by
            ``|target - x|``) or ``"uniform"``.
        grasp_radius: radius of the user's re-grasps, m.
        final_grasp_radius: radius of the user's last re-grasp at the plane, m (the same as the
            other re-grasps).
        gif: write fold.gif; frame_period: time between recorded frames, s.
        gui: open the Bullet window.
        sensing: what is wrong with the camera beyond ``noise``: a
            :class:`dr_qp_sim.sensing.SensingConfig` or a dict of its fields (undeclared noise,
            outliers, dropout, camera occlusion, latency, stale frames; default none).
    """

    scenario: str = "fold"
    nodes: int = 25
    side: float = 0.5
    mode: str = "pinv"
    formulation: str = "paper"
    solver: str | None = None
    model: str = "dr"
    noise: float = 0.0
    seed: int = 0
    obstacle: bool = False
    dt: float = 0.005
    control_period: float = 0.01
    gain: float = 1.0 / 0.03
    allowed_stretch: float = 1.2
    corner_tolerance: float = 0.15
    symmetry_limits: dict[str, float] | None = None
    controller: dict[str, Any] = field(default_factory=lambda: {"k_trans": 20.0, "k_rot": 20.0})
    cloth: dict[str, Any] = field(default_factory=dict)
    robot: str = "controller"
    corner_grasp: str = "jaw"
    phase_time: float = 4.5
    user_speed: float = 0.18
    weighting: str = "error"
    grasp_radius: float = 0.035
    final_grasp_radius: float = 0.035
    gif: bool = True
    frame_period: float = 0.1
    gui: bool = False
    sensing: Any = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "sensing", SensingConfig.from_any(self.sensing))
        if int(self.nodes) != self.nodes or self.nodes < 5 or self.nodes % 2 == 0:
            raise dr_qp.InvalidInputError("nodes", "an odd integer >= 5 (a node column on the plane)", repr(self.nodes))
        for name in ("side", "dt", "control_period", "gain", "phase_time", "user_speed", "frame_period"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise dr_qp.InvalidInputError(name, "a positive number", repr(value))
        if not (isinstance(self.noise, (int, float)) and math.isfinite(self.noise) and self.noise >= 0):
            raise dr_qp.InvalidInputError("noise", "a standard deviation >= 0 (m)", repr(self.noise))
        ratio = self.control_period / self.dt
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise dr_qp.InvalidInputError("control_period", f"a multiple of dt = {self.dt}", repr(self.control_period))
        if self.mode not in dr_qp.MODES:
            raise dr_qp.InvalidInputError("mode", "'pinv' or 'qp'", repr(self.mode))
        if self.formulation not in dr_qp.FORMULATIONS:
            raise dr_qp.InvalidInputError("formulation", "'paper' or 'constrained'", repr(self.formulation))
        if self.scenario not in SCENARIOS:
            raise dr_qp.InvalidInputError("scenario", "one of " + ", ".join(map(repr, SCENARIOS)), repr(self.scenario))
        if self.corner_grasp not in ("jaw", "radius"):
            raise dr_qp.InvalidInputError("corner_grasp", "'jaw' or 'radius'", repr(self.corner_grasp))
        if self.model not in dr_qp.MODEL_NAMES:
            raise dr_qp.InvalidInputError(
                "model", "one of " + ", ".join(map(repr, dr_qp.MODEL_NAMES)), repr(self.model)
            )
        if self.robot not in ROBOTS:
            raise dr_qp.InvalidInputError("robot", "one of " + ", ".join(map(repr, ROBOTS)), repr(self.robot))
        if self.symmetry_limits is not None:
            bad = {k: v for k, v in self.symmetry_limits.items() if not (isinstance(v, (int, float)) and v > 0)}
            if bad or not set(self.symmetry_limits) <= set(PHASE_NAMES):
                raise dr_qp.InvalidInputError(
                    "symmetry_limits", "positive fractions of the side by phase name", repr(self.symmetry_limits)
                )

    @staticmethod
    def default_symmetry_limits(noise: float) -> dict[str, float]:
        """Symmetry error allowed at the end of each controlled phase, fraction of the side.

        The first fold and the re-grasp after it 2 % without noise and 3 % with noise; the move
        to the plane 6 % and 8 %.  Any noise counts as "with noise" (the limits are those for
        the paper's noise, also at 4 times it).
        """
        if noise > 0:
            return {"fold": 0.03, "regrasp_1": 0.03, "to_plane": 0.08}
        return {"fold": 0.02, "regrasp_1": 0.02, "to_plane": 0.06}

    @property
    def limits(self) -> dict[str, float]:
        """The symmetry limits that apply to this run (none in the over-stretch scenario)."""
        if self.scenario != "fold":
            return {}
        return (
            dict(self.symmetry_limits) if self.symmetry_limits is not None else self.default_symmetry_limits(self.noise)
        )

    @classmethod
    def from_mode(cls, mode: str, **kwargs: Any) -> FoldConfig:
        """Config from a command-line mode name (:data:`MODE_CHOICES`)."""
        if mode not in MODE_CHOICES:
            raise dr_qp.InvalidInputError("mode", "one of " + ", ".join(MODE_CHOICES), repr(mode))
        if mode == "pinv":
            return cls(mode="pinv", **kwargs)
        return cls(mode="qp", formulation=mode.split("-", 1)[1], **kwargs)

    @property
    def label(self) -> str:
        """``pinv``, ``qp-paper`` or ``qp-constrained``."""
        return "pinv" if self.mode == "pinv" else f"qp-{self.formulation}"


@dataclass
class FoldResult:
    """What a run measured (``metrics`` is what ``metrics.json`` holds)."""

    metrics: dict[str, Any]
    frames: list[dict[str, Any]]
    out: Path | None = None
    positions: Any = None  #: (N, 3) true node positions at the end of the run

    @property
    def success(self) -> bool:
        """Whether the fold succeeded (``metrics["success"]``)."""
        return bool(self.metrics.get("success"))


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


class _Recorder:
    """Time series and frames of a run."""

    def __init__(self) -> None:
        self.error: list[list[float]] = []
        self.stretch: list[list[float]] = []
        self.gamma: list[list[float]] = []
        self.obstacle: list[list[float]] = []
        self.tick_s: list[float] = []
        self.step_s: list[float] = []
        self.phases: list[dict[str, Any]] = []
        self.frames: list[dict[str, Any]] = []
        self.prediction: list[list[float]] = []
        self.rotation: list[float] = []
        self.fallbacks = 0
        self.damped_ticks = 0
        self.stretched_ticks = 0
        self.relaxed_ticks = 0
        self.events: list[dict[str, Any]] = []
        self.noise_estimate: list[list[float]] = []
        self.rejected = 0
        self.unknown_ticks = 0


def run_fold(
    config: FoldConfig | None = None,
    out: str | Path | None = None,
    *,
    progress: bool = True,
    hook: TickHook | None = None,
    keep_previous: bool = True,
    observer: Observer | None = None,
) -> FoldResult:
    """Run the collaborative fold (or the over-stretch scenario) once.

    Args:
        config: the run's :class:`FoldConfig` (default: ``FoldConfig()``).
        out: folder for ``metrics.json``, ``fold.png``, ``symmetry.png`` and ``fold.gif``
            (created); None writes nothing.
        progress: show a progress bar on the terminal.
        keep_previous: write through a temporary folder beside ``out`` and put it in place only
            when the run completed (:func:`write_outputs_atomically`); a failed or interrupted
            run leaves ``out`` as it was and writes its metrics to
            :func:`incomplete_metrics_path`.  False writes straight into ``out``, a failed run's
            metrics and figures included (a sweep worker's fresh folder).
        hook: optional :data:`TickHook`, called every control tick (used by :mod:`dr_qp_sim.probe`);
            raising :class:`StopRun` ends the run early, which is recorded (``stopped``) and
            not an error.
        observer: optional :data:`Observer`, called once before the first tick and after every
            tick with the true cloth and the grippers (used by :mod:`dr_qp_sim.web` to show the run).

    Returns:
        A :class:`FoldResult`.  A blow-up or a controller error is recorded in the metrics
        (``error``), written to ``out``, and then raised.
    """
    cfg = config or FoldConfig()
    rec = _Recorder()
    wall0 = time.perf_counter()
    spec = ClothSpec(side=cfg.side, n=cfg.nodes, **cfg.cloth)
    substeps = required_substeps(spec, cfg.dt)
    client = make_world(cfg.dt, substeps, gui=cfg.gui)
    error: BaseException | None = None
    state: dict[str, Any] = {"t": 0.0}
    try:
        _run(cfg, client, spec, rec, state, progress, hook, observer)
    except StopRun:
        state["stopped"] = True
    except BaseException as exc:  # record, write, then raise
        error = exc
    finally:
        bar = state.pop("bar", None)
        if bar is not None:  # before anything says why the run ended
            bar.close()
        close_world(client)
    metrics = _metrics(cfg, rec, state, substeps, time.perf_counter() - wall0, error)
    result = FoldResult(metrics, rec.frames, Path(out) if out is not None else None, state.get("positions"))
    if out is not None and not keep_previous:
        write_outputs(result, Path(out), gif=cfg.gif)
    elif out is not None and error is None:
        write_outputs_atomically(result, Path(out), gif=cfg.gif)
    elif out is not None:  # the previous outputs stay; what this run recorded goes beside them
        write_incomplete_metrics(result.metrics, Path(out))
    if error is not None:
        raise error
    return result


def incomplete_metrics_path(out: str | Path) -> Path:
    """Where a failed or interrupted run into ``out`` writes what it recorded.

    ``<out>.incomplete-metrics.json`` beside the folder (``runs/fold`` ->
    ``runs/fold.incomplete-metrics.json``), never inside it.
    """
    out = Path(out)
    return out.parent / f"{out.name}.incomplete-metrics.json"


def write_incomplete_metrics(metrics: dict[str, Any], out: Path) -> Path:
    """Write a failed run's metrics to :func:`incomplete_metrics_path` (the folder is not touched)."""
    path = incomplete_metrics_path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(metrics, f, indent=1, default=_json_default)
    os.replace(tmp, path)
    return path


def write_outputs_atomically(result: FoldResult, out: Path, *, gif: bool = True) -> None:
    """:func:`write_outputs` into a temporary folder beside ``out``, then put it in ``out``'s place.

    The previous outputs in ``out`` are replaced only once the new ones are complete, so a run
    that fails while writing (a full disk, a Ctrl-C during the GIF) leaves them as they were.
    An ``<out>.incomplete-metrics.json`` of an earlier failed run is removed.
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    old = out.parent / f".{out.name}.old-{os.getpid()}"
    try:
        write_outputs(result, tmp, gif=gif)
        if out.exists():
            os.replace(out, old)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old.exists() and not out.exists():
            os.replace(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)
    incomplete_metrics_path(out).unlink(missing_ok=True)


class StopRun(Exception):
    """Raised by a tick hook to end a run early (not an error: the metrics say ``stopped``)."""


#: A tick hook: ``hook(t, sensed, robot, twists, controller) -> twists`` is called every control
#: tick with the twists about to be applied (G, 6); it may return others or raise StopRun.
TickHook = Callable[[float, np.ndarray, list[Gripper], np.ndarray, Controller], np.ndarray]

#: An observer: ``observer(t, phase, positions, user, robot)`` with the simulated time (s), the
#: phase's name, the true node positions (N, 3) in m and the user's and the autonomous grippers;
#: it only looks (a viewer), and its return value is ignored.
Observer = Callable[[float, str, np.ndarray, list[Gripper], list[Gripper]], None]


def _make_script(cfg: FoldConfig, side: float, top: float) -> Any:
    if cfg.scenario == "overstretch":
        return OverstretchScript(side, top, speed=cfg.user_speed)
    return UserScript(
        side,
        top,
        phase_time=cfg.phase_time,
        speed=cfg.user_speed,
        grasp_radius=cfg.grasp_radius,
        final_grasp_radius=cfg.final_grasp_radius,
    )


@dataclass
class FoldScene:
    """The fold's world at its start, as :func:`build_scene` sets it up.

    Attributes:
        cloth: the :class:`dr_qp_sim.cloth.Cloth`.
        user: the user's grippers by name, ``"A"`` (top-left corner) and ``"B"`` (bottom-left).
        robot: the autonomous grippers ``R0`` (top-right corner) and ``R1`` (bottom-right).
        plane: the plane of symmetry between the user's and the autonomous grippers.
        task: the :class:`dr_qp.SymmetryTask` on the cloth's rest positions.
        obstacles: the obstacles (the default ball with ``cfg.obstacle``, else none); obstacle_set:
            them as a :class:`dr_qp.ObstacleSet`.
        user_side: (K,) indices of the user-side nodes at rest.
        corners: the cloth's corner nodes by name.
        user_start: (3,) start position of each user gripper, m; robot_start: of each autonomous one.
        obstacle_bodies: pybullet body id of each obstacle.
    """

    cloth: Any
    user: dict[str, Gripper]
    robot: list[Gripper]
    plane: SymmetryPlane
    task: SymmetryTask
    obstacles: tuple[dr_qp.Obstacle, ...]
    obstacle_set: dr_qp.ObstacleSet
    user_side: np.ndarray
    corners: dict[str, int]
    user_start: dict[str, np.ndarray]
    robot_start: list[np.ndarray]
    obstacle_bodies: list[int] = field(default_factory=list)


def build_scene(cfg: FoldConfig, client: int, spec: ClothSpec) -> FoldScene:
    """Load the cloth, the four grippers holding its corners and the obstacles into a world.

    Args:
        cfg: the run's configuration (``corner_grasp``, ``obstacle``, ``gain``, ``weighting``).
        client: pybullet client id of a world made by :func:`dr_qp_sim.world.make_world` with
            enough substeps for ``spec``.
        spec: the cloth.

    Returns:
        The :class:`FoldScene`: every gripper holds its corner, the cloth rests on its grid.
    """
    cloth = make_cloth(client, spec)
    L, top = spec.side, spec.top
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
    obstacles: tuple[dr_qp.Obstacle, ...] = (default_obstacle(L, top),) if cfg.obstacle else ()
    obstacle_bodies = [create_obstacle(client, ob, cloth=cloth) for ob in obstacles]
    plane = SymmetryPlane.between([g.position for g in user.values()], [g.position for g in robot])
    user_start = {k: g.position for k, g in user.items()}
    robot_start = [g.position for g in robot]
    task = SymmetryTask(rest, plane, gain=cfg.gain, weighting=cfg.weighting)
    user_side = np.flatnonzero(plane.signed_distance(rest) < -1e-9)
    obstacle_set = dr_qp.ObstacleSet(obstacles)
    return FoldScene(
        cloth,
        user,
        robot,
        plane,
        task,
        obstacles,
        obstacle_set,
        user_side,
        corners,
        user_start,
        robot_start,
        obstacle_bodies,
    )


def _run(
    cfg: FoldConfig,
    client: int,
    spec: ClothSpec,
    rec: _Recorder,
    state: dict[str, Any],
    progress: bool,
    hook: TickHook | None = None,
    observer: Observer | None = None,
) -> None:
    scene = build_scene(cfg, client, spec)
    cloth, user, robot, plane, task = scene.cloth, scene.user, scene.robot, scene.plane, scene.task
    obstacles, obstacle_set, user_side = scene.obstacles, scene.obstacle_set, scene.user_side
    corners, user_start, robot_start = scene.corners, scene.user_start, scene.robot_start
    L, top = spec.side, spec.top
    state["initial_grasp_sizes"] = [len(g.grasped_nodes) for g in (*user.values(), *robot)]
    controller = build_controller(cfg, cloth, robot)
    state["controller_config"] = controller.config.to_dict()
    state["solver"] = controller.solver
    state["stretch_pairs"] = len(controller.pairs)
    rng = np.random.default_rng(cfg.seed)
    sensor = Sensor(
        cfg.sensing, cfg.noise, rng, cfg.seed, faces=grid_faces(spec.n), rest_points=cloth.rest_points, client=client
    )
    state["sensor"] = sensor
    picture = Scene(
        grid_quads(spec.n), task.robot_nodes, task.user_nodes, plane, L, obstacle_mesh(obstacles), robot[0].half_extents
    )
    script = _make_script(cfg, L, top)
    phases = script.phases()
    state["phase_names"] = [ph.name for ph in phases]
    steps_per_tick = int(round(cfg.control_period / cfg.dt))
    total = sum(ph.duration for ph in phases)
    bar = _progress(total, progress, cfg.label)
    state["bar"] = bar  # closed by run_fold also when the run ends early
    x_prev = cloth.positions()
    if observer is not None:
        observer(0.0, phases[0].name, x_prev, list(user.values()), robot)
    t = 0.0
    controlled = True
    leave_targets: list[np.ndarray] | None = None
    next_frame = 0.0
    twists = np.zeros((2, 6))
    last: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None  # sensed, poses, twists, weights
    for phase in phases:
        start = t
        script.plan_dynamic(phase, cloth.positions, user_side, {k: g.position for k, g in user.items()})
        events = list(phase.events)
        n_ticks = int(round(phase.duration / cfg.control_period))
        for tick in range(n_ticks):
            tau = tick * cfg.control_period
            while events and events[0].time <= tau + 1e-9:
                ev = events.pop(0)
                controlled, leave_targets = _apply_event(ev, user, robot, cloth, controlled, leave_targets, rec, t)
            x_true = x_prev  # read at the end of the last tick; events do not move nodes
            active = controlled and phase.control
            if active:
                # the pipeline of docs' Sensing page: the controller's estimate feeds the task
                sensed = controller.track(sensor.read(x_true))
                velocity, weights = task.command(sensed)
                poses = np.stack([g.pose for g in robot])
                if last is not None and cfg.robot == "controller":  # the model's one-step prediction
                    predicted = cfg.control_period * controller.predict(np.nan_to_num(last[0]), last[1], last[2])
                    moved = sensed - last[0]
                    unseen = np.isnan(moved[:, 0])  # a point unseen now or then tells nothing
                    error = dr_qp.prediction_error(
                        np.where(unseen[:, None], 0.0, predicted),
                        np.where(unseen[:, None], 0.0, moved),
                        np.where(unseen, 0.0, last[3]),
                    )
                    rec.prediction.append([t, error])
                t0 = time.perf_counter()
                cmd = controller.step(sensed, poses, velocity, weights, obstacle_set)
                rec.tick_s.append(time.perf_counter() - t0)
                twists = cmd.twists
                rec.gamma.append([t, *cmd.gamma.tolist()])
                rec.fallbacks += int(cmd.fallback_used)
                rec.damped_ticks += int(cmd.damped)
                rec.stretched_ticks += int(cmd.stretched_pairs > 0)
                rec.relaxed_ticks += int(bool(cmd.relaxed_rows))
                if cmd.sensing is not None:
                    rec.noise_estimate.append([t, cmd.sensing.noise_estimate, cmd.sensing.noise])
                    rec.rejected += cmd.sensing.rejected
                    rec.unknown_ticks += int(cmd.sensing.unknown > 0)
                rec.rotation.append(float(np.abs(twists[:, 3:]).max()))
                if hook is not None:
                    twists = np.asarray(hook(t, sensed, robot, twists, controller), dtype=np.float64)
                last = (sensed, poses, twists, weights)
            else:
                twists = np.zeros((2, 6))
                last = None
            if obstacles:
                rec.obstacle.append([t, _min_distance(robot, controller, obstacle_set)])
            rec.error.append([t, task.error(x_true)])
            rec.stretch.append([t, float(cloth.stretch(x_true).max())])
            if t + 1e-9 >= next_frame:
                rec.frames.append(_frame(t, phase.name, x_true, user, robot, task, picture))
                next_frame += cfg.frame_period
            for _ in range(steps_per_tick):
                if active and cfg.robot in ("mirror", "follow"):
                    # the baselines that know the user's grippers: R0 goes with A, R1 with the user
                    # gripper that holds the mirror image of its corner (B, then A once B lets go)
                    r1_user = "A" if any(e["event"] == "B releases" for e in rec.events) else "B"
                    for g, start_g, who in zip(robot, robot_start, ("A", r1_user)):
                        if cfg.robot == "mirror":
                            target = plane.reflect(user[who].position)
                        else:
                            target = start_g + user[who].position - user_start[who]
                        move_towards(g, target, 2.0 * cfg.user_speed, cfg.dt)
                elif active and cfg.robot == "still":
                    pass
                elif active:
                    for g, tw in zip(robot, twists):
                        g.apply_twist(tw, cfg.dt)
                elif leave_targets is not None:
                    for g, target in zip(robot, leave_targets):
                        move_towards(g, target, 0.2, cfg.dt)
                for name, g in user.items():
                    motion = phase.motions.get(name)
                    if motion is not None:
                        move_towards(g, motion.position(tau + cfg.dt), 2.0 * cfg.user_speed, cfg.dt)
                t1 = time.perf_counter()
                p.stepSimulation(physicsClientId=client)
                rec.step_s.append(time.perf_counter() - t1)
                tau += cfg.dt
                t += cfg.dt
            x_now = cloth.positions()
            speed = float(np.max(np.linalg.norm(x_now - x_prev, axis=1))) / cfg.control_period
            if not math.isfinite(speed) or speed > 20.0:
                state["t"] = t
                raise SimulationBlowUp(t, speed)
            x_prev = x_now
            if observer is not None:
                observer(t, phase.name, x_now, list(user.values()), robot)
            state["t"] = t
            state["positions"] = x_now
            bar.update(cfg.control_period)
            if tick % 20 == 0 and rec.error:
                bar.set_postfix(phase=phase.name, err=f"{100 * rec.error[-1][1] / L:.1f}%", refresh=False)
        rec.phases.append({"name": phase.name, "start": start, "end": t})
        if phase.name == "regrasp_2":
            state["final_grasp"] = {k: g.grasped_nodes.tolist() for k, g in user.items()}
    bar.close()
    x_end = cloth.positions()
    rec.frames.append(_frame(t, phases[-1].name, x_end, user, robot, task, picture))
    state["corner_positions"] = {k: x_end[v].tolist() for k, v in corners.items()}


def build_controller(cfg: FoldConfig, cloth: Any, robot: list[Gripper]) -> Controller:
    """The fold's controller for the autonomous grippers ``robot`` on ``cloth``.

    The library's defaults, told what a pipeline knows about its own setup: the sensing noise
    (``sensing_noise = cfg.noise``, 0 with ``sensing.undeclared``), the camera's latency
    (``sensing_latency``), the control period, and that it runs in simulated time
    (``solver_time_limit = None``: the simulation waits for the controller, and a wall-clock
    limit made a run depend on the machine's load: an osqp tick of the over-stretch scenario
    took 74 ms on a loaded machine and failed the run); then ``cfg.controller`` on top.
    The stretch pairs are the library's default for that noise (the 4-neighbours of the grid
    without noise).
    """
    overrides: dict[str, Any] = {
        "sensing_noise": 0.0 if cfg.sensing.undeclared else cfg.noise,
        "sensing_latency": cfg.sensing.latency * cfg.control_period,
        "control_period": cfg.control_period,
        "solver_time_limit": None,
        "model_seed": cfg.seed,  # the bandit's draws follow the run's seed, as the noise does
    }
    overrides.update(cfg.controller)
    return Controller(
        cloth.rest_points,
        [g.grasped_nodes for g in robot],
        mode=cfg.mode,
        formulation=cfg.formulation,
        solver=cfg.solver,
        model=cfg.model,
        gripper_shapes=dr_qp.GripperShape(tuple(robot[0].half_extents)),
        **overrides,
    )


def _apply_event(ev, user, robot, cloth, controlled, leave_targets, rec, t):  # type: ignore[no-untyped-def]
    """Carry out one storyboard event."""
    if ev.kind == "grasp":
        nodes = user[ev.who].grasp(cloth, ev.radius)
        rec.events.append({"t": t, "event": f"{ev.who} grasps", "nodes": len(nodes)})
    elif ev.kind == "release" and ev.who == "robot":
        for g in robot:
            g.release()
        rec.events.append({"t": t, "event": "autonomous grippers release"})
        controlled = False
    elif ev.kind == "release":
        user[ev.who].release()
        rec.events.append({"t": t, "event": f"{ev.who} releases"})
    elif ev.kind == "leave":
        leave_targets = [g.position + np.array([0.0, -0.15, 0.0]) for g in robot]  # back, away from the cloth
        controlled = False
    return controlled, leave_targets


def _min_distance(robot: list[Gripper], controller: Controller, obstacle_set: dr_qp.ObstacleSet) -> float:
    """Smallest signed distance between an autonomous gripper and an obstacle, m (exact FCL)."""
    best = math.inf
    for g, shape in zip(robot, controller.gripper_shapes):
        for k, ob in enumerate(obstacle_set.obstacles):
            best = min(best, dr_qp.proximity(shape.fcl_object(g.pose), ob, g.pose[:3], k).distance)
    return best


def _frame(t, phase, x, user, robot, task, scene) -> dict[str, Any]:  # type: ignore[no-untyped-def]
    """One recorded frame: what :mod:`dr_qp_sim.figures` draws (arrays only, no per-node loop).

    Keys: ``t`` (s), ``phase``, ``points`` (N, 3) float32 m, ``errors`` (M,) float32 m (each
    autonomous-side node's distance to its mirrored user-side node, in ``scene.robot_nodes``
    order), ``user`` and ``robot`` (G, 7) gripper poses ``[x, y, z, qx, qy, qz, qw]``, and
    ``scene``, the run's :class:`~dr_qp_sim.render.Scene` (one object shared by every frame).
    """
    return {
        "t": t,
        "phase": phase,
        "points": x.astype(np.float32),
        "errors": task.errors(x).astype(np.float32),
        "user": np.stack([g.pose for g in user.values()]),
        "robot": np.stack([g.pose for g in robot]),
        "scene": scene,
    }


class _NoBar:
    def update(self, _: float) -> None: ...
    def set_postfix(self, **_: Any) -> None: ...
    def close(self) -> None: ...


def _progress(total: float, enabled: bool, label: str) -> Any:
    if not enabled:
        return _NoBar()
    from tqdm import tqdm

    return tqdm(
        total=round(total, 3),
        unit="sim s",
        desc=f"fold {label}",
        mininterval=0.5,
        bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} sim s [{elapsed}<{remaining}]{postfix}",
    )


def _phase_symmetry(rec: _Recorder, side: float) -> dict[str, dict[str, float]]:
    """Symmetry error at the end of each phase, and its maximum and mean over it, fractions of the side."""
    out: dict[str, dict[str, float]] = {}
    err = rec.error
    times = np.array([e[0] for e in err]) if err else np.zeros(0)
    values = np.array([e[1] for e in err]) if err else np.zeros(0)
    for ph in rec.phases:
        inside = (times >= ph["start"] - 1e-9) & (times < ph["end"] - 1e-9)
        end = _value_at(err, ph["end"])
        if end is None or not inside.any():
            continue
        out[ph["name"]] = {
            "end": end / side,
            "max": float(values[inside].max()) / side,
            "mean": float(values[inside].mean()) / side,
        }
    return out


def _prediction_summary(rec: _Recorder) -> dict[str, Any]:
    """Median relative error of the model's one-step prediction, overall and per phase."""
    pred = [(t, e) for t, e in rec.prediction if math.isfinite(e)]
    per_phase = {}
    for ph in rec.phases:
        vals = [e for t, e in pred if ph["start"] - 1e-9 <= t < ph["end"] - 1e-9]
        if vals:
            per_phase[ph["name"]] = float(np.median(vals))
    return {
        "median": float(np.median([e for _, e in pred])) if pred else None,
        "per_phase": per_phase,
        "series": [[round(t, 4), e] for t, e in pred[::5]],
    }


def _metrics(
    cfg: FoldConfig, rec: _Recorder, state: dict[str, Any], substeps: int, wall: float, error: BaseException | None
) -> dict[str, Any]:
    L = cfg.side
    err = rec.error
    phase_end = {ph["name"]: _value_at(err, ph["end"]) for ph in rec.phases}
    phase_symmetry = _phase_symmetry(rec, L)
    controlled_end = next((ph["end"] for ph in rec.phases if ph["name"] == "to_plane"), None)
    final_error = _value_at(err, controlled_end) if controlled_end is not None else (err[-1][1] if err else None)
    max_stretch = max((s for _, s in rec.stretch), default=None)
    corners = state.get("corner_positions")
    spread = None
    if corners:
        c = np.array(list(corners.values()))
        spread = float(max(np.linalg.norm(a - b) for a in c for b in c))
    names = state.get("phase_names", [])
    complete = error is None and not state.get("stopped") and len(rec.phases) == len(names) > 0
    stretch_ok = max_stretch is not None and max_stretch <= cfg.allowed_stretch
    limits = cfg.limits
    symmetry_ok = {k: phase_symmetry.get(k, {}).get("end", math.inf) <= v for k, v in limits.items()}
    checks: dict[str, bool] = {"completed": complete, "stretch_within_limit": stretch_ok}
    if cfg.scenario == "fold":
        checks["corners_together"] = spread is not None and spread <= cfg.corner_tolerance * L
        checks["symmetry_within_limits"] = all(symmetry_ok.values())
    min_obstacle = min((d for _, d in rec.obstacle), default=None) if cfg.obstacle else None
    controller_cfg = state.get("controller_config") or {}
    return {
        "success": bool(all(checks.values())),
        "success_checks": checks,
        "error": None if error is None else f"{type(error).__name__}: {error}",
        "stopped": bool(state.get("stopped", False)),
        "scenario": cfg.scenario,
        "mode": cfg.label,
        "robot": cfg.robot,
        "solver": state.get("solver"),
        "cloth_side": L,
        "nodes": cfg.nodes,
        "noise": cfg.noise,
        "seed": cfg.seed,
        "phase_symmetry": phase_symmetry,
        "symmetry_limits": limits,
        "symmetry_within_limits": symmetry_ok,
        "final_symmetry_error": final_error,
        "final_symmetry_error_fraction": None if final_error is None else final_error / L,
        "phase_end_symmetry_error": phase_end,
        "phase1_symmetry_error_fraction": None if phase_end.get("fold") is None else phase_end["fold"] / L,
        "symmetry_error": [[round(t, 4), e] for t, e in err],
        "max_stretch_ratio": max_stretch,
        "allowed_stretch": cfg.allowed_stretch,
        "stretch_ratio": [[round(t, 4), s] for t, s in rec.stretch[::5]],
        "stretching_avoidance": bool(controller_cfg.get("stretching_avoidance", True)),
        "collision_avoidance": bool(controller_cfg.get("collision_avoidance", True)),
        "sensing": _sensing_summary(state, rec),
        "stretched_ticks": rec.stretched_ticks,
        "relaxed_ticks": rec.relaxed_ticks,
        "stretch_pairs": state.get("stretch_pairs"),
        "min_obstacle_distance": min_obstacle,
        "max_gamma": max((max(g[1:]) for g in rec.gamma), default=0.0),
        "gamma": [[round(g[0], 4), *g[1:]] for g in rec.gamma[::5]],
        "max_angular_speed": max(rec.rotation, default=0.0),
        "prediction_error": _prediction_summary(rec),
        "corner_spread": spread,
        "corner_spread_fraction": None if spread is None else spread / L,
        "corner_positions": corners,
        "initial_grasp_sizes": state.get("initial_grasp_sizes"),
        "final_grasp_sizes": {k: len(v) for k, v in state.get("final_grasp", {}).items()},
        "phases": rec.phases,
        "events": rec.events,
        "controller_tick_ms": 1e3 * float(np.median(rec.tick_s)) if rec.tick_s else None,
        "sim_step_ms": 1e3 * float(np.median(rec.step_s)) if rec.step_s else None,
        "controller_ticks": len(rec.tick_s),
        "damped_ticks": rec.damped_ticks,
        "fallback_ticks": rec.fallbacks,
        "sim_time_s": state.get("t", 0.0),
        "wall_time_s": wall,
        "substeps": substeps,
        "config": {**asdict(cfg), "controller_config": state.get("controller_config")},
        "versions": {"dr_qp": dr_qp.__version__, "pybullet": _pybullet_version(), "numpy": np.__version__},
    }


def _sensing_summary(state: dict[str, Any], rec: _Recorder) -> dict[str, Any]:
    """The ``sensing`` block: the camera's faults, what they did, and what the controller made of them."""
    sensor = state.get("sensor")
    out: dict[str, Any] = sensor.summary() if sensor is not None else {}
    est = np.array([e for _, e, _ in rec.noise_estimate], dtype=float)
    used = np.array([u for _, _, u in rec.noise_estimate], dtype=float)
    finite = est[np.isfinite(est)]
    out["noise_estimate"] = (
        {
            "median": float(np.median(finite)),
            "p5": float(np.percentile(finite, 5)),
            "p95": float(np.percentile(finite, 95)),
        }
        if finite.size
        else None
    )
    out["noise_used_max"] = float(used.max()) if used.size else None
    out["rejected_points"] = rec.rejected
    out["ticks_with_unknown_points"] = rec.unknown_ticks
    out.pop("latency_s", None)
    return out


def _value_at(series: list[list[float]], t: float | None) -> float | None:
    if not series or t is None:
        return None
    times = np.array([s[0] for s in series])
    k = int(np.clip(np.searchsorted(times, t - 1e-9) - 1, 0, len(series) - 1))
    return float(series[k][1])


def _pybullet_version() -> str:
    from importlib.metadata import version

    try:
        return version("pybullet")
    except Exception:  # pragma: no cover
        return "unknown"


def write_outputs(result: FoldResult, out: Path, *, gif: bool = True) -> None:
    """Write ``metrics.json`` (always) and the figures (when frames were recorded)."""
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "metrics.json", "w", encoding="utf-8") as f:
        json.dump(result.metrics, f, indent=1, default=_json_default)
    if result.frames:
        from .figures import animation, fold_strip, symmetry_plot

        fold_strip(result, out / "fold.png")
        symmetry_plot(result.metrics, out / "symmetry.png")
        if gif:
            animation(result, out / "fold.gif")


def _json_default(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer)):
        return value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return str(value)
