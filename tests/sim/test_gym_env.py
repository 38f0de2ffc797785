"""The Gymnasium environment ``dr_qp/CollabFold-v0`` on small cloths, real pybullet (DIRECT)."""

from __future__ import annotations

import subprocess
import sys
import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
pytest.importorskip("pybullet")

from dr_qp_sim.experiment import FoldConfig, StopRun, run_fold  # noqa: E402
from dr_qp_sim.gym_env import ENV_ID, CollabFoldEnv, DrQPPolicy, StoryboardPolicy  # noqa: E402

import dr_qp  # noqa: E402


def _episode_from_reset(env, policy):
    obs, info = env.reset(seed=0)
    rewards = []
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        rewards.append(reward)
        if terminated or truncated:
            return obs, rewards, info, terminated, truncated


def test_make_after_a_plain_import_of_gymnasium():
    code = (
        "import gymnasium\n"
        "env = gymnasium.make('dr_qp_sim.gym_env:dr_qp/CollabFold-v0', nodes=5)\n"
        "obs, info = env.reset(seed=1)\n"
        "print(type(env.unwrapped).__name__, obs['points'].shape, sorted(obs))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "CollabFoldEnv (25, 3) ['grippers', 'points', 'time']" in out.stdout


def test_the_id_is_registered_by_the_module():
    env = gym.make(ENV_ID, nodes=5, agent="robot")
    assert isinstance(env.unwrapped, CollabFoldEnv) and env.unwrapped.agent == "robot"
    env.close()


@pytest.mark.parametrize("agent", ["user", "robot"])
def test_check_env_passes_without_warnings(agent):
    from gymnasium.utils.env_checker import check_env

    env = gym.make(ENV_ID, nodes=7, noise=0.00125, agent=agent)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # gymnasium's checker warns through warnings.warn
        check_env(env.unwrapped)
    env.close()


def test_same_seed_same_actions_same_episode_and_another_seed_other_noise():
    env = CollabFoldEnv(nodes=7, noise=0.00125)
    space = env.action_space
    space.seed(5)
    actions = [space.sample() for _ in range(25)]
    runs = []
    for seed in (3, 3, 4):
        obs, _ = env.reset(seed=seed)
        seen = [obs]
        for a in actions:
            obs, *_ = env.step(a)
            seen.append(obs)
        runs.append(seen)
    env.close()
    for a, b in zip(runs[0], runs[1]):
        for key in a:
            assert np.array_equal(a[key], b[key]), key
    assert not np.array_equal(runs[0][0]["points"], runs[2][0]["points"])  # the noise comes from the seed
    assert not np.array_equal(runs[0][0]["points"], runs[0][1]["points"])


def test_the_robot_side_with_dr_qp_as_the_policy_is_the_harness_fold():
    env = CollabFoldEnv(agent="robot", nodes=7)
    obs, _ = env.reset(seed=0)
    policy = DrQPPolicy(env)
    errors = []
    while len(errors) < 600:  # the fold and regrasp_1's grasps and release
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        errors.append(info["symmetry_error"])
        assert reward == -info["symmetry_error"] and not (terminated or truncated)
    env.close()

    def stop(t, sensed, robot, twists, controller):
        if t > 6.005:
            raise StopRun
        return twists

    harness = run_fold(FoldConfig(nodes=7, gif=False), None, progress=False, hook=stop).metrics["symmetry_error"]
    # the harness records the error at the start of each tick, the environment at its end
    expected = np.array([e for _, e in harness[1 : len(errors) + 1]])
    assert len(expected) == 600 and np.allclose(errors, expected, rtol=1e-9, atol=1e-12)


def test_the_storyboard_replayed_as_twists_follows_the_harness_on_its_clock():
    env = CollabFoldEnv(nodes=7)
    obs, info = env.reset(seed=0)
    assert info["grasped_nodes"] == [4, 4, 4, 4] and info["symmetry_error"] < 1e-12
    policy = StoryboardPolicy(env)
    events, rewards = {}, []
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        rewards.append(reward)
        events.update({" ".join(e.split()[:2]): round(info["time"], 2) for e in info["events"]})
        if terminated or truncated:
            break
    env.close()
    # regrasp_1 starts at 4.5 s: A grasps at + 0.2 s, B releases at + 0.4 s and grasps at + 4.2 s
    assert events == {"A grasps": 4.71, "B releases": 4.91, "B grasps": 8.71}
    assert truncated and not terminated and len(rewards) == 1350 and max(rewards) <= 0.0
    metrics = run_fold(FoldConfig(nodes=7, gif=False), None, progress=False).metrics
    for phase in ("fold", "regrasp_1", "to_plane"):
        assert info["phase_end_symmetry"][phase] == pytest.approx(metrics["phase_symmetry"][phase]["end"], rel=0.02)
    # at 7 x 7 the episode ends on its time limit without success, far from symmetric at the plane
    assert not info["success"] and info["symmetry_error_fraction"] > 0.06
    ref = -info["reference_performance"]
    assert info["normalized_performance"] == pytest.approx(1.0 - info["symmetry_error"] / ref)
    assert 0.7 < info["normalized_performance"] < 0.9


def test_a_grasp_that_reaches_no_node_holds_nothing():
    env = CollabFoldEnv(nodes=7)
    env.reset(seed=0)
    away = np.zeros(12)
    away[7] = 1.0  # B along +y at the user's full speed
    info = {}
    events = []
    while info.get("time", 0.0) < 8.75:
        action = away if info.get("phase") == "regrasp_1" and info["time"] > 4.95 else np.zeros(12)
        _, _, terminated, truncated, info = env.step(action)
        events += info["events"]
        assert not (terminated or truncated)
    env.close()
    assert events == ["A grasps 1 nodes", "B releases", "B grasps 0 nodes"]  # 7 x 7: A's radius takes the corner
    assert info["grasped_nodes"][:2] == [1, 0]


def test_the_agents_speed_is_limited():
    env = CollabFoldEnv(nodes=5)
    twists = env.action_to_twists(np.ones(12))
    assert np.allclose(np.linalg.norm(twists[:, :3], axis=1), 0.18)  # the storyboard's user speed
    assert np.allclose(np.linalg.norm(twists[:, 3:], axis=1), 1.0)
    robot = CollabFoldEnv(nodes=5, agent="robot")
    twists = robot.action_to_twists(np.full(12, -3.0))
    assert np.allclose(np.linalg.norm(twists[:, :3], axis=1), 0.2)  # the controller's max_speed
    assert np.allclose(np.linalg.norm(twists[:, 3:], axis=1), 0.4)
    assert np.allclose(env.twists_to_action(env.action_to_twists(np.full(12, 0.1))), np.full(12, 0.1))


def test_pulling_the_cloth_apart_terminates_on_over_stretch():
    env = CollabFoldEnv(nodes=7, agent="robot")
    env.reset(seed=0)
    pull = np.zeros(12)
    pull[[0, 6]] = 1.0  # both autonomous grippers away from the plane (+x) at full speed
    for _ in range(300):
        _, _, terminated, truncated, info = env.step(pull)
        if terminated or truncated:
            break
    env.close()
    assert terminated and not truncated
    assert info["overstretched"] and info["max_stretch"] > 1.2 and not info["success"]


def test_an_autonomous_side_that_stands_still_lets_the_users_fold_over_stretch_the_cloth():
    env = CollabFoldEnv(nodes=7, agent="robot")
    _, rewards, info, terminated, truncated = _episode_from_reset(env, lambda obs: np.zeros(12))
    start = env._scene.robot_start
    poses = [g.position for g in env._scene.robot]
    env.close()
    assert np.allclose(poses, start, atol=1e-12)  # a zero action holds the grippers
    assert terminated and not truncated and info["overstretched"] and not info["success"]
    assert info["phase"] == "fold" and len(rewards) < 450


def test_bad_input_names_the_argument():
    with pytest.raises(dr_qp.InvalidInputError, match="agent"):
        CollabFoldEnv(agent="both")
    with pytest.raises(dr_qp.InvalidInputError, match="colour"):
        CollabFoldEnv(colour="red")
    with pytest.raises(dr_qp.InvalidInputError, match="nodes"):
        CollabFoldEnv(nodes=6)
    with pytest.raises(dr_qp.InvalidInputError, match="scenario"):
        CollabFoldEnv(scenario="overstretch")
    env = CollabFoldEnv(nodes=5)
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(12))
    env.reset(seed=0)
    with pytest.raises(dr_qp.InvalidInputError, match="action: expected \\(12,\\)"):
        env.step(np.zeros(6))
    with pytest.raises(dr_qp.InvalidInputError, match="options"):
        env.reset(options={"agent": "robot"})
    with pytest.raises(dr_qp.InvalidInputError, match="env"):
        DrQPPolicy(env)
    env.close()


