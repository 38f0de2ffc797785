"""dr_qp._validation: inputs are checked once at the boundary, with the argument named."""

from __future__ import annotations

import numpy as np
import pytest

import dr_qp
from dr_qp._validation import as_array, as_index_sets, as_pairs, as_scalar, check_choice


@pytest.mark.parametrize(
    "call, argument, fragment",
    [
        (lambda: as_array("points", np.zeros((3, 2)), (None, 3)), "points", "(*, 3)"),
        (lambda: as_array("points", [[0.0, np.nan, 0.0]], (None, 3)), "points", "finite"),
        (lambda: as_scalar("gain", -1.0, minimum=0.0), "gain", ">= 0"),
        (lambda: as_index_sets("gripper_nodes", [[0], [9]], 5), "gripper_nodes[1]", "5"),
        (lambda: as_pairs("pairs", [[0, 0]], 5), "pairs", ""),
        (lambda: check_choice("mode", "fast", ("pinv", "qp")), "mode", "pinv"),
    ],
)
def test_bad_input_names_the_argument(call, argument, fragment):
    with pytest.raises(dr_qp.InvalidInputError) as info:
        call()
    assert info.value.argument == argument and fragment in str(info.value)


def test_good_input_comes_back_as_float64_arrays():
    out = as_array("points", [[1, 2, 3]], (None, 3))
    assert out.dtype == np.float64 and out.shape == (1, 3)
    assert [list(s) for s in as_index_sets("gripper_nodes", [[0, 1], [4]], 5)] == [[0, 1], [4]]
