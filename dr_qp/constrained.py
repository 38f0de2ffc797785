"""The constrained formulation: one QP, equation (1)'s objective under the rows of the limits.

:class:`ConstrainedQP` holds the rows of its limits (:mod:`dr_qp.limits`) and the speed bounds,
relaxes the rows by their least violation when they cannot all hold, and brings its answer
into the speed ball along a path on which every row still holds.
"""

from __future__ import annotations

import numpy as np

from . import qp as qpmod
from ._validation import FloatArray, IntArray
from .blend import equation_two
from .config import ControllerConfig
from .errors import NoSolutionFound
from .least_squares import Conditioning, LeastSquares
from .limits import Limit, SpeedLimit, assemble
from .qp_runner import Fallback, QPRunner
from .scaling import VariableScaling
from .tick import Tick, TickRecord

__all__ = ["ConstrainedQP", "RELAXATION_MARGIN", "RELAXED_REPORT", "SLOWEST_ITERATIONS", "ACTIVE_TOL"]

#: When the constrained rows cannot all hold, each gives way by its least violation (found
#: by :func:`dr_qp.qp.build_least_violation_problem`) plus this margin times ``1 + |h|``, so
#: that the relaxed QP is strictly feasible for interior-point solvers.
RELAXATION_MARGIN = 1e-9

#: Largest number of reweighted QPs for the slowest twist under the rows (see ``_slowest``).
SLOWEST_ITERATIONS = 30

#: Violations above this (m/s, normalised rows) are reported in ``Command.relaxed_rows``.
RELAXED_REPORT = 1e-7

#: A row or bound whose slack is within this times ``1 + |h|`` binds (``Command.active_rows``).
ACTIVE_TOL = 1e-6


