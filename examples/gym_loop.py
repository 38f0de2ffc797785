"""A Gymnasium loop on the collaborative fold: ``dr_qp/CollabFold-v0``, one episode.

With ``--agent user`` (default) the policy moves the user's grippers and dr_qp keeps the cloth
symmetric; the policy here is the scripted storyboard (``StoryboardPolicy``).  With
``--agent robot`` the policy moves the autonomous grippers in dr_qp's place while the user
follows the storyboard; ``--policy dr_qp`` uses dr_qp's controller as that policy,
``--policy zero`` holds the autonomous grippers still (the user's fold then over-stretches
the cloth), ``--policy random`` samples the action space.

    python examples/gym_loop.py                       # 9 x 9 nodes, the storyboard
    python examples/gym_loop.py --agent robot --policy dr_qp --nodes 7
"""

import argparse
import time

import gymnasium
import numpy as np

parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
parser.add_argument("--nodes", type=int, default=9, help="nodes per cloth side, odd (default 9)")
parser.add_argument("--agent", choices=("user", "robot"), default="user", help="the side the policy drives")
parser.add_argument(
    "--policy",
    choices=("storyboard", "dr_qp", "zero", "random"),
    default=None,
    help="default: storyboard for --agent user, dr_qp for --agent robot",
)
parser.add_argument("--noise", type=float, default=0.0, help="sensing noise, m (the paper: 0.00125)")
parser.add_argument("--seed", type=int, default=0)
args = parser.parse_args()
policy_name = args.policy or ("storyboard" if args.agent == "user" else "dr_qp")

# gymnasium 1.x loads no plugins: the "module:" prefix imports dr_qp_sim.gym_env, which registers the id
env = gymnasium.make("dr_qp_sim.gym_env:dr_qp/CollabFold-v0", nodes=args.nodes, agent=args.agent, noise=args.noise)
obs, info = env.reset(seed=args.seed)
env.action_space.seed(args.seed)

from dr_qp_sim.gym_env import DrQPPolicy, StoryboardPolicy  # noqa: E402 (registered above)

if policy_name == "storyboard":
    policy = StoryboardPolicy(env)
elif policy_name == "dr_qp":
    policy = DrQPPolicy(env)
elif policy_name == "zero":
    policy = lambda obs: np.zeros(env.action_space.shape)  # noqa: E731
else:
    policy = lambda obs: env.action_space.sample()  # noqa: E731

episode_return, steps, wall = 0.0, 0, []
while True:
    action = policy(obs)
    t0 = time.perf_counter()
    obs, reward, terminated, truncated, info = env.step(action)
    wall.append(time.perf_counter() - t0)
    episode_return += reward
    steps += 1
    for event in info["events"]:
        print(f"t = {info['time']:5.2f} s  {event}")
    if steps % 150 == 0 or terminated or truncated:
        print(
            f"t = {info['time']:5.2f} s  {info['phase']:9s}  symmetry error {100 * info['symmetry_error_fraction']:5.2f} % "
            f"of the side  normalized performance {info['normalized_performance']:6.3f}  "
            f"largest stretch {info['max_stretch']:.3f}"
        )
    if terminated or truncated:
        break
env.close()
end = "success" if info["success"] else "over-stretch" if info["overstretched"] else "time limit"
print(f"{args.agent} side, {policy_name} policy, {args.nodes} x {args.nodes} nodes: {steps} steps, ended by {end}")
print(f"return {episode_return:.3f}, final normalized performance {info['normalized_performance']:.3f}")
print(f"median step {1e3 * float(np.median(wall)):.2f} ms")
