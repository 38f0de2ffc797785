"""Give the controller a model and a limit of your own: a new class each, nothing else changes.

* ``Softer``: the diminishing-rigidity model with the rotation columns scaled down (a floppy
  cloth follows a gripper's rotation less than the paper's model says).
* ``Floor``: no gripper may go below a height (a workspace limit): one row ``-v_z <= (z - z_min) / T``
  per gripper, the same velocity damper as the collision rows.

    python examples/new_model_and_limit.py
"""

import numpy as np

import dr_qp
from dr_qp.limits import Rows


class Softer(dr_qp.DiminishingRigidity):
    """The paper's model with the rotation columns of J scaled by ``factor``."""

    def __init__(self, factor: float, k_trans: float = 14.0, k_rot: float = 14.0) -> None:
        super().__init__(k_trans, k_rot)
        self.factor = factor

    def bind(self, distances):
        """The paper's weights, the rotation ones scaled."""
        super().bind(distances)
        self.w_rot = self.factor * self.w_rot  # b_ig = factor exp(-k_rot d_ig)


class Floor:
    """Grippers stay above ``z_min`` (m): ``-v_z <= (z - z_min) / horizon`` for each."""

    def __init__(self, z_min: float, horizon: float = 0.1) -> None:
        self.z_min, self.horizon = z_min, horizon

    def rows(self, tick):
        """One damper row per gripper."""
        g = tick.n_grippers
        matrix = np.zeros((g, 6 * g))
        matrix[np.arange(g), 6 * np.arange(g) + 2] = -1.0
        rhs = (tick.origins[:, 2] - self.z_min) / self.horizon
        return Rows(matrix, rhs, tuple(f"floor[{k}]" for k in range(g)))


n = 9
u = np.linspace(0.0, 0.4, n)
gx, gy = np.meshgrid(u, u)
cloth = np.stack([gx.ravel(), gy.ravel(), np.full(n * n, 0.1)], axis=1)
nodes = [[0], [n * n - 1]]
poses = np.array([[*cloth[0], 0, 0, 0, 1], [*cloth[-1], 0, 0, 0, 1]], dtype=float)
down = np.tile([0.0, 0.0, -0.1], (n * n, 1))  # the task pulls every point down at 10 cm/s

plain = dr_qp.Controller(cloth, nodes, mode="qp", solver="osqp", formulation="constrained")
mine = dr_qp.Controller(
    cloth,
    nodes,
    mode="qp",
    solver="osqp",
    formulation="constrained",
    model=Softer(0.2),
    limits=[*plain.limits, Floor(z_min=0.099)],
)
for name, ctrl in (("library", plain), ("own model and floor", mine)):
    cmd = ctrl.step(cloth, poses, down)
    print(f"{name:20s} v_z {np.round(cmd.twists[:, 2], 4)} m/s   active {cmd.active_rows}")
