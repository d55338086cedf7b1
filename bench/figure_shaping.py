"""The README's shaping figure: link 2's tip deflection over one move, unshaped, ZV-shaped, and
ZV-shaped with rigid feedforward — MuJoCo and the linear FEM twin — and the residual peaks.

    .venv/bin/python bench/figure_shaping.py [--out docs/images/tip_shaping.png]

The robust feedback design (controllers/robust.npz, the recommended one before the spread design) on the motor preset (10 segments, 1 kHz), 0 → (30°, 30°) quintic in 1 s,
the shaper designed from the controller's closed-loop slowest mode at the start (the same rule as
``flexsim run --shaper zv --feedforward rigid``). OPENBLAS_NUM_THREADS=1.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import math  # noqa: E402

import numpy as np  # noqa: E402

from flexsim.io.controller_files import load_controller  # noqa: E402
from flexsim.model.mujoco_arm import MujocoArm  # noqa: E402
from flexsim.sim.mujoco_loop import Reference, RunOptions, run_closed_loop  # noqa: E402
from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec  # noqa: E402
from flexsim.motion.two_dof import TwoDof  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs/images/tip_shaping.png")
    ap.add_argument("--duration", type=float, default=2.5)
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spec = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    arm = MujocoArm.from_spec(spec)
    K, _ = load_controller("controllers/robust.npz")
    base = Reference((0.0, 0.0), (math.radians(30), math.radians(30)), "quintic", 1.0)
    fig, ax = plt.subplots(figsize=(9, 4.2), constrained_layout=True)
    colors = {"unshaped": "#7f7f7f", "ZV": "#1f77b4", "ZV + rigid feedforward": "#d62728"}
    for label, plan in (("unshaped", TwoDof()), ("ZV", TwoDof(shaper="zv")),
                        ("ZV + rigid feedforward", TwoDof(shaper="zv", feedforward="rigid"))):
        ref, ff = plan.apply(spec, K, base, 1000.0)
        r = run_closed_loop(spec, arm, K, ref, RunOptions(duration_s=args.duration), feedforward=ff)
        after = r.time_s > ref.end_time_s
        res = 1e3 * np.abs(r.v_tip[after]).max()
        res_lin = 1e3 * np.abs(r.linear["v_tip"][after]).max()
        print(f"{label:<24} residual tip peak {res:.4f} mm (linear twin {res_lin:.4f} mm), reference ends at "
              f"{ref.end_time_s:.3f} s, final joint error {np.abs(r.reference[-1] - r.theta[-1]).max():.2e} rad")
        c = colors[label]
        ax.plot(r.time_s, 1e3 * r.v_tip, color=c, lw=1.4, label=f"{label}: MuJoCo (residual {res:.3f} mm)")
        ax.plot(r.time_s, 1e3 * r.linear["v_tip"], color=c, lw=0.9, ls="--", label=f"{label}: linear FEM twin")
        ax.axvline(ref.end_time_s, color=c, lw=0.6, ls=":")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("tip deflection v_tip (mm)")
    ax.set_title("Recommended controller, 0 → (30°, 30°) in 1 s on MuJoCo (motor preset, 1 kHz); "
                 "dotted: where each reference ends", fontsize=9)
    ax.legend(fontsize=7.5, ncol=1, loc="upper right")
    ax.grid(alpha=0.3)
    inset = ax.inset_axes([0.5, 0.08, 0.28, 0.35])
    for line in ax.get_lines()[:-1]:
        if len(line.get_xdata()) > 10:
            inset.plot(line.get_xdata(), line.get_ydata(), color=line.get_color(), lw=line.get_linewidth(),
                       ls=line.get_linestyle())
    inset.set_xlim(1.0, args.duration)
    inset.set_ylim(-0.45, 0.45)
    inset.set_title("after the move (mm)", fontsize=7)
    inset.tick_params(labelsize=6)
    from flexsim.atomic import atomic_path

    with atomic_path(args.out) as tmp:
        fig.savefig(tmp, dpi=130, format="png")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
