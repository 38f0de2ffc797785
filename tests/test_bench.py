"""``dr-qp bench --quick`` runs end to end and writes the JSON the docs tables come from.

Not a timed test: nothing here checks a speed.  It checks that the command runs at a tiny size
in a few seconds, that the JSON has the expected keys, and that the straightforward NumPy
implementation gives the same twists as pinv mode.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from dr_qp_bench.naive import NaiveController
from dr_qp_bench.run import render_tables
from dr_qp_bench.scenes import STRETCH, make_scene
from dr_qp_cli import main

import dr_qp


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "results.json"
    assert main(["bench", "--quick", "--out", str(out)]) == 0
    with open(out, encoding="utf-8") as f:
        return json.load(f)


def test_json_has_the_expected_keys(results):
    for key in ("machine", "settings", "sizes", "memory", "targets", "per_node_cost_ratio"):
        assert key in results
    assert results["settings"]["quick"] is True
    assert "blas_threads" in results["settings"] and "blas_threads_found" in results["settings"]
    solvers = dr_qp.available_solvers()
    assert results["settings"]["solvers"] == solvers
    assert len(results["sizes"]) >= 1
    for entry in results["sizes"]:
        for key in ("n", "nodes", "pairs", "controller", "naive", "sim", "derived"):
            assert key in entry
        labels = {"pinv"} | {f"qp-{f}/{s}" for f in ("paper", "constrained") for s in solvers}
        assert set(entry["controller"]) == labels
        for rec in entry["controller"].values():
            assert rec["ticks"] + rec["failures"] == results["settings"]["ticks"]
            assert rec["tick_ms"] > 0
            for part in ("jacobian", "stretching", "collision", "build", "solve", "total"):
                assert part in rec["median_ms"]
        assert entry["overstretched_pairs"] == 6
        gym = entry["gym"]  # the Gymnasium step: its parts are within it
        assert (
            gym["steps"] >= 3
            and 0 < gym["controller_ms"] <= gym["step_ms"]
            and 0 < gym["simulation_ms"] <= gym["step_ms"]
        )
        assert entry["naive"]["ticks"] >= 3 and entry["naive"]["tick_ms"] > 0
        # the scene has an obstacle close enough to the top gripper for gamma > 0 and a row
        last = entry["controller"]["pinv"]["last_command"]
        assert last["gamma"][0] > 0.01 and not last["damped"]
        assert entry["controller"][f"qp-constrained/{solvers[0]}"]["last_command"]["n_rows"] >= 1
        arms = entry["arms"]
        assert arms["arms"] == 60 and arms["batched_ms"] > 0 and arms["separate_ms"] > 0
        assert arms["bandit_tick_ms"] > 0 and arms["single_tick_ms"] > 0 and arms["bandit_ticks"] >= 30
    names = {t["target"] for t in results["targets"]}
    assert {"pinv tick", "constrained QP tick", "linear scaling", "peak memory"} <= names
    assert all(t["status"].split()[0] in ("PASS", "FAIL", "SKIP") for t in results["targets"])
    assert "maxrss_mb" in results["memory"]


def test_naive_agrees_with_pinv_in_the_run(results):
    for entry in results["sizes"]:
        assert entry["naive"]["max_twist_diff_to_pinv"] <= 1e-9
        # the paper QP reproduces pinv mode to solver tolerance
        for s in results["settings"]["solvers"]:
            assert entry["controller"][f"qp-paper/{s}"]["max_twist_diff_to_pinv"] < 1e-5


def test_tables_render(results):
    tables = render_tables(results)
    assert "| pinv |" in tables["bench"] and "straightforward" in tables["bench"]
    assert "| 9 x 9 | Gymnasium step (`dr_qp/CollabFold-v0`, the storyboard): dr_qp" in tables["bench"]
    assert all(s in tables["solvers"] for s in results["settings"]["solvers"])


@pytest.mark.parametrize("n", [7, 12])
def test_naive_matches_pinv_mode(n):
    scene = make_scene(n)
    ctrl = dr_qp.Controller(scene.rest, scene.gripper_nodes, config=dr_qp.ControllerConfig.paper())
    cmd = ctrl.step(scene.points, scene.poses, scene.velocity, scene.weights, scene.obstacles)
    naive = NaiveController(scene.rest, scene.gripper_nodes, ctrl.pairs)
    twists = naive.step(scene.points, scene.poses, scene.velocity, scene.weights, scene.obstacles)
    assert np.abs(twists - cmd.twists).max() <= 1e-9
    assert set(naive.timings) == {"stretching", "jacobian", "solve", "collision", "total"}
    ratio = np.linalg.norm(scene.points[ctrl.pairs[:, 1]] - scene.points[ctrl.pairs[:, 0]], axis=1) / ctrl.rest_lengths
    assert np.isclose(ratio.max(), STRETCH)


@pytest.mark.skipif(not (Path(__file__).resolve().parent.parent / ".git").exists(), reason="needs the git history")
def test_against_runs_both_controllers_on_the_same_ticks(tmp_path):
    from dr_qp_bench import against

    then = against.load_commit("HEAD", tmp_path)
    assert then.Controller is not dr_qp.Controller
    cells = against.measure(then, n=5, ticks=5)
    assert len(cells) == 6 and all(c["now_ms"] > 0 and c["then_ms"] > 0 for c in cells)
    with pytest.raises(dr_qp.InvalidInputError, match="rev"):
        against.load_commit("no-such-commit", tmp_path / "x")


def test_the_floor_table_has_every_row_with_its_verdict(capsys):
    from dr_qp_bench.floor import TARGETS, scene

    assert main(["bench", "--floor", "--quick"]) == 0
    out = capsys.readouterr().out
    for label, _, _ in TARGETS:
        row = next(line for line in out.splitlines() if line.startswith(f"| {label} |"))
        assert row.rstrip().endswith(("PASS |", "FAIL |")), row
    header = next(line for line in out.splitlines() if line.startswith("| tick |"))
    assert "warm ratio" in header  # the caches' share, beside the interleaved ratio
    rows = [line for line in out.splitlines() if line.startswith("| ") and line.rstrip().endswith(("PASS |", "FAIL |"))]
    assert all(row.count("|") == header.count("|") for row in rows)
    # the stretched scene makes the rows the labels promise: pairs over the trigger, rows that give way
    sc = scene(9)
    ctrl = dr_qp.Controller(sc["rest"], sc["nodes"], mode="qp", solver="daqp", formulation="constrained")
    for _ in range(3):
        cmd = ctrl.step(sc["stretched"], sc["poses"], sc["apart"], sc["weights"])
    assert cmd.stretched_pairs > 0 and cmd.relaxed_rows
