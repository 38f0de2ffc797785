"""Model diagnostics: how well the Jacobian predicted what the object did.

The diminishing-rigidity model is an assumption, not a measurement.  Each tick, compare the
motion the model predicted for the applied twists (:meth:`dr_qp.Controller.predict` times the
tick's duration) with the motion that was sensed over the tick; a relative error near or above
1 says that the model does not describe the object there (or that something else moved it, such
as the user's grippers, which the controller does not see).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._validation import as_array, as_points
from .errors import InvalidInputError

__all__ = ["prediction_error"]


def prediction_error(predicted: Any, observed: Any, weights: Any = None) -> float:
    """Relative error of a predicted point motion: ``|W^1/2 (observed - predicted)| / |W^1/2 observed|``.

    Args:
        predicted: (N, 3) predicted displacement (or velocity), m (m/s).
        observed: (N, 3) sensed displacement (or velocity) over the same interval, same units.
        weights: (N,) non-negative weights (e.g. the task's row weights), or None for all ones.

    Returns:
        The relative error (0 is a perfect prediction, 1 is as good as predicting no motion);
        NaN when nothing weighted moved.
    """
    obs = as_points("observed", observed)
    pred = as_points("predicted", predicted, len(obs))
    if weights is None:
        w = np.ones(len(obs))
    else:
        w = as_array("weights", weights, (len(obs),))
        if w.min() < 0:
            raise InvalidInputError("weights", "non-negative weights (N,)", f"minimum {w.min()}")
    denom = float(np.sqrt(np.sum(w * np.einsum("ij,ij->i", obs, obs))))
    if denom == 0.0:
        return float("nan")
    diff = obs - pred
    return float(np.sqrt(np.sum(w * np.einsum("ij,ij->i", diff, diff)))) / denom
