"""Configuration of the controller: every parameter, with the reference values as defaults.

``Controller(rest, nodes)`` with the defaults behaves like the reference cloth controller of
the paper.  Each field's comment says where its default comes from (DESIGN.md section 1 is the
summary of the reference implementation's numbers).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

from .errors import InvalidInputError

__all__ = ["ControllerConfig", "ROTATION_CHOICES"]

#: How rotation enters the answer: the paper's full twist, the translation part of the full
#: answer (the prototype's best tracking), or a translation-only least squares.
ROTATION_CHOICES = ("full", "discard", "none")


@dataclass(frozen=True)
class ControllerConfig:
    """All parameters of :class:`dr_qp.Controller`.  Units: m, s, rad.

    Attributes:
        k_trans: translational rigidity decay, 1/m.  Reference: 14 for cloth (10 for rope).
        k_rot: rotational rigidity decay, 1/m.  Reference: 14 for cloth (10 for rope).
        stretching_threshold: trigger ratio lambda of the stretching term: a pair contributes
            to ``Pdot_s`` once longer than this times its rest length.  Reference: 1.1 in its
            accuracy tests (1.1 to 1.17 for cloth).
        stretching_gain: factor on ``Pdot_s`` before it is added to ``Pdot``.  1 is the paper's
            equation (1) as written.
        stretch_limit: the constrained QP adds a row "this pair may not separate further" for
            every pair longer than ``stretch_limit`` times its rest length.  Default: the
            trigger ratio, 1.1, so that the rows take over where the paper's term starts.
        constrained_stretching_term: whether the constrained QP's objective keeps ``Pdot_s``
            (DESIGN.md: "with or without"; default with, like equation (1)).
        beta: collision blend decay of gamma, 1/m.  Reference: 1000 for cloth (200 for rope).
        min_distance: d_min, m: gamma is 1 at and below it; the constrained QP's collision
            rows keep the gap above it.  Reference: 5 mm.
        push_speed: speed of the avoidance point velocity ``xdot_p``, m/s.  Reference: the
            gripper's maximum speed (it scaled the avoidance twist to the maximum step).
        max_speed: largest gripper speed, m/s, applied as a clamp on the norm of
            ``[v, rotation_speed_weight * w]`` in every mode.  Reference: 0.2 m/s.
        rotation_speed_weight: weight of the angular velocity in that norm, m/rad.
            Reference: 1/20.
        collision_horizon: T of the constrained QP's velocity damper
            ``n^T J_p q >= -(d - d_min) / T``, s: the gap may shrink at most to d_min over T.
            Default 0.1 s, a few control ticks (no reference value: the reference used eq. 2).
        collision_influence: obstacles farther than this from a gripper (m) get no row and no
            query; at 5 cm gamma is exp(-45) with the reference beta, i.e. 0.
        damping_threshold: Tikhonov damping is switched on when the smallest singular value of
            ``W^1/2 J`` falls below this fraction of the largest.  Reference: its 1e-4 threshold.
            Above it the answer is the exact pseudo-inverse.
        damping: the Tikhonov term when switched on, as a fraction of the largest singular
            value: ``(J^T W J + (damping sigma_max)^2 I)^-1 J^T W b``.  Default 1e-3.
        rotation_damping: extra Tikhonov weight on the angular velocities relative to the
            largest eigenvalue of ``J^T W J`` (0, the default, is the paper's formula; DESIGN.md
            "rotation needs care").
        rotation: ``"full"`` (paper, default), ``"discard"`` (solve the full problem and apply
            only the translation part, the prototype's best tracking) or ``"none"``
            (translation-only least squares, rotation columns dropped).
        qp_regularization: ``eps`` of ``eps |q|^2`` added to the least-squares QP's Hessian,
            relative to its largest eigenvalue, so every solver sees a strictly convex problem
            and picks the minimum-norm answer.  1e-12: far below solver tolerances.
        solver_options: keyword arguments for the QP solver, merged over dr_qp's explicit
            tolerances for that solver (:data:`dr_qp.qp.SOLVER_TOLERANCES`).
        fallback: ``None`` (a failed QP raises :class:`~dr_qp.NoSolutionFound`) or ``"pinv"``
            (use the pinv-mode answer and record it in the Command).
        warm_start: pass each QP's previous solution to the solver as initial guess.
    """

    k_trans: float = 14.0
    k_rot: float = 14.0
    stretching_threshold: float = 1.1
    stretching_gain: float = 1.0
    stretch_limit: float = 1.1
    constrained_stretching_term: bool = True
    beta: float = 1000.0
    min_distance: float = 0.005
    push_speed: float = 0.2
    max_speed: float = 0.2
    rotation_speed_weight: float = 1.0 / 20.0
    collision_horizon: float = 0.1
    collision_influence: float = 0.05
    damping_threshold: float = 1e-4
    damping: float = 1e-3
    rotation_damping: float = 0.0
    rotation: str = "full"
    qp_regularization: float = 1e-12
    solver_options: dict[str, Any] = field(default_factory=dict)
    fallback: str | None = None
    warm_start: bool = True

    _NON_NEGATIVE = (
        "k_trans",
        "k_rot",
        "stretching_gain",
        "beta",
        "min_distance",
        "push_speed",
        "damping_threshold",
        "damping",
        "rotation_damping",
        "qp_regularization",
    )
    _POSITIVE = ("max_speed", "rotation_speed_weight", "collision_horizon", "collision_influence")

    def __post_init__(self) -> None:
        for name in self._NON_NEGATIVE + self._POSITIVE:
            value = getattr(self, name)
            ok = isinstance(value, (int, float, np.floating, np.integer)) and np.isfinite(value)
            if not ok or value < 0 or (name in self._POSITIVE and value == 0):
                need = "a positive number" if name in self._POSITIVE else "a number >= 0"
                raise InvalidInputError(name, need, repr(value))
        for name in ("stretching_threshold", "stretch_limit"):
            value = getattr(self, name)
            if not isinstance(value, (int, float, np.floating)) or not np.isfinite(value) or value < 1.0:
                raise InvalidInputError(name, "a ratio >= 1 (current over rest length)", repr(value))
        if self.rotation not in ROTATION_CHOICES:
            raise InvalidInputError("rotation", "one of " + ", ".join(map(repr, ROTATION_CHOICES)), repr(self.rotation))
        if self.fallback not in (None, "pinv"):
            raise InvalidInputError("fallback", "None or 'pinv'", repr(self.fallback))
        if not isinstance(self.solver_options, dict):
            raise InvalidInputError(
                "solver_options", "a dict of solver keyword arguments", type(self.solver_options).__name__
            )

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
