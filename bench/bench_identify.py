"""Calibration on an arm whose parameters the identifier is not told (issue: identify on a 20 s log
of a 40-segment arm with noise, quantization, friction and a one-sample delay, with the 10-segment
model).

The truth is the rig (models/two_link_rig.toml) at 40 segments per link with E1 × 1.04, E2 × 0.97,
25 g of payload, β × 1.3, Coulomb friction × 1.2 and a one-sample sensor delay; its log is a 20 s
multisine (1–80 Hz, ±0.01 N·m) beside rig_robust, with the rig's encoder counts, gauge noise and
offsets, and 1e-5 rad of encoder noise. The identifier starts from the rig spec at 10 segments,
nominal values, no delay, and fits E1, E2, beta, payload, coulomb1, coulomb2, the gauges' gains and the delay
(``flexsim identify``'s own path). Then a held-out move the fit never saw — (30°, 60°) → (35°,
65°) in 1 s, 3 s in all, on the truth and on the calibrated 10-segment arm — gives the prediction's
NRMSE on the joint angles and the strains.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/bench_identify.py [--work DIR] [--threads 2]

The truth's runs take about 12 minutes (40 segments: a 1.7 µs timestep) and are kept in --work
(default /tmp/flexsim-identify) for the next run; the identification is timed on its own.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import math  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
TRUTH = {("link1", "youngs_modulus_pa"): 1.04, ("link2", "youngs_modulus_pa"): 0.97,
         ("damping", "stiffness_damping_s"): 1.3, ("actuators", "coulomb_nm"): 1.2}
PAYLOAD_KG, DELAY = 0.025, 1
PARAMS = ["E1", "E2", "beta", "payload", "coulomb1", "coulomb2", "strain_gain1", "strain_gain2", "delay"]


def truth_spec(segments):
    from flexsim.model.spec import arm_spec_as_dict, arm_spec_from_dict, load_arm_spec

    d = arm_spec_as_dict(load_arm_spec(ROOT / "models" / "two_link_rig.toml"))
    for (sec, key), f in TRUTH.items():
        v = d[sec][key]
        d[sec][key] = [x * f for x in v] if isinstance(v, list) else v * f
    d["inertia"]["payload_mass_kg"] = PAYLOAD_KG
    d["sensors"]["delay_samples"] = DELAY
    d["discretization"]["segments_per_link"] = segments
    d["arm"]["name"] = f"rig_truth_{segments}"
    return arm_spec_from_dict(d)


def held_out(spec, controller, segments=None):
    """The held-out move's readings on ``spec``: theta1/2 and strain_root1/2 (N,)."""
    from flexsim.io.controller_files import read_controller
    from flexsim.io.logs import log_from_run
    from flexsim.model.mujoco_arm import MujocoArm
    from flexsim.sim.mujoco_loop import ClosedLoopRun, Reference, RunOptions, run_closed_loops

    K, _ = read_controller(controller)
    ref = Reference((math.radians(30), math.radians(60)), (math.radians(35), math.radians(65)), "quintic", 1.0)
    run = ClosedLoopRun(spec, MujocoArm.from_spec(spec), K, ref, RunOptions(duration_s=3.0, rate_hz=1000.0, seed=5,
                                                                            noise_std_rad=1e-5))
    cols = log_from_run(run_closed_loops([run], linear_twin=False)[0]).columns
    return {c: cols[c] for c in ("theta1", "theta2", "strain_root1", "strain_root2")}


