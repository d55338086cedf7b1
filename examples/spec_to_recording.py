"""From physical parameters to a recorded closed-loop run, in one script: an arm spec → its FEM
model → a controller synthesized and verified on it → a move on the nonlinear MuJoCo arm → a .rrd.

    .venv/bin/python examples/spec_to_recording.py [--out runs/spec_to_recording.rrd]

The arm is the motor preset with link 2 made 20 % longer (a spec edited in code); the controller is
the collocated PD baseline (``flexsim synth --method pd``: its derivative gain tuned for first-mode
damping, verified on the spec's own full-order FEM, sampled at 1 kHz).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import dataclasses
import math

from flexsim.design.arm_synthesis import synthesize_collocated
from flexsim.model.fem import arm_fem
from flexsim.model.mujoco_arm import MujocoArm
from flexsim.io.record import record_run
from flexsim.sim.mujoco_loop import Reference, RunOptions, run_closed_loop
from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="runs/spec_to_recording.rrd")
    parser.add_argument("--duration", type=float, default=2.5)
    args = parser.parse_args()

    base = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    spec = dataclasses.replace(base, link2=dataclasses.replace(base.link2, length_m=1.2 * base.link2.length_m),
                               name="longer_link2")
    fem = arm_fem(spec, spec.initial_angles_rad)
    print(f"{spec.name}: FEM flexible modes {', '.join(f'{f:.2f}' for f in fem.modes.frequencies_hz[:3])} Hz")
    design = synthesize_collocated(spec, "pd")
    sampled = design.record["verification"]["sampled"]
    print(f"controller {design.name}: the sampled loop on the full-order FEM is "
          f"{'stable' if sampled['stable'] else 'UNSTABLE'} at {sampled['rate_hz']:g} Hz, first-mode damping "
          f"{sampled['zeta_flex'][0]:.3f}")
    arm = MujocoArm.from_spec(spec)
    lin = arm.linearize(spec.initial_angles_rad)
    print(f"MuJoCo: {arm.segments} segments per link; linearized modes "
          f"{', '.join(f'{f:.2f}' for f in lin.frequencies_hz[:3])} Hz")
    th = spec.initial_angles_rad
    ref = Reference(th, (th[0] + math.radians(30), th[1] + math.radians(30)), "quintic", 1.0)
    result = run_closed_loop(spec, arm, design.controller, ref, RunOptions(duration_s=args.duration))
    tip = result.metrics["tip"]
    print(f"move 30°/30° in 1 s: final joint error {abs(result.reference[-1] - result.theta[-1]).max():.2e} rad, "
          f"tip peak {1e3 * tip['peak_m']:.3f} mm, residual {1e3 * tip['residual_rms_m']:.4f} mm RMS")
    record_run(result, args.out, title="flexsim spec-to-recording")
    print(f"recording: {args.out}")


if __name__ == "__main__":
    main()
