"""The rotation options: paper QP equals pinv mode in each, with equation (2) acting."""

from __future__ import annotations

import numpy as np
import pytest

import dr_qp

from .conftest import random_instance

SOLVERS = dr_qp.available_solvers()
# paper-QP vs pinv twist tolerance per solver, m/s and rad/s (measured 3e-9 to 7e-8 on these instances)
TOL = {"osqp": 1e-6, "proxqp": 1e-6, "piqp": 1e-7, "clarabel": 1e-7, "daqp": 1e-7, "quadprog": 1e-7}


@pytest.mark.parametrize("rotation", ["full", "discard", "none"])
@pytest.mark.parametrize("solver", SOLVERS)
def test_paper_qp_equals_pinv_with_an_obstacle_in_every_rotation_mode(solver: str, rotation: str) -> None:
    acted = 0
    for seed in range(4):
        inst = random_instance(seed, obstacle=True)
        args = (inst.points, inst.poses, inst.velocity, inst.weights, inst.obstacles)
        ref = dr_qp.Controller(inst.rest, inst.nodes, mode="pinv", rotation=rotation).step(*args)
        cmd = dr_qp.Controller(inst.rest, inst.nodes, mode="qp", solver=solver, rotation=rotation).step(*args)
        np.testing.assert_allclose(cmd.twists, ref.twists, rtol=0, atol=TOL.get(solver, 1e-6))
        if rotation != "full":
            assert np.all(cmd.twists[:, 3:] == 0.0)
        acted += int(np.any(ref.gamma > 0))
        assert any(k.startswith("projection") for k in cmd.problems) == bool(np.any(ref.gamma > 0))
    assert acted > 0  # equation (2) was exercised
