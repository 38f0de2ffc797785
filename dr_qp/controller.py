"""The controller: equation (1) and (2) in pinv mode, as QPs, or as one constrained QP.

Build once from the rest configuration (distances, rigidity weights, pair set, FCL shapes); call
:meth:`Controller.step` every control tick with the sensed points.  A tick is a handful of
vectorised numpy operations on (N, G) arrays, one (6G x 6G) eigen-decomposition or QP, and one
FCL query per gripper and nearby obstacle: no Python loop over nodes or pairs.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from . import qp as qpmod
from ._validation import FloatArray, IntArray, as_array, as_index_sets, as_pairs, as_points, check_choice
from .collision import (
    GripperShape,
    Obstacle,
    ObstacleSet,
    Proximity,
    _avoid_rigid,
    _fcl_transform,
    _rigid_point_jacobian,
    gamma_of,
)
from .config import ControllerConfig
from .errors import InvalidInputError, NoSolutionFound
from .geometry import baseline_pairs, neighbour_pairs, rest_distances
from .jacobian import fill_jacobian, normal_equations, rigidity_weights
from .stretching import PairFilter, _correction, _separation_rows, filter_factor, noise_baseline

__all__ = ["Controller", "Command", "MODES", "FORMULATIONS"]

MODES = ("pinv", "qp")
FORMULATIONS = ("paper", "constrained")


@dataclass(frozen=True)
class Command:
    """What one control tick produced.

    Attributes:
        twists: (G, 6) gripper twists ``[vx, vy, vz, wx, wy, wz]``, world frame, m/s and rad/s.
        gamma: (G,) equation (2)'s blend factor per gripper (0 without obstacles; in the
            constrained formulation it is reported but the collision rows do the work).
        obstacle_distance: (G,) signed distance of each gripper to its nearest obstacle within
            the influence distance, m (``inf`` when none).
        mode, formulation, solver: what was run (``solver`` is None in pinv mode).
        active_rows: labels of the constraint rows that bind at the solution, e.g.
            ``"speed[1].vx"``, ``"collision[0,2]"`` (gripper 0, obstacle 2), ``"stretch[17,18]"``.
        n_rows: number of inequality rows the constrained QP had (0 otherwise).
        damped: whether Tikhonov damping was switched on (ill-conditioned Jacobian).
        clamped: (G,) bool, whether the speed limit acted on that gripper's twist (the
            speed-limited least squares put it at the limit, or the clamp scaled it).
        fallback_used: the QP failed and the pinv answer was used (``config.fallback="pinv"``).
        fallback_reason: the solver's failure when ``fallback_used``.
        max_stretch_ratio: largest current / rest length over the pair set, as the controller
            saw it (sensed points; low-pass filtered when ``sensing_noise > 0``).
        stretched_pairs: number of pairs over the stretching trigger this tick (they enter the
            stretching term and the constrained QP's stretching rows).
        relaxed_rows: labels and violations (in the rows' units after normalisation, m/s, above
            1e-7) of the constrained QP's rows that the command does not hold: the rows could
            not all hold together (within the speed limit), and each gave way by its least
            violation.
        least_violation_only: with relaxed rows, the solver could not resolve the QP within the
            relaxed rows (a sliver, often one point, that defeats iterative solvers), and the
            twist is the least-violation answer, the one nearest to the task's answer within
            ``1e-6`` of the objective's weight (:data:`dr_qp.qp.VIOLATION_REGULARIZATION`).
        timings: seconds spent in ``jacobian``, ``stretching``, ``collision``, ``build``,
            ``solve`` and ``total``.
        problems: the ``qpsolvers.Problem`` of each QP solved this tick, by label.
    """

    twists: FloatArray
    gamma: FloatArray
    obstacle_distance: FloatArray
    mode: str
    formulation: str | None
    solver: str | None
    active_rows: tuple[str, ...] = ()
    n_rows: int = 0
    damped: bool = False
    clamped: Any = None
    fallback_used: bool = False
    fallback_reason: str | None = None
    max_stretch_ratio: float = float("nan")
    stretched_pairs: int = 0
    relaxed_rows: dict[str, float] = field(default_factory=dict)
    least_violation_only: bool = False
    timings: dict[str, float] = field(default_factory=dict)
    problems: dict[str, Any] = field(default_factory=dict)

    @property
    def build_time(self) -> float:
        """Seconds spent assembling QPs."""
        return self.timings.get("build", 0.0)

    @property
    def solve_time(self) -> float:
        """Seconds spent in the solver (or the pseudo-inverse in pinv mode)."""
        return self.timings.get("solve", 0.0)

    @property
    def total_time(self) -> float:
        """Seconds for the whole tick."""
        return self.timings.get("total", 0.0)


class Controller:
    """Diminishing-rigidity controller of a deformable object held by G grippers.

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
        **params: Any,
    ) -> None:
        self.mode = check_choice("mode", mode, MODES)
        self.formulation = check_choice("formulation", formulation, FORMULATIONS)
        self.solver = qpmod.resolve_solver(solver) if self.mode == "qp" else (None if solver is None else str(solver))
        if config is not None and not isinstance(config, ControllerConfig):
            raise InvalidInputError("config", "a dr_qp.ControllerConfig", type(config).__name__)
        self.config = (config or ControllerConfig()).replace(**params) if params else (config or ControllerConfig())
        if self.mode == "qp":  # a misspelt option is an error here, not a failed QP every tick
            qpmod.check_solver_options(self.solver, self.config.solver_options)  # type: ignore[arg-type]

        self.rest_points = as_points("rest_points", rest_points)
        if len(self.rest_points) < 2:
            raise InvalidInputError("rest_points", "at least 2 points (N, 3)", f"{len(self.rest_points)} points")
        n = len(self.rest_points)
        self.gripper_nodes: list[IntArray] = as_index_sets("gripper_nodes", gripper_nodes, n)
        if geodesic and edges is None:
            raise InvalidInputError("edges", "mesh edges (E, 2) when geodesic=True", "None")
        self.edges = None if edges is None else as_pairs("edges", edges, n)
        self.distances = rest_distances(self.rest_points, self.gripper_nodes, self.edges if geodesic else None)
        alpha, noise_factor = filter_factor(self.config.control_period, self.config.stretch_filter_time)
        self.stretch_baseline = noise_baseline(
            self.config.sensing_noise, self.config.stretching_threshold, noise_factor
        )
        self._pair_filter = PairFilter(alpha) if self.config.sensing_noise > 0 else None
        if pairs is not None:
            self.pairs = as_pairs("pairs", pairs, n)
        else:
            self.pairs = self.edges if self.edges is not None else neighbour_pairs(self.rest_points)
            spacing = float(np.median(np.linalg.norm(np.diff(self.rest_points[self.pairs], axis=1)[:, 0], axis=1)))
            if self.stretch_baseline > 1.2 * spacing:
                self.pairs = baseline_pairs(self.rest_points, self.stretch_baseline, self.pairs)
        self.rest_lengths = np.linalg.norm(
            self.rest_points[self.pairs[:, 1]] - self.rest_points[self.pairs[:, 0]], axis=1
        )
        if np.any(self.rest_lengths <= 0):
            raise InvalidInputError("pairs", "pairs of points distinct at rest", "a pair of coincident rest points")
        # contiguous pair ends for the tick: x.take(idx, axis=0) is ~5x faster than x[pairs[:, k]]
        self._pair_i = np.ascontiguousarray(self.pairs[:, 0])
        self._pair_j = np.ascontiguousarray(self.pairs[:, 1])

        g = len(self.gripper_nodes)
        shapes = GripperShape() if gripper_shapes is None else gripper_shapes
        self.gripper_shapes = [shapes] * g if isinstance(shapes, GripperShape) else list(shapes)
        if len(self.gripper_shapes) != g or not all(isinstance(s, GripperShape) for s in self.gripper_shapes):
            raise InvalidInputError("gripper_shapes", f"a GripperShape or {g} of them", repr(gripper_shapes))
        self._fcl = [s.fcl_object() for s in self.gripper_shapes]
        self._radius = np.array([s.bounding_radius() for s in self.gripper_shapes])

        self._w_trans = rigidity_weights(self.distances, self.config.k_trans)
        self._w_rot = rigidity_weights(self.distances, self.config.k_rot)
        trans = np.add.outer(6 * np.arange(g), np.arange(3)).ravel()
        self._sel = np.arange(6 * g) if self.config.rotation == "full" else trans
        self._trans = trans
        self._rot_cols = np.setdiff1d(np.arange(6 * g), trans)
        self._warm: dict[str, FloatArray] = {}
        self._limited = np.zeros(g, dtype=bool)  # grippers the speed-limited least squares put at the limit
        self._speed_mu: FloatArray | None = None  # its multipliers of the last tick (a warm start)
        # its metric over the solved columns: an angular velocity counts at the lever arm
        # rotation_length (at least the clamp's 1/20 m/rad): with 1/20 a rotation looked ten times
        # cheaper than the model trusts it, and under sensing noise the limited answer spun the
        # grippers (measured: 3.7 rad/s)
        c = max(self.config.rotation_speed_weight, self.config.rotation_length)
        per = len(self._sel) // g
        metric = np.tile([1.0, 1.0, 1.0] + [c * c] * 3, g)[self._sel]
        self._speed_metric = (per, metric, np.repeat(np.arange(g), per))
        self._obstacle_key: tuple[int, ...] = ()
        self._influence = self.config.influence_distance()
        self._obstacle_set = ObstacleSet(())

    # -- public helpers -------------------------------------------------------------------
    @property
    def n_points(self) -> int:
        """Number of points N of the object."""
        return len(self.rest_points)

    @property
    def n_grippers(self) -> int:
        """Number of grippers G."""
        return len(self.gripper_nodes)

    def jacobian(self, points: Any, gripper_poses: Any) -> FloatArray:
        """(3N, 6G) diminishing-rigidity Jacobian at ``points`` (N, 3) and ``gripper_poses`` (G, 7)."""
        x = as_points("points", points, self.n_points)
        poses = self._poses(gripper_poses)
        return fill_jacobian(
            np.empty((3 * self.n_points, 6 * self.n_grippers)), x, poses[:, :3], self._w_trans, self._w_rot
        )

    def reset(self) -> None:
        """Forget the warm starts and the filtered pair lengths (e.g. after a re-grasp)."""
        self._warm.clear()
        self._speed_mu = None
        if self._pair_filter is not None:
            self._pair_filter.reset()

    def predict(self, points: Any, gripper_poses: Any, twists: Any) -> FloatArray:
        """Point velocities (N, 3) that the model predicts for gripper twists, m/s.

        ``J qdot`` with the diminishing-rigidity Jacobian at ``points`` (N, 3) and
        ``gripper_poses`` (G, 7), for ``twists`` (G, 6) ``[v, w]`` (m/s, rad/s).  Compare it
        with the sensed motion over a tick (:func:`dr_qp.prediction_error`) to see when the
        model is wrong.  O(N G), without forming J.
        """
        x = as_points("points", points, self.n_points)
        origins = self._poses(gripper_poses)[:, :3]
        tw = as_array("twists", twists, (self.n_grippers, 6))
        v, w = tw[:, :3], tw[:, 3:]
        omega = self._w_rot @ w  # (N, 3): sum_g b_ig w_g
        return self._w_trans @ v + np.cross(omega, x) - self._w_rot @ np.cross(w, origins)

    # -- the tick --------------------------------------------------------------------------
    def step(
        self,
        points: Any,
        gripper_poses: Any,
        point_velocity: Any,
        weights: Any = None,
        obstacles: Sequence[Obstacle] | ObstacleSet = (),
    ) -> Command:
        """One control tick.

        Args:
            points: (N, 3) sensed point positions, m.
            gripper_poses: (G, 7) rows ``[x, y, z, qx, qy, qz, qw]``, m.
            point_velocity: (N, 3) desired point velocity ``Pdot``, m/s.
            weights: (N,) non-negative row weights (0: no target), or None for all ones.
            obstacles: dr_qp obstacles (or an :class:`ObstacleSet`) the grippers must avoid.

        Returns:
            A :class:`Command` with the twists (G, 6) and what the tick did.
        """
        t_start = time.perf_counter()
        cfg = self.config
        x = as_points("points", points, self.n_points)
        poses = self._poses(gripper_poses)
        vel = as_points("point_velocity", point_velocity, self.n_points)
        w = self._weights(weights)
        obstacle_set = self._obstacles(obstacles)
        origins = poses[:, :3]
        timings: dict[str, float] = {}

        t0 = time.perf_counter()
        diff = x.take(self._pair_j, axis=0) - x.take(self._pair_i, axis=0)
        if self._pair_filter is not None:  # noisy sensing: low-pass the pair vectors (P, 3), not the points
            diff = self._pair_filter.update(diff)
        length = np.sqrt(np.einsum("ij,ij->i", diff, diff))  # 3x faster than norm(axis=1) on (P, 3)
        ratio = length / self.rest_lengths
        hit = np.flatnonzero(ratio > cfg.stretching_threshold) if cfg.stretching_avoidance else np.zeros(0, np.intp)
        term = cfg.stretching_avoidance and cfg.stretching_gain > 0 and hit.size > 0
        term = term and (self.mode == "pinv" or self.formulation == "paper" or cfg.constrained_stretching_term)
        srows = None
        if hit.size and ((term and cfg.stretching_form == "rates") or self.formulation == "constrained"):
            unit = diff[hit] / length[hit, None]
            i, j = self._pair_i[hit], self._pair_j[hit]
            srows = _separation_rows(x, origins, self._w_trans, self._w_rot, i, j, unit)  # (H, 6G)
        stretch = _Stretch(hit, length, srows)
        target = vel
        if term and cfg.stretching_form == "paper":
            target = vel.copy()
            _correction(
                self.n_points,
                diff[hit],
                cfg.stretching_gain * (length[hit] - self.rest_lengths[hit]),
                self._pair_i[hit],
                self._pair_j[hit],
                out=target,
            )
        timings["stretching"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        hess, grad = normal_equations(x, origins, self._w_trans, self._w_rot, w, target)
        if term and cfg.stretching_form == "rates" and srows is not None:
            # each over-stretched pair's own row: u^T (J_j - J_i) q = -gain (r - threshold l)
            rows = srows
            rates = -cfg.stretching_gain * (length[hit] - cfg.stretching_threshold * self.rest_lengths[hit])
            total = float(w.sum())
            weight = cfg.stretching_weight * (total if total > 0 else 1.0)
            hess = hess + weight * (rows.T @ rows)
            grad = grad + weight * (rows.T @ rates)
        timings["jacobian"] = time.perf_counter() - t0

        t0 = time.perf_counter()
        prox = self._proximities(poses, obstacle_set)
        nearest = [p[0] if p else None for p in prox]
        dist = np.array([np.inf if p is None else p.distance for p in nearest])
        gamma = gamma_of(dist, cfg.beta, cfg.min_distance)
        if not cfg.collision_avoidance:  # ablation: distances are still measured and reported
            gamma = np.zeros_like(gamma)
            nearest = [None] * len(nearest)
            prox = [[] for _ in prox]
        timings["collision"] = time.perf_counter() - t0

        limit = cfg.solver_time_limit
        state = _Tick(timings=timings, problems={}, deadline=None if limit is None else t_start + limit)
        self._limited = np.zeros(self.n_grippers, dtype=bool)
        if self.mode == "pinv":
            q = self._pinv_tick(hess, grad, origins, nearest, gamma, state)
        elif self.formulation == "paper":
            q = self._paper_qp_tick(hess, grad, origins, nearest, gamma, state)
        else:
            q = self._constrained_tick(hess, grad, origins, prox, nearest, gamma, stretch, state)

        twists = np.zeros((self.n_grippers, 6))
        twists.reshape(-1)[self._sel] = q
        clamped = self._clamp(twists) | self._limited
        timings["total"] = time.perf_counter() - t_start
        for key in ("build", "solve"):
            timings.setdefault(key, 0.0)
        return Command(
            twists=twists,
            gamma=gamma,
            obstacle_distance=dist,
            mode=self.mode,
            formulation=None if self.mode == "pinv" else self.formulation,
            solver=self.solver if self.mode == "qp" else None,
            active_rows=tuple(state.active),
            n_rows=state.n_rows,
            damped=state.damped,
            clamped=clamped,
            fallback_used=state.fallback_reason is not None,
            fallback_reason=state.fallback_reason,
            max_stretch_ratio=float(ratio.max()) if len(ratio) else float("nan"),
            stretched_pairs=int(hit.size),
            relaxed_rows=state.relaxed,
            least_violation_only=state.least_violation_only,
            timings=timings,
            problems=state.problems,
        )

    # -- the three tick bodies -------------------------------------------------------------
    def _least_squares_matrices(self, hess: FloatArray, grad: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Hessian (with the rotation weight of ``rotation_length``) and gradient of the least squares.

        Over all 6G columns, or over the 3G translation columns when ``rotation="none"``.
        """
        cfg = self.config
        if cfg.rotation_length > 0 and cfg.rotation != "none":
            # + s_g l^2 |w_g|^2 per gripper, s_g the mean of its translation diagonal
            hess = hess.copy()
            diag = np.diagonal(hess)
            s_g = diag[self._trans].reshape(self.n_grippers, 3).mean(axis=1)
            hess[self._rot_cols, self._rot_cols] += cfg.rotation_length**2 * np.repeat(s_g, 3)
        if cfg.rotation == "none":
            hess = hess[np.ix_(self._trans, self._trans)]
            grad = grad[self._trans]
        return hess, grad

    def _conditioning(self, hess: FloatArray) -> tuple[FloatArray, FloatArray, float, float | None]:
        """Eigen-decomposition of ``hess`` and the Tikhonov term when it is ill-conditioned.

        Returns ``(lam, vec, lam_max, delta)``: ``delta = (damping sigma_max)^2`` when
        ``sigma_min / sigma_max`` is below ``damping_threshold``, else None.
        """
        cfg = self.config
        lam, vec = np.linalg.eigh(hess)
        lam_max = float(lam[-1]) if lam.size else 0.0
        delta = None
        if lam_max > 1e-300 and np.sqrt(max(float(lam[0]), 0.0) / lam_max) < cfg.damping_threshold:
            delta = (cfg.damping**2) * lam_max
        return lam, vec, lam_max, delta

    def _exact_solve(self, hess: FloatArray, grad: FloatArray, state: _Tick, cond: Any = None) -> FloatArray:
        """Pseudo-inverse answer ``(J^T W J)^+ J^T W b``, damped when ill-conditioned."""
        lam, vec, lam_max, delta = self._conditioning(hess) if cond is None else cond
        if lam_max <= 1e-300:
            return np.zeros(len(grad))
        if delta is not None:
            state.damped = True
            return vec @ ((vec.T @ grad) / (np.maximum(lam, 0.0) + delta))
        return vec @ ((vec.T @ grad) / lam)

    def _pinv_tick(self, hess, grad, origins, nearest, gamma, state):  # type: ignore[no-untyped-def]
        t0 = time.perf_counter()
        h, g = self._least_squares_matrices(hess, grad)
        cond = self._conditioning(h)
        x = self._reduce(self._exact_solve(h, g, state, cond))
        x, _ = self._speed_limited(h, g, x, cond)
        x = self._equation_two(x, origins, nearest, gamma, state, use_qp=False)
        state.timings["solve"] = time.perf_counter() - t0
        return x

    def _paper_qp_tick(self, hess, grad, origins, nearest, gamma, state):  # type: ignore[no-untyped-def]
        t0 = time.perf_counter()
        h, g = self._least_squares_matrices(hess, grad)
        cond = self._conditioning(h)
        h_eff = self._qp_hessian(h, state, cond)
        if _scale(h_eff) == 0.0:  # no point has a target: equation (1) gives zero twists
            state.timings["build"] = time.perf_counter() - t0
            return self._equation_two(np.zeros(len(self._sel)), origins, nearest, gamma, state, use_qp=True)
        # the speed limit's multipliers (0 unless the unlimited answer is too fast) come from the
        # closed form; the QP then solves the same speed-limited least squares
        full = self._exact_solve(h, g, state, cond)
        exact = self._reduce(full)
        limited, mu = self._speed_limited(h, g, exact, cond)
        if mu is not None:
            h_eff = h_eff + np.diag(mu)
            full = limited
        # the solver's variable is y = x / (d size): d = diag(H)^-1/2 gives the Hessian a unit
        # diagonal, and size (the largest entry of the closed-form d^-1 x) gives y entries of
        # order 1 whatever k, so the +-LOOSE_BOUND box never binds (at k = 1e3 the unclamped
        # answer is ~1e20 m/s) and the solver's tolerances are relative to the answer
        d = _jacobi(h_eff)
        size = _answer_size(full / d)
        problem = qpmod.build_least_squares_problem(
            h_eff * np.outer(d, d),
            d * g / size,
            self.solver or "osqp",
            bound=qpmod.LOOSE_BOUND,
        )
        state.timings["build"] = time.perf_counter() - t0
        y = self._solve(problem, "least_squares", state, lambda: full / (d * size))
        x_solved = self._reduce(d * size * y)
        return self._equation_two(x_solved, origins, nearest, gamma, state, use_qp=True)

    def _speed_limited(
        self, hess: FloatArray, grad: FloatArray, exact: FloatArray, cond: Any
    ) -> tuple[FloatArray, FloatArray | None]:
        """The least-squares answer within each gripper's speed ball (``speed_limit="trust-region"``).

        ``min 1/2 q^T H q - g^T q`` s.t. ``|[v_g, c w_g]| <= max_speed`` per gripper, with
        ``c = max(rotation_speed_weight, rotation_length)`` (m/rad): the
        optimality conditions are ``(H + sum_g mu_g D_g) q = g`` with one multiplier
        ``mu_g >= 0`` per gripper, positive only for grippers at the limit.  Newton steps on
        ``1/|q_g|_D - 1/max_speed`` (the secular equation of trust-region methods, nearly linear
        in ``mu``) find them in a few 6G x 6G solves.  Unlike the clamp, which scales a too-fast
        answer as a whole, the limited answer keeps the motion that matters most: a heavily
        weighted row (an over-stretched pair) is served first.

        Returns:
            ``(q, mu)`` with ``mu`` (n,) the diagonal added to the Hessian, or ``(exact, None)``
            when the answer is within the limit, the clamp is configured, or rotation is
            ``"discard"`` (the solved and applied columns differ).
        """
        cfg = self.config
        if cfg.speed_limit != "trust-region" or cfg.rotation == "discard":
            return exact, None
        per, d, owner = self._speed_metric
        vmax = cfg.max_speed

        def norms(q: FloatArray) -> FloatArray:
            return np.sqrt((d * q * q).reshape(self.n_grippers, per).sum(axis=1))

        n = norms(exact)
        if np.all(n <= vmax * (1.0 + 1e-12)):
            return exact, None
        self._limited = np.zeros(self.n_grippers, dtype=bool)
        _, _, lam_max, delta = cond
        base = hess + (delta or 0.0) * np.eye(len(hess))
        # warm start from the last limited tick: consecutive ticks need nearly the same multipliers
        mu = self._speed_mu.copy() if self._speed_mu is not None and np.any(self._speed_mu > 0) else np.zeros(n.shape)
        for _ in range(SPEED_ITERATIONS):  # Newton on the secular equation, all grippers at once
            inverse = np.linalg.inv(base + np.diag(mu[owner] * d))  # 6G x 6G, SPD: one call, two uses
            q = inverse @ grad
            n = norms(q)
            active = (n > vmax) | (mu > 0)
            if np.all(np.abs(n - vmax)[mu > 0] <= 1e-10 * vmax) and np.all(n <= vmax * (1.0 + 1e-10)):
                break
            # dq/dmu_g = -M^-1 D_g q: one right-hand side per gripper
            rhs = np.zeros((len(q), self.n_grippers))
            rhs[np.arange(len(q)), owner] = d * q
            dq = -(inverse @ rhs)
            dn = np.einsum("i,i,ig->g", d, q, dq * (owner[:, None] == np.arange(self.n_grippers))) / n
            phi, dphi = 1.0 / n - 1.0 / vmax, -dn / n**2
            step = np.where(dphi > 0, mu - phi / np.where(dphi > 0, dphi, 1.0), 2.0 * mu + 1e-12 * lam_max)
            mu = np.where(active, np.maximum(step, 0.0), mu)
        self._speed_mu = mu
        self._limited = (n >= vmax * (1.0 - 1e-9)) | (mu > 0)
        return q, mu[owner] * d

    def _constrained_tick(
        self,
        hess: FloatArray,
        grad: FloatArray,
        origins: FloatArray,
        prox: list[list[Proximity]],
        nearest: list[Proximity | None],
        gamma: FloatArray,
        stretch: _Stretch,
        state: _Tick,
    ) -> FloatArray:
        """One QP: ``min 1/2 (q - q_ref)^T H (q - q_ref)`` with speed bounds and hard rows.

        ``q_ref`` is pinv mode's answer of equation (1) after its speed clamp, and ``H`` the
        least-squares Hessian, so the objective is equation (1)'s weighted least squares
        measured from the speed-limited answer: with no row active the QP returns exactly what
        pinv mode returns without obstacles, also when the clamp acts.  (Centring on the
        unclamped answer and clipping each component at the bounds turned the twist away from
        the least-squares direction whenever the clamp acted: the first fold lagged at 2.3 %
        of the side instead of 0.7 %.)  When the rows cannot all hold (a start inside
        ``d_min``, a pair the user stretches faster than the grippers can give way), the QP is
        solved in two steps: the least violation of each row (:data:`RELAXATION_MARGIN`), then the
        QP with the rows relaxed by it; ``Command.relaxed_rows`` says which rows gave way and by
        how much.
        """
        cfg = self.config
        t0 = time.perf_counter()
        h, g = self._least_squares_matrices(hess, grad)
        cond: Any = self._conditioning(h)
        exact = self._reduce(self._exact_solve(h, g, state, cond))
        limited, _ = self._speed_limited(h, g, exact, cond)
        reference = self._clamped(limited)
        if cfg.rotation == "discard":  # the QP runs over the translation block
            h, cond = h[np.ix_(self._trans, self._trans)], None
        h_eff = self._qp_hessian(h, state, cond)
        if not np.any(h_eff):  # no point has a target: keep the grippers still unless a row says otherwise
            h_eff = np.eye(len(h_eff))
        rows, rhs, labels = self._constraint_rows(origins, prox, stretch)
        lb, ub = self._bounds()
        scale = _scale(h_eff) or 1.0
        state.timings["build"] = time.perf_counter() - t0
        state.n_rows = len(rhs)

        def fallback() -> FloatArray:  # pinv mode's answer: equations (1) and (2)
            return self._equation_two(exact, origins, nearest, gamma, state, use_qp=False)

        x, held = self._solve_rows(h_eff / scale, reference, rows, rhs, lb, ub, state, fallback)
        if state.fallback_reason is None:
            # the bounds are a box, the speed limit a ball: bring the answer into the ball along
            # a path on which every (relaxed) row holds, so that the clamp has nothing to do
            x = self._into_speed_ball(x, rows, held, lb, ub, state)
            if len(rhs):  # what the command (after the clamp, if it must act) does to each row
                over = rows @ self._clamped(x) - rhs
                state.relaxed = {lab: float(v) for lab, v in zip(labels, over) if v > RELAXED_REPORT}
            state.active = _active_labels(x, rows, rhs, labels, lb, ub, self._bound_labels())
        return x

    def _into_speed_ball(
        self,
        x: FloatArray,
        rows: FloatArray,
        rhs: FloatArray,
        lb: FloatArray,
        ub: FloatArray,
        state: _Tick,
    ) -> FloatArray:
        """The constrained answer within the speed limit, its rows still holding.

        The QP bounds each component (a box); the speed limit bounds each gripper's
        ``|[v, rotation_speed_weight w]|`` (a ball inside the box's corners).  Scaling a too-fast
        answer (the clamp) would undo a row that asks for a retreat (``G x <= h < 0``), so the
        answer moves instead towards ``x0``, the slowest twist that holds every row (``x0 = 0``
        when no row asks for a retreat; otherwise one more QP, ``min |x0|^2`` under the rows),
        to the last point of the segment inside every ball.  The rows are convex: they hold on
        the whole segment.  When even ``x0`` is too fast for a gripper (the rows and the speed
        limit contradict each other), the clamp acts and ``Command.relaxed_rows`` reports the
        rows it undoes.
        """
        cfg = self.config
        per = len(self._sel) // self.n_grippers
        metric = np.tile([1.0] * 3 + [cfg.rotation_speed_weight**2] * 3, self.n_grippers)[self._sel]

        def speeds(q: FloatArray) -> FloatArray:
            return np.sqrt((metric * q * q).reshape(self.n_grippers, per).sum(axis=1))

        vmax = cfg.max_speed
        if np.all(speeds(x) <= vmax * (1.0 + 1e-12)):
            return x
        x0 = np.zeros_like(x)
        if len(rhs) and np.any(rhs < 0):
            x0 = self._slowest(metric, rows, rhs, lb, ub, speeds, state)
        # the rows need more speed than the limit allows (beyond the solver's tolerance: an
        # interior-point x0 on the ball is 1e-8 outside it)
        if not np.all(speeds(x0) <= vmax * (1.0 + 1e-6)):
            return x  # the clamp acts; the caller reports the rows it undoes
        a = (x0 * np.sqrt(metric)).reshape(self.n_grippers, per)
        b = ((x - x0) * np.sqrt(metric)).reshape(self.n_grippers, per)
        aa, ab, bb = (a * a).sum(axis=1), (a * b).sum(axis=1), (b * b).sum(axis=1)
        # the largest t in [0, 1] with |a + t b| <= vmax, per gripper; grippers that share a
        # row (a stretching pair between them) share the smallest t of their group, so that
        # every row sees a point of one segment
        root = np.sqrt(np.maximum(ab * ab - bb * (aa - vmax * vmax), 0.0))
        t = np.clip(np.where(bb > 0, (-ab + root) / np.where(bb > 0, bb, 1.0), 1.0), 0.0, 1.0)
        support = (np.abs(rows).reshape(len(rows), self.n_grippers, per).max(axis=2) > 0).astype(float)
        _, group = connected_components(sp.csr_matrix(support.T @ support), directed=False)
        t = _group_min(t, group)
        step = np.repeat(t * (1.0 - 1e-12), per)
        return x0 + step * (x - x0)

    def _slowest(self, metric, rows, rhs, lb, ub, speeds, state):  # type: ignore[no-untyped-def]
        """A twist that holds every row with each gripper within the speed limit, if one is found.

        ``min sum_g c_g |q_g|^2`` under the rows (a QP, labelled ``slowest``), with the weights
        ``c_g`` multiplied by each gripper's speed (Lawson's algorithm for minimax problems), up
        to :data:`SLOWEST_ITERATIONS` times or until the tick's time is spent: the twist that minimises the fastest gripper's speed
        (a cone program) minimises such a weighted sum for some weights, and a stretching row
        shared by two grippers lets one move for the other.  (With equal weights a random tick
        had a gripper at 0.21 m/s where 0.186 m/s was possible for every gripper.)  Returns
        the last twist found (``inf`` entries when none was).
        """
        per = len(metric) // self.n_grippers
        vmax = self.config.max_speed
        c = np.ones(self.n_grippers)
        x0 = np.full(len(metric), np.inf)
        for _ in range(SLOWEST_ITERATIONS):
            t0 = time.perf_counter()
            weight = metric * np.repeat(c, per)
            problem = qpmod.build_constrained_problem(
                np.diag(weight), np.zeros(len(metric)), rows, rhs, lb, ub, self.solver or "osqp"
            )
            state.timings["build"] += time.perf_counter() - t0
            try:
                x0 = self._solve(problem, "slowest", state, None)
            except NoSolutionFound:  # out of time (or the solver failed): the last one found
                return x0
            v = speeds(x0)
            if np.all(v <= vmax * (1.0 + 1e-6)):
                break
            c = c * np.maximum(v / v.max(), 1e-6)  # Lawson's update for the minimax answer
            c = c / c.max()
        return x0

    def _solve_rows(
        self,
        hess: FloatArray,
        reference: FloatArray,
        rows: FloatArray,
        rhs: FloatArray,
        lb: FloatArray,
        ub: FloatArray,
        state: _Tick,
        fallback: Any,
    ) -> tuple[FloatArray, FloatArray]:
        """The constrained QP with hard rows; when they cannot all hold, with each row relaxed
        by its least violation (``least_violation``, then ``constrained_relaxed``).

        Returns:
            The answer (n,) and the right-hand sides (m,) it was solved with.
        """
        solver = self.solver or "osqp"
        t0 = time.perf_counter()
        problem = qpmod.build_constrained_problem(hess, reference, rows, rhs, lb, ub, solver)
        state.timings["build"] += time.perf_counter() - t0
        if len(rhs) == 0:
            return self._solve(problem, "constrained", state, fallback), rhs
        try:
            return self._solve(problem, "constrained", state, None), rhs
        except NoSolutionFound as exc:  # infeasible rows: let each give way as little as it must
            if exc.info.get("time_limit"):  # out of time, not out of room: no relaxation
                if fallback is None or self.config.fallback != "pinv":
                    raise
                state.fallback_reason = f"constrained: {exc}"
                return fallback(), rhs
        t0 = time.perf_counter()
        least = qpmod.build_least_violation_problem(rows, rhs, lb, ub, solver, hess, reference)
        state.timings["build"] += time.perf_counter() - t0
        n = len(reference)
        try:
            x1 = self._solve(least, "least_violation", state, None)[:n]
        except NoSolutionFound as exc:
            if fallback is not None and self.config.fallback == "pinv":
                state.fallback_reason = f"least_violation: {exc}"
                return fallback(), rhs
            x1 = _least_violating(exc, rows, rhs, lb, ub)
        # each row gives way by what it violates at x1 (x1 holds the relaxed rows by construction)
        relaxed = np.maximum(rhs, rows @ x1) + RELAXATION_MARGIN * (1.0 + np.abs(rhs))
        t0 = time.perf_counter()
        problem = qpmod.build_constrained_problem(hess, reference, rows, relaxed, lb, ub, solver)
        state.timings["build"] += time.perf_counter() - t0
        try:
            return self._solve(problem, "constrained_relaxed", state, None), relaxed
        except NoSolutionFound:
            # the relaxed rows leave a sliver (often a point) that iterative solvers do not
            # resolve: the least-violation twist is already the one nearest the task's answer
            state.least_violation_only = True
            return x1, relaxed

    # -- pieces ----------------------------------------------------------------------------
    def _equation_two(self, x, origins, nearest, gamma, state, *, use_qp):  # type: ignore[no-untyped-def]
        """Blend each gripper's twist with the obstacle push of equation (2)."""
        cfg = self.config
        per = len(self._sel) // self.n_grippers
        out = x.copy()
        for gi, prox in enumerate(nearest):  # one iteration per gripper, not per node
            if prox is None or gamma[gi] <= 0.0:
                continue
            lever = prox.point_on_gripper - origins[gi]
            qg = x[gi * per : (gi + 1) * per]
            push = cfg.push_speed * prox.normal
            # equation (2)'s projection J_p^+ xdot_p + (I - J_p^+ J_p) qdot, in closed form
            # (translation-only rotation modes: J_p = I3)
            exact = _avoid_rigid(qg, lever, push)
            if use_qp:
                t0 = time.perf_counter()
                jp = _rigid_point_jacobian(lever)[:, :per]
                label = f"projection[{gi}]"
                size = _answer_size(np.concatenate([qg, push]))  # as in the least squares: order 1
                problem = qpmod.build_projection_problem(qg / size, jp, push / size, self.solver)  # type: ignore[arg-type]
                state.timings["build"] = state.timings.get("build", 0.0) + time.perf_counter() - t0
                projected = size * self._solve(problem, label, state, partial(np.divide, exact, size))
            else:
                projected = exact
            out[gi * per : (gi + 1) * per] = gamma[gi] * projected + (1.0 - gamma[gi]) * qg
        return out

    def _solve(self, problem, label, state, fallback):  # type: ignore[no-untyped-def]
        cfg = self.config
        t0 = time.perf_counter()
        state.problems[label] = problem
        init = self._warm.get(label) if cfg.warm_start else None
        if init is not None and len(init) != len(problem.q):
            init = None
        remaining = None if state.deadline is None else state.deadline - t0
        try:
            if remaining is not None and remaining <= 0.0:  # the tick's time is spent: no solver call
                info = {
                    "error": f"the tick's time limit (solver_time_limit = {cfg.solver_time_limit:g} s) is spent",
                    "time_limit": True,
                }
                raise NoSolutionFound(self.solver, problem, label, info)  # type: ignore[arg-type]
            solution = qpmod.solve(
                problem,
                self.solver,  # type: ignore[arg-type]
                label=label,
                initvals=init,
                options=cfg.solver_options,
                time_limit=remaining,
            )
            x = np.asarray(solution.x, dtype=np.float64)
            self._warm[label] = x
        except NoSolutionFound as exc:
            state.timings["solve"] = state.timings.get("solve", 0.0) + time.perf_counter() - t0
            if fallback is None or cfg.fallback != "pinv":  # None: the caller handles the failure
                raise
            state.fallback_reason = f"{label}: {exc}"
            return fallback()
        state.timings["solve"] = state.timings.get("solve", 0.0) + time.perf_counter() - t0
        return x

    def _qp_hessian(self, hess: FloatArray, state: _Tick, cond: Any = None) -> FloatArray:
        """The Hessian a QP solver gets: damped exactly as pinv mode, else with ``eps I``."""
        _, _, lam_max, delta = self._conditioning(hess) if cond is None else cond
        if lam_max <= 1e-300:
            return np.zeros_like(hess)
        if delta is not None:
            state.damped = True
            return hess + delta * np.eye(len(hess))
        return hess + self.config.qp_regularization * lam_max * np.eye(len(hess))

    def _constraint_rows(
        self, origins: FloatArray, prox: list[list[Proximity]], stretch: _Stretch
    ) -> tuple[FloatArray, FloatArray, list[str]]:
        """Collision and stretching velocity dampers ``G x <= h`` over the solved columns.

        * collision, per gripper and nearby obstacle: ``-n^T J_p q <= (d - d_min) / T``;
        * stretching, per pair over the trigger: ``u^T (J_j - J_i) q <= gain (limit l - r)``,
          so a pair may lengthen ever more slowly as it nears ``stretch_limit`` and must shorten
          above it.

        Each row is normalised to unit norm, and a right-hand side below ``-max_speed`` is raised
        to it: the row then asks for the fastest retreat that the speed bounds allow, and one
        row alone is always feasible.
        """
        cfg = self.config
        ncols = 6 * self.n_grippers
        rows: list[FloatArray] = []
        rhs: list[float] = []
        labels: list[str] = []
        for gi, found in enumerate(prox):  # per gripper and nearby obstacle
            for p in found:
                row = np.zeros(ncols)
                # -(n^T J_p) = [-n, n x r] for J_p = [I3 | -[r]x], r = p - o
                nx, ny, nz = p.normal.tolist()
                rx, ry, rz = (p.point_on_gripper - origins[gi]).tolist()
                row[6 * gi : 6 * gi + 6] = (-nx, -ny, -nz, ny * rz - nz * ry, nz * rx - nx * rz, nx * ry - ny * rx)
                rows.append(row)
                rhs.append((p.distance - cfg.min_distance) / cfg.collision_horizon)
                labels.append(f"collision[{gi},{p.obstacle}]")
        hit = stretch.hit
        if hit.size and stretch.rows is not None:
            rows.extend(stretch.rows)
            limit = cfg.stretch_limit * self.rest_lengths[hit]
            rhs.extend((cfg.stretching_gain * (limit - stretch.length[hit])).tolist())
            i, j = self._pair_i[hit], self._pair_j[hit]
            labels.extend(f"stretch[{a},{b}]" for a, b in zip(i.tolist(), j.tolist()))
        if not rows:
            return np.zeros((0, len(self._sel))), np.zeros(0), []
        g_mat = np.array(rows)[:, self._sel]
        h_vec = np.array(rhs)
        norms = np.linalg.norm(g_mat, axis=1)
        keep = norms > 1e-12
        keep |= h_vec < 0  # an all-zero row with negative rhs is infeasible: let the solver say so
        norms = np.where(norms > 1e-12, norms, 1.0)
        g_mat, h_vec = g_mat[keep] / norms[keep, None], h_vec[keep] / norms[keep]
        # a unit row can always be met within the speed bounds at -max_speed: a damper that asks
        # for more (a gripper deep inside d_min, a pair far over the limit) asks for that much
        h_vec = np.maximum(h_vec, -cfg.max_speed)
        return g_mat, h_vec, [lab for lab, k in zip(labels, keep) if k]

    def _bounds(self) -> tuple[FloatArray, FloatArray]:
        cfg = self.config
        one = np.array([cfg.max_speed] * 3 + [cfg.max_speed / cfg.rotation_speed_weight] * 3)
        ub = np.tile(one, self.n_grippers)[self._sel]
        return -ub, ub

    def _bound_labels(self) -> list[str]:
        names = ("vx", "vy", "vz", "wx", "wy", "wz")
        every = [f"speed[{g}].{names[k]}" for g in range(self.n_grippers) for k in range(6)]
        return [every[c] for c in self._sel]

    def _reduce(self, x: FloatArray) -> FloatArray:
        """The applied columns of a least-squares answer: its translation part for ``"discard"``."""
        return x[self._trans] if self.config.rotation == "discard" else x

    def _clamped(self, x: FloatArray) -> FloatArray:
        """The speed clamp of :meth:`_clamp` applied to an answer over the solved columns."""
        twists = np.zeros((self.n_grippers, 6))
        twists.reshape(-1)[self._sel] = x
        self._clamp(twists)
        return twists.reshape(-1)[self._sel]

    def _clamp(self, twists: FloatArray) -> FloatArray:
        """Scale each twist so that ``|[v, rotation_speed_weight w]| <= max_speed`` (in place)."""
        cfg = self.config
        c2 = cfg.rotation_speed_weight**2
        norm = np.sqrt((twists * twists) @ np.array([1.0, 1.0, 1.0, c2, c2, c2]))  # one product, no reductions
        factor = np.minimum(1.0, cfg.max_speed / np.maximum(norm, 1e-300))
        twists *= factor[:, None]
        return factor < 1.0

    def _proximities(self, poses: FloatArray, obstacle_set: ObstacleSet) -> list[list[Proximity]]:
        if len(obstacle_set) == 0:
            return [[] for _ in range(self.n_grippers)]
        out = []
        for gi, obj in enumerate(self._fcl):  # one FCL object per gripper
            obj.setTransform(_fcl_transform(poses[gi, :3], poses[gi, 3:]))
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


@dataclass(frozen=True)
class _Stretch:
    """The tick's over-stretched pairs: indices ``hit`` (H,), lengths of every pair (P,), m (as
    the controller saw them), and their separation rows (H, 6G) when a part of the tick needs them."""

    hit: IntArray
    length: FloatArray
    rows: FloatArray | None


@dataclass
class _Tick:
    """Mutable record of one tick, turned into the frozen Command at the end."""

    timings: dict[str, float]
    problems: dict[str, Any]
    active: list[str] = field(default_factory=list)
    n_rows: int = 0
    damped: bool = False
    fallback_reason: str | None = None
    relaxed: dict[str, float] = field(default_factory=dict)
    least_violation_only: bool = False
    deadline: float | None = None  # perf_counter() by which the tick's QPs must be solved


#: Largest number of Newton steps of the speed-limited least squares (a tick needs 3 to 6).
SPEED_ITERATIONS = 30

#: When the constrained rows cannot all hold, each gives way by its least violation (found
#: by :func:`dr_qp.qp.build_least_violation_problem`) plus this margin times ``1 + |h|``, so
#: that the relaxed QP is strictly feasible for interior-point solvers.
RELAXATION_MARGIN = 1e-9

#: Largest number of reweighted QPs for the slowest twist under the rows (see ``_slowest``).
SLOWEST_ITERATIONS = 30

#: Violations above this (m/s, normalised rows) are reported in ``Command.relaxed_rows``.
RELAXED_REPORT = 1e-7


def _scale(h: FloatArray) -> float:
    """Largest diagonal entry: the QP is divided by it so solvers see entries of order 1."""
    return float(np.max(np.abs(np.diag(h)))) if h.size else 0.0


def _least_violating(
    exc: NoSolutionFound, rows: FloatArray, rhs: FloatArray, lb: FloatArray, ub: FloatArray
) -> FloatArray:
    """A twist (n,) for rows whose least-violation QP failed: the solver's inaccurate answer
    (clarabel's "AlmostSolved", osqp's "solved inaccurate"), clipped to the bounds, when it
    violates the rows less than stopping does; otherwise stopping, ``0``.  Either relaxes the
    rows validly: each gives way by what it violates there."""
    n = rows.shape[1]
    zero = np.zeros(n)
    got = None if exc.solution is None else exc.solution.x
    if got is None or len(got) < n or not np.all(np.isfinite(got)):
        return zero
    x = np.clip(np.asarray(got[:n], dtype=float), lb, ub)
    worse = np.linalg.norm(np.maximum(rows @ x - rhs, 0.0)) > np.linalg.norm(np.maximum(-rhs, 0.0))
    return zero if worse else x


def _group_min(values: FloatArray, group: IntArray) -> FloatArray:
    """Each entry replaced by the smallest entry of its group."""
    least = np.full(int(group.max()) + 1, np.inf)
    np.minimum.at(least, group, values)
    return least[group]


def _jacobi(h: FloatArray) -> FloatArray:
    """``diag(h)^-1/2`` (1 where the diagonal is not positive): the Jacobi scaling of a QP's variable."""
    diag = np.diagonal(h)
    return 1.0 / np.sqrt(np.where(diag > 0.0, diag, 1.0))


def _answer_size(x: FloatArray) -> float:
    """Scale of a QP's variable: the largest entry of an estimate of its answer, at least 1.

    A QP is solved for ``x / size``; below 1 (m/s, rad/s) it is left as it is, since the
    solvers' absolute tolerances are then already small next to the speed limit.
    """
    top = float(np.max(np.abs(x))) if x.size else 0.0
    return top if np.isfinite(top) and top > 1.0 else 1.0


def _active_labels(x, rows, rhs, labels, lb, ub, bound_labels, tol: float = 1e-6) -> list[str]:  # type: ignore[no-untyped-def]
    active = []
    if len(rhs):
        slack = rhs - rows @ x
        active += [lab for lab, s, r in zip(labels, slack, rhs) if s <= tol * (1.0 + abs(r))]
    at_bound = (x - lb <= tol * (1 + np.abs(lb))) | (ub - x <= tol * (1 + np.abs(ub)))
    active += [bound_labels[k] for k in np.flatnonzero(at_bound)]
    return active
