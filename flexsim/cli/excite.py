"""``flexsim excite``: an excitation that identifies the arm's flexible modes, played beside a
stabilizing controller on MuJoCo within the torque budget and the joint range, written as the plan
a rig plays and as the simulated log (:mod:`flexsim.identify.excitation`, :mod:`flexsim.io.logs`)."""

from __future__ import annotations

import sys
from pathlib import Path

from flexsim.errors import SpecError
from flexsim.cli._common import _add_overwrite, _angles, _bounded, _claim_output, _path, _rate, _seed


def _band(text):
    from flexsim.cli._common import _pair

    lo, hi = _pair(text)
    return (lo, hi)


def register(add):
    """Add ``excite``: ``add(name, help)`` returns a subparser."""
    p = add("excite", "An excitation that identifies the flexible modes (multisine, chirp or PRBS torques beside a "
                      "stabilizing controller), checked on MuJoCo against the torque budget and the joint range; "
                      "written as a plan a rig plays and as the simulated log.")
    p.add_argument("--controller", type=_path, default=None, metavar="F",
                   help="the stabilizing controller the excitation is added to (default controllers/rig_robust.npz)")
    p.add_argument("--config", metavar="F", help="arm spec TOML (default: the controller's own arm)")
    p.add_argument("--signal", choices=["multisine", "chirp", "prbs"], default="multisine",
                   help="multisine (default: Schroeder phases, the joints on interleaved bins), chirp (log sweep, "
                        "one joint after the other) or prbs (±amplitude, clocked at the band's top)")
    p.add_argument("--band", type=_band, default=(1.0, 80.0), metavar="LOW,HIGH", help="Hz (default 1,80)")
    p.add_argument("--amplitude", type=_bounded(float, 0, 10, low_open=True, unit=" N·m"), default=0.01, metavar="NM",
                   help="peak excitation torque per joint, N·m (default 0.01)")
    p.add_argument("--duration", type=_bounded(float, 0, 3600, low_open=True, unit=" s"), default=20.0, metavar="S",
                   help="seconds (default 20)")
    p.add_argument("--at", type=_angles, default=None, metavar="A,B",
                   help="the configuration held (default the spec's initial angles)")
    p.add_argument("--joint-range", type=_bounded(float, 0, 3.2, low_open=True, unit=" rad"), default=0.1,
                   metavar="RAD", help="the largest excursion allowed from the configuration, per joint (default 0.1)")
    p.add_argument("--torque-limit", type=_bounded(float, 0, 100, low_open=True, unit=" N·m"), default=None,
                   metavar="NM", help="the torque budget (default: the spec's amplifiers)")
    p.add_argument("--rate", type=_rate, default=1000.0, metavar="HZ", help="control sample rate (default 1000)")
    p.add_argument("--seed", type=_seed, default=0, help="the PRBS seed (default 0)")
    p.add_argument("--out", type=_path, required=True, metavar="PLAN.csv",
                   help="the plan: time and the excitation torque per joint, to add to the rig's controller")
    p.add_argument("--log", type=_path, default=None, metavar="FILE.csv|FILE.parquet",
                   help="also the simulated log of the experiment (flexsim.io.logs)")
    _add_overwrite(p)
    p.set_defaults(func=_cmd_excite)


def _cmd_excite(args):
    from flexsim.io.controller_files import check_rate, read_controller, run_arm_spec_path
    from flexsim.identify.excitation import excitation, run_excitation, write_plan
    from flexsim.io.logs import log_from_run, write_log
    from flexsim.model.mujoco_arm import MujocoArm
    from flexsim.resources import CONTROLLERS_DIR
    from flexsim.model.spec import load_arm_spec

    if Path(args.out).suffix != ".csv":
        raise SpecError(f"--out {args.out!r}: the plan is a .csv file")
    if args.log is not None and Path(args.log).suffix not in (".csv", ".parquet"):
        raise SpecError(f"--log {args.log!r}: a log file ends in .csv or .parquet")
    _claim_output(args.out, "--out", args)
    if args.log is not None:
        _claim_output(args.log, "--log", args)
    controller = args.controller or str(CONTROLLERS_DIR / "rig_robust.npz")
    K, record = read_controller(controller)
    check_rate(record, args.rate)
    spec = load_arm_spec(args.config or run_arm_spec_path(record))
    at = tuple(args.at or spec.initial_angles_rad)
    torques = excitation(args.signal, args.duration, args.rate, args.band, args.amplitude, args.seed)
    print(f"excite: {args.signal} {args.band[0]:g}–{args.band[1]:g} Hz, ±{args.amplitude:g} N·m, {args.duration:g} s "
          f"beside {Path(controller).stem} on {spec.name} at ({at[0]:.3g}, {at[1]:.3g}) rad ...", file=sys.stderr,
          flush=True)
    run = run_excitation(spec, MujocoArm.from_spec(spec), K, at, torques, args.rate, args.joint_range,
                         args.torque_limit, seed=args.seed)
    provenance = {"signal": args.signal, "band_hz": list(args.band), "amplitude_nm": args.amplitude,
                  "duration_s": args.duration, "rate_hz": args.rate, "at_rad": list(at), "controller": controller,
                  "arm_spec": spec.name, "seed": args.seed,
                  "checked_on": "MuJoCo, beside the controller: excursion "
                                f"{run.excursion_rad[0]:.3g} / {run.excursion_rad[1]:.3g} rad, peak torque "
                                f"{run.peak_torque_nm[0]:.3g} / {run.peak_torque_nm[1]:.3g} N·m"}
    write_plan(args.out, torques, args.rate, provenance)
    if args.log is not None:
        log = log_from_run(run.result, spec, controller)
        write_log(type(log)(log.columns, {**log.provenance, "excitation": provenance}), args.log)
    print(f"{args.out}: {len(torques)} samples; on MuJoCo the joints moved {run.excursion_rad[0]:.3g} / "
          f"{run.excursion_rad[1]:.3g} rad (range ±{args.joint_range:g}), the torque peaked at "
          f"{run.peak_torque_nm[0]:.3g} / {run.peak_torque_nm[1]:.3g} N·m" + (f"; log: {args.log}" if args.log else ""))
    return 0
