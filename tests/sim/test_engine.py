"""The scenario engine: one control tick for every front end, the registry, the typed run state, the sizes."""

from __future__ import annotations

import ast
import io
import json
import warnings
from pathlib import Path

import numpy as np
import pytest
from dr_qp_sim.config import FoldConfig
from dr_qp_sim.engine import Session
from dr_qp_sim.experiment import run_fold
from dr_qp_sim.scenarios import GYM_SCENARIOS, REGISTRY, SCENARIO_NAMES, gym_id, load_scenario

import dr_qp

SIM = Path(__file__).resolve().parents[2] / "sim"
QUICK = {"nodes": 5, "gif": False, "phase_time": 1.0}


def test_the_tick_is_written_once_every_front_end_calls_the_session():
    # the control loop steps the simulator: only the engine does, and the front ends call Session.tick
    stepping = sorted(
        str(path.relative_to(SIM))
        for path in SIM.rglob("*.py")
        if "p.stepSimulation(" in path.read_text(encoding="utf-8")
    )
    assert stepping == ["engine.py"], stepping
    for front_end in ("experiment.py", "gym_env.py", "interactive.py"):
        text = (SIM / front_end).read_text(encoding="utf-8")
        assert "Session(" in text and ".tick(" in text, front_end
        assert "add_sensing_noise" not in text and "controller.step(" not in text, front_end


def test_no_module_of_sim_is_over_500_lines_and_experiment_at_most_300():
    sizes = {str(p.relative_to(SIM)): len(p.read_text(encoding="utf-8").splitlines()) for p in SIM.rglob("*.py")}
    over = {k: v for k, v in sizes.items() if v > 500}
    assert not over, over
    assert sizes["experiment.py"] <= 300


def test_every_registered_scenario_is_one_module_with_its_name_and_a_gym_id():
    assert SCENARIO_NAMES == ("fold", "overstretch", "obstacle", "rope-cylinder", "cloth-cylinder", "cloth-table")
    for name, entry in REGISTRY.items():
        scenario = load_scenario(name)
        assert scenario.name == name
        module = entry.target.partition(":")[0]
        assert (SIM / "scenarios" / f"{module.rsplit('.', 1)[1]}.py").exists()
        assert gym_id(name) == f"dr_qp/{entry.gym_name}-v0"
    assert gym_id("fold") == "dr_qp/CollabFold-v0"
    with pytest.raises(
        dr_qp.InvalidInputError, match=r"scenario: expected one of 'fold', 'overstretch', 'obstacle', 'rope-cylinder'"
    ):
        FoldConfig(scenario="unfold")


def test_the_registry_is_read_by_the_command_line_and_the_sweep():
    from dr_qp_cli import build_parser
    from dr_qp_sim.sweep import Grid

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    run = sub.choices["run"]
    positional = next(a for a in run._actions if a.dest == "scenario")
    assert tuple(positional.choices) == SCENARIO_NAMES
    option = next(a for a in sub.choices["fold"]._actions if a.dest == "scenario")
    assert tuple(option.choices) == SCENARIO_NAMES
    grid = Grid(scenarios=("fold", "obstacle"), modes=("pinv",), seeds=1)
    assert [c.scenario for c in grid.cells()] == ["fold", "obstacle"]
    assert [s.config.scenario for s in grid.runs()] == ["fold", "obstacle"]
    assert grid.runs()[1].run_id.startswith("obstacle-pinv-")


def _measured(metrics: dict) -> dict:
    left_out = {"config", "versions", "controller_tick_ms", "sim_step_ms", "wall_time_s", "scenario"}
    return json.loads(json.dumps({k: v for k, v in metrics.items() if k not in left_out}))


