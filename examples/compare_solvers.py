"""Compare the installed QP solvers on the same ticks: agreement with pinv mode and time per tick.

Each solver runs the paper QP and the constrained QP on one cloth, with an obstacle near one
gripper; the table gives the largest twist difference to pinv mode (the paper QP equals it to the
solver's tolerance; the constrained QP differs where its collision row binds) and the median
time of a tick.

    python examples/compare_solvers.py              # 15 x 15 nodes, 50 ticks per solver
    python examples/compare_solvers.py --nodes 9 --ticks 5
"""

import argparse
import statistics
import time

import numpy as np

import dr_qp

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--nodes", type=int, default=15, help="nodes per cloth side (default 15)")
parser.add_argument("--ticks", type=int, default=50, help="ticks timed per solver (default 50)")
args = parser.parse_args()

n = args.nodes
u = np.linspace(0.0, 0.4, n)
gx, gy = np.meshgrid(u, u)
cloth = np.stack([gx.ravel(), gy.ravel(), np.zeros(n * n)], axis=1)  # a flat cloth, m
nodes = [[0], [n * n - 1]]
poses = np.array([[*cloth[0], 0, 0, 0, 1], [*cloth[-1], 0, 0, 0, 1]], dtype=float)
poses[:, 2] += 0.005
velocity = np.tile([0.05, 0.02, 0.01], (n * n, 1))  # m/s
wall = dr_qp.Box(position=(0.4 + 0.015 + 0.006 + 0.02, 0.4, 0.0), half_extents=(0.02, 0.1, 0.1))  # 6 mm away

reference = dr_qp.Controller(cloth, nodes).step(cloth, poses, velocity, obstacles=[wall]).twists
print(f"{'solver':10s} {'formulation':12s} {'|twist - pinv| max':>19s} {'tick (ms)':>10s}  active rows")
for solver in dr_qp.available_solvers():
    for formulation in dr_qp.FORMULATIONS:
        ctrl = dr_qp.Controller(cloth, nodes, mode="qp", solver=solver, formulation=formulation)
        times = []
        for _ in range(args.ticks):
            start = time.perf_counter()
            cmd = ctrl.step(cloth, poses, velocity, obstacles=[wall])
            times.append(time.perf_counter() - start)
        difference = float(np.abs(cmd.twists - reference).max())
        print(
            f"{solver:10s} {formulation:12s} {difference:19.1e} {1e3 * statistics.median(times):10.3f}  {cmd.active_rows}"
        )
