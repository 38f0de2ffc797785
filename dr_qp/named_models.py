"""The models :class:`dr_qp.Controller` builds by name (``model="dr"``, ``"adaptive"``, ...)."""

from __future__ import annotations

from typing import Any

from ._validation import check_choice
from .config import ControllerConfig
from .models import DiminishingRigidity

__all__ = ["MODEL_NAMES", "SEEDED_MODELS", "make_model"]


#: The models ``Controller(model=...)`` takes by name.
MODEL_NAMES = ("dr", "adaptive", "least-squares", "bandit", "bandit-kfmandb", "bandit-ucb1")
#: The named models that make random draws (seeded by ``ControllerConfig.model_seed``).
SEEDED_MODELS = ("bandit", "bandit-kfmandb")


def make_model(model: Any, config: ControllerConfig) -> Any:
    """The model object for ``Controller(model=...)``: an object, None (``"dr"``) or a name."""
    if model is None or isinstance(model, str):
        name = "dr" if model is None else check_choice("model", model, MODEL_NAMES)
        from .arms import reference_arms
        from .bandits import KFMANB, KFMANDB, Bandit, ModelSelector, UCB1Normal
        from .models import AdaptiveJacobian, LeastSquaresWindow

        k = (config.k_trans, config.k_rot)
        if name == "dr":
            return DiminishingRigidity(*k)
        if name == "adaptive":
            return AdaptiveJacobian(1e-6, *k, min_motion=config.adaptive_min_motion)
        if name == "least-squares":
            return LeastSquaresWindow(None, *k)
        arms = reference_arms(config.adaptive_min_motion)
        if name == "bandit-kfmandb":
            bandit: Bandit = KFMANDB(len(arms), rng=config.model_seed)
            return ModelSelector(arms, bandit, config=config)
        if name == "bandit-ucb1":  # deterministic: no draws
            return ModelSelector(arms, UCB1Normal(len(arms)), config=config)
        return ModelSelector(arms, KFMANB(len(arms), rng=config.model_seed), config=config)
    return model
