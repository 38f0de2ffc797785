"""The model probe: replayed folds with a single extra twist, against the model's prediction."""

from __future__ import annotations

import math

import numpy as np
from dr_qp_sim.experiment import FoldConfig, StopRun, run_fold
from dr_qp_sim.probe import probe_model


def test_a_stopped_run_is_recorded_as_stopped_not_failed() -> None:
    def hook(t, sensed, robot, twists, ctrl):  # type: ignore[no-untyped-def]
        if t >= 0.2:
            raise StopRun
        return twists

    result = run_fold(FoldConfig(nodes=9, gif=False), None, progress=False, hook=hook)
    m = result.metrics
    assert m["stopped"] and m["error"] is None and not m["success"]
    assert m["sim_time_s"] < 0.25 and result.positions.shape == (81, 3)


def test_probe_gains_separate_translation_from_rotation() -> None:
    """Hanging cloth, top-right gripper: the cloth follows a translation of its grasp much more
    than the rigid-body rotation columns predict for a rotation about an in-plane axis.
    """
    result = probe_model(FoldConfig(nodes=11), times=(0.3,), duration=0.05, grippers=(0,), axes=("vx", "vz", "wx"))
    gains = result.gains[0.3][0]
    assert all(math.isfinite(v) for v in gains.values())
    assert gains["vz"] > 0.3 and gains["vx"] > 0.3
    assert abs(gains["wx"]) < 0.5 * min(gains["vx"], gains["vz"])
    assert result.predicted_mm[0.3][0]["vz"] > 0.01  # the probe moved something
    summary = result.summary()
    assert np.isclose(summary["translation in-plane"], np.median([gains["vx"], gains["vz"]]))
