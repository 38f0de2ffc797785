"""dr_qp.bandits: the update formulas by hand, the bandits on synthetic arms, the selector in a Controller."""

from __future__ import annotations

import math

import numpy as np
import pytest

import dr_qp

from .conftest import make_grid, poses_at


def test_ucb1_normal_index_by_hand():
    bandit = dr_qp.UCB1Normal(2)
    bandit.pulls[:] = [40, 60]
    bandit.sums[:] = [40 * 1.0, 60 * 0.5]
    bandit.squares[:] = [40 * (1.0**2 + 0.04), 60 * (0.5**2 + 0.01)]  # variances 0.04, 0.01 (biased)
    n = 100
    assert all(bandit.pulls >= 8 * math.log(n + 1))  # 36.9: no arm is starved
    var = [(40 * 0.04) / 39, (60 * 0.01) / 59]
    index = [1.0 + math.sqrt(16 * var[0] * math.log(n) / 40), 0.5 + math.sqrt(16 * var[1] * math.log(n) / 60)]
    assert bandit.select() == int(np.argmax(index)) == 0
    starved = dr_qp.UCB1Normal(3)
    starved.pulls[:] = [50, 2, 50]
    starved.sums[:] = [50.0, 0.0, 25.0]
    assert starved.select() == 1  # 2 < 8 ln(103)


def test_kf_manb_update_by_hand():
    bandit = dr_qp.KFMANB(3, rng=0)
    bandit.update(0, 2.0)
    q, o = 0.1, 0.01  # sigma = 1
    v = 1e6 + q
    assert bandit.mean[0] == pytest.approx((v * 2.0 + o * 0.0) / (v + o))
    assert bandit.var[0] == pytest.approx(v * o / (v + o))
    np.testing.assert_allclose(bandit.var[1:], 1e6 + q)
    assert bandit.sigma == pytest.approx(0.9 + 0.2)
    bandit.update(1, -0.5)
    q2, o2 = 0.1 * 1.1**2, 0.01 * 1.1**2
    assert bandit.var[0] == pytest.approx(v * o / (v + o) + q2)
    assert bandit.var[1] == pytest.approx((1e6 + q + q2) * o2 / (1e6 + q + q2 + o2))
    assert bandit.sigma == pytest.approx(0.9 * 1.1 + 0.05)


def _regret(make, means, rounds, seed):
    rng = np.random.default_rng(seed)
    bandit = make(len(means), seed)
    best, regret, pulls = max(means), [], np.zeros(len(means), int)
    total = 0.0
    for _ in range(rounds):
        arm = bandit.select()
        bandit.update(arm, float(rng.normal(means[arm], 0.05)))
        total += best - means[arm]
        pulls[arm] += 1
        regret.append(total)
    return np.array(regret), pulls


# arm 2 is the best, by 0.1; the rewards are noisy (std 0.05) but, as a tick's drop of task error, not
# dominated by noise (KF-MANB's observation noise, 0.01 sigma^2, assumes as much)
MEANS = [0.1, 0.3, 0.6, 0.5, 0.2, 0.0, 0.4, 0.05]
BANDITS = {"UCB1-Normal": lambda k, seed: dr_qp.UCB1Normal(k), "KF-MANB": lambda k, seed: dr_qp.KFMANB(k, rng=seed)}


def test_ucb1_normal_finds_the_best_arm_and_its_regret_grows_sub_linearly():
    finals, halves, best_pulls = [], [], []
    for seed in range(10):
        regret, pulls = _regret(BANDITS["UCB1-Normal"], MEANS, 4000, seed)
        finals.append(regret[-1])
        halves.append(regret[1999])
        best_pulls.append(pulls[2] / pulls.sum())
    assert np.median(best_pulls) > 0.8  # measured 0.88 over 100 seeds
    assert np.mean(finals) < 1.3 * np.mean(halves)  # measured 1.10; linear regret would double


