"""The controller's input checks, at the boundary: once when it is built, and at every tick.

What a :class:`dr_qp.Controller` is built from (the pairs, the gripper shapes, the model, the
limits and the terms) and what :meth:`dr_qp.Controller.step` is given (the points, which the
tracker turns into this tick's estimate, the gripper poses, the task's weights and velocities,
the obstacles) is checked here, with the argument named in the error
(:class:`dr_qp.InvalidInputError`).  A tick's checked input is a :class:`TickInput`, from which
:class:`dr_qp.tick_builder.TickBuilder` builds the :class:`dr_qp.Tick`.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from ._validation import BoolArray, FloatArray, IntArray, as_array, as_index_sets, as_pairs, as_points
from .config import ControllerConfig
from .errors import InvalidInputError
from .formulations import takes_limits
from .geometry import neighbour_pairs
from .limits import CollisionLimit, Limit, StretchLimit
from .models import Model
from .named_models import make_model
from .proximity_queries import ObstacleSet
from .sensing import PointTracker, as_sensed
from .shapes import GripperShape, Obstacle
from .terms import Term

__all__ = [
    "TickInput",
    "ObstacleCache",
    "checked_config",
    "check_object",
    "check_links",
    "check_gripper_shapes",
    "checked_model",
    "check_limits",
    "check_terms",
    "check_poses",
    "check_weights",
    "check_task",
    "sensed_points",
    "MODEL_PARAMETERS",
    "QP_PARAMETERS",
    "CONSTRAINED_PARAMETERS",
    "unused_parameters",
    "warn_unused",
]

#: The parameters that configure only the models built by name (ignored for a model object).
MODEL_PARAMETERS = frozenset({"k_trans", "k_rot", "model_seed", "adaptive_min_motion"})

#: Parameters that act only in QP mode (pinv mode solves no QP).
QP_PARAMETERS = frozenset({"solver_options", "fallback", "qp_regularization", "warm_start", "solver_time_limit"})

#: Parameters that act only in the constrained formulation (the rows' parameters).
CONSTRAINED_PARAMETERS = frozenset({"constrained_stretching_term", "stretch_limit", "collision_horizon"})


def unused_parameters(params: dict[str, Any], config: ControllerConfig, mode: str, formulation: str) -> list[str]:
    """The keyword parameters of ``params`` (and ``formulation``) that do nothing in this setup, each with where it acts."""
    rows = takes_limits(formulation)  # the formulation with rows: the constrained one
    constrained = mode == "qp" and rows
    out = [f"formulation={formulation!r} (QP mode only)"] if mode != "qp" and rows else []
    for name in sorted(params):
        if name in QP_PARAMETERS and mode != "qp":
            out.append(f"{name} (QP mode only)")
        elif name in CONSTRAINED_PARAMETERS and not constrained:
            out.append(f"{name} (the constrained formulation only)")
        elif name == "stretching_weight" and config.stretching_form != "rates":
            out.append(f"{name} (the stretching term's rates form only)")
        elif name == "noise_estimation" and config.sensing_noise > 0:
            out.append(f"{name} (only without a declared sensing_noise)")
    return out


def warn_unused(params: dict[str, Any], config: ControllerConfig, mode: str, formulation: str) -> None:
    """Warn once, naming the constructor's caller, about the parameters that do nothing here (:func:`unused_parameters`)."""
    unused = unused_parameters(params, config, mode, formulation)
    if unused:
        warnings.warn(f"ignored in mode={mode!r}: {', '.join(unused)}", UserWarning, stacklevel=3)


class TickInput(NamedTuple):
    """One tick's checked input.

    Attributes:
        points: (N, 3) this tick's estimate of the points, finite (rest positions where unknown), m.
        poses: (G, 7) gripper poses with unit quaternions.
        weights: (N,) row weights (0 for the points without an estimate).
        velocity: (N, 3) desired point velocities (0 for the points without an estimate), m/s.
        obstacles: the obstacles as an :class:`dr_qp.ObstacleSet`.
    """

    points: FloatArray
    poses: FloatArray
    weights: FloatArray
    velocity: FloatArray
    obstacles: ObstacleSet


