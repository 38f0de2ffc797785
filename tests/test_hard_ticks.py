"""The hard-tick battery (bench/hard_ticks.py) for every installed solver: always a command, no
NaN, within the speed limit, and the constrained QP's rows hold whenever they can.
"""

from __future__ import annotations

import numpy as np
import pytest
from dr_qp_bench import hard_ticks

import dr_qp

SOLVERS = dr_qp.available_solvers()


@pytest.mark.parametrize("case", hard_ticks.CASES)
@pytest.mark.parametrize("solver", SOLVERS)
def test_a_hard_tick_always_gets_a_command(case, solver):
    row = hard_ticks.run_case(hard_ticks.make_case(case), solver)
    assert row["error"] is None, row["error"]
    assert row["finite"] and not row["fallback"]
    assert row["speed"] <= row["max_speed"] * (1 + 1e-9)
    if row["feasible"]:
        assert row["violation"] <= 1e-6, f"{solver}, {case}: a row is violated by {row['violation']:.3g} m/s"
        assert not row["relaxed"]
    else:  # only the rows that could not hold gave way, and by what the Command says
        assert row["relaxed"]
        assert row["violation"] <= max(row["relaxed"].values()) + 1e-6


def test_the_battery_has_both_kinds_of_tick():
    """The cases are what they say: the contradictory one cannot hold, every other one can."""
    feasible = {
        name: hard_ticks.run_case(hard_ticks.make_case(name), "quadprog")["feasible"] for name in hard_ticks.CASES
    }
    assert feasible == {name: name != "contradictory" for name in hard_ticks.CASES}


@pytest.mark.parametrize("solver", SOLVERS)
def test_no_clamp_after_the_qp_undoes_a_retreat(solver):
    """Pulled along the box at the speed limit while inside d_min: the twist is at the limit and
    still retreats at (d - d_min) / T (before, the clamp after the QP left it 2.1e-5 m/s short).
    """
    case = hard_ticks.make_case("inside d_min at speed")
    ctrl = dr_qp.Controller(case.rest, [[0], [35]], mode="qp", solver=solver, formulation="constrained")
    cmd = ctrl.step(case.points, case.poses, case.velocity, case.weights, obstacles=case.obstacles)
    retreat = (ctrl.config.min_distance - cmd.obstacle_distance[1]) / ctrl.config.collision_horizon
    speed = np.hypot(np.linalg.norm(cmd.twists[1, :3]), np.linalg.norm(cmd.twists[1, 3:]) / 20)
    assert speed == pytest.approx(ctrl.config.max_speed, rel=1e-6)
    problem = cmd.twist_problem("constrained")
    G = problem.G.toarray() if hasattr(problem.G, "toarray") else problem.G
    assert retreat > 0.0 and float(G[0] @ cmd.twists.ravel() - problem.h[0]) <= 1e-6
    assert "slowest" in cmd.problems  # the row asks for a retreat: x0 = 0 does not hold it


def test_the_battery_table_lists_every_case_and_solver():
    rows = hard_ticks.run(["quadprog"])
    table = hard_ticks.markdown(rows)
    assert all(f"| {name} | quadprog |" in table for name in hard_ticks.CASES)


@pytest.fixture
def solve_labels(monkeypatch):
    """The labels of the QPs solved (QPRunner.solve), in order; clear it between ticks."""
    from dr_qp.qp_runner import QPRunner

    labels: list[str] = []
    solve = QPRunner.solve

    def counting(self, problem, label, record, fallback, scale=None):
        labels.append(label)
        return solve(self, problem, label, record, fallback, scale)

    monkeypatch.setattr(QPRunner, "solve", counting)
    return labels


def test_the_slowest_twist_stops_once_the_rows_provably_need_more_than_the_limit(solve_labels):
    """A weighted QP's c-weighted mean speed bounds the minimax speed from below: one QP decides."""
    from dr_qp_bench.floor import scene

    sc = scene(9)
    labels = solve_labels
    ctrl = dr_qp.Controller(sc["rest"], sc["nodes"], mode="qp", solver="daqp", formulation="constrained")
    cmd = ctrl.step(sc["stretched"], sc["poses"], sc["apart"], sc["weights"])
    assert cmd.relaxed_rows  # the rows and the speed limit contradict each other
    assert labels.count("slowest") == 1  # was 30 (every Lawson iteration)


def test_rows_that_could_not_hold_last_tick_start_from_their_relaxation(solve_labels):
    """The QP with the hard rows, infeasible again, is not solved again until the rows can hold."""
    from dr_qp_bench.floor import scene

    sc = scene(9)
    labels = solve_labels
    ctrl = dr_qp.Controller(sc["rest"], sc["nodes"], mode="qp", solver="daqp", formulation="constrained")
    ticks = [("stretched", "apart")] * 2 + [("rest", "velocity"), ("stretched", "apart")]
    seen = []
    for x, v in ticks:
        labels.clear()
        cmd = ctrl.step(sc[x], sc["poses"], sc[v], sc["weights"])
        seen.append((list(labels), bool(cmd.relaxed_rows)))
    assert seen[0][0][:3] == ["constrained", "least_violation", "constrained_relaxed"] and seen[0][1]
    assert "constrained" not in seen[1][0] and seen[1][1]  # straight to the relaxation
    assert seen[2][0] == ["constrained"] and not seen[2][1]  # no rows at rest: forgotten
    assert seen[3][0][:2] == ["constrained", "least_violation"]  # so the hard rows are tried first again