def test_an_autonomous_gripper_driven_into_the_obstacle_is_a_collision():
    env = CollabFoldEnv(nodes=7, agent="robot", obstacle=True)
    _, info = env.reset(seed=0)
    assert info["collisions"] == 0 and info["min_obstacle_distance"] > 0.05
    ball = env._scene.obstacles[0]
    seen = []
    for _ in range(80):  # R0 towards the ball's centre at full speed (0.13 m away: 0.65 s)
        action = np.zeros(12)
        way = np.asarray(ball.position) - env._scene.robot[0].position
        action[:3] = way / max(np.linalg.norm(way), 1e-9)
        _, _, terminated, truncated, info = env.step(action)
        seen.append((info["collisions"], info["min_obstacle_distance"], info["overstretched"]))
        if info["collisions"] or terminated or truncated:
            break
    env.close()
    collisions, distance, overstretched = seen[-1]
    assert collisions == 1 and distance <= 0.0 and not overstretched
    assert all(c == 0 and d > 0.0 for c, d, _ in seen[:-1]) and len(seen) > 20


@pytest.mark.parametrize(
    "mode", [{"mode": "pinv"}, {"mode": "qp", "formulation": "constrained", "solver": "daqp"}], ids=["pinv", "qp"]
)
def test_the_loop_is_still_when_nobody_moves(mode):
    """Zero user actions: after 1 s the symmetry error stays <= 0.3 % of the side and changes
    <= 0.05 % of it per tick.  Before the task scaling (``task_scaling="none"``) the 9 x 9 episode
    grew from round-off into a relay between 0 and 0.5 % of the side within these 3 s, 0.3 % per
    tick (measured here; how soon round-off grows depends on the machine, the bound does not).
    """
    env = CollabFoldEnv(nodes=9, **mode)
    env.reset(seed=0)
    errors = []
    for _ in range(300):
        _, _, terminated, truncated, info = env.step(np.zeros(12))
        errors.append(info["symmetry_error_fraction"])
        assert not (terminated or truncated)
    late = np.array(errors[100:])
    assert late.max() <= 0.003
    assert np.abs(np.diff(late)).max() <= 0.0005