def _switching(make, rounds, seed):
    """The best arm changes half-way (arm 2 then arm 5): the share of the second half's pulls
    that went to the new best arm.
    """
    rng = np.random.default_rng(seed)
    bandit = make(len(MEANS), seed)
    late = MEANS.copy()
    late[2], late[5] = 0.0, 0.7
    new_best = 0
    for t in range(rounds):
        means = MEANS if t < rounds // 2 else late
        arm = bandit.select()
        bandit.update(arm, float(rng.normal(means[arm], 0.05)))
        new_best += t >= rounds // 2 and arm == 5
    return new_best / (rounds - rounds // 2)


def test_kf_manb_forgets_and_follows_a_changing_best_arm():
    """KF-MANB's process noise (0.1 sigma^2 a tick) makes it forget: on stationary arms that costs
    it (regret 773 against UCB1-Normal's 178 at 4,000 rounds, 100 seeds), but when the best arm
    changes it follows, where UCB1-Normal keeps pulling the old one.
    """
    kf = np.median([_switching(BANDITS["KF-MANB"], 4000, seed) for seed in range(10)])
    ucb = np.median([_switching(BANDITS["UCB1-Normal"], 4000, seed) for seed in range(10)])
    assert kf > ucb


def test_the_selector_drives_a_controller_and_says_which_arm_acted():
    rest = make_grid(5, 5)
    poses = poses_at(rest[[0, 24]] + [0.0, 0.0, 0.005])
    ctrl = dr_qp.Controller(rest, [[0], [24]], model="bandit")
    assert len(ctrl.model.models) == 60
    points = rest.copy()
    for _ in range(5):
        cmd = ctrl.step(points, poses, 0.1 * (rest[::-1] - points))
        points = points + 0.01 * ctrl.predict(points, poses, cmd.twists)
        assert cmd.model.startswith("ModelSelector(arm ")
    assert len(ctrl.model.history) == 5


@pytest.mark.parametrize("name", dr_qp.MODEL_NAMES)
@pytest.mark.parametrize(
    "mode, solver, formulation", [("pinv", None, "paper"), ("qp", "daqp", "paper"), ("qp", "daqp", "constrained")]
)
def test_every_model_name_works_in_every_mode(name, mode, solver, formulation):
    rest = make_grid(4, 4)
    poses = poses_at(rest[[0, 15]] + [0.0, 0.0, 0.005])
    ctrl = dr_qp.Controller(rest, [[0], [15]], mode=mode, solver=solver, formulation=formulation, model=name)
    for _ in range(3):
        cmd = ctrl.step(rest, poses, np.full((16, 3), 0.01))
    assert np.all(np.isfinite(cmd.twists)) and cmd.model


def test_a_learning_model_learns_from_consecutive_steps_or_what_was_applied():
    rest = make_grid(4, 4)
    poses = poses_at(rest[[0, 15]] + [0.0, 0.0, 0.005])
    ctrl = dr_qp.Controller(rest, [[0], [15]], model=dr_qp.AdaptiveJacobian(eta=1.0))
    ctrl.step(rest, poses, np.full((16, 3), 0.01))
    before = ctrl.jacobian(rest, poses)
    applied = np.zeros((2, 6))
    applied[0, 0] = 0.1
    ctrl.step(rest + 0.001, poses, np.full((16, 3), 0.01), applied_twists=applied)
    changed = np.abs(ctrl.jacobian(rest, poses) - before).max(axis=0)
    assert changed[0] > 0 and not changed[1:].any()  # only the applied direction was learned
    with pytest.raises(dr_qp.InvalidInputError, match="applied_twists"):
        ctrl.step(rest, poses, np.zeros((16, 3)), applied_twists=np.zeros(3))
    with pytest.raises(dr_qp.InvalidInputError, match="model"):
        dr_qp.Controller(rest, [[0], [15]], model="rigid")


@pytest.mark.parametrize(
    "changes",
    [{}, {"rotation": "none"}, {"rotation": "discard"}, {"damping_threshold": 0.5, "damping": 0.1}],
    ids=["defaults", "rotation-none", "rotation-discard", "damped"],
)
def test_the_arms_answers_batched_equal_each_arms_own_solve(changes):
    """With the controller's rules for rotation and damping, whatever the configuration says."""
    from dr_qp.bandits import arm_answers
    from dr_qp.least_squares import LeastSquares
    from dr_qp.tick import TickRecord

    rest = make_grid(7, 7)
    rng = np.random.default_rng(4)
    points = rest + rng.normal(0.0, 0.002, rest.shape)
    origins = points[[0, 48]] + [0.0, 0.0, 0.005]
    weights = rng.uniform(0.0, 1.0, 49)
    target = rng.normal(0.0, 0.05, rest.shape)
    arms = dr_qp.reference_arms()
    d = dr_qp.rest_distances(rest, [np.array([0]), np.array([48])])
    for arm in arms:
        arm.bind(d)
    config = dr_qp.ControllerConfig(**changes)
    answers = arm_answers(arms, points, origins, weights, target, config)
    ls = LeastSquares.from_config(config, 2)
    damped = 0
    for i, arm in enumerate(arms):
        h, g = ls.matrices(*arm.normal_equations(points, origins, weights, target))
        record = TickRecord()
        solved = ls.exact(h, g, record)  # 12 columns, or the 6 of translation with rotation "none"
        expected = np.zeros(12)
        expected[np.arange(12) if len(solved) == 12 else ls.translation] = solved
        damped += record.damped
        if config.rotation == "discard":
            expected.reshape(2, 6)[:, 3:] = 0.0
        np.testing.assert_allclose(answers[i], expected, rtol=1e-7, atol=1e-9 * np.abs(expected).max())
    default = LeastSquares.from_config(dr_qp.ControllerConfig(), 2)
    usual = 0
    for arm in arms:
        record = TickRecord()
        default.exact(*default.matrices(*arm.normal_equations(points, origins, weights, target)), record)
        usual += record.damped
    assert (damped > usual) == ("damping" in changes)  # the changed rule is the one applied


def test_the_named_bandit_draws_from_model_seed() -> None:
    n = 5
    u = np.linspace(0.0, 0.2, n)
    gx, gy = np.meshgrid(u, u)
    rest = np.stack([gx.ravel(), gy.ravel(), np.zeros(n * n)], axis=1)
    nodes = [[0], [n * n - 1]]

    def picks(seed: int) -> list[int]:
        bandit = dr_qp.Controller(rest, nodes, model="bandit", model_seed=seed).model
        return [bandit.bandit.select() for _ in range(20)]

    assert picks(3) == picks(3)
    assert picks(3) != picks(4)
    with pytest.raises(dr_qp.InvalidInputError, match="model_seed"):
        dr_qp.ControllerConfig(model_seed=-1)
    with pytest.raises(dr_qp.InvalidInputError, match="model_seed"):
        dr_qp.ControllerConfig(model_seed=1.5)  # type: ignore[arg-type]


def test_the_screened_solve_damps_exactly_the_ill_conditioned_arms():
    from dr_qp.least_squares import Damping, damped_solve

    config = dr_qp.ControllerConfig()

    rng = np.random.default_rng(7)
    basis = np.linalg.qr(rng.normal(size=(12, 12)))[0]
    spectra = [np.logspace(0, -3, 12), np.logspace(0, -7.9, 12), np.logspace(0, -8.1, 12), np.logspace(0, -14, 12)]
    hess = np.stack([basis @ np.diag(lam) @ basis.T for lam in spectra])
    grad = rng.normal(size=(4, 12))
    lam, vec = np.linalg.eigh(hess)  # the controller's rule, written out: damp when sqrt(min/max) < 1e-4
    ill = np.sqrt(lam[:, 0] / lam[:, -1]) < 1e-4
    assert ill.tolist() == [False, False, True, True]
    denominator = np.where(ill[:, None], lam + 1e-6 * lam[:, -1:], lam)
    expected = np.einsum("ajk,ak->aj", vec, np.einsum("ajk,aj->ak", vec, grad) / denominator)
    np.testing.assert_allclose(damped_solve(hess, grad, Damping.from_config(config)), expected, rtol=1e-6)
    singular = hess.copy()
    singular[1] = np.outer(basis[0], basis[0])  # a singular arm: all take the exact path
    answer = damped_solve(singular, grad, Damping.from_config(config))
    assert np.isfinite(answer).all()
    np.testing.assert_allclose(answer[[0, 2, 3]], expected[[0, 2, 3]], rtol=1e-6)


def test_every_broyden_arm_starts_at_the_first_tick_and_the_batched_update_is_each_arms_own():
    rest = make_grid(5, 5)
    d = dr_qp.rest_distances(rest, [np.array([0]), np.array([24])])
    etas = (1e-3, 0.1, 1.0)
    selector = dr_qp.ModelSelector(
        [dr_qp.DiminishingRigidity(20, 20), *[dr_qp.AdaptiveJacobian(e) for e in etas]],
        dr_qp.UCB1Normal(4),
    )
    alone = [dr_qp.AdaptiveJacobian(e) for e in etas]
    selector.bind(d)
    for m in alone:
        m.bind(d)
    rng = np.random.default_rng(2)
    points = rest.copy()
    origins = points[[0, 24]]
    for tick in range(6):
        weights = np.ones(25)
        target = rng.normal(0.0, 0.05, rest.shape)
        selector.normal_equations(points, origins, weights, target)
        if tick == 0:
            assert selector.active == 0  # UCB1 explores arm 0 first: the Broyden arms are not acting
        for m in alone:
            m.normal_equations(points, origins, weights, target)
        twists = rng.normal(0.0, 0.05, (2, 6))
        after = points + rng.normal(0.0, 1e-3, points.shape)
        selector.observe(points, after, twists, 0.01)
        for m in alone:
            m.observe(points, after, twists, 0.01)
        points = after
    for arm, own in zip(selector.models[1:], alone):
        assert not np.array_equal(arm.J, arm.initial.jacobian(rest, rest[[0, 24]]))  # it learned
        np.testing.assert_allclose(arm.J, own.J, rtol=0, atol=1e-15)


def test_kfmandb_without_correlation_has_kfmanbs_posterior():
    rng = np.random.default_rng(3)
    plain, correlated = dr_qp.KFMANB(4), dr_qp.KFMANDB(4, rho=0.0)
    correlated.set_commands(rng.normal(size=(4, 12)))
    for _ in range(30):
        arm, reward = int(rng.integers(4)), float(rng.normal(0.5, 0.2))
        plain.update(arm, reward)
        correlated.update(arm, reward)
    np.testing.assert_allclose(correlated.mean, plain.mean, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.diag(correlated.cov), plain.var, rtol=1e-9)
    assert np.abs(correlated.cov - np.diag(np.diag(correlated.cov))).max() == 0.0


def test_kfmandb_update_by_hand_shares_a_reward_with_a_similar_arm():
    bandit = dr_qp.KFMANDB(3, rho=0.9)
    bandit.cov = np.eye(3)
    bandit.set_commands(np.array([[1.0, 0.0], [1.0, 1.0], [0.0, 0.0]]))  # cos 45 deg; a still arm
    c = 1.0 / math.sqrt(2.0)
    np.testing.assert_allclose(bandit.similarity, [[1, c, 0], [c, 1, 0], [0, 0, 1]], atol=1e-15)
    bandit.update(0, 1.0)
    # q = 0.1, o = 0.01: P = I + 0.1 (0.9 C + 0.1 I); K = P[:, 0] / (P00 + o)
    p00, p01 = 1.1, 0.09 * c
    np.testing.assert_allclose(bandit.mean, [p00 / (p00 + 0.01), p01 / (p00 + 0.01), 0.0], rtol=1e-12)
    np.testing.assert_allclose(bandit.cov[1, 1], 1.1 - p01**2 / (p00 + 0.01), rtol=1e-12)
    assert bandit.sigma == pytest.approx(0.9 + 0.1)
    with pytest.raises(dr_qp.InvalidInputError, match="commands"):
        bandit.set_commands(np.zeros((2, 2)))
    with pytest.raises(dr_qp.InvalidInputError, match="rho"):
        dr_qp.KFMANDB(3, rho=1.5)


def test_the_correlated_bandit_drives_the_controller_with_every_arms_commands():
    rest = make_grid(5, 5)
    nodes = [[0], [24]]
    ctrl = dr_qp.Controller(rest, nodes, model="bandit-kfmandb", model_seed=1)
    selector = ctrl.model
    assert isinstance(selector.bandit, dr_qp.KFMANDB) and len(selector.models) == 60
    poses = poses_at(rest[[0, 24]])
    rng = np.random.default_rng(0)
    points = rest.copy()
    for _ in range(4):
        cmd = ctrl.step(points, poses, rng.normal(0.0, 0.02, rest.shape))
        assert np.isfinite(cmd.twists).all() and cmd.model is not None
        points = points + rng.normal(0.0, 1e-4, rest.shape)
    assert selector._commands is not None and selector._commands.shape == (60, 12)
    sim = selector.bandit.similarity
    assert not np.allclose(sim, np.eye(60))  # the arms' commands were given and compared
    assert np.allclose(np.diag(sim), 1.0) and np.abs(sim).max() <= 1.0 + 1e-12


def test_a_tick_without_a_weighted_point_gives_every_arm_zero_twists():
    # the fold's first tick weights no point; the batched solve of H = 0 gave NaN commands, and
    # KF-MANDB refused them on the next tick (every noise-free 15 x 15 fold raised)
    from dr_qp.arms import arm_answers

    rest = make_grid(5, 5)
    nodes = [[0], [24]]
    ctrl = dr_qp.Controller(rest, nodes, model="bandit-kfmandb", model_seed=1)
    poses = poses_at(rest[[0, 24]])
    none = np.zeros(len(rest))
    answers = arm_answers(ctrl.model.models, rest, poses[:, :3], none, np.zeros_like(rest), ctrl.config)
    assert answers.shape == (60, 12) and np.array_equal(answers, np.zeros_like(answers))
    for _ in range(3):  # weightless ticks in a row: the bandit is given (zero) commands and goes on
        cmd = ctrl.step(rest, poses, np.zeros_like(rest), none)
        assert np.array_equal(cmd.twists, np.zeros_like(cmd.twists))


def test_kfmandb_draws_come_from_the_joint_posterior():
    # arm 0 wins a draw when x0 - x1 > 0, x0 - x1 ~ N(-0.5, P00 + P11 - 2 P01): the correlation matters
    bandit = dr_qp.KFMANDB(2, rng=5)
    bandit.mean = np.array([0.0, 0.5])
    for p01, expected in ((0.0, 0.3618), (0.9, 0.1318)):
        bandit.cov = np.array([[1.0, p01], [p01, 1.0]])
        share = np.mean([bandit.select() == 0 for _ in range(20000)])
        assert abs(share - expected) < 0.015, (p01, share)
    bandit.cov = np.ones((2, 2))  # only semi-definite: x0 - x1 = -0.5 always
    assert not any(bandit.select() == 0 for _ in range(200))


def test_adaptive_min_motion_reaches_every_named_adaptive_jacobian():
    rest = make_grid(4, 4)
    for name in ("adaptive", "bandit", "bandit-kfmandb"):
        model = dr_qp.Controller(rest, [[0], [15]], model=name, adaptive_min_motion=1e-6).model
        arms = model.models if isinstance(model, dr_qp.ModelSelector) else [model]
        adaptive = [m for m in arms if isinstance(m, dr_qp.AdaptiveJacobian)]
        assert adaptive and all(m.min_motion == 1e-6 for m in adaptive)
    assert all(m.min_motion == 1e-20 for m in dr_qp.reference_arms() if isinstance(m, dr_qp.AdaptiveJacobian))
    with pytest.raises(dr_qp.InvalidInputError, match="adaptive_min_motion"):
        dr_qp.ControllerConfig(adaptive_min_motion=-1.0)


def test_a_zero_damping_threshold_never_damps_the_arms():
    """``damping_threshold=0`` is a valid setting (no damping): the batched solve is the plain one."""
    from dr_qp.least_squares import Damping, damped_solve

    rng = np.random.default_rng(2)
    basis = np.linalg.qr(rng.normal(size=(12, 12)))[0]
    hess = np.stack([basis @ np.diag(np.logspace(0, -10, 12)) @ basis.T])  # ill-conditioned
    grad = rng.normal(size=(1, 12))
    out = damped_solve(hess, grad, Damping(threshold=0.0))
    np.testing.assert_allclose(hess[0] @ out[0], grad[0], rtol=1e-5, atol=1e-8)


class _Recorder:
    """A bandit that always picks arm 0 and records its rewards."""

    def __init__(self) -> None:
        self.rewards: list[float] = []

    def select(self) -> int:
        return 0

    def update(self, arm: int, reward: float) -> None:
        self.rewards.append(reward)


def test_a_reported_task_error_is_the_reward_and_a_tick_without_a_report_gives_none():
    rest = make_grid(4, 4)
    poses = poses_at(rest[[0, 15]] + [0.0, 0.0, 0.005])
    recorder = _Recorder()
    selector = dr_qp.ModelSelector(
        [dr_qp.DiminishingRigidity(10.0, 10.0), dr_qp.DiminishingRigidity(20.0, 20.0)], recorder
    )
    ctrl = dr_qp.Controller(rest, [[0], [15]], model=selector)
    for error in (3.0, 2.0, 1.5):
        selector.report_error(error)
        ctrl.step(rest, poses, np.full((16, 3), 0.01))
    assert recorder.rewards == [1.0, 0.5]  # the drops of the reported error
    ctrl.step(rest, poses, np.full((16, 3), 0.01))  # not reported: no reward, and none on the next
    selector.report_error(1.0)
    ctrl.step(rest, poses, np.full((16, 3), 0.01))
    assert recorder.rewards == [1.0, 0.5]
    selector.report_error(0.25)
    ctrl.step(rest, poses, np.full((16, 3), 0.01))
    assert recorder.rewards == [1.0, 0.5, 0.75]
    with pytest.raises(dr_qp.InvalidInputError, match="error"):
        selector.report_error(float("nan"))