def main():
    import numpy as np

    from flexsim.identify.calibration import Experiment, calibrate
    from flexsim.io.controller_files import read_controller
    from flexsim.identify.excitation import excitation, read_plan, run_excitation, write_plan
    from flexsim.io.logs import log_from_run, read_log, write_log
    from flexsim.model.mujoco_arm import MujocoArm
    from flexsim.model.spec import arm_spec_from_dict, load_arm_spec

    ap = argparse.ArgumentParser()
    ap.add_argument("--work", default="/tmp/flexsim-identify")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--segments", type=int, default=40, help="the truth's segments per link (default 40)")
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--params", default=",".join(PARAMS), help=f"what to fit (default {','.join(PARAMS)})")
    args = ap.parse_args()
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    controller = str(ROOT / "controllers" / "rig_robust.npz")
    truth = truth_spec(args.segments)
    tag = f"{args.segments}seg_{args.duration:g}s"
    log_path, plan_path = work / f"log_{tag}.csv", work / f"plan_{tag}.csv"
    at = truth.initial_angles_rad
    if not log_path.is_file():
        print(f"the truth's log: {args.duration:g} s on {args.segments} segments per link ...", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        K, _ = read_controller(controller)
        torques = excitation("multisine", args.duration, 1000.0, (1.0, 80.0), 0.01)
        run = run_excitation(truth, MujocoArm.from_spec(truth), K, at, torques, 1000.0, 0.1, noise_std_rad=1e-5,
                             seed=3)
        write_plan(plan_path, torques, 1000.0, {"controller": controller, "at_rad": list(at)})
        write_log(log_from_run(run.result, truth, controller), log_path)
        print(f"  {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    held_path = work / f"held_{args.segments}seg.npz"
    if not held_path.is_file():
        print("the held-out move on the truth ...", file=sys.stderr, flush=True)
        np.savez(held_path, **held_out(truth, controller))
    held = dict(np.load(held_path))
    log = read_log(log_path)
    exc, _, prov = read_plan(plan_path)
    base = load_arm_spec(ROOT / "models" / "two_link_rig.toml")
    t0 = time.perf_counter()
    params = args.params.split(",")
    cal = calibrate(Experiment(log, exc, controller, tuple(at)), base, params, nthread=args.threads,
                    progress=lambda m: print(m, file=sys.stderr, flush=True))
    elapsed = time.perf_counter() - t0
    true_values = {"E1": truth.link1.youngs_modulus_pa, "E2": truth.link2.youngs_modulus_pa,
                   "beta": truth.stiffness_damping_s, "payload": truth.payload_mass_kg,
                   "coulomb1": truth.actuators.coulomb_nm[0], "coulomb2": truth.actuators.coulomb_nm[1],
                   "delay": DELAY, "strain_gain1": 1.0, "strain_gain2": 1.0}
    targets = {"E1": ("rel", 0.01), "E2": ("rel", 0.01), "beta": ("rel", 0.10), "payload": ("abs", 0.002),
               "coulomb1": ("rel", 0.10), "coulomb2": ("rel", 0.10), "delay": ("abs", 0.0),
               "strain_gain1": ("rel", math.inf), "strain_gain2": ("rel", math.inf)}
    print(f"identify: {len(log) / 1000:g} s log of the {args.segments}-segment truth, the 10-segment model, "
          f"{cal.provenance['evaluations']} runs, {elapsed:.0f} s on {args.threads} threads (one BLAS thread)")
    print("| parameter | truth | nominal | fitted | ± 95 % | error | target | met | truth within ± |")
    print("|---|---|---|---|---|---|---|---|---|")
    for n in params:
        tv, v, h = true_values[n], cal.values[n], cal.intervals[n]
        err = (v / tv - 1) if targets[n][0] == "rel" else (v - tv)
        met = abs(err) <= targets[n][1] + 1e-12
        target = ("— (the 10-segment chain's own strain against the 40-segment one's)" if math.isinf(targets[n][1])
                  else f"{targets[n][1] * 100:g} %" if targets[n][0] == "rel" else f"{targets[n][1]:g}")
        shown = f"{err * 100:+.2f} %" if targets[n][0] == "rel" else f"{err:+.4g}"
        print(f"| {n} | {tv:.6g} | {cal.nominal[n]:.6g} | {v:.6g} | {h:.3g} | {shown} | {target} | "
              f"{'yes' if met else 'no'} | {'yes' if abs(v - tv) <= h else 'no'} |")
    print("fit NRMSE per channel, nominal → fitted: " + ", ".join(
        f"{c} {cal.nrmse_before[c]:.4f} → {cal.nrmse_after[c]:.4f}" for c in cal.nrmse_after))
    print("NRMSE on the log after the search's window (not fitted): " + ", ".join(
        f"{c} {v:.4f}" for c, v in cal.nrmse_unseen.items()))
    calibrated = arm_spec_from_dict(cal.spec_dict)
    nominal_pred = held_out(base, controller)
    pred = held_out(calibrated, controller)
    for name, p in (("nominal", nominal_pred), ("calibrated", pred)):
        print(f"held-out move, {name} 10-segment arm: NRMSE " + ", ".join(
            f"{c} {np.linalg.norm(p[c] - held[c]) / np.linalg.norm(held[c] - held[c].mean()):.4f}" for c in held))


if __name__ == "__main__":
    main()
