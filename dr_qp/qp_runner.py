"""Calling the QP solver for a controller: explicit tolerances, warm starts, the tick's time limit, the fallback.

Every QP of a tick (the least squares, the projections, the constrained QP and its relaxations)
goes through one :class:`QPRunner`, which labels it (``Command.problems``), warm-starts it from
the last tick's answer of the same label, stops when the tick's time is spent, and falls back to
pinv mode's answer when ``config.fallback`` says so.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from . import qp as qpmod
from ._validation import FloatArray
from .config import ControllerConfig
from .errors import NoSolutionFound
from .tick import TickRecord

if TYPE_CHECKING:  # pragma: no cover
    import qpsolvers

__all__ = ["QPRunner", "Fallback"]

Fallback = Callable[[], FloatArray]


class QPRunner:
    """Calls the QP solver for a controller.

    With explicit tolerances, warm starts, the tick's time limit and the configured fallback.

    Args:
        solver: a solver name (:func:`dr_qp.qp.resolve_solver`).
        config: the controller's configuration.
    """

    def __init__(self, solver: str, config: ControllerConfig) -> None:
        qpmod.check_solver_options(solver, config.solver_options)  # once: the ticks do not repeat it
        self.solver = solver
        self.config = config
        self.warm: dict[str, FloatArray] = {}
        #: the last tick's rows could not all hold: the constrained QP starts from their relaxation
        self.relaxing = False

    def reset(self) -> None:
        """Forget the warm starts."""
        self.warm.clear()
        self.relaxing = False

    def solve(
        self, problem: qpsolvers.Problem, label: str, record: TickRecord, fallback: Fallback | None
    ) -> FloatArray:
        """The solution of ``problem``, or ``fallback()`` if it fails and ``config.fallback`` is ``"pinv"``.

        Raises:
            NoSolutionFound: the solver failed (or the tick's time is spent) and there is no
                fallback; ``fallback=None`` means the caller handles the failure.
        """
        cfg = self.config
        with record.timed("solve"):
            record.problems[label] = problem
            init = self.warm.get(label) if cfg.warm_start else None
            if init is not None and len(init) != len(problem.q):
                init = None
            try:
                solution = self._call(problem, label, record, init)
            except NoSolutionFound as exc:
                if fallback is None or cfg.fallback != "pinv":
                    raise
                record.fallback_reason = f"{label}: {exc}"
                return fallback()
            x = np.asarray(solution.x, dtype=np.float64)
            self.warm[label] = x
            return x

    def _call(
        self, problem: qpsolvers.Problem, label: str, record: TickRecord, init: FloatArray | None
    ) -> qpsolvers.Solution:
        remaining = None
        if record.deadline is not None:
            remaining = record.deadline - time.perf_counter()
            if remaining <= 0.0:  # the tick's time is spent: no solver call
                limit = self.config.solver_time_limit
                info = {
                    "error": f"the tick's time limit (solver_time_limit = {limit:g} s) is spent",
                    "time_limit": True,
                }
                raise NoSolutionFound(self.solver, problem, label, info)
        return qpmod.solve(
            problem,
            self.solver,
            label=label,
            initvals=init,
            options=self.config.solver_options,
            time_limit=remaining,
            options_checked=True,  # when this runner was built
        )