def test_the_obstacle_scenario_measures_what_the_fold_with_its_obstacle_does():
    by_flag = run_fold(FoldConfig(obstacle=True, **QUICK), None, progress=False).metrics
    by_scenario = run_fold(FoldConfig(scenario="obstacle", **QUICK), None, progress=False).metrics
    assert by_scenario["scenario"] == "obstacle" and by_flag["min_obstacle_distance"] is not None
    assert _measured(by_scenario) == _measured(by_flag)
    plain = run_fold(FoldConfig(**QUICK), None, progress=False).metrics
    assert plain["min_obstacle_distance"] is None and _measured(plain) != _measured(by_flag)


def test_the_run_state_is_one_typed_object_that_the_ticks_advance():
    session = Session(FoldConfig(**QUICK), record_frames=False)
    try:
        start = session.state.positions.copy()
        for _ in range(3):
            session.tick()
        st = session.state
        assert st.ticks == 3 and st.t == pytest.approx(0.03) and st.phase_index == 0
        assert [row[0] for row in st.series.error] == pytest.approx([0.0, 0.01, 0.02])
        assert len(st.series.tick_s) == 3 and len(st.series.step_s) == 6  # two simulator steps a tick
        assert not np.array_equal(st.positions, start)  # the user's gripper B moved the cloth
    finally:
        session.close()


def test_a_grasp_that_reaches_no_node_holds_nothing_in_every_front_end():
    session = Session(FoldConfig(**QUICK), record_frames=False)
    try:
        a = session.scene.user["A"]
        assert a.is_grasping
        a.set_pose([*(a.position + [0.0, 0.3, 0.0]), 0.0, 0.0, 0.0, 1.0])  # 30 cm off the cloth
        assert session.grasp("A", 0.035) == 0 and not a.is_grasping
    finally:
        session.close()


def test_the_progress_bar_ends_at_the_end():
    stream = io.StringIO()
    metrics = run_fold(FoldConfig(**QUICK), None, progress=stream).metrics
    total = metrics["sim_time_s"]
    assert total == pytest.approx(5.5)  # three phases of 1 s, the hand-over 2 s, the display 0.5 s
    last = stream.getvalue().replace("\r", "\n").strip().splitlines()[-1]
    assert "5.50/5.50 sim s" in last and "100%" in last, last


gym = pytest.importorskip("gymnasium")


@pytest.mark.parametrize("name", GYM_SCENARIOS)
def test_every_scenario_is_a_gymnasium_id_that_passes_check_env_and_renders_headless(name):
    from dr_qp_sim import gym_env  # noqa: F401 (registers the ids)
    from gymnasium.utils.env_checker import check_env

    env = gym.make(gym_id(name), nodes=5, render_mode="rgb_array")
    assert env.unwrapped.config.scenario == name
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gymnasium's checker warns through warnings.warn
        check_env(env.unwrapped)
    env.reset(seed=0)
    first = env.render()
    for _ in range(30):
        env.step(env.action_space.sample() * 0 + 1.0)
    later = env.render()
    env.close()
    assert first.shape == (320, 320, 3) and first.dtype == np.uint8
    assert first.std() > 5 and not np.array_equal(first, later)  # a picture, and it shows the motion


def test_the_overstretch_episode_runs_its_two_phases_and_never_ends_on_success():
    from dr_qp_sim.gym_env import ScenarioEnv, StoryboardPolicy

    env = ScenarioEnv("overstretch", nodes=5)
    env.reset(seed=0)
    policy = StoryboardPolicy(env)
    phases, steps = set(), 0
    while True:
        _, _, terminated, truncated, info = env.step(policy())
        phases.add(info["phase"])
        steps += 1
        if terminated or truncated:
            break
    env.close()
    assert steps == env.max_ticks == 500 and truncated and not terminated
    assert phases == {"pull", "hold", "end"} and set(info["success_checks"]) == {"completed", "stretch_within_limit"}


def test_the_module_tree_has_no_cycle_through_experiment():
    # the engine's modules do not import the facade that re-exports them
    for name in ("engine.py", "config.py", "scene.py", "state.py", "metrics.py", "outputs.py", "gym_env.py"):
        tree = ast.parse((SIM / name).read_text(encoding="utf-8"))
        imported = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        assert "experiment" not in imported, name
