"""What a scenario is: :class:`Scenario`, the base class every registered scenario derives from.

A scenario says what a run is, and nothing about how it is run (that is
:class:`dr_qp_sim.engine.Session`, the same for every front end):

* the scene: the cloth, the grippers holding its corners, the obstacles
  (:meth:`Scenario.obstacles`, :meth:`Scenario.build_scene`);
* the scripted user and its phases (:meth:`Scenario.script`, a :class:`Script`), which the
  symmetry task of the scene turns into the autonomous grippers' targets;
* its metrics' limits and its success rule (:meth:`Scenario.symmetry_limits`,
  :meth:`Scenario.checks`), evaluated on an :class:`Outcome`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

import numpy as np

import dr_qp

from ..user import Phase

if TYPE_CHECKING:  # pragma: no cover
    from ..cloth import ClothSpec
    from ..config import FoldConfig
    from ..engine import Session
    from ..scene import FoldScene

__all__ = ["Scenario", "Script", "Outcome"]


class Script(Protocol):
    """A scripted user: its phases, and the motions that depend on the cloth, planned when a phase starts."""

    def phases(self) -> list[Phase]:
        """The phases, in order, with every motion that does not depend on the cloth."""
        ...

    def plan_dynamic(
        self,
        phase: Phase,
        positions: Callable[[], np.ndarray],
        user_side: np.ndarray,
        grippers: dict[str, np.ndarray],
    ) -> None:
        """Fill in ``phase``'s motions that depend on the cloth (positions (N, 3) m), as it starts."""
        ...


@dataclass(frozen=True)
class Outcome:
    """What a success rule looks at: a run at its end, or an episode as if it ended now.

    Attributes:
        completed: the run went through every phase without an error and was not stopped.
        max_stretch: largest current/rest length of a structural pair so far (None: not measured).
        corner_spread: largest distance between two of the cloth's four corners, m (None: not measured).
        phase_end: symmetry error at the end of each phase that has ended, fraction of the side.
        side: the cloth's side, m.
        quarter_error: the cloth's ``quarter_error`` at the end, or now in an episode
            (:func:`dr_qp_sim.metrics.fold_quality`; None: not measured).
        mirror_quarter_error: the mirror baseline's on the same scene (None: not measured).
        at_end: the run is judged at its end; False (a Gymnasium episode, which ends before the
            cloth is displayed) leaves out the checks that need the end (the mirror baseline's).
        task: what the scenario adds to the metrics (:meth:`Scenario.task_metrics`; empty for
            the fold's scenarios).
    """

    completed: bool
    max_stretch: float | None
    corner_spread: float | None
    side: float
    phase_end: dict[str, float] = field(default_factory=dict)
    quarter_error: float | None = None
    mirror_quarter_error: float | None = None
    at_end: bool = True
    task: dict[str, Any] = field(default_factory=dict)


class Scenario:
    """A scenario: the scene, the scripted user, the limits and the success rule (module docstring).

    Subclasses set :attr:`name` (the registry's) and implement :meth:`script`; the rest has
    defaults that fit a cloth held by its four corners.
    """

    #: The scenario's name (its :class:`dr_qp_sim.scenarios.Entry`'s).
    name: ClassVar[str] = ""
    #: The phase at whose end the user's grasps are the run's final ones (``final_grasp_sizes``).
    final_grasp_phase: ClassVar[str | None] = None
    #: Whether a Gymnasium episode ends (terminates) as soon as :meth:`checks` all hold.
    ends_on_success: ClassVar[bool] = False

    def object_spec(self, cfg: FoldConfig) -> Any:
        """The deformable object's specification (default the cloth's, ``cfg.cloth_spec()``).

        Whatever it is, it has what :func:`dr_qp_sim.cloth.required_substeps` reads
        (``elastic_stiffness``, ``bending_stiffness``, ``node_mass``) and ``collision_margin``.
        """
        return cfg.cloth_spec()

    def substeps(self, spec: Any, dt: float) -> int:
        """Internal steps per simulator step the object needs (:func:`dr_qp_sim.cloth.required_substeps`)."""
        from ..cloth import required_substeps

        return required_substeps(spec, dt)

    #: The stretching cone's cosine (smmap: 0.75 for the cloth on the table, 0.55 for the rope).
    cone_cos: ClassVar[float] = 0.75

    def stretching_limits(self, cfg: FoldConfig, controller: dr_qp.Controller) -> None:
        """Put ``cfg.stretching_limit``'s limits on a constrained controller (``"rows"``: as it is).

        ``"cone"`` replaces the stretching rows by :class:`dr_qp.StretchingCone` (cosine
        :attr:`cone_cos`, factor the controller's ``stretching_threshold``); ``"both"`` adds it.
        """
        if cfg.stretching_limit == "rows" or controller.formulation != "constrained" or controller.mode != "qp":
            return
        cone = dr_qp.StretchingCone(
            controller.gripper_nodes, cos_threshold=self.cone_cos, factor=controller.config.stretching_threshold
        )
        if cfg.stretching_limit == "cone":
            controller.limits[:] = [lim for lim in controller.limits if isinstance(lim, dr_qp.CollisionLimit)]
        controller.limits.append(cone)

    def task_metrics(self, session: Session) -> dict[str, Any]:
        """What this scenario adds to ``metrics.json`` (default nothing)."""
        return {}

    def script(self, cfg: FoldConfig, spec: ClothSpec) -> Script:
        """The scripted user of a run of ``cfg`` on the cloth ``spec``."""
        raise NotImplementedError

    def obstacles(self, cfg: FoldConfig, spec: ClothSpec) -> tuple[dr_qp.Obstacle, ...]:
        """The obstacles: the fold's ball (:func:`dr_qp_sim.scene.default_obstacle`) with ``cfg.obstacle``, else none."""
        from ..scene import default_obstacle

        return (default_obstacle(spec.side, spec.top),) if cfg.obstacle else ()

    def build_scene(self, cfg: FoldConfig, client: int, spec: ClothSpec) -> FoldScene:
        """The scene in the world ``client``: :func:`dr_qp_sim.scene.build_scene` with :meth:`obstacles`."""
        from ..scene import build_scene

        return build_scene(cfg, client, spec, self.obstacles(cfg, spec))

    def symmetry_limits(self, cfg: FoldConfig) -> dict[str, float]:
        """Largest symmetry error at the end of each limited phase, fraction of the side (default none)."""
        return {}

    def checks(self, cfg: FoldConfig, outcome: Outcome) -> dict[str, bool]:
        """The success rule, check by check; the run succeeds when every check holds.

        Default: ``completed`` and ``stretch_within_limit`` (no pair ever longer than
        ``cfg.allowed_stretch`` times its rest length).
        """
        stretch = outcome.max_stretch
        return {
            "completed": outcome.completed,
            "stretch_within_limit": stretch is not None and stretch <= cfg.allowed_stretch,
        }