class ConstrainedQP:
    """One QP: ``min 1/2 (q - q_ref)^T H (q - q_ref)`` under the speed bounds and the rows of ``limits``.

    ``q_ref`` is pinv mode's answer of equation (1) after its speed limit, and ``H`` the
    least-squares Hessian, so the objective is equation (1)'s weighted least squares measured
    from the speed-limited answer: with no row active the QP returns exactly what pinv mode
    returns without obstacles.  (Centring on the unclamped answer and clipping each component at
    the bounds turned the twist away from the least-squares direction whenever the clamp acted:
    the first fold lagged at 2.3 % of the side instead of 0.7 %.)  Equation (2) is not applied:
    the collision rows do its work.  When the rows cannot all hold (a start inside ``d_min``, a
    pair the user stretches faster than the grippers can give way), each gives way by its least
    violation (:data:`RELAXATION_MARGIN`); ``Command.relaxed_rows`` says which rows and by how
    much.

    Args:
        least_squares: equation (1) of the controller.
        runner: the QP solver.
        limits: the limits whose rows the QP holds (e.g. :class:`dr_qp.limits.CollisionLimit`,
            :class:`dr_qp.limits.StretchLimit`), in this order.
        speed: the speed bounds.
    """

    stretched_rows = True

    def stretching_term(self, config: ControllerConfig) -> bool:
        """``constrained_stretching_term``: the objective may keep the term beside the rows."""
        return bool(config.constrained_stretching_term)

    def __init__(
        self,
        least_squares: LeastSquares,
        runner: QPRunner,
        limits: list[Limit],
        speed: SpeedLimit,
        push_speed: float = 0.2,
    ) -> None:
        self.ls = least_squares
        self.push_speed = push_speed  # the fallback's equation (2), m/s
        self.runner = runner
        self.limits = limits  # the controller's own list: a limit added to ctrl.limits later applies
        self.speed = speed
        # constant for a controller: the speed box, its labels and the clamp's metric
        self._bounds = speed.bounds(least_squares.n_grippers, least_squares.columns)
        self._near_bound = ACTIVE_TOL * (1.0 + self._bounds[1])  # a bound's slack that counts as active
        self._speeds = least_squares.solved_clamp_norm  # |[v, rotation_speed_weight w]| per gripper

    def solve(self, tick: Tick, record: TickRecord) -> FloatArray:
        """The constrained QP (relaxed if it must be), its answer within the speed ball."""
        ls = self.ls
        with record.timed("build"):
            tick_problem = ls.problem(tick)
            answer = ls.closed_form(tick_problem, record)
            exact, reference = answer.exact, ls.clamped(answer.limited)
            h = tick_problem.hess
            qp_cond: Conditioning | None = tick_problem.cond
            if ls.rotation_mode == "discard":  # the QP runs over the translation block
                h, qp_cond = h[np.ix_(ls.translation, ls.translation)], None
            h_eff = ls.qp_hessian(h, record, qp_cond)
            if not h_eff.any():  # no point has a target: keep still unless a row says otherwise
                h_eff = np.eye(len(h_eff))
            rows, rhs, labels = assemble(self.limits, tick, ls.columns, ls.max_speed)
            lb, ub, bound_labels = self._bounds
            # solved for y = x / (d size) (dr_qp.scaling's rule): the rows keep their right-hand
            # sides, so what they give way by is in their own units
            scaled = VariableScaling(h_eff, reference, ub)
            problem = (scaled.hessian(h_eff), scaled.point(reference), scaled.rows(rows), rhs)
            top = scaled.point(ub)
            bounds = (-top, top)  # the box is symmetric
        record.n_rows = len(rhs)

        fell: list[FloatArray] = []  # pinv mode's answer, if the QP fell back to it

        def fallback() -> FloatArray:  # pinv mode's answer: equations (1) and (2), scaled
            fell.append(equation_two(exact, tick, self.push_speed, record))
            return scaled.point(fell[-1])

        y, held = self._solve_rows(*problem, *bounds, record, fallback, scaled.scale)
        if record.fallback_reason is not None:  # pinv mode's answer as it gives it, not scaled there and back
            return fell[-1] if fell else scaled.back(y)
        # the bounds are a box, the speed limit a ball: bring the answer into the ball along
        # a path on which every (relaxed) row holds, so that the clamp has nothing to do
        x = self._into_speed_ball(scaled.back(y), rows, held, lb, ub, record)
        if len(rhs):  # what the command (after the clamp, if it must act) does to each row
            over = rows @ ls.clamped(x) - rhs
            record.relaxed = {lab: float(v) for lab, v in zip(labels, over) if v > RELAXED_REPORT}
        record.active = _active_labels(x, rows, rhs, labels, ub, self._near_bound, bound_labels)
        return x

    def _solve_rows(
        self,
        hess: FloatArray,
        reference: FloatArray,
        rows: FloatArray,
        rhs: FloatArray,
        lb: FloatArray,
        ub: FloatArray,
        record: TickRecord,
        fallback: Fallback,
        scale: FloatArray,
    ) -> tuple[FloatArray, FloatArray]:
        """The QP with hard rows, or with each row relaxed by its least violation.

        Over the scaled variable (``scale``, :mod:`dr_qp.scaling`): the rows' right-hand sides
        and violations are in their own units.

        The rows are relaxed when they cannot all hold (``least_violation``, then
        ``constrained_relaxed``).

        Returns:
            The answer (n,) and the right-hand sides (m,) it was solved with.
        """
        runner, solver = self.runner, self.runner.solver
        if len(rhs) == 0 or not runner.relaxing:  # the last tick's rows held: try them as they are
            with record.timed("build"):
                problem = qpmod.build_constrained_problem(hess, reference, rows, rhs, lb, ub, solver)
            if len(rhs) == 0:
                runner.relaxing = False
                return runner.solve(problem, "constrained", record, fallback, scale), rhs
            try:
                return runner.solve(problem, "constrained", record, None, scale), rhs
            except NoSolutionFound as exc:  # infeasible rows: let each give way as little as it must
                if exc.info.get("time_limit"):  # out of time, not out of room: no relaxation
                    if runner.fallback != "pinv":
                        raise
                    record.fallback_reason = f"constrained: {exc}"
                    return fallback(), rhs
        # relaxed (and, until they can hold again, from the next tick on: the QP that fails is skipped;
        # when they can, the relaxation is RELAXATION_MARGIN, within the solvers' tolerance)
        with record.timed("build"):
            least = qpmod.build_least_violation_problem(rows, rhs, lb, ub, solver, hess, reference)
        n = len(reference)
        try:
            x1 = runner.solve(least, "least_violation", record, None, np.r_[scale, np.ones(len(rhs))])[:n]
        except NoSolutionFound as exc:
            if runner.fallback == "pinv":
                record.fallback_reason = f"least_violation: {exc}"
                return fallback(), rhs
            x1 = _least_violating(exc, rows, rhs, lb, ub)
        # each row gives way by what it violates at x1 (x1 holds the relaxed rows by construction)
        at_x1 = rows @ x1
        runner.relaxing = bool(np.max(at_x1 - rhs) > RELAXED_REPORT)
        relaxed = np.maximum(rhs, at_x1) + RELAXATION_MARGIN * (1.0 + np.abs(rhs))
        with record.timed("build"):
            problem = qpmod.build_constrained_problem(hess, reference, rows, relaxed, lb, ub, solver)
        try:
            return runner.solve(problem, "constrained_relaxed", record, None, scale), relaxed
        except NoSolutionFound:
            # the relaxed rows leave a sliver (often a point) that iterative solvers do not
            # resolve: the least-violation twist is already the one nearest the task's answer
            record.least_violation_only = True
            return x1, relaxed

    def _into_speed_ball(
        self, x: FloatArray, rows: FloatArray, rhs: FloatArray, lb: FloatArray, ub: FloatArray, record: TickRecord
    ) -> FloatArray:
        """The constrained answer within the speed limit, its rows still holding.

        The QP bounds each component (a box); the speed limit bounds each gripper's
        ``|[v, rotation_speed_weight w]|`` (a ball inside the box's corners).  Scaling a too-fast
        answer (the clamp) would undo a row that asks for a retreat (``G x <= h < 0``), so the
        answer moves instead towards ``x0``, the slowest twist that holds every row (``x0 = 0``
        when no row asks for a retreat; otherwise :meth:`_slowest`), to the last point of the
        segment inside every ball.  The rows are convex: they hold on the whole segment.  When
        even ``x0`` is too fast for a gripper (the rows and the speed limit contradict each
        other), the clamp acts and ``Command.relaxed_rows`` reports the rows it undoes.
        """
        n_grippers, vmax = self.ls.n_grippers, self.ls.max_speed
        per, metric = self._speeds.per, self._speeds.metric
        if np.all(self._speeds(x) <= vmax * (1.0 + 1e-12)):
            return x
        x0 = np.zeros_like(x)
        if len(rhs) and np.any(rhs < 0):
            x0 = self._slowest(metric, rows, rhs, lb, ub, record)
        # the rows need more speed than the limit allows (beyond the solver's tolerance: an
        # interior-point x0 on the ball is 1e-8 outside it)
        if not np.all(self._speeds(x0) <= vmax * (1.0 + 1e-6)):
            return x  # the clamp acts; the caller reports the rows it undoes
        a = (x0 * np.sqrt(metric)).reshape(n_grippers, per)
        b = ((x - x0) * np.sqrt(metric)).reshape(n_grippers, per)
        aa, ab, bb = (a * a).sum(axis=1), (a * b).sum(axis=1), (b * b).sum(axis=1)
        # the largest t in [0, 1] with |a + t b| <= vmax, per gripper; grippers that share a
        # row (a stretching pair between them) share the smallest t of their group, so that
        # every row sees a point of one segment
        root = np.sqrt(np.maximum(ab * ab - bb * (aa - vmax * vmax), 0.0))
        t = np.clip(np.where(bb > 0, (-ab + root) / np.where(bb > 0, bb, 1.0), 1.0), 0.0, 1.0)
        support = (np.abs(rows).reshape(len(rows), n_grippers, per).max(axis=2) > 0).astype(float)
        import scipy.sparse as sp  # lazily: scipy is slow to import, and a tick rarely gets here
        from scipy.sparse.csgraph import connected_components

        _, group = connected_components(sp.csr_matrix(support.T @ support), directed=False)
        t = _group_min(t, group)
        step = np.repeat(t * (1.0 - 1e-12), per)
        return x0 + step * (x - x0)

    def _slowest(
        self, metric: FloatArray, rows: FloatArray, rhs: FloatArray, lb: FloatArray, ub: FloatArray, record: TickRecord
    ) -> FloatArray:
        """A twist that holds every row with each gripper within the speed limit, if one is found.

        ``min sum_g c_g |q_g|^2`` under the rows (a QP, labelled ``slowest``), with the weights
        ``c_g`` multiplied by each gripper's speed to the power 1.5 (Lawson's algorithm for
        minimax problems, its update raised to converge faster), up
        to :data:`SLOWEST_ITERATIONS` times or until the tick's time is spent: the twist that
        minimises the fastest gripper's speed (a cone program) minimises such a weighted sum
        for some weights, and a stretching row shared by two grippers lets one move for the
        other.  (With equal weights a random tick had a gripper at 0.21 m/s where 0.186 m/s was
        possible for every gripper.)  Returns the last twist found (``inf`` entries when none
        was).
        """
        n_grippers = self.ls.n_grippers
        per = len(metric) // n_grippers
        vmax = self.ls.max_speed
        c = np.ones(n_grippers)
        x0 = np.full(len(metric), np.inf)
        for _ in range(SLOWEST_ITERATIONS):
            with record.timed("build"):
                weight = np.diag(metric * np.repeat(c, per))
                # dr_qp.scaling's rule: here each variable over its bound
                scaled = VariableScaling(weight, np.zeros(len(metric)), ub)
                g, lo, hi = scaled.rows(rows), scaled.point(lb), scaled.point(ub)
                problem = qpmod.build_constrained_problem(
                    scaled.hessian(weight), np.zeros(len(metric)), g, rhs, lo, hi, self.runner.solver
                )
            try:
                x0 = scaled.back(self.runner.solve(problem, "slowest", record, None, scaled.scale))
            except NoSolutionFound as exc:  # out of time, or the solver failed
                # an inaccurate answer (osqp's "solved inaccurate" on the reweighted QP, whose
                # weights span six decades) still serves when every row holds there
                inaccurate = _holding(exc, g, rhs, lo, hi)
                if inaccurate is None or exc.info.get("time_limit"):
                    return x0  # the last one found
                x0 = scaled.back(inaccurate)
            v = self._speeds(x0)
            if np.all(v <= vmax * (1.0 + 1e-6)):
                break
            # x0 minimises sum c_g v_g^2, so the minimax speed is at least its c-weighted mean:
            # when that is over the limit (with 2 % for the solver's accuracy), no twist holds
            # the rows within it, and the caller's answer is the clamp's whatever comes next
            if float(c @ (v * v)) / float(c.sum()) > 1.02 * (vmax * (1.0 + 1e-6)) ** 2:
                break
            # Lawson's update for the minimax answer, to the power 1.5: with the plain ratio three
            # grippers within 0.3 % of the limit together took more than 30 QPs (a random tick of
            # the property tests: 0.19937 m/s was possible, the 30th QP was at 0.20001); squared,
            # another one swung between two grippers.  Over the property tests' random ticks
            # (seeds 0 to 599 to choose, 600 to 2399 to check) the plain ratio missed 2 of the
            # 448 on which the rows could hold, the squared 1 of 109, the power 1.5 none.
            c = c * np.maximum((v / v.max()) ** 1.5, 1e-6)
            c = c / c.max()
        return x0


