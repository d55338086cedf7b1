"""The ``flexsim`` command line: one subcommand per job, each a thin layer over the library.

Errors raised on purpose (:class:`~flexsim.errors.FlexsimError`) print one line and exit 2.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time

from .errors import FlexsimError, SpecError

__all__ = ["main"]


def _angles(text):
    """Parse 'A,B' in radians; 'A,Bdeg' or 'Adeg,Bdeg' in degrees."""
    parts = text.split(",")
    if len(parts) != 2:
        raise argparse.ArgumentTypeError(f"{text!r}: expected two angles 'A,B' (radians, or e.g. 30deg,60deg)")
    out = []
    for p in parts:
        p = p.strip()
        try:
            value = math.radians(float(p[:-3])) if p.endswith("deg") else float(p)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{p!r}: not a number") from None
        if not math.isfinite(value) or abs(value) > math.pi:
            raise argparse.ArgumentTypeError(f"{p!r}: angle must be finite and within ±pi rad (±180deg)")
        out.append(value)
    return tuple(out)


def _bounded(kind, low=None, high=None, low_open=False, unit="", hint=""):
    """An argparse type: a finite number in [low, high] (``low_open``: > low), with a message
    naming the bound and what to do."""
    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}: expected {'a whole number' if kind is int else 'a number'}"
                                             f"{' in ' + unit if unit else ''}") from None
        if kind is float and not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text!r}: must be a finite number")
        if low is not None and (value <= low if low_open else value < low):
            raise argparse.ArgumentTypeError(f"{text!r}: must be {'>' if low_open else '>='} {low:g}{unit}{hint}")
        if high is not None and value > high:
            raise argparse.ArgumentTypeError(f"{text!r}: at most {high:g}{unit}{hint}")
        return value
    return parse


_elements = _bounded(int, 2, 200, hint=" (the FEM is dense: 200 elements per link take minutes; 10 is accurate to "
                                       "0.2 % on the first modes)")
_segments = _bounded(int, 2, 60, hint=" (cost per simulated second grows as segments^3.3; 10 is the default)")
_duration = _bounded(float, 0, 3600, low_open=True, unit=" s")
_rate = _bounded(float, 0, 1e5, low_open=True, unit=" Hz")
_noise = _bounded(float, 0, 0.1, unit=" rad", hint=" (sensor noise std; 0.1 rad is already 6°)")
_seed = _bounded(int, 0, 2**32 - 1, hint=" (seeds are 0 … 2^32-1)")
_torque = _bounded(float, 0, 1e3, low_open=True, unit=" N·m")
_move_time = _bounded(float, 0, 3600, low_open=True, unit=" s")


def _positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: must be >= 1")
    return value


def _print_json(data):
    from .strict_json import dumps

    print(dumps(data, indent=2))


# --- modes --------------------------------------------------------------------------------------

def _cmd_modes(args):
    from .fem import arm_fem
    from .spec import load_arm_spec

    spec = load_arm_spec(args.config)
    model = arm_fem(spec, args.theta, args.elements)
    modes = model.modes
    count = min(args.count, len(modes.frequencies_hz))
    if args.plot:
        from .plots import plot_mode_shapes

        plot_mode_shapes(model, args.plot, count=min(count, 4))
    if args.json:
        _print_json({
            "arm": spec.name,
            "elements": model.elements_per_link,
            "theta": list(model.theta_rad),
            "frequencies_hz": modes.frequencies_hz[:count].tolist(),
            "damping_ratio": modes.damping_ratio[:count].tolist(),
            "rigid_modes": model.nrigid,
            "highest_frequency_hz": float(modes.frequencies_hz[-1]),
            "plot": args.plot,
        })
        return 0
    th = [math.degrees(a) for a in model.theta_rad]
    print(f"{spec.name}: {model.elements_per_link} elements per link, θ = ({th[0]:.2f}°, {th[1]:.2f}°), "
          f"{model.ndof} coordinates, {model.nrigid} rigid joint modes at 0 Hz")
    print(f"{'mode':>4}  {'f (Hz)':>11}  {'ω (rad/s)':>11}  {'ζ':>8}")
    for k in range(count):
        print(f"{k + 1:>4}  {modes.frequencies_hz[k]:>11.3f}  {modes.omega_rad_s[k]:>11.2f}  "
              f"{modes.damping_ratio[k]:>8.4f}")
    print(f"highest mode: {modes.frequencies_hz[-1]:.1f} Hz")
    if args.plot:
        print(f"mode shapes: {args.plot}")
    return 0


class _Parser(argparse.ArgumentParser):
    """One line on stderr and exit status 2 for a bad command line (``--help`` shows the usage)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser():
    parser = _Parser(
        prog="flexsim",
        description="Robust control testbed for flexible-link robot arms.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    def add(name, help_text):
        return sub.add_parser(name, help=help_text, description=help_text)

    p = add("modes", "Natural frequencies (and mode shapes) of the FEM model at a configuration.")
    p.add_argument("--config", metavar="F", help="arm spec TOML (default models/two_link.toml)")
    p.add_argument("--elements", type=_elements, metavar="N", help="elements per link, 2-200 (default: spec)")
    p.add_argument("--theta", type=_angles, metavar="A,B",
                   help="configuration θ1,θ2 in rad, or with 'deg' suffix (default: spec's initial angles)")
    p.add_argument("--count", type=_positive_int, default=8, metavar="K", help="modes to list (default 8)")
    p.add_argument("--plot", metavar="FILE.png", help="draw the first four mode shapes on the arm")
    p.add_argument("--json", action="store_true", help="print the numbers as JSON on stdout")
    p.set_defaults(func=_cmd_modes)

    for register in _EXTRA_COMMANDS:
        register(add)
    return parser


#: Later modules register their subcommands here: functions taking ``add(name, help)``.
_EXTRA_COMMANDS = []


def _join_negative_values(argv):
    """``--target -30deg,0`` → ``--target=-30deg,0``: argparse would take the value for an option."""
    out = []
    i = 0
    while i < len(argv):
        a = argv[i]
        if a.startswith("--") and "=" not in a and i + 1 < len(argv) and re.match(r"^-(\d|\.\d)", argv[i + 1]):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def _pin_blas_threads():
    """One BLAS thread unless the user chose otherwise: on 2 cores the default threads
    oversubscribe, and SLICOT, numpy and Clarabel ran 3-20× slower under load (README). Takes
    effect only if numpy is not loaded yet, which `import flexsim.cli` guarantees. flexsim never
    renders with MuJoCo (recordings go to rerun), so MuJoCo's OpenGL probing is skipped too
    (0.1 s of every command's start-up), unless MUJOCO_GL is set."""
    import os

    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    os.environ.setdefault("MUJOCO_GL", "disable")


def main(argv=None):
    _pin_blas_threads()
    try:
        parser = build_parser()
        argv = _join_negative_values(list(sys.argv[1:] if argv is None else argv))
        args = parser.parse_args(argv)
    except KeyboardInterrupt:
        print("flexsim: interrupted", file=sys.stderr)
        return 130
    try:
        return args.func(args)
    except FlexsimError as exc:
        print(f"flexsim {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # stdout closed early (`flexsim … --json | head`): not an error of ours, and no traceback.
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except KeyboardInterrupt:
        print(f"flexsim {args.command}: interrupted", file=sys.stderr)
        return 130



# --- model build --------------------------------------------------------------------------------

def _cmd_model_build(args):
    from .atomic import write_text_atomic
    from .mjcf import build_mjcf
    from .mujoco_arm import MujocoArm
    from .spec import load_arm_spec

    spec = load_arm_spec(args.config)
    xml = build_mjcf(spec, args.segments, timestep_s=args.timestep, integrator=args.integrator)
    arm = MujocoArm.from_xml(xml)   # refuse to write what MuJoCo would not load
    write_text_atomic(args.out, xml)
    print(f"wrote {args.out}: {arm.segments} segments per link, {arm.model.nv} DOF, timestep "
          f"{arm.timestep_s:g} s ({args.integrator}); view with: python -m mujoco.viewer --mjcf {args.out}")
    return 0


def _register_model(add):
    from .mjcf import INTEGRATORS

    p = add("model", "Build the MuJoCo (MJCF) model of the arm from its spec.")
    sub = p.add_subparsers(dest="model_command", metavar="ACTION", required=True)
    b = sub.add_parser("build", help="write the MJCF file", description="Write the MJCF model generated from the arm spec.")
    b.add_argument("--config", metavar="F", help="arm spec TOML (default models/two_link.toml)")
    b.add_argument("--segments", type=_segments, metavar="N", help="segments per link, 2-60 (default: spec)")
    b.add_argument("--timestep", type=float, metavar="S",
                   help="physics timestep in s (default: half the explicit limit 2/ω_max of the chain)")
    b.add_argument("--integrator", default="implicitfast", choices=list(INTEGRATORS),
                   help="MuJoCo integrator (default implicitfast: implicit in the hinge damping; discrete: stable at "
                        "large steps but numerically damped, not for free vibration)")
    b.add_argument("--out", default="models/two_link.xml", metavar="FILE.xml", help="default models/two_link.xml")
    b.set_defaults(func=_cmd_model_build)


# --- compare ------------------------------------------------------------------------------------

def _cmd_compare(args):
    from pathlib import Path

    from .compare import SWEEP_AMPLITUDES_DEG, compare_modes, compare_response, sweep_amplitudes
    from .fem import arm_fem
    from .mujoco_arm import MujocoArm
    from .plots import plot_comparison
    from .record import record_comparison
    from .spec import load_arm_spec

    spec = load_arm_spec(args.config)
    if args.duration <= 0:
        raise SpecError(f"--duration {args.duration!r}: must be > 0 s")
    fem = arm_fem(spec, elements=args.elements)
    arm = MujocoArm.from_spec(spec, args.segments)
    modes = compare_modes(spec, arm, fem)
    response = compare_response(spec, arm, fem, args.amplitude, args.duration)
    sweep = None
    if args.sweep:
        def progress(i, n, a):
            print(f"  sweep {i + 1}/{n}: {a:g} deg", file=sys.stderr, flush=True)
        sweep = sweep_amplitudes(spec, arm, fem, SWEEP_AMPLITUDES_DEG, progress=progress, duration_s=args.duration)
    out = Path(args.out)
    png = plot_comparison(modes, response, out / "compare.png", sweep)
    rrd = record_comparison(response, out / "compare.rrd")
    summary = {
        "segments": arm.segments, "elements": fem.elements_per_link, "timestep_s": arm.timestep_s,
        "modes": {"fem_hz": modes.fem_hz, "mujoco_hz": modes.mujoco_hz, "rel_err": modes.rel_err},
        "response": {"amplitude_deg": args.amplitude, "duration_s": args.duration,
                     "joint_excursion_deg": response.joint_excursion_deg, "nrmse": response.nrmse},
        "plot": str(png), "recording": str(rrd),
    }
    if sweep:
        summary["sweep"] = [{"amplitude_deg": r.amplitude_deg, "joint_excursion_deg": r.joint_excursion_deg,
                             "nrmse": r.nrmse} for r in sweep]
    if args.json:
        _print_json(summary)
        return 0
    print(f"{spec.name}: FEM {fem.elements_per_link} elements vs MuJoCo {arm.segments} segments per link "
          f"(timestep {arm.timestep_s:g} s)")
    print(f"{'mode':>4}  {'FEM (Hz)':>10}  {'MuJoCo (Hz)':>11}  {'error':>8}")
    for k, (a, b, e) in enumerate(zip(modes.fem_hz, modes.mujoco_hz, modes.rel_err), 1):
        print(f"{k:>4}  {a:>10.3f}  {b:>11.3f}  {100 * e:>7.3f}%")
    nr = response.nrmse
    print(f"pulse of {args.amplitude:g} deg per joint over {args.duration:g} s: NRMSE theta1 "
          f"{100 * nr['theta1']:.2f}%, theta2 {100 * nr['theta2']:.2f}%, v_tip {100 * nr['v_tip']:.2f}%")
    for r in sweep or []:
        nr = r.nrmse
        print(f"  {r.amplitude_deg:>6g} deg (moves {r.joint_excursion_deg.max():8.3f} deg): theta1 "
              f"{100 * nr['theta1']:8.2f}%  theta2 {100 * nr['theta2']:8.2f}%  v_tip {100 * nr['v_tip']:7.2f}%")
    print(f"plot: {png}\nrecording: {rrd}  (open with: flexsim view {rrd})")
    return 0


def _register_compare(add):
    DEFAULT_AMPLITUDE_DEG = 0.02     # flexsim.compare.DEFAULT_AMPLITUDE_DEG (not imported: --help stays fast)

    p = add("compare", "Check the MuJoCo model against the FEM model: frequencies and pulse responses.")
    p.add_argument("--config", metavar="F", help="arm spec TOML (default models/two_link.toml)")
    p.add_argument("--segments", type=_segments, metavar="N", help="MuJoCo segments per link, 2-60 (default: spec)")
    p.add_argument("--elements", type=_elements, metavar="N", help="FEM elements per link, 2-200 (default: spec)")
    p.add_argument("--amplitude", type=float, default=DEFAULT_AMPLITUDE_DEG, metavar="DEG",
                   help=f"rigid joint excursion of the pulse, degrees per joint (default {DEFAULT_AMPLITUDE_DEG})")
    p.add_argument("--duration", type=_duration, default=1.0, metavar="T", help="seconds simulated (default 1)")
    p.add_argument("--sweep", action="store_true", help="also sweep the amplitude from 0.01 to 30 deg")
    p.add_argument("--out", default="runs/compare", metavar="DIR", help="where the PNG and .rrd go (default runs/compare)")
    p.add_argument("--json", action="store_true", help="print a summary as JSON on stdout")
    p.set_defaults(func=_cmd_compare)


def _cmd_view(args):
    from .record import view

    return view(args.file)


def _register_view(add):
    p = add("view", "Open a .rrd recording in the rerun viewer.")
    p.add_argument("file", metavar="FILE.rrd")
    p.set_defaults(func=_cmd_view)


_EXTRA_COMMANDS.extend([_register_model, _register_compare, _register_view])


# --- synth, sweep ---------------------------------------------------------------------------------

def _synth_summary(d):
    r = d.record
    return {k: r[k] for k in ("name", "method", "n", "gamma", "nu", "gamma_bound", "nu_bound", "gamma_full_order",
                              "nu_full_order", "stable_full_order", "order", "full_order", "time_s")} | {
        "iterations": r["solver"]["iterations"], "status": r["solver"]["status"]}


def _fmt(x, spec=".4g"):
    return "—" if x is None else format(x, spec)


def _verification_lines(v):
    """Two lines: the loop on the spec's own FEM, continuous and sampled."""
    out = []
    for key, label in (("continuous", "continuous"), ("sampled", f"sampled {v['sampled'].get('rate_hz', 0):g} Hz")):
        a = v[key]
        z = ", ".join(_fmt(x, ".3f") for x in a["zeta_flex"])
        out.append(f"  {label:<16} stable = {a['stable']}, slowest pole Re = {_fmt(a['max_pole_real'], '.3g')} 1/s, "
                   f"ζ near flexible modes 1-4 = {z}")
    return out


def _synth_out(args, name):
    """Where the controller goes, checked before any solving. The default is under runs/, so the
    committed controllers/ are replaced only when asked for by name."""
    from pathlib import Path

    from .atomic import check_destination

    out = Path(args.out or f"runs/controllers/{name}.npz")
    if out.suffix != ".npz":
        raise SpecError(f"--out {str(out)!r}: controller files end in .npz")
    check_destination(out)
    check_destination(out.with_suffix(".json"))
    return str(out)


#: Method-specific ``synth`` options, as argparse destinations and the flags a user typed.
_SYNTH_OPTIONS = {"n": "--n", "order": "--order", "design": "--design", "kp": "--kp", "kd": "--kd",
                  "derivative_pole": "--derivative-pole", "reads": "--reads", "terms": "--terms",
                  "delay_samples": "--delay-samples"}


def _check_synth_options(args, method):
    """Every method-specific option given must be one the method takes (its registry entry)."""
    for dest, flag in _SYNTH_OPTIONS.items():
        if getattr(args, dest) is not None and dest not in method.options:
            takes = ", ".join(_SYNTH_OPTIONS[o] for o in method.options) or "none beyond --rate and --config"
            raise SpecError(f"{flag} does not apply to --method {method.name} (its options: {takes})")


def _cmd_synth_robust(args):
    from pathlib import Path

    from .arm_synthesis import save_controller
    from .robust_design import DEFAULT_CONDITIONS, LoopCondition, synthesize_robust
    from .spec import MOTORS_ARM_SPEC_PATH, load_arm_spec

    spec = load_arm_spec(args.config or MOTORS_ARM_SPEC_PATH)
    out = _synth_out(args, "robust")
    reads, terms = args.reads or "theta+tip", args.terms or 4
    if args.rate == 1000.0 and args.delay_samples is None:
        conditions = DEFAULT_CONDITIONS
    else:
        conditions = (LoopCondition(args.rate, args.delay_samples or 0),)
    print(f"robust structured H∞ design ({reads}, {terms} terms per joint) for {spec.name} over the grid, "
          f"loops: {', '.join(c.label() for c in conditions)} (several minutes) ...", file=sys.stderr, flush=True)
    d = synthesize_robust(spec, measure_v_tip=reads == "theta+tip", terms=terms, conditions=conditions,
                          name=Path(out).stem, progress=lambda msg: print(msg, file=sys.stderr, flush=True))
    save_controller(out, d)
    r = d.record
    if args.json:
        _print_json({"name": r["name"], "method": r["method"], "gamma_worst_case": r["robust"]["gamma_worst_case"],
                     "grid_check": r["robust"]["grid_check"], "controller_gains": r["controller_gains"],
                     "verification": r["verification"], "file": out, "time_s": r["time_s"]})
        return 0
    print(f"{d.name}: worst-case γ {_fmt(r['robust']['gamma_worst_case'])} over {len(r['robust']['per_plant'])} plants")
    _grid_check_lines(r["robust"]["grid_check"])
    _gains_line(r["controller_gains"])
    print(f"  {r['time_s']:.1f} s; wrote {out}")
    return 0


def _grid_check_lines(checks):
    from .robust_design import LoopCondition

    for c in checks:
        print(f"  {LoopCondition(c['rate_hz'], c['delay_samples']).label():<24} stable {c['stable']}/{c['total']}, "
              f"min ζ(modes 1,2) {_fmt(c['min_zeta_flex12'], '.4f')}, slowest pole {_fmt(c['max_pole_real'], '.4g')} 1/s")


def _gains_line(g):
    print(f"  high-frequency gain {g['hf_gain_nm_rad'][0]:.3g} / {g['hf_gain_nm_rad'][1]:.3g} N·m/rad, DC stiffness "
          f"{g['dc_stiffness_nm_rad'][0]:.3g} / {g['dc_stiffness_nm_rad'][1]:.3g} N·m/rad")


def _cmd_synth_lqg(args):
    from pathlib import Path

    from .arm_synthesis import save_controller
    from .lqg import synthesize_lqg
    from .spec import MOTORS_ARM_SPEC_PATH, load_arm_spec

    spec = load_arm_spec(args.config or MOTORS_ARM_SPEC_PATH)
    out = _synth_out(args, "lqg")
    reads = args.reads or "theta+tip"
    delay = 1 if args.delay_samples is None else args.delay_samples
    print(f"LQG ({reads}) for {spec.name} at its own configuration, discrete at {args.rate:g} Hz with a "
          f"{delay}-sample delay ...", file=sys.stderr, flush=True)
    d = synthesize_lqg(spec, args.rate, delay, reads == "theta+tip", name=Path(out).stem,
                       progress=lambda msg: print(msg, file=sys.stderr, flush=True))
    save_controller(out, d)
    r = d.record
    if args.json:
        _print_json({k: r[k] for k in ("name", "method", "controller_order", "lqg", "grid_check", "controller_gains",
                                       "verification", "time_s")} | {"file": out})
        return 0
    info = r["lqg"]
    print(f"{d.name}: {info['design_states']}-state design (rigid + {info['flexible_modes']} flexible modes), "
          f"controller order {r['controller_order']}")
    print(f"  on the spec's own full-order FEM ({spec.name}, nominal configuration):")
    print("\n".join(_verification_lines(r["verification"])))
    print("  over the grid (an LQG is made for one model):")
    _grid_check_lines(r["grid_check"])
    _gains_line(r["controller_gains"])
    print(f"  {r['time_s']:.1f} s; wrote {out}")
    return 0


def _cmd_synth_registered(args, method):
    """A method registered beyond the built-in ones: its function called with the spec, the rate,
    the file's name and the options it takes (those given)."""
    from pathlib import Path

    from .controller_files import save_controller
    from .spec import MOTORS_ARM_SPEC_PATH, load_arm_spec

    spec = load_arm_spec(args.config or MOTORS_ARM_SPEC_PATH)
    out = _synth_out(args, method.name)
    options = {o: getattr(args, o) for o in method.options if getattr(args, o) is not None}
    print(f"{method.name}: {method.summary} ...", file=sys.stderr, flush=True)
    d = method.load()(spec, rate_hz=args.rate, name=Path(out).stem, **options)
    save_controller(out, d)
    if args.json:
        _print_json(d.record | {"file": out})
        return 0
    print(f"{d.name}: {method.name}, controller order {d.controller.nstates}; wrote {out}")
    if "verification" in d.record:
        print("\n".join(_verification_lines(d.record["verification"])))
    return 0


def _cmd_synth(args):
    from .arm_synthesis import save_controller, synthesize, synthesize_collocated
    from .design import load_design_spec
    from .methods import get_method
    from .spec import MOTORS_ARM_SPEC_PATH, load_arm_spec

    method = get_method(args.method)
    _check_synth_options(args, method)
    if args.method == "robust":
        return _cmd_synth_robust(args)
    if args.method == "lqg":
        return _cmd_synth_lqg(args)
    if args.method not in ("pd", "tuned", "h2", "hinf", "mixed"):
        return _cmd_synth_registered(args, method)
    if args.method in ("pd", "tuned"):
        spec = load_arm_spec(args.config or MOTORS_ARM_SPEC_PATH)
        out = _synth_out(args, args.method)
        what = ("PD (kd tuned for first-mode damping)" if args.kd is None else "PD") if args.method == "pd" else \
            "multi-model tuned collocated controller (a few minutes)"
        print(f"{what} for {spec.name}, sampled at {args.rate:g} Hz ...", file=sys.stderr, flush=True)
        from pathlib import Path

        d = synthesize_collocated(spec, args.method, rate_hz=args.rate, kp_nm_rad=args.kp or (1.0, 1.0),
                                  kd_nms_rad=args.kd, pole_rad_s=args.derivative_pole or 2000.0,
                                  name=Path(out).stem,
                                  progress=lambda msg: print(msg, file=sys.stderr, flush=True))
        save_controller(out, d)
        r = d.record
        if args.json:
            _print_json({"name": r["name"], "method": r["method"], "gains": r["gains"], "verification": r["verification"],
                         "file": out, "time_s": r["time_s"]})
            return 0
        print(f"{d.name}: gains {json.dumps(r['gains'])}")
        print(f"  on the spec's own full-order FEM ({spec.name}, nominal configuration):")
        print("\n".join(_verification_lines(r["verification"])))
        print(f"  {r['time_s']:.1f} s; wrote {out}; check the workspace with: flexsim robust --controller {out}")
        return 0
    spec = load_arm_spec(args.config)
    design = load_design_spec(args.design)
    if args.order is not None:
        flex = (args.order - 12) // 2
        if flex < 0 or 12 + 2 * flex != args.order:
            raise SpecError(f"--order {args.order}: the design order is 4 rigid + 8 weight states + 2 per "
                            f"flexible mode, so an even number >= 12")
        design = type(design)(**{**design.to_dict(), "flexible_modes": flex}, source=design.source)
    if args.method != "mixed" and args.n is not None:
        raise SpecError("--n applies to --method mixed only")
    n = args.n if args.n is not None else 5.0
    out = _synth_out(args, args.method if args.method != "mixed" else f"mixed_n{n:g}")
    print(f"synthesizing {args.method} controller (order {12 + 2 * design.flexible_modes}) ...", file=sys.stderr,
          flush=True)
    d = synthesize(spec, design, args.method, n=n, rate_hz=args.rate)
    save_controller(out, d)
    summary = _synth_summary(d) | {"file": out, "verification": d.record["verification"]}
    if args.json:
        _print_json(summary)
        return 0
    r = d.record
    print(f"{d.name}: γ = {_fmt(r['gamma'])} (bound {_fmt(r['gamma_bound'])}), ν = {_fmt(r['nu'])} "
          f"(bound {_fmt(r['nu_bound'])}) on the {r['order']}-state design plant")
    print(f"  all FEM modes with the design's damping ({r['full_order']} states): stable = {r['stable_full_order']}, "
          f"γ = {_fmt(r['gamma_full_order'])}, ν = {_fmt(r['nu_full_order'])}")
    print(f"  on the spec's own full-order FEM ({spec.name}, its own damping, weights excluded):")
    print("\n".join(_verification_lines(r["verification"])))
    print(f"  solver {r['solver']['status']}, {r['solver']['iterations']} iterations, {r['time_s']:.1f} s; wrote {out}")
    return 0


def _register_synth(add):
    from .methods import METHODS

    p = add("synth", "Synthesize an arm controller by one of the registered methods (--method); each verified on "
                     "the spec's own full-order FEM.")
    p.add_argument("--method", required=True, choices=list(METHODS), metavar="METHOD",
                   help="; ".join(f"{m.name}: {m.summary}" for m in METHODS.values()))
    p.add_argument("--reads", choices=["theta", "theta+tip"], default=None,
                   help="robust, lqg: what the controller measures (default theta+tip: joint angles and v_tip)")
    p.add_argument("--terms", type=_bounded(int, 1, 6), default=None, metavar="N",
                   help="robust: derivative/lead terms per joint (default 4)")
    p.add_argument("--delay-samples", type=int, choices=(0, 1), default=None, metavar="0|1",
                   help="robust: design for one loop (--rate, this delay) instead of the default three "
                        "(1 kHz with a one-sample delay, 500 Hz, 1 kHz); lqg: the delay of the loop it is "
                        "designed for (default 1)")
    p.add_argument("--rate", type=_rate, default=1000.0, metavar="HZ",
                   help="sample rate of the sampled-data verification (and of the pd/tuned design); default 1000")
    p.add_argument("--kp", type=_pair, metavar="K1,K2", help="pd: proportional gains, N·m/rad (default 1,1)")
    p.add_argument("--kd", type=_pair, metavar="D1,D2",
                   help="pd: derivative gains, N·m·s/rad (default: tuned for the largest first-mode damping)")
    p.add_argument("--derivative-pole", type=_bounded(float, 0, 1e7, low_open=True, unit=" rad/s"), default=None,
                   metavar="RAD_S",
                   help="pd: derivative filter pole, rad/s (default 2000)")
    p.add_argument("--n", type=_bounded(float, 0, 1e4, low_open=True), metavar="N", help="mixed: ‖T2‖₂ ≤ n·ν0 (default 5)")
    p.add_argument("--order", type=_bounded(int, 12, 60, hint=" (the LMI cost grows like order^4: 40 takes ~30 s)"),
                   metavar="R", help="design order (even, 12-60; default from the design spec: 24)")
    p.add_argument("--config", metavar="F", help="arm spec TOML (default models/two_link.toml for the LMI methods, "
                                                 "models/two_link_motors.toml for the others)")
    p.add_argument("--design", metavar="F", help="design spec TOML (default models/design.toml)")
    p.add_argument("--out", metavar="FILE.npz", help="default runs/controllers/METHOD.npz (mixed: mixed_nN.npz); "
                                                   "--out controllers/NAME.npz replaces a committed one")
    p.add_argument("--json", action="store_true", help="print a summary as JSON on stdout")
    p.set_defaults(func=_cmd_synth)


def _pair(text):
    parts = text.split(",")
    try:
        vals = tuple(float(x) for x in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected two numbers 'A,B'") from None
    if len(vals) != 2 or not all(math.isfinite(v) and v > 0 for v in vals):
        raise argparse.ArgumentTypeError(f"{text!r}: expected two finite numbers > 0, 'A,B'")
    return vals


def _parse_ns(text):
    try:
        ns = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected numbers like 1,2,3,5") from None
    if not ns or any(n <= 0 for n in ns):
        raise argparse.ArgumentTypeError(f"{text!r}: every n must be > 0")
    return ns


def _cmd_sweep_robust(args):
    import json as _json
    from pathlib import Path

    from .atomic import write_text_atomic
    from .plots import plot_robust_tradeoff
    from .robust_sweep import robust_tradeoff
    from .spec import MOTORS_ARM_SPEC_PATH, load_arm_spec

    if args.design is not None or args.save is not None:
        raise SpecError("--design and --save apply to the paper's sweep, not --robust")
    spec = load_arm_spec(args.config or MOTORS_ARM_SPEC_PATH)
    out = Path(args.out)
    start = None
    start_file = args.start or ("controllers/recommended.npz" if args.terms == 4 else None)
    if start_file:
        from .controller_files import read_controller

        record = read_controller(start_file)[1]
        try:
            start = record["robust"]["rounds"][-1]["parameters"]
        except (KeyError, IndexError):
            raise SpecError(f"--start {start_file}: not a robust design's record (no robust.rounds parameters)") from None
    t_start = time.perf_counter()

    def progress(msg):
        print(f"  [{time.perf_counter() - t_start:5.0f} s] {msg}", file=sys.stderr, flush=True)

    print(f"robust γ/ν trade-off for {spec.name} over the model set, n = {', '.join(f'{n:g}' for n in args.n or (1.5, 2, 5, 10))} "
          f"(minutes per design) ...", file=sys.stderr, flush=True)
    from .loop_analysis import GridSpec

    res = robust_tradeoff(spec, ns=args.n or (1.5, 2, 5, 10), grid=args.grid or GridSpec(), terms=args.terms,
                          start_x=start, progress=progress)
    points = [p.to_dict() for p in res["points"]]
    plot_robust_tradeoff(points, res["nu0"], out / "pareto_robust.png",
                         title=f"{spec.name}: worst case over {res['plants']} plants (arm variants × loops)")
    table = ["| design | γ (worst case) | ν (worst case) | " + " | ".join(
        f"stable at {c['rate_hz']:g} Hz{', delay' if c['delay_samples'] else ''}" for c in points[0]["grid"]) + " |",
             "|---|---|---|" + "---|" * len(points[0]["grid"])]
    for p in points:
        label = "H2 design" if p["n"] is None else f"n = {p['n']:g}"
        if p["error"]:
            table.append(f"| {label} | failed: {p['error'][:90]} | |" + " |" * len(points[0]["grid"]))
            continue
        table.append(f"| {label} | {_fmt(p['gamma'])} | {_fmt(p['nu'])} | " +
                     " | ".join(f"{c['stable']}/{c['total']}" for c in p["grid"]) + " |")
    text = "\n".join(table)
    write_text_atomic(out / "sweep_robust.md", f"ν0 = {res['nu0']:.5g} (bounds from {res['nu0_bound_basis']:.5g}); "
                                                f"{res['plants']} plants; {res['time_s']:.0f} s\n\n{text}\n")
    if args.json:
        _print_json({k: v for k, v in res.items() if k != "points"} | {"points": points, "out": str(out)})
        return 0
    print(text)
    print(f"ν0 = {res['nu0']:.5g}; {res['time_s']:.0f} s; figure and table in {out}/")
    return 0


def _cmd_sweep(args):
    from pathlib import Path

    if args.robust:
        return _cmd_sweep_robust(args)
    if args.start is not None or args.grid is not None or args.terms != 4:
        raise SpecError("--start, --grid and --terms apply to --robust only")

    from .arm_synthesis import paper_workflow, save_controller
    from .atomic import write_text_atomic
    from .design import load_design_spec
    from .linear_loop import step_responses
    from .plots import plot_pareto, plot_step_responses
    from .spec import load_arm_spec

    spec = load_arm_spec(args.config)
    design = load_design_spec(args.design)
    t_start = time.perf_counter()

    def progress(msg):
        print(f"  [{time.perf_counter() - t_start:5.1f} s] {msg}", file=sys.stderr, flush=True)

    res = paper_workflow(spec, design, args.n or [1, 2, 3, 5, 7, 10, 20], progress=progress)
    out = Path(args.out)
    rows = []
    for label, d in [("h2", res["h2"]), ("hinf", res["hinf"])] + [(f"n={n:g}", d) for n, d in res["mixed"]]:
        if isinstance(d, Exception):
            rows.append({"design": label, "n": float(label[2:]), "error": str(d)})
            continue
        rows.append({"design": label} | _synth_summary(d))
    mixed_rows = [r for r in rows if r["design"].startswith("n=")]
    plot_pareto(mixed_rows, out / "pareto.png", res["nu0"])
    arm = res["plants"].arm_full
    responses = {}
    t = None
    for label, d in [("H2", res["h2"]), ("H∞", res["hinf"])] + [(f"n={n:g}", d) for n, d in res["mixed"]
                                                               if not isinstance(d, Exception)]:
        t, y = step_responses(arm, d.controller, duration_s=3.0)
        responses[label] = y
    plot_step_responses(t, {k: v for k, v in responses.items() if k.startswith("n=")}, out / "steps_mixed.png",
                        "mixed H2/H∞ designs: linear closed loop on the full FEM plant (Fig. 7)")
    plot_step_responses(t, {k: responses[k] for k in ("H2", "H∞")}, out / "steps_h2_hinf.png",
                        "H2 and H∞ designs: linear closed loop on the full FEM plant (Fig. 5–6)")
    if args.save:
        for d in [res["h2"], res["hinf"]] + [d for _, d in res["mixed"] if not isinstance(d, Exception)]:
            save_controller(Path(args.save) / f"{d.name}.npz", d)
    table = ["| design | γ | ν | γ full order | ν full order | stable (full) | iterations | time (s) |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        if "error" in r:
            table.append(f"| {r['design']} | infeasible or failed: {r['error'][:90]} | | | | | | |")
            continue
        table.append(f"| {r['design']} | {_fmt(r['gamma'])} | {_fmt(r['nu'])} | {_fmt(r['gamma_full_order'])} | "
                     f"{_fmt(r['nu_full_order'])} | {r['stable_full_order']} | {r['iterations']} | {r['time_s']:.1f} |")
    text = "\n".join(table)
    write_text_atomic(out / "sweep.md", f"ν0 = {res['nu0']:.5g}; workflow wall time {res['time_s']:.1f} s\n\n{text}\n")
    if args.json:
        _print_json({"nu0": res["nu0"], "time_s": res["time_s"], "designs": rows, "out": str(out)})
        return 0
    print(text)
    print(f"ν0 = {res['nu0']:.5g}; whole workflow {res['time_s']:.1f} s; figures in {out}/")
    return 0


def _register_sweep(add):
    p = add("sweep", "The paper's workflow: H2, H∞ and mixed designs over n (Fig. 7 trade-off); with --robust, "
                     "the trade-off as the worst case over the robust design's model set.")
    p.add_argument("--n", type=_parse_ns, default=None, metavar="N1,N2,...",
                   help="factors n of ‖T2‖₂ ≤ n·ν0 (default 1,2,3,5,7,10,20; --robust: 1.5,2,5,10)")
    p.add_argument("--robust", action="store_true",
                   help="the trade-off over the model set (arm variants × loop conditions) with the robust "
                        "designs' structure and pole regions, on models/two_link_motors.toml (tens of minutes)")
    p.add_argument("--start", metavar="F.npz", help="--robust: warm-start the designs from this robust controller "
                                                     "(default controllers/recommended.npz with --terms 4)")
    p.add_argument("--grid", type=_grid, metavar="'theta2=.. payload=.. e=..'",
                   help="--robust: the model set's grid (default: flexsim robust's 132 points)")
    p.add_argument("--terms", type=_bounded(int, 1, 6), default=4, metavar="N",
                   help="--robust: derivative/lead terms per joint (default 4)")
    p.add_argument("--config", metavar="F", help="arm spec TOML (default models/two_link.toml)")
    p.add_argument("--design", metavar="F", help="design spec TOML (default models/design.toml)")
    p.add_argument("--out", default="runs/sweep", metavar="DIR", help="figures and table (default runs/sweep)")
    p.add_argument("--save", metavar="DIR", help="also save every controller into DIR")
    p.add_argument("--json", action="store_true", help="print the table as JSON on stdout")
    p.set_defaults(func=_cmd_sweep)


# --- robust ---------------------------------------------------------------------------------------

def _grid(text):
    """'theta2=-150:150:30deg payload=0,0.05,0.1,0.2 e=0.8,1,1.2' (any subset, ';' or spaces between)."""
    from .loop_analysis import GridSpec

    fields = {"theta2": "theta2_rad", "payload": "payload_kg", "e": "e_factor"}
    values = {}
    for item in text.replace(";", " ").split():
        key, sep, rest = item.partition("=")
        if not sep or key not in fields:
            raise argparse.ArgumentTypeError(f"{item!r}: expected theta2=..., payload=... or e=... "
                                             f"(e.g. 'theta2=-150:150:30deg payload=0,0.2 e=1')")
        deg = key == "theta2" and rest.endswith("deg")
        body = rest[:-3] if deg else rest
        try:
            if ":" in body:
                a, b, c = (float(x) for x in body.split(":"))
                if not c > 0 or b < a:
                    raise ValueError
                vals = [a + i * c for i in range(int(math.floor((b - a) / c + 1e-9)) + 1)]
            else:
                vals = [float(x) for x in body.split(",") if x]
        except ValueError:
            raise argparse.ArgumentTypeError(f"{item!r}: values as A,B,C or START:STOP:STEP (STEP > 0)") from None
        if not vals or len(vals) > 1000:
            raise argparse.ArgumentTypeError(f"{item!r}: between 1 and 1000 values")
        values[fields[key]] = tuple(math.radians(v) if deg else v for v in vals)
    try:
        return GridSpec(**values)
    except SpecError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _cmd_robust(args):
    from .controller_files import load_controller
    from .loop_analysis import GridSpec, robustness_grid
    from .spec import MOTORS_ARM_SPEC_PATH, load_arm_spec

    K, record = load_controller(args.controller)
    spec = load_arm_spec(args.config or MOTORS_ARM_SPEC_PATH)
    grid = args.grid or GridSpec()
    if grid.size > 5000:
        raise SpecError(f"--grid has {grid.size} points: at most 5000 (about a second per 50 points)")
    t0 = time.perf_counter()

    def progress(i, n):
        if i % 22 == 0 or i == n:
            print(f"  {i}/{n} points", file=sys.stderr, flush=True)

    from .loop_analysis import controller_gains

    rep = robustness_grid(spec, K, grid, rate_hz=args.rate, progress=progress, delay_samples=args.delay_samples,
                          margins=not args.no_margins)
    data = rep.to_dict() | {"controller": args.controller, "time_s": time.perf_counter() - t0,
                            "controller_gains": controller_gains(K, args.rate)}
    if args.plot:
        from pathlib import Path

        from .margins import nominal_sensitivities
        from .plots import plot_robustness, plot_sensitivities

        name = record.get("name", args.controller)
        plot_robustness(data, args.plot, title=f"{name} on {spec.name}: full-order FEM, its own damping")
        f_hz, curves = nominal_sensitivities(spec, K, args.rate, args.delay_samples)
        sigma = str(Path(args.plot).with_name(Path(args.plot).stem + "_sigma.png"))
        delay = f", {args.delay_samples}-sample delay" if args.delay_samples else ""
        plot_sensitivities(f_hz, curves, sigma, title=f"{name} on {spec.name} at its own configuration: sampled at "
                                                      f"{args.rate:g} Hz{delay}, full-order FEM")
        data["plot"], data["plot_sigma"] = args.plot, sigma
    if args.json:
        _print_json(data)
        return 0
    print(f"{record.get('name', args.controller)} on {spec.name} (full-order FEM, its own damping, "
          f"θ1 = {math.degrees(grid.theta1_rad):.0f}°), {grid.size} points of θ2 × payload × E:")
    for key in ("continuous", "sampled"):
        summ = data[key]
        if not summ:
            continue
        label = key if key == "continuous" else f"sampled at {summ['rate_hz']:g} Hz" + (
            f", {summ['delay_samples']}-sample delay" if summ.get("delay_samples") else "")
        extra = f", max |z| {summ['max_abs_z']:.6f}" if key == "sampled" else ""
        print(f"  {label:<20} stable {summ['stable']}/{summ['total']}, min ζ(modes 1,2) "
              f"{_fmt(summ['min_zeta_flex12'], '.4f')}, slowest pole Re {_fmt(summ['max_pole_real'], '.4g')} 1/s{extra}")
        if key == "sampled" and "min_disk_margin" in summ:
            delay_ms = summ["min_delay_margin_s"]
            print(f"  {'':<20} least disk margin {_fmt(summ['min_disk_margin'], '.3f')} (±"
                  f"{_fmt(summ['min_disk_gain_margin_db'], '.2f')} dB, ±{_fmt(summ['min_disk_phase_margin_deg'], '.1f')}°"
                  f" at each torque input), least delay margin "
                  f"{'none below Nyquist' if delay_ms is None else f'{1e3 * delay_ms:.3g} ms'}")
    g = data["controller_gains"]
    print(f"  controller: high-frequency gain {_fmt(g['hf_gain_nm_rad'][0], '.3g')} / {_fmt(g['hf_gain_nm_rad'][1], '.3g')} "
          f"N·m/rad, DC stiffness {_fmt(g['dc_stiffness_nm_rad'][0], '.3g')} / {_fmt(g['dc_stiffness_nm_rad'][1], '.3g')} "
          f"N·m/rad (shoulder / elbow)")
    print(f"  ({data['time_s']:.1f} s)" + (f"; heat map: {args.plot}; S, T, KS: {data['plot_sigma']}"
                                          if args.plot else ""))
    return 0


def _register_robust(add):
    p = add("robust", "Closed-loop poles of a controller over θ2 × payload × E on the spec's full-order FEM, "
                      "continuous and sampled.")
    p.add_argument("--controller", required=True, metavar="F", help="controllers/*.npz")
    p.add_argument("--config", metavar="F", help="arm spec TOML (default models/two_link_motors.toml)")
    p.add_argument("--rate", type=_rate, default=1000.0, metavar="HZ", help="sample rate of the sampled loop "
                                                                              "(default 1000)")
    p.add_argument("--grid", type=_grid, metavar="'theta2=.. payload=.. e=..'",
                   help="default 'theta2=-150:150:30deg payload=0,0.05,0.1,0.2 e=0.8,1,1.2' (132 points)")
    p.add_argument("--delay-samples", type=int, choices=(0, 1), default=0, metavar="0|1",
                   help="1: a one-sample computation delay in the sampled loop")
    p.add_argument("--no-margins", action="store_true",
                   help="skip the disk and delay margins of the sampled loop (about 0.1 s per point)")
    p.add_argument("--plot", metavar="FILE.png", help="heat map over θ2 × payload, and FILE_sigma.png: singular "
                                                     "values of S, T and KS at the spec's configuration")
    p.add_argument("--json", action="store_true", help="print the report as JSON on stdout")
    p.set_defaults(func=_cmd_robust)


_EXTRA_COMMANDS.extend([_register_synth, _register_sweep, _register_robust])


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
                  row(f"{j} settling time (2%)", (j, "settling_time_s"), unit="s"),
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


def _run_one(spec, arm, K, record, args, reference, out, recorder=None):
    from .errors import SimulationDiverged
    from .sim import RunOptions, run_closed_loop

    from .sim import TorqueDisturbance

    dist = TorqueDisturbance(args.disturbance[0], args.disturbance[1], tuple(args.disturbance[2:])) \
        if getattr(args, "disturbance", None) else None
    options = RunOptions(duration_s=args.duration, rate_hz=args.rate, noise_std_rad=args.noise,
                         seed=args.seed, torque_limit_nm=args.torque_limit, disturbance=dist,
                         delay_samples=getattr(args, "delay_samples", 0))
    # With a recording process, the linear twin is computed there, beside the recording.
    twin_there = recorder is not None and bool(out)
    try:
        result = run_closed_loop(spec, arm, K, reference, options, linear_twin=not twin_there)
        error = None
    except SimulationDiverged as exc:
        result, error = exc.trace, exc
    if out:
        title = f"flexsim {record.get('name', 'run')}"
        recorded = recorder.record(result, out, title, twin=(spec, K) if twin_there else None) if recorder else None
        if recorded is None:
            from .record import record_run
            from .sim import with_linear_twin

            if twin_there:
                result = with_linear_twin(result, spec, K)
            record_run(result, out, title=title)
        else:
            result = recorded
    return result, error


def _reference_from_args(spec, args):
    from .sim import Reference

    start = args.start or spec.initial_angles_rad
    target = args.target or (start[0] + math.radians(30), start[1] + math.radians(30))
    return Reference(tuple(start), tuple(target), args.profile, args.move_time)


def _cmd_run(args):
    # The recording writer starts first, so rerun's import overlaps ours and the simulation.
    from . import recorder_process

    recorder = recorder_process.start()
    try:
        return _run_command(args, recorder)
    finally:
        if recorder is not None:
            recorder.cancel()           # a no-op once it has recorded


def _run_command(args, recorder):
    from pathlib import Path

    from .controller_files import read_controller
    from .mujoco_arm import MujocoArm
    from .spec import load_arm_spec

    if args.duration <= 0:
        raise SpecError(f"--duration {args.duration!r}: must be > 0 s")
    if args.move_time <= 0:
        raise SpecError(f"--move-time {args.move_time!r}: must be > 0 s")
    if args.rate <= 0:
        raise SpecError(f"--rate {args.rate!r}: must be > 0 Hz")
    from .controller_files import run_arm_spec_path

    K, record = read_controller(args.controller)
    spec = load_arm_spec(args.config or run_arm_spec_path(record))
    arm = MujocoArm.from_spec(spec, args.segments)
    reference = _reference_from_args(spec, args)
    out = args.out or f"runs/{Path(args.controller).stem}.rrd"
    from .atomic import check_destination

    check_destination(out)
    warning = _unfinished_warning(reference, args.duration)
    if warning:
        print(f"flexsim run: {warning}", file=sys.stderr)
    result, error = _run_one(spec, arm, K, record, args, reference, out, recorder)
    summary = {"controller": args.controller, "profile": reference.profile, "start_rad": list(reference.start_rad),
               "target_rad": list(reference.target_rad), "stable": result.stable, "recording": out,
               **{k: result.metrics.get(k) for k in ("theta1", "theta2", "tip", "torque")},
               "linear": result.linear_metrics, "warning": warning}
    if args.json:
        _print_json(summary)
        return _report_error("run", error)
    head = (f"{record.get('name', args.controller)} on MuJoCo ({arm.segments} segments, {args.rate:g} Hz control, "
            f"{result.info.get('substeps', '?')} physics steps per sample)")
    return _report_run("run", head, result, reference, out, error)


def _report_run(command, head, result, reference, out, error):
    """The human-readable end of `run` and `demo`: what moved, the metrics, where the recording is."""
    deg = lambda v: ", ".join(f"{math.degrees(a):.1f}" for a in v)  # noqa: E731
    print(f"{head}: {reference.profile} from ({deg(reference.start_rad)}) deg to ({deg(reference.target_rad)}) deg"
          + (f" in {reference.move_time_s:g} s" if reference.profile == "quintic" else ""))
    if result.metrics:
        print(_metrics_table(result.metrics, result.linear_metrics))
    print(f"recording: {out}\n  open it on a desktop with: flexsim view {out}   (or: rerun {out})")
    return _report_error(command, error)


def _report_error(command, error):
    if error is None:
        return 0
    print(f"flexsim {command}: error: {error}", file=sys.stderr)
    return 2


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
                   help="arm spec TOML (default: the arm a pd/tuned controller was designed for, as its record says, "
                        "else models/two_link_damped.toml: Table I with beta = 2e-5 s; the undamped paper preset "
                        "leaves its kHz modes marginally unstable under the LMI controllers)")
    p.add_argument("--segments", type=_segments, metavar="N", help="MuJoCo segments per link, 2-60 (default: spec)")


def _disturbance(text):
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected START,DURATION,TAU1,TAU2 (four numbers)") from None
    if len(vals) != 4 or not all(math.isfinite(v) for v in vals):
        raise argparse.ArgumentTypeError(f"{text!r}: expected START,DURATION,TAU1,TAU2 (four finite numbers)")
    if vals[0] < 0 or vals[1] <= 0:
        raise argparse.ArgumentTypeError(f"{text!r}: START must be >= 0 s and DURATION > 0 s")
    return vals


def _controllers_dir():
    from .resources import CONTROLLERS_DIR

    return CONTROLLERS_DIR


def _damped():
    from .spec import DAMPED_ARM_SPEC_PATH

    return DAMPED_ARM_SPEC_PATH


def _register_run(add):
    p = add("run", "Run a controller in closed loop on the nonlinear MuJoCo arm, headless, recorded.")
    p.add_argument("--controller", required=True, metavar="F", help="controllers/*.npz")
    p.add_argument("--start", type=_angles, metavar="A,B", help="start angles (default: spec's initial angles)")
    p.add_argument("--target", type=_angles, metavar="A,B", help="target angles, rad or deg suffix (default start + 30deg each)")
    p.add_argument("--profile", choices=["step", "quintic"], default="quintic", help="reference (default quintic)")
    p.add_argument("--move-time", type=_move_time, default=1.0, metavar="T", help="quintic move time in s (default 1)")
    _add_run_options(p)
    p.add_argument("--out", metavar="FILE.rrd", help="recording (default runs/CONTROLLER.rrd)")
    p.add_argument("--json", action="store_true", help="print the metrics as JSON on stdout")
    p.set_defaults(func=_cmd_run)


def _cmd_paper(args):
    from pathlib import Path

    from .paper import reproduce_paper

    out = Path(args.out)
    report = reproduce_paper(args.config, out, progress=lambda m: print(f"  {m}", file=sys.stderr, flush=True),
                             controllers=Path(args.controllers), duration_s=args.duration)
    print(report["table"])
    print(f"figures and metrics.md in {out}/ ({report['time_s']:.0f} s)")
    return 0


def _register_paper(add):
    p = add("paper", "Regenerate the paper's Fig. 5-8 on the linear FEM loop and on MuJoCo, with a metrics table.")
    p.add_argument("--out", default="runs/paper", metavar="DIR", help="default runs/paper")
    p.add_argument("--controllers", default=str(_controllers_dir()), metavar="DIR",
                   help="where the committed controllers are (default: the project's controllers/)")
    p.add_argument("--duration", type=_bounded(float, 0.1, 60, unit=" s"), default=3.0, metavar="T",
                   help="seconds per step response, 0.1-60 (default 3)")
    p.add_argument("--config", metavar="F", default=str(_damped()),
                   help="arm spec TOML of the MuJoCo arm (default models/two_link_damped.toml)")
    p.set_defaults(func=_cmd_paper)


def _cmd_demo(args):
    from pathlib import Path

    from .controller_files import read_controller, run_arm_spec_path
    from .mujoco_arm import MujocoArm
    from .spec import load_arm_spec

    path = Path(args.controller)
    K, record = read_controller(path)
    spec = load_arm_spec(args.config or run_arm_spec_path(record))
    arm = MujocoArm.from_spec(spec, args.segments)
    reference = _reference_from_args(spec, args)
    from .atomic import check_destination

    check_destination(args.out)
    result, error = _run_one(spec, arm, K, record, args, reference, args.out)
    head = f"demo: {record['name']} controller ({record.get('method')}) on the nonlinear MuJoCo arm {spec.name}"
    return _report_run("demo", head, result, reference, args.out, error)


def _register_demo(add):
    p = add("demo", "The main job: a rest-to-rest manoeuvre of the recommended controller on MuJoCo, recorded.")
    p.add_argument("--controller", default=str(_controllers_dir() / "recommended.npz"), metavar="F",
                   help="default controllers/recommended.npz (on the motor preset it was designed for)")
    p.add_argument("--start", type=_angles, metavar="A,B")
    p.add_argument("--target", type=_angles, metavar="A,B", help="default: start + 30deg on each joint")
    p.add_argument("--profile", choices=["step", "quintic"], default="quintic")
    p.add_argument("--move-time", type=_move_time, default=1.0, metavar="T")
    _add_run_options(p, duration=3.0)
    p.add_argument("--out", default="runs/demo.rrd", metavar="FILE.rrd")
    p.set_defaults(func=_cmd_demo)


# --- evaluate -------------------------------------------------------------------------------------

def _cmd_evaluate(args):
    from pathlib import Path

    from .atomic import write_text_atomic
    from .evaluation import evaluate, load_suite, report_markdown
    from .evaluation.runner import check_fast_path
    from .evaluation.report import plot_boxes, plot_workspace, record_worst_cases
    from .evaluation.runner import _check_controllers, print_progress

    import logging

    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    if not controllers:
        raise SpecError("--controllers: give one or more controller files, comma-separated")
    _check_controllers(controllers)
    # A diverging case is a row (stable = false, with the reason), not a stream of MuJoCo warnings.
    logging.getLogger("flexsim.mujoco").setLevel(logging.ERROR)
    if len({Path(c).stem for c in controllers}) != len(controllers):
        raise SpecError("--controllers: two files share a name; rows are stored by file name")
    suite = load_suite(args.suite)
    if args.samples is not None:
        suite = suite.head(args.samples)
    out = Path(args.out)
    workers = args.workers or _cores()
    where = f"Dask scheduler {args.scheduler}" if args.scheduler else f"{workers} local process(es)"
    print(f"evaluating {len(controllers)} controller(s) × {len(suite.cases)} cases of {suite.name!r} on "
          f"{suite.arm_spec.name} ({'FAST: discrete integrator' if args.fast else 'accurate physics'}), "
          f"lock-step batches of up to {args.batch} on {where}; rows in {out / 'rows'}", file=sys.stderr, flush=True)
    fast = None
    if args.fast:
        # The fast path must earn its place: per controller, a few cases on both paths first.
        print("--fast: checking the discrete integrator against the accurate path on 3 cases per controller …",
              file=sys.stderr, flush=True)

        def show(e):
            print(f"  {e['controller']}: joint angles within {e['max_theta_diff_rad']:.2g} rad, tip deflection within "
                  f"{100 * e['max_tip_diff_rel']:.2g} % of its peak, settling times within "
                  f"{e['max_settling_diff_s']:.2g} s ({', '.join(e['cases'])})"
                  + ("" if e["agree"] else f"; OUTCOME DIFFERS on {', '.join(e['disagree'])}"), file=sys.stderr)
        fast = check_fast_path(controllers, suite, report=show)
    rows = evaluate(controllers, suite, out, workers=workers, progress=print_progress, scheduler=args.scheduler,
                    fast=args.fast, batch=args.batch)
    files = []
    if plot_boxes(rows, out / "boxplots.png") is not False:
        files.append(out / "boxplots.png")
    if plot_workspace(rows, suite, out / "workspace.png"):
        files.append(out / "workspace.png")
    worst = record_worst_cases(controllers, rows, suite, out, fast=args.fast)
    files += [Path(p) for _, p in worst.values()]
    text = report_markdown(rows, suite, fast=fast, files=[f.relative_to(out) for f in files])
    write_text_atomic(out / "report.md", text)
    if args.json:
        _print_json({"suite": suite.name, "rows": rows, "report": str(out / "report.md"),
                     "results": str(out / "results.parquet"), "fast_error": fast,
                     "worst_cases": {k: {"case_id": c, "recording": p} for k, (c, p) in worst.items()},
                     "figures": [str(f) for f in files if f.suffix == ".png"]})
        return 0
    print(text)
    print(f"report: {out / 'report.md'}; table: {out / 'results.parquet'}; worst cases: "
          f"{', '.join(p for _, p in worst.values())} (open with: rerun FILE)")
    return 0


def _cores():
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def _register_evaluate(add):
    p = add("evaluate", "Run controllers over a scenario suite on the nonlinear MuJoCo arm: success, settling, "
                        "residual vibration, torque; resumable.")
    p.add_argument("--controllers", required=True, metavar="F1,F2,...", help="controller files, comma-separated")
    p.add_argument("--suite", metavar="FILE", help="scenario suite TOML (default models/scenarios/standard.toml)")
    p.add_argument("--samples", type=_bounded(int, 1, 100000), metavar="N", help="only the first N cases")
    p.add_argument("--workers", type=_bounded(int, 1, 64), default=None, metavar="N",
                   help="local processes (default: one per core; rows are identical whatever the number)")
    p.add_argument("--batch", type=_bounded(int, 1, 4096), default=16, metavar="N",
                   help="cases advanced in lock-step per process (default 16; 1 = one at a time)")
    p.add_argument("--fast", action="store_true",
                   help="MuJoCo's discrete integrator at 1 ms steps: many times faster, adds numerical damping "
                        "(closed-loop statistics only; its error against the accurate path is measured and printed)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="submit the cases to a running Dask cluster, e.g. tcp://HOST:8786 (pip install -e \".[cluster]\")")
    p.add_argument("--out", default="runs/evaluate", metavar="DIR", help="rows, results.parquet, report.md")
    p.add_argument("--json", action="store_true", help="print the rows as JSON on stdout")
    p.set_defaults(func=_cmd_evaluate)


_EXTRA_COMMANDS.extend([_register_run, _register_paper, _register_demo, _register_evaluate])


if __name__ == "__main__":
    sys.exit(main())
