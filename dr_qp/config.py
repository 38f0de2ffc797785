"""Configuration of the controller: every parameter, with the reference values as defaults.

``Controller(rest, nodes)`` uses the reference cloth controller's numbers, with a documented
treatment of rotation, stretching and sensing noise that makes 6-DoF grippers work on a floppy,
noisily sensed object; ``ControllerConfig.paper()`` is the paper's equations exactly.  Each
field's description says where its default comes from.
"""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

from ._validation import check_choice
from .errors import InvalidInputError

__all__ = ["ControllerConfig", "ROTATION_CHOICES", "STRETCHING_FORMS", "TASK_SCALINGS"]

#: How rotation enters the answer: the full twist, the translation part of the full answer, or a
#: translation-only least squares.
ROTATION_CHOICES = ("full", "discard", "none")

#: How the stretching term enters equation (1): rates along the over-stretched pairs in rows of
#: their own (default), or the paper's ``Pdot_s`` added to the task's desired point velocities.
STRETCHING_FORMS = ("rates", "paper")

#: How the task's desired point velocities enter equation (1): scaled by each point's rigidity
#: under the model (default), or as given (the paper).
TASK_SCALINGS = ("rigidity", "none")

#: How a too-fast answer is brought to the speed limit: solved within it, or scaled (reference).
SPEED_LIMITS = ("trust-region", "clamp")


#: The default of ``ControllerConfig.solver_time_limit``, s.
DEFAULT_SOLVER_TIME_LIMIT = 0.05


def default_solver_time_limit() -> float | None:
    """``ControllerConfig.solver_time_limit``'s default: 0.05 s, or ``DR_QP_SOLVER_TIME_LIMIT``.

    The variable holds seconds or ``none`` (no limit: every tick is reproducible, whatever the
    machine's load; dr_qp's own test suite sets it).
    """
    text = os.environ.get("DR_QP_SOLVER_TIME_LIMIT")
    if text is None:
        return DEFAULT_SOLVER_TIME_LIMIT
    if text.strip().lower() in ("none", ""):
        return None
    try:
        return float(text)
    except ValueError:
        raise InvalidInputError("DR_QP_SOLVER_TIME_LIMIT", "seconds or 'none'", repr(text)) from None