def checked_config(config: ControllerConfig | None, params: dict[str, Any]) -> ControllerConfig:
    """``config`` (default the reference values) with the single parameters of ``params`` replaced."""
    if config is not None and not isinstance(config, ControllerConfig):
        raise InvalidInputError("config", "a dr_qp.ControllerConfig", type(config).__name__)
    return (config or ControllerConfig()).replace(**params) if params else (config or ControllerConfig())


def check_object(
    rest_points: Any, gripper_nodes: Any, edges: Any, geodesic: bool
) -> tuple[FloatArray, list[IntArray], IntArray | None]:
    """The object: its rest points (N, 3), at least 2; each gripper's node indices; the mesh edges or None.

    Geodesic rest distances need the edges.
    """
    points = as_points("rest_points", rest_points)
    if len(points) < 2:
        raise InvalidInputError("rest_points", "at least 2 points (N, 3)", f"{len(points)} points")
    n = len(points)
    nodes = as_index_sets("gripper_nodes", gripper_nodes, n)
    if geodesic and edges is None:
        raise InvalidInputError("edges", "mesh edges (E, 2) when geodesic=True", "None")
    return points, nodes, None if edges is None else as_pairs("edges", edges, n)


def check_links(rest_points: FloatArray, pairs: Any, edges: IntArray | None) -> IntArray:
    """The object's neighbour links: ``pairs``, the mesh edges, or the nearest neighbours at rest."""
    n = len(rest_points)
    links = (
        as_pairs("pairs", pairs, n)
        if pairs is not None
        else (edges if edges is not None else neighbour_pairs(rest_points))
    )
    lengths = np.linalg.norm(rest_points[links[:, 1]] - rest_points[links[:, 0]], axis=1)
    if np.any(lengths <= 0):
        raise InvalidInputError("pairs", "pairs of points distinct at rest", "a pair of coincident rest points")
    return links


def check_gripper_shapes(gripper_shapes: Any, n_grippers: int) -> list[GripperShape]:
    """One :class:`dr_qp.GripperShape` per gripper: the one given for all, or those given (default boxes)."""
    shapes = GripperShape() if gripper_shapes is None else gripper_shapes
    out = [shapes] * n_grippers if isinstance(shapes, GripperShape) else list(shapes)
    if len(out) != n_grippers or not all(isinstance(s, GripperShape) for s in out):
        raise InvalidInputError("gripper_shapes", f"a GripperShape or {n_grippers} of them", repr(gripper_shapes))
    return out


def checked_model(model: Any, config: ControllerConfig, params: dict[str, Any]) -> Model:
    """The model (an object, or one built by name), unbound; warns about the parameters it ignores.

    Call it from the constructor itself: the warning names the constructor's caller.
    """
    built = make_model(model, config)
    if not isinstance(built, Model):
        raise InvalidInputError("model", "a dr_qp.models.Model (e.g. DiminishingRigidity)", type(model).__name__)
    if not isinstance(model, (str, type(None))):
        ignored = sorted(set(params) & MODEL_PARAMETERS)
        if ignored:
            warnings.warn(
                f"{', '.join(ignored)} ignored: they configure the models built by name, and model= is an object",
                UserWarning,
                stacklevel=3,
            )
    return built


def check_limits(
    limits: Sequence[Limit] | None,
    config: ControllerConfig,
    has_rows: bool,
    mode: str,
    formulation: str,
    stretching: Limit | None = None,
) -> list[Limit]:
    """The constrained formulation's limits, refused where no formulation has rows.

    Default: the collision rows and the stretching rows, those of ``stretching`` (the
    controller's :class:`dr_qp.objective.Stretching`, which gives both its term and its rows),
    else of a :class:`StretchLimit`.
    """
    if limits is not None and not has_rows:
        raise InvalidInputError(
            "limits",
            "limits only with mode='qp', formulation='constrained' (the only formulation with rows)",
            f"mode={mode!r}, formulation={formulation!r}",
        )
    default = [
        CollisionLimit.from_config(config),
        StretchLimit.from_config(config) if stretching is None else stretching,
    ]
    out: list[Limit] = default if limits is None else list(limits)
    for limit in out:
        if not isinstance(limit, Limit):
            raise InvalidInputError("limits", "dr_qp.limits.Limit objects (with rows(tick))", type(limit).__name__)
    return out


