"""The pybullet world: connection, deformable-world reset, gravity and time stepping.

Every function takes the client id that :func:`make_world` returned and passes it to every
pybullet call as ``physicsClientId``, so several worlds can live in one process (tests do this).

Time stepping.  One call of ``stepSimulation`` advances the world by ``dt`` (the control code
sees this step); pybullet splits it into ``substeps`` internal steps of ``h = dt / substeps``
(``setPhysicsEngineParameter(numSubSteps=...)``).  The cloth's springs are explicit, so ``h``
must keep ``k h^2 / m_node`` below about 1 (measured: stable at 1.2, unstable from 1.5);
:func:`dr_qp_sim.cloth.required_substeps` gives the smallest count that keeps it at 0.75 or below,
and :func:`dr_qp_sim.cloth.make_cloth` refuses a world whose step is too long for the cloth.

Defaults: ``DEFAULT_DT = 1/240`` s (pybullet's own step; a 100 Hz controller acts every 2 or 3
steps, or set ``dt = 1/200`` and act every second step) and ``DEFAULT_SUBSTEPS = 7``, what the
default 25 x 25 cloth needs.  For other resolutions pass
``substeps=required_substeps(spec, dt)``.

Cost of one ``stepSimulation`` (mean wall time, 2-core machine, ``dt = 1/240``, the default cloth
settings at each ``n`` hanging from four corner grippers, still / one gripper moving at
0.2 m/s; see sim/cloth.py):

    ====  ========  =============
    n     substeps  ms per step
    ====  ========  =============
    15    4         1.0 / 1.1
    25    7         6.0 / 6.0
    45    12        57 / 71
    ====  ========  =============

So one simulated second costs about 0.25 s, 1.5 s and 15 s of wall time.  The reference 45 x 45
scene is slow because both the substeps (linear in n) and the cost of each (about n^3) grow.
"""

from __future__ import annotations

import pybullet as p

from dr_qp.errors import InvalidInputError

__all__ = [
    "DEFAULT_DT",
    "DEFAULT_SUBSTEPS",
    "GRAVITY",
    "make_world",
    "reset_world",
    "step_parameters",
    "close_world",
]

DEFAULT_DT: float = 1.0 / 240.0
"""Outer time step, s (pybullet's default)."""

DEFAULT_SUBSTEPS: int = 7
"""Internal steps per ``stepSimulation`` for the default 25 x 25 cloth (``required_substeps``)."""

GRAVITY: float = -9.81
"""Gravity along world z, m/s^2."""


def make_world(
    dt: float = DEFAULT_DT, substeps: int = DEFAULT_SUBSTEPS, gui: bool = False, gravity: float = GRAVITY
) -> int:
    """Connect to a new pybullet server and prepare a deformable world.

    Parameters
    ----------
    dt : float
        Outer time step in s (one ``stepSimulation``).
    substeps : int
        Internal steps per outer step (``>= 1``).
    gui : bool
        Open the Bullet window (``p.GUI``) instead of the headless ``p.DIRECT`` server.
    gravity : float
        Gravity along z in m/s^2.

    Returns:
    -------
    int
        The pybullet client id; pass it to every other function of this package.
    """
    client = p.connect(p.GUI if gui else p.DIRECT)
    if client < 0:
        raise RuntimeError("pybullet could not connect (only one GUI server per process is allowed)")
    reset_world(client, dt=dt, substeps=substeps, gravity=gravity)
    return client


def reset_world(
    client: int, dt: float = DEFAULT_DT, substeps: int = DEFAULT_SUBSTEPS, gravity: float = GRAVITY
) -> None:
    """Empty the world and make it a deformable world with gravity and the time step set.

    The order matters (docs/folding.md, the simulator): ``resetSimulation(RESET_USE_DEFORMABLE_WORLD)`` first, then
    gravity, and only then load a cloth; the reset also zeroes gravity (it keeps the step).

    Parameters
    ----------
    client : int
        pybullet client id.
    dt : float
        Outer time step, s.
    substeps : int
        Internal steps per outer step.
    gravity : float
        Gravity along z, m/s^2.
    """
    if not dt > 0:
        raise InvalidInputError("dt", "a positive time step (s)", f"{dt!r}")
    if int(substeps) != substeps or substeps < 1:
        raise InvalidInputError("substeps", "an integer >= 1", f"{substeps!r}")
    p.resetSimulation(p.RESET_USE_DEFORMABLE_WORLD, physicsClientId=client)
    p.setGravity(0.0, 0.0, float(gravity), physicsClientId=client)
    p.setTimeStep(float(dt), physicsClientId=client)
    p.setPhysicsEngineParameter(numSubSteps=int(substeps), physicsClientId=client)


def step_parameters(client: int) -> tuple[float, int]:
    """The world's ``(dt, substeps)``: outer step in s and internal steps per outer step."""
    params = p.getPhysicsEngineParameters(physicsClientId=client)
    return float(params["fixedTimeStep"]), max(1, int(params["numSubSteps"]))


def close_world(client: int) -> None:
    """Disconnect the client (safe to call twice)."""
    if p.isConnected(physicsClientId=client):
        p.disconnect(physicsClientId=client)
