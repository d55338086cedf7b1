"""The ``flexsim`` command line: one subcommand per job, each a thin layer over the library.

Errors raised on purpose (:class:`~flexsim.errors.FlexsimError`) print one line and exit 2.
"""

from __future__ import annotations

import argparse
import re
import sys

from flexsim.errors import FlexsimError

from flexsim.cli import evaluate, excite, identify, model, robust, run, shape, sweep, synth

__all__ = ["main", "build_parser"]

#: The command groups, in --help order: each module's ``register(add)`` adds its subcommands.
COMMAND_GROUPS = (model, synth, sweep, robust, run, shape, evaluate, excite, identify)


class _Parser(argparse.ArgumentParser):
    """One line on stderr and exit status 2 for a bad command line (``--help`` shows the usage)."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser():
    """The whole command line (each group's subcommands registered by its module)."""
    parser = _Parser(
        prog="flexsim",
        description="Robust control testbed for flexible-link robot arms.")
    from flexsim._version import __version__

    parser.add_argument("--version", action="version", version=f"flexsim {__version__}",
                        help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    def add(name, help_text):
        return sub.add_parser(name, help=help_text, description=help_text)

    for group in COMMAND_GROUPS:
        group.register(add)
    return parser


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
    except KeyboardInterrupt as exc:
        print(f"flexsim {args.command}: interrupted" + (f": {exc}" if str(exc) else ""), file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
