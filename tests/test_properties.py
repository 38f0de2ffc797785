"""Property-based tests over random point clouds, grippers, weights, gains and obstacles.

Each example is a random tick of :func:`tests.conftest.random_instance` (a 6 x 6 to 10 x 10
cloth, 2-3 grippers holding 1-3 nodes, random weights and targets, optionally a sphere near one
gripper), changed by hypothesis: the cloth stretched up to 30 % along x, targets up to 1 m/s,
some weights zeroed, gains from 2 to 60 /m.  The properties:

* pinv mode and the paper QP agree (to the solver's tolerance of tests/test_solvers.py);
* every mode's twists are finite and within the speed limit;
* the constrained QP's rows hold whenever some twist within the speed limit holds them all,
  and otherwise give way only as far as ``Command.relaxed_rows`` says;
* the same input gives the same output, bit for bit, from a fresh controller.
"""

from __future__ import annotations

import warnings

import numpy as np
from dr_qp_bench.hard_ticks import rows_can_hold
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import dr_qp

from .conftest import random_instance
from .test_solvers import TWIST_TOL

SOLVERS = dr_qp.available_solvers()
#: (mode, solver, formulation) of every way a tick can be solved here
ALL_MODES = [("pinv", None, "paper")] + [("qp", s, f) for s in SOLVERS for f in ("paper", "constrained")]
PROPERTY = settings(
    max_examples=int(__import__("os").environ.get("DRQP_EXAMPLES", "30")),
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)


@st.composite
def ticks(draw):
    """A random tick and the gains to use on it."""
    drawn = {
        "seed": draw(st.integers(0, 10_000)),
        "obstacle": draw(st.booleans()),
        "stretch": draw(st.floats(1.0, 1.3)),
        "speed": draw(st.floats(0.0, 50.0)),
        "zeroed": draw(st.floats(0.0, 1.0)),
        "k": draw(st.floats(2.0, 60.0)),
    }
    return make_tick(**drawn)


def make_tick(seed, obstacle, stretch, speed, zeroed, k):
    """The tick of these draws (call it with a failing example's values to reproduce it)."""
    inst = random_instance(seed, obstacle=obstacle, obstacle_gap=(-0.004, 0.02))
    inst.points = inst.points * [stretch, 1.0, 1.0]
    inst.poses[:, 0] *= stretch
    inst.velocity = inst.velocity * speed  # up to ~1 m/s
    inst.weights = np.where(np.random.default_rng(seed).random(len(inst.weights)) < zeroed, 0.0, inst.weights)
    inst.info["drawn"] = {
        "seed": seed,
        "obstacle": obstacle,
        "stretch": stretch,
        "speed": speed,
        "zeroed": zeroed,
        "k": k,
    }
    return inst, {"k_trans": k, "k_rot": k}


def _step(inst, **kwargs):
    with warnings.catch_warnings():  # the same parameters in every mode: pinv ignores the QP's
        warnings.simplefilter("ignore")
        ctrl = dr_qp.Controller(inst.rest, inst.nodes, **kwargs)
        cmd = ctrl.step(inst.points, inst.poses, inst.velocity, inst.weights, inst.obstacles)
    return ctrl, cmd


def _speeds(twists):
    return np.hypot(np.linalg.norm(twists[:, :3], axis=1), np.linalg.norm(twists[:, 3:], axis=1) / 20)


def _dense(m):
    return m.toarray() if hasattr(m, "toarray") else np.asarray(m)


