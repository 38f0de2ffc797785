"""The registry of scenarios: what a run can be, by name.

A scenario (:class:`dr_qp_sim.scenarios.base.Scenario`) says what a run is: the scene (the
cloth, the grippers, the obstacles), the scripted user and its phases, the symmetry task that
makes the targets, and the success rule.  :class:`dr_qp_sim.engine.Session` runs any of them.
The command line (``dr-qp run SCENARIO``, ``--scenario``), the sweep grid (``--scenarios``) and
the Gymnasium ids (``dr_qp/<gym_name>-v0``) all read :data:`REGISTRY`.

A new scenario is one module in this package (a :class:`~dr_qp_sim.scenarios.base.Scenario`
subclass) plus one :class:`Entry` below.  The registry itself imports nothing heavy: the module
of a scenario is imported (and pybullet with it) only when the scenario is loaded.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # pragma: no cover
    from .base import Scenario

__all__ = [
    "Entry",
    "REGISTRY",
    "SCENARIO_NAMES",
    "GYM_SCENARIOS",
    "FOLD_CONTROLLER",
    "load_scenario",
    "gym_id",
    "controller_defaults",
]


@dataclass(frozen=True)
class Entry:
    """One registered scenario.

    Attributes:
        name: the scenario's name on the command line and in ``metrics.json`` (``FoldConfig.scenario``).
        gym_name: its Gymnasium name: the id is ``dr_qp/<gym_name>-v0``.
        target: ``"module:Class"`` of its :class:`~dr_qp_sim.scenarios.base.Scenario` subclass.
        summary: one line for ``--help``.
        controller: the :class:`dr_qp.ControllerConfig` values a run of the scenario uses when
            ``FoldConfig.controller`` is not given (default: the fold's, :data:`FOLD_CONTROLLER`).
        gym: whether the scenario is a Gymnasium environment (:mod:`dr_qp_sim.gym_env`, whose
            agent is the user or stands in for the autonomous grippers beside a scripted user);
            the coverage tasks have no user and are not (yet).
    """

    name: str
    gym_name: str
    target: str
    summary: str
    controller: tuple[tuple[str, float], ...] = ()
    gym: bool = True

    @property
    def controller_defaults(self) -> dict[str, float]:
        """:attr:`controller` as a dict, the fold's gains when it is empty."""
        return dict(self.controller) if self.controller else dict(FOLD_CONTROLLER)


#: The fold's rigidity decay, k_trans = k_rot = 20 /m (FoldConfig.controller's docstring says why).
FOLD_CONTROLLER: dict[str, float] = {"k_trans": 20.0, "k_rot": 20.0}

#: The coverage tasks' parameters from the reference (UM-ARM-Lab's smmap,
#: ``include/smmap/task_specification_implementions.hpp``): k, beta, and the stretching
#: threshold as a ratio (0.005 m over its 2.5 cm rope segment, 0.002 m over its 1.2 cm cloth spacing).
ROPE_CONTROLLER = (("k_trans", 10.0), ("k_rot", 10.0), ("beta", 200.0), ("stretching_threshold", 1.2))
CLOTH_CONTROLLER = (("k_trans", 14.0), ("k_rot", 14.0), ("beta", 1000.0), ("stretching_threshold", 1.167))


REGISTRY: dict[str, Entry] = {
    e.name: e
    for e in (
        Entry("fold", "CollabFold", "dr_qp_sim.scenarios.fold:FoldScenario", "the paper's collaborative fold (Fig. 1)"),
        Entry(
            "overstretch",
            "Overstretch",
            "dr_qp_sim.scenarios.overstretch:OverstretchScenario",
            "the user pulls its side further than the cloth allows",
        ),
        Entry(
            "obstacle",
            "CollabFoldObstacle",
            "dr_qp_sim.scenarios.obstacle:ObstacleScenario",
            "the fold with a ball on the autonomous grippers' mirrored path",
        ),
        Entry(
            "rope-cylinder",
            "RopeCylinder",
            "dr_qp_sim.scenarios.coverage:RopeCylinder",
            "smmap's coverage task: a rope held at both ends laid over a cylinder",
            ROPE_CONTROLLER,
            gym=False,
        ),
        Entry(
            "cloth-cylinder",
            "ClothCylinder",
            "dr_qp_sim.scenarios.coverage:ClothCylinder",
            "smmap's coverage task: a cloth held by two corners draped around a cylinder",
            CLOTH_CONTROLLER,
            gym=False,
        ),
        Entry(
            "cloth-table",
            "ClothTable",
            "dr_qp_sim.scenarios.coverage:ClothTable",
            "smmap's coverage task: a cloth held by two corners laid over a table",
            CLOTH_CONTROLLER,
            gym=False,
        ),
    )
}

#: The registered names, in registry order.
SCENARIO_NAMES: tuple[str, ...] = tuple(REGISTRY)

#: The scenarios that are Gymnasium environments (:attr:`Entry.gym`).
GYM_SCENARIOS: tuple[str, ...] = tuple(name for name, e in REGISTRY.items() if e.gym)


def gym_id(name: str) -> str:
    """The Gymnasium id of scenario ``name``: ``dr_qp/<gym_name>-v0``."""
    return f"dr_qp/{_entry(name).gym_name}-v0"


def controller_defaults(name: str) -> dict[str, float]:
    """The controller values a run of scenario ``name`` uses when ``FoldConfig.controller`` is None."""
    return _entry(name).controller_defaults


def _entry(name: str) -> Entry:
    if name not in REGISTRY:
        import dr_qp

        raise dr_qp.InvalidInputError("scenario", "one of " + ", ".join(map(repr, SCENARIO_NAMES)), repr(name))
    return REGISTRY[name]


def load_scenario(name: str) -> Scenario:
    """The :class:`~dr_qp_sim.scenarios.base.Scenario` registered as ``name`` (imports its module).

    Raises:
        dr_qp.InvalidInputError: no scenario of that name.
    """
    module, _, cls = _entry(name).target.partition(":")
    scenario: Scenario = getattr(importlib.import_module(module), cls)()
    return scenario
