"""Building and solving the QPs of a tick, through qpsolvers.

Build is separate from solve: each ``build_*`` function returns a ``qpsolvers.Problem`` that can
be inspected, saved (``problem.P`` ...) and re-solved; :func:`solve` calls
``qpsolvers.solve_problem`` with explicit tolerances and a warm start and raises
:class:`~dr_qp.NoSolutionFound` carrying the problem when the solver fails.

The QP forms (``x`` is the stacked twist, 6G, or its translation part, 3G):

* least squares, equation (1): ``min 1/2 x^T P x - g^T x`` with ``P = J^T W J (+ damping)``
  and ``g = J^T W (Pdot + Pdot_s)``;
* projection, equation (2): ``min 1/2 |x - qdot_g|^2  s.t.  J_p x = xdot_p``;
* constrained: ``min 1/2 (x - x_ref)^T P (x - x_ref)  s.t.  G x <= h, lb <= x <= ub``, which
  expands to the least-squares objective above (same ``P``, linear term ``-P x_ref = -g``).
"""

from __future__ import annotations

import time
import warnings
from functools import lru_cache
from typing import TYPE_CHECKING, Any

import numpy as np

from ._validation import FloatArray
from .errors import InvalidInputError, NoSolutionFound, SolverNotAvailableError
from .lazy import lazy_module

if TYPE_CHECKING:  # pragma: no cover
    import qpsolvers
else:  # imported on first use (dr_qp.lazy): pinv mode never needs it
    qpsolvers = lazy_module("qpsolvers")

__all__ = [
    "SOLVER_TOLERANCES",
    "LOOSE_BOUND",
    "available_solvers",
    "resolve_solver",
    "solver_options",
    "time_limit_options",
    "check_solver_options",
    "build_least_squares_problem",
    "build_projection_problem",
    "build_constrained_problem",
    "build_least_violation_problem",
    "solve",
]

#: Explicit tolerances per solver, so that solvers are compared at a stated accuracy rather
#: than at their (very different) defaults.  Active-set solvers (quadprog, daqp) are exact up
#: to round-off and take none.
SOLVER_TOLERANCES: dict[str, dict[str, Any]] = {
    # rho 1: with its default rho 0.1 osqp stalled at 1e-9 on a constrained tick whose stretching
    # rows were all active at q = 0 (the fold with an obstacle).  No polishing: osqp prints a line
    # for every polished solve, whatever its verbose setting.
    "osqp": {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 50000, "rho": 1.0, "raise_error": False},
    "clarabel": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10},
    "proxqp": {"eps_abs": 1e-10, "eps_rel": 0.0},
    "piqp": {"eps_abs": 1e-10, "eps_rel": 1e-10},
    "daqp": {},
    "quadprog": {},
    "highs": {"primal_feasibility_tolerance": 1e-10, "dual_feasibility_tolerance": 1e-10},
    "cvxopt": {"abstol": 1e-10, "reltol": 1e-10, "feastol": 1e-10},
    "ecos": {"abstol": 1e-10, "reltol": 1e-10, "feastol": 1e-10},
    "scs": {"eps_abs": 1e-9, "eps_rel": 1e-9},
    "qpalm": {"eps_abs": 1e-10, "eps_rel": 1e-10},
    "hpipm": {},
}

#: Outer-iteration cap of proxqp, which has no clock.  Measured: a tick needs 1 to 12 outer
#: iterations, and 77 (0.4 ms) on the most ill-conditioned one of the tests (k = 200, constrained);
#: on the worst problem seen here (the k = 1e3 least squares before its answer was scaled) each
#: outer iteration ran 1,500 inner ones, 6.7 ms, and proxqp's default cap of 10,000 blocked that
#: tick for about 70 s.  With 200 it stops after about 1.3 s, and :func:`solve` rejects the late
#: answer.
PROXQP_MAX_ITER = 200


def time_limit_options(solver: str, seconds: float | None) -> dict[str, Any]:
    """Options that bound one solve of ``solver`` to about ``seconds`` (None: no limit).

    osqp, clarabel and daqp take a time limit in seconds.  proxqp has only an iteration limit
    (:data:`PROXQP_MAX_ITER`); piqp (interior point, 250 iterations by default) and quadprog
    (active set, finitely many steps) end on their own.  :func:`solve` also checks the clock
    after the call and rejects an answer that came late.
    """
    if seconds is None:
        return {}
    if solver in ("osqp", "clarabel", "daqp"):
        return {"time_limit": float(seconds)}
    if solver == "proxqp":
        return {"max_iter": PROXQP_MAX_ITER}
    return {}


