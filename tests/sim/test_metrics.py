"""dr_qp_sim.metrics: the fold's quality at the end, against cloths whose answer is known."""

from __future__ import annotations

import numpy as np
from dr_qp_sim.grid import grid_points, quarter_mates
from dr_qp_sim.metrics import fold_quality


def test_quarter_mates_are_the_four_reflections_in_rest_coordinates() -> None:
    n = 5
    rest = grid_points(n, side=0.4)
    mates = quarter_mates(n)
    centre = rest.mean(axis=0)
    for k in range(n * n):
        offsets = np.abs(rest[mates[k]] - centre)  # the four lie symmetric about the centre
        np.testing.assert_allclose(offsets, np.broadcast_to(offsets[0], offsets.shape), atol=1e-12)
    assert sorted(mates[0]) == [0, n - 1, n * (n - 1), n * n - 1]  # a corner's mates are the corners


def test_a_flat_cloth_is_far_from_folded_and_a_double_fold_is_perfect() -> None:
    n, side = 5, 0.4
    flat = grid_points(n, side=side)
    quality = fold_quality(flat, n, side, collision_margin=0.002)
    # each node's distance to the centre is |offset| in x and z: the mean over a 5 x 5 grid
    offsets = flat - flat.mean(axis=0)
    assert np.isclose(quality["quarter_error"], np.linalg.norm(offsets, axis=1).mean() / side)
    assert np.isclose(quality["corner_spread"], np.sqrt(2.0))
    assert quality["layers"] == 1 / 25  # only the centre node lies on its mates' centroid
    # folded twice: every node on top of its mates, layers 2 mm apart (within 1 cm)
    folded = np.abs(offsets) + flat.mean(axis=0)
    folded[:, 1] = 0.002 * np.arange(n * n) % 0.008
    quality = fold_quality(folded, n, side, collision_margin=0.002)
    assert quality["quarter_error"] < 0.01 and quality["layers"] == 1.0
    assert quality["corner_spread"] < 0.02


def test_phase_symmetry_reports_the_last_window_mean_and_swing() -> None:
    from dr_qp_sim.metrics import END_WINDOW, phase_symmetry

    t = np.arange(0.0, 1.0, 0.01)
    error = np.where(np.arange(len(t)) % 4 < 2, 0.002, 0.006)  # a 4-tick swing of 4 mm
    rows = [[float(a), float(b)] for a, b in zip(t, error, strict=True)]
    out = phase_symmetry(rows, [{"name": "hold", "start": 0.0, "end": 1.0}], side=0.5)["hold"]
    assert np.isclose(out["end_swing"], 0.004 / 0.5)
    assert np.isclose(out["end_mean"], 0.004 / 0.5)  # half the window high, half low
    assert END_WINDOW == 0.2 and out["end"] in (0.002 / 0.5, 0.006 / 0.5)
