"""``flexsim modes``, ``model build``, ``compare`` and ``view``: the arm's models and their checks."""

from __future__ import annotations

import math
import sys

from flexsim.errors import SpecError
from flexsim.cli._common import (_add_overwrite, _angles, _claim_output, _duration, _elements, _path, _png, _positive_int, _print_json,
                      _segments)


# --- modes --------------------------------------------------------------------------------------

def _cmd_modes(args):
    from flexsim.model.fem import arm_fem
    from flexsim.model.spec import load_arm_spec

    if args.plot:
        _claim_output(args.plot, "--plot", args)
    spec = load_arm_spec(args.config)
    model = arm_fem(spec, args.theta, args.elements)
    modes = model.modes
    count = min(args.count, len(modes.frequencies_hz))
    if args.plot:
        from flexsim.io.plots import plot_mode_shapes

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



# --- model build --------------------------------------------------------------------------------

def _cmd_model_build(args):
    from flexsim.atomic import write_text_atomic
    from flexsim.model.mjcf import build_mjcf
    from flexsim.model.mujoco_arm import MujocoArm
    from flexsim.model.spec import load_arm_spec

    _claim_output(args.out, "--out", args)
    spec = load_arm_spec(args.config)
    xml = build_mjcf(spec, args.segments, timestep_s=args.timestep, integrator=args.integrator)
    arm = MujocoArm.from_xml(xml)   # refuse to write what MuJoCo would not load
    write_text_atomic(args.out, xml)
    print(f"wrote {args.out}: {arm.segments} segments per link, {arm.model.nv} DOF, timestep "
          f"{arm.timestep_s:g} s ({args.integrator}); view with: python -m mujoco.viewer --mjcf {args.out}")
    return 0


def _register_model(add):
    from flexsim.model.mjcf import INTEGRATORS

    p = add("model", "Build the MuJoCo (MJCF) model of the arm from its spec.")
    sub = p.add_subparsers(dest="model_command", metavar="ACTION", required=True)
    b = sub.add_parser("build", help="write the MJCF file", description="Write the MJCF model generated from the arm spec.")
    b.add_argument("--config", metavar="F", help="arm spec TOML (default models/two_link.toml)")
    b.add_argument("--segments", type=_segments, metavar="N", help="segments per link, 2-60 (default: spec; a stiff arm takes fewer with the automatic timestep, and the error says how many)")
    b.add_argument("--timestep", type=float, metavar="S",
                   help="physics timestep in s (default: half the explicit limit 2/ω_max of the chain)")
    b.add_argument("--integrator", default="implicitfast", choices=list(INTEGRATORS),
                   help="MuJoCo integrator (default implicitfast: implicit in the hinge damping; discrete: stable at "
                        "large steps but numerically damped, not for free vibration)")
    b.add_argument("--out", type=_path, default="models/two_link.xml", metavar="FILE.xml", help="default models/two_link.xml")
    _add_overwrite(b)
    b.set_defaults(func=_cmd_model_build)


# --- compare ------------------------------------------------------------------------------------

