"""Under Coulomb friction (or gear backlash): does a controller's arm come to rest (no stick-slip
limit cycle), and how far from the target? Each case of the rig suite's `rig-friction` family (or,
with ``--family rig-backlash``, of its backlash family), run 5 s past the move's end on MuJoCo;
prints per case the joints' largest speed and largest error over the last second and the final
error per joint, against the suite's settling band (0.01°).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/rig_friction.py [--family rig-backlash] controllers/rig_robust_2dof.npz [...]
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import dataclasses  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main():
    from flexsim.evaluation.cases import case_run
    from flexsim.evaluation.suite import load_suite
    from flexsim.sim.mujoco_loop import run_closed_loops

    args = sys.argv[1:]
    family = "rig-friction"
    if args[:1] == ["--family"]:
        family, args = args[1], args[2:]
    suite = load_suite(ROOT / "models" / "scenarios" / "rig.toml")
    cases = [dataclasses.replace(c, duration_s=c.move_time_s + 5.0) for c in suite.cases if c.family == family]
    if not cases:
        raise SystemExit(f"no family {family!r} in the rig suite")
    band = math.radians(0.01)
    key = "backlash_rad" if family == "rig-backlash" else "coulomb_nm"
    print(f"| controller | case | {key} | largest joint speed, last 1 s (rad/s) | largest error, last 1 s (mrad) | "
          "final error (mrad) | within 0.01° at the end |")
    print("|---|---|---|---|---|---|---|")
    for controller in args:
        runs = [case_run(controller, c, suite.arm_spec) for c in cases]
        for c, r in zip(cases, run_closed_loops(runs, linear_twin=False)):
            dt = 1.0 / c.rate_hz
            last = r.theta[-int(round(1.0 / dt)):]
            speed = np.abs(np.diff(last, axis=0)).max() / dt
            err = np.abs(r.theta[-1] - np.asarray(c.target_rad))
            worst = np.abs(last - np.asarray(c.target_rad)).max(axis=0)
            f = c.rig and __import__("json").loads(c.rig)["actuators"][key]
            print(f"| {Path(controller).stem} | {c.case_id} | {f} | {speed:.2g} | "
                  f"{1e3 * worst[0]:.3f} / {1e3 * worst[1]:.3f} | "
                  f"{1e3 * err[0]:.3f} / {1e3 * err[1]:.3f} | {'yes' if err.max() <= band else 'no'} |")


if __name__ == "__main__":
    main()
