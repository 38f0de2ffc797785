"""What a real camera gives: unseen points, outliers, undeclared noise, latency, stale frames.

Small grids and a handful of ticks; the fold-level figures are on the docs' Sensing page.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import dr_qp
from dr_qp.sensing import NoiseEstimate, PointTracker, noise_floor, noise_from_differences
from dr_qp.stretching import PairFilter
from dr_qp.unseen import UnseenRows

PAPER_NOISE = 0.00125


def _grid(n: int, side: float = 0.5) -> np.ndarray:
    s = np.linspace(0.0, side, n)
    return np.stack([np.tile(s, n), np.zeros(n * n), np.repeat(s, n)], axis=1)


def _setup(n: int = 9):
    rest = _grid(n)
    nodes = [[n * (n - 1)], [n * n - 1]]
    poses = np.array([[*rest[k[0]], 0, 0, 0, 1] for k in nodes])
    return rest, nodes, poses


def test_noise_from_differences_recovers_the_standard_deviation() -> None:
    rng = np.random.default_rng(0)
    sigma = 0.002
    x = sigma * rng.standard_normal((3, 20000))
    second = x[2] - 2 * x[1] + x[0]  # variance 6 sigma^2
    assert noise_from_differences(second, 6.0) == pytest.approx(sigma, rel=0.03)
    with_outliers = second.copy()
    with_outliers[:200] += 0.1  # 1 % flying pixels barely move a median
    assert noise_from_differences(with_outliers, 6.0) == pytest.approx(sigma, rel=0.05)
    assert noise_from_differences(np.array([np.nan])) == 0.0


def test_the_neighbour_estimate_sees_noise_and_not_motion() -> None:
    """A grid that translates at 0.2 m/s and bends: without noise the estimate stays below the
    floor (so a clean sensor is the noise-free controller); with 1.25 and 5 mm it is within 10 %.
    """
    n = 15
    rest = _grid(n)
    links = dr_qp.neighbour_pairs(rest)
    spacing = 0.5 / (n - 1)
    floor = noise_floor(spacing, 1.1)
    rng = np.random.default_rng(1)
    for sigma in (0.0, PAPER_NOISE, 4 * PAPER_NOISE):
        est = NoiseEstimate(len(rest), links, math.exp(-0.01 / 0.5))
        out = math.nan
        for k in range(60):
            t = 0.01 * k
            moved = rest + [0.2 * t, 0.0, 0.0]
            moved[:, 1] = 0.05 * np.sin(3.0 * rest[:, 0] + 2.0 * t)  # a slowly changing bend
            out = est.update(moved + sigma * rng.standard_normal(rest.shape), np.ones(len(rest), dtype=bool))
        if sigma == 0:
            assert out < 0.2 * floor
        else:
            assert out == pytest.approx(sigma, rel=0.1)


def test_an_undeclared_noise_is_estimated_and_picks_the_declared_pairs() -> None:
    rest, nodes, poses = _setup(25)
    undeclared = dr_qp.Controller(rest, nodes)
    told = dr_qp.Controller(rest, nodes, sensing_noise=PAPER_NOISE)
    rng = np.random.default_rng(2)
    for _ in range(30):
        cmd = undeclared.step(rest + PAPER_NOISE * rng.standard_normal(rest.shape), poses, np.zeros_like(rest))
    assert cmd.sensing is not None
    assert cmd.sensing.noise == pytest.approx(PAPER_NOISE, rel=0.1)
    assert cmd.sensing.noise == cmd.sensing.noise_estimate
    # the pairs' length: the declared run's baseline, rounded up to whole spacings
    assert told.stretch_baseline > 0
    assert told.stretch_baseline <= undeclared.stretch_baseline <= told.stretch_baseline + 0.5 / 24 + 1e-12
    assert undeclared.rest_lengths.min() >= undeclared.stretch_baseline - 1e-12  # long pairs, not neighbours
    # told, it does not estimate
    assert told.step(rest, poses, np.zeros_like(rest)).sensing.noise == PAPER_NOISE


def test_a_clean_sensor_keeps_the_noise_free_controller() -> None:
    rest, nodes, poses = _setup(9)
    ctrl = dr_qp.Controller(rest, nodes)
    links = len(ctrl.pairs)
    for k in range(20):
        cmd = ctrl.step(rest + [0.001 * k, 0, 0], poses, np.tile([0.0, 0.05, 0.0], (len(rest), 1)))
    assert cmd.sensing.noise == 0.0 and len(ctrl.pairs) == links and ctrl.stretch_baseline == 0.0


def test_an_outlier_is_not_believed_unless_the_next_frame_confirms_it() -> None:
    rest, nodes, poses = _setup(9)
    ctrl = dr_qp.Controller(rest, nodes)
    rng = np.random.default_rng(3)
    for _ in range(10):
        ctrl.track(rest + PAPER_NOISE * rng.standard_normal(rest.shape))
    frame = rest + PAPER_NOISE * rng.standard_normal(rest.shape)
    frame[40] += [0.0, 0.1, 0.0]  # a flying pixel
    estimate = ctrl.track(frame)
    assert ctrl.tracker.report.rejected == 1
    assert np.linalg.norm(estimate[40] - rest[40]) < 0.01
    again = frame.copy()  # the point is really there: the next frame sees it too
    again[np.arange(len(rest)) != 40] = rest[np.arange(len(rest)) != 40]
    estimate = ctrl.track(again)
    assert ctrl.tracker.report.rejected == 0
    np.testing.assert_array_equal(estimate[40], again[40])


def test_an_outlier_in_the_first_frame_is_told_from_the_cloth_by_its_neighbours() -> None:
    """No prediction yet: a point far from every neighbour is not believed; a stretched cloth is."""
    rest, nodes, poses = _setup(9)
    kw = {"mode": "qp", "solver": "daqp", "formulation": "constrained"}
    frame = rest.copy()
    frame[40] += [0.0, 0.1, 0.0]  # a flying pixel on the very first frame
    ctrl = dr_qp.Controller(rest, nodes, **kw)
    cmd = ctrl.step(frame, poses, np.zeros_like(rest))
    assert cmd.sensing.rejected == 1 and cmd.sensing.unknown == 1 and cmd.stretched_pairs == 0
    blind = dr_qp.Controller(rest, nodes, outlier_gate=None, **kw)
    assert blind.step(frame, poses, np.zeros_like(rest)).stretched_pairs == 4  # what it spared
    # a cloth stretched by 40 % everywhere, or folded onto itself, is the cloth
    stretched = dr_qp.Controller(rest, nodes)
    stretched.track(1.4 * rest)
    assert stretched.tracker.report.rejected == 0
    folded = rest.copy()
    folded[:, 2] = np.abs(folded[:, 2] - 0.25)
    stretched.tracker.reset()
    stretched.track(folded)
    assert stretched.tracker.report.rejected == 0


def test_the_step_back_from_an_outlier_is_no_motion_for_the_gain() -> None:
    """The model's gain learns from points believed in both frames only."""
    rest = _grid(9)
    links = dr_qp.neighbour_pairs(rest)
    trackers = [PointTracker(len(rest), links, 0.0625, 0.01, 1.1, rest_points=rest) for _ in range(2)]
    step = np.tile([0.002, 0.0, 0.0], (len(rest), 1))  # the cloth moves 2 mm per tick, as predicted
    for k in range(8):
        frame = rest + k * step
        for tracker, jump in zip(trackers, (False, True)):
            raw = frame.copy()
            if jump and k == 4:
                raw[40] += [0.1, 0.0, 0.0]  # along the motion: the step back looks like -10 cm of it
            tracker.update(raw)
            tracker.sent(step)
    assert trackers[1].report.rejected == 0  # the jump was gated on tick 4, the point back on 5
    assert trackers[1].gain.value == pytest.approx(trackers[0].gain.value, rel=1e-3)


