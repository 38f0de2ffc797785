"""The collaborative fold end to end: a small scripted run, its files, failure handling, the user."""

from __future__ import annotations

import json
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest
from dr_qp_sim import experiment
from dr_qp_sim.experiment import FoldConfig, SimulationBlowUp, run_fold
from dr_qp_sim.user import (
    KEY_IS_DOWN,
    KEY_WAS_TRIGGERED,
    MOUSE_BUTTON_EVENT,
    MOUSE_MOVE_EVENT,
    PHASE_NAMES,
    UserScript,
    interactive_input,
    smooth_profile,
)

import dr_qp

SMALL = {"nodes": 15, "gif": True, "frame_period": 0.25}


@pytest.fixture(scope="module")
def small_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[experiment.FoldResult, Path]:
    out = tmp_path_factory.mktemp("fold")
    return run_fold(FoldConfig(**SMALL), out, progress=False), out


def test_small_fold_holds_symmetry_and_writes_metrics(small_run: tuple[experiment.FoldResult, Path]) -> None:
    result, out = small_run
    m = json.loads((out / "metrics.json").read_text())
    for key in (
        "success",
        "cloth_side",
        "final_symmetry_error",
        "symmetry_error",
        "max_stretch_ratio",
        "min_obstacle_distance",
        "max_gamma",
        "phases",
        "phase_symmetry",
        "fold_quality",
        "mirror_fold_quality",
        "symmetry_limits",
        "prediction_error",
        "controller_tick_ms",
        "sim_step_ms",
        "config",
    ):
        assert key in m, key
    checks = m["success_checks"]
    assert checks["completed"] and checks["stretch_within_limit"] and checks["corners_together"], checks
    assert m["success"] == all(checks.values()) == result.success
    assert m["cloth_side"] == pytest.approx(0.5)
    assert [ph["name"] for ph in m["phases"]] == list(PHASE_NAMES)
    assert all(ph["end"] > ph["start"] for ph in m["phases"])
    assert m["min_obstacle_distance"] is None  # no obstacle in this run
    assert m["max_stretch_ratio"] <= m["allowed_stretch"]
    assert m["phase1_symmetry_error_fraction"] < 0.02
    times = np.array(m["symmetry_error"])[:, 0]
    assert np.all(np.diff(times) > 0) and times[-1] == pytest.approx(m["sim_time_s"], abs=0.05)
    # the library's defaults, 6-DoF twists, with this cloth's k (the recorded configuration)
    assert m["config"]["controller_config"]["rotation"] == "full"
    assert m["config"]["controller_config"]["k_trans"] == 20.0 == FoldConfig().controller["k_trans"]
    assert m["max_angular_speed"] > 0.01  # the grippers really turn
    assert m["corner_spread_fraction"] <= 0.10
    # judged folded: against the documented limit and the mirror baseline on this scene
    quarter, mirror = m["fold_quality"]["quarter_error"], m["mirror_fold_quality"]["quarter_error"]
    assert checks["folded"] == (quarter <= m["quarter_limit"])
    assert checks["folded_as_the_mirror"] == (quarter <= m["mirror_ratio"] * mirror)
    # symmetry in every phase: end, max and mean as fractions of the side, the end within its limit
    ps = m["phase_symmetry"]
    assert list(ps) == list(PHASE_NAMES)
    for name in m["symmetry_limits"]:
        assert 0 <= ps[name]["end"] <= ps[name]["max"] and ps[name]["mean"] <= ps[name]["max"], name
        assert m["symmetry_within_limits"][name] == (ps[name]["end_mean"] <= m["symmetry_limits"][name])
    # the first fold and the re-grasp hold their limits; the move to the plane, where no
    # autonomous gripper holds the fold line, is measured and not limited (docs' folding page)
    assert m["symmetry_within_limits"]["fold"] and m["symmetry_within_limits"]["regrasp_1"]
    assert ps["to_plane"]["end"] < 0.15
    assert m["symmetry_limits"] == FoldConfig.default_symmetry_limits(0.0) == {"fold": 0.02, "regrasp_1": 0.02}
    assert ps["fold"]["end"] == pytest.approx(m["phase1_symmetry_error_fraction"])
    # the model's one-step prediction is recorded every controlled tick
    pred = m["prediction_error"]
    assert set(pred["per_phase"]) == {"fold", "regrasp_1", "to_plane"} and 0 < pred["median"] < 2


