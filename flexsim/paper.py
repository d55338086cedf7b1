"""``flexsim paper``: the paper's Fig. 5–8 from the committed controllers, on the linear FEM loop
and on the nonlinear MuJoCo arm, with a markdown table of the metrics.

Each figure steps each joint reference separately by ``step_rad`` and shows θ1, θ2 and v_tip
(deviations from the start configuration): solid lines are the linear FEM closed loop
(continuous time, full-order FEM with the design's modal damping), dashed lines MuJoCo under the
same controller sampled at 1 kHz.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from flexsim.io.controller_files import load_controller
from flexsim.atomic import write_text_atomic
from flexsim.design.weighted import weighted_plants, load_design_spec
from flexsim.errors import SimulationDiverged, SpecError
from flexsim.model.fem import arm_fem
from flexsim.formatting import fmt
from flexsim.linear.linear_loop import step_responses
from flexsim.linear.loop_analysis import analyze_loop
from flexsim.sim.metrics import joint_metrics
from flexsim.model.mujoco_arm import MujocoArm
from flexsim.io.plots import plot_step_responses
from flexsim.sim.mujoco_loop import Reference, RunOptions, run_closed_loop
from flexsim.model.spec import load_arm_spec

__all__ = ["reproduce_paper"]

FIGURES = [("fig5_h2", "H2 design (Fig. 5)", ["h2"]),
           ("fig6_hinf", "H∞ design (Fig. 6)", ["hinf"]),
           ("fig7_mixed_sweep", "mixed H2/H∞ designs over n (Fig. 7)", "sweep"),
           ("fig8_mixed_n5", "mixed H2/H∞, n = 5 (Fig. 8)", ["mixed_n5"])]


def _mujoco_steps(spec, arm, K, duration_s, step_rad):
    th0 = np.asarray(spec.initial_angles_rad)
    ys, info = [], []
    for j in range(2):
        target = th0.copy()
        target[j] += step_rad
        try:
            r = run_closed_loop(spec, arm, K, Reference(tuple(th0), tuple(target), "step"),
                                RunOptions(duration_s=duration_s, shape_every=10**9), linear_twin=False)
            stable = True
        except SimulationDiverged as exc:
            r, stable = exc.trace, False
        y = np.column_stack([r.theta - th0, r.v_tip, r.torque])
        ys.append(y)
        info.append((r.time_s, stable))
    n = min(len(y) for y in ys)
    return info[0][0][:n], np.array([y[:n] for y in ys]), all(s for _, s in info)


def reproduce_paper(config=None, out="runs/paper", progress=None, controllers=Path("controllers"),
                    duration_s=3.0, step_rad=1.0):
    """Write fig5…fig8 PNGs and metrics.md into ``out``; return {"table": markdown, "time_s": …}."""
    t0 = time.perf_counter()
    say = progress or (lambda m: None)
    out = Path(out)
    spec = load_arm_spec(config)
    plants = weighted_plants(arm_fem(spec), load_design_spec())
    arm = MujocoArm.from_spec(spec)
    sweep = sorted(Path(controllers, "sweep").glob("mixed_n*.npz"),
                   key=lambda p: float(p.stem.split("_n")[1]))
    rows = ["| design | step on | joint rise (s) lin / MuJoCo | overshoot (%) lin / MuJoCo | "
            f"tip peak (mm) lin / MuJoCo | peak torque (N m) lin / MuJoCo | MuJoCo bounded ({duration_s:g} s) | "
            "linear loop stable at start / target (1 kHz) |",
            "|---|---|---|---|---|---|---|---|"]
    for fname, title, names in FIGURES:
        paths = sweep if names == "sweep" else [Path(controllers, f"{n}.npz") for n in names]
        if not paths:
            raise SpecError(f"no controllers for {title} in {controllers}/ (make them with flexsim sweep "
                            f"or flexsim synth)")
        responses = {}
        t_lin = None
        for path in paths:
            K, record = load_controller(path)
            label = record["name"]
            say(f"{title}: {label} (linear, then MuJoCo)")
            t_lin, y_lin = step_responses(plants.arm_full, K, duration_s=duration_s, amplitude_rad=step_rad)
            t_mj, y_mj, stable = _mujoco_steps(spec, arm, K, duration_s, step_rad)
            responses[f"{label} linear"] = y_lin
            responses[f"{label} MuJoCo"] = _resample(t_mj, y_mj, t_lin)
            for j in range(2):
                target = np.array(spec.initial_angles_rad, float)
                target[j] += step_rad
                linear_ok = [analyze_loop(spec, K, 1000.0, theta_rad=tuple(th)).stable
                             for th in (spec.initial_angles_rad, target)]
                ml = joint_metrics(t_lin, y_lin[j][:, j], 0.0, step_rad)
                mm = joint_metrics(t_mj, y_mj[j][:, j], 0.0, step_rad)
                rows.append(
                    f"| {label} | r{j + 1} | {fmt(ml['rise_time_s'])} / {fmt(mm['rise_time_s'])} | "
                    f"{fmt(ml['overshoot_pct'], '.1f')} / {fmt(mm['overshoot_pct'], '.1f')} | "
                    f"{1e3 * np.abs(y_lin[j][:, 2]).max():.3g} / {1e3 * np.abs(y_mj[j][:, 2]).max():.3g} | "
                    f"{np.abs(y_lin[j][:, 3:5]).max():.3g} / {np.abs(y_mj[j][:, 3:5]).max():.3g} | {stable} | "
                    f"{linear_ok[0]} / {linear_ok[1]} |")
        plot_step_responses(t_lin, responses, out / f"{fname}.png",
                            f"{title}: {step_rad:g} rad steps — linear FEM (solid) and MuJoCo (dashed)")
    table = "\n".join(rows)
    note = ("MuJoCo bounded: the run stayed the arm's for its whole length (flexsim.model.mujoco_arm.diverged: no reset, "
            "NaN, runaway tip or joint). Linear loop: the sampled loop on the spec's full-order FEM at the step's start "
            "and target configurations; a loop unstable at the target grows on MuJoCo too, bounded only for a while.")
    write_text_atomic(out / "metrics.md", f"# Step responses ({step_rad:g} rad per joint, {duration_s:g} s)\n\n"
                                          f"{note}\n\n{table}\n")
    return {"table": table, "time_s": time.perf_counter() - t0}


def _resample(t_src, y_src, t_dst):
    """Hold the MuJoCo samples onto the linear time grid (same 1 ms spacing, maybe shorter)."""
    idx = np.clip(np.searchsorted(t_src, t_dst, side="right") - 1, 0, len(t_src) - 1)
    return y_src[:, idx]


