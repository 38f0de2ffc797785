"""Closed loop without a simulator: a synthetic cloth driven by a "true" diminishing-rigidity model.

An 8 x 8 cloth hangs in the x-z plane, symmetric about x = 0.  Two "user" grippers hold the x < 0
corners, two autonomous grippers the x > 0 corners.  The cloth's points move by a diminishing-
rigidity model with other constants than the controller's (k_trans = 8, k_rot = 20 /m, against
the controller's default 14): ``points += dt * J_true q`` for all four grippers' twists.  The user
side follows a scripted motion and is then held; the controller sees only the points, gets its
targets and weights from dr_qp.SymmetryTask, and must restore the symmetry.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import dr_qp

from .conftest import SPACING, make_grid

ROWS = COLS = 8
REST = make_grid(ROWS, COLS, plane="xz") - [0.5 * (COLS - 1) * SPACING, 0.0, 0.0]
USER_NODES = [[0], [(ROWS - 1) * COLS]]  # column 0, x < 0
ROBOT_NODES = [[COLS - 1], [ROWS * COLS - 1]]  # column 7, x > 0
TRUE_DISTANCES = dr_qp.rest_distances(REST, USER_NODES + ROBOT_NODES)
PLANE = dr_qp.SymmetryPlane(point=[0.0, 0.0, 0.0], normal=[1.0, 0.0, 0.0])
DT = 0.02  # s, 50 Hz
GAIN = 10.0  # 1/s: corrects an error in about five ticks


def _two_phase(t):
    """3 cm out of the cloth's plane, then 1 cm towards the symmetry plane and 0.5 cm down."""
    if t < 0.5:
        return np.array([0.0, 0.06, 0.0])
    if t < 1.0:
        return np.array([0.02, 0.0, -0.01])
    return np.zeros(3)


def _fold(t):
    """Towards the plane and out of the cloth's plane at once (3 cm, 5 cm)."""
    return np.array([0.03, 0.05, 0.0]) if t < 1.0 else np.zeros(3)


MOTIONS = {"two-phase": _two_phase, "fold": _fold}


def _run(motion, mode, formulation, duration=3.0, **params):
    task = dr_qp.SymmetryTask(REST, PLANE, gain=GAIN)
    solver = "osqp" if mode == "qp" else None
    ctrl = dr_qp.Controller(REST, ROBOT_NODES, mode=mode, solver=solver, formulation=formulation, **params)
    points = REST.copy()
    origins = np.array([REST[a[0]] for a in USER_NODES + ROBOT_NODES])
    rotations = [Rotation.identity()] * 4
    errors, stretch, speeds = [], [], []
    for tick in range(int(round(duration / DT))):
        velocity, weights = task.command(points)
        poses = np.array([[*origins[g], *rotations[g].as_quat()] for g in (2, 3)])
        cmd = ctrl.step(points, poses, velocity, weights)
        q = np.zeros((4, 6))
        q[0, :3] = q[1, :3] = motion(tick * DT)
        q[2:] = cmd.twists
        jac_true = dr_qp.diminishing_rigidity_jacobian(points, origins, TRUE_DISTANCES, 8.0, 20.0)
        points = points + DT * (jac_true @ q.ravel()).reshape(-1, 3)
        origins = origins + DT * q[:, :3]
        rotations = [Rotation.from_rotvec(DT * q[g, 3:]) * rotations[g] for g in range(4)]
        errors.append(task.error(points))
        stretch.append(cmd.max_stretch_ratio)
        speeds.append(np.linalg.norm(cmd.twists[:, :3], axis=1).max())
    return np.array(errors), np.array(stretch), np.array(speeds), origins


LOOPS = [("pinv", "paper"), ("qp", "paper"), ("qp", "constrained")]
LOOP_IDS = ["pinv", "qp-paper-osqp", "qp-constrained-osqp"]


@pytest.mark.parametrize("motion", list(MOTIONS))
@pytest.mark.parametrize("mode, formulation", LOOPS, ids=LOOP_IDS)
def test_symmetry_error_is_driven_down(mode, formulation, motion):
    """Applying the translation part of each answer (rotation="discard", the reference's best
    tracking): the error falls from its 2.3 to 2.6 mm peak to below 1e-11 m (measured).
    """
    errors, stretch, speeds, origins = _run(MOTIONS[motion], mode, formulation, rotation="discard")
    peak = errors.max()
    assert peak > 1e-3  # the user really broke the symmetry (peak 2.3 and 2.6 mm)
    assert errors[-1] <= 0.05 * peak, f"final {errors[-1]:.3g} m, peak {peak:.3g} m"
    assert errors[-1] < 1e-8
    # the autonomous grippers end on the mirror images of the user's
    np.testing.assert_allclose(origins[2:], PLANE.reflect(origins[:2]), atol=1e-4)
    assert stretch.max() < 1.1 and speeds.max() <= 0.2 * (1 + 1e-12)


@pytest.mark.parametrize("mode, formulation", LOOPS, ids=LOOP_IDS)
def test_symmetry_error_with_the_papers_full_twists(mode, formulation):
    """The paper's equations (the preset, full twists without a weight on rotation): the answers
    lean on rotations whose effect the "true" cloth (k_rot = 20, not 14) does not follow, which
    leaves a steady residual.  Measured: 96.4 % below the peak for the two-phase motion.
    """
    errors, stretch, speeds, _ = _run(_two_phase, mode, formulation, config=dr_qp.ControllerConfig.paper())
    peak = errors.max()
    assert peak > 1e-3
    assert 0.01 * peak < errors[-1] <= 0.05 * peak, f"final {errors[-1]:.3g} m, peak {peak:.3g} m"
    # it has settled: the last half second changes the error by less than 1 %
    assert np.ptp(errors[-25:]) < 0.01 * errors[-1]
    assert stretch.max() < 1.1 and speeds.max() <= 0.2 * (1 + 1e-12)


@pytest.mark.parametrize("motion", list(MOTIONS))
@pytest.mark.parametrize("mode, formulation", LOOPS, ids=LOOP_IDS)
def test_default_six_dof_twists_remove_the_error(mode, formulation, motion):
    """The defaults (6-DoF twists with the rotation weight of ``rotation_length``) do not lean on
    the rotations the "true" cloth does not follow: the error ends 0.3 % (two-phase) and 0.6 %
    (fold) of its peak, against 3.6 % and 7.0 % with the paper's equations (measured).
    """
    errors, stretch, speeds, _ = _run(MOTIONS[motion], mode, formulation)
    paper, _, _, _ = _run(MOTIONS[motion], mode, formulation, config=dr_qp.ControllerConfig.paper())
    assert errors[-1] <= 0.01 * errors.max(), f"final {errors[-1]:.3g} m, peak {errors.max():.3g} m"
    assert errors[-1] < 0.2 * paper[-1]
    assert stretch.max() < 1.1 and speeds.max() <= 0.2 * (1 + 1e-12)
