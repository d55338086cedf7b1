"""``flexsim robust``: a controller's loop over the θ2 × payload × E grid, poles and margins."""

from __future__ import annotations

import math
import sys
import time

from flexsim.errors import SpecError
from flexsim.cli._common import _add_overwrite, _claim_output, _fmt, _grid, _png, _print_json, _rate


# --- robust ---------------------------------------------------------------------------------------

def _plots(args, record, spec, K, data):
    """The heat map at ``--plot`` and the nominal point's S, T, KS beside it; the latter's path."""
    from pathlib import Path

    from flexsim.linear.margins import nominal_sensitivities
    from flexsim.io.plots import plot_robustness, plot_sensitivities

    name = record.get("name", args.controller)
    plot_robustness(data, args.plot, title=f"{name} on {spec.name}: full-order FEM, its own damping")
    f_hz, curves = nominal_sensitivities(spec, K, args.rate, args.delay_samples)
    sigma = str(Path(args.plot).with_name(Path(args.plot).stem + "_sigma.png"))
    delay = f", {args.delay_samples}-sample delay" if args.delay_samples else ""
    plot_sensitivities(f_hz, curves, sigma, title=f"{name} on {spec.name} at its own configuration: sampled at "
                                                  f"{args.rate:g} Hz{delay}, full-order FEM")
    return sigma


def _print_loops(data):
    """One block per loop analysed: stable points, least damping, slowest pole, margins."""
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


def _cmd_robust(args):
    from flexsim.io.controller_files import load_controller
    from flexsim.linear.loop_analysis import GridSpec, robustness_grid
    from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec

    K, record = load_controller(args.controller)
    spec = load_arm_spec(args.config or MOTORS_ARM_SPEC_PATH)
    grid = args.grid or GridSpec()
    if args.plot:
        from pathlib import Path

        _claim_output(args.plot, "--plot", args)
        _claim_output(Path(args.plot).with_name(Path(args.plot).stem + "_sigma.png"), "--plot's S/T/KS figure", args)
    if grid.size > 5000:
        raise SpecError(f"--grid has {grid.size} points: at most 5000 (about a second per 50 points)")
    t0 = time.perf_counter()

    def progress(i, n):
        if i % 22 == 0 or i == n:
            print(f"  {i}/{n} points", file=sys.stderr, flush=True)

    from flexsim.linear.loop_analysis import controller_gains

    rep = robustness_grid(spec, K, grid, rate_hz=args.rate, progress=progress, delay_samples=args.delay_samples,
                          margins=not args.no_margins)
    from flexsim.linear.noise_torque import noise_torque_rms

    noise = noise_torque_rms(spec, K, args.rate, args.delay_samples, run_noise_rad=args.noise)
    data = rep.to_dict() | {"controller": args.controller, "time_s": time.perf_counter() - t0,
                            "controller_gains": controller_gains(K, args.rate),
                            "noise_torque": noise | {"run_noise_rad": args.noise}}
    if args.plot:
        data["plot"], data["plot_sigma"] = args.plot, _plots(args, record, spec, K, data)
    if args.json:
        _print_json(data)
        return 0
    print(f"{record.get('name', args.controller)} on {spec.name} (full-order FEM, its own damping, "
          f"θ1 = {math.degrees(grid.theta1_rad):.0f}°), {grid.size} points of θ2 × payload × E:")
    _print_loops(data)
    g = data["controller_gains"]
    print(f"  controller: high-frequency gain {_fmt(g['hf_gain_nm_rad'][0], '.3g')} / {_fmt(g['hf_gain_nm_rad'][1], '.3g')} "
          f"N·m/rad, DC stiffness {_fmt(g['dc_stiffness_nm_rad'][0], '.3g')} / {_fmt(g['dc_stiffness_nm_rad'][1], '.3g')} "
          f"N·m/rad (shoulder / elbow)")
    nt = data["noise_torque"]
    print(f"  sensor noise and quantization at the spec's configuration ({_noise_sources(spec, args.noise)}): "
          f"RMS torque {_fmt(nt['rms_nm'][0], '.3g')} / {_fmt(nt['rms_nm'][1], '.3g')} N·m (shoulder / elbow)")
    print(f"  ({data['time_s']:.1f} s)" + (f"; heat map: {args.plot}; S, T, KS: {data['plot_sigma']}"
                                          if args.plot else ""))
    return 0


def _noise_sources(spec, run_noise_rad):
    s = spec.sensors
    parts = [f"encoder noise {run_noise_rad:g} rad"] if run_noise_rad else []
    if s.encoder_noise_rad:
        parts.append(f"the spec's encoder noise {s.encoder_noise_rad:g} rad")
    if any(s.encoder_counts_per_rev):
        parts.append("encoder counts " + " / ".join(f"{c:g}" for c in s.counts_per_joint_rev(spec.actuators))
                     + " per joint revolution")
    if s.strain_noise:
        parts.append(f"gauge noise {s.strain_noise:g}")
    return ", ".join(parts) or "none: an ideal rig"


def register(add):
    """Add ``robust``: ``add(name, help)`` returns a subparser."""
    p = add("robust", "Closed-loop poles of a controller over θ2 × payload × E on the spec's full-order FEM, "
                      "continuous and sampled.")
    p.add_argument("--controller", required=True, metavar="F",
                   help="a controller file (controllers/*.npz) or package.module:object (a python-control StateSpace)")
    p.add_argument("--config", metavar="F", help="arm spec TOML (default models/two_link_motors.toml)")
    p.add_argument("--rate", type=_rate, default=1000.0, metavar="HZ", help="sample rate of the sampled loop "
                                                                              "(default 1000)")
    p.add_argument("--grid", type=_grid, metavar="'theta2=.. payload=.. e=..'",
                   help="default 'theta2=-150:150:30deg payload=0,0.05,0.1,0.2 e=0.8,1,1.2' (132 points)")
    p.add_argument("--delay-samples", type=int, choices=(0, 1), default=0, metavar="0|1",
                   help="1: a one-sample computation delay in the sampled loop")
    p.add_argument("--no-margins", action="store_true",
                   help="skip the disk and delay margins of the sampled loop (about 0.1 s per point)")
    p.add_argument("--plot", type=_png, metavar="FILE.png", help="heat map over θ2 × payload, and FILE_sigma.png: singular "
                                                     "values of S, T and KS at the spec's configuration")
    _add_overwrite(p)
    p.add_argument("--noise", type=float, default=1e-4, metavar="RAD",
                   help="encoder noise per sample of the run (rad, default 1e-4, the suite's noise family), on top "
                        "of the spec's [sensors]: for the RMS torque sensor noise and quantization cause")
    p.add_argument("--json", action="store_true", help="print the report as JSON on stdout")
    p.set_defaults(func=_cmd_robust)
