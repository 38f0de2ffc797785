"""Building a tick: what the formulations read, computed once from the checked input.

:meth:`dr_qp.Controller.step` checks its input (:mod:`dr_qp.inputs`) and hands it to its
:class:`TickBuilder`, which computes the :class:`dr_qp.Tick` in three timed stages: the stretch
pairs' geometry and the least squares' target (``stretching``), the grippers' proximities and
gamma (``collision``), and the objective's first two terms, the task's rows and the stretching
term (``jacobian``, :mod:`dr_qp.objective`).  All of it is vectorised numpy on (N, G) arrays, with one FCL query per gripper
and nearby obstacle: no Python loop over nodes or pairs.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from ._validation import FloatArray, IntArray, check_choice
from .collision import Gamma
from .config import TASK_SCALINGS, ControllerConfig
from .formulations import Formulation
from .geometry import row_norms
from .inputs import TickInput
from .models import Model, translation_response
from .objective import PointTask, RotationWeight, Stretching
from .proximity_queries import GripperQueries, ObstacleSet, Proximity
from .sensing import PointTracker
from .stretching import StretchPairs, chain_threshold, filter_factor
from .tick import Tick, TickQueries, TickRecord

__all__ = ["TickBuilder", "PairState", "stretch_and_tracker"]


class PairState(NamedTuple):
    """One tick's stretch pairs: vectors, lengths, ratios, the stretched ones, whether the term acts.

    ``diff`` (P, 3) m, ``length`` and ``ratio`` (P,), ``hit`` (H,) indices, ``term`` bool.
    """

    diff: FloatArray
    length: FloatArray
    ratio: FloatArray
    hit: IntArray
    term: bool


def stretch_and_tracker(
    rest_points: FloatArray, links: IntArray, config: ControllerConfig, fixed: bool
) -> tuple[StretchPairs, PointTracker]:
    """The stretch pairs (they follow the sensing noise) and the point tracker of a controller's configuration.

    Their ``from_config``: :class:`dr_qp.stretching.StretchPairs` and
    :class:`dr_qp.sensing.PointTracker` take their own parameters.
    """
    cfg = config
    alpha, noise_factor = filter_factor(cfg.control_period, cfg.stretch_filter_time)
    stretch = StretchPairs(
        rest_points,
        links,
        cfg.stretching_threshold,
        alpha,
        noise_factor,
        fixed=fixed,
        concentration=cfg.chain_concentration,
    )
    stretch.use(cfg.sensing_noise, exact=True)  # a declared noise: its pairs from the start
    tracker = PointTracker(
        len(rest_points),
        links,
        stretch.spacing,
        cfg.control_period,
        cfg.stretching_threshold,
        declared_noise=cfg.sensing_noise,
        estimate_noise=cfg.noise_estimation,
        outlier_gate=cfg.outlier_gate,
        latency=cfg.sensing_latency,
        unseen_horizon=cfg.unseen_horizon,
        estimate_gain=cfg.gain_estimation,
        rest_points=rest_points,
    )
    return stretch, tracker


class TickBuilder:
    """Computes a controller's :class:`dr_qp.Tick` from its checked input.

    Args:
        stretch: its stretch pairs; tracker: its point tracker (:func:`stretch_and_tracker`).
        grippers: its grippers' queries (:class:`dr_qp.proximity_queries.GripperQueries`).
        stretching: its stretching term (:class:`dr_qp.objective.Stretching`; its
            ``in_objective`` says whether the formulation wants it).
        gamma: equation (2)'s gamma and the obstacle query's range (:class:`dr_qp.collision.Gamma`).
        rotation: the rotation weight (:class:`dr_qp.objective.RotationWeight`), or None.
        task_scaling: ``"rigidity"`` or ``"none"`` (:attr:`dr_qp.ControllerConfig.task_scaling`).
        gain_estimation: scale the model by the tracker's measured gain.
        stretching_avoidance: False (an ablation): no pair is ever stretched.

    :meth:`from_config` reads a controller's configuration.

    Attributes:
        task, stretching: the objective's first two terms, which :meth:`build` adds into the
            tick's Hessian and gradient (:mod:`dr_qp.objective`).
        rotation: the rotation weight, the objective's last term, or None when it is off
            (``rotation="none"`` or ``rotation_length`` 0); the controller adds it.
    """

    def __init__(
        self,
        stretch: StretchPairs,
        tracker: PointTracker,
        grippers: GripperQueries,
        stretching: Stretching,
        *,
        gamma: Gamma | None = None,
        rotation: RotationWeight | None = None,
        task_scaling: str = "rigidity",
        gain_estimation: bool = False,
        stretching_avoidance: bool = True,
    ) -> None:
        self.stretch = stretch
        self.tracker = tracker
        self.grippers = grippers
        self.task = PointTask()
        self.stretching = stretching
        self.gamma = Gamma() if gamma is None else gamma
        self.rotation = rotation
        self.task_scaling = check_choice("task_scaling", task_scaling, TASK_SCALINGS)
        self.gain_estimation = bool(gain_estimation)
        self.stretching_avoidance = bool(stretching_avoidance)

    @classmethod
    def from_config(
        cls,
        config: ControllerConfig,
        stretch: StretchPairs,
        tracker: PointTracker,
        grippers: GripperQueries,
        formulation: Formulation,
        stretching: Stretching,
    ) -> TickBuilder:
        """The tick builder of a controller: its configuration, and whether its formulation wants the stretching term."""
        stretching.in_objective = formulation.stretching_term(config) and config.stretching_gain > 0
        on = config.rotation != "none" and config.rotation_length > 0
        return cls(
            stretch,
            tracker,
            grippers,
            stretching,
            gamma=Gamma.from_config(config),
            rotation=RotationWeight(config.rotation_length) if on else None,
            task_scaling=config.task_scaling,
            gain_estimation=config.gain_estimation,
            stretching_avoidance=config.stretching_avoidance,
        )

    def build(self, given: TickInput, model: Model, record: TickRecord) -> Tick:
        """The tick for ``given`` and the model; the stages' seconds go into ``record``."""
        x, poses, w, vel = given.points, given.poses, given.weights, given.velocity
        origins = poses[:, :3]
        if self.task_scaling == "rigidity":  # far points ask for what the model can give them
            vel = vel * translation_response(model, x, origins)[:, None]
        t0 = time.perf_counter()  # the three stages timed inline: this runs every tick
        pairs = self.pair_state(x)
        sp = self.stretch
        target = self.stretching.target(vel, pairs, sp.rest_lengths, sp.i, sp.j)
        t1 = time.perf_counter()
        prox, nearest, dist, gamma = self.collision_state(poses, given.obstacles)
        t2 = time.perf_counter()
        n = 6 * len(origins)
        gain = self.tracker.gain.value if self.gain_estimation else 1.0
        tick = Tick(
            points=x,
            poses=poses,
            origins=origins,
            velocity=vel,
            weights=w,
            target=target,
            pair_vector=pairs.diff,
            pair_length=pairs.length,
            pair_ratio=pairs.ratio,
            stretched=pairs.hit,
            proximities=prox,
            nearest=nearest,
            distance=dist,
            gamma=gamma,
            hessian=np.zeros((n, n)),
            gradient=np.zeros(n),
            pairs=sp.pairs,
            rest_lengths=sp.rest_lengths,
            strain_scale=sp.strain_scale,
            queries=TickQueries(model, gain),
        )
        # the task first: a model that picks among arms picks here; the stretching term after it,
        # only when it acts (its objective is zero otherwise)
        terms = (self.task, self.stretching) if pairs.term else (self.task,)
        for term in terms:
            hess, grad = term.objective(tick)
            np.add(tick.hessian, hess, out=tick.hessian)
            np.add(tick.gradient, grad, out=tick.gradient)
        t3 = time.perf_counter()
        record.timings.update(stretching=t1 - t0, collision=t2 - t1, jacobian=t3 - t2)
        return tick

    def pair_state(self, x: FloatArray) -> PairState:
        """The stretch pairs' vectors (filtered under noise), lengths, ratios and the stretched ones."""
        sp = self.stretch
        if not sp.fixed or self.tracker.declared == 0:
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
        # under noise a pair is judged only once its filter has settled (one time constant)
        on = self.stretching_avoidance and (sp.filter is None or sp.filter.settled)
        trigger = chain_threshold(self.stretching.threshold, sp.strain_scale)
        hit = np.flatnonzero(ratio > trigger) if on else np.zeros(0, np.intp)
        return PairState(diff, length, ratio, hit, self.stretching.acts(hit.size))

    def collision_state(
        self, poses: FloatArray, obstacle_set: ObstacleSet
    ) -> tuple[list[list[Proximity]], list[Proximity | None], FloatArray, FloatArray]:
        """Per gripper: the obstacles in range, the nearest, its distance and gamma."""
        prox = self.grippers.query(poses, obstacle_set, self.gamma.influence)
        nearest: list[Proximity | None] = [p[0] if p else None for p in prox]
        dist = np.array([np.inf if p is None else p.distance for p in nearest])
        gamma = self.gamma(dist)
        if not self.gamma.on:  # ablation: distances are still measured and reported
            nearest = [None] * len(nearest)
            prox = [[] for _ in prox]
        return prox, nearest, dist, gamma
