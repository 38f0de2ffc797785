"""The controller: equation (1) and (2) in pinv mode, as QPs, or as one constrained QP.

Build once from the rest configuration (distances, the model, the pair set, FCL shapes); call
:meth:`Controller.step` every control tick with the sensed points.  A step reads as validate,
tick, terms, solve, command: it checks its input (:mod:`dr_qp.inputs`), builds the
:class:`dr_qp.Tick` (:class:`dr_qp.tick_builder.TickBuilder`: pair geometry, proximities, the
model's least-squares terms), adds the objective terms of your own (:mod:`dr_qp.terms`),
solves it with the formulation (:mod:`dr_qp.formulations`), clamps, and returns the
:class:`Command` (:func:`dr_qp.command.assemble_command`).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from . import qp as qpmod
from ._validation import FloatArray, IntArray, as_array, as_points, check_choice
from .command import Command, assemble_command
from .config import ControllerConfig
from .formulations import QPRunner, make_formulation, takes_limits
from .geometry import rest_distances
from .inputs import (
    ObstacleCache,
    TickInput,
    check_gripper_shapes,
    check_limits,
    check_links,
    check_object,
    check_poses,
    check_task,
    check_terms,
    checked_config,
    checked_model,
    sensed_points,
    warn_unused,
)
from .least_squares import LeastSquares
from .limits import Limit
from .models import Model
from .objective import Stretching
from .proximity_queries import GripperQueries, ObstacleSet
from .sensing import as_sensed
from .shapes import GripperShape, Obstacle
from .terms import Term, add_terms
from .tick import TickRecord
from .tick_builder import TickBuilder, stretch_and_tracker
from .unseen import UnseenRows

__all__ = ["Controller", "MODES", "FORMULATIONS"]

MODES = ("pinv", "qp")
FORMULATIONS = ("paper", "constrained")


class Controller:
    """Model-based controller of a deformable object held by G grippers (the paper's model by default).

    Args:
        rest_points: (N, 3) rest positions of the object's points, m.
        gripper_nodes: G sequences of the node indices each gripper grasps.
        mode: ``"pinv"`` (equations 1 and 2 with pseudo-inverses, then the speed clamp) or
            ``"qp"``.
        solver: QP solver name known to qpsolvers (``None``: osqp).  Used in QP mode only.
        formulation: in QP mode, ``"paper"`` (equation 1 as a least-squares QP and equation 2
            as a projection QP per gripper: equals pinv mode to solver tolerance) or
            ``"constrained"`` (one QP with speed bounds, collision and stretching rows).
        config: a :class:`ControllerConfig` (default: the reference values).
        pairs: (P, 2) node pairs for stretching.  Default: with ``sensing_noise`` long enough
            that noise cannot trigger the term, pairs of :func:`dr_qp.baseline_pairs` at
            :func:`dr_qp.noise_baseline` length (when that is longer than the rest spacing);
            otherwise ``edges`` if given, else neighbours closer than 1.2 times their local
            rest spacing (:func:`dr_qp.neighbour_pairs`, the 4-neighbours on a grid).
        edges: (E, 2) mesh edges, optional; with ``geodesic=True`` the rest distances are
            graph-geodesic over them.
        geodesic: use geodesic rest distances (needs ``edges``).
        gripper_shapes: a :class:`GripperShape` for all grippers or one per gripper (default
            15 x 15 x 5 mm half-extent boxes).
        model: the deformation model (:mod:`dr_qp.models`), or one of the names ``"dr"``
            (the default: ``DiminishingRigidity(config.k_trans, config.k_rot)``), ``"adaptive"``
            (``AdaptiveJacobian(1e-6)`` from that), ``"least-squares"`` (``LeastSquaresWindow()``)
            or ``"bandit"`` (the reference 60 arms with KF-MANB, seeded by ``config.model_seed``:
            :func:`dr_qp.arms.reference_arms`), or ``"bandit-kfmandb"`` (the same arms with
            the correlated :class:`dr_qp.KFMANDB`, which evaluates every arm every tick).  Any model works in every mode and
            formulation; a learning one learns from consecutive steps (see ``applied_twists``).
        limits: the constrained formulation's limits (:mod:`dr_qp.limits`); default the
            collision rows (``CollisionLimit.from_config(config)``) and the stretching term's own
            rows (:class:`dr_qp.objective.Stretching`, those of ``StretchLimit.from_config``).  The speed
            bounds are always there.  Only with ``mode="qp", formulation="constrained"``, the
            formulation with rows (elsewhere an :class:`~dr_qp.InvalidInputError`); a limit
            appended to :attr:`limits` later applies from the next tick.
        terms: objective terms of your own (:mod:`dr_qp.terms`): each adds its
            ``1/2 q^T H q - c^T q`` to every tick's least squares, in every mode, after the
            task's and the stretching term and before the rotation weight (:mod:`dr_qp.objective`).
        **params: overrides of single config parameters, e.g. ``k_trans=10.0``; one that does
            nothing here (a QP's in pinv mode, a row's outside the constrained formulation) is
            warned about (:func:`dr_qp.inputs.unused_parameters`; a ``config`` is not checked).
    """

    def __init__(
        self,
        rest_points: Any,
        gripper_nodes: Sequence[Sequence[int]],
        *,
        mode: str = "pinv",
        solver: str | None = None,
        formulation: str = "paper",
        config: ControllerConfig | None = None,
        pairs: Any = None,
        edges: Any = None,
        geodesic: bool = False,
        gripper_shapes: GripperShape | Sequence[GripperShape] | None = None,
        model: Model | str | None = None,
        limits: Sequence[Limit] | None = None,
        terms: Sequence[Term] = (),
        **params: Any,
    ) -> None:
        self.mode = check_choice("mode", mode, MODES)
        self.formulation = check_choice("formulation", formulation, FORMULATIONS)
        self.solver = qpmod.resolve_solver(solver) if self.mode == "qp" else (None if solver is None else str(solver))
        self.config = checked_config(config, params)
        if self.mode == "qp":  # a misspelt option is an error here, not a failed QP every tick
            qpmod.check_solver_options(str(self.solver), self.config.solver_options)

        self.rest_points, self.gripper_nodes, self.edges = check_object(rest_points, gripper_nodes, edges, geodesic)
        self.distances = rest_distances(self.rest_points, self.gripper_nodes, self.edges if geodesic else None)
        links = check_links(self.rest_points, pairs, self.edges)
        self._stretch, self.tracker = stretch_and_tracker(self.rest_points, links, self.config, pairs is not None)
        self._tracked: tuple[Any, FloatArray, Any] | None = None  # (input, estimate, known) of track()
        self.gripper_shapes = check_gripper_shapes(gripper_shapes, len(self.gripper_nodes))
        self.model: Model = checked_model(model, self.config, params)  # warns from here: names the caller
        warn_unused(params, self.config, self.mode, self.formulation)  # so does this
        self.model.bind(self.distances)
        self._least_squares = LeastSquares.from_config(self.config, len(self.gripper_nodes))
        self._runner = QPRunner.from_config(self.solver, self.config) if self.mode == "qp" and self.solver else None
        has_rows = takes_limits(self.formulation if self._runner is not None else None)
        self._stretching = Stretching.from_config(self.config)  # the term, and the constrained QP's rows
        how = (self.mode, self.formulation)
        self.limits: list[Limit] = check_limits(limits, self.config, has_rows, *how, self._stretching)
        self.terms: list[Term] = check_terms(terms)
        ls, runner = self._least_squares, self._runner
        self._formulation = make_formulation(self.formulation, ls, runner, self.limits, self.config)
        self._previous: tuple[FloatArray, FloatArray] | None = None  # last tick's points and twists
        self._obstacles = ObstacleCache()
        grippers = GripperQueries(self.gripper_shapes)
        self._builder = TickBuilder.from_config(
            self.config, self._stretch, self.tracker, grippers, self._formulation, self._stretching
        )
        self._unseen = UnseenRows(self.n_points, self.config.unseen_hold)

    # -- public helpers -------------------------------------------------------------------
    @property
    def pairs(self) -> IntArray:
        """(P, 2) the stretch pairs in use (they follow the estimated sensing noise)."""
        return self._stretch.pairs

    @property
    def rest_lengths(self) -> FloatArray:
        """(P,) rest lengths of :attr:`pairs`, m."""
        return self._stretch.rest_lengths

    @property
    def stretch_baseline(self) -> float:
        """Length of the stretch pairs that the sensing noise asks for, m (0: neighbour links)."""
        return self._stretch.baseline

    @property
    def n_points(self) -> int:
        """Number of points N of the object."""
        return len(self.rest_points)

    @property
    def n_grippers(self) -> int:
        """Number of grippers G."""
        return len(self.gripper_nodes)

    def jacobian(self, points: Any, gripper_poses: Any) -> FloatArray:
        """(3N, 6G) Jacobian of the model at ``points`` (N, 3) and ``gripper_poses`` (G, 7)."""
        x = as_points("points", points, self.n_points)
        return self.model.jacobian(x, check_poses(gripper_poses, self.n_grippers)[:, :3])

    def reset(self) -> None:
        """Forget the warm starts and the filtered pair lengths (e.g. after a re-grasp)."""
        if self._runner is not None:
            self._runner.reset()
        self._least_squares.reset()
        self._previous = None
        if self._stretch.filter is not None:
            self._stretch.filter.reset()
        self.tracker.reset()
        self._unseen.reset()
        self._tracked = None

    def track(self, points: Any) -> FloatArray:
        """This tick's estimate of the points from what the camera gave (call it before the task).

        Unseen points (NaN rows) are predicted from the model, outliers are not believed, the
        estimate is carried over ``sensing_latency``, and the noise and the model's gain are
        estimated (:class:`dr_qp.sensing.PointTracker`, docs' Sensing page).  Pass what it
        returns to your task and then to :meth:`step`, which then does not track again:

            x = ctrl.track(sensed)
            velocity, weights = task.command(x)
            cmd = ctrl.step(x, poses, velocity, weights)

        :meth:`step` given the sensed points themselves tracks them too (the stretching and the
        Jacobian then use the estimate; the task has followed the raw points).

        Args:
            points: (N, 3) sensed positions, m; NaN rows for points not seen.

        Returns:
            (N, 3) the estimate, m; NaN rows for the points without one (never seen, or
            unseen for longer than ``unseen_horizon``).
        """
        raw = as_sensed("points", points, self.n_points)
        estimate, known = self.tracker.update(raw)
        out = np.where(known[:, None], estimate, np.nan)
        self._tracked = (out, estimate, known)
        return out

    def predict(self, points: Any, gripper_poses: Any, twists: Any) -> FloatArray:
        """Point velocities (N, 3) that the model predicts for gripper twists, m/s.

        ``J qdot`` at ``points`` (N, 3) and ``gripper_poses`` (G, 7), for ``twists`` (G, 6)
        ``[v, w]`` (m/s, rad/s).  Compare it with the sensed motion over a tick
        (:func:`dr_qp.prediction_error`) to see when the model is wrong.
        """
        x = as_points("points", points, self.n_points)
        origins = check_poses(gripper_poses, self.n_grippers)[:, :3]
        tw = as_array("twists", twists, (self.n_grippers, 6))
        return self.model.predict(x, origins, tw)

    # -- the tick --------------------------------------------------------------------------
    def step(
        self,
        points: Any,
        gripper_poses: Any,
        point_velocity: Any,
        weights: Any = None,
        obstacles: Sequence[Obstacle] | ObstacleSet = (),
        applied_twists: Any = None,
    ) -> Command:
        """One control tick.

        Args:
            points: (N, 3) sensed point positions, m; NaN rows for points not seen this tick
                (or the estimate :meth:`track` returned).  The controller tracks them
                (:class:`dr_qp.sensing.PointTracker`): a point without an estimate leaves the
                task and the stretching pairs, and with no point known the twists are zero
                (``Command.sensing.unknown`` says so).
            gripper_poses: (G, 7) rows ``[x, y, z, qx, qy, qz, qw]``, m.
            point_velocity: (N, 3) desired point velocity ``Pdot``, m/s (NaN allowed in the rows
                of points without an estimate, which get weight 0).
            weights: (N,) non-negative row weights (0: no target), or None for all ones.
            obstacles: dr_qp obstacles (or an :class:`ObstacleSet`) the grippers must avoid.
            applied_twists: (G, 6) what the grippers did since the last step, if not the twists
                that step commanded (a robot that saturated, a gripper the user moved).  A
                learning model learns from the points' motion between consecutive steps and
                these twists over ``config.control_period``.

        Returns:
            A :class:`Command` with the twists (G, 6) and what the tick did.
        """
        t_start = time.perf_counter()
        record = TickRecord.starting(t_start, self.config.solver_time_limit, self.n_grippers)
        x, poses, known = self._sensed(points, gripper_poses, applied_twists)  # validate
        w, vel = self._unseen.fill(*check_task(weights, point_velocity, known), x, self.tracker.carried)
        given = TickInput(x, poses, w, vel, self._obstacles.get(obstacles))
        tick = self._builder.build(given, self.model, record)  # tick: the task's and the stretching terms
        tick = add_terms(tick, self.terms, self._builder.rotation)  # terms: yours, then the rotation weight
        twists = np.zeros((self.n_grippers, 6))
        if self.tracker.report.unknown < self.n_points:  # solve (with no point known, nothing to do)
            twists.reshape(-1)[self._least_squares.columns] = self._formulation.solve(tick, record)
        clamped = self._least_squares.clamp(twists) | record.limited
        self._previous = (tick.points, twists)
        # what the twists will do, as the model sees it: the tracker's prediction of the next frame
        self.tracker.sent(self.config.control_period * self.model.predict(tick.points, tick.origins, twists))
        labels = (self.mode, self.formulation, self.solver, repr(self.model))
        return assemble_command(tick, twists, clamped, record, t_start, labels, self.tracker.report)  # command

    def _sensed(self, points: Any, gripper_poses: Any, applied_twists: Any) -> tuple[FloatArray, FloatArray, Any]:
        """This tick's estimate (N, 3), the poses (G, 7) and what is known (N,); a learning model learns here.

        What the last tick's twists did (or ``applied_twists``) is observed before the task's
        rows are checked.
        """
        tracked, self._tracked = self._tracked, None
        x, known = sensed_points(points, tracked, self.tracker, self.rest_points)
        poses = check_poses(gripper_poses, self.n_grippers)
        if applied_twists is not None:
            applied_twists = as_array("applied_twists", applied_twists, (self.n_grippers, 6))
        if self._previous is not None:  # what the last tick's twists did: a learning model learns
            before, commanded = self._previous
            sent = commanded if applied_twists is None else applied_twists
            self.model.observe(before, x, sent, self.config.control_period)
        return x, poses, known
