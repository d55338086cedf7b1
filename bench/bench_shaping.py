"""Residual tip vibration after a rest-to-rest move, unshaped and shaped, on MuJoCo.

    .venv/bin/python bench/bench_shaping.py [--e-factor 1.0]

The robust feedback design (controllers/robust.npz, the recommended one before the spread design) on the motor preset (10 segments, 1 kHz), the two moves of the
shaping issue (0 → (30°, 30°) and (30°, 60°) → (90°, −60°), quintic in 1 s), each unshaped and
with each shaper designed from the closed-loop modes at the start configuration (of the nominal
arm: with --e-factor the arm that runs differs from the one the shaper was designed for). Prints
the residual tip peak after the shaped reference ends, the time the shaping adds and the final
joint error. BLAS pinned to one thread.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import math  # noqa: E402

import numpy as np  # noqa: E402

from flexsim.io.controller_files import load_controller  # noqa: E402
from flexsim.model.mujoco_arm import MujocoArm  # noqa: E402
from flexsim.motion.shaping import ShapedReference, closed_loop_modes, design_shaper  # noqa: E402
from flexsim.motion.feedforward import RigidFeedforward  # noqa: E402
from flexsim.sim.mujoco_loop import ClosedLoopRun, Reference, RunOptions, run_closed_loops  # noqa: E402
from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec  # noqa: E402

MOVES = {"0 → (30°, 30°)": ((0.0, 0.0), (30.0, 30.0)), "(30°, 60°) → (90°, −60°)": ((30.0, 60.0), (90.0, -60.0))}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--e-factor", type=float, default=1.0)
    ap.add_argument("--payload", type=float, default=None, help="kg, known to the shaper")
    ap.add_argument("--shapers", default="none,zv,zvd,ei")
    ap.add_argument("--modes", type=int, default=None, help="shape for the N slowest closed-loop modes only")
    ap.add_argument("--workspace", action="store_true", help="the standard suite's workspace family instead")
    ap.add_argument("--feedforward", default="none", choices=["none", "rigid"],
                    help="rigid: the rigid arm's inverse-dynamics torque of the (shaped) reference added")
    ap.add_argument("--profile", default="quintic", choices=["quintic", "septic"])
    ap.add_argument("--move-time", type=float, default=1.0)
    ap.add_argument("--controller", default="controllers/robust.npz",
                    help="its feedback (a two-degree-of-freedom file's rule is not applied: this bench shapes)")
    ap.add_argument("--shaper-at", default="start", choices=["start", "target"],
                    help="whose closed-loop modes the shaper cancels")
    args = ap.parse_args()
    if args.workspace:
        return workspace(args)
    nominal = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    design_spec = nominal if args.payload is None else nominal.variant(args.payload, 1.0)
    run_spec = design_spec.variant(design_spec.payload_mass_kg, args.e_factor)
    arm = MujocoArm.from_spec(run_spec)
    K, _ = load_controller(args.controller)
    print(f"| move | shaper | residual tip peak (mm) | added (s) | final joint error (rad) |  (E × {args.e_factor:g}"
          f"{'' if args.payload is None else f', payload {args.payload:g} kg'}, {args.profile} {args.move_time:g} s, "
          f"feedforward {args.feedforward})")
    print("|---|---|---|---|---|")
    for label, (a, b) in MOVES.items():
        base = Reference(tuple(map(math.radians, a)), tuple(map(math.radians, b)), args.profile, args.move_time)
        at = base.start_rad if args.shaper_at == "start" else base.target_rad
        modes = closed_loop_modes(design_spec, K, 1000.0, at)[:args.modes]
        for kind in args.shapers.split(","):
            ref = base if kind == "none" else ShapedReference(base, design_shaper(kind, modes))
            ff = RigidFeedforward(design_spec, ref) if args.feedforward == "rigid" else None
            r = run_closed_loops([ClosedLoopRun(run_spec, arm, K, ref, RunOptions(duration_s=ref.end_time_s + 1.5),
                                                ff)], linear_twin=False)[0]
            after = r.time_s > ref.end_time_s
            err = float(np.abs(r.reference[-1] - r.theta[-1]).max())
            print(f"| {label} | {kind} | {1e3 * np.abs(r.v_tip[after]).max():.4f} | "
                  f"{getattr(ref, 'added_s', 0.0):.3f} | {err:.2e} |", flush=True)


def workspace(args):
    """The standard suite's 22 workspace moves, each shaped for its own start configuration: the
    worst residual tip peak per shaper."""
    from flexsim.evaluation import load_suite

    spec = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    arm = MujocoArm.from_spec(spec)
    K, _ = load_controller(args.controller)
    cases = [c for c in load_suite().cases if c.family == "workspace"]
    print(f"| shaper | worst residual tip peak (mm) over {len(cases)} workspace moves | worst added (s) |")
    print("|---|---|---|")
    for kind in args.shapers.split(","):
        worst, added = 0.0, 0.0
        for c in cases:
            base = Reference(tuple(c.start_rad), tuple(c.target_rad), c.profile, c.move_time_s)
            at = base.start_rad if args.shaper_at == "start" else base.target_rad
            ref = base if kind == "none" else ShapedReference(
                base, design_shaper(kind, closed_loop_modes(spec, K, 1000.0, at)[:args.modes]))
            ff = RigidFeedforward(spec, ref) if args.feedforward == "rigid" else None
            r = run_closed_loops([ClosedLoopRun(spec, arm, K, ref, RunOptions(duration_s=ref.end_time_s + 1.0), ff)],
                                 linear_twin=False)[0]
            worst = max(worst, float(np.abs(r.v_tip[r.time_s > ref.end_time_s]).max()))
            added = max(added, getattr(ref, "added_s", 0.0))
        print(f"| {kind} | {1e3 * worst:.4f} | {added:.3f} |", flush=True)


if __name__ == "__main__":
    main()
