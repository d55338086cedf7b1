"""A gain-scheduled controller: two H∞ designs of the paper's method (LMI, Eq. 19) at θ2 = −60° and
θ2 = +60°, blended on the measured elbow angle, moving the elbow across its range on MuJoCo.

    .venv/bin/python examples/scheduled.py [--out runs/scheduled.rrd]

Each design is the paper's mixed-sensitivity H∞ controller of the damped preset linearized at its
own configuration (about 4 s each). The recording shows the scheduling signal and the weights
beside the joint angles, tip deflection and torques.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import dataclasses
import math
import time

from flexsim.design.arm_synthesis import synthesize
from flexsim.linear.control_laws import GainScheduledLaw
from flexsim.design.weighted import load_design_spec
from flexsim.model.mujoco_arm import MujocoArm
from flexsim.io.record import record_run
from flexsim.sim.mujoco_loop import Reference, RunOptions, run_closed_loop
from flexsim.model.spec import DAMPED_ARM_SPEC_PATH, load_arm_spec

POINTS_DEG = (-60.0, 60.0)


def scheduled_law(spec, design, say=print):
    """The two designs, each at its own θ2, blended on the measured θ2; ``say`` tells each step."""
    designs = []
    for i, p in enumerate(POINTS_DEG):
        say(f"[{i + 1}/{len(POINTS_DEG) + 1}] H∞ design at θ2 = {p:+.0f}° (LMI, about 4 s) …")
        t0 = time.perf_counter()
        designs.append(synthesize(dataclasses.replace(spec, initial_angles_rad=(spec.initial_angles_rad[0],
                                                                                math.radians(p))),
                                  design, "hinf", name=f"hinf_theta2_{p:+.0f}"))
        say(f"      γ = {designs[-1].record['gamma']:.4g} in {time.perf_counter() - t0:.1f} s")
    return GainScheduledLaw([d.controller for d in designs], [math.radians(p) for p in POINTS_DEG], signal="theta2",
                            name="hinf_scheduled")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/scheduled.rrd")
    parser.add_argument("--duration", type=float, default=3.0)
    parser.add_argument("--flexible-modes", type=int, default=6,
                        help="flexible modes in each design model (default 6, the design spec's)")
    args = parser.parse_args()
    spec = load_arm_spec(DAMPED_ARM_SPEC_PATH)
    law = scheduled_law(spec, dataclasses.replace(load_design_spec(), flexible_modes=args.flexible_modes),
                        say=lambda text: print(text, flush=True))
    th1 = spec.initial_angles_rad[0]
    ref = Reference((th1, math.radians(POINTS_DEG[0])), (th1, math.radians(POINTS_DEG[1])), "quintic", 1.5)
    print(f"[3/3] {args.duration:g} s on MuJoCo, the law blending the two on the measured θ2 …", flush=True)
    t0 = time.perf_counter()
    result = run_closed_loop(spec, MujocoArm.from_spec(spec), law, ref, RunOptions(duration_s=args.duration))
    print(f"      {time.perf_counter() - t0:.1f} s", flush=True)
    err = abs(result.reference[-1] - result.theta[-1]).max()
    sched = result.controller_signals["schedule/theta2"][1]
    print(f"{law.name}: θ2 from {POINTS_DEG[0]:+.0f}° to {POINTS_DEG[1]:+.0f}° on MuJoCo; scheduling signal "
          f"{math.degrees(sched.min()):+.1f}° … {math.degrees(sched.max()):+.1f}°; final joint error {err:.2e} rad; "
          f"tip peak {1e3 * result.metrics['tip']['peak_m']:.3f} mm")
    record_run(result, args.out, title="flexsim scheduled")
    print(f"recording: {args.out}")


if __name__ == "__main__":
    main()
