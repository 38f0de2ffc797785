"""The coverage tasks (dr_qp_sim.scenarios.coverage): their parameters, geometry, a short real run and its outputs."""

from __future__ import annotations

import json

import numpy as np
import pytest
from dr_qp_sim.config import FoldConfig
from dr_qp_sim.experiment import run_fold
from dr_qp_sim.scenarios import REGISTRY, controller_defaults, load_scenario

import dr_qp

COVERAGE = ("rope-cylinder", "cloth-cylinder", "cloth-table")


def test_the_reference_parameters_are_each_scenarios_defaults():
    # smmap's task_specification_implementions.hpp: k 10 / 14, beta 200 / 1000, 15 / 12 / 2 s
    assert set(COVERAGE) <= set(REGISTRY)
    rope, cyl, table = (load_scenario(n) for n in COVERAGE)
    assert controller_defaults("rope-cylinder") == {
        "k_trans": 10.0,
        "k_rot": 10.0,
        "beta": 200.0,
        "stretching_threshold": 1.2,
    }
    assert FoldConfig(scenario="cloth-table").controller["k_trans"] == 14.0
    assert FoldConfig(scenario="cloth-cylinder").controller["beta"] == 1000.0
    assert FoldConfig().controller == {"k_trans": 20.0, "k_rot": 20.0}  # the fold keeps its own
    assert (rope.max_time, cyl.max_time, table.max_time) == (15.0, 12.0, 2.0)
    assert (rope.error_threshold, cyl.error_threshold, table.error_threshold) == (0.01, 0.002, 0.002)


def test_cover_points_lie_on_the_obstacles_surface():
    cfg = FoldConfig(scenario="cloth-table", nodes=7)
    table = load_scenario("cloth-table")
    spec = table.object_spec(cfg)
    (box,) = table.obstacles(cfg, spec)
    cover = table.cover_points(cfg, spec)
    top = box.position[2] + box.half_extents[2]
    np.testing.assert_allclose(cover[:, 2], top + spec.collision_margin)
    assert np.all(np.abs(cover[:, :2] - box.position[:2]) <= box.half_extents[:2] + 1e-12)
    cyl_scenario = load_scenario("cloth-cylinder")
    cfg = FoldConfig(scenario="cloth-cylinder", nodes=7)
    spec = cyl_scenario.object_spec(cfg)
    (cyl,) = cyl_scenario.obstacles(cfg, spec)
    cover = cyl_scenario.cover_points(cfg, spec)
    radial = np.hypot(cover[:, 1] - cyl.position[1], cover[:, 2] - cyl.position[2])  # the axis is along x
    np.testing.assert_allclose(radial, cyl.radius + spec.collision_margin)
    assert dr_qp.ObstacleSet([cyl]).obstacles[0].radius == cyl.radius


def test_the_ideal_placement_is_unstretched_and_better_than_the_start():
    for name in ("cloth-table", "cloth-cylinder"):
        cfg = FoldConfig(scenario=name, nodes=9)
        sc = load_scenario(name)
        spec = sc.object_spec(cfg)
        from dr_qp_sim.grid import grid_points, structural_pairs

        rest = grid_points(spec.n, spec.side, spec.top, spec.plane)
        ideal = sc.ideal_shape(cfg, spec, rest)
        pairs = structural_pairs(spec.n)
        # arc length is kept on the cylinder, so each pair's chord is at most its rest length
        ratio = np.linalg.norm(ideal[pairs[:, 1]] - ideal[pairs[:, 0]], axis=1) / spec.spacing
        assert ratio.max() <= 1.0 + 1e-9 and ratio.min() > 0.95, name
        task = sc.task(cfg, spec)
        assert task.error(ideal) < 0.5 * task.error(rest), name
        level = sc.success_level(cfg, spec, rest)
        assert level == pytest.approx(task.error(ideal) / len(task.cover_points) + sc.error_threshold)


def test_a_coverage_task_has_no_user_to_mirror():
    with pytest.raises(dr_qp.InvalidInputError, match="robot"):
        run_fold(FoldConfig(scenario="cloth-table", nodes=5, robot="mirror", gif=False), progress=False)


@pytest.fixture(scope="module")
def table_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("table")
    cfg = FoldConfig(scenario="cloth-table", nodes=7, gif=False)
    return run_fold(cfg, out, progress=False), out


def test_the_table_run_covers_and_reports(table_run):
    result, out = table_run
    m = json.loads((out / "metrics.json").read_text())
    assert m["scenario"] == "cloth-table" and m["task"] == "ClothTable"
    assert m["config"]["controller_config"]["k_trans"] == 14.0
    errors = np.array(m["task_error"])[:, 1]
    assert errors[0] > 3.0 * errors[-1]  # the cloth ends over the table, not 10 cm above it
    assert m["final_task_error"] == pytest.approx(result.metrics["final_task_error"])
    assert m["final_task_error_per_point"] == pytest.approx(m["final_task_error"] / m["cover_points"])
    assert set(m["success_checks"]) == {"completed", "stretch_within_limit", "no_collision", "covered"}
    assert m["success_checks"]["completed"] and m["phases"][0]["name"] == "task"
    assert m["sim_time_s"] == pytest.approx(2.0)
    assert m["min_obstacle_distance"] is not None and m["collisions"] == 0
    assert m["success_level"] > m["error_threshold"]
    for name in ("task.png", "task_error.png"):
        assert (out / name).stat().st_size > 10_000


def test_the_rope_is_held_by_its_ends_and_goes_down_onto_the_cylinder():
    from dr_qp_sim.engine import Session
    from dr_qp_sim.rope import rope_substeps

    cfg = FoldConfig(scenario="rope-cylinder", nodes=5)
    session = Session(cfg)
    try:
        scene = session.scene
        assert session.substeps == rope_substeps(session.spec, cfg.dt)
        assert len(scene.robot) == 2 and not scene.user and scene.plane is None
        held = [set(g.grasped_nodes.tolist()) for g in scene.robot]
        assert held == [set(scene.cloth.end_nodes["left"].tolist()), set(scene.cloth.end_nodes["right"].tolist())]
        first = scene.task.error(session.state.positions)
        for _ in range(60):
            session.tick()
        x = session.state.positions
        assert scene.task.error(x) < 0.5 * first  # 0.6 s: the middle is on the cylinder's top
        (cylinder,) = scene.obstacles
        middle = x[scene.cloth.sections[len(scene.cloth.sections) // 2]].mean(axis=0)
        assert abs(np.linalg.norm(middle[[0, 2]] - cylinder.position[[0, 2]]) - cylinder.radius) < 0.01
        assert session.frame()["scene"].sections is not None
    finally:
        session.close()


@pytest.mark.parametrize("choice", ["cone", "both"])
def test_the_stretching_cone_goes_on_the_constrained_controller(choice):
    from dr_qp_sim.engine import Session

    cfg = FoldConfig.from_mode("qp-constrained", scenario="rope-cylinder", nodes=5, stretching_limit=choice)
    session = Session(cfg)
    try:
        kinds = [type(lim).__name__ for lim in session.controller.limits]
        assert kinds.count("StretchingCone") == 1 and "CollisionLimit" in kinds
        assert (len(kinds) == 3) == (choice == "both")
        (cone,) = [lim for lim in session.controller.limits if isinstance(lim, dr_qp.StretchingCone)]
        assert cone.cos_threshold == 0.55 and cone.factor == 1.2  # smmap's rope
        for _ in range(20):
            session.tick()
    finally:
        session.close()
    with pytest.raises(dr_qp.InvalidInputError, match="stretching_limit"):
        FoldConfig(stretching_limit="pyramid")
