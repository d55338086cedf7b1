"""The ``flexsim`` command line: one subcommand per job, each a thin layer over the library.

Errors raised on purpose (:class:`~flexsim.errors.FlexsimError`) print one line and exit 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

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


def _positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r}: must be >= 1")
    return value


def _print_json(data):
    print(json.dumps(data, indent=2, default=lambda o: o.tolist() if isinstance(o, np.ndarray) else float(o)))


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
    th = np.degrees(model.theta_rad)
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


def _build_parser():
    parser = argparse.ArgumentParser(
        prog="flexsim",
        description="Robust control testbed for flexible-link robot arms.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    def add(name, help_text):
        return sub.add_parser(name, help=help_text, description=help_text)

    p = add("modes", "Natural frequencies (and mode shapes) of the FEM model at a configuration.")
    p.add_argument("--config", metavar="F", help="arm spec TOML (default models/two_link.toml)")
    p.add_argument("--elements", type=_positive_int, metavar="N", help="elements per link (default: spec)")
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


def main(argv=None):
    parser = _build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except FlexsimError as exc:
        print(f"flexsim {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"flexsim {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
