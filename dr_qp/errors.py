"""Exception classes of dr_qp.

Every error the library raises on purpose derives from :class:`DrQPError`, so a pipeline can
catch the library's errors in one place.  Each class carries, as attributes, what is needed to
debug the failure (the offending argument, the installed solvers, the QP that failed).
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "DrQPError",
    "InvalidInputError",
    "SolverNotAvailableError",
    "NoSolutionFound",
]


class DrQPError(Exception):
    """Base class of every error raised by dr_qp."""


class InvalidInputError(DrQPError, ValueError):
    """An argument has the wrong shape, type or value.

    Attributes:
        argument: name of the offending argument, as the caller wrote it.
        expected: the form that was expected (shape, range, type).
        got: a short description of what came in.
    """

    def __init__(self, argument: str, expected: str, got: str) -> None:
        self.argument = argument
        self.expected = expected
        self.got = got
        super().__init__(f"{argument}: expected {expected}, got {got}")


class SolverNotAvailableError(DrQPError):
    """The requested QP solver is unknown to qpsolvers or not installed.

    Attributes:
        solver: the name that was asked for.
        available: the solver names qpsolvers can use on this machine.
    """

    def __init__(self, solver: str, available: list[str]) -> None:
        self.solver = solver
        self.available = list(available)
        shown = ", ".join(self.available) if self.available else "none"
        super().__init__(
            f"solver: {solver!r} is not available; installed QP solvers: {shown} "
            "(pip install 'dr_qp[solvers]' installs the usual ones)"
        )


class NoSolutionFound(DrQPError):
    """The QP solver did not return a solution.

    Attributes:
        solver: name of the solver that failed.
        problem: the ``qpsolvers.Problem`` that was given to it (inspect it, save it, re-solve it).
        label: which QP of the tick failed (``"least_squares"``, ``"projection[g]"``,
            ``"constrained"``).
        info: extra diagnostics (solver status, residuals when available).
        solution: the ``qpsolvers.Solution`` the solver returned (its ``x`` may be an inaccurate
            answer, e.g. osqp's "solved inaccurate"), or None when it raised.
    """

    def __init__(self, solver: str, problem: Any, label: str, info: dict[str, Any] | None = None, solution: Any = None):
        self.solver = solver
        self.problem = problem
        self.label = label
        self.info = dict(info or {})
        self.solution = solution
        detail = f" ({self.info})" if self.info else ""
        super().__init__(f"solver {solver!r} found no solution for the {label} QP{detail}")