@lru_cache(maxsize=1)
def _trial() -> qpsolvers.Problem:
    """A 1-variable QP with a box: every solver takes it in microseconds (built on first use)."""
    return qpsolvers.Problem(np.eye(1), np.ones(1), lb=-np.ones(1), ub=np.ones(1))


_CHECKED: set[tuple[str, str, str]] = set()


def _piqp_settings() -> set[str]:
    import piqp  # only asked when piqp is the solver

    return {a for a in dir(piqp.DenseSolver().settings) if not a.startswith("_")} | {"backend"}


def check_solver_options(solver: str, options: dict[str, Any] | None) -> None:
    """Raise :class:`~dr_qp.InvalidInputError` naming the first option ``solver`` does not take.

    Each ``key=value`` is tried once on a 1-variable QP (the result is cached): a solver that
    rejects it (an unknown name, a value of the wrong type) raises here, at the boundary,
    instead of failing every tick as if the QP had no solution.  piqp ignores unknown settings
    silently, so its names are checked against its settings object.
    """
    if not options:
        return
    if not isinstance(options, dict):
        raise InvalidInputError("solver_options", "a dict of solver keyword arguments", type(options).__name__)
    for key, value in options.items():
        if not isinstance(key, str):
            raise InvalidInputError("solver_options", "option names as strings", repr(key))
        signature = (solver, key, repr(value))
        if signature in _CHECKED:
            continue
        if solver == "piqp" and key not in _piqp_settings():
            raise InvalidInputError("solver_options", "a setting of piqp (piqp.DenseSolver().settings)", repr(key))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                qpsolvers.solve_problem(_trial(), solver=solver, **{key: value})
        except Exception as exc:  # noqa: BLE001 - whatever the solver says, it rejects the option
            raise InvalidInputError(
                "solver_options",
                f"keyword arguments that {solver} accepts",
                f"{key}={value!r} ({type(exc).__name__}: {str(exc).splitlines()[0][:160]})",
            ) from None
        _CHECKED.add(signature)


#: Exceptions a solver raises when it fails on a problem, besides qpsolvers' own ``QPError``
#: (numerical errors, quadprog's ValueError on an infeasible or non-convex problem).  Anything
#: else (a TypeError from a misspelt option, an AttributeError) is a programming error and
#: propagates.
SOLVER_FAILURES: tuple[type[BaseException], ...] = (
    ValueError,
    ArithmeticError,
    RuntimeError,
)

#: Box on every twist component (m/s, rad/s) of the least-squares QP: far above any speed a
#: gripper is commanded (0.2 m/s), it never binds, but it makes the problem constrained so
#: that qpsolvers passes it to the named solver.
LOOSE_BOUND = 1e4

#: Licences of the solvers named in the README's table.
SOLVER_LICENSES: dict[str, str] = {
    "osqp": "Apache-2.0",
    "quadprog": "GPL-2.0-or-later",
    "daqp": "MIT",
    "proxqp": "BSD-2-Clause",
    "clarabel": "Apache-2.0",
    "piqp": "BSD-2-Clause",
}


def available_solvers() -> list[str]:
    """Names of the QP solvers that qpsolvers can use on this machine."""
    return sorted(qpsolvers.available_solvers)


def resolve_solver(name: str | None) -> str:
    """The solver to use: ``None`` means osqp; unknown or missing raises SolverNotAvailableError.

    ``"proxsuite"`` is accepted as another name of qpsolvers' ``"proxqp"``.
    """
    solver = "osqp" if name is None else str(name)
    if solver == "proxsuite":
        solver = "proxqp"
    if solver not in qpsolvers.available_solvers:
        raise SolverNotAvailableError(solver, available_solvers())
    return solver


