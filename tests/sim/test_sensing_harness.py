"""The harness's camera faults: the Sensor, FoldConfig.sensing, metrics.json, the CLI and sweeps."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
from dr_qp_cli.main import add_sensing_arguments, sensing_from_args
from dr_qp_sim.experiment import FoldConfig, run_fold
from dr_qp_sim.sensing import SensingConfig, Sensor
from dr_qp_sim.sweep.grid import Grid

import dr_qp


def _sensor(**faults):
    return Sensor(SensingConfig(**faults), 0.001, np.random.default_rng(0), 7)


def test_no_fault_gives_the_noise_of_before() -> None:
    x = np.zeros((50, 3))
    plain = dr_qp.add_sensing_noise(x, 0.001, np.random.default_rng(0))
    np.testing.assert_array_equal(_sensor().read(x), plain)
    np.testing.assert_array_equal(_sensor(undeclared=True).read(x), plain)
    # a fault draws from its own generator: the noise is the same
    out = _sensor(dropout=0.5).read(x)
    seen = ~np.isnan(out[:, 0])
    np.testing.assert_array_equal(out[seen], plain[seen])


def test_faults_do_what_they_say() -> None:
    x = np.zeros((4000, 3))
    jumps = np.linalg.norm(_sensor(outliers=0.01).read(x), axis=1)
    assert 20 <= np.count_nonzero(jumps > 0.05) <= 60  # 1 % of 4000, each 10 cm away
    assert np.allclose(jumps[jumps > 0.05], 0.1, atol=0.01)
    lost = np.isnan(_sensor(dropout=0.1).read(x)[:, 0])
    assert 300 <= lost.sum() <= 500
    late = _sensor(latency=2)
    frames = [late.read(x + k) for k in range(5)]
    assert np.allclose(frames[4], x + 2, atol=0.01)  # the frame of two ticks before
    stale = _sensor(stale=0.3)
    outs = [stale.read(x + k) for k in range(200)]
    repeats = sum(np.array_equal(a, b) for a, b in zip(outs, outs[1:]))
    assert 40 <= repeats <= 80


@pytest.mark.parametrize(
    "faults, named",
    [({"outliers": 1.5}, "outliers"), ({"latency": -1}, "latency"), ({"occlusion": "lidar"}, "occlusion")],
)
def test_bad_faults_are_refused(faults, named) -> None:
    with pytest.raises(dr_qp.InvalidInputError, match=named):
        FoldConfig(sensing=faults)


def test_a_faulty_fold_records_its_sensing_block() -> None:
    cfg = FoldConfig(
        nodes=7,
        noise=0.00125,
        gif=False,
        phase_time=0.5,
        sensing={"undeclared": True, "dropout": 0.1, "outliers": 0.01},
    )
    m = run_fold(cfg, None, progress=False).metrics
    s = m["sensing"]
    assert s["undeclared"] and s["declared_noise"] == 0.0 and s["dropout"] == 0.1
    assert s["counts"]["dropped"] > 0 and s["counts"]["outliers"] > 0
    assert s["rejected_points"] > 0  # the library gated the flying pixels
    assert s["noise_estimate"]["median"] == pytest.approx(0.00125, rel=0.25)


def test_the_fold_options_make_the_sensing_config() -> None:
    parser = argparse.ArgumentParser()
    add_sensing_arguments(parser)
    args = parser.parse_args(["--undeclared-noise", "--outliers", "0.01", "--occlusion", "camera", "--latency", "3"])
    assert SensingConfig.from_any(sensing_from_args(args)) == SensingConfig(
        undeclared=True, outliers=0.01, occlusion="camera", latency=3
    )
    assert sensing_from_args(parser.parse_args([])) == {}


def test_each_fault_is_a_sweep_axis() -> None:
    grid = Grid(modes=("pinv",), nodes=(7,), seeds=3, sensing={"outliers": (0.0, 0.01), "latency": (0, 3)})
    cells = grid.cells()
    assert len(cells) == 4
    assert {c.variant for c in cells} == {"", "outliers=0.01", "latency=3", "outliers=0.01 latency=3"}
    # without noise a latency cell runs once, an outlier cell once per seed
    runs = grid.runs()
    assert sum(r.cell.variant == "latency=3" for r in runs) == 1
    assert sum(r.cell.variant == "outliers=0.01" for r in runs) == 3
    cfg = grid.config(cells[-1], 0)
    assert cfg.sensing == SensingConfig(outliers=0.01, latency=3)
