"""Equation (1)'s objective as terms: the task's rows, the stretching term and the rotation weight.

A tick's least squares is ``min_q 1/2 q^T H q - c^T q`` over the stacked gripper twists ``q``
(6G,), and ``(H, c)`` is the sum of the objectives of its terms (:class:`dr_qp.terms.Term`),
in this order:

1. :class:`PointTask`: the task's rows, ``J^T W J`` and ``J^T W b`` with ``b`` the tick's target;
2. :class:`Stretching`: the stretching term in either form, one object that also gives the
   constrained QP's stretching rows (:meth:`Stretching.rows`), as pink's ``Barrier`` gives both;
3. the terms of your own (``Controller(terms=...)``), each seeing the tick with 1 and 2;
4. :class:`RotationWeight`: ``s_g l^2 |w_g|^2`` per gripper, from the translation diagonal of
   everything above.

:class:`dr_qp.tick_builder.TickBuilder` adds 1 and 2 into ``Tick.hessian`` and ``Tick.gradient``;
:meth:`dr_qp.Controller.step` adds 3 and 4 (:func:`dr_qp.terms.add_terms`).  Every formulation
then solves the same problem: no formulation's name is tested outside :mod:`dr_qp.formulations`
and :mod:`dr_qp.constrained`, which say only whether they want the stretching term.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ._validation import FloatArray, IntArray, as_scalar, check_choice
from .config import STRETCHING_FORMS, ControllerConfig
from .errors import InvalidInputError
from .least_squares import rotation_diagonal
from .limits import Rows, StretchLimit
from .stretching import add_pair_correction, chain_threshold

if TYPE_CHECKING:  # pragma: no cover
    from .tick import Tick
    from .tick_builder import PairState

__all__ = ["PointTask", "Stretching", "RotationWeight"]


class PointTask:
    """The task's rows: ``J^T W J`` and ``J^T W b`` of the tick's model (scaled by its measured gain).

    ``b`` is ``Tick.target``: the desired point velocities (times each point's rigidity under
    ``task_scaling="rigidity"``), plus the paper's ``Pdot_s`` in the paper's stretching form.
    The model is the tick's (``Tick.queries.model``): a model that picks among arms picks this
    tick's arm here, before the stretching rows are taken from it.
    """

    def objective(self, tick: Tick) -> tuple[FloatArray, FloatArray]:
        """``(J^T W J, J^T W b)`` (6G, 6G) and (6G,), without forming J."""
        queries = tick.queries
        if queries is None:
            raise InvalidInputError("tick", "a tick of a TickBuilder (it carries its model)", "a tick without queries")
        hess, grad = queries.model.normal_equations(tick.points, tick.origins, tick.weights, tick.target)
        gain = queries.gain
        if gain != 1.0:  # the model's measured gain: J scaled by it, so J^T W J by its square
            hess, grad = (gain * gain) * hess, gain * grad
        return hess, grad


class Stretching:
    """The stretching term of equation (1), in the configured form, and the constrained QP's rows.

    * ``"rates"``: each pair over the trigger gets a row of its own, ``u^T (J_j - J_i) q =
      -gain (r - threshold l)``, weighted ``stretching_weight`` times the sum of the task's
      weights: its objective is ``(w S^T S, w S^T r)`` over the separation rows ``S``, plus the
      rows' curvature (below).
    * The curvature: a pair's rate is linear in the twists only to first order.  Over one
      control period ``T`` its ends' relative motion ``M q`` (``M = J_j - J_i``) also lengthens
      it by ``T |P M q|^2 / (2 r)``, ``P = I - u u^T`` (moving across a straight pair lengthens
      it either way).  The exact Hessian of the rows' objective at ``q = 0`` therefore adds
      ``w (-b) (T / r) M^T P M`` per pair with ``-b = gain (r - threshold l) > 0``.  Without it
      a pair 1 mm out of line that a strong task pulls against asks the grippers to cross the
      line at full speed, and they swing across it every tick (the over-stretch scenario's
      hold, docs' Sensing page).  With the exact curvature the model's step across a pair lands
      on its line, but the cloth moves up to 2.5 times what the model predicts (``dr-qp
      probe``), so the step is taken at :attr:`CROSSING_GAIN` of it: the term is the exact
      curvature over ``CROSSING_GAIN``.
    * ``"paper"``: the paper's ``Pdot_s`` joins the task's right-hand side (:meth:`target`), so
      its objective is the task's (this term adds nothing of its own).

    Args:
        form: ``"rates"`` or ``"paper"`` (``ControllerConfig.stretching_form``).
        gain: ``stretching_gain``: 1/s in the rates form, 1/(m s) in the paper's.
        weight: ``stretching_weight``: each rate row's weight over the sum of the task's weights.
        threshold: ``stretching_threshold``, the trigger ratio (the rates' target length).
        limit: ``stretch_limit``, the constrained QP's rows' ratio (:class:`dr_qp.limits.StretchLimit`).
        control_period: ``T`` of the curvature, s (``ControllerConfig.control_period``).
        in_objective: whether the formulation wants the term (the constrained QP may leave it
            out, ``constrained_stretching_term``); its rows are given either way.

    The defaults are :class:`~dr_qp.config.ControllerConfig`'s; :meth:`from_config` reads a
    configuration.
    """

    #: The model's step across a stretched pair, as a fraction of the pair's offset from its line:
    #: the task loop's gain per tick (``gain * control_period`` = 1/3 in the fold, docs' Sensing
    #: page), so that the cloth's 2 to 2.5 times larger response stays below the stable limit of
    #: one tick of lag.  Measured (over-stretch hold, 45 x 45): 1 (the exact curvature) left the
    #: grippers swinging at 0.2 m/s; 1/3 kept them within 0.002 m/s.
    CROSSING_GAIN = 1.0 / 3.0

    def __init__(
        self,
        form: str = "rates",
        gain: float = 100.0,
        weight: float = 100.0,
        threshold: float = 1.1,
        limit: float = 1.15,
        in_objective: bool = True,
        control_period: float = 0.01,
    ) -> None:
        self.form = check_choice("form", form, STRETCHING_FORMS)
        self.gain = as_scalar("gain", gain, minimum=0.0)
        self.weight = as_scalar("weight", weight, minimum=0.0)
        self.threshold = as_scalar("threshold", threshold, minimum=1.0)
        self.control_period = as_scalar("control_period", control_period, minimum=0.0)
        self.in_objective = bool(in_objective) and self.gain > 0
        self._rows = StretchLimit(self.gain, limit)

    @classmethod
    def from_config(cls, config: ControllerConfig, in_objective: bool = True) -> Stretching:
        """The stretching term of a controller's configuration."""
        return cls(
            config.stretching_form,
            config.stretching_gain,
            config.stretching_weight,
            config.stretching_threshold,
            config.stretch_limit,
            in_objective,
            config.control_period,
        )

    def acts(self, stretched: int) -> bool:
        """Whether the term is in the objective on a tick with this many stretched pairs."""
        return self.in_objective and stretched > 0

    def target(
        self, velocity: FloatArray, pairs: PairState, rest_lengths: FloatArray, i: IntArray, j: IntArray
    ) -> FloatArray:
        """The task's right-hand side: ``velocity`` (N, 3), plus ``Pdot_s`` in the paper's form."""
        if not (self.form == "paper" and self.acts(pairs.hit.size)):
            return velocity
        hit = pairs.hit
        target = velocity.copy()
        excess = self.gain * (pairs.length[hit] - rest_lengths[hit])
        add_pair_correction(len(velocity), pairs.diff[hit], excess, i[hit], j[hit], out=target)
        return target

    def objective(self, tick: Tick) -> tuple[FloatArray, FloatArray]:
        """``(w S^T S, w S^T r)`` in the rates form with pairs over the trigger; zeros otherwise."""
        n = 6 * tick.n_grippers
        hit = tick.stretched
        sep = tick.separation if self.form == "rates" and self.acts(hit.size) else None
        if sep is None or tick.rest_lengths is None:
            return np.zeros((n, n)), np.zeros(n)
        length = tick.pair_length[hit]
        rates = -self.gain * (length - chain_threshold(self.threshold, tick.strain_scale) * tick.rest_lengths[hit])
        total = float(tick.weights.sum())
        weight = self.weight * (total if total > 0 else 1.0)
        hess = sep.T @ sep + self.curvature(tick, sep, -rates, length)
        return weight * hess, weight * (sep.T @ rates)

    def curvature(self, tick: Tick, sep: FloatArray, excess_rates: FloatArray, length: FloatArray) -> FloatArray:
        """``sum_p (-b_p) (T / r_p) M_p^T P_p M_p / CROSSING_GAIN`` (6G, 6G) over the stretched pairs (class docstring).

        ``sep`` (H, 6G) is ``Tick.separation``, ``u^T M`` of each pair; ``excess_rates`` (H,) is
        ``-b``, m/s; ``length`` (H,) the pairs' lengths ``r``, m.
        """
        relative = tick.relative_rows
        n = 6 * tick.n_grippers
        if relative is None or self.control_period == 0.0:
            return np.zeros((n, n))
        unit = tick.pair_vector[tick.stretched] / length[:, None]
        across = relative - unit[:, :, None] * sep[:, None, :]  # P M
        scale = np.maximum(excess_rates, 0.0) * (self.control_period / self.CROSSING_GAIN) / length
        rows = (np.sqrt(scale)[:, None, None] * across).reshape(-1, n)  # (3H, 6G): one product
        return rows.T @ rows

    def rows(self, tick: Tick) -> Rows:
        """The constrained QP's stretching rows (:class:`dr_qp.limits.StretchLimit`)."""
        return self._rows.rows(tick)


class RotationWeight:
    """``s_g l^2 |w_g|^2`` per gripper (``ControllerConfig.rotation_length``, docs' theory page).

    A rotation of 1 rad/s costs as much as a translation error of ``l`` m/s at every tracked
    point.  It reads the tick's Hessian so far, so it comes after every other term.

    Args:
        rotation_length: ``l``, m.
    """

    def __init__(self, rotation_length: float) -> None:
        self.rotation_length = float(rotation_length)

    def objective(self, tick: Tick) -> tuple[FloatArray, FloatArray]:
        """``(diag(s_g l^2 on the angular columns), 0)``."""
        add = rotation_diagonal(tick.hessian, tick.n_grippers, self.rotation_length)
        return np.diag(add), np.zeros(len(add))

    def add_to(self, tick: Tick) -> Tick:
        """``tick`` with its objective added to ``tick.hessian`` in place (the controller's last step)."""
        hess = tick.hessian
        diagonal = hess.reshape(-1)[:: len(hess) + 1]  # a view: written in place
        diagonal += rotation_diagonal(hess, tick.n_grippers, self.rotation_length)
        return tick
