"""Benchmark: the Gymnasium environment and controller objects against the closed-loop engine (not
a test; run by hand).

    .venv/bin/python bench/bench_env.py [--repeat 3] [--arms 16]

Prints, from one process (ratios of the best of ``--repeat``; OPENBLAS_NUM_THREADS=1, one thread):

- one ``FlexibleArm-v0`` step (a fixed action; the raw env and the ``gymnasium.make`` one with its
  checker wrappers) and one step with the recommended controller as the policy, against the
  engine's cost per sample of the same case alone (``run_lockstep``, the recommended controller);
- the vector environment's arm-samples per second at ``--arms`` arms against the engine's lock-step
  batch of the same cases;
- a Python-callable controller (the recommended controller's sampled law, written as a function)
  against the linear path, in the engine.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # before numpy loads: 2 cores oversubscribe
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse
import time

import gymnasium as gym
import numpy as np

import flexsim.envs  # noqa: F401  (registers the environment)
from flexsim.linear.control_laws import ControlLaw, LinearLaw
from flexsim.io.controller_files import read_controller
from flexsim.envs.policy import ControllerPolicy
from flexsim.evaluation.cases import case_run
from flexsim.sim.lockstep import run_lockstep
from flexsim.sim.mujoco_loop import ClosedLoopRun, prepare_run

CONTROLLER = "controllers/robust.npz"          # a feedback file (the recommended one shapes its reference)
CASE = "moves-005"


def best(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


class _ByHand(ControlLaw):
    """The recommended controller's sampled law as plain Python: x' = Ad x + Bd y, u = Cd x + Dd y."""

    reads_v_tip = True

    def __init__(self, K):
        self.K = K

    def reset(self, sample_period_s):
        law = LinearLaw(self.K)
        law.reset(sample_period_s)
        self.Ad, self.Bd, self.Cd, self.Dd = law.matrices
        self.x = np.zeros(self.Ad.shape[0])

    def update(self, m):
        y = np.array([m["error_rad"][0], m["error_rad"][1], m["v_tip_m"]])
        u = self.Cd @ self.x + self.Dd @ y
        self.x = self.Ad @ self.x + self.Bd @ y
        return u


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--arms", type=int, default=16)
    args = parser.parse_args()

    raw = gym.make("flexsim/FlexibleArm-v0").unwrapped
    wrapped = gym.make("flexsim/FlexibleArm-v0")
    obs, info = raw.reset(options={"case": CASE})
    case = raw.episode.case
    n = raw.episode.nsamples
    run = case_run(CONTROLLER, case, raw.suite.arm_spec)

    def engine():
        run_lockstep([prepare_run(run)])

    def episode(env, policy=None):
        def go():
            o, info = env.reset(options={"case": CASE})
            if policy is not None:
                policy.reset(info["sample_period_s"])
            a = np.zeros(2)
            for _ in range(n):
                o = env.step(policy(o) if policy is not None else a)[0]
        return go

    t_engine = best(engine, args.repeat) / n
    t_raw = best(episode(raw), args.repeat) / n
    t_wrapped = best(episode(wrapped), args.repeat) / n
    t_policy = best(episode(raw, ControllerPolicy(CONTROLLER)), args.repeat) / n
    print(f"engine, one arm ({CASE}, {n} samples):     {1e6 * t_engine:8.1f} µs per sample")
    print(f"env step, fixed action (raw env):          {1e6 * t_raw:8.1f} µs  ratio {t_raw / t_engine:.2f} (target <= 1.2)")
    print(f"env step, fixed action (gymnasium.make):   {1e6 * t_wrapped:8.1f} µs  ratio {t_wrapped / t_engine:.2f}")
    print(f"env step + recommended controller policy:  {1e6 * t_policy:8.1f} µs  ratio {t_policy / t_engine:.2f}")

    # --- vector environment against the lock-step batch -------------------------------------------
    cases = [c for c in raw.suite.cases if c.family in ("moves", "workspace")][:args.arms]
    cases = (cases * (args.arms // len(cases) + 1))[:args.arms]
    vec = gym.make_vec("flexsim/FlexibleArm-v0", num_envs=args.arms, vectorization_mode="vector_entry_point")
    steps = min(c.duration_s * c.rate_hz for c in cases)
    steps = int(steps)
    batch = [case_run(CONTROLLER, c, raw.suite.arm_spec) for c in cases]

    def lockstep():
        run_lockstep([prepare_run(r) for r in batch])

    def vector():
        vec.reset(options={"cases": [c.case_id for c in cases]})
        a = np.zeros((args.arms, 2))
        for _ in range(steps):
            vec.step(a)

    samples = sum(int(round(c.duration_s * c.rate_hz)) for c in cases)
    thr_lock = samples / best(lockstep, args.repeat)
    thr_vec = args.arms * steps / best(vector, args.repeat)
    print(f"lock-step batch, {args.arms} arms:                {thr_lock:9.0f} arm-samples/s")
    print(f"vector env, {args.arms} arms:                     {thr_vec:9.0f} arm-samples/s  ratio {thr_vec / thr_lock:.2f} "
          f"(target >= 0.9)")

    # --- a Python-callable controller against the linear path -------------------------------------
    K, _ = read_controller(CONTROLLER)
    by_hand = ClosedLoopRun(run.spec, run.arm, _ByHand(K), run.reference, run.options)
    t_callable = best(lambda: run_lockstep([prepare_run(by_hand)]), args.repeat) / n
    print(f"engine with a Python-callable controller:  {1e6 * t_callable:8.1f} µs per sample  ratio "
          f"{t_callable / t_engine:.2f} (target <= 1.5)")


if __name__ == "__main__":
    main()
