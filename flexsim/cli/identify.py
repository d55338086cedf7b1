"""``flexsim identify``: the spec's parameters fitted to a rig log (grey-box, on MuJoCo in closed
loop with ``mujoco.sysid``; :mod:`flexsim.identify.calibration`), written as a spec overlay with a report;
and the log's frequency response and modes (:mod:`flexsim.identify.identification`)."""

from __future__ import annotations

import sys
from pathlib import Path

from flexsim.errors import SpecError
from flexsim.cli._common import _add_overwrite, _angles, _bounded, _claim_output, _cores, _path, _positive_int


def register(add):
    """Add ``identify``: ``add(name, help)`` returns a subparser."""
    p = add("identify", "Fit the spec's parameters (E, damping, payload, inertias, friction, gauge offsets, the sensor "
                        "delay) to a rig log of an excitation, on MuJoCo in closed loop with mujoco.sysid; write the "
                        "calibrated spec overlay and a report.")
    p.add_argument("--log", type=_path, required=True, metavar="L", help="the rig's log (.csv or .parquet, flexsim.io.logs)")
    p.add_argument("--plan", type=_path, required=True, metavar="PLAN.csv",
                   help="the excitation plan the log was made with (flexsim excite --out)")
    p.add_argument("--spec", type=_path, required=True, metavar="BASE.toml",
                   help="the arm spec to start from: its values are the nominal ones, the overlay edits them")
    p.add_argument("--params", required=True, metavar="P1,P2,...",
                   help="what to fit: E1, E2, beta, zeta, payload, hub, armature1, armature2, viscous1, viscous2, "
                        "coulomb1, coulomb2, strain_offset1, strain_offset2, delay")
    p.add_argument("--out", type=_path, required=True, metavar="CALIBRATED.toml",
                   help="the calibrated spec: an overlay of --spec with what the fit changed and where it came from")
    p.add_argument("--controller", type=_path, default=None, metavar="F",
                   help="the controller that ran the experiment (default: the plan's)")
    p.add_argument("--at", type=_angles, default=None, metavar="A,B",
                   help="the configuration held (default: the plan's)")
    p.add_argument("--window", type=_bounded(float, 0, 3600, low_open=True, unit=" s"), default=5.0, metavar="S",
                   help="the first stages fit this much of the log, the last the whole (default 5)")
    p.add_argument("--iterations", type=_positive_int, default=15, metavar="N",
                   help="Levenberg–Marquardt iterations at most over the window (default 15)")
    p.add_argument("--threads", type=_positive_int, default=None, metavar="N",
                   help="threads for the Jacobian's runs (default: one per core)")
    p.add_argument("--report", type=_path, default=None, metavar="DIR",
                   help="also write DIR/report.md and DIR/fit.png (the fit per channel, the residuals)")
    _add_overwrite(p)
    p.set_defaults(func=_cmd_identify)


def _cmd_identify(args):
    from flexsim.identify.calibration import Experiment, calibrate, write_overlay
    from flexsim.identify.excitation import read_plan
    from flexsim.io.logs import read_log
    from flexsim.model.spec import load_arm_spec

    names = [n.strip() for n in args.params.split(",") if n.strip()]
    if Path(args.out).suffix != ".toml":
        raise SpecError(f"--out {args.out!r}: the calibrated spec is a .toml file")
    _claim_output(args.out, "--out", args)
    if args.report is not None:
        for f in ("report.md", "fit.png"):
            _claim_output(str(Path(args.report) / f), "--report", args)
    try:
        import mujoco.sysid  # noqa: F401
        from mujoco.sysid import optimize  # noqa: F401
    except ImportError:
        raise SpecError('identify needs MuJoCo\'s sysid extra: pip install "mujoco[sysid]" (or flexsim\'s '
                        '"identify" extra)') from None
    log = read_log(args.log)
    exc, rate, prov = read_plan(args.plan)
    if abs(rate - 1.0 / log.sample_period_s) > 1e-6 * rate:
        raise SpecError(f"--plan {args.plan!r} is sampled at {rate:g} Hz and --log {args.log!r} at "
                        f"{1.0 / log.sample_period_s:g} Hz: give the plan the log was made with")
    controller = args.controller or prov.get("controller")
    if not controller:
        raise SpecError(f"--plan {args.plan!r} does not name its controller: give --controller")
    if args.controller is None and not Path(controller).is_file():
        from flexsim.resources import PROJECT_ROOT

        if (PROJECT_ROOT / controller).is_file():     # the plan names it as flexsim excite was given it
            controller = str(PROJECT_ROOT / controller)
    at = tuple(args.at or prov.get("at_rad") or ())
    if len(at) != 2:
        raise SpecError(f"--plan {args.plan!r} does not give the configuration held: give --at A,B")
    base = load_arm_spec(args.spec)
    experiment = Experiment(log, exc, str(controller), at)

    def say(m):
        print(m, file=sys.stderr, flush=True)

    cal = calibrate(experiment, base, names, max_iter=args.iterations, window_s=args.window,
                    nthread=args.threads or _cores(), progress=say)
    cal.provenance["log_file"] = str(args.log)
    cal.provenance["plan_file"] = str(args.plan)
    write_overlay(cal, args.out, args.spec)
    for n in cal.names:
        print(f"  {n}: {cal.values[n]:.6g} ± {cal.intervals[n]:.3g} {cal.units[n]} (nominal {cal.nominal[n]:.6g})")
    print("  NRMSE per channel, nominal → fitted: " + ", ".join(
        f"{c} {cal.nrmse_before[c]:.4f} → {cal.nrmse_after[c]:.4f}" for c in cal.nrmse_after))
    if cal.nrmse_unseen:
        print("  NRMSE on the log after the window (not fitted): " + ", ".join(
            f"{c} {v:.4f}" for c, v in cal.nrmse_unseen.items()))
    if args.report is not None:
        from flexsim.identify.calibration_report import write_report

        write_report(cal, args.report, log, exc)
    print(f"wrote {args.out}" + (f" and {args.report}/report.md, fit.png" if args.report else "") +
          f" ({cal.time_s:.0f} s, {cal.provenance['evaluations']} runs)")
    return 0
