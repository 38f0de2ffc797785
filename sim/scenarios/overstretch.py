"""The over-stretch scenario: the user pulls its side further than the cloth allows (:class:`dr_qp_sim.user.OverstretchScript`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

from ..user import OverstretchScript
from .base import Scenario

if TYPE_CHECKING:  # pragma: no cover
    from ..cloth import ClothSpec
    from ..config import FoldConfig

__all__ = ["OverstretchScenario"]


class OverstretchScenario(Scenario):
    """The user pulls away from the plane; the autonomous grippers must give way.

    Success: the run completed and no pair was ever longer than ``cfg.allowed_stretch`` times
    its rest length (no symmetry limits: symmetry cannot be kept).
    """

    name: ClassVar[str] = "overstretch"

    def script(self, cfg: FoldConfig, spec: ClothSpec) -> OverstretchScript:
        """The pull (30 % of the side) and the hold, at the run's user speed."""
        return OverstretchScript(spec.side, spec.top, speed=cfg.user_speed)
