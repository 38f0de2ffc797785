"""dr-qp sweep: the grid, results written as runs finish, resume, failures, local pool vs Ray.

The runs are tiny (7 nodes per side, 1 s phases: a second or two each).  Whether a fold succeeds
at that size is not the point: these tests check the machinery.
"""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from dr_qp_cli import build_parser, main
from dr_qp_sim.sweep import (
    RESULT_FIELDS,
    Grid,
    RayNotAvailableError,
    SweepError,
    format_table,
    grid_from_settings,
    read_results,
    rebuild_results,
    run_sweep,
    settings_from_args,
    wilson_interval,
)
from dr_qp_sim.sweep.backends import make_backend

TINY = {
    "modes": ("pinv", "qp-constrained"),
    "noise": (0.0, 0.005),
    "obstacle": (True,),
    "nodes": (7,),
    "seeds": 2,
    "phase_time": 1.0,
}
TINY_ARGS = [
    "sweep",
    "--modes", "pinv,qp-constrained",
    "--noise", "0,0.005",
    "--obstacle", "on",
    "--nodes", "7",
    "--seeds", "2",
    "--phase-time", "1.0",
    "--workers", "2",
    "--quiet",
]  # fmt: skip
#: Metrics that are wall-clock measurements, not results: they differ from run to run.
TIMING_KEYS = {"controller_tick_ms", "sim_step_ms", "wall_time_s"}
PNG = b"\x89PNG"


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


def _numbers(value: Any, path: str = "") -> dict[str, float]:
    """Every numeric leaf of a metrics dict, by its path, timings left out."""
    out: dict[str, float] = {}
    if isinstance(value, dict):
        for k, v in value.items():
            if k not in TIMING_KEYS:
                out.update(_numbers(v, f"{path}/{k}"))
    elif isinstance(value, list):
        for i, v in enumerate(value):
            out.update(_numbers(v, f"{path}[{i}]"))
    elif isinstance(value, (int, float)) and not isinstance(value, bool):
        out[path] = float(value)
    return out


