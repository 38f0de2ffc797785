"""The models' one-step prediction study on a small fold."""

from __future__ import annotations

import numpy as np
from dr_qp_sim.experiment import FoldConfig
from dr_qp_sim.prediction import plot_tracking, track_models, tracking_table

import dr_qp


def test_every_tracked_model_is_scored_on_the_same_ticks(tmp_path):
    models = {
        "dr": dr_qp.DiminishingRigidity(20, 20),
        "frozen": dr_qp.AdaptiveJacobian(1e-12, 20, 20),
        "broyden": dr_qp.AdaptiveJacobian(1.0, 20, 20),
    }
    study = track_models(FoldConfig(nodes=7, gif=False), models)
    dr, frozen, broyden = (study["models"][k] for k in ("dr", "frozen", "broyden"))
    assert len(dr["t"]) > 50 and dr["t"] == frozen["t"] == broyden["t"]
    # the tracked ticks follow one another at the control period (no pause is scored)
    assert np.allclose(np.diff(dr["t"])[np.diff(dr["t"]) < 0.015], 0.01)
    # on the first scored tick the frozen Jacobian is the diminishing-rigidity one at the same points
    assert abs(dr["error"][0] - frozen["error"][0]) < 1e-9
    assert dr["scale"][0] is None and np.allclose(frozen["scale"][-1], 1.0, atol=1e-6)
    assert broyden["scale"][-1] != [1.0, 1.0]  # a full Broyden step moves the columns
    assert np.isfinite(dr["error"]).sum() > 50
    table = tracking_table(study)
    assert table.count("\n") == 1 + len(models) and "| dr |" in table and "fold" in table.splitlines()[0]
    plot_tracking(study, tmp_path / "p.png")
    assert (tmp_path / "p.png").stat().st_size > 10_000
