"""The collaborative fold of the paper (Fig. 1): the storyboard of :class:`dr_qp_sim.user.UserScript`."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, ClassVar

from ..user import UserScript
from .base import Outcome, Scenario

if TYPE_CHECKING:  # pragma: no cover
    from ..cloth import ClothSpec
    from ..config import FoldConfig

__all__ = ["FoldScenario"]


class FoldScenario(Scenario):
    """The fold: the user folds its side twice, the autonomous grippers keep the cloth symmetric.

    Success (:meth:`checks`): the run completed, no pair over-stretched, the first fold and the
    re-grasp end within their symmetry limits (:meth:`symmetry_limits`), the four corners end
    within ``cfg.corner_tolerance`` of the side of one another, and the cloth ends folded: its
    ``quarter_error`` at most ``cfg.quarter_limit`` and at most ``cfg.mirror_ratio`` times the
    mirror baseline's (docs' folding page, "When is the cloth folded").
    """

    name: ClassVar[str] = "fold"
    final_grasp_phase: ClassVar[str | None] = "regrasp_2"
    ends_on_success: ClassVar[bool] = True

    def script(self, cfg: FoldConfig, spec: ClothSpec) -> UserScript:
        """The paper's storyboard with the run's phase time, speed and grasp radii."""
        return UserScript(
            spec.side,
            spec.top,
            phase_time=cfg.phase_time,
            speed=cfg.user_speed,
            grasp_radius=cfg.grasp_radius,
            final_grasp_radius=cfg.final_grasp_radius,
        )

    def symmetry_limits(self, cfg: FoldConfig) -> dict[str, float]:
        """``cfg.symmetry_limits``, or :meth:`dr_qp_sim.config.FoldConfig.default_symmetry_limits` of its noise."""
        if cfg.symmetry_limits is not None:
            return dict(cfg.symmetry_limits)
        return cfg.default_symmetry_limits(cfg.noise)

    def checks(self, cfg: FoldConfig, outcome: Outcome) -> dict[str, bool]:
        """The six checks of the fold (the class docstring), by name.

        ``completed``, ``stretch_within_limit``, ``symmetry_within_limits``, ``corners_together``,
        ``folded`` and ``folded_as_the_mirror``.  ``folded`` judges the cloth's ``quarter_error``
        at the end, or as it is now in a Gymnasium episode (``outcome.at_end`` False), which then
        ends on success only once the cloth is folded twice, not as soon as an agent brings the
        corners together.  ``folded_as_the_mirror`` needs the end; it is left out
        in an episode and when the mirror baseline was not measured
        (``cfg.mirror_reference=False``), and holds for the mirror baseline itself.
        """
        checks = super().checks(cfg, outcome)
        limits = self.symmetry_limits(cfg)
        checks["symmetry_within_limits"] = all(outcome.phase_end.get(k, math.inf) <= v for k, v in limits.items())
        spread = outcome.corner_spread
        checks["corners_together"] = spread is not None and spread <= cfg.corner_tolerance * outcome.side
        quarter = outcome.quarter_error
        if outcome.at_end or quarter is not None:
            checks["folded"] = quarter is not None and quarter <= cfg.quarter_limit
        if outcome.at_end:
            mirror = outcome.mirror_quarter_error
            if cfg.robot == "mirror":
                checks["folded_as_the_mirror"] = quarter is not None
            elif mirror is not None:
                checks["folded_as_the_mirror"] = quarter is not None and quarter <= cfg.mirror_ratio * mirror
        return checks
