"""Benchmark: how fast `flexsim evaluate` turns cases into rows (not a test; run by hand).

    .venv/bin/python bench/bench_evaluate.py [--runs 64] [--workers 2] [--batch 16]

Prints, all measured in this one run (OPENBLAS_NUM_THREADS=1, set before numpy loads):

1. lock-step batch cost as a ratio to the bare ``mj_step`` cost of the same physics steps (one
   C call per arm, ``mj_step(m, d, nstep=N)``), single thread: the loop alone, then with the linear
   twin and the row's metrics (what ``evaluate`` does per case); the three interleaved, best of
   ``--repeat`` each;
2. runs per hour of 5 s manoeuvres through ``evaluate`` on ``--workers`` processes (accurate
   physics, the recommended controller), and what 1,000 runs would take;
3. the same with ``--fast`` (MuJoCo ``discrete`` at 1 ms, ``--fast-controller``, by default the
   H2 design: the fast path refuses the recommended design, see the README) and its measured
   error against the accurate path;
4. ``flexsim run`` of a 3 s manoeuvre end to end (a fresh process: imports, model build, run,
   recording) against its in-process loop (``run_closed_loop`` — MuJoCo loop, linear twin,
   metrics — timed inside a fresh process, first call, as the command makes it), and
   ``flexsim --help``. Best of 3 (5 for --help).

Each manoeuvre is a 5 s rest-to-rest move (quintic, 1 s) from a seeded spread of workspace
configurations on the motor preset (models/two_link_motors.toml), 1 kHz control.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # before numpy loads: 2 cores oversubscribe
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import logging  # noqa: E402
import math  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from flexsim.evaluation import evaluate, fast_path_error  # noqa: E402
from flexsim.evaluation.cases import case_run  # noqa: E402
from flexsim.evaluation.runner import case_rows  # noqa: E402
from flexsim.evaluation.suite import suite_from_dict  # noqa: E402
from flexsim.resources import PROJECT_ROOT  # noqa: E402
from flexsim.sim.mujoco_loop import prepare_run, run_closed_loops  # noqa: E402

ROOT = PROJECT_ROOT
EXE = Path(sys.executable).with_name("flexsim")


def five_second_suite(n, seed=11):
    """``n`` 5 s moves: start θ2 spread over ±150°, moves of 5–30° (seeded)."""
    rng = np.random.default_rng(seed)
    moves = []
    for _ in range(n):
        th1, th2 = rng.uniform(-60, 60), rng.uniform(-150, 150)
        d1, d2 = rng.uniform(5, 30) * rng.choice([-1, 1]), rng.uniform(5, 30)
        moves.append([[round(th1, 2), round(th2, 2)], [round(th1 + d1, 2), round(th2 - math.copysign(d2, th2), 2)]])
    return suite_from_dict({"suite": {"name": "bench-5s", "seed": seed, "duration_s": 5.0},
                            "family": [{"name": "moves", "kind": "move", "move_time_s": 1.0, "moves_deg": moves}]},
                           root=ROOT)


def bare_cost(runs):
    """Seconds of bare physics: each arm's steps in one C call, from its start state."""
    total = 0.0
    for run in runs:
        inputs = prepare_run(run)
        m = inputs.arm.model
        d = mujoco.MjData(m)
        d.qpos[:] = inputs.start_qpos
        mujoco.mj_forward(m, d)
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, nstep=inputs.nsamples * inputs.substeps)
        total += time.perf_counter() - t0
    return total


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=64, help="5 s manoeuvres per throughput measurement")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--batch", type=int, default=16)
    parser.add_argument("--repeat", type=int, default=3, help="interleaved repeats of part 1 (best of each)")
    parser.add_argument("--controller", default=str(ROOT / "controllers" / "recommended.npz"))
    parser.add_argument("--fast-controller", default=str(ROOT / "controllers" / "h2.npz"))
    args = parser.parse_args()
    logging.getLogger("flexsim.mujoco").setLevel(logging.ERROR)
    print(f"machine: {os.cpu_count()} cores; OPENBLAS_NUM_THREADS={os.environ['OPENBLAS_NUM_THREADS']}")

    # 1. Lock-step batch against bare mj_step, single thread.
    suite = five_second_suite(args.batch)
    runs = [case_run(args.controller, c, suite.arm_spec) for c in suite.cases]
    # Interleaved, best of --repeat each: this machine's speed drifts within minutes.
    t_bare = t_loop = t_rows = math.inf
    for _ in range(args.repeat):
        t_bare = min(t_bare, bare_cost(runs))
        t_loop = min(t_loop, timed(lambda: run_closed_loops(runs, linear_twin=False))[0])
        t_rows = min(t_rows, timed(lambda: case_rows([(args.controller, c) for c in suite.cases],
                                                     suite.arm_spec))[0])
    steps = sum(prepare_run(r).nsamples * prepare_run(r).substeps for r in runs)
    print(f"1. lock-step batch of {len(runs)} × 5 s arms ({steps} physics steps, {1e6 * t_bare / steps:.1f} µs each "
          f"bare), one thread:")
    print(f"   loop alone                      {t_loop:6.2f} s = {t_loop / t_bare:.2f}× bare mj_step (target ≤ 1.3×)")
    print(f"   + linear twin and metrics (rows) {t_rows:6.2f} s = {t_rows / t_bare:.2f}× bare mj_step")

    # 2. and 3. Throughput through evaluate on worker processes.
    suite = five_second_suite(args.runs)
    tmp = Path(tempfile.mkdtemp(prefix="flexsim-bench-"))
    try:
        t_acc, rows = timed(lambda: evaluate([args.controller], suite, tmp / "acc", workers=args.workers,
                                             batch=args.batch))
        ok = sum(r["success"] for r in rows)
        per_h = 3600 * len(rows) / t_acc
        print(f"2. accurate: {len(rows)} runs of 5 s on {args.workers} processes in {t_acc:.1f} s → {per_h:,.0f} runs/h; "
              f"1,000 runs ≈ {1000 / per_h * 60:.1f} min (target ≤ 10 min); {ok}/{len(rows)} succeeded "
              f"({Path(args.controller).stem})")
        # The floor: bare mj_step of the same runs, split over the same number of processes.
        from concurrent.futures import ProcessPoolExecutor
        all_runs = [case_run(args.controller, c, suite.arm_spec) for c in suite.cases]
        parts = [all_runs[i::args.workers] for i in range(args.workers)]
        with ProcessPoolExecutor(args.workers) as pool:
            t_floor = max(pool.map(bare_cost, parts))       # the processes step concurrently: the slower one
        print(f"   bare mj_step of the same {len(all_runs)} runs on {args.workers} processes: {t_floor:.1f} s → "
              f"1,000 runs ≈ {1000 * t_floor / len(all_runs) / 60:.1f} min: the physics floor of the accurate path")
        fast_err = fast_path_error(args.fast_controller, suite)
        t_fast, rows_f = timed(lambda: evaluate([args.fast_controller], suite, tmp / "fast", workers=args.workers,
                                                batch=args.batch, fast=True))
        per_h_f = 3600 * len(rows_f) / t_fast
        rows_a = case_rows([(args.fast_controller, c) for c in suite.cases[:8]], suite.arm_spec)
        same = sum(a["success"] == f["success"] for a, f in zip(rows_a, rows_f[:8]))
        print(f"3. --fast: {len(rows_f)} runs in {t_fast:.1f} s → {per_h_f:,.0f} runs/h; 1,000 runs ≈ "
              f"{1000 / per_h_f * 60:.1f} min (target ≤ 4 min) ({Path(args.fast_controller).stem})")
        print(f"   fast-path error on {', '.join(fast_err['cases'])}: joint angles {fast_err['max_theta_diff_rad']:.2g} rad, "
              f"tip deflection {100 * fast_err['max_tip_diff_rel']:.2g} % of its peak, settling "
              f"{fast_err['max_settling_diff_s']:.2g} s; same outcome on {same}/8 cases re-run accurately")
        rec_err = fast_path_error(args.controller, suite)
        print(f"   {Path(args.controller).stem} on the fast path: outcomes agree: {rec_err['agree']} "
              f"(joint angles differ by {rec_err['max_theta_diff_rad']:.2g} rad)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)

    # 4. Start-up: flexsim run end to end against in-process; --help.
    out = Path(tempfile.mkdtemp(prefix="flexsim-bench-")) / "run.rrd"
    cmd = [str(EXE), "run", "--controller", args.controller, "--duration", "3", "--out", str(out)]
    env = dict(os.environ, OPENBLAS_NUM_THREADS="1")
    t_cli = min(timed(lambda: subprocess.run(cmd, stdout=subprocess.DEVNULL, env=env, check=True))[0]
                for _ in range(3))
    # "Its in-process loop": run_closed_loop (MuJoCo loop, linear twin, metrics) timed inside a fresh
    # process, first call, as `flexsim run` makes it — everything but start-up, imports and recording.
    probe = f"""
import time, math
from flexsim.io.controller_files import read_controller, run_arm_spec_path
from flexsim.model.mujoco_arm import MujocoArm
from flexsim.sim.mujoco_loop import Reference, RunOptions, run_closed_loop
from flexsim.model.spec import load_arm_spec
from flexsim.cli import build_parser
from flexsim.cli.run import _reference_from_args
args = build_parser().parse_args(["run", "--controller", {str(args.controller)!r}, "--duration", "3"])
K, record = read_controller(args.controller)
spec = load_arm_spec(run_arm_spec_path(record))
arm = MujocoArm.from_spec(spec)
t0 = time.perf_counter()
run_closed_loop(spec, arm, K, _reference_from_args(spec, args), RunOptions(duration_s=3.0))
print(time.perf_counter() - t0)
"""
    t_loop = min(float(subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env,
                                      check=True).stdout.split()[-1]) for _ in range(3))
    t_help = min(timed(lambda: subprocess.run([str(EXE), "--help"], stdout=subprocess.DEVNULL, env=env,
                                              check=True))[0] for _ in range(5))
    print(f"4. flexsim run, 3 s manoeuvre: end to end {t_cli:.2f} s = {t_cli / t_loop:.2f}× its in-process loop "
          f"({t_loop:.2f} s: run_closed_loop's first call in a fresh process; target ≤ 2×)")
    print(f"   flexsim --help {t_help:.2f} s (target ≤ 0.5 s)")
    probe = ("import sys, flexsim.cli, flexsim.io.controller_files, flexsim.sim.mujoco_loop, flexsim.io.record; "
             "print(' '.join(m for m in ('control', 'cvxpy', 'clarabel', 'matplotlib') if m in sys.modules))")
    loaded = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env).stdout.strip()
    print(f"   modules a run imports among control, cvxpy, clarabel, matplotlib: {loaded or 'none'}")
    shutil.rmtree(out.parent, ignore_errors=True)


if __name__ == "__main__":
    main()