def test_an_episode_succeeds_only_once_the_cloth_is_folded_twice():
    # with the first fold and the re-grasp within their limits, the corners' meeting alone ended an
    # episode on success, so an agent that brought the corners together without folding the cloth
    # succeeded; the cloth's quarter error is judged now too
    from dr_qp_sim.scenarios import load_scenario
    from dr_qp_sim.scenarios.base import Outcome

    cfg, fold = FoldConfig(nodes=7, gif=False), load_scenario("fold")
    ends = {"fold": 0.001, "regrasp_1": 0.001, "to_plane": 0.17}

    def now(quarter):
        return fold.checks(cfg, Outcome(True, 1.05, 0.01, 0.5, ends, quarter, at_end=False))

    assert now(0.30)["folded"] is False and not all(now(0.30).values())  # corners together, not folded
    assert all(now(0.07).values()) and "folded_as_the_mirror" not in now(0.07)
    assert "folded" not in now(None)  # nothing measured: the check is left out, as before
    # the environment measures it every step and reports it
    env = CollabFoldEnv(nodes=5)
    _, info = env.reset(seed=0)
    _, _, _, _, info = env.step(np.zeros(12))
    env.close()
    assert 0.0 <= info["quarter_error"] < 1.0 and "folded" in info["success_checks"]