def test_an_outlier_makes_no_stretching_row() -> None:
    rest, nodes, poses = _setup(9)
    kw = {"mode": "qp", "solver": "daqp", "formulation": "constrained"}
    gated, blind = dr_qp.Controller(rest, nodes, **kw), dr_qp.Controller(rest, nodes, outlier_gate=None, **kw)
    zero = np.zeros_like(rest)
    for ctrl in (gated, blind):
        for _ in range(5):
            ctrl.step(rest, poses, zero)
    frame = rest.copy()
    frame[40] += [0.0, 0.1, 0.0]
    assert blind.step(frame, poses, zero).stretched_pairs == 4  # its four links look 5 times too long
    cmd = gated.step(frame, poses, zero)
    assert cmd.stretched_pairs == 0 and cmd.n_rows == 0 and cmd.sensing.rejected == 1


def test_unseen_points_leave_the_task_and_the_pairs() -> None:
    rest, nodes, poses = _setup(9)
    velocity = np.tile([0.0, 0.05, 0.0], (len(rest), 1))
    unseen = np.zeros(len(rest), dtype=bool)
    unseen[[10, 11, 30]] = True
    sensed = rest.copy()
    sensed[unseen] = np.nan
    velocity_nan = velocity.copy()
    velocity_nan[unseen] = np.nan  # a task may leave NaN where it saw nothing
    a = dr_qp.Controller(rest, nodes).step(sensed, poses, velocity_nan)
    weights = np.where(unseen, 0.0, 1.0)
    b = dr_qp.Controller(rest, nodes).step(rest, poses, velocity, weights)
    np.testing.assert_allclose(a.twists, b.twists, rtol=0, atol=1e-15)
    assert a.sensing.seen == len(rest) - 3 and a.sensing.unknown == 3
    ends = set(np.flatnonzero(unseen))
    assert not any(int(i) in ends or int(j) in ends for i, j in a.tick.pairs[a.tick.stretched])