@PROPERTY
@given(tick=ticks(), solver=st.sampled_from(SOLVERS))
# found in CI: three grippers at the speed limit together; the speed limit's Newton steps took
# each multiplier on its own, ran out of steps, and returned multipliers one step past the
# answer, so the QP given them differed from pinv by 1.8e-7 in every solver
@example(tick=make_tick(140, False, 1.0, 0.0, 0.0, 29.0), solver="daqp")
def test_pinv_and_the_paper_qp_agree(tick, solver):
    inst, gains = tick
    _, ref = _step(inst, mode="pinv", **gains)
    # without the clock here and below: these are properties of the answer, not of the machine's
    # speed (a loaded machine can spend a tick's time limit; test_qp.py tests the limit)
    _, cmd = _step(inst, mode="qp", solver=solver, formulation="paper", solver_time_limit=None, **gains)
    assert not cmd.fallback_used
    scale = max(1.0, float(np.abs(ref.twists).max()))
    np.testing.assert_allclose(
        cmd.twists, ref.twists, rtol=0, atol=TWIST_TOL[solver] * scale, err_msg=str(inst.info["drawn"])
    )


@PROPERTY
@given(tick=ticks(), mode=st.sampled_from(ALL_MODES))
def test_twists_are_finite_and_within_the_speed_limit(tick, mode):
    inst, gains = tick
    m, solver, formulation = mode
    _, cmd = _step(inst, mode=m, solver=solver, formulation=formulation, **gains)
    assert np.all(np.isfinite(cmd.twists))
    assert np.all(_speeds(cmd.twists) <= 0.2 * (1 + 1e-9))


@PROPERTY
@given(tick=ticks(), solver=st.sampled_from(SOLVERS))
# found in CI: osqp's second reweighted slowest-twist QP was "solved inaccurate", and the
# too-fast first answer made the clamp undo four stretching rows by up to 0.059 m/s
@example(tick=make_tick(6487, False, 1.0, 0.0, 0.0, 46.0), solver="osqp")
# found in CI: three grippers within 0.3 % of the limit together; the slowest-twist QPs (plain
# Lawson) had not reached the limit after 30, and the clamp undid a row by 0.057 m/s; with the
# update squared instead, the second example swung between two grippers
@example(tick=make_tick(1669, False, 1.0, 0.0, 0.0, 43.0), solver="daqp")
@example(tick=make_tick(2403, False, 1.0, 0.0, 0.0, 2.0), solver="daqp")
def test_the_constrained_rows_hold_whenever_they_can(tick, solver):
    inst, gains = tick
    ctrl, cmd = _step(inst, mode="qp", solver=solver, formulation="constrained", solver_time_limit=None, **gains)
    assert not cmd.fallback_used
    problem = cmd.twist_problem("constrained")
    if problem.G is None:
        return
    G, h = _dense(problem.G), np.asarray(problem.h)
    over = G @ cmd.twists.ravel() - h
    if rows_can_hold(G, h, np.asarray(problem.lb), np.asarray(problem.ub), ctrl.config):
        assert over.max() <= 1e-6, f"a row is violated by {over.max():.3g} m/s"
        assert not cmd.relaxed_rows
    else:
        assert cmd.relaxed_rows
        assert over.max() <= max(cmd.relaxed_rows.values()) + 1e-6


@PROPERTY
@given(tick=ticks(), mode=st.sampled_from(ALL_MODES))
def test_the_same_input_gives_the_same_output(tick, mode):
    inst, gains = tick
    m, solver, formulation = mode
    # without the clock: an answer that depends on whether a solve took 49 or 51 ms cannot be
    # reproduced (ControllerConfig.solver_time_limit says so)
    kwargs = {"mode": m, "solver": solver, "formulation": formulation, "solver_time_limit": None, **gains}
    _, first = _step(inst, **kwargs)
    _, again = _step(inst, **kwargs)
    assert first.active_rows == again.active_rows and set(first.relaxed_rows) == set(again.relaxed_rows)
    if solver == "proxqp":  # its SIMD kernels differ in the last bit from call to call (seen: 6e-17)
        np.testing.assert_allclose(first.twists, again.twists, rtol=0, atol=1e-13)
        for label, value in first.relaxed_rows.items():
            assert abs(value - again.relaxed_rows[label]) <= 1e-13
    else:
        np.testing.assert_array_equal(first.twists, again.twists)
        assert first.relaxed_rows == again.relaxed_rows
