"""The runnable examples in ``examples/`` run, at small sizes, and print what they say."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(*argv: str) -> str:
    done = subprocess.run([sys.executable, *argv], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_own_pipeline_keeps_symmetry_and_distance():
    out = _run("examples/own_pipeline.py", "--ticks", "60")
    last = [line for line in out.splitlines() if line.startswith("t = ")][-1]
    assert float(last.split("symmetry error")[1].split("mm")[0]) < 3.0
    assert float(out.split("closest approach to the obstacle:")[1].split("mm")[0]) >= 4.9


def test_own_pipeline_in_pinv_mode():
    assert "closest approach" in _run("examples/own_pipeline.py", "--mode", "pinv", "--ticks", "20", "--nodes", "7")


def test_solver_comparison_lists_every_solver_in_both_formulations():
    import dr_qp

    out = _run("examples/compare_solvers.py", "--nodes", "7", "--ticks", "2")
    rows = [line.split() for line in out.splitlines()[1:]]
    assert {(r[0], r[1]) for r in rows} == {(s, f) for s in dr_qp.available_solvers() for f in dr_qp.FORMULATIONS}
    assert all(float(r[2]) < 1e-6 for r in rows if r[1] == "paper")  # the paper QP is pinv mode


def test_a_model_and_a_limit_of_your_own():
    out = _run("examples/new_model_and_limit.py")
    assert "('floor[0]', 'floor[1]')" in out


def test_a_term_of_your_own_levels_the_grippers_in_every_mode():
    out = _run("examples/own_term.py")
    rows = [line.split("with it")[1] for line in out.splitlines() if "with it" in line]
    assert len(rows) == 2
    for row in rows:  # the two grippers' v_z: apart without the term, within 10 % with it
        a, b = (float(v) for v in row.strip(" []").split())
        assert abs(a - b) < 0.1 * max(abs(a), abs(b))


@pytest.mark.parametrize("name", ["sweep.toml"])
def test_the_sweep_grid_file_is_valid(name, tmp_path):
    pytest.importorskip("pybullet")
    out = _run("-m", "dr_qp_cli", "sweep", "--grid", f"examples/{name}", "--dry-run", "--out", str(tmp_path / "dry"))
    assert "runs in" in out


def test_gym_loop_runs_an_episode_with_the_storyboard_and_one_with_a_still_robot():
    pytest.importorskip("gymnasium")
    pytest.importorskip("pybullet")
    out = _run("examples/gym_loop.py", "--nodes", "5")
    assert "user side, storyboard policy, 5 x 5 nodes: 1350 steps, ended by time limit" in out
    assert "B grasps" in out and "final normalized performance 0." in out
    out = _run("examples/gym_loop.py", "--nodes", "5", "--agent", "robot", "--policy", "zero")
    assert "robot side, zero policy, 5 x 5 nodes:" in out and "ended by over-stretch" in out