def test_a_lost_task_point_keeps_a_row_that_holds_it_still() -> None:
    rows = UnseenRows(5, hold=1.0)
    w = np.array([0.0, 2.0, 4.0, 6.0, 0.0])
    vel = np.ones((5, 3))
    rows.fill(w, vel, np.zeros((5, 3)), np.zeros(5, dtype=bool))  # the task weights 1, 2 and 3
    carried = np.array([True, False, False, True, False])  # 0 was never the task's, 3 was
    w2, v2 = rows.fill(np.array([0.0, 2.0, 4.0, 0.0, 0.0]), vel, np.zeros((5, 3)), carried)
    np.testing.assert_array_equal(w2, [0.0, 2.0, 4.0, 3.0, 0.0])  # the median of 2 and 4
    np.testing.assert_array_equal(v2[3], 0.0)
    np.testing.assert_array_equal(v2[1], 1.0)
    rows.reset()
    w3, _ = rows.fill(np.array([0.0, 2.0, 4.0, 0.0, 0.0]), vel, np.zeros((5, 3)), carried)
    assert w3[3] == 0.0  # after a reset, 3 is no longer the task's


def _near_gripper_lost(hold: float) -> tuple[np.ndarray, np.ndarray]:
    """Gripper 0's neighbourhood unseen for 10 ticks while the far points ask to move: the twists."""
    rest, nodes, poses = _setup(9)
    cfg = dr_qp.ControllerConfig(unseen_hold=hold)
    ctrl = dr_qp.Controller(rest, nodes, config=cfg)
    lost = np.linalg.norm(rest - rest[nodes[0][0]], axis=1) < 0.2
    velocity = np.where(lost[:, None], 0.0, [0.0, 0.05, 0.0])
    ctrl.step(rest, poses, np.zeros_like(rest))  # every point seen: all are the task's
    sensed = np.where(lost[:, None], np.nan, rest)
    for _ in range(10):  # past the 5-tick horizon
        cmd = ctrl.step(sensed, poses, velocity)
    return cmd.twists, lost


def test_a_gripper_whose_points_are_lost_holds_still_instead_of_answering_far_points() -> None:
    held, lost = _near_gripper_lost(1.0)
    dropped, _ = _near_gripper_lost(0.0)
    assert lost.sum() > 5
    assert np.linalg.norm(held[0, :3]) < 0.5 * np.linalg.norm(dropped[0, :3])
    # the other gripper, among the seen points, still does what they ask
    assert held[1, 1] > 0.5 * dropped[1, 1] > 0


