"""The three ways a tick is solved, each one object with ``solve(tick, record)``.

* :class:`Pinv`: equation (1) by pseudo-inverse (within the speed limit), then equation (2)'s
  blend in closed form (:func:`dr_qp.blend.equation_two`);
* :class:`PaperQP`: the same equations as QPs (a least-squares QP and a projection QP per gripper
  near an obstacle): equal to :class:`Pinv` to the solver's tolerance;
* :class:`dr_qp.constrained.ConstrainedQP`: one QP, equation (1)'s objective under the rows of
  its limits (:mod:`dr_qp.limits`), relaxed by their least violation when they cannot all hold.

Each starts from the tick's least squares (:class:`dr_qp.least_squares.LeastSquares`, shared,
so that they solve the identical problem) and returns the solved twist columns (6G, or 3G for
the translation-only rotation modes); :class:`dr_qp.qp_runner.QPRunner` calls the solver (warm
start, the tick's time limit, the fallback), and :mod:`dr_qp.scaling` scales the QPs.
:func:`make_formulation` picks a controller's formulation.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from . import qp as qpmod
from ._validation import FloatArray
from .blend import equation_two
from .config import ControllerConfig
from .constrained import (  # noqa: F401  (importable from here, as before)
    RELAXATION_MARGIN,
    RELAXED_REPORT,
    SLOWEST_ITERATIONS,
    ConstrainedQP,
)
from .least_squares import LeastSquares
from .limits import Limit, SpeedLimit
from .qp_runner import Fallback, QPRunner  # noqa: F401  (importable from here, as before)
from .scaling import VariableScaling
from .tick import Tick, TickRecord

__all__ = ["make_formulation", "takes_limits", "Formulation", "Pinv", "PaperQP"]
# ConstrainedQP and its constants (dr_qp.constrained), QPRunner (dr_qp.qp_runner) and
# equation_two (dr_qp.blend) stay importable from here (imported above)


class Formulation(Protocol):
    """One way of solving a tick.

    Attributes:
        stretched_rows: whether it reads the stretched pairs' rows ``Tick.separation`` even
            without the stretching term (the constrained QP's stretching rows).
    """

    stretched_rows: bool

    def stretching_term(self, config: ControllerConfig) -> bool:
        """Whether its objective has equation (1)'s stretching term."""

    def solve(self, tick: Tick, record: TickRecord) -> FloatArray:
        """The solved twist columns for ``tick``; what it did goes into ``record``."""


class Pinv:
    """Equations (1) and (2) with pseudo-inverses (within the speed limit)."""

    stretched_rows = False

    def stretching_term(self, config: ControllerConfig) -> bool:
        """Always: the term is part of equation (1)."""
        return True

    def __init__(self, least_squares: LeastSquares, push_speed: float = 0.2) -> None:
        self.ls = least_squares
        self.push_speed = push_speed  # equation (2)'s push, m/s

    def solve(self, tick: Tick, record: TickRecord) -> FloatArray:
        """Equation (1) in closed form, then equation (2)'s blend."""
        ls = self.ls
        with record.timed("solve"):
            answer = ls.closed_form(ls.problem(tick), record)
            return equation_two(answer.limited, tick, self.push_speed, record)


class PaperQP:
    """Equations (1) and (2) as QPs: equal to :class:`Pinv` to the solver's tolerance."""

    stretched_rows = False

    def stretching_term(self, config: ControllerConfig) -> bool:
        """Always: the term is part of equation (1)."""
        return True

    def __init__(self, least_squares: LeastSquares, runner: QPRunner, push_speed: float = 0.2) -> None:
        self.ls = least_squares
        self.runner = runner
        self.push_speed = push_speed  # equation (2)'s push, m/s

    def solve(self, tick: Tick, record: TickRecord) -> FloatArray:
        """The least-squares QP, then a projection QP per gripper near an obstacle."""
        ls = self.ls
        push = self.push_speed
        with record.timed("build"):
            tick_problem = ls.problem(tick)
            h_eff = ls.qp_hessian(tick_problem.hess, record, tick_problem.cond)
            if not np.any(np.diagonal(h_eff)):  # no point has a target: equation (1) gives zero twists
                empty = True
            else:
                empty = False
                # the speed limit's multipliers (0 unless the unlimited answer is too fast) come
                # from the closed form; the QP then solves the same speed-limited least squares
                answer = ls.closed_form(tick_problem, record)
                full = answer.full
                if answer.mu is not None:
                    h_eff = h_eff + np.diag(answer.mu)
                    full = answer.limited
                # the solver's variable is y = x / (d size) (dr_qp.scaling): at k = 1e3 the
                # unclamped answer is ~1e20 m/s, and scaled the +-LOOSE_BOUND box never binds
                scaled = VariableScaling(h_eff, full)
                problem = qpmod.build_least_squares_problem(
                    scaled.hessian(h_eff),
                    scaled.gradient(tick_problem.grad),
                    self.runner.solver,
                    bound=qpmod.LOOSE_BOUND,
                )
        if empty:
            return equation_two(np.zeros(len(ls.columns)), tick, push, record, self.runner)
        y = self.runner.solve(problem, "least_squares", record, lambda: scaled.point(full), scaled.scale)
        return equation_two(ls.reduce(scaled.back(y)), tick, push, record, self.runner)


def takes_limits(formulation: str | None) -> bool:
    """Whether the formulation named (None: pinv mode) has rows for :mod:`dr_qp.limits`: only ``"constrained"``."""
    return formulation == "constrained"


def make_formulation(
    formulation: str | None,
    least_squares: LeastSquares,
    runner: QPRunner | None,
    limits: list[Limit],
    config: ControllerConfig,
) -> Formulation:
    """The formulation of a controller: pinv mode without a QP runner, else the one named.

    ``config`` gives equation (2)'s ``push_speed`` and the constrained QP's speed box
    (:meth:`dr_qp.limits.SpeedLimit.from_config`).
    """
    if runner is None:
        return Pinv(least_squares, config.push_speed)
    if formulation == "paper":
        return PaperQP(least_squares, runner, config.push_speed)
    return ConstrainedQP(least_squares, runner, limits, SpeedLimit.from_config(config), config.push_speed)