def solver_options(solver: str, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """dr_qp's explicit tolerances for ``solver``, updated with ``overrides``."""
    opts = dict(SOLVER_TOLERANCES.get(solver, {}))
    opts.update(overrides or {})
    return opts


def _matrix(m: FloatArray | None, solver: str) -> Any:
    """Dense for dense solvers, CSC for solvers that only take sparse matrices."""
    if m is None:
        return None
    if solver in qpsolvers.sparse_solvers and solver not in qpsolvers.dense_solvers:
        import scipy.sparse as sp  # lazily, as qpsolvers

        return sp.csc_matrix(m)
    return m


def build_least_squares_problem(
    hessian: FloatArray, gradient: FloatArray, solver: str = "quadprog", bound: float | None = None
) -> qpsolvers.Problem:
    """Equation (1) as a QP: ``min 1/2 x^T H x - g^T x``.

    Args:
        hessian: (n, n) ``J^T W J`` (already damped / regularised), symmetric positive definite.
        gradient: (n,) ``J^T W (Pdot + Pdot_s)``.
        solver: the solver it is meant for (decides dense or sparse storage).
        bound: optional box ``|x| <= bound`` that never binds (:data:`LOOSE_BOUND`): qpsolvers
            answers a problem without any constraint with SciPy's LSQR instead of the named
            solver, so the box keeps the comparison of solvers honest.

    Returns:
        The ``qpsolvers.Problem``; its minimiser is ``H^-1 g``.
    """
    lb = ub = None
    if bound is not None:
        ub = np.full(len(gradient), float(bound))
        lb = -ub
    return qpsolvers.Problem(_matrix(hessian, solver), -gradient, lb=lb, ub=ub)


def build_projection_problem(
    qdot: FloatArray, point_jac: FloatArray, push_velocity: FloatArray, solver: str = "quadprog"
) -> qpsolvers.Problem:
    """Equation (2)'s projection as a QP: ``min 1/2 |x - qdot|^2  s.t.  J_p x = xdot_p``.

    Its solution is ``J_p^+ xdot_p + (I - J_p^+ J_p) qdot`` (``J_p`` (3, 6) has full row rank).

    Args:
        qdot: (6,) the gripper's twist from equation (1), or (3,) its translation when the
            controller solves translation only (``rotation="discard"`` or ``"none"``).
        point_jac: (3, 6) ``J_p`` of the gripper's point nearest to the obstacle ((3, 3), the
            identity, for translation only).
        push_velocity: (3,) ``xdot_p``, m/s.
        solver: the solver it is meant for.
    """
    return qpsolvers.Problem(
        _matrix(np.eye(len(qdot)), solver),
        -qdot,
        A=_matrix(point_jac, solver),
        b=np.asarray(push_velocity, dtype=float),
    )


def build_constrained_problem(
    hessian: FloatArray,
    reference: FloatArray,
    G: FloatArray,
    h: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
    solver: str = "quadprog",
) -> qpsolvers.Problem:
    """The constrained QP: ``min 1/2 (x - x_ref)^T H (x - x_ref)  s.t.  G x <= h, lb <= x <= ub``.

    Args:
        hessian: (n, n) the least-squares Hessian (as in :func:`build_least_squares_problem`).
        reference: (n,) the unconstrained least-squares answer ``x_ref`` (``H x_ref = g``).
        G: (m, n) inequality rows (collision dampers, stretching), m may be 0.
        h: (m,) their right-hand sides.
        lb: (n,) lower speed bounds.
        ub: (n,) upper speed bounds.
        solver: the solver it is meant for.
    """
    has_rows = len(h) > 0
    return qpsolvers.Problem(
        _matrix(hessian, solver),
        -hessian @ reference,
        G=_matrix(G, solver) if has_rows else None,
        h=h if has_rows else None,
        lb=lb,
        ub=ub,
    )


#: Weight of the task's objective next to ``|s|^2`` in :func:`build_least_violation_problem`:
#: it makes the problem strictly convex and picks, among the twists of least violation, about the
#: one nearest to the reference; it adds about ``1e-6 |H (x - x_ref)|`` to a violation (< 1e-6
#: m/s with the Hessian scaled to a largest diagonal entry of 1).
VIOLATION_REGULARIZATION = 1e-6


def build_least_violation_problem(
    G: FloatArray,
    h: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
    solver: str = "quadprog",
    hessian: FloatArray | None = None,
    reference: FloatArray | None = None,
) -> qpsolvers.Problem:
    """The smallest violations of rows that cannot all hold: ``min 1/2 |s|^2`` over ``[x, s]``.

    ``s.t.  G x - s <= h,  s >= 0,  lb <= x <= ub``, plus ``eps / 2 (x - x_ref)^T H (x - x_ref)``
    with ``eps`` = :data:`VIOLATION_REGULARIZATION` (``H = I``, ``x_ref = 0`` if not given).
    Always feasible (``x = 0``, ``s = max(-h, 0)``).  Its ``s`` (m,) is how far each row must
    give way, in the rows' units.

    Args:
        G: (m, n) rows, m > 0.
        h: (m,) right-hand sides.
        lb: (n,) lower speed bounds.
        ub: (n,) upper speed bounds.
        solver: the solver it is meant for.
        hessian: (n, n) the task's Hessian, or None.
        reference: (n,) the task's answer without rows, or None.
    """
    m, n = G.shape
    hess = np.eye(n) if hessian is None else np.asarray(hessian, dtype=float)
    ref = np.zeros(n) if reference is None else np.asarray(reference, dtype=float)
    big = np.zeros((n + m, n + m))
    big[:n, :n] = VIOLATION_REGULARIZATION * hess
    big[n:, n:] = np.eye(m)
    linear = np.concatenate([-VIOLATION_REGULARIZATION * (hess @ ref), np.zeros(m)])
    return qpsolvers.Problem(
        _matrix(big, solver),
        linear,
        G=_matrix(np.hstack([G, -np.eye(m)]), solver),
        h=np.asarray(h, dtype=float),
        lb=np.concatenate([lb, np.zeros(m)]),
        ub=np.concatenate([ub, np.full(m, LOOSE_BOUND)]),
    )


def _status(extras: dict[str, Any]) -> dict[str, Any]:
    """The solver's status from qpsolvers' ``extras``: a status attribute, short values, array shapes."""
    out: dict[str, Any] = {}
    for key, value in extras.items():
        status = getattr(value, "status", None)
        if status is not None:
            out["status"] = str(status)
        elif isinstance(value, np.ndarray):
            out[key] = f"array {value.shape}"
        else:
            out[key] = str(value)[:120]
    return out


def solve(
    problem: qpsolvers.Problem,
    solver: str,
    *,
    label: str,
    initvals: FloatArray | None = None,
    options: dict[str, Any] | None = None,
    time_limit: float | None = None,
    options_checked: bool = False,
) -> qpsolvers.Solution:
    """Solve ``problem`` with ``solver`` (explicit tolerances, optional warm start).

    Args:
        problem: the QP.
        solver: a name from :func:`available_solvers`.
        label: which QP of the tick it is (carried by the exception).
        initvals: warm start (n,), or None.
        options: solver keyword arguments over :data:`SOLVER_TOLERANCES` (checked once by
            :func:`check_solver_options`).
        time_limit: seconds, or None: passed as the solver's own limit
            (:func:`time_limit_options`; ``options`` override it), and an answer that took
            longer is rejected.
        options_checked: the caller has checked ``options`` already (the Controller does it once,
            when it is built), so the tick does not repeat it.

    Raises:
        InvalidInputError: an option the solver does not take.
        NoSolutionFound: the solver failed (``qpsolvers.QPError`` or one of :data:`SOLVER_FAILURES`), returned no ``x``
            or a non-finite one, or took longer than ``time_limit``; the exception carries the
            problem, the solver's status and its ``solution``, and ``info["time_limit"]`` is True
            when the time ran out.
    """
    if not options_checked:
        check_solver_options(solver, options)
    opts = solver_options(solver, {**time_limit_options(solver, time_limit), **(options or {})})
    start = time.perf_counter()
    failures: tuple[type[BaseException], ...] = (qpsolvers.QPError, *SOLVER_FAILURES)
    try:
        solution = qpsolvers.solve_problem(problem, solver=solver, initvals=initvals, **opts)
    except failures as exc:  # the solver's own failure; keep the problem for debugging
        raise NoSolutionFound(solver, problem, label, {"error": f"{type(exc).__name__}: {exc}"}) from exc
    elapsed = time.perf_counter() - start
    if time_limit is not None and elapsed > time_limit:
        info = {"error": f"took {elapsed:.3g} s, over the time limit of {time_limit:g} s", "time_limit": True}
        raise NoSolutionFound(solver, problem, label, info, solution)
    x = solution.x
    if not solution.found or x is None or not np.all(np.isfinite(x)):
        info = {"found": bool(solution.found)}
        if time_limit is not None and elapsed >= 0.9 * time_limit:  # stopped by its own clock
            info["time_limit"] = True
        if solution.extras:
            info.update(_status(solution.extras))
        raise NoSolutionFound(solver, problem, label, info, solution)
    return solution