def test_no_point_seen_gives_zero_twists_and_says_so() -> None:
    rest, nodes, poses = _setup(9)
    for mode, kw in (("pinv", {}), ("qp", {"solver": "daqp", "formulation": "constrained"})):
        ctrl = dr_qp.Controller(rest, nodes, mode=mode, **kw)
        cmd = ctrl.step(np.full_like(rest, np.nan), poses, np.full_like(rest, np.nan))
        np.testing.assert_array_equal(cmd.twists, 0.0)
        assert cmd.sensing.unknown == len(rest) and cmd.sensing.seen == 0


def test_a_partly_nan_row_or_an_infinite_entry_is_refused() -> None:
    rest, nodes, poses = _setup(9)
    ctrl = dr_qp.Controller(rest, nodes)
    bad = rest.copy()
    bad[3, 1] = np.nan
    with pytest.raises(dr_qp.InvalidInputError, match="partly NaN"):
        ctrl.step(bad, poses, np.zeros_like(rest))
    bad = rest.copy()
    bad[3, 1] = np.inf
    with pytest.raises(dr_qp.InvalidInputError, match="infinite"):
        ctrl.track(bad)


def test_the_symmetry_task_gives_no_target_for_an_unseen_point_or_mate() -> None:
    rest = _grid(9)
    plane = dr_qp.SymmetryPlane([0.25, 0, 0], [1, 0, 0])
    task = dr_qp.SymmetryTask(rest, plane, weighting="uniform")
    sensed = rest + [0.0, 0.01, 0.0]
    sensed[task.robot_nodes[0]] = np.nan  # a robot-side point unseen
    sensed[task.user_nodes[5]] = np.nan  # the mate of another one
    velocity, weights = task.command(sensed)
    assert weights[task.robot_nodes[0]] == 0 and weights[task.robot_nodes[5]] == 0
    assert np.isfinite(velocity).all()
    assert np.count_nonzero(weights) == len(task.robot_nodes) - 2
    assert np.isfinite(task.error(sensed))
    assert math.isnan(task.error(np.full_like(rest, np.nan)))


def test_latency_is_carried_forward_with_the_sent_twists() -> None:
    """The world moves exactly as the model predicts (translation-only grippers, where J does not
    depend on the points), and the camera is 3 ticks late: told the latency, the controller's
    estimate is the present; not told, it is 3 ticks behind.
    """
    rest, nodes, poses = _setup(9)
    period, lag = 0.01, 3
    told = dr_qp.Controller(rest, nodes, rotation="none", sensing_latency=lag * period)
    blind = dr_qp.Controller(rest, nodes, rotation="none")
    velocity = np.tile([0.0, 0.05, 0.02], (len(rest), 1))
    for ctrl, expect_lag in ((told, False), (blind, True)):
        world = [rest.copy()]
        errors = []
        for k in range(30):
            frame = world[max(0, k - lag)]
            estimate = ctrl.track(frame)
            cmd = ctrl.step(estimate, poses, velocity)
            errors.append(float(np.abs(estimate - world[k]).max()))
            world.append(world[k] + period * ctrl.model.predict(world[k], poses[:, :3], cmd.twists))
        late = max(errors[lag + 2 :])
        if expect_lag:
            assert late > 1e-4  # three ticks of motion
        else:
            assert late < 1e-12


def test_motion_the_twists_do_not_explain_is_carried_over_the_latency_and_fades_when_it_stops() -> None:
    """The user's hand moves the cloth at 5 cm/s, the robot sends nothing, the camera is 3 ticks late."""
    rest = _grid(9)
    links = dr_qp.neighbour_pairs(rest)
    period, lag = 0.01, 3
    trackers = {
        tau: PointTracker(len(rest), links, 0.0625, period, 1.1, latency=lag * period, drift_time=tau)
        for tau in (0.1, 0.0)
    }
    step = np.tile([0.0005, 0.0, 0.0], (len(rest), 1))  # 5 cm/s
    moving, still = 60, 60
    truth = [rest + min(k, moving) * step for k in range(moving + still + lag)]
    behind = {tau: [] for tau in trackers}
    for k in range(lag, moving + still + lag):
        for tau, tracker in trackers.items():
            estimate, _ = tracker.update(truth[k - lag])
            tracker.sent(np.zeros_like(rest))
            behind[tau].append(float(np.abs(estimate - truth[k])[:, 0].max()))
    three_ticks = lag * 0.0005
    assert behind[0.0][moving - 5] == pytest.approx(three_ticks)  # the frame as it was, 3 ticks old
    assert behind[0.1][moving - 5] < 0.01 * three_ticks  # carried forward: the present
    assert max(behind[0.1][moving + 40 :]) < 0.05 * three_ticks  # after the hand stops, it fades


