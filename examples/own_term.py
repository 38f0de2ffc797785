"""Give the controller an objective term of your own: a class with ``objective(tick) -> (H, c)``.

``LevelGrippers`` asks both grippers to move at the same height rate (``v_z`` of gripper 0 equal
to that of gripper 1), a soft wish that the least squares weighs against the task: the term
``w/2 (v_z0 - v_z1)^2`` is ``1/2 q^T H q`` with ``H = w a a^T``, ``a = e_z0 - e_z1``, and ``c = 0``.
The same term works in pinv mode and in both QP formulations.

    python examples/own_term.py
"""

import numpy as np

import dr_qp


class LevelGrippers:
    """``weight/2 (v_z0 - v_z1)^2``, relative to the task's scale (the Hessian's mean translation diagonal)."""

    def __init__(self, weight: float = 10.0) -> None:
        self.weight = weight

    def objective(self, tick):
        """``(w a a^T, 0)`` with ``a`` picking ``v_z`` of gripper 0 minus that of gripper 1."""
        g = tick.n_grippers
        a = np.zeros(6 * g)
        a[2], a[6 + 2] = 1.0, -1.0
        scale = np.diagonal(tick.hessian).reshape(g, 6)[:, :3].mean()
        return self.weight * scale * np.outer(a, a), np.zeros(6 * g)


n = 7
s = np.linspace(0.0, 0.3, n)
rest = np.stack([np.tile(s, n), np.zeros(n * n), np.repeat(s, n)], axis=1)  # a 7 x 7 cloth, x-z plane
nodes = [[n * (n - 1)], [n * n - 1]]  # the top corners
poses = np.array([[*rest[k[0]], 0, 0, 0, 1] for k in nodes])
pdot = np.zeros_like(rest)
pdot[rest[:, 0] < 0.15] = [0.0, 0.0, 0.04]  # lift the left half only: the grippers would part
for mode, formulation in (("pinv", "paper"), ("qp", "constrained")):
    plain = dr_qp.Controller(rest, nodes, mode=mode, formulation=formulation, solver="daqp" if mode == "qp" else None)
    level = dr_qp.Controller(
        rest,
        nodes,
        mode=mode,
        formulation=formulation,
        solver="daqp" if mode == "qp" else None,
        terms=[LevelGrippers()],
    )
    vz = [ctrl.step(rest, poses, pdot).twists[:, 2] for ctrl in (plain, level)]
    print(f"{mode:4s} {formulation:11s} v_z without the term {np.round(vz[0], 4)}, with it {np.round(vz[1], 4)}")
