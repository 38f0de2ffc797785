"""Equation (2) over a tick: each gripper near an obstacle blends its twist with the obstacle push.

The projection of one gripper's twist is :func:`dr_qp.collision.avoid_rigid` (closed form); the
paper QP formulation solves it as a QP instead (:func:`dr_qp.qp.build_projection_problem`).
"""

from __future__ import annotations

from functools import partial

import numpy as np

from . import qp as qpmod
from ._validation import FloatArray
from .collision import avoid_rigid
from .jacobian import rigid_point_jacobian
from .qp_runner import QPRunner
from .scaling import answer_size
from .tick import Tick, TickRecord

__all__ = ["equation_two"]


def equation_two(
    x: FloatArray,
    tick: Tick,
    push_speed: float,
    record: TickRecord,
    runner: QPRunner | None = None,
) -> FloatArray:
    """Blend each gripper's twist with the obstacle push of equation (2).

    ``q'_g = gamma_g (J_p^+ xdot_p + (I - J_p^+ J_p) q_g) + (1 - gamma_g) q_g`` with
    ``xdot_p = push_speed n`` for each gripper with an obstacle near (``gamma_g > 0``): the
    projection in closed form (:func:`dr_qp.avoid_obstacle`), or as a QP with ``runner``.

    Args:
        x: (n,) the twists of equation (1) over the solved columns (6G, or 3G).
        tick: the tick (nearest obstacles and gamma).
        push_speed: m/s.
        record: the tick's record.
        runner: solve the projection as a QP (the paper QP formulation), or None.
    """
    per = len(x) // tick.n_grippers
    out = x.copy()
    for gi, prox in enumerate(tick.nearest):  # one iteration per gripper, not per node
        if prox is None or tick.gamma[gi] <= 0.0:
            continue
        lever = prox.point_on_gripper - tick.origins[gi]
        qg = x[gi * per : (gi + 1) * per]
        push = push_speed * prox.normal
        # equation (2)'s projection J_p^+ xdot_p + (I - J_p^+ J_p) qdot, in closed form
        # (translation-only rotation modes: J_p = I3)
        exact = avoid_rigid(qg, lever, push)
        if runner is not None:
            with record.timed("build"):
                jp = rigid_point_jacobian(lever)[:, :per]
                size = answer_size(np.concatenate([qg, push]))  # as in the least squares: order 1
                problem = qpmod.build_projection_problem(qg / size, jp, push / size, runner.solver)
            fallback = partial(np.divide, exact, size)
            projected = size * runner.solve(problem, f"projection[{gi}]", record, fallback, np.full(per, size))
        else:
            projected = exact
        out[gi * per : (gi + 1) * per] = tick.gamma[gi] * projected + (1.0 - tick.gamma[gi]) * qg
    return out
