"""Benchmark: cost of the free MuJoCo arm (not a test; run by hand).

    .venv/bin/python bench/bench_mujoco.py [--seconds 2]

For 10 and 20 segments per link, with the automatic timestep: microseconds per physics step and
simulated seconds per wall second, stepping in C through mujoco.rollout (bare, and through
MujocoArm.simulate keeping every step's signals) and, for reference, a plain Python loop of mj_step. Ratios come from one run, so a noisy machine affects both alike.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # before numpy loads: 2 cores oversubscribe
os.environ.setdefault("OMP_NUM_THREADS", "1")


import argparse
import time

import mujoco
import mujoco.rollout
import numpy as np

from flexsim.model.mujoco_arm import MujocoArm
from flexsim.model.spec import load_arm_spec


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0, help="simulated seconds per case")
    args = parser.parse_args()
    spec = load_arm_spec()
    print(f"{'segments':>8} {'DOF':>4} {'timestep (s)':>12} {'rollout us/step':>16} {'+ signals us/step':>18} "
          f"{'mj_step loop us/step':>21} {'sim s / wall s':>14}")
    for n in (10, 20):
        arm = MujocoArm.from_spec(spec, n)
        lin = arm.linearize()
        q0 = lin.qpos + 1e-3 * lin.shapes[:, 0] / np.abs(lin.shapes[:, 0]).max()
        steps = int(args.seconds / arm.timestep_s)
        tau = np.zeros((steps, 2))
        arm.simulate(tau[:100], arm.timestep_s, qpos0=q0)          # warm up
        state0 = arm.state_of(q0)
        t0 = time.perf_counter()
        mujoco.rollout.rollout(arm.model, mujoco.MjData(arm.model), state0[None], tau[None])
        wall_rollout = time.perf_counter() - t0
        t0 = time.perf_counter()
        arm.simulate(tau, arm.timestep_s, qpos0=q0)                 # every step kept, with signals
        wall_signals = time.perf_counter() - t0
        m, d = arm.model, mujoco.MjData(arm.model)
        d.qpos[:] = q0
        t0 = time.perf_counter()
        for _ in range(steps):
            mujoco.mj_step(m, d)
        wall_loop = time.perf_counter() - t0
        print(f"{n:>8} {m.nv:>4} {arm.timestep_s:>12.3g} {1e6 * wall_rollout / steps:>16.2f} "
              f"{1e6 * wall_signals / steps:>18.2f} {1e6 * wall_loop / steps:>21.2f} {args.seconds / wall_rollout:>14.2f}")


if __name__ == "__main__":
    main()
