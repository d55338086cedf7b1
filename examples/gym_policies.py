"""The flexible arm as a Gymnasium environment: the recommended controller wrapped as a policy (the
baseline a learned policy must beat) against a random policy, on the same cases.

    .venv/bin/python examples/gym_policies.py [--episodes 3] [--families moves,noise]

Prints each episode's return (the sum of the rewards: tracking error, tip vibration and effort, each
−dt·weight·square) and how it ended. Install the environment with ``pip install "flexsim[gym]"``.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse

import gymnasium as gym
import numpy as np

import flexsim.envs  # noqa: F401  (registers flexsim/FlexibleArm-v0)
from flexsim.envs.policy import ControllerPolicy
from flexsim.resources import CONTROLLERS_DIR


def episode(env, policy, seed):
    obs, info = env.reset(seed=seed)
    if hasattr(policy, "reset"):
        policy.reset(info["sample_period_s"])
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += reward
        steps += 1
        if terminated or truncated:
            return info["case_id"], total, steps, "diverged" if terminated else "time limit"


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=3)
    parser.add_argument("--families", default="moves,noise", help="suite families to draw cases from")
    args = parser.parse_args()
    env = gym.make("flexsim/FlexibleArm-v0", families=args.families.split(","))
    # the recommended controller shapes its reference in the engine; here the case gives the reference
    recommended = ControllerPolicy(CONTROLLERS_DIR / "recommended.npz", feedback_only=True)
    rng = np.random.default_rng(0)
    budget = env.action_space.high

    def random_policy(obs):
        return rng.uniform(-0.02, 0.02, 2) * budget / budget.max()

    print(f"{'policy':<12} {'case':<14} {'return':>12} {'steps':>6}  end")
    for name, policy in (("recommended", recommended), ("random", random_policy)):
        for seed in range(args.episodes):
            case, total, steps, end = episode(env, policy, seed)
            print(f"{name:<12} {case:<14} {total:12.4f} {steps:6d}  {end}")
    env.close()


if __name__ == "__main__":
    main()
