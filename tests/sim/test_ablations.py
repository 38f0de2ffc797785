"""The paper's two claims, each shown by an ablation on a small cloth (the docs' folding page has
the table at 25 x 25 in every mode).

* Stretching: the user pulls its side 30 % of the side away from the plane.  Without the
  stretching term and rows, symmetry sends the autonomous grippers the other way and the cloth
  stretches far beyond the allowed 1.2; with the defaults the grippers give way.
* Collision: an obstacle stands on the autonomous grippers' way to the plane.  With gamma forced
  to 0 and no collision rows the gripper runs into it; with the defaults it keeps its distance
  (at least d_min / 2 in pinv mode, d_min in the constrained QP).
"""

from __future__ import annotations

import numpy as np
import pytest
from dr_qp_sim.experiment import FoldConfig, run_fold

from dr_qp.objective import Stretching

D_MIN = 0.005  # ControllerConfig.min_distance, m


def _run(**kwargs):  # type: ignore[no-untyped-def]
    return run_fold(FoldConfig(gif=False, **kwargs), None, progress=False).metrics


@pytest.mark.parametrize("mode", ["pinv", "qp-constrained"])
def test_stretching_avoidance_keeps_the_cloth_within_the_allowed_stretch(mode: str) -> None:
    cfg = FoldConfig.from_mode(mode, nodes=11, scenario="overstretch").__dict__
    on = _run(**{k: v for k, v in cfg.items() if k != "gif"})
    off = _run(**{**{k: v for k, v in cfg.items() if k != "gif"}, "controller": {"stretching_avoidance": False}})
    assert off["max_stretch_ratio"] > 1.2 + 0.2  # symmetry alone tears the cloth apart
    assert on["max_stretch_ratio"] <= 1.2 and on["success"]
    assert on["stretched_ticks"] > 0 and off["stretched_ticks"] == 0
    assert not off["stretching_avoidance"] and on["stretching_avoidance"]
    # giving way costs symmetry: the autonomous side does not follow the mirror image
    assert on["phase_symmetry"]["hold"]["end"] > 10 * off["phase_symmetry"]["hold"]["end"]


@pytest.mark.parametrize("mode, clearance", [("pinv", D_MIN / 2), ("qp-constrained", D_MIN)])
def test_collision_avoidance_keeps_the_grippers_off_the_obstacle(mode: str, clearance: float) -> None:
    cfg = {k: v for k, v in FoldConfig.from_mode(mode, nodes=15, obstacle=True).__dict__.items() if k != "gif"}
    on = _run(**cfg)
    off = _run(**{**cfg, "controller": {"collision_avoidance": False}})
    assert off["min_obstacle_distance"] < 0  # it runs into the obstacle
    assert off["max_gamma"] == 0.0 and not off["collision_avoidance"]
    assert on["min_obstacle_distance"] >= clearance, on["min_obstacle_distance"]
    if mode == "pinv":
        assert on["max_gamma"] > 0.1  # equation (2) did the work (gamma 0.49 at its closest, measured)


def _hold_sideways_speed(mode: str) -> float:
    """Largest out-of-plane (y) speed of the autonomous grippers in the over-stretch hold, m/s (13 x 13)."""
    speeds: list[float] = []

    def hook(t, sensed, robot, twists, controller):  # type: ignore[no-untyped-def]
        if t > 3.2:  # the hold phase starts at 3 s; 0.2 s to settle
            speeds.append(float(abs(twists[:, 1]).max()))
        return twists

    cfg = FoldConfig.from_mode(mode, nodes=13, scenario="overstretch", gif=False)
    run_fold(cfg, None, progress=False, hook=hook)
    return max(speeds)


@pytest.mark.parametrize("mode", ["pinv", "qp-constrained"])
def test_the_over_stretch_hold_has_no_sideways_limit_cycle(mode: str, monkeypatch: pytest.MonkeyPatch) -> None:
    # the task pulls the taut cloth towards an unreachable mirror; the stretching rows' curvature
    # keeps that tension from swinging the grippers across the pairs' line every tick
    assert _hold_sideways_speed(mode) < 0.01  # measured 0.000 m/s

    def flat(self, tick, sep, excess_rates, length):  # type: ignore[no-untyped-def]
        return np.zeros((6 * tick.n_grippers, 6 * tick.n_grippers))

    monkeypatch.setattr(Stretching, "curvature", flat)  # without it: +-0.2 m/s, the speed limit, every tick
    assert _hold_sideways_speed(mode) > 0.1
