"""What a run depends on: :class:`FoldConfig`, the names it accepts, and the blow-up it can end in.

Pure data (no pybullet): the command line reads its defaults before pybullet is imported.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import dr_qp

from .scenarios import SCENARIO_NAMES, controller_defaults
from .sensing import SensingConfig
from .user import PHASE_NAMES

if TYPE_CHECKING:  # pragma: no cover
    from .cloth import ClothSpec

__all__ = ["FoldConfig", "SimulationBlowUp", "MODE_CHOICES", "ROBOTS", "BLOW_UP_SPEED", "WORKSPACE", "QUARTER_LIMIT"]

#: Modes as the command line names them: pinv, or QP with one of the two formulations.
MODE_CHOICES = ("pinv", "qp-paper", "qp-constrained")

#: Who drives the autonomous grippers: dr_qp, or a baseline (mirror the user's grippers, follow
#: their motion, or stand still).
ROBOTS = ("controller", "mirror", "follow", "still")
#: FoldConfig.stretching_limit's choices.
STRETCHING_LIMITS = ("rows", "cone", "both")

#: How the user's grippers take the corners (:attr:`FoldConfig.corner_grasp`).
CORNER_GRASPS = ("jaw", "radius")


def one_of(name: str, value: Any, choices: Sequence[str]) -> str:
    """``value`` if it is one of ``choices``, else an :class:`~dr_qp.InvalidInputError` naming ``name``."""
    if value not in choices:
        raise dr_qp.InvalidInputError(name, "one of " + ", ".join(map(repr, choices)), repr(value))
    return str(value)


#: Default largest ``quarter_error`` of a folded cloth, fraction of the side (FoldConfig.quarter_limit).
QUARTER_LIMIT = 0.15

#: Node speed above which the simulation counts as blown up, m/s.
BLOW_UP_SPEED = 20.0

#: Bound of every node coordinate, m: a node beyond it counts as a blow-up.
WORKSPACE = 5.0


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
        scenario: the run's scenario by name, one of :data:`dr_qp_sim.scenarios.SCENARIO_NAMES`:
            ``"fold"`` (the paper's storyboard, :class:`dr_qp_sim.user.UserScript`),
            ``"overstretch"`` (the user pulls its side further than the cloth allows,
            :class:`dr_qp_sim.user.OverstretchScript`) or ``"obstacle"`` (the fold with the
            obstacle of :func:`dr_qp_sim.scene.default_obstacle`).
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
        obstacle: put an obstacle on the autonomous grippers' mirrored path (any scenario; the
            ``"obstacle"`` scenario has it whatever this says).
        dt: simulator step, s; control_period: control tick, s (a multiple of dt: the
            reference controlled every few simulator steps at 100 Hz).
        gain: symmetry gain, 1/s: desired point velocity = gain * (target - x).  1/(3 ticks):
            correcting the whole error in one tick oscillated in a prototype.
        allowed_stretch: largest allowed current/rest length of a structural pair: the fold
            fails if any pair ever exceeds it.
        corner_tolerance: the fold succeeds only if the four original corners end within this
            fraction of the side of one another (10 %).
        symmetry_limits: largest symmetry error (fraction of the side, the mean over a phase's
            last 0.2 s) allowed at the end of the phases that decide success; None: the
            defaults of :meth:`default_symmetry_limits` (the first fold and the re-grasp 2 %,
            3 % with sensing noise).  The move to the plane is measured and not limited: even
            the mirror baseline ends it 14 % off (docs' folding page, "When is the cloth folded").
        quarter_limit: the fold succeeds only if its ``quarter_error`` at the end (the mean
            distance of a node to the centroid of its four mates, fraction of the side,
            :func:`dr_qp_sim.metrics.fold_quality`) is at most this; chosen by looking at
            rendered runs near it (docs' folding page).
        mirror_ratio: ... and at most this times the mirror baseline's ``quarter_error`` on the
            same scene (what the grasps themselves allow, :mod:`dr_qp_sim.reference`).
        mirror_reference: measure the mirror baseline (once per scene, cached) to judge the
            fold against it; False leaves that check out of the success rule (recorded as such).
        controller: overrides of :class:`dr_qp.ControllerConfig` on top of the library's
            defaults.  Default: this cloth's rigidity decay ``k_trans = k_rot = 20`` /m instead of
            the reference cloth's 14, chosen on tuning seeds 1 to 3 and confirmed on held-out
            seeds 100 to 119 (25 x 25, pinv; docs' folding page): with 20 the run without noise
            met every limit (14: the move to the plane ended at 6.6 %, above 6 %), and the corners
            ended together in 38 of 40 noisy runs (14: 29 of 40).  None (the default) is the
            scenario's own (:func:`dr_qp_sim.scenarios.controller_defaults`): the fold's k above
            for the fold, the over-stretch and the obstacle scenarios, the reference's k, beta
            and stretching threshold for the coverage tasks.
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
        stretching_limit: the constrained formulation's stretching limit: ``"rows"`` (the
            library's rows on over-stretched pairs), ``"cone"`` (smmap's stretching cone instead,
            :class:`dr_qp.StretchingCone` with the scenario's cosine and the stretching
            threshold as its factor) or ``"both"``; the other formulations have no rows.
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
    corner_tolerance: float = 0.10
    symmetry_limits: dict[str, float] | None = None
    quarter_limit: float = QUARTER_LIMIT
    mirror_ratio: float = 1.1
    mirror_reference: bool = True
    controller: dict[str, Any] | None = None
    cloth: dict[str, Any] = field(default_factory=dict)
    robot: str = "controller"
    corner_grasp: str = "jaw"
    phase_time: float = 4.5
    user_speed: float = 0.18
    weighting: str = "error"
    stretching_limit: str = "rows"
    grasp_radius: float = 0.035
    final_grasp_radius: float = 0.035
    gif: bool = True
    frame_period: float = 0.1
    gui: bool = False
    sensing: Any = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "sensing", SensingConfig.from_any(self.sensing))
        if self.controller is None and self.scenario in SCENARIO_NAMES:
            object.__setattr__(self, "controller", controller_defaults(self.scenario))
        if int(self.nodes) != self.nodes or self.nodes < 5 or self.nodes % 2 == 0:
            raise dr_qp.InvalidInputError("nodes", "an odd integer >= 5 (a node column on the plane)", repr(self.nodes))
        for name in (
            "side",
            "dt",
            "control_period",
            "gain",
            "phase_time",
            "user_speed",
            "frame_period",
            "quarter_limit",
            "mirror_ratio",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise dr_qp.InvalidInputError(name, "a positive number", repr(value))
        if not (isinstance(self.noise, (int, float)) and math.isfinite(self.noise) and self.noise >= 0):
            raise dr_qp.InvalidInputError("noise", "a standard deviation >= 0 (m)", repr(self.noise))
        ratio = self.control_period / self.dt
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise dr_qp.InvalidInputError("control_period", f"a multiple of dt = {self.dt}", repr(self.control_period))
        for name, choices in (
            ("mode", dr_qp.MODES),
            ("formulation", dr_qp.FORMULATIONS),
            ("scenario", SCENARIO_NAMES),
            ("stretching_limit", STRETCHING_LIMITS),
            ("corner_grasp", CORNER_GRASPS),
            ("model", dr_qp.MODEL_NAMES),
            ("robot", ROBOTS),
        ):
            one_of(name, getattr(self, name), choices)
        if self.symmetry_limits is not None:
            bad = {k: v for k, v in self.symmetry_limits.items() if not (isinstance(v, (int, float)) and v > 0)}
            if bad or not set(self.symmetry_limits) <= set(PHASE_NAMES):
                raise dr_qp.InvalidInputError(
                    "symmetry_limits", "positive fractions of the side by phase name", repr(self.symmetry_limits)
                )

    @staticmethod
    def default_symmetry_limits(noise: float) -> dict[str, float]:
        """Symmetry error allowed at the end of each controlled phase, fraction of the side.

        The first fold and the re-grasp after it 2 % without noise and 3 % with noise.  Any
        noise counts as "with noise" (the limits are those for the paper's noise, also at 4
        times it).  The move to the plane has no limit (:class:`FoldConfig`, ``symmetry_limits``).
        """
        if noise > 0:
            return {"fold": 0.03, "regrasp_1": 0.03}
        return {"fold": 0.02, "regrasp_1": 0.02}

    @property
    def limits(self) -> dict[str, float]:
        """The symmetry limits that apply to this run: its scenario's (none in the over-stretch scenario).

        :meth:`dr_qp_sim.scenarios.base.Scenario.symmetry_limits` (imports the scenario's module).
        """
        from .scenarios import load_scenario

        return load_scenario(self.scenario).symmetry_limits(self)

    def cloth_spec(self) -> ClothSpec:
        """The run's cloth: ``ClothSpec(side=side, n=nodes, **cloth)``."""
        from .cloth import ClothSpec

        return ClothSpec(side=self.side, n=self.nodes, **self.cloth)

    @property
    def steps_per_tick(self) -> int:
        """Simulator steps per control tick, ``control_period / dt``."""
        return int(round(self.control_period / self.dt))

    @classmethod
    def from_mode(cls, mode: str, **kwargs: Any) -> FoldConfig:
        """Config from a command-line mode name (:data:`MODE_CHOICES`)."""
        one_of("mode", mode, MODE_CHOICES)
        if mode == "pinv":
            return cls(mode="pinv", **kwargs)
        return cls(mode="qp", formulation=mode.split("-", 1)[1], **kwargs)

    @property
    def label(self) -> str:
        """``pinv``, ``qp-paper`` or ``qp-constrained``."""
        return "pinv" if self.mode == "pinv" else f"qp-{self.formulation}"
