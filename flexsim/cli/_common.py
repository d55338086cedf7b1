"""Argument types and output helpers shared by the commands (one formatter)."""

from __future__ import annotations

import argparse
import math
import sys

from flexsim.errors import SpecError
from flexsim.formatting import fmt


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
    from flexsim.strict_json import dumps

    print(dumps(data, indent=2))




def _fmt(x, spec=".4g"):
    """:func:`flexsim.formatting.fmt` with four significant figures by default (command output)."""
    return fmt(x, spec)


def _verification_lines(v):
    """Two lines: the loop on the spec's own FEM, continuous and sampled."""
    out = []
    for key, label in (("continuous", "continuous"), ("sampled", f"sampled {v['sampled'].get('rate_hz', 0):g} Hz")):
        a = v[key]
        z = ", ".join(_fmt(x, ".3f") for x in a["zeta_flex"])
        out.append(f"  {label:<16} stable = {a['stable']}, slowest pole Re = {_fmt(a['max_pole_real'], '.3g')} 1/s, "
                   f"ζ near flexible modes 1-4 = {z}")
    return out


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


def _grid(text):
    """'theta2=-150:150:30deg payload=0,0.05,0.1,0.2 e=0.8,1,1.2' (any subset, ';' or spaces between)."""
    from flexsim.linear.loop_analysis import GridSpec

    fields = {"theta2": "theta2_rad", "payload": "payload_kg", "e": "e_factor"}
    values = {}
    for item in text.replace(";", " ").split():
        key, sep, rest = item.partition("=")
        if not sep or key not in fields:
            raise argparse.ArgumentTypeError(f"{item!r}: expected theta2=..., payload=... or e=... "
                                             f"(e.g. 'theta2=-150:150:30deg payload=0,0.2 e=1')")
        if fields[key] in values:
            raise argparse.ArgumentTypeError(f"{item!r}: {key} given twice; list every value once, e.g. "
                                             f"'{key}=0,1' (the second would replace the first)")
        deg = key == "theta2" and rest.endswith("deg")
        body = rest[:-3] if deg else rest
        try:
            if ":" in body:
                a, b, c = (float(x) for x in body.split(":"))
                if not c > 0 or b < a:
                    raise ValueError
                count = (b - a) / c + 1e-9          # counted before any list is built
                if not (math.isfinite(a) and math.isfinite(count)) or count >= 1000:
                    raise argparse.ArgumentTypeError(f"{item!r}: between 1 and 1000 values (this range has "
                                                     f"{'infinitely many' if not math.isfinite(count) else f'{count:.3g}'})")
                vals = [a + i * c for i in range(int(math.floor(count)) + 1)]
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


def _report_error(command, error):
    if error is None:
        return 0
    print(f"flexsim {command}: error: {error}", file=sys.stderr)
    return 2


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


def _cores():
    import os

    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return max(1, os.cpu_count() or 1)


def _path(text):
    """An output path: never empty (an empty --out would write into the working directory)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path; give a file or folder name (e.g. runs/NAME)")
    return text


def _add_overwrite(p):
    """``--overwrite``: the one rule of every command that writes files."""
    p.add_argument("--overwrite", action="store_true",
                   help="replace output files that exist (without it, an existing output is refused before any work)")


def _claim_output(path, flag, args):
    """An output file, checked before any work: one flexsim may write (:func:`~flexsim.atomic.check_destination`)
    and, unless ``--overwrite`` was given, one that does not exist yet."""
    from pathlib import Path

    from flexsim.atomic import check_destination

    path = check_destination(Path(path))
    if path.exists() and not getattr(args, "overwrite", False):
        raise SpecError(f"{flag} {str(path)!r} exists: flexsim replaces a file only when asked; add --overwrite, or "
                        f"give another path")
    return path


def _png(text):
    """A figure's path: figures are PNG, so the name says .png."""
    _path(text)
    if not text.lower().endswith(".png"):
        raise argparse.ArgumentTypeError(f"{text!r}: figures are written as PNG; name the file *.png")
    return text
