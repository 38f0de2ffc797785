"""dr_qp.diagnostics: the relative prediction error."""

from __future__ import annotations

import math

import numpy as np
import pytest

import dr_qp


def test_a_perfect_prediction_is_zero_and_no_prediction_is_one():
    observed = np.random.default_rng(0).normal(size=(10, 3))
    assert dr_qp.prediction_error(observed, observed) == 0.0
    assert dr_qp.prediction_error(np.zeros_like(observed), observed) == pytest.approx(1.0)
    assert math.isnan(dr_qp.prediction_error(observed, np.zeros_like(observed)))


def test_weights_pick_the_points_that_count():
    observed = np.ones((2, 3))
    predicted = np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    assert dr_qp.prediction_error(predicted, observed, weights=[1.0, 0.0]) == 0.0
    with pytest.raises(dr_qp.InvalidInputError, match="weights"):
        dr_qp.prediction_error(predicted, observed, weights=[1.0, -1.0])