def _failed_answer(exc: NoSolutionFound, n: int, lb: FloatArray, ub: FloatArray) -> FloatArray | None:
    """A failed solve's answer (n,) clipped to the bounds (its inaccurate ``x``), if it has one."""
    got = None if exc.solution is None else exc.solution.x
    if got is None or len(got) < n or not np.all(np.isfinite(got)):
        return None
    return np.clip(np.asarray(got[:n], dtype=float), lb, ub)


def _holding(
    exc: NoSolutionFound, rows: FloatArray, rhs: FloatArray, lb: FloatArray, ub: FloatArray
) -> FloatArray | None:
    """A failed solve's answer (n,), clipped to the bounds, if every row holds there (to 1e-9)."""
    x = _failed_answer(exc, rows.shape[1], lb, ub)
    return x if x is not None and (not len(rhs) or float(np.max(rows @ x - rhs)) <= 1e-9) else None


def _least_violating(
    exc: NoSolutionFound, rows: FloatArray, rhs: FloatArray, lb: FloatArray, ub: FloatArray
) -> FloatArray:
    """A twist (n,) for rows whose least-violation QP failed.

    The solver's inaccurate answer (clarabel's "AlmostSolved", osqp's "solved inaccurate"),
    clipped to the bounds, when it violates the rows less than stopping does; otherwise
    stopping, ``0``.  Either relaxes the rows validly: each gives way by what it violates there.
    """
    zero = np.zeros(rows.shape[1])
    x = _failed_answer(exc, rows.shape[1], lb, ub)
    if x is None:
        return zero
    worse = np.linalg.norm(np.maximum(rows @ x - rhs, 0.0)) > np.linalg.norm(np.maximum(-rhs, 0.0))
    return zero if worse else x


def _group_min(values: FloatArray, group: IntArray) -> FloatArray:
    """Each entry replaced by the smallest entry of its group."""
    least = np.full(int(group.max()) + 1, np.inf)
    np.minimum.at(least, group, values)
    return least[group]


def _active_labels(
    x: FloatArray,
    rows: FloatArray,
    rhs: FloatArray,
    labels: list[str],
    ub: FloatArray,
    near: FloatArray,
    bound_labels: list[str],
) -> list[str]:
    """Labels of the rows and bounds that bind at ``x`` (slack within :data:`ACTIVE_TOL` ``(1 + |h|)``).

    The box is symmetric, ``|x| <= ub``; ``near`` is ``ACTIVE_TOL (1 + ub)``.
    """
    active = []
    if len(rhs):
        slack = rhs - rows @ x
        active += [lab for lab, s, r in zip(labels, slack, rhs) if s <= ACTIVE_TOL * (1.0 + abs(r))]
    active += [bound_labels[k] for k in np.flatnonzero(ub - np.abs(x) <= near)]
    return active