def check_terms(terms: Sequence[Term]) -> list[Term]:
    """The objective terms of your own, as a list."""
    out: list[Term] = list(terms)
    for term in out:
        if not isinstance(term, Term):
            raise InvalidInputError("terms", "dr_qp.terms.Term objects (with objective(tick))", type(term).__name__)
    return out


def check_poses(gripper_poses: Any, n_grippers: int) -> FloatArray:
    """(G, 7) poses ``[x, y, z, qx, qy, qz, qw]`` with their quaternions normalised (a copy)."""
    poses = as_array("gripper_poses", gripper_poses, (n_grippers, 7))
    qn = np.linalg.norm(poses[:, 3:], axis=1)
    if qn.min() < 1e-9:
        raise InvalidInputError(
            "gripper_poses",
            "rows [x, y, z, qx, qy, qz, qw] with a non-zero quaternion",
            f"zero quaternion in row {int(np.argmin(qn))}",
        )
    poses = poses.copy()
    poses[:, 3:] /= qn[:, None]
    return poses


def check_weights(weights: Any, n_points: int) -> FloatArray:
    """(N,) non-negative row weights; all ones for None."""
    if weights is None:
        return np.ones(n_points)
    w = as_array("weights", weights, (n_points,))
    if w.min() < 0:
        raise InvalidInputError("weights", "non-negative weights (N,)", f"minimum {w.min()}")
    return w


def check_task(weights: Any, point_velocity: Any, known: BoolArray) -> tuple[FloatArray, FloatArray]:
    """The task's weights (N,) and velocities (N, 3); a point without an estimate gets weight 0 and velocity 0."""
    n_points = len(known)
    w = check_weights(weights, n_points)
    everywhere = bool(known.all())
    if not everywhere:
        w = np.where(known, w, 0.0)
    vel = as_array("point_velocity", point_velocity, (n_points, 3), finite=everywhere)
    if not everywhere:
        vel = np.where(known[:, None], vel, 0.0)
        if not np.isfinite(vel).all():
            raise InvalidInputError("point_velocity", "finite rows for the points with an estimate", "NaN")
    return w, vel


def sensed_points(
    points: Any, tracked: tuple[Any, FloatArray, Any] | None, tracker: PointTracker, rest_points: FloatArray
) -> tuple[FloatArray, Any]:
    """This tick's estimate (N, 3), finite (rest positions where unknown), and what is known (N,).

    ``tracked`` is what :meth:`dr_qp.Controller.track` returned this tick, ``(output, estimate,
    known)``: when ``points`` is that output, the tracker does not run again.
    """
    if tracked is not None and points is tracked[0]:
        estimate, known = tracked[1], tracked[2]
    else:
        estimate, known = tracker.update(as_sensed("points", points, len(rest_points)))
    if not known.all():  # the last estimate where there is one (weight 0), the rest position before any
        estimate = np.where(np.isnan(estimate), rest_points, estimate)
    return estimate, known


class ObstacleCache:
    """The obstacles of a tick as an :class:`dr_qp.ObstacleSet`, rebuilt only when they change.

    A sequence of the same obstacle objects as the last tick's gives the last tick's set (and
    its broad phase); an :class:`dr_qp.ObstacleSet` is used as it is.
    """

    def __init__(self) -> None:
        self.key: tuple[int, ...] = ()
        self.obstacle_set = ObstacleSet(())

    def get(self, obstacles: Any) -> ObstacleSet:
        """The set for ``obstacles`` (an ObstacleSet, a sequence of obstacles, one obstacle or None)."""
        if obstacles is None or (type(obstacles) is tuple and not obstacles):  # the common case, cheaply
            if self.key:
                self.obstacle_set, self.key = ObstacleSet(()), ()
            return self.obstacle_set
        if isinstance(obstacles, ObstacleSet):
            return obstacles
        if not isinstance(obstacles, Sequence) or isinstance(obstacles, (str, bytes)):
            if isinstance(obstacles, Obstacle):
                obstacles = (obstacles,)
            else:
                raise InvalidInputError("obstacles", "a sequence of dr_qp obstacles", type(obstacles).__name__)
        key = tuple(id(o) for o in obstacles)
        if key != self.key:
            self.obstacle_set = ObstacleSet(obstacles)
            self.key = key
        return self.obstacle_set
