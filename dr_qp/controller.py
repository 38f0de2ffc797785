"""The controller: equation (1) and (2) in pinv mode, as QPs, or as one constrained QP.

Build once from the rest configuration (distances, the model, the pair set, FCL shapes); call
:meth:`Controller.step` every control tick with the sensed points.  A step validates its input,
builds the :class:`dr_qp.Tick` (pair geometry, proximities, the model's least-squares terms:
vectorised numpy on (N, G) arrays and one FCL query per gripper and nearby obstacle, no Python
loop over nodes or pairs), solves it with the formulation (:mod:`dr_qp.formulations`), clamps
and returns a :class:`Command`.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from . import qp as qpmod
from ._validation import FloatArray, IntArray, as_array, as_index_sets, as_pairs, as_points, check_choice
from .collision import GripperShape, Obstacle, ObstacleSet, Proximity, fcl_transform, gamma_of
from .command import Command
from .config import ControllerConfig
from .errors import InvalidInputError
from .formulations import Formulation, QPRunner, make_formulation, takes_limits
from .geometry import neighbour_pairs, rest_distances, row_norms
from .least_squares import LeastSquares
from .limits import CollisionLimit, Limit, StretchLimit
from .models import Model, translation_response
from .named_models import make_model
from .sensing import PointTracker, as_sensed
from .stretching import StretchPairs, add_pair_correction, filter_factor, pair_separation_rows
from .terms import Term, term_objective
from .tick import Tick, TickRecord

__all__ = ["Controller", "MODES", "FORMULATIONS"]

MODES = ("pinv", "qp")
FORMULATIONS = ("paper", "constrained")


class _Pairs(NamedTuple):
    """One tick's stretch pairs: vectors, lengths, ratios, the stretched ones, whether the term acts.

    ``diff`` (P, 3) m, ``length`` and ``ratio`` (P,), ``hit`` (H,) indices, ``term`` bool.
    """

    diff: FloatArray
    length: FloatArray
    ratio: FloatArray
    hit: IntArray
    term: bool


def _nanmax(values: FloatArray) -> float:
    """The largest non-NaN value, or NaN when there is none."""
    finite = values[~np.isnan(values)]
    return float(finite.max()) if finite.size else float("nan")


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
        limits: the constrained formulation's limits (:mod:`dr_qp.limits`); default
            ``[CollisionLimit(config), StretchLimit(config)]``.  The speed
            bounds are always there.  Only with ``mode="qp", formulation="constrained"``, the
            formulation with rows (elsewhere an :class:`~dr_qp.InvalidInputError`); a limit
            appended to :attr:`limits` later applies from the next tick.
        terms: objective terms of your own (:mod:`dr_qp.terms`): each adds its
            ``1/2 q^T H q - c^T q`` to every tick's least squares, in every mode.
        **params: overrides of single config parameters, e.g. ``k_trans=10.0``.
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
        if config is not None and not isinstance(config, ControllerConfig):
            raise InvalidInputError("config", "a dr_qp.ControllerConfig", type(config).__name__)
        self.config = (config or ControllerConfig()).replace(**params) if params else (config or ControllerConfig())
        if self.mode == "qp":  # a misspelt option is an error here, not a failed QP every tick
            qpmod.check_solver_options(str(self.solver), self.config.solver_options)

        self.rest_points = as_points("rest_points", rest_points)
        if len(self.rest_points) < 2:
            raise InvalidInputError("rest_points", "at least 2 points (N, 3)", f"{len(self.rest_points)} points")
        n = len(self.rest_points)
        self.gripper_nodes: list[IntArray] = as_index_sets("gripper_nodes", gripper_nodes, n)
        if geodesic and edges is None:
            raise InvalidInputError("edges", "mesh edges (E, 2) when geodesic=True", "None")
        self.edges = None if edges is None else as_pairs("edges", edges, n)
        self.distances = rest_distances(self.rest_points, self.gripper_nodes, self.edges if geodesic else None)
        links = self._links(pairs)
        self._build_sensing(links, fixed=pairs is not None)
        self._build_grippers(gripper_shapes)
        self._build_model(model, params)
        self._build_limits_and_terms(limits, terms)
        self._formulation = self._make_formulation()
        self._previous: tuple[FloatArray, FloatArray] | None = None  # last tick's points and twists
        self._obstacle_key: tuple[int, ...] = ()
        self._influence = self.config.influence_distance()
        self._obstacle_set = ObstacleSet(())

    def _links(self, pairs: Any) -> IntArray:
        """The object's neighbour links: ``pairs``, the mesh edges, or the nearest neighbours at rest."""
        n = len(self.rest_points)
        links = (
            as_pairs("pairs", pairs, n)
            if pairs is not None
            else (self.edges if self.edges is not None else neighbour_pairs(self.rest_points))
        )
        lengths = np.linalg.norm(self.rest_points[links[:, 1]] - self.rest_points[links[:, 0]], axis=1)
        if np.any(lengths <= 0):
            raise InvalidInputError("pairs", "pairs of points distinct at rest", "a pair of coincident rest points")
        return links

    def _build_sensing(self, links: IntArray, fixed: bool) -> None:
        """The stretch pairs (they follow the sensing noise) and the point tracker."""
        cfg = self.config
        alpha, noise_factor = filter_factor(cfg.control_period, cfg.stretch_filter_time)
        self._stretch = StretchPairs(
            self.rest_points, links, cfg.stretching_threshold, alpha, noise_factor, fixed=fixed
        )
        self._stretch.use(cfg.sensing_noise, exact=True)  # a declared noise: its pairs from the start
        self.tracker = PointTracker(
            len(self.rest_points),
            links,
            self._stretch.spacing,
            cfg.control_period,
            cfg.stretching_threshold,
            declared_noise=cfg.sensing_noise,
            estimate_noise=cfg.noise_estimation,
            outlier_gate=cfg.outlier_gate,
            latency=cfg.sensing_latency,
            unseen_horizon=cfg.unseen_horizon,
            estimate_gain=cfg.gain_estimation,
            rest_points=self.rest_points,
        )
        self._tracked: tuple[Any, FloatArray, Any] | None = None  # (input, estimate, known) of track()

    def _build_grippers(self, gripper_shapes: Any) -> None:
        """The grippers' FCL shapes and bounding radii."""
        g = len(self.gripper_nodes)
        shapes = GripperShape() if gripper_shapes is None else gripper_shapes
        self.gripper_shapes = [shapes] * g if isinstance(shapes, GripperShape) else list(shapes)
        if len(self.gripper_shapes) != g or not all(isinstance(s, GripperShape) for s in self.gripper_shapes):
            raise InvalidInputError("gripper_shapes", f"a GripperShape or {g} of them", repr(gripper_shapes))
        self._fcl = [s.fcl_object() for s in self.gripper_shapes]
        self._radius = np.array([s.bounding_radius() for s in self.gripper_shapes])

    def _build_model(self, model: Any, params: dict[str, Any]) -> None:
        """The model (an object, or one built by name), bound to the object; the least squares."""
        self.model: Model = make_model(model, self.config)
        if not isinstance(self.model, Model):
            raise InvalidInputError("model", "a dr_qp.models.Model (e.g. DiminishingRigidity)", type(model).__name__)
        if not isinstance(model, (str, type(None))):
            ignored = sorted(set(params) & {"k_trans", "k_rot", "model_seed", "adaptive_min_motion"})
            if ignored:
                warnings.warn(
                    f"{', '.join(ignored)} ignored: they configure the models built by name, and model= is an object",
                    UserWarning,
                    stacklevel=3,
                )
        self.model.bind(self.distances)
        self._least_squares = LeastSquares(self.config, len(self.gripper_nodes))
        self._runner = QPRunner(self.solver, self.config) if self.mode == "qp" and self.solver else None

    def _build_limits_and_terms(self, limits: Sequence[Limit] | None, terms: Sequence[Term]) -> None:
        """The constrained formulation's limits (refused elsewhere) and the objective terms of your own."""
        if limits is not None and not takes_limits(self.formulation if self._runner is not None else None):
            raise InvalidInputError(
                "limits",
                "limits only with mode='qp', formulation='constrained' (the only formulation with rows)",
                f"mode={self.mode!r}, formulation={self.formulation!r}",
            )
        self.limits: list[Limit] = (
            [CollisionLimit(self.config), StretchLimit(self.config)] if limits is None else list(limits)
        )
        for limit in self.limits:
            if not isinstance(limit, Limit):
                raise InvalidInputError("limits", "dr_qp.limits.Limit objects (with rows(tick))", type(limit).__name__)
        self.terms: list[Term] = list(terms)
        for term in self.terms:
            if not isinstance(term, Term):
                raise InvalidInputError("terms", "dr_qp.terms.Term objects (with objective(tick))", type(term).__name__)

    def _make_formulation(self) -> Formulation:
        return make_formulation(self.formulation, self._least_squares, self._runner, self.limits)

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
        return self.model.jacobian(x, self._poses(gripper_poses)[:, :3])

    def reset(self) -> None:
        """Forget the warm starts and the filtered pair lengths (e.g. after a re-grasp)."""
        if self._runner is not None:
            self._runner.reset()
        self._least_squares.reset()
        self._previous = None
        if self._stretch.filter is not None:
            self._stretch.filter.reset()
        self.tracker.reset()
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
        origins = self._poses(gripper_poses)[:, :3]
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
        cfg = self.config
        limit = cfg.solver_time_limit
        record = TickRecord(deadline=None if limit is None else t_start + limit)
        record.limited = np.zeros(self.n_grippers, dtype=bool)
        tick = self._tick(points, gripper_poses, point_velocity, weights, obstacles, record, applied_twists)
        twists = np.zeros((self.n_grippers, 6))
        if self.tracker.report.unknown < self.n_points:  # with no point known, nothing to do
            twists.reshape(-1)[self._least_squares.columns] = self._formulation.solve(tick, record)
        clamped = self._least_squares.clamp(twists) | record.limited
        self._previous = (tick.points, twists)
        # what the twists will do, as the model sees it: the tracker's prediction of the next frame
        self.tracker.sent(cfg.control_period * self.model.predict(tick.points, tick.origins, twists))
        timings = record.timings
        timings["total"] = time.perf_counter() - t_start
        for key in ("build", "solve"):
            timings.setdefault(key, 0.0)
        return Command(
            twists=twists,
            gamma=tick.gamma,
            obstacle_distance=tick.distance,
            mode=self.mode,
            formulation=None if self.mode == "pinv" else self.formulation,
            solver=self.solver if self.mode == "qp" else None,
            active_rows=tuple(record.active),
            n_rows=record.n_rows,
            damped=record.damped,
            clamped=clamped,
            fallback_used=record.fallback_reason is not None,
            fallback_reason=record.fallback_reason,
            max_stretch_ratio=_nanmax(tick.pair_ratio),
            stretched_pairs=int(tick.stretched.size),
            relaxed_rows=record.relaxed,
            least_violation_only=record.least_violation_only,
            timings=timings,
            problems=record.problems,
            tick=tick,
            model=repr(self.model),
            sensing=self.tracker.report,
        )

    def _tick(
        self,
        points: Any,
        gripper_poses: Any,
        point_velocity: Any,
        weights: Any,
        obstacles: Sequence[Obstacle] | ObstacleSet,
        record: TickRecord,
        applied_twists: Any = None,
    ) -> Tick:
        """Validate a tick's input and compute what the formulation reads (the stages below)."""
        x, poses, w, vel = self._inputs(points, gripper_poses, point_velocity, weights, applied_twists)
        obstacle_set = self._obstacles(obstacles)
        origins = poses[:, :3]
        if self.config.task_scaling == "rigidity":  # far points ask for what the model can give them
            vel = vel * translation_response(self.model, x, origins)[:, None]
        t0 = time.perf_counter()  # the three stages timed inline: this runs every tick
        pairs = self._pair_state(x)
        target = self._target(vel, pairs)
        t1 = time.perf_counter()
        hessian, gradient, separation = self._normal_equations(x, origins, w, target, pairs)
        t2 = time.perf_counter()
        prox, nearest, dist, gamma = self._collision_state(poses, obstacle_set)
        t3 = time.perf_counter()
        record.timings.update(stretching=t1 - t0, jacobian=t2 - t1, collision=t3 - t2)
        sp = self._stretch
        tick = Tick(
            points=x,
            poses=poses,
            origins=origins,
            velocity=vel,
            weights=w,
            target=target,
            pair_vector=pairs.diff,
            pair_length=pairs.length,
            pairs=sp.pairs,
            rest_lengths=sp.rest_lengths,
            pair_ratio=pairs.ratio,
            stretched=pairs.hit,
            separation=separation,
            proximities=prox,
            nearest=nearest,
            distance=dist,
            gamma=gamma,
            hessian=hessian,
            gradient=gradient,
        )
        if not self.terms:
            return tick
        for own in self.terms:  # the terms of your own see the tick; their objectives add up
            h, c = term_objective(own, tick)
            hessian, gradient = hessian + h, gradient + c
        return dataclasses.replace(tick, hessian=hessian, gradient=gradient)

    def _inputs(
        self, points: Any, gripper_poses: Any, point_velocity: Any, weights: Any, applied_twists: Any
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """The checked input: the estimate (N, 3), poses (G, 7), weights (N,) and velocities (N, 3).

        A learning model learns what the last tick's twists did; a point without an estimate
        gets weight 0 and velocity 0.
        """
        cfg = self.config
        x, known = self._sense(points)
        poses = self._poses(gripper_poses)
        if applied_twists is not None:
            applied_twists = as_array("applied_twists", applied_twists, (self.n_grippers, 6))
        if self._previous is not None:  # what the last tick's twists did: a learning model learns
            before, commanded = self._previous
            self.model.observe(before, x, commanded if applied_twists is None else applied_twists, cfg.control_period)
        w = self._weights(weights)
        everywhere = bool(known.all())
        if not everywhere:
            w = np.where(known, w, 0.0)
        vel = as_array("point_velocity", point_velocity, (self.n_points, 3), finite=everywhere)
        if not everywhere:
            vel = np.where(known[:, None], vel, 0.0)
            if not np.isfinite(vel).all():
                raise InvalidInputError("point_velocity", "finite rows for the points with an estimate", "NaN")
        return x, poses, w, vel

    def _pair_state(self, x: FloatArray) -> _Pairs:
        """The stretch pairs' vectors (filtered under noise), lengths, ratios and the stretched ones."""
        cfg = self.config
        sp = self._stretch
        if not sp.fixed or cfg.sensing_noise == 0:
            sp.use(self.tracker.noise)  # an estimated noise: the pairs and the filter follow it
        diff = x.take(sp.j, axis=0) - x.take(sp.i, axis=0)
        fresh = self.tracker.believed  # seen this tick and believed: a pair is watched on fresh ends only
        watched = None if fresh.all() else fresh.take(sp.i) & fresh.take(sp.j)
        if sp.filter is not None:  # noisy sensing: low-pass the pair vectors (P, 3), not the points
            diff = sp.filter.update(diff, watched)
        length = row_norms(diff)
        ratio = length / sp.rest_lengths
        if watched is not None:  # a predicted end would make a stretch of the model's own making
            ratio = np.where(watched, ratio, np.nan)
        on = cfg.stretching_avoidance
        hit = np.flatnonzero(ratio > cfg.stretching_threshold) if on else np.zeros(0, np.intp)
        term = on and cfg.stretching_gain > 0 and hit.size > 0
        term = term and self._formulation.stretching_term(cfg)
        return _Pairs(diff, length, ratio, hit, term)

    def _target(self, vel: FloatArray, pairs: _Pairs) -> FloatArray:
        """The least squares' right-hand side: ``Pdot``, plus the paper's ``Pdot_s`` in its form."""
        cfg, sp = self.config, self._stretch
        if not (pairs.term and cfg.stretching_form == "paper"):
            return vel
        hit = pairs.hit
        target = vel.copy()
        excess = cfg.stretching_gain * (pairs.length[hit] - sp.rest_lengths[hit])
        add_pair_correction(self.n_points, pairs.diff[hit], excess, sp.i[hit], sp.j[hit], out=target)
        return target

    def _normal_equations(
        self, x: FloatArray, origins: FloatArray, w: FloatArray, target: FloatArray, pairs: _Pairs
    ) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        """``J^T W J`` and ``J^T W b`` with the stretching rates' rows, and the stretched pairs' rows."""
        cfg, sp = self.config, self._stretch
        hit, term = pairs.hit, pairs.term
        # the normal equations first: a model that picks among arms picks this tick's arm here
        hessian, gradient = self.model.normal_equations(x, origins, w, target)
        gain = self.tracker.gain.value if cfg.gain_estimation else 1.0
        if gain != 1.0:  # the model's measured gain: J scaled by it, so J^T W J by its square
            hessian, gradient = (gain * gain) * hessian, gain * gradient
        separation = None
        if hit.size and ((term and cfg.stretching_form == "rates") or self._formulation.stretched_rows):
            unit = pairs.diff[hit] / pairs.length[hit, None]
            ends = np.concatenate([sp.i[hit], sp.j[hit]])
            separation = pair_separation_rows(self.model.point_rows(x, origins, ends), unit)  # (H, 6G)
            if gain != 1.0:
                separation = gain * separation
        if term and cfg.stretching_form == "rates" and separation is not None:
            # each over-stretched pair's own row: u^T (J_j - J_i) q = -gain (r - threshold l)
            rates = -cfg.stretching_gain * (pairs.length[hit] - cfg.stretching_threshold * sp.rest_lengths[hit])
            total = float(w.sum())
            weight = cfg.stretching_weight * (total if total > 0 else 1.0)
            hessian = hessian + weight * (separation.T @ separation)
            gradient = gradient + weight * (separation.T @ rates)
        return hessian, gradient, separation

    def _collision_state(
        self, poses: FloatArray, obstacle_set: ObstacleSet
    ) -> tuple[list[list[Proximity]], list[Proximity | None], FloatArray, FloatArray]:
        """Per gripper: the obstacles in range, the nearest, its distance and gamma."""
        cfg = self.config
        prox = self._proximities(poses, obstacle_set)
        nearest: list[Proximity | None] = [p[0] if p else None for p in prox]
        dist = np.array([np.inf if p is None else p.distance for p in nearest])
        gamma = gamma_of(dist, cfg.beta, cfg.min_distance)
        if not cfg.collision_avoidance:  # ablation: distances are still measured and reported
            gamma = np.zeros_like(gamma)
            nearest = [None] * len(nearest)
            prox = [[] for _ in prox]
        return prox, nearest, dist, gamma

    def _sense(self, points: Any) -> tuple[FloatArray, Any]:
        """This tick's estimate (N, 3), finite (rest positions where unknown), and what is known (N,)."""
        tracked, self._tracked = self._tracked, None
        if tracked is not None and points is tracked[0]:
            estimate, known = tracked[1], tracked[2]
        else:
            estimate, known = self.tracker.update(as_sensed("points", points, self.n_points))
        if not known.all():  # the last estimate where there is one (weight 0), the rest position before any
            estimate = np.where(np.isnan(estimate), self.rest_points, estimate)
        return estimate, known

    def _proximities(self, poses: FloatArray, obstacle_set: ObstacleSet) -> list[list[Proximity]]:
        if len(obstacle_set) == 0:
            return [[] for _ in range(self.n_grippers)]
        out = []
        for gi, obj in enumerate(self._fcl):  # one FCL object per gripper
            obj.setTransform(fcl_transform(poses[gi, :3], poses[gi, 3:]))
            out.append(obstacle_set.query(obj, poses[gi, :3], float(self._radius[gi]), self._influence))
        return out

    # -- boundary checks ---------------------------------------------------------------------
    def _poses(self, gripper_poses: Any) -> FloatArray:
        poses = as_array("gripper_poses", gripper_poses, (self.n_grippers, 7))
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

    def _weights(self, weights: Any) -> FloatArray:
        if weights is None:
            return np.ones(self.n_points)
        w = as_array("weights", weights, (self.n_points,))
        if w.min() < 0:
            raise InvalidInputError("weights", "non-negative weights (N,)", f"minimum {w.min()}")
        return w

    def _obstacles(self, obstacles: Any) -> ObstacleSet:
        if isinstance(obstacles, ObstacleSet):
            return obstacles
        if obstacles is None:
            obstacles = ()
        if not isinstance(obstacles, Sequence) or isinstance(obstacles, (str, bytes)):
            if isinstance(obstacles, Obstacle):
                obstacles = (obstacles,)
            else:
                raise InvalidInputError("obstacles", "a sequence of dr_qp obstacles", type(obstacles).__name__)
        key = tuple(id(o) for o in obstacles)
        if key != self._obstacle_key:
            self._obstacle_set = ObstacleSet(obstacles)
            self._obstacle_key = key
        return self._obstacle_set