def test_under_noise_a_pair_is_judged_once_its_filter_has_settled() -> None:
    """The filter's first outputs carry one raw sample's noise, which the pairs' baseline does not allow for."""
    rest, nodes, poses = _setup(9)
    ctrl = dr_qp.Controller(rest, nodes, sensing_noise=PAPER_NOISE, mode="qp", solver="daqp", formulation="constrained")
    stretched = rest * [1.4, 1.0, 1.4]  # every pair 40 % too long, from the first frame on
    memory = 5  # stretch_filter_time 0.05 s over the 0.01 s tick
    counts = [ctrl.step(stretched, poses, np.zeros_like(rest)).stretched_pairs for _ in range(memory + 2)]
    assert counts[: memory - 1] == [0] * (memory - 1) and counts[-1] > 0


def test_a_stale_frame_brings_nothing_new() -> None:
    rest, nodes, poses = _setup(9)
    ctrl = dr_qp.Controller(rest, nodes)
    frame = rest + [0.0, 0.001, 0.0]
    ctrl.track(rest)
    first = ctrl.track(frame)
    again = ctrl.track(frame.copy())
    assert ctrl.tracker.report.stale
    np.testing.assert_array_equal(first, again)


def test_the_pair_filter_continues_a_pair_back_soon_and_restarts_one_away_long() -> None:
    f = PairFilter(0.5)  # memory: 2 ticks
    assert f.memory == 2
    f.update(np.ones((3, 3)))
    out = f.update(np.full((3, 3), 3.0), np.array([True, False, True]))
    np.testing.assert_allclose(out[:, 0], [2.0, 1.0, 2.0])  # the unseen pair keeps its state
    out = f.update(np.full((3, 3), 5.0), np.array([True, True, True]))
    np.testing.assert_allclose(out[:, 0], [3.5, 3.0, 3.5])  # and continues from it: 1 + 0.5 (5 - 1)
    away = np.array([True, False, True])
    for _ in range(3):  # away for 3 ticks, longer than the memory
        f.update(np.full((3, 3), 5.0), away)
    out = f.update(np.full((3, 3), 9.0), np.array([True, True, True]))
    assert out[1, 0] == 9.0  # starts again from its sample


@pytest.mark.parametrize(
    "name, value, expected",
    [
        ("outlier_gate", 0.0, "None or a positive"),
        ("sensing_latency", -0.01, "a number >= 0"),
        ("unseen_horizon", 0.0, "a positive number"),
        ("unseen_hold", -1.0, "a number >= 0"),
        ("noise_estimation", 1, "True or False"),
    ],
)
def test_sensing_parameters_are_checked(name: str, value: object, expected: str) -> None:
    with pytest.raises(dr_qp.InvalidInputError, match=expected):
        dr_qp.ControllerConfig(**{name: value})


def test_the_paper_preset_has_no_sensing_treatment() -> None:
    p = dr_qp.ControllerConfig.paper()
    assert not p.noise_estimation and p.outlier_gate is None and not p.gain_estimation
    assert p.unseen_hold == 0.0


def test_a_tracker_alone_reports_what_it_did() -> None:
    rest = _grid(5)
    tracker = PointTracker(len(rest), dr_qp.neighbour_pairs(rest), 0.125, 0.01, 1.1)
    raw = rest.copy()
    raw[0] = np.nan
    estimate, known = tracker.update(raw)
    assert not known[0] and known[1:].all() and math.isnan(estimate[0, 0])
    report = tracker.report.to_dict()
    assert report["seen"] == 24 and report["unknown"] == 1
