"""Benchmark: a 5 s closed-loop manoeuvre on MuJoCo against bare physics of the same length (not
a test; run by hand).

    .venv/bin/python bench/bench_closed_loop.py [--controller controllers/mixed_n5.npz] [--repeat 3]

Bare physics is the same number of mj_step calls on the same model, timed two ways: one C call
(``mj_step(m, d, nstep=N)``) and a Python loop of single steps. The closed loop is timed without
and with its post-processing (shapes, linear FEM twin, metrics) and its .rrd recording. Ratios
are of the best of ``--repeat`` runs, all measured in this one process.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # before numpy loads: 2 cores oversubscribe
os.environ.setdefault("OMP_NUM_THREADS", "1")


import argparse
import math
import tempfile
import time
from pathlib import Path

import mujoco

from flexsim.io.controller_files import load_controller
from flexsim.model.mujoco_arm import MujocoArm
from flexsim.io.record import record_run
from flexsim.sim.mujoco_loop import Reference, RunOptions, run_closed_loop
from flexsim.model.spec import DAMPED_ARM_SPEC_PATH, load_arm_spec


def best(fn, repeat):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--controller", default="controllers/mixed_n5.npz")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--duration", type=float, default=5.0)
    args = parser.parse_args()
    spec = load_arm_spec(DAMPED_ARM_SPEC_PATH)
    K, _ = load_controller(args.controller)
    arm = MujocoArm.from_spec(spec).for_sample_period(1e-3)
    th0 = spec.initial_angles_rad
    ref = Reference(th0, (th0[0] + math.radians(30), th0[1] + math.radians(30)), "quintic", 1.0)
    nsteps = int(round(args.duration / 1e-3)) * arm.substeps(1e-3)
    m = arm.model

    def bare_c():
        d = mujoco.MjData(m)
        d.qpos[:] = arm.rest_qpos()
        mujoco.mj_step(m, d, nstep=nsteps)

    def bare_python():
        d = mujoco.MjData(m)
        d.qpos[:] = arm.rest_qpos()
        for _ in range(nsteps):
            mujoco.mj_step(m, d)

    opts = RunOptions(duration_s=args.duration)
    loop_only = lambda: run_closed_loop(spec, arm, K, ref, opts, linear_twin=False)  # noqa: E731
    tmp = Path(tempfile.mkdtemp())
    full = lambda: record_run(run_closed_loop(spec, arm, K, ref, opts), tmp / "bench.rrd")  # noqa: E731
    t_c, t_py = best(bare_c, args.repeat), best(bare_python, args.repeat)
    t_loop, t_full = best(loop_only, args.repeat), best(full, args.repeat)
    print(f"{args.duration:g} s manoeuvre, {nsteps} physics steps of {arm.timestep_s:.3g} s, 1 kHz control")
    print(f"  bare physics, one C call         {t_c:7.3f} s   real-time factor {args.duration / t_c:6.2f}")
    print(f"  bare physics, Python mj_step loop {t_py:6.3f} s   real-time factor {args.duration / t_py:6.2f}")
    print(f"  closed loop (controller in loop) {t_loop:7.3f} s   {t_loop / t_c:5.2f}x bare C   "
          f"{t_loop / t_py:5.2f}x Python loop   real-time factor {args.duration / t_loop:6.2f}")
    print(f"  ... + twin, metrics, recording   {t_full:7.3f} s   {t_full / t_c:5.2f}x bare C   "
          f"{t_full / t_py:5.2f}x Python loop   real-time factor {args.duration / t_full:6.2f}")


if __name__ == "__main__":
    main()