def _metrics(out: Path, run_id: str) -> dict[str, Any]:
    return json.loads((out / "runs" / run_id / "metrics.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="module")
def local_sweep(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str, float]:
    """The tiny grid through the command line on the local backend (2 workers): folder, stdout, s."""
    out = tmp_path_factory.mktemp("sweep") / "local"
    stdout = io.StringIO()
    t0 = time.perf_counter()
    with contextlib.redirect_stdout(stdout):
        code = main([*TINY_ARGS, "--out", str(out)])
    assert code == 0
    return out, stdout.getvalue(), time.perf_counter() - t0


# --------------------------------------------------------------------------- fast unit tests


def test_wilson_interval_matches_known_values() -> None:
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.2775, abs=1e-4)
    assert wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    assert wilson_interval(10, 10) == pytest.approx((0.7225, 1.0), abs=1e-4)
    assert wilson_interval(0, 0) is None


def test_grid_runs_pinv_once_per_cell_with_stable_distinct_ids() -> None:
    grid = Grid(modes=("pinv", "qp-paper"), solvers=("osqp", "daqp"), noise=(0.0, 0.001), nodes=(7,), seeds=3)
    cells = grid.cells()
    assert [(c.mode, c.solver) for c in cells if c.noise == 0.0] == [
        ("pinv", None),
        ("qp-paper", "osqp"),
        ("qp-paper", "daqp"),
    ]
    runs = grid.runs()
    assert len(runs) == 3 * 1 + 3 * 3  # the cells without noise are deterministic: one run each
    assert {r.seed for r in runs if r.cell.noise == 0.0} == {0}
    ids = [r.run_id for r in runs]
    assert len(set(ids)) == len(ids)
    assert ids == [r.run_id for r in Grid(**{**grid.to_dict(), "gif": True}).runs()]  # gif: output only
    assert all(r.config.seed == r.seed and r.config.nodes == 7 for r in runs)
    assert {r.seed for r in runs} == {0, 1, 2}
    assert all(r.config.solver is None for r in runs if r.cell.mode == "pinv")
    other = Grid(modes=("pinv",), noise=(0.0,), nodes=(7,), seeds=1, phase_time=2.0).runs()[0].run_id
    assert other not in ids and other.startswith("pinv-nosolver-noise0-obs0-n7-s0-")
    # reporting seeds that were not used for tuning: seed_start shifts every seed
    held_out = Grid(modes=("pinv",), noise=(0.0, 0.001), nodes=(7,), seeds=3, seed_start=100).runs()
    assert [r.seed for r in held_out] == [100, 100, 101, 102]


def test_grid_file_with_command_line_overrides(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    grid_file = tmp_path / "grid.toml"
    grid_file.write_text(
        'modes = ["pinv", "qp-paper"]\nsolvers = "osqp,daqp"\nnoise = [0.0, 0.00125]\nobstacle = ["off", "on"]\n'
        'nodes = 7\nseeds = 4\nphase_time = 1.0\nout = "from-file"\n[fold]\nside = 0.4\n',
        encoding="utf-8",
    )
    args = build_parser().parse_args(["sweep", "--grid", str(grid_file), "--noise", "0.005", "--seeds", "2"])
    settings = settings_from_args(args)
    grid = grid_from_settings(settings)
    assert grid.modes == ("pinv", "qp-paper") and grid.solvers == ("osqp", "daqp")
    assert grid.noise == (0.005,) and grid.seeds == 2  # the command line wins
    assert grid.obstacle == (False, True) and grid.nodes == (7,) and grid.phase_time == 1.0
    assert settings["out"] == "from-file" and grid.runs()[0].config.side == 0.4
    assert grid.gif is False  # no GIFs in sweeps unless asked

    out = tmp_path / "dry"
    assert main(["sweep", "--grid", str(grid_file), "--out", str(out), "--dry-run"]) == 0
    assert "30 runs in 12 cells, 0 done" in capsys.readouterr().out  # 6 cells without noise run once
    assert not (out / "results.csv").exists()

    bad = tmp_path / "bad.toml"
    bad.write_text("modes = ['pinv']\nnoise_levels = [0.1]\n", encoding="utf-8")
    assert main(["sweep", "--grid", str(bad), "--dry-run"]) == 2
    assert "unknown keys noise_levels" in capsys.readouterr().err
    for wrong in (["--modes", "pinv,qp"], ["--nodes", "8"], ["--obstacle", "maybe"], ["--seeds", "0"]):
        assert main(["sweep", *wrong, "--dry-run"]) == 2, wrong
    with pytest.raises(SweepError, match="the grid sets them"):
        Grid(fold={"noise": 0.1})


def test_missing_ray_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now fails
    with pytest.raises(RayNotAvailableError, match=r"pip install 'dr_qp\[ray\]'"):
        make_backend("ray", 2)


# --------------------------------------------------------------------------- sweeps


def test_local_sweep_writes_results_summary_and_plots(local_sweep: tuple[Path, str, float]) -> None:
    out, stdout, _ = local_sweep
    grid = Grid(**TINY)
    ids = [r.run_id for r in grid.runs()]
    rows = _rows(out / "results.csv")
    assert list(rows[0]) == list(RESULT_FIELDS)
    assert sorted(r["run_id"] for r in rows) == sorted(ids)
    assert all(r["status"] in ("ok", "failed") for r in rows)
    for row in rows:
        folder = out / "runs" / row["run_id"]
        assert (folder / "metrics.json").exists() and (folder / "fold.png").exists()
        assert not (folder / "fold.gif").exists()  # --no-gif is the default in sweeps
        if row["status"] == "ok":
            m = _metrics(out, row["run_id"])
            assert float(row["final_symmetry_error_fraction"]) == m["phase_symmetry"]["to_plane"]["end_mean"]
            assert float(row["quarter_error"]) == m["fold_quality"]["quarter_error"]
            assert float(row["mirror_quarter_error"]) == m["mirror_fold_quality"]["quarter_error"]
            assert row["folded"] == ("true" if m["success_checks"]["folded"] else "false")
            assert row["success"] == ("true" if m["success"] else "false")
    # results.csv made again from the run folders (a sweep of an older version) is the same
    before = read_results(out / "results.csv")
    assert rebuild_results(grid.runs(), out) == len(before)
    assert read_results(out / "results.csv") == before

    summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    assert summary["runs"] == summary["planned"] == 6 and len(summary["cells"]) == 4
    for cell in summary["cells"]:
        assert cell["runs"] == (1 if cell["deterministic"] else 2) and cell["nodes"] == 7 and cell["obstacle"] is True
        assert cell["successes"] + cell["failures"] <= 2
        lo, hi = cell["success_ci95"]
        assert 0.0 <= lo <= cell["success_rate"] <= hi <= 1.0
        if cell["completed"]:
            for key in ("final_symmetry_error_pct", "phase1_symmetry_error_pct", "regrasp1_symmetry_error_pct"):
                q = cell[key]
                assert q["q1"] <= q["median"] <= q["q3"] and q["median"] > 0.01, key  # percent, not a fraction
            assert cell["max_stretch_ratio"] > 1.0 and cell["min_obstacle_distance_m"] is not None
            assert cell["controller_tick_ms_median"] > 0
    assert (out / "summary.md").read_text(encoding="utf-8").count("| qp-constrained | osqp |") == 2
    for name in ("success_vs_noise.png", "symmetry_error.png"):
        assert (out / name).read_bytes()[:4] == PNG
    assert "success [95% CI]" in stdout and "to-plane end % [IQR]" in stdout and "qp-constrained" in stdout


def test_ray_backend_gives_the_same_results(local_sweep: tuple[Path, str, float], tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    local, _, _ = local_sweep
    # a coverage task too (no user, its own columns), run on both backends
    tasks = Grid(scenarios=("cloth-table",), modes=("pinv",), models=("dr", "bandit-ucb1"), nodes=(5,), seeds=1)
    tasks_local = run_sweep(tasks, tmp_path / "tasks_local", progress=False)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        # seed 0 of every cell: a subset of the local sweep (a run's id does not depend on the grid)
        result = run_sweep(Grid(**{**TINY, "seeds": 1}), tmp_path / "ray", backend="ray", progress=False)
        tasks_ray = run_sweep(tasks, tmp_path / "tasks_ray", backend="ray", progress=False)
    finally:
        ray.shutdown()
    assert sorted(tasks_local.executed) == sorted(tasks_ray.executed) and len(tasks_ray.executed) == 2
    rows = read_results(tmp_path / "tasks_local" / "results.csv")
    assert {r["scenario"] for r in rows.values()} == {"cloth-table"}
    assert all(r["final_task_error_per_point"] and r["status"] == "ok" for r in rows.values())
    for run_id in tasks_ray.executed:
        a, b = _numbers(_metrics(tmp_path / "tasks_local", run_id)), _numbers(_metrics(tmp_path / "tasks_ray", run_id))
        assert a == b and "/final_task_error" in a, run_id
    assert not result.interrupted and not result.skipped
    local_rows, ray_rows = read_results(local / "results.csv"), read_results(tmp_path / "ray" / "results.csv")
    assert set(ray_rows) == set(result.executed) and len(ray_rows) == 4 and set(ray_rows) <= set(local_rows)
    for run_id in result.executed:
        assert ray_rows[run_id]["status"] == local_rows[run_id]["status"], run_id
        a, b = _numbers(_metrics(local, run_id)), _numbers(_metrics(tmp_path / "ray", run_id))
        assert a.keys() == b.keys() and len(a) > 50, run_id
        assert a == b, (run_id, {k: (a[k], b[k]) for k in a if a[k] != b[k]})


def test_interrupted_sweep_resumes_only_the_missing_runs(local_sweep: tuple[Path, str, float], tmp_path: Path) -> None:
    out = tmp_path / "resume"
    shutil.copytree(local_sweep[0], out)
    rows = _rows(out / "results.csv")
    lost_row, lost_all = rows[2]["run_id"], rows[5]["run_id"]
    # lost_row: its folder was written but the sweep died while appending its row (half a row);
    # lost_all: killed before it finished (no row, no folder).
    text = (out / "results.csv").read_text(encoding="utf-8").splitlines(keepends=True)
    kept = [line for line in text if not line.startswith((lost_row, lost_all))]
    partial = next(line for line in text if line.startswith(lost_row))[:40]
    (out / "results.csv").write_text("".join(kept) + partial, encoding="utf-8")
    shutil.rmtree(out / "runs" / lost_all)
    before = {
        r["run_id"]: (out / "runs" / r["run_id"] / "metrics.json").stat().st_mtime_ns
        for r in rows
        if r["run_id"] not in (lost_row, lost_all)
    }

    result = run_sweep(Grid(**TINY), out, workers=2, progress=False)
    assert sorted(result.executed) == sorted([lost_row, lost_all])
    assert sorted(result.skipped) == sorted(before)
    for run_id, mtime in before.items():  # finished runs were not redone
        assert (out / "runs" / run_id / "metrics.json").stat().st_mtime_ns == mtime
    assert (out / "runs" / lost_all / "metrics.json").exists()
    done = read_results(out / "results.csv")
    assert set(done) == {r.run_id for r in Grid(**TINY).runs()}
    assert result.summary["runs"] == 6
    a, b = _numbers(_metrics(local_sweep[0], lost_all)), _numbers(_metrics(out, lost_all))
    assert a == b  # a rerun reproduces the lost run

    again = run_sweep(Grid(**TINY), out, workers=2, progress=False)  # nothing left to do: no pool started
    assert again.executed == [] and len(again.skipped) == 6


def test_a_run_that_raises_is_recorded_as_failed(tmp_path: Path) -> None:
    grid = Grid(modes=("qp-paper",), solvers=("no-such-solver",), nodes=(7,), seeds=1, phase_time=1.0)
    result = run_sweep(grid, tmp_path / "fail", workers=1, progress=False)
    (qp,) = read_results(tmp_path / "fail" / "results.csv").values()
    assert qp["status"] == "failed" and qp["success"] == "false"
    assert qp["error"].startswith("SolverNotAvailableError") and "no-such-solver" in qp["error"]
    assert result.failed == result.executed == [qp["run_id"]]
    folder = tmp_path / "fail" / "runs" / qp["run_id"]
    assert "Traceback" in (folder / "error.txt").read_text(encoding="utf-8")
    assert json.loads((folder / "metrics.json").read_text(encoding="utf-8"))["error"].startswith("SolverNotAvail")
    (cell,) = result.summary["cells"]
    assert cell["failures"] == 1 and cell["success_rate"] == 0.0 and "no-such-solver" in cell["failure_errors"][0]

    assert run_sweep(grid, tmp_path / "fail", workers=1, progress=False).executed == []  # failed counts as done
    retry = run_sweep(grid, tmp_path / "fail", workers=1, progress=False, retry_failed=True)
    assert retry.executed == [qp["run_id"]]
    assert len(_rows(tmp_path / "fail" / "results.csv")) == 2  # appended; the later row is the one read
    assert len(read_results(tmp_path / "fail" / "results.csv")) == 1


def fake_fold(config: Any, out: Path) -> dict[str, Any]:
    """Test runner (imported by the worker processes): seed 1 kills its worker process, seed 2
    raises, the others return made-up metrics at once.
    """
    if config.seed == 1:
        os._exit(3)
    if config.seed == 2:
        raise RuntimeError("injected failure")
    end = 0.01 * (config.seed + 1)
    metrics = {"success": True, "phase_symmetry": {"to_plane": {"end_mean": end}}, "seed": config.seed}
    (out / "metrics.json").write_text(json.dumps(metrics), encoding="utf-8")
    return metrics


def test_a_dying_worker_or_a_raising_run_does_not_stop_the_sweep(tmp_path: Path) -> None:
    grid = Grid(modes=("pinv",), noise=(0.001,), nodes=(7,), seeds=5)
    result = run_sweep(grid, tmp_path / "die", workers=2, progress=False, runner=f"{__name__}:fake_fold")
    rows = {int(r["seed"]): r for r in read_results(tmp_path / "die" / "results.csv").values()}
    assert sorted(rows) == [0, 1, 2, 3, 4]
    assert rows[1]["status"] == "failed" and "worker process died" in rows[1]["error"]
    assert "exit code 3" in rows[1]["error"]
    assert rows[2]["status"] == "failed" and rows[2]["error"] == "RuntimeError: injected failure"
    for seed in (0, 3, 4):
        assert rows[seed]["status"] == "ok" and rows[seed]["success"] == "true"
        assert float(rows[seed]["final_symmetry_error_fraction"]) == pytest.approx(0.01 * (seed + 1))
    assert sorted(result.failed) == sorted([rows[1]["run_id"], rows[2]["run_id"]])
    (cell,) = result.summary["cells"]
    assert cell["runs"] == 5 and cell["successes"] == 3 and cell["failures"] == 2
    assert cell["final_symmetry_error_pct"]["median"] == pytest.approx(4.0)
    assert not (tmp_path / "die" / ".scratch").exists()  # the dead worker's temporary folder is removed


def test_models_and_controller_parameters_are_axes_of_the_grid(tmp_path: Path) -> None:
    grid = grid_from_settings(
        {"modes": "pinv", "models": "dr,bandit", "set": ["k_trans=10,20"], "nodes": 7, "seeds": 1}
    )
    cells = grid.cells()
    assert [(c.model, c.params) for c in cells] == [
        ("dr", (("k_trans", 10.0),)),
        ("dr", (("k_trans", 20.0),)),
        ("bandit", (("k_trans", 10.0),)),
        ("bandit", (("k_trans", 20.0),)),
    ]
    configs = [grid.config(c, 0) for c in cells]
    assert [c.model for c in configs] == ["dr", "dr", "bandit", "bandit"]
    assert [c.controller["k_trans"] for c in configs] == [10.0, 20.0, 10.0, 20.0]
    assert all(c.controller["k_rot"] == 20.0 for c in configs)  # the fold's own setting stays
    assert len({r.run_id for r in grid.runs()}) == 4 and "-bandit-" in grid.runs()[-1].run_id
    assert cells[3].series == "pinv bandit k_trans=20"
    with pytest.raises(SweepError, match="unknown ControllerConfig parameters"):
        grid_from_settings({"set": {"k_tran": [1.0]}})
    with pytest.raises(SweepError, match="models"):
        grid_from_settings({"models": "rigid"})


def test_a_sweep_over_models_records_the_model_and_parameters(tmp_path: Path) -> None:
    grid = Grid(
        modes=("pinv",), models=("dr", "adaptive"), set={"k_trans": (14.0,)}, nodes=(7,), seeds=1, phase_time=1.0
    )
    result = run_sweep(grid, tmp_path / "models", workers=2, progress=False)
    rows = _rows(tmp_path / "models" / "results.csv")
    assert sorted(r["model"] for r in rows) == ["adaptive", "dr"] and all(r["params"] == "k_trans=14.0" for r in rows)
    assert [c["model"] for c in result.summary["cells"]] == ["dr", "adaptive"]
    table = format_table(result.summary)
    assert "adaptive k_trans=14" in table


def test_a_bandit_cell_without_noise_runs_every_seed_with_its_own_draws() -> None:
    grid = grid_from_settings({"modes": "pinv", "models": "dr,bandit", "noise": "0", "nodes": 7, "seeds": 3})
    runs = grid.runs()
    assert [(r.cell.model, r.seed) for r in runs] == [("dr", 0), ("bandit", 0), ("bandit", 1), ("bandit", 2)]
    assert [c.deterministic for c in grid.cells()] == [True, False]
    assert len({r.run_id for r in runs}) == 4


def _blas_threads_in_worker(_: int) -> dict[str, int]:
    from dr_qp_sim.blas import blas_threads

    return blas_threads()


def test_a_local_worker_runs_its_blas_on_one_thread():
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from dr_qp_sim.sweep.worker import init_worker

    with ProcessPoolExecutor(1, mp_context=mp.get_context("spawn"), initializer=init_worker, initargs=(False,)) as ex:
        (threads,) = list(ex.map(_blas_threads_in_worker, [0]))
    assert threads and set(threads.values()) == {1}
