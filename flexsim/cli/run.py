"""``flexsim run``, ``paper`` and ``demo``: closed-loop runs on MuJoCo, recorded."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from flexsim.errors import SpecError
from flexsim.motion_kinds import feedforward_choices, shaper_choices
from flexsim.cli._common import _add_overwrite, _claim_output, _angles, _bounded, _disturbance, _duration, _move_time, _noise, _path, _positive_int, _print_json, _rate, _report_error, _seed, _segments, _torque


# --- run, paper, demo -------------------------------------------------------------------------------

def _metrics_table(m, lin=None):
    """Readable metrics, MuJoCo beside the linear FEM twin."""
    def row(label, key_path, scale=1.0, unit=""):
        def get(d):
            v = d
            for k in key_path:
                v = None if v is None else v.get(k)
            return v
        a = get(m)
        b = get(lin) if lin else None
        u = f" {unit}" if unit else ""
        f = lambda v: "—" if v is None else (f"{v * scale:.4g}{u}" if not isinstance(v, list) else  # noqa: E731
                                             ", ".join(f"{x * scale:.4g}" for x in v) + u)
        return f"  {label:<34} {f(a):>24} {f(b):>24}"
    lines = [f"  {'':<34} {'MuJoCo':>24} {'linear FEM':>24}"]
    for j in ("theta1", "theta2"):
        lines += [row(f"{j} rise time (10-90%)", (j, "rise_time_s"), unit="s"),
                  row(f"{j} settling time (2%)", (j, "settling_time_2pct_s"), unit="s"),
                  row(f"{j} overshoot", (j, "overshoot_pct"), unit="%"),
                  row(f"{j} steady-state error", (j, "steady_state_error_rad"), 180 / math.pi, "deg")]
    lines += [row("tip deflection peak", ("tip", "peak_m"), 1e3, "mm"),
              row("tip deflection RMS", ("tip", "rms_m"), 1e3, "mm"),
              row("residual vibration RMS", ("tip", "residual_rms_m"), 1e3, "mm"),
              row("peak torque (tau1, tau2)", ("torque", "peak_nm"), unit="N m"),
              row("control energy", ("torque", "energy_n2m2s"), unit="N^2 m^2 s")]
    return "\n".join(lines)


def _unfinished_warning(reference, duration_s):
    """One line when the run ends before the reference stops moving (the metrics then describe an
    unfinished move)."""
    if duration_s <= reference.end_time_s:
        return (f"warning: --duration {duration_s:g} s ends before the move does ({reference.end_time_s:g} s): "
                f"settling, residual vibration and final error describe an unfinished move")
    return None


def _linear_loop_stable(spec, K, args, reference):
    """The sampled loop (the run's rate and delay) on the spec's full-order FEM at the start and the
    target configurations: stable at each?"""
    from flexsim.linear.loop_analysis import analyze_loop

    Kss = K.to_statespace() if hasattr(K, "to_statespace") else K
    return {at: bool(analyze_loop(spec, Kss, args.rate, theta_rad=tuple(th), delay_samples=args.delay_samples).stable)
            for at, th in (("start", reference.start_rad), ("target", reference.target_rad))}


def _late_disturbance_warning(args):
    """One line when the --disturbance pulse starts after the run ends (it never acts)."""
    d = getattr(args, "disturbance", None)
    if d is not None and d[0] >= args.duration:
        return (f"warning: --disturbance starts at {d[0]:g} s, after the run ends ({args.duration:g} s): "
                f"it never acts")
    return None


def _friction_compensation(args, spec, K, record):
    """The run's Coulomb friction compensation: the controller file's own rule, ``spec``'s (the arm
    run) with ``--friction-compensation spec``, none with ``none``."""
    from flexsim.sim.friction_compensation import FrictionCompensation

    choice = getattr(args, "friction_compensation", None)
    if choice == "none":
        return None
    if not hasattr(K, "A"):
        if choice == "spec":
            raise SpecError(f"--friction-compensation spec: compensates the friction beside a linear controller; "
                            f"{args.controller!r} is a control law (add it to the law itself)")
        return None
    return FrictionCompensation.for_spec(spec) if choice == "spec" else FrictionCompensation.from_record(record)


def _run_one(spec, arm, K, record, args, reference, out, recorder=None, feedforward=None, friction_compensation=None):
    from flexsim.errors import SimulationDiverged
    from flexsim.sim.mujoco_loop import RunOptions, run_closed_loop

    from flexsim.sim.mujoco_loop import TorqueDisturbance

    dist = TorqueDisturbance(args.disturbance[0], args.disturbance[1], tuple(args.disturbance[2:])) \
        if getattr(args, "disturbance", None) else None
    options = RunOptions(duration_s=args.duration, rate_hz=args.rate, noise_std_rad=args.noise,
                         seed=args.seed, torque_limit_nm=args.torque_limit, disturbance=dist,
                         delay_samples=getattr(args, "delay_samples", 0))
    # With a recording process, the linear twin is computed there, beside the recording.
    twin_there = recorder is not None and bool(out) and hasattr(K, "A")    # a general law has no twin
    try:
        result = run_closed_loop(spec, arm, K, reference, options, linear_twin=not twin_there, feedforward=feedforward,
                                 friction_compensation=friction_compensation)
        error = None
    except SimulationDiverged as exc:
        result, error = exc.trace, exc
    if out:
        title = f"flexsim {record.get('name', 'run')}"
        recorded = recorder.record(result, out, title, twin=(spec, K) if twin_there else None) if recorder else None
        if recorded is None:
            from flexsim.io.record import record_run
            from flexsim.sim.mujoco_loop import with_linear_twin

            if twin_there:
                result = with_linear_twin(result, spec, K)
            record_run(result, out, title=title)
        else:
            result = recorded
    return result, error


def _reference_from_args(spec, args):
    from flexsim.sim.mujoco_loop import Reference

    start = args.start or spec.initial_angles_rad
    target = args.target or (start[0] + math.radians(30), start[1] + math.radians(30))
    if args.profile == "time-optimal":
        from flexsim.motion.planning import time_optimal_reference

        if getattr(args, "velocity_limit", None) is None or getattr(args, "acceleration_limit", None) is None:
            raise SpecError("--profile time-optimal: the minimum-time move within joint speed and acceleration "
                            "budgets; give both --velocity-limit W and --acceleration-limit A")
        return time_optimal_reference(tuple(start), tuple(target), args.velocity_limit, args.acceleration_limit)
    profile = "septic" if args.profile == "optimal" else args.profile      # optimal: planned in _planned
    return Reference(tuple(start), tuple(target), profile, args.move_time)


def _cmd_run(args):
    # The recording writer starts first, so rerun's import overlaps ours and the simulation.
    from flexsim.io import recorder_process

    recorder = recorder_process.start()
    try:
        return _run_command(args, recorder)
    finally:
        if recorder is not None:
            recorder.cancel()           # a no-op once it has recorded


def _rate_per_s(unit):
    """An argparse type: a joint budget > 0 in rad per second (or per second²), or with a deg suffix."""
    def parse(text):
        t = text.strip()
        try:
            value = math.radians(float(t[:-3])) if t.endswith("deg") else float(t)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: not a number ({unit}, or e.g. 90deg)") from None
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"{text!r}: must be finite and > 0 {unit}")
        return value
    return parse


def _planned_reference(args, spec, K, record, reference, linear):
    """The move as it runs: shaped and fed forward by the controller's own rule (flags override),
    or planned within --torque-limit (--profile optimal); (reference, feedforward, planned)."""
    import dataclasses

    from flexsim.motion.planning import plan_move
    from flexsim.motion.two_dof import TwoDof

    if args.shaper not in (None, "none") and not linear:
        raise SpecError(f"--shaper {args.shaper}: the shaper is designed on the closed loop's linear model, and "
                        f"{args.controller!r} is a control law without one; run it with --shaper none")
    plan = TwoDof.from_record(record) if linear else TwoDof()          # the controller's own, if it has one
    plan = dataclasses.replace(plan, **{k: getattr(args, k) for k in ("shaper", "shaper_modes", "shaper_at",
                                                                        "feedforward") if getattr(args, k) is not None})
    budgets = [f for f in ("velocity_limit", "acceleration_limit") if getattr(args, f, None) is not None]
    if args.profile != "optimal":
        if budgets and args.profile != "time-optimal":
            raise SpecError(f"--{budgets[0].replace('_', '-')} is a budget of a planned move: use it with --profile "
                            f"optimal --torque-limit NM, or --profile time-optimal")
        return (*plan.apply(spec, K, reference, args.rate, args.delay_samples), None)
    if args.torque_limit is None:
        raise SpecError("--profile optimal: plans the fastest move within the motor budget; give it with "
                        "--torque-limit NM")
    planned = plan_move(spec, K, reference.start_rad, reference.target_rad, args.torque_limit, args.rate,
                        args.delay_samples, "septic", plan, min_move_time_s=args.move_time_min,
                        velocity_limit_rad_s=getattr(args, "velocity_limit", None),
                        acceleration_limit_rad_s2=getattr(args, "acceleration_limit", None))
    return planned.reference, planned.feedforward, planned


def _run_command(args, recorder):
    from flexsim.io.controller_files import read_controller
    from flexsim.model.mujoco_arm import MujocoArm
    from flexsim.model.spec import load_arm_spec

    if args.duration <= 0:
        raise SpecError(f"--duration {args.duration!r}: must be > 0 s")
    if args.move_time <= 0:
        raise SpecError(f"--move-time {args.move_time!r}: must be > 0 s")
    if args.rate <= 0:
        raise SpecError(f"--rate {args.rate!r}: must be > 0 Hz")
    from flexsim.io.controller_files import check_rate, controller_id, run_arm_spec_path

    K, record = read_controller(args.controller)
    check_rate(record, args.rate)
    spec = load_arm_spec(args.config or run_arm_spec_path(record))
    _say_arm_of_object("run", args, record, spec)
    arm = MujocoArm.from_spec(spec, args.segments)
    reference = _reference_from_args(spec, args)
    linear = hasattr(K, "A")                # a state space; a general control law has no linear form
    reference, feedforward, planned = _planned_reference(args, spec, K, record, reference, linear)
    out = args.out or f"runs/{controller_id(args.controller)}.rrd"
    _claim_output(out, "--out" if args.out else "the recording", args)
    if args.log is not None:
        if Path(args.log).suffix not in (".csv", ".parquet"):
            raise SpecError(f"--log {args.log!r}: a log file ends in .csv or .parquet")
        _claim_output(args.log, "--log", args)
    warning = _unfinished_warning(reference, args.duration)
    if warning:
        print(f"flexsim run: {warning}", file=sys.stderr)
    late = _late_disturbance_warning(args)
    if late:
        print(f"flexsim run: {late}", file=sys.stderr)
    fc = _friction_compensation(args, spec, K, record)
    result, error = _run_one(spec, arm, K, record, args, reference, out, recorder, feedforward, fc)
    if args.log is not None:
        from flexsim.io.logs import log_from_run, write_log

        write_log(log_from_run(result, spec, args.controller), args.log)
    linear_ok = _linear_loop_stable(spec, K, args, reference) if linear else None
    # stable: the MuJoCo run stayed the arm's for its whole length AND the sampled linear loop is
    # stable at the start and the target; both said apart
    summary = {"controller": args.controller, "arm_spec": spec.name, "profile": reference.profile,
               "start_rad": list(reference.start_rad), "target_rad": list(reference.target_rad),
               "stable": bool(result.stable and all((linear_ok or {}).values())), "mujoco_bounded": result.stable,
               "linear_loop_stable": linear_ok, "recording": out,
               **{k: result.metrics.get(k) for k in ("theta1", "theta2", "tip", "torque")},
               "linear": result.linear_metrics, "warning": warning,
               "reference": {"end_s": reference.end_time_s, "added_s": getattr(reference, "added_s", 0.0),
                             "shaper": reference.shaper.to_dict() if hasattr(reference, "shaper") else None,
                             "feedforward": feedforward.to_dict() if feedforward is not None else None,
                             "planned": planned.to_dict() if planned is not None else None},
               "friction_compensation": fc.to_dict() if fc is not None else None}
    if args.json:
        _print_json(summary)
        return _report_error("run", error)
    head = (f"{record.get('name', args.controller)} on MuJoCo ({arm.segments} segments, {args.rate:g} Hz control, "
            f"{result.info.get('substeps', '?')} physics steps per sample)")
    return _report_run("run", head, result, reference, out, error, planned, fc)


def _say_arm_of_object(command, args, record, spec):
    """A controller object has no record to say its arm: say which one it runs on, and how to
    choose another (``evaluate`` runs it on its suite's arm, the same preset for the standard one)."""
    from flexsim.io.controller_record import OBJECT_METHODS

    if args.config is None and record.get("method") in OBJECT_METHODS:
        import os

        where = os.path.relpath(spec.source) if spec.source else spec.name
        print(f"flexsim {command}: {args.controller} has no record: it runs on {where} (the arm of the standard "
              f"suite, as in evaluate); --config FILE runs it on another", file=sys.stderr)


def _report_run(command, head, result, reference, out, error, planned=None, friction_compensation=None):
    """The human-readable end of `run` and `demo`: what moved, the metrics, where the recording is."""
    deg = lambda v: ", ".join(f"{math.degrees(a):.1f}" for a in v)  # noqa: E731
    print(f"{head}: {reference.profile} from ({deg(reference.start_rad)}) deg to ({deg(reference.target_rad)}) deg"
          + (f" in {reference.move_time_s:g} s" if reference.profile != "step" else ""))
    if hasattr(reference, "shaper"):
        modes = ", ".join(f"{w:.3g} rad/s (ζ {z:.3g})" for w, z in reference.shaper.modes)
        print(f"  shaped ({reference.shaper.kind}) for the closed-loop mode(s) {modes}: +{reference.added_s:.3f} s, "
              f"the reference ends at {reference.end_time_s:.3f} s")
    if result.feedforward is not None:
        print(f"  rigid inverse-dynamics feedforward: peak {abs(result.feedforward).max():.3g} N·m")
    fc = friction_compensation
    if fc is not None:
        print(f"  Coulomb friction compensation at rest from {fc.coulomb_nm[0]:g} / {fc.coulomb_nm[1]:g} N·m (MuJoCo "
              f"only: the linear twin has neither the friction nor the compensation)")
    if planned is not None:
        print(f"  planned within {planned.budget_nm:g} N·m: a {planned.move_time_s:.3f} s move (the linear loop's peak "
              f"{planned.peak_torque_nm:.3g} N·m)")
    if result.metrics:
        print(_metrics_table(result.metrics, result.linear_metrics))
    print(f"recording: {out}\n  open it on a desktop with: flexsim view {out}   (or: rerun {out})")
    return _report_error(command, error)


def _add_run_options(p, duration=3.0):
    p.add_argument("--duration", type=_duration, default=duration, metavar="T", help=f"seconds simulated (default {duration:g})")
    p.add_argument("--rate", type=_rate, default=1000.0, metavar="HZ", help="control sample rate (default 1000)")
    p.add_argument("--noise", type=_noise, default=0.0, metavar="RAD", help="joint-angle sensor noise, std (default 0)")
    p.add_argument("--seed", type=_seed, default=0, help="noise seed, 0 … 2^32-1 (default 0)")
    p.add_argument("--torque-limit", type=_torque, metavar="NM", help="saturate each torque at ±NM")
    p.add_argument("--disturbance", type=_disturbance, metavar="START,DURATION,TAU1,TAU2",
                   help="external torque pulse at the joints (s, s, N·m, N·m), also in the linear twin")
    p.add_argument("--delay-samples", type=int, choices=(0, 1), default=0, metavar="0|1",
                   help="1: a one-sample computation delay (the torque computed at a sample is applied from the next; "
                        "also in the linear twin)")
    p.add_argument("--config", metavar="F",
                   help="arm spec TOML (default: the arm the controller's record says it runs on; a controller "
                        "object without a record: models/two_link_motors.toml, as evaluate's standard suite; an older "
                        "file without one: models/two_link_damped.toml, Table I with beta = 2e-5 s)")
    p.add_argument("--segments", type=_segments, metavar="N", help="MuJoCo segments per link, 2-60 (default: spec; a stiff arm takes fewer with the automatic timestep, and the error says how many)")


def _controllers_dir():
    from flexsim.resources import CONTROLLERS_DIR

    return CONTROLLERS_DIR


def _damped():
    from flexsim.model.spec import DAMPED_ARM_SPEC_PATH

    return DAMPED_ARM_SPEC_PATH


def _register_run(add):
    p = add("run", "Run a controller in closed loop on the nonlinear MuJoCo arm, headless, recorded.")
    p.add_argument("--controller", required=True, metavar="F",
                   help="a controller file (controllers/*.npz) or package.module:object (a python-control StateSpace, "
                        "a flexsim ControlLaw or a function f(t_s, measured) -> torques)")
    p.add_argument("--start", type=_angles, metavar="A,B", help="start angles (default: spec's initial angles)")
    p.add_argument("--target", type=_angles, metavar="A,B", help="target angles, rad or deg suffix (default start + 30deg each)")
    p.add_argument("--profile", choices=["step", "quintic", "septic", "optimal", "time-optimal"], default="quintic",
                   help="reference (default quintic; septic: zero jerk at both ends too; optimal: the fastest septic "
                        "move the linear loop keeps within --torque-limit, planned with the controller's feedforward; "
                        "time-optimal: the minimum-time move within --velocity-limit and --acceleration-limit, a "
                        "trapezoidal velocity)")
    p.add_argument("--move-time", type=_move_time, default=1.0, metavar="T", help="move time in s (default 1)")
    p.add_argument("--move-time-min", type=_move_time, default=0.05, metavar="T",
                   help="--profile optimal: the shortest move the plan may choose, s (default 0.05)")
    p.add_argument("--velocity-limit", type=_rate_per_s("rad/s"), default=None, metavar="W",
                   help="--profile optimal or time-optimal: each joint's speed budget, rad/s (or e.g. 90deg)")
    p.add_argument("--acceleration-limit", type=_rate_per_s("rad/s²"), default=None, metavar="A",
                   help="--profile optimal or time-optimal: each joint's acceleration budget, rad/s² (or e.g. 500deg)")
    p.add_argument("--shaper", choices=shaper_choices(), default=None,
                   help="shape the reference for the closed loop's rigid modes (the controller on the spec's FEM, "
                        "with its payload; default: the controller file's own two_dof rule, else none)")
    p.add_argument("--shaper-at", choices=["start", "target", "path"], default=None,
                   help="the configuration whose closed-loop modes the shaper is designed for (default start; path: "
                        "the start's, halfway's and target's, convolved)")
    p.add_argument("--shaper-modes", type=_positive_int, default=None, metavar="N",
                   help="shape for the N slowest closed-loop modes (default 1: the slowest carries the ringing; "
                        "each more adds half its period)")
    p.add_argument("--feedforward", choices=feedforward_choices(), default=None,
                   help="rigid: add the rigid arm's inverse-dynamics torque of the (shaped) reference (default: the "
                        "controller file's own rule, else none)")
    p.add_argument("--friction-compensation", choices=["none", "spec"], default=None,
                   help="Coulomb friction compensation at rest beside the controller (flexsim.sim.friction_compensation): "
                        "spec: from the arm's [actuators] coulomb_nm; none: off (default: the controller file's own "
                        "rule, else none)")
    _add_run_options(p)
    p.add_argument("--out", type=_path, metavar="FILE.rrd", help="recording (default runs/CONTROLLER.rrd)")
    p.add_argument("--log", type=_path, metavar="FILE.csv|FILE.parquet",
                   help="also write the run as a rig would log it (flexsim.io.logs: time, commanded torques, encoder "
                        "angles, gauges and accelerometers where the arm has them, each with its unit)")
    _add_overwrite(p)
    p.add_argument("--json", action="store_true", help="print the metrics as JSON on stdout")
    p.set_defaults(func=_cmd_run)


def _cmd_paper(args):
    from pathlib import Path

    from flexsim.paper import reproduce_paper

    out = Path(args.out)
    report = reproduce_paper(args.config, out, progress=lambda m: print(f"  {m}", file=sys.stderr, flush=True),
                             controllers=Path(args.controllers), duration_s=args.duration)
    print(report["table"])
    print(f"figures and metrics.md in {out}/ ({report['time_s']:.0f} s)")
    return 0


def _register_paper(add):
    p = add("paper", "Regenerate the paper's Fig. 5-8 on the linear FEM loop and on MuJoCo, with a metrics table.")
    p.add_argument("--out", type=_path, default="runs/paper", metavar="DIR", help="default runs/paper")
    p.add_argument("--controllers", default=str(_controllers_dir()), metavar="DIR",
                   help="where the committed controllers are (default: the project's controllers/)")
    p.add_argument("--duration", type=_bounded(float, 0.1, 60, unit=" s"), default=3.0, metavar="T",
                   help="seconds per step response, 0.1-60 (default 3)")
    p.add_argument("--config", metavar="F", default=str(_damped()),
                   help="arm spec TOML of the MuJoCo arm (default models/two_link_damped.toml)")
    p.set_defaults(func=_cmd_paper)


def _cmd_demo(args):
    from pathlib import Path

    from flexsim.io.controller_files import read_controller, run_arm_spec_path
    from flexsim.model.mujoco_arm import MujocoArm
    from flexsim.model.spec import load_arm_spec

    path = Path(args.controller)
    K, record = read_controller(path)
    spec = load_arm_spec(args.config or run_arm_spec_path(record))
    _say_arm_of_object("demo", args, record, spec)
    arm = MujocoArm.from_spec(spec, args.segments)
    reference = _reference_from_args(spec, args)
    _claim_output(args.out, "--out", args)
    from flexsim.motion.two_dof import TwoDof

    plan = TwoDof.from_record(record) if hasattr(K, "A") else TwoDof()
    reference, feedforward = plan.apply(spec, K, reference, args.rate, getattr(args, "delay_samples", 0))
    fc = _friction_compensation(args, spec, K, record)
    result, error = _run_one(spec, arm, K, record, args, reference, args.out, feedforward=feedforward,
                             friction_compensation=fc)
    head = f"demo: {record['name']} controller ({record.get('method')}) on the nonlinear MuJoCo arm {spec.name}"
    return _report_run("demo", head, result, reference, args.out, error, friction_compensation=fc)


def _register_demo(add):
    p = add("demo", "The main job: a rest-to-rest manoeuvre of the recommended controller on MuJoCo, recorded.")
    p.add_argument("--controller", default=str(_controllers_dir() / "recommended.npz"), metavar="F",
                   help="default controllers/recommended.npz (on the motor preset it was designed for)")
    p.add_argument("--start", type=_angles, metavar="A,B")
    p.add_argument("--target", type=_angles, metavar="A,B", help="default: start + 30deg on each joint")
    p.add_argument("--profile", choices=["step", "quintic", "septic"], default="quintic")
    p.add_argument("--move-time", type=_move_time, default=1.0, metavar="T")
    _add_run_options(p, duration=3.0)
    p.add_argument("--out", type=_path, default="runs/demo.rrd", metavar="FILE.rrd")
    _add_overwrite(p)
    p.set_defaults(func=_cmd_demo)


def register(add):
    """Add this group's subcommands: ``add(name, help)`` returns a subparser."""
    _register_run(add)
    _register_paper(add)
    _register_demo(add)
