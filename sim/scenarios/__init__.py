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

__all__ = ["Entry", "REGISTRY", "SCENARIO_NAMES", "load_scenario", "gym_id"]


@dataclass(frozen=True)
class Entry:
    """One registered scenario.

    Attributes:
        name: the scenario's name on the command line and in ``metrics.json`` (``FoldConfig.scenario``).
        gym_name: its Gymnasium name: the id is ``dr_qp/<gym_name>-v0``.
        target: ``"module:Class"`` of its :class:`~dr_qp_sim.scenarios.base.Scenario` subclass.
        summary: one line for ``--help``.
    """

    name: str
    gym_name: str
    target: str
    summary: str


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
    )
}

#: The registered names, in registry order.
SCENARIO_NAMES: tuple[str, ...] = tuple(REGISTRY)


def gym_id(name: str) -> str:
    """The Gymnasium id of scenario ``name``: ``dr_qp/<gym_name>-v0``."""
    return f"dr_qp/{_entry(name).gym_name}-v0"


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
