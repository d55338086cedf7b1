"""What each committed design holds and what it costs, in one table (the README's).

    .venv/bin/python bench/design_table.py [--evaluation DIR] [--rig-evaluation DIR] [--only a,b] [--json]

Per controller, on the motor preset (the standard suite's arm), full-order FEM with its own
damping, over the 132-point grid: stable points in the three loops (1 kHz with a one-sample
delay, 500 Hz, 1 kHz: exact ZOH, Tustin controller), the least disk margin and delay margin of
the 1 kHz loop with the delay (0 where it is unstable), the controller's high-frequency gain and
DC stiffness per joint, its order; with ``--evaluation DIR`` (the ``--out`` of
``flexsim evaluate`` on the standard suite) its successes there; on the rig
(``models/two_link_rig.toml``: lag, friction, gauges' filter in the FEM) its stable points in the
three loops, the RMS torque its sensors cause there (1 kHz with the delay, 1e-4 rad of encoder
noise besides the rig's counts and gauges), and with ``--rig-evaluation DIR`` (``flexsim evaluate
--suite models/scenarios/rig.toml``) its successes on the rig suite. BLAS pinned to one thread.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

from flexsim.io.controller_files import load_controller  # noqa: E402
from flexsim.linear.loop_analysis import GridSpec, controller_gains, robustness_grid  # noqa: E402
from flexsim.linear.noise_torque import noise_torque_rms  # noqa: E402
from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CONTROLLERS = ["recommended", "rig_recommended", "rig_both", "rig_robust", "rig_robust_2dof", "rig_robust_fc", "rig_lqg", "robust_spread", "robust", "robust_2dof", "tuned", "lqg",
               "pd", "h2", "hinf", "mixed_n5"]
RIG = ROOT / "models" / "two_link_rig.toml"
LOOPS = ((1000.0, 1), (500.0, 0), (1000.0, 0))


def successes(evaluation, controller, suite_path=None):
    """(successes, cases) of a suite's rows for this controller file, as stored by
    ``flexsim evaluate`` (each row under the key of what made it; None if any is missing)."""
    from flexsim.evaluation import load_suite
    from flexsim.evaluation.runner import _stored_row, case_key

    suite = load_suite(suite_path)
    rows = [_stored_row(evaluation, controller, c, case_key(controller, c, suite.arm_spec)) for c in suite.cases]
    return None if any(r is None for r in rows) else (sum(r["success"] for r in rows), len(rows))


def loops(arm, K, prefix):
    """Stable points per loop, the least margins of the 1 kHz loop with the delay and its nominal
    decay, over the full grid of ``arm``; keys with ``prefix``."""
    row = {}
    for rate, delay in LOOPS:
        rep = robustness_grid(arm, K, GridSpec(), rate, continuous=False, delay_samples=delay,
                              margins=(rate, delay) == (1000.0, 1))
        s = rep.summary("sampled")
        row[f"{prefix}stable_{rate:g}_{delay}"] = s["stable"]
        if "min_disk_margin" in s:
            row[f"{prefix}disk_margin"] = s["min_disk_margin"]
            row[f"{prefix}disk_gain_margin_db"] = s["min_disk_gain_margin_db"]
            row[f"{prefix}delay_margin_ms"] = None if s["min_delay_margin_s"] is None else 1e3 * s["min_delay_margin_s"]
            row[f"{prefix}nominal_decay_1_s"] = next(-p["max_pole_real"] for p in s["points"]
                                                     if abs(p["theta2_rad"] - arm.initial_angles_rad[1]) < 1e-9
                                                     and p["payload_kg"] == arm.payload_mass_kg and p["e_factor"] == 1.0)
    return row


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--evaluation", metavar="DIR")
    ap.add_argument("--rig-evaluation", metavar="DIR")
    ap.add_argument("--only", metavar="NAMES", help="comma-separated controller names (default: every committed one)")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    spec = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    rig = load_arm_spec(RIG)
    t0 = time.perf_counter()
    rows = []
    for name in (args.only.split(",") if args.only else CONTROLLERS):
        K, record = load_controller(ROOT / "controllers" / f"{name}.npz")
        row = {"controller": name, "method": record.get("method"), "order": int(K.nstates)}
        row.update(loops(spec, K, ""))
        row.update(loops(rig, K, "rig_"))
        row["rig_noise_torque_nm"] = noise_torque_rms(rig, K, 1000.0, 1, run_noise_rad=1e-4)["rms_nm"]
        row["rig_suite"] = (successes(args.rig_evaluation, ROOT / "controllers" / f"{name}.npz",
                                      ROOT / "models" / "scenarios" / "rig.toml") if args.rig_evaluation else None)
        g = controller_gains(K, 1000.0)
        row["hf_gain_nm_rad"], row["dc_stiffness_nm_rad"] = g["hf_gain_nm_rad"], g["dc_stiffness_nm_rad"]
        row["suite"] = successes(args.evaluation, ROOT / "controllers" / f"{name}.npz") if args.evaluation else None
        row["synthesis_s"] = record.get("time_s")
        rows.append(row)
        print(f"  {name}: {time.perf_counter() - t0:.0f} s", file=sys.stderr, flush=True)
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    f = lambda x, spec=".3g": "—" if x is None else format(x, spec)  # noqa: E731
    print("| design | suite | rig suite | stable of 132: 1 kHz + delay / 500 Hz / 1 kHz | on the rig | "
          "least disk margin, 1 kHz + delay (gain ±dB; 0: a point unstable) "
          "| least delay margin (ms) | sensor noise torque on the rig (mN·m RMS) | HF gain (N·m/rad) | "
          "DC stiffness (N·m/rad) | order | synthesis (s) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        suite = "—" if r["suite"] is None else f"{r['suite'][0]}/{r['suite'][1]}"
        rig_suite = "—" if r["rig_suite"] is None else f"{r['rig_suite'][0]}/{r['rig_suite'][1]}"
        nt = [1e3 * v for v in r["rig_noise_torque_nm"]]
        print(f"| {r['controller']} ({r['method']}) | {suite} | {rig_suite} | {r['stable_1000_1']} / {r['stable_500_0']} / "
              f"{r['stable_1000_0']} | {r['rig_stable_1000_1']} / {r['rig_stable_500_0']} / {r['rig_stable_1000_0']} | "
              f"{f(r['disk_margin'])} (±{f(r['disk_gain_margin_db'], '.2f')}) | {f(r['delay_margin_ms'])} | "
              f"{f(nt[0])} / {f(nt[1])} | "
              f"{f(r['hf_gain_nm_rad'][0])} / {f(r['hf_gain_nm_rad'][1])} | "
              f"{f(r['dc_stiffness_nm_rad'][0])} / {f(r['dc_stiffness_nm_rad'][1])} | {r['order']} | "
              f"{f(r['synthesis_s'], '.0f')} |")
    print("\nOn the rig (models/two_link_rig.toml), 1 kHz with a one-sample delay, 132 points:\n")
    print("| design | nominal decay (1/s) | least disk margin (gain ±dB) | least delay margin (ms) | sensor noise torque (mN·m RMS) |")
    print("|---|---|---|---|---|")
    for r in rows:
        nt = [1e3 * v for v in r["rig_noise_torque_nm"]]
        print(f"| {r['controller']} | {f(r.get('rig_nominal_decay_1_s'))} | {f(r.get('rig_disk_margin'))} "
              f"(±{f(r.get('rig_disk_gain_margin_db'), '.2f')}) | {f(r.get('rig_delay_margin_ms'))} | "
              f"{f(nt[0])} / {f(nt[1])} |")
    print(f"\n({time.perf_counter() - t0:.0f} s; full-order FEM, its own damping; OPENBLAS_NUM_THREADS=1)")


if __name__ == "__main__":
    main()
