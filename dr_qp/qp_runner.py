"""Calling the QP solver for a controller: explicit tolerances, warm starts, the tick's time limit, the fallback.

Every QP of a tick (the least squares, the projections, the constrained QP and its relaxations)
goes through one :class:`QPRunner`, which labels it (``Command.problems``), warm-starts it from
the last tick's answer of the same label, stops when the tick's time is spent, and falls back to
pinv mode's answer when ``config.fallback`` says so.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from . import qp as qpmod
from ._validation import FloatArray
from .config import ControllerConfig
from .errors import InvalidInputError, NoSolutionFound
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
        options: keyword arguments for the solver, merged over dr_qp's explicit tolerances
            (``ControllerConfig.solver_options``); checked once, here.
        fallback: None (a failed QP raises :class:`~dr_qp.NoSolutionFound`) or ``"pinv"``
            (``ControllerConfig.fallback``).
        warm_start: pass each QP's previous solution of the same label as initial guess.

    The defaults are :class:`~dr_qp.config.ControllerConfig`'s; :meth:`from_config` reads a
    configuration.  The tick's time limit is the record's (:meth:`dr_qp.tick.TickRecord.starting`).
    """

    def __init__(
        self,
        solver: str,
        options: dict[str, Any] | None = None,
        fallback: str | None = None,
        warm_start: bool = True,
    ) -> None:
        self.options = dict(options or {})
        qpmod.check_solver_options(solver, self.options)  # once: the ticks do not repeat it
        self.solver = solver
        if fallback not in (None, "pinv"):
            raise InvalidInputError("fallback", "None or 'pinv'", repr(fallback))
        self.fallback = fallback
        self.warm_start = bool(warm_start)
        self.warm: dict[str, FloatArray] = {}
        #: the last tick's rows could not all hold: the constrained QP starts from their relaxation
        self.relaxing = False

    @classmethod
    def from_config(cls, solver: str, config: ControllerConfig) -> QPRunner:
        """The runner of a controller's configuration."""
        return cls(solver, config.solver_options, config.fallback, config.warm_start)

    def reset(self) -> None:
        """Forget the warm starts."""
        self.warm.clear()
        self.relaxing = False

    def solve(
        self,
        problem: qpsolvers.Problem,
        label: str,
        record: TickRecord,
        fallback: Fallback | None,
        scale: FloatArray | None = None,
    ) -> FloatArray:
        """The solution of ``problem``, or ``fallback()`` if it fails and ``config.fallback`` is ``"pinv"``.

        ``scale`` (n,): the problem is over ``y = x / scale`` (:mod:`dr_qp.scaling`); it goes
        into ``Command.problem_scales`` beside the problem.

        Raises:
            NoSolutionFound: the solver failed (or the tick's time is spent) and there is no
                fallback; ``fallback=None`` means the caller handles the failure.
        """
        with record.timed("solve"):
            record.problems[label] = problem
            if scale is not None:
                record.problem_scales[label] = scale
            init = self.warm.get(label) if self.warm_start else None
            if init is not None and len(init) != len(problem.q):
                init = None
            try:
                solution = self._call(problem, label, record, init)
            except NoSolutionFound as exc:
                if fallback is None or self.fallback != "pinv":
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
                info = {
                    "error": f"the tick's time limit (solver_time_limit = {record.time_limit:g} s) is spent",
                    "time_limit": True,
                }
                raise NoSolutionFound(self.solver, problem, label, info)
        return qpmod.solve(
            problem,
            self.solver,
            label=label,
            initvals=init,
            options=self.options,
            time_limit=remaining,
            options_checked=True,  # when this runner was built
        )