@dataclass(frozen=True)
class ControllerConfig:
    """All parameters of :class:`dr_qp.Controller`.  Units: m, s, rad.

    The defaults are the reference cloth controller's numbers where it had one, and otherwise
    the measured choice that makes 6-DoF grippers work on a floppy, noisily sensed object (the
    docs' theory page, "Rotation needs care" and "Stretching", gives the measurements).
    :meth:`paper` is the paper's equations (1) and (2) exactly.

    Attributes:
        k_trans: translational rigidity decay, 1/m.  Reference: 14 for cloth (10 for rope).
        k_rot: rotational rigidity decay, 1/m.  Reference: 14 for cloth (10 for rope).
        rotation: ``"full"`` (6-DoF twists, default), ``"discard"`` (solve the full problem and
            apply only the translation part) or ``"none"`` (translation-only least squares,
            rotation columns dropped).
        rotation_length: length scale of the Tikhonov weight on the angular velocities, m.
            Equation (1)'s least squares gets ``+ s_g l^2 |w_g|^2`` per gripper, with ``s_g``
            its translational stiffness (the translation diagonal of ``J^T W J``): a rotation of
            1 rad/s costs as much as a translation error of ``l`` m/s at every tracked point.
            It shrinks the model's rotation response by ``r^2 / (r^2 + l^2)`` (``r`` the
            effective lever arm): a cloth without bending stiffness follows a rotation of its
            grasp about an in-plane axis with a gain well below what the rigid-body columns
            promise, and a translation with about twice (``dr-qp probe``; the docs' theory page,
            "Rotation needs care", has the probed gains and the fold with each treatment).
            Default 0.5 m, about the size of the reference cloth, chosen on the fold.  0 is the
            paper.
        task_scaling: ``"rigidity"`` (default): each point's desired velocity is multiplied by
            how far the model says it follows a common translation of the grippers,
            ``r_i = sum_g exp(-k d_ig)`` (:func:`dr_qp.models.translation_response`),
            so that a point the model barely moves asks for no more than the model can give it.
            Then a motion of the whole object with its grippers (a taut cloth) comes back with a
            loop gain per tick of exactly ``gain * control_period``, whatever the number of
            points and their distances; as given (``"none"``, the paper), the far points'
            errors ask for twists ``1 / r_i`` times too large, which the cloth turned into a
            4-tick relay at the 0.2 m/s limit, at rest and at every phase end (docs' theory
            page, "The loop gain per tick and the lag").
        stretching_avoidance: the stretching term and the constrained QP's stretching rows
            (False switches both off, for ablations).
        stretching_form: ``"rates"`` (default) or ``"paper"``.  ``"paper"`` adds the paper's
            ``Pdot_s``, ``c = 0.5 (r - l)(x_j - x_i)`` per over-stretched pair, to the desired
            point velocities, in the task's rows and weights (units m^2, times
            ``stretching_gain`` in 1/(m s)).  ``"rates"`` asks, in rows of its own, that every
            pair over the trigger shorten at ``stretching_gain (r - threshold l)`` (m/s): the
            same pull along each pair, with units of a velocity, and with a weight that does not
            vanish where the task's weights do (they are 0 wherever symmetry already holds).
        stretching_threshold: trigger ratio lambda: a pair enters the term, and the constrained
            QP's rows, once longer than this times its rest length.  Reference: 1.1 in its
            accuracy tests (1.1 to 1.17 for cloth).
        stretching_gain: ``"rates"``: rate at which an over-stretched pair is asked to return
            to the trigger length, 1/s (default 100: a 10 ms time constant; measured in the
            fold's over-stretch scenario at 25 x 25, 33 /s let the cloth reach 1.25 while the
            grippers caught up with the user, 100 /s 1.15).  ``"paper"``: the factor on the
            paper's ``Pdot_s`` (1 is the paper).
        stretching_weight: ``"rates"``: weight of each over-stretched pair's row relative to
            the sum of the task's row weights (default 100: a pair over the trigger outweighs
            the task, so the grippers give way).
        stretch_limit: the constrained QP's rows: a pair over the trigger may lengthen at most
            at ``stretching_gain (stretch_limit l - r)``, so above ``stretch_limit`` it must
            shorten (a velocity damper like the collision rows).  Default 1.15, between the
            trigger and the 1.2 that the fold allows.
        constrained_stretching_term: whether the constrained QP's objective keeps the
            stretching term (default True, like equation (1)).
        sensing_noise: standard deviation of the sensing noise per coordinate, m (default 0).
            When positive, sensed pair lengths are low-pass filtered (``stretch_filter_time``)
            and the default pair set uses pairs long enough that noise does not trigger the
            stretching term or rows (:func:`dr_qp.noise_baseline`).
            With 0 and ``noise_estimation``, the controller estimates the noise online and uses
            the estimate in the same way (:class:`dr_qp.sensing.PointTracker`).
        noise_estimation: estimate the sensing noise online when ``sensing_noise`` is 0
            (default True): from the second differences in time of the points' residuals
            against the model (:func:`dr_qp.estimates.noise_from_differences`), averaged over
            0.5 s, reported per tick (``Command.sensing``).  An estimate below
            :func:`dr_qp.estimates.noise_floor` (where noise cannot trigger the stretching term
            on neighbour pairs) counts as no noise.  Measured on the fold: undeclared noise of
            1.25 mm had ended the fold 93 to 98 % of the side off symmetric (docs' Sensing page).
        outlier_gate: a sensed point farther from the model's prediction than this many robust
            standard deviations of the residual (and at least a quarter of the rest spacing)
            is not believed for that frame, unless the next frame confirms it (default 6; None:
            no gating).  A depth camera's flying pixels jump several cm for one frame.
        sensing_latency: how old the sensed points are when :meth:`dr_qp.Controller.step`
            gets them, s (default 0).  The controller carries them forward over it with its
            model and the twists it sent (a camera and tracker: 30 to 60 ms).
        unseen_horizon: how long an unseen point (a NaN row) is predicted from the model
            before it leaves the task, s (default 0.05, five ticks: long enough to bridge a
            dropped point or a rejected outlier, short enough that the model's drift does not
            become a target: with 0.5 s the camera-occluded fold ended 67 % off).  The
            stretching pairs watch only points seen this tick.
        unseen_hold: a task point unseen for longer than ``unseen_horizon`` keeps a row that
            holds it still (desired velocity 0), weighted this many times the median of the
            task's positive weights (:class:`dr_qp.unseen.UnseenRows`); 0 drops it from the
            task.  Default 1: on the camera-occluded fold, a gripper whose grasp lay in the
            hidden back layer answered only the far, seen points, at the speed limit, and left
            the cloth 7 % of the side off symmetric in the re-grasp (docs' Sensing page,
            "Unseen points").  Without unseen points it changes nothing.
        gain_estimation: measure the model's gain online (actual over predicted motion of the
            points, one scalar, :class:`dr_qp.estimates.GainEstimate`) and scale the Jacobian by
            it, so that the loop gain per tick is what the task asks for.  Default False: on the
            noise-free 25 x 25 fold the estimate (median 1.47) did not remove the swing at the
            end of the first fold (1.87 % of the side over its last 0.2 s, 1.85 % without it)
            and the move to the plane ended 12.1 % off instead of 5.8 % (docs' Sensing page).
        stretch_filter_time: time constant of that filter, s (default 0.05 s, five ticks).
        chain_concentration: how many times the mean strain of a chain of links (the pairs under
            sensing noise) its worst link strains; chains trigger at
            ``1 + (stretching_threshold - 1) / chain_concentration`` (the constrained QP's rows
            at the same shrink of ``stretch_limit``) and are that many times longer, so that
            noise keeps to half of their margin (:func:`dr_qp.chain_threshold`).  Default 1.5,
            below the 1.6 to 1.8 measured at a grasp's edge (fold's over-stretch scenario,
            25 x 25, 5 mm of noise) and chosen on seeds 2 to 4 of that scenario: with 1 (chains
            judged like links) it ended at 1.21 to 1.22 at 5 mm, past the allowed 1.2, with
            1.5 at 1.16 to 1.18 (docs' theory page, "Sensing noise").  1 judges chains like links.
        control_period: time between two calls of :meth:`Controller.step`, s (default 0.01,
            the reference's 100 Hz).  Sets the filter's step and the default stretching gain.
        collision_avoidance: equation (2) and the constrained QP's collision rows (False
            forces gamma to 0 and drops the rows, for ablations).
        beta: collision blend decay of gamma, 1/m.  Reference: 1000 for cloth (200 for rope).
        min_distance: d_min, m: gamma is 1 at and below it; the constrained QP's collision
            rows keep the gap above it.  Reference: 5 mm.
        push_speed: speed of the avoidance point velocity ``xdot_p``, m/s.  Reference: the
            gripper's maximum speed (it scaled the avoidance twist to the maximum step).
        max_speed: largest gripper speed, m/s, applied as a clamp on the norm of
            ``[v, rotation_speed_weight * w]`` in every mode.  Reference: 0.2 m/s.
        rotation_speed_weight: weight of the angular velocity in that norm, m/rad.
            Reference: 1/20.
        speed_limit: ``"trust-region"`` (default): equation (1)'s least squares solved within
            each gripper's speed ball ``|[v, c w]| <= max_speed`` with ``c`` the larger of
            ``rotation_speed_weight`` and ``rotation_length`` (0.5 m/rad: at most 0.4 rad/s of
            pure rotation), so that a too-fast answer gives up what matters least;
            ``"clamp"`` (the reference): the answer scaled as a whole to the limit.  Both apply
            only when the unlimited answer is too fast, and the clamp stays after equation (2).
        collision_horizon: T of the constrained QP's velocity damper
            ``n^T J_p q >= -(d - d_min) / T``, s: the gap may shrink at most to d_min over T.
            Default 0.1 s, a few control ticks (no reference value: the reference used eq. 2).
        collision_influence: obstacles farther than this from a gripper (m) get no row and no
            query.  Default None: :meth:`influence_distance`, where gamma has fallen to 1e-6 and
            the collision row can no longer bind (1.9 and 2.5 cm with the defaults: 2.5 cm), so
            that neither jumps when an obstacle comes into range.
        damping_threshold: Tikhonov damping is switched on when the smallest singular value of
            ``W^1/2 J`` falls below this fraction of the largest.  Reference: its 1e-4 threshold.
            Above it the answer is the exact pseudo-inverse.
        damping: the Tikhonov term when switched on, as a fraction of the largest singular
            value: ``(J^T W J + (damping sigma_max)^2 I)^-1 J^T W b``.  Default 1e-3.
        qp_regularization: ``eps`` of ``eps |q|^2`` added to the least-squares QP's Hessian
            when damping is off, relative to its largest eigenvalue.  Default 0: without
            damping the Hessian is already positive definite (its smallest eigenvalue is at
            least ``damping_threshold^2`` times its largest), and any ``eps`` moves the answer
            away from pinv mode's in the weakly determined directions (1e-12 moved the
            rotation of a one-node gripper by 1e-6 rad/s at k = 200).
        model_seed: seed of the random draws of a model built by name, the ``"bandit"``'s
            Thompson sampling (default 0).  A model object brings its own generator.
        adaptive_min_motion: ``min_motion`` of the adaptive Jacobians built by name (the
            ``"adaptive"`` model and the bandits' adaptive arms), m^2 and rad^2 of gripper
            motion per tick below which Broyden's update is skipped.  Default 1e-20, the
            reference code's; the docs' Models page measures 1e-6.
        solver_options: keyword arguments for the QP solver, merged over dr_qp's explicit
            tolerances for that solver (:data:`dr_qp.qp.SOLVER_TOLERANCES`).
        fallback: ``None`` (a failed QP raises :class:`~dr_qp.NoSolutionFound`) or ``"pinv"``
            (use the pinv-mode answer and record it in the Command).
        solver_time_limit: seconds the QPs of one tick may take together, or None for no
            limit.  What is left of it is passed to each solve as the solver's own time or
            iteration limit (:func:`dr_qp.qp.time_limit_options`); a solve past it is a
            :class:`~dr_qp.NoSolutionFound` (or the fallback), and the constrained
            formulation's later steps use what they have by then: a tick never hangs.  Default
            0.05 s, five of the reference's 0.01 s (100 Hz) control periods and about 100 times what a fold
            tick's QP takes here.  A tick whose solve comes near the limit depends on the
            machine's speed; None makes every tick reproducible.  The environment variable
            ``DR_QP_SOLVER_TIME_LIMIT`` (seconds, or ``none``) changes the default, e.g. for a
            test suite on a loaded machine (:func:`default_solver_time_limit`).
        warm_start: pass each QP's previous solution to the solver as initial guess.
    """

    k_trans: float = 14.0
    k_rot: float = 14.0
    rotation: str = "full"
    rotation_length: float = 0.5
    task_scaling: str = "rigidity"
    stretching_avoidance: bool = True
    stretching_form: str = "rates"
    stretching_threshold: float = 1.1
    stretching_gain: float = 100.0
    stretching_weight: float = 100.0
    stretch_limit: float = 1.15
    constrained_stretching_term: bool = True
    sensing_noise: float = 0.0
    noise_estimation: bool = True
    outlier_gate: float | None = 6.0
    sensing_latency: float = 0.0
    unseen_horizon: float = 0.05
    unseen_hold: float = 1.0
    gain_estimation: bool = False
    stretch_filter_time: float = 0.05
    chain_concentration: float = 1.5
    control_period: float = 0.01
    collision_avoidance: bool = True
    beta: float = 1000.0
    min_distance: float = 0.005
    push_speed: float = 0.2
    max_speed: float = 0.2
    rotation_speed_weight: float = 1.0 / 20.0
    speed_limit: str = "trust-region"
    collision_horizon: float = 0.1
    collision_influence: float | None = None
    damping_threshold: float = 1e-4
    damping: float = 1e-3
    qp_regularization: float = 0.0
    model_seed: int = 0
    adaptive_min_motion: float = 1e-20
    solver_options: dict[str, Any] = field(default_factory=dict)
    fallback: str | None = None
    solver_time_limit: float | None = field(default_factory=lambda: default_solver_time_limit())
    warm_start: bool = True

    _NON_NEGATIVE = (
        "k_trans",
        "k_rot",
        "rotation_length",
        "stretching_gain",
        "stretching_weight",
        "sensing_noise",
        "beta",
        "min_distance",
        "push_speed",
        "damping_threshold",
        "damping",
        "qp_regularization",
        "adaptive_min_motion",
        "sensing_latency",
        "unseen_hold",
    )
    _POSITIVE = (
        "max_speed",
        "rotation_speed_weight",
        "collision_horizon",
        "stretch_filter_time",
        "control_period",
        "unseen_horizon",
    )
    _FLAGS = (
        "stretching_avoidance",
        "constrained_stretching_term",
        "collision_avoidance",
        "warm_start",
        "noise_estimation",
        "gain_estimation",
    )

    def __post_init__(self) -> None:
        for name in self._NON_NEGATIVE + self._POSITIVE:
            value = getattr(self, name)
            ok = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)
            if not ok or not np.isfinite(value) or value < 0 or (name in self._POSITIVE and value == 0):
                need = "a positive number" if name in self._POSITIVE else "a number >= 0"
                raise InvalidInputError(name, need, repr(value))
        if self.solver_time_limit is not None:
            value = self.solver_time_limit
            ok = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)
            if not ok or not np.isfinite(value) or not value > 0:
                raise InvalidInputError("solver_time_limit", "None or a positive time (s)", repr(value))
        if self.outlier_gate is not None:
            value = self.outlier_gate
            ok = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)
            if not ok or not np.isfinite(value) or not value > 0:
                raise InvalidInputError("outlier_gate", "None or a positive number of standard deviations", repr(value))
        if self.collision_influence is not None:
            value = self.collision_influence
            ok = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)
            if not ok or not value > 0:
                raise InvalidInputError("collision_influence", "None or a positive distance (m)", repr(value))
        for name in ("stretching_threshold", "stretch_limit", "chain_concentration"):
            value = getattr(self, name)
            if not isinstance(value, (int, float, np.floating)) or not np.isfinite(value) or value < 1.0:
                what = "a factor >= 1" if name == "chain_concentration" else "a ratio >= 1 (current over rest length)"
                raise InvalidInputError(name, what, repr(value))
        if isinstance(self.model_seed, (bool, np.bool_)) or not isinstance(self.model_seed, (int, np.integer)):
            raise InvalidInputError("model_seed", "an integer seed", repr(self.model_seed))
        if self.model_seed < 0:
            raise InvalidInputError("model_seed", "an integer seed >= 0", repr(self.model_seed))
        for name in self._FLAGS:
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise InvalidInputError(name, "True or False", repr(getattr(self, name)))
        check_choice("rotation", self.rotation, ROTATION_CHOICES)
        check_choice("stretching_form", self.stretching_form, STRETCHING_FORMS)
        check_choice("task_scaling", self.task_scaling, TASK_SCALINGS)
        check_choice("speed_limit", self.speed_limit, SPEED_LIMITS)
        if self.fallback not in (None, "pinv"):
            raise InvalidInputError("fallback", "None or 'pinv'", repr(self.fallback))
        if not isinstance(self.solver_options, dict):
            raise InvalidInputError(
                "solver_options", "a dict of solver keyword arguments", type(self.solver_options).__name__
            )

    def influence_distance(self) -> float:
        """Distance (m) beyond which an obstacle gets no query, no gamma and no collision row.

        ``collision_influence`` if set; otherwise the larger of the distance where gamma falls
        to 1e-6, ``d_min + ln(1e6) / beta`` (infinite for beta = 0), and the distance where the
        constrained QP's row allows the full speed, ``d_min + max_speed * collision_horizon``.
        """
        if self.collision_influence is not None:
            return float(self.collision_influence)
        fade = np.inf if self.beta == 0 else self.min_distance + np.log(1e6) / self.beta
        row = self.min_distance + self.max_speed * self.collision_horizon
        return float(max(fade, row))

    @classmethod
    def paper(cls, **changes: Any) -> ControllerConfig:
        """The paper's equations (1) and (2) exactly, with the reference's numbers.

        Full 6-DoF twists without a weight on rotation (``rotation_length=0``), the task's
        desired velocities as given (``task_scaling="none"``), the paper's
        stretching term ``Pdot_s`` added to the desired point velocities in the task's rows
        (``stretching_form="paper"``, gain 1), no sensing-noise handling, and the reference's
        speed clamp (``speed_limit="clamp"``), and none of the sensing treatment (no noise
        estimate, no outlier gate, no model gain).  What stays from the reference implementation:
        Tikhonov damping of a nearly
        singular Jacobian (``damping_threshold``), which leaves the pseudo-inverse exact
        wherever the Jacobian is well conditioned.

        Args:
            **changes: parameters to change on top of the preset.
        """
        preset = cls(
            rotation_length=0.0,
            task_scaling="none",
            stretching_form="paper",
            stretching_gain=1.0,
            sensing_noise=0.0,
            speed_limit="clamp",
            noise_estimation=False,
            outlier_gate=None,
            gain_estimation=False,
            unseen_hold=0.0,
        )
        return preset.replace(**changes) if changes else preset

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        """Names of the public parameters."""
        return tuple(f.name for f in fields(cls))

    def replace(self, **changes: Any) -> ControllerConfig:
        """A copy with some parameters changed (unknown names raise ``InvalidInputError``)."""
        unknown = sorted(set(changes) - set(self.field_names()))
        if unknown:
            raise InvalidInputError(
                unknown[0], "a ControllerConfig parameter: " + ", ".join(self.field_names()), "unknown name"
            )
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """Plain dict of every parameter (for metrics files)."""
        return asdict(self)
