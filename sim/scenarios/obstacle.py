"""The fold with an obstacle: the ball of :func:`dr_qp_sim.scene.default_obstacle` on the autonomous grippers' path.

The example of what a new scenario needs: this module and its entry in
:data:`dr_qp_sim.scenarios.REGISTRY`.  It is the fold (:class:`~dr_qp_sim.scenarios.fold.FoldScenario`)
whose scene always has the obstacle, so ``dr-qp run obstacle`` measures what
``dr-qp fold --obstacle`` does.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

import dr_qp

from ..scene import default_obstacle
from .fold import FoldScenario

if TYPE_CHECKING:  # pragma: no cover
    from ..cloth import ClothSpec
    from ..config import FoldConfig

__all__ = ["ObstacleScenario"]


class ObstacleScenario(FoldScenario):
    """The fold, with the ball over the autonomous grippers' way to the plane (whatever ``cfg.obstacle`` says)."""

    name: ClassVar[str] = "obstacle"

    def obstacles(self, cfg: FoldConfig, spec: ClothSpec) -> tuple[dr_qp.Obstacle, ...]:
        """The one ball of :func:`dr_qp_sim.scene.default_obstacle`."""
        return (default_obstacle(spec.side, spec.top),)
