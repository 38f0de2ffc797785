"""Use dr_qp in a pipeline of your own: simulator, sensing, task and controller as plain stages.

A toy cloth (linear blend skinning of four grippers), the paper's sensing noise, the symmetry
task, a sphere on the way of a robot gripper, and the constrained QP.  The loop is the one of the
docs' page "Your own pipeline", which includes this file.

    python examples/own_pipeline.py                       # the docs' run
    python examples/own_pipeline.py --mode pinv --ticks 50
"""

import argparse

import numpy as np
from scipy.spatial.transform import Rotation

import dr_qp

parser = argparse.ArgumentParser(description="dr_qp in a pipeline of your own: a toy cloth, noise, an obstacle")
parser.add_argument("--nodes", type=int, default=9, help="nodes per cloth side (default 9)")
parser.add_argument("--ticks", type=int, default=101, help="control ticks at 50 Hz (default 101)")
parser.add_argument("--mode", default="qp", choices=dr_qp.MODES)
parser.add_argument("--formulation", default="constrained", choices=dr_qp.FORMULATIONS)
parser.add_argument("--solver", default="osqp", help="QP solver (QP mode)")
parser.add_argument("--seed", type=int, default=0, help="seed of the sensing noise")
# run as a script: the command line; included in the docs (and run by their tests): the defaults
args = parser.parse_args(None if __name__ == "__main__" else [])

# --- the object: an n x n cloth, 0.3 m square, hanging in the x-z plane around x = 0
n, side = args.nodes, 0.3
u = np.linspace(-side / 2, side / 2, n)
gx, gz = np.meshgrid(u, u + 0.5)  # node r * n + c at x = u[c], z = 0.5 + u[r]
rest = np.stack([gx.ravel(), np.zeros(n * n), gz.ravel()], axis=1)  # (81, 3), m

user = [n * (n - 1), 0]  # top-left and bottom-left corners, x < 0: the scripted user
robot = [n * n - 1, n - 1]  # top-right and bottom-right corners, x > 0: dr_qp's grippers
grippers = user + robot
start = rest[grippers]  # (4, 3) gripper origins at the start

# --- the toy simulator: linear blend skinning of the four grippers' rigid motions
blend = np.exp(-30.0 * dr_qp.rest_distances(rest, [[k] for k in grippers]))  # (81, 4)
blend /= blend.sum(axis=1, keepdims=True)


def toy_object(positions, quaternions):
    """(N, 3) node positions for gripper positions (4, 3) and quaternions (4, 4), xyzw."""
    rotations = Rotation.from_quat(quaternions)
    moved = np.stack([rotations[g].apply(rest - start[g]) + positions[g] for g in range(4)], axis=1)
    return np.einsum("ng,ngk->nk", blend, moved)


# --- the task: keep the robot's side the mirror image of the user's across the plane x = 0
plane = dr_qp.SymmetryPlane(point=[0.0, 0.0, 0.0], normal=[1.0, 0.0, 0.0])  # normal: robot side
task = dr_qp.SymmetryTask(rest, plane, gain=15.0)  # 1/s, about 1 / (3 ticks)

# --- an obstacle above the path of the top-right gripper
obstacle = dr_qp.Sphere(position=(0.15, 0.07, 0.69), radius=0.03)

rng = np.random.default_rng(args.seed)  # seeded sensing noise
noise_std = dr_qp.PAPER_NOISE_FRACTION * side  # 0.75 mm

# --- the controller: one constrained QP per tick, 6-DoF twists; it is told its sensor's noise and
#     its control period, so that noise does not fire the stretching term and rows
ctrl = dr_qp.Controller(
    rest,
    [[k] for k in robot],
    mode=args.mode,
    solver=args.solver if args.mode == "qp" else None,
    formulation=args.formulation,
    sensing_noise=noise_std,
    control_period=0.02,
)
positions = start.copy()
quaternions = np.tile([0.0, 0.0, 0.0, 1.0], (4, 1))
dt = 0.02  # control period, s (50 Hz)
closest = np.inf

for tick in range(args.ticks):
    if tick < args.ticks // 2:  # the user pulls their side towards +y at 10 cm/s for 1 s, then holds
        positions[:2, 1] += 0.1 * dt
    true_points = toy_object(positions, quaternions)  # simulator
    sensed = dr_qp.add_sensing_noise(true_points, noise_std, rng)  # sensing
    velocity, weights = task.command(sensed)  # task
    poses = np.hstack([positions[2:], quaternions[2:]])  # (2, 7)
    cmd = ctrl.step(sensed, poses, velocity, weights, obstacles=[obstacle])  # controller
    positions[2:] += cmd.twists[:, :3] * dt  # actuation
    spin = Rotation.from_rotvec(cmd.twists[:, 3:] * dt)
    quaternions[2:] = (spin * Rotation.from_quat(quaternions[2:])).as_quat()
    closest = min(closest, cmd.obstacle_distance.min())
    if tick % 20 == 0 or tick == args.ticks - 1:
        error = task.error(true_points)
        print(f"t = {tick * dt:4.2f} s   symmetry error {1e3 * error:4.1f} mm   active rows {cmd.active_rows}")

print(f"closest approach to the obstacle: {1e3 * closest:.1f} mm")
