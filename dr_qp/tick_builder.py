"""Building a tick: what the formulations read, computed once from the checked input.

:meth:`dr_qp.Controller.step` checks its input (:mod:`dr_qp.inputs`) and hands it to its
:class:`TickBuilder`, which computes the :class:`dr_qp.Tick` in three timed stages: the stretch
pairs' geometry and the least squares' target (``stretching``), the model's normal equations
with the stretching rows (``jacobian``), and the grippers' proximities and gamma
(``collision``).  All of it is vectorised numpy on (N, G) arrays, with one FCL query per gripper
and nearby obstacle: no Python loop over nodes or pairs.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import numpy as np

from ._validation import FloatArray, IntArray
from .collision import gamma_of
from .config import ControllerConfig
from .formulations import Formulation
from .geometry import row_norms
from .inputs import TickInput
from .models import Model, translation_response
from .proximity_queries import GripperQueries, ObstacleSet, Proximity
from .sensing import PointTracker
from .stretching import StretchPairs, add_pair_correction, filter_factor, pair_separation_rows
from .tick import Tick, TickRecord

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
    """The stretch pairs (they follow the sensing noise) and the point tracker of a controller."""
    cfg = config
    alpha, noise_factor = filter_factor(cfg.control_period, cfg.stretch_filter_time)
    stretch = StretchPairs(rest_points, links, cfg.stretching_threshold, alpha, noise_factor, fixed=fixed)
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
        config: the controller's configuration.
        stretch: its stretch pairs; tracker: its point tracker (:func:`stretch_and_tracker`).
        grippers: its grippers' queries (:class:`dr_qp.proximity_queries.GripperQueries`).
    """

    def __init__(
        self, config: ControllerConfig, stretch: StretchPairs, tracker: PointTracker, grippers: GripperQueries
    ) -> None:
        self.config = config
        self.stretch = stretch
        self.tracker = tracker
        self.grippers = grippers
        self.influence = config.influence_distance()

    def build(self, given: TickInput, model: Model, formulation: Formulation, record: TickRecord) -> Tick:
        """The tick for ``given``, the model and the formulation; the stages' seconds go into ``record``."""
        x, poses, w, vel = given.points, given.poses, given.weights, given.velocity
        origins = poses[:, :3]
        if self.config.task_scaling == "rigidity":  # far points ask for what the model can give them
            vel = vel * translation_response(model, x, origins)[:, None]
        t0 = time.perf_counter()  # the three stages timed inline: this runs every tick
        pairs = self.pair_state(x, formulation)
        target = self.target(vel, pairs)
        t1 = time.perf_counter()
        hessian, gradient, separation = self.normal_equations(model, formulation, x, origins, w, target, pairs)
        t2 = time.perf_counter()
        prox, nearest, dist, gamma = self.collision_state(poses, given.obstacles)
        t3 = time.perf_counter()
        record.timings.update(stretching=t1 - t0, jacobian=t2 - t1, collision=t3 - t2)
        sp = self.stretch
        return Tick(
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

    def pair_state(self, x: FloatArray, formulation: Formulation) -> PairState:
        """The stretch pairs' vectors (filtered under noise), lengths, ratios and the stretched ones."""
        cfg = self.config
        sp = self.stretch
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
        # under noise a pair is judged only once its filter has settled (one time constant)
        on = cfg.stretching_avoidance and (sp.filter is None or sp.filter.settled)
        hit = np.flatnonzero(ratio > cfg.stretching_threshold) if on else np.zeros(0, np.intp)
        term = on and cfg.stretching_gain > 0 and hit.size > 0
        term = term and formulation.stretching_term(cfg)
        return PairState(diff, length, ratio, hit, term)

    def target(self, vel: FloatArray, pairs: PairState) -> FloatArray:
        """The least squares' right-hand side: ``Pdot``, plus the paper's ``Pdot_s`` in its form."""
        cfg, sp = self.config, self.stretch
        if not (pairs.term and cfg.stretching_form == "paper"):
            return vel
        hit = pairs.hit
        target = vel.copy()
        excess = cfg.stretching_gain * (pairs.length[hit] - sp.rest_lengths[hit])
        add_pair_correction(len(vel), pairs.diff[hit], excess, sp.i[hit], sp.j[hit], out=target)
        return target

    def normal_equations(
        self,
        model: Model,
        formulation: Formulation,
        x: FloatArray,
        origins: FloatArray,
        w: FloatArray,
        target: FloatArray,
        pairs: PairState,
    ) -> tuple[FloatArray, FloatArray, FloatArray | None]:
        """``J^T W J`` and ``J^T W b`` with the stretching rates' rows, and the stretched pairs' rows."""
        cfg, sp = self.config, self.stretch
        hit, term = pairs.hit, pairs.term
        # the normal equations first: a model that picks among arms picks this tick's arm here
        hessian, gradient = model.normal_equations(x, origins, w, target)
        gain = self.tracker.gain.value if cfg.gain_estimation else 1.0
        if gain != 1.0:  # the model's measured gain: J scaled by it, so J^T W J by its square
            hessian, gradient = (gain * gain) * hessian, gain * gradient
        separation = None
        if hit.size and ((term and cfg.stretching_form == "rates") or formulation.stretched_rows):
            unit = pairs.diff[hit] / pairs.length[hit, None]
            ends = np.concatenate([sp.i[hit], sp.j[hit]])
            separation = pair_separation_rows(model.point_rows(x, origins, ends), unit)  # (H, 6G)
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

    def collision_state(
        self, poses: FloatArray, obstacle_set: ObstacleSet
    ) -> tuple[list[list[Proximity]], list[Proximity | None], FloatArray, FloatArray]:
        """Per gripper: the obstacles in range, the nearest, its distance and gamma."""
        cfg = self.config
        prox = self.grippers.query(poses, obstacle_set, self.influence)
        nearest: list[Proximity | None] = [p[0] if p else None for p in prox]
        dist = np.array([np.inf if p is None else p.distance for p in nearest])
        gamma = gamma_of(dist, cfg.beta, cfg.min_distance)
        if not cfg.collision_avoidance:  # ablation: distances are still measured and reported
            gamma = np.zeros_like(gamma)
            nearest = [None] * len(nearest)
            prox = [[] for _ in prox]
        return prox, nearest, dist, gamma