def test_small_fold_writes_valid_images(small_run: tuple[experiment.FoldResult, Path]) -> None:
    _, out = small_run
    for name in ("fold.png", "symmetry.png"):
        image = imageio.imread(out / name)
        assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 200, name
        assert image.std() > 5, f"{name} is blank"
    frames = imageio.mimread(out / "fold.gif")
    assert len(frames) > 20
    assert not np.array_equal(frames[0], frames[-1])


def test_blow_up_stops_the_run_and_still_writes_what_was_recorded(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from dr_qp_sim.cloth import Cloth

    real = Cloth.positions
    calls = {"n": 0}

    def exploding(self: Cloth) -> np.ndarray:
        calls["n"] += 1
        x = real(self)
        return x * np.nan if calls["n"] > 60 else x

    monkeypatch.setattr(Cloth, "positions", exploding)
    out = tmp_path / "fold"
    out.mkdir()
    (out / "metrics.json").write_text('{"an": "earlier run"}')
    with pytest.raises(SimulationBlowUp) as info:
        run_fold(FoldConfig(nodes=9, gif=False), out, progress=False)
    assert isinstance(info.value, dr_qp.DrQPError)
    assert json.loads((out / "metrics.json").read_text()) == {"an": "earlier run"}  # left as it was
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fold", "fold.incomplete-metrics.json"]
    m = json.loads((tmp_path / "fold.incomplete-metrics.json").read_text())
    assert m["success"] is False
    assert "SimulationBlowUp" in m["error"]
    assert 0 < len(m["symmetry_error"]) < 100  # what was recorded up to the blow-up


def test_success_needs_every_controlled_phase_within_its_limit() -> None:
    """The same deterministic run judged with a tighter first-fold limit fails only that check."""
    cfg = FoldConfig(nodes=9, gif=False, symmetry_limits={"fold": 1e-6, "regrasp_1": 1.0, "to_plane": 1.0})
    m = run_fold(cfg, None, progress=False).metrics
    assert m["symmetry_within_limits"] == {"fold": False, "regrasp_1": True, "to_plane": True}
    assert m["success_checks"]["symmetry_within_limits"] is False and m["success"] is False


def test_the_fold_is_judged_by_the_cloth_it_leaves_and_against_the_mirror_baseline() -> None:
    """The same deterministic run: a tighter quarter limit fails ``folded``; the mirror is measured once."""
    from dr_qp_sim.reference import mirror_fold_quality

    loose = run_fold(FoldConfig(nodes=9, gif=False, quarter_limit=1.0, corner_tolerance=2.0), None, progress=False)
    tight = run_fold(FoldConfig(nodes=9, gif=False, quarter_limit=1e-3, corner_tolerance=2.0), None, progress=False)
    assert loose.metrics["success_checks"]["folded"] and not tight.metrics["success_checks"]["folded"]
    assert loose.metrics["fold_quality"] == tight.metrics["fold_quality"]
    mirror = loose.metrics["mirror_fold_quality"]
    assert tight.metrics["mirror_fold_quality"] == mirror and mirror["quarter_error"] > 0
    ratio = loose.metrics["fold_quality"]["quarter_error"] / mirror["quarter_error"]
    assert loose.metrics["success_checks"]["folded_as_the_mirror"] == (ratio <= 1.1)
    # the mirror baseline senses nothing: noise, seed and mode do not change it, so it is shared
    noisy = FoldConfig(nodes=9, gif=False, noise=0.004, seed=7, mode="qp", formulation="constrained")
    assert mirror_fold_quality(noisy) == {**mirror, "cached": True}
    fresh = mirror_fold_quality(noisy, use_cache=False)
    assert fresh["quarter_error"] == mirror["quarter_error"] and not fresh["cached"]
    # without the reference the check is left out, and said so by its absence
    alone = run_fold(FoldConfig(nodes=9, gif=False, mirror_reference=False), None, progress=False).metrics
    assert "folded_as_the_mirror" not in alone["success_checks"] and alone["mirror_fold_quality"] is None


def test_bad_fold_config_names_the_argument() -> None:
    with pytest.raises(dr_qp.InvalidInputError, match="nodes"):
        FoldConfig(nodes=10)
    with pytest.raises(dr_qp.InvalidInputError, match="noise"):
        FoldConfig(noise=-1.0)
    with pytest.raises(dr_qp.InvalidInputError, match="control_period"):
        FoldConfig(dt=0.004, control_period=0.01)
    with pytest.raises(dr_qp.InvalidInputError, match="mode"):
        FoldConfig.from_mode("qp-fancy")
    with pytest.raises(dr_qp.InvalidInputError, match="scenario"):
        FoldConfig(scenario="unfold")
    with pytest.raises(dr_qp.InvalidInputError, match="symmetry_limits"):
        FoldConfig(symmetry_limits={"fold": -1.0})
    with pytest.raises(dr_qp.InvalidInputError, match="quarter_limit"):
        FoldConfig(quarter_limit=0.0)


def test_scripted_user_is_smooth_and_speed_limited() -> None:
    script = UserScript(0.5, 1.0)
    phases = script.phases()
    assert [ph.name for ph in phases] == list(PHASE_NAMES)
    fold = phases[0].motions["B"]
    dt = 0.005
    ts = np.arange(0.0, phases[0].duration, dt)
    xs = np.array([fold.position(t) for t in ts])
    speed = np.linalg.norm(np.diff(xs, axis=0), axis=1) / dt
    assert speed.max() <= fold.peak_speed * 1.01
    assert fold.peak_speed <= script.speed < 0.2  # the autonomous grippers' limit: mirroring is possible
    accel = np.abs(np.diff(speed)) / dt
    assert accel.max() < 2.0  # no jumps: cosine ramps
    assert np.allclose(xs[0], [-0.25, 0.0, 0.5]) and np.linalg.norm(xs[-1] - [-0.25, 0.012, 1.0]) < 1e-6
    s = smooth_profile(1.0, 4.0, 0.5)
    assert s(0.0) == 0.0 and s(4.0) == pytest.approx(1.0) and s(2.0) == pytest.approx(0.5)


def test_interactive_mapping_is_a_pure_function_of_the_events() -> None:
    keys = {ord("2"): KEY_WAS_TRIGGERED, ord("a"): KEY_IS_DOWN, ord("g"): KEY_WAS_TRIGGERED}
    mouse = [(MOUSE_BUTTON_EVENT, 100.0, 200.0, 0, KEY_IS_DOWN), (MOUSE_MOVE_EVENT, 110.0, 190.0, 0, 0)]
    out = interactive_input(keys, mouse, dragging_from=None, dt=0.01, metres_per_pixel=0.001, angular_speed=1.0)
    assert out.select == 1 and out.toggle_grasp and not out.quit
    assert np.allclose(out.linear, [1.0, 0.0, 1.0])  # 10 px right and 10 px up in 0.01 s
    assert np.allclose(out.angular, [0.0, 0.0, 1.0])
    assert out.drag_position == (110.0, 190.0)
    released = interactive_input({}, [(MOUSE_BUTTON_EVENT, 110.0, 190.0, 0, 4)], dragging_from=(110.0, 190.0), dt=0.01)
    assert released.drag_position is None and np.allclose(released.linear, 0.0)
    assert interactive_input({27: KEY_WAS_TRIGGERED}, [], dragging_from=None, dt=0.01).quit


def test_command_line_keeps_the_folds_settings_and_adds_the_ablations() -> None:
    """``dr-qp fold`` runs the same configuration as ``FoldConfig()`` (an earlier version replaced
    the fold's k = 20 /m by the library's 14 whenever no ablation flag was given).
    """
    from dr_qp_cli import build_parser, fold_config_from_args

    plain = fold_config_from_args(build_parser().parse_args(["fold"]))
    assert plain == FoldConfig()
    ablated = fold_config_from_args(build_parser().parse_args(["fold", "--no-stretching", "--no-avoidance"]))
    assert ablated.controller == {
        **FoldConfig().controller,
        "stretching_avoidance": False,
        "collision_avoidance": False,
    }
    over = fold_config_from_args(build_parser().parse_args(["fold", "--scenario", "overstretch", "--robot", "still"]))
    assert over.scenario == "overstretch" and over.robot == "still"


def test_the_fold_runs_with_a_learning_model_and_names_it() -> None:
    metrics = run_fold(FoldConfig(nodes=9, gif=False, model="adaptive"), None, progress=False).metrics
    assert metrics["config"]["model"] == "adaptive" and metrics["error"] is None
    assert metrics["phase_symmetry"]["fold"]["end"] < 0.05
    with pytest.raises(dr_qp.InvalidInputError, match="model"):
        FoldConfig(model="rigid")
