"""dr_qp.config: the configuration's checks, preset and derived distances."""

from __future__ import annotations

import math

import pytest

import dr_qp


def test_replace_names_an_unknown_parameter():
    with pytest.raises(dr_qp.InvalidInputError) as info:
        dr_qp.ControllerConfig().replace(k_tran=3.0)
    assert info.value.argument == "k_tran" and "k_trans" in info.value.expected


@pytest.mark.parametrize(
    "name, value", [("k_trans", -1.0), ("max_speed", 0.0), ("stretch_limit", 0.9), ("rotation", "half")]
)
def test_a_bad_value_is_named(name, value):
    with pytest.raises(dr_qp.InvalidInputError) as info:
        dr_qp.ControllerConfig(**{name: value})
    assert info.value.argument == name


def test_the_paper_preset_is_the_papers_equations():
    paper = dr_qp.ControllerConfig.paper(k_trans=10.0)
    assert (paper.rotation_length, paper.stretching_form, paper.stretching_gain) == (0.0, "paper", 1.0)
    assert (paper.speed_limit, paper.sensing_noise, paper.k_trans) == ("clamp", 0.0, 10.0)


def test_the_influence_distance_follows_from_beta_and_d_min():
    config = dr_qp.ControllerConfig()
    fade = 0.005 + math.log(1e6) / 1000.0  # gamma 1e-6
    assert config.influence_distance() == pytest.approx(max(fade, 0.005 + 0.2 * 0.1))
    assert dr_qp.ControllerConfig(beta=0.0).influence_distance() == math.inf
    assert dr_qp.ControllerConfig(collision_influence=0.1).influence_distance() == 0.1


def test_the_time_limits_default_is_50_ms_or_the_environments(monkeypatch):
    from dr_qp.config import default_solver_time_limit

    monkeypatch.delenv("DR_QP_SOLVER_TIME_LIMIT", raising=False)
    assert dr_qp.ControllerConfig().solver_time_limit == 0.05 == default_solver_time_limit()
    monkeypatch.setenv("DR_QP_SOLVER_TIME_LIMIT", "0.2")
    assert dr_qp.ControllerConfig().solver_time_limit == 0.2
    monkeypatch.setenv("DR_QP_SOLVER_TIME_LIMIT", "none")
    assert dr_qp.ControllerConfig().solver_time_limit is None
    monkeypatch.setenv("DR_QP_SOLVER_TIME_LIMIT", "fast")
    with pytest.raises(dr_qp.InvalidInputError, match="DR_QP_SOLVER_TIME_LIMIT"):
        dr_qp.ControllerConfig()
