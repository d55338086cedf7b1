"""The committed controllers side by side: robustness over the 132-point grid on each preset,
damping and slowest pole at the nominal point, and a MuJoCo manoeuvre — the README's table.

    .venv/bin/python bench/bench_controllers.py [--json]

Everything is on the spec's own full-order FEM (no added damping) and on MuJoCo (10 segments);
sampled means 1 kHz, exact ZOH plant, Tustin controller, as `flexsim run` closes the loop.
BLAS is pinned to one thread (set before numpy loads).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import json  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from flexsim.io.controller_files import load_controller  # noqa: E402
from flexsim.errors import SimulationDiverged  # noqa: E402
from flexsim.linear.loop_analysis import GridSpec, analyze_loop, robustness_grid  # noqa: E402
from flexsim.model.mujoco_arm import MujocoArm  # noqa: E402
from flexsim.sim.mujoco_loop import Reference, RunOptions, run_closed_loop  # noqa: E402
from flexsim.model.spec import DAMPED_ARM_SPEC_PATH, DEFAULT_ARM_SPEC_PATH, MOTORS_ARM_SPEC_PATH, load_arm_spec  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CONTROLLERS = ["recommended", "pd", "h2", "hinf", "mixed_n5"]
RATE = 1000.0


def main():
    presets = {"undamped": load_arm_spec(DEFAULT_ARM_SPEC_PATH), "damped": load_arm_spec(DAMPED_ARM_SPEC_PATH),
               "motors": load_arm_spec(MOTORS_ARM_SPEC_PATH)}
    arm = MujocoArm.from_spec(presets["motors"])
    rows = []
    t0 = time.perf_counter()
    for name in CONTROLLERS:
        K, record = load_controller(ROOT / "controllers" / f"{name}.npz")
        row = {"controller": name, "method": record.get("method")}
        for preset, spec in presets.items():
            rep = robustness_grid(spec, K, GridSpec(), rate_hz=RATE if preset in ("damped", "motors") else None)
            c = rep.summary("continuous")
            row[f"continuous_{preset}"] = c["stable"]
            if preset in ("damped", "motors"):
                s = rep.summary("sampled")
                row[f"sampled_{preset}"] = s["stable"]
                if preset == "motors":
                    row["min_zeta12_sampled_motors"] = s["min_zeta_flex12"]
                    row["slowest_sampled_motors"] = s["max_pole_real"]
        a = analyze_loop(presets["motors"], K, RATE, theta_rad=(math.pi / 6, math.pi / 3))
        row.update(nominal_stable=a.stable, zeta1=a.zeta_flex[0], zeta2=a.zeta_flex[1], slowest=a.max_pole_real)
        ref = Reference((0.0, 0.0), (math.radians(30), math.radians(30)), "quintic", 1.0)
        try:
            r = run_closed_loop(presets["motors"], arm, K, ref, RunOptions(duration_s=2.5, rate_hz=RATE),
                                linear_twin=False)
            m = r.metrics
            settle = [m[j]["settling_time_2pct_s"] for j in ("theta1", "theta2")]
            row.update(mujoco="ok", settling_s=None if None in settle else max(settle),
                       final_error_rad=float(np.abs(r.reference[-1] - r.theta[-1]).max()),
                       residual_tip_mm=1e3 * m["tip"]["residual_peak_m"],
                       peak_torque_nm=float(np.abs(r.torque).max()))
        except SimulationDiverged as exc:
            row.update(mujoco=f"diverged at {exc.time_s[-1] if exc.time_s is not None and len(exc.time_s) else 0:.2f} s")
        rows.append(row)
        print(f"  {name}: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    if "--json" in sys.argv:
        print(json.dumps(rows, indent=2))
        return
    f = lambda x, spec=".3g": "—" if x is None else format(x, spec)  # noqa: E731
    print("| controller | continuous undamped / damped / motors (of 132) | sampled 1 kHz damped / motors | "
          "min ζ1,2 sampled motors | slowest pole sampled motors (1/s) | nominal ζ1 / ζ2 | nominal slowest (1/s) | "
          "MuJoCo 0→30°/30°: 2 % settling (s) | final error (rad) | residual tip (mm) | peak torque (N·m) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        mj = (f"{f(r.get('settling_s'))} | {f(r.get('final_error_rad'), '.1e')} | {f(r.get('residual_tip_mm'))} | "
              f"{f(r.get('peak_torque_nm'))}") if r["mujoco"] == "ok" else f"{r['mujoco']} | | |"
        print(f"| {r['controller']} | {r['continuous_undamped']} / {r['continuous_damped']} / {r['continuous_motors']} | "
              f"{r['sampled_damped']} / {r['sampled_motors']} | {f(r['min_zeta12_sampled_motors'])} | "
              f"{f(r['slowest_sampled_motors'])} | "
              f"{f(r['zeta1'])} / {f(r['zeta2'])}{'' if r['nominal_stable'] else ' (unstable)'} | {f(r['slowest'])} | {mj} |")
    print(f"\n({time.perf_counter() - t0:.0f} s; full-order FEM of each preset with its own damping; MuJoCo: motor "
          f"preset, 10 segments, 1 kHz; OPENBLAS_NUM_THREADS=1)")


if __name__ == "__main__":
    main()
