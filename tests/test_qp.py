"""dr_qp.qp: solver options checked at the boundary, a bounded time per solve, and only the
solver's own failures turned into NoSolutionFound.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import pytest
import qpsolvers

import dr_qp
from dr_qp import qp

from .conftest import make_grid, poses_at

SOLVERS = dr_qp.available_solvers()


def _tick(**params):
    rest = make_grid(6, 6)
    rng = np.random.default_rng(0)
    points = rest + rng.normal(0.0, 0.0005, rest.shape)
    velocity = rng.normal(0.0, 0.05, rest.shape)
    nodes = [[0, 1], [35]]
    poses = poses_at(points[[0, 35]] + [0.0, 0.0, 0.005])
    return rest, nodes, points, poses, velocity


@pytest.mark.parametrize("solver", SOLVERS)
def test_a_misspelt_solver_option_is_rejected_when_the_controller_is_built(solver):
    rest, nodes, *_ = _tick()
    with pytest.raises(dr_qp.InvalidInputError) as info:
        dr_qp.Controller(rest, nodes, mode="qp", solver=solver, solver_options={"eps_absolute": 1e-9})
    err = info.value
    assert err.argument == "solver_options"
    assert "eps_absolute" in str(err) and solver in str(err)


# quadprog's only option, factorized, takes any value: nothing to reject there
@pytest.mark.parametrize("solver", [s for s in SOLVERS if s != "quadprog"])
def test_an_option_of_the_wrong_type_is_rejected(solver):
    """A real option name with a value the solver cannot take (piqp's settings are typed too)."""
    name = "iter_limit" if solver == "daqp" else "max_iter"
    rest, nodes, *_ = _tick()
    with pytest.raises(dr_qp.InvalidInputError, match=name):
        dr_qp.Controller(rest, nodes, mode="qp", solver=solver, solver_options={name: "many"})


@pytest.mark.parametrize("solver", SOLVERS)
def test_dr_qps_own_tolerances_and_time_limits_are_valid_options(solver):
    qp.check_solver_options(solver, qp.solver_options(solver, qp.time_limit_options(solver, 0.05)))


def test_options_are_not_checked_in_pinv_mode():
    """pinv mode calls no solver; its solver_options are never used, and it says so once."""
    rest, nodes, points, poses, velocity = _tick()
    with pytest.warns(UserWarning, match=r"solver_options \(QP mode only\)"):
        ctrl = dr_qp.Controller(rest, nodes, mode="pinv", solver_options={"anything": 1})
    assert np.all(np.isfinite(ctrl.step(points, poses, velocity).twists))


def test_qp_solve_checks_options_too():
    problem = qpsolvers.Problem(np.eye(2), np.ones(2), lb=-np.ones(2), ub=np.ones(2))
    with pytest.raises(dr_qp.InvalidInputError, match="bogus"):
        qp.solve(problem, "osqp", label="test", options={"bogus": 1})


def test_a_programming_error_inside_the_solver_call_is_not_a_solver_failure(monkeypatch):
    problem = qpsolvers.Problem(np.eye(2), np.ones(2), lb=-np.ones(2), ub=np.ones(2))

    def broken(*args, **kwargs):
        raise TypeError("a bug, not an infeasible QP")

    monkeypatch.setattr(qpsolvers, "solve_problem", broken)
    with pytest.raises(TypeError, match="a bug"):
        qp.solve(problem, "osqp", label="test")


def test_the_solvers_own_failure_is_no_solution_found(monkeypatch):
    problem = qpsolvers.Problem(np.eye(2), np.ones(2), lb=-np.ones(2), ub=np.ones(2))

    def failing(*args, **kwargs):
        raise qpsolvers.SolverError("the solver gave up")

    monkeypatch.setattr(qpsolvers, "solve_problem", failing)
    with pytest.raises(dr_qp.NoSolutionFound) as info:
        qp.solve(problem, "osqp", label="test")
    assert "gave up" in info.value.info["error"] and info.value.problem is problem


@pytest.mark.parametrize("solver", SOLVERS)
def test_an_answer_later_than_the_time_limit_is_no_solution_found(solver):
    """No solve takes less than a nanosecond: every solver is over the limit, and says so."""
    problem = qpsolvers.Problem(np.eye(2), np.ones(2), lb=-np.ones(2), ub=np.ones(2))
    with pytest.raises(dr_qp.NoSolutionFound) as info:
        qp.solve(problem, solver, label="test", time_limit=1e-9)
    assert "time limit" in str(info.value)


@pytest.mark.parametrize("formulation", ["paper", "constrained"])
def test_a_tick_over_the_time_limit_falls_back_and_says_why(formulation):
    rest, nodes, points, poses, velocity = _tick()
    ctrl = dr_qp.Controller(
        rest, nodes, mode="qp", solver="osqp", formulation=formulation, solver_time_limit=1e-9, fallback="pinv"
    )
    cmd = ctrl.step(points, poses, velocity)
    pinv = dr_qp.Controller(rest, nodes, mode="pinv").step(points, poses, velocity)
    assert cmd.fallback_used and "time limit" in cmd.fallback_reason
    np.testing.assert_allclose(cmd.twists, pinv.twists, atol=1e-12)


@pytest.mark.parametrize("value", [0, -0.1, float("nan"), "fast", True])
def test_solver_time_limit_must_be_a_positive_time(value):
    with pytest.raises(dr_qp.InvalidInputError, match="solver_time_limit"):
        dr_qp.ControllerConfig(solver_time_limit=value)


def _the_tick_that_blocked_proxqp():
    """The k = 1e3 least squares as dr_qp built it before its answer was scaled: the solver saw
    a linear term of ~1e20 and proxqp ran its 10,000 outer iterations (~70 s here).
    """
    rest, nodes, points, poses, velocity = _tick()
    weights = np.ones(36)
    weights[[0, 1, 35]] = 0.0
    config = dr_qp.ControllerConfig.paper(k_trans=1e3, k_rot=1e3)
    ctrl = dr_qp.Controller(rest, nodes, mode="qp", solver="quadprog", config=config)
    scaled = ctrl.step(points, poses, velocity, weights).problems["least_squares"]
    answer = np.linalg.solve(scaled.P, -scaled.q)
    return qpsolvers.Problem(scaled.P, scaled.q * 1e20 / np.abs(answer).max(), lb=scaled.lb, ub=scaled.ub)


@pytest.mark.parametrize("solver", SOLVERS)
def test_the_tick_that_blocked_proxqp_ends_within_its_limit(solver):
    """Not a timing benchmark: a guard against a hang.  Every solver returns or raises
    NoSolutionFound; none runs on (proxqp stops at its outer-iteration cap, ~1.3 s here).
    """
    problem = _the_tick_that_blocked_proxqp()
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            qp.solve(problem, solver, label="least_squares", time_limit=0.05)
        except dr_qp.NoSolutionFound as exc:
            assert exc.problem is problem
    assert time.perf_counter() - start < 10.0


@pytest.mark.parametrize("formulation", ["paper", "constrained"])
def test_a_spent_tick_raises_without_a_fallback_and_is_not_relaxed(formulation):
    """Out of time is not out of room: the constrained QP is not relaxed, the tick raises."""
    rest, nodes, points, poses, velocity = _tick()
    ctrl = dr_qp.Controller(rest, nodes, mode="qp", solver="quadprog", formulation=formulation, solver_time_limit=1e-9)
    with pytest.raises(dr_qp.NoSolutionFound) as info:
        ctrl.step(points, poses, velocity)
    assert info.value.info["time_limit"] is True and "least_violation" not in info.value.label


@pytest.mark.parametrize("formulation", ["paper", "constrained"])
def test_a_problem_over_the_twists_has_the_commanded_twist_as_its_minimiser(formulation):
    """Command.problems hold the scaled problems (dr_qp.scaling); twist_problem undoes the scale."""
    rest = make_grid(5, 5)
    points = rest + np.random.default_rng(4).normal(0.0, 5e-4, rest.shape)
    velocity = np.tile([0.0, 0.0, 0.05], (25, 1))
    wall = dr_qp.Box(position=(0.2, 0.2, -0.05), half_extents=(0.05, 0.05, 0.04))  # near gripper 1
    ctrl = dr_qp.Controller(rest, [[0], [24]], mode="qp", solver="quadprog", formulation=formulation)
    cmd = ctrl.step(points, poses_at(points[[0, 24]]), velocity, obstacles=[wall])
    label = "least_squares" if formulation == "paper" else "constrained"
    scaled, scale = cmd.problems[label], cmd.problem_scales[label]
    assert scale.shape == (12,) and np.all(scale > 0)
    twist = cmd.twist_problem(label)
    again = qpsolvers.solve_problem(twist, solver="quadprog")
    solved = qpsolvers.solve_problem(scaled, solver="quadprog")
    np.testing.assert_allclose(again.x, scale * solved.x, rtol=1e-9, atol=1e-12)  # the same QP
    if formulation == "constrained":  # the speed box in m/s and rad/s, the command its answer
        assert np.allclose(twist.ub[:3], ctrl.config.max_speed)
        np.testing.assert_allclose(again.x, cmd.twists.ravel(), atol=1e-9)
        assert cmd.twist_problem("constrained").G.shape[1] == 12