def _cmd_compare(args):
    from pathlib import Path

    from flexsim.linear.compare import SWEEP_AMPLITUDES_DEG, compare_modes, compare_response, sweep_amplitudes
    from flexsim.model.fem import arm_fem
    from flexsim.model.mujoco_arm import MujocoArm
    from flexsim.io.plots import plot_comparison
    from flexsim.io.record import record_comparison
    from flexsim.model.spec import load_arm_spec

    spec = load_arm_spec(args.config)
    if args.duration <= 0:
        raise SpecError(f"--duration {args.duration!r}: must be > 0 s")
    fem = arm_fem(spec, elements=args.elements)
    arm = MujocoArm.from_spec(spec, args.segments)
    if any(spec.actuators.coulomb_nm):
        print(f"note: {spec.name} has Coulomb joint friction {list(spec.actuators.coulomb_nm)} N·m, which MuJoCo "
              f"models and the linear FEM cannot: a pulse that does not break the joints away leaves them stuck in "
              f"MuJoCo only (set actuators.coulomb_nm = 0 in an overlay to compare the rest)", file=sys.stderr)
    modes = compare_modes(spec, arm, fem)
    response = compare_response(spec, arm, fem, args.amplitude_deg, args.duration)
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
        "response": {"amplitude_deg": args.amplitude_deg, "duration_s": args.duration,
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
    print(f"pulse of {args.amplitude_deg:g} deg per joint over {args.duration:g} s: NRMSE theta1 "
          f"{100 * nr['theta1']:.2f}%, theta2 {100 * nr['theta2']:.2f}%, v_tip {100 * nr['v_tip']:.2f}%, root strain "
          f"{100 * nr['strain_root1']:.2f}% / {100 * nr['strain_root2']:.2f}% (links 1 / 2)")
    for r in sweep or []:
        nr = r.nrmse
        print(f"  {r.amplitude_deg:>6g} deg (moves {r.joint_excursion_deg.max():8.3f} deg): theta1 "
              f"{100 * nr['theta1']:8.2f}%  theta2 {100 * nr['theta2']:8.2f}%  v_tip {100 * nr['v_tip']:7.2f}%")
    print(f"plot: {png}\nrecording: {rrd}  (open with: flexsim view {rrd})")
    return 0


def _register_compare(add):
    DEFAULT_AMPLITUDE_DEG = 0.02     # flexsim.linear.compare.DEFAULT_AMPLITUDE_DEG (not imported: --help stays fast)

    p = add("compare", "Check the MuJoCo model against the FEM model: frequencies and pulse responses.")
    p.add_argument("--config", metavar="F", help="arm spec TOML (default models/two_link.toml)")
    p.add_argument("--segments", type=_segments, metavar="N", help="MuJoCo segments per link, 2-60 (default: spec; a stiff arm takes fewer with the automatic timestep, and the error says how many)")
    p.add_argument("--elements", type=_elements, metavar="N", help="FEM elements per link, 2-200 (default: spec)")
    p.add_argument("--amplitude-deg", type=float, default=DEFAULT_AMPLITUDE_DEG, metavar="DEG",
                   help=f"rigid joint excursion of the pulse, degrees per joint (default {DEFAULT_AMPLITUDE_DEG})")
    p.add_argument("--duration", type=_duration, default=1.0, metavar="T", help="seconds simulated (default 1)")
    p.add_argument("--sweep", action="store_true", help="also sweep the amplitude from 0.01 to 30 deg")
    p.add_argument("--out", type=_path, default="runs/compare", metavar="DIR", help="where the PNG and .rrd go (default runs/compare)")
    p.add_argument("--json", action="store_true", help="print a summary as JSON on stdout")
    p.set_defaults(func=_cmd_compare)


def _cmd_view(args):
    from flexsim.io.record import view

    return view(args.file)


def _register_view(add):
    p = add("view", "Open a .rrd recording in the rerun viewer.")
    p.add_argument("file", metavar="FILE.rrd")
    p.set_defaults(func=_cmd_view)


def _register_modes(add):
    p = add("modes", "Natural frequencies (and mode shapes) of the FEM model at a configuration.")
    p.add_argument("--config", metavar="F", help="arm spec TOML (default models/two_link.toml)")
    p.add_argument("--elements", type=_elements, metavar="N", help="elements per link, 2-200 (default: spec)")
    p.add_argument("--theta", type=_angles, metavar="A,B",
                   help="configuration θ1,θ2 in rad, or with 'deg' suffix (default: spec's initial angles)")
    p.add_argument("--count", type=_positive_int, default=8, metavar="K", help="modes to list (default 8)")
    p.add_argument("--plot", type=_png, metavar="FILE.png", help="draw the first four mode shapes on the arm")
    _add_overwrite(p)
    p.add_argument("--json", action="store_true", help="print the numbers as JSON on stdout")
    p.set_defaults(func=_cmd_modes)


def register(add):
    """Add this group's subcommands: ``add(name, help)`` returns a subparser."""
    _register_modes(add)
    _register_model(add)
    _register_compare(add)
    _register_view(add)
