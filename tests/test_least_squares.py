"""dr_qp.least_squares: equation (1)'s exact and speed-limited answers."""

from __future__ import annotations

import numpy as np

import dr_qp
from dr_qp.least_squares import Damping, LeastSquares, tikhonov
from dr_qp.tick import TickRecord


def _spd(rng, n=12, cond=1e2):
    q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    return q @ np.diag(np.geomspace(1.0, 1.0 / cond, n)) @ q.T


def test_the_exact_answer_solves_the_normal_equations_and_damping_switches_on_when_singular():
    rng = np.random.default_rng(0)
    ls = LeastSquares.from_config(dr_qp.ControllerConfig.paper(), 2)
    h, g = _spd(rng), rng.normal(size=12)
    record = TickRecord()
    np.testing.assert_allclose(h @ ls.exact(h, g, record), g, atol=1e-10)
    assert not record.damped
    singular = _spd(rng, cond=1e12)
    ls.exact(singular, g, record)
    assert record.damped


def test_the_one_system_tikhonov_term_is_the_batched_one_to_the_bit():
    """The tick's float version of the rule must not move a single run (it replaced the array one)."""
    rng = np.random.default_rng(2)
    damping = Damping(0.05, 0.01)
    lam_min = np.concatenate([rng.normal(scale=1e-3, size=300), [0.0, -1e-9, 1e-12, 2.5e-3 * 4.0]])
    lam_max = np.concatenate([rng.uniform(0.0, 10.0, size=300), [1.0, 1.0, 1e-301, 1.0]])
    batched = tikhonov(lam_min, lam_max, damping)
    one = np.array([damping.term(float(lo), float(hi)) for lo, hi in zip(lam_min, lam_max)])
    assert np.array_equal(one, batched)
    assert 0 < np.count_nonzero(one) < len(one)  # both sides of the threshold were drawn


def test_the_speed_limited_answer_puts_the_too_fast_gripper_on_its_ball_only():
    rng = np.random.default_rng(1)
    ls = LeastSquares.from_config(dr_qp.ControllerConfig(), 2)
    h = np.zeros((12, 12))  # two grippers that do not share points: independent blocks
    h[:6, :6], h[6:, 6:] = _spd(rng, 6), _spd(rng, 6)
    g = h @ np.concatenate([np.full(6, 1.0), np.full(6, 1e-3)])  # gripper 0 far too fast, gripper 1 slow
    cond = ls.conditioning(h)
    record = TickRecord()
    q, mu = ls.speed_limited(h, g, ls.exact(h, g, record, cond), cond, record)
    c2 = 0.5**2  # the trust region's weight: max(rotation_speed_weight, rotation_length), m/rad
    speeds = np.sqrt((q.reshape(2, 6) ** 2) @ np.array([1.0, 1.0, 1.0, c2, c2, c2]))
    np.testing.assert_allclose(ls.speed_norm(q), speeds, rtol=1e-14)
    assert abs(speeds[0] - 0.2) <= 1e-9 and speeds[1] < 0.2
    assert list(record.limited) == [True, False] and mu is not None
    np.testing.assert_allclose((h + np.diag(mu)) @ q, g, atol=1e-10)  # the optimality condition


def test_the_clamp_scales_a_twist_onto_the_ball():
    ls = LeastSquares.from_config(dr_qp.ControllerConfig(), 1)
    twists = np.array([[0.3, 0.4, 0.0, 0.0, 0.0, 0.0]])
    assert ls.clamp(twists).tolist() == [True]
    np.testing.assert_allclose(np.linalg.norm(twists[0, :3]), 0.2)
