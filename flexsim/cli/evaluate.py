"""``flexsim evaluate``: a scenario suite over processes or a Dask cluster."""

from __future__ import annotations

import sys

from flexsim.errors import SpecError
from flexsim.cli._common import _bounded, _cores, _path, _print_json


# --- evaluate -------------------------------------------------------------------------------------

def _print_progress(done, total, rate, eta):
    if rate > 0:
        text = f"{done}/{total} cases, {rate * 3600:.0f} cases/h, ETA {eta:.0f} s"
    else:                                               # the start: nothing timed yet
        text = f"{done}/{total} cases{' (kept from an earlier run)' if done else ''}, the first batch running"
    print(f"\r  {text}\033[K", end="", file=sys.stderr, flush=True)
    if done == total:
        print(file=sys.stderr)


def _controllers_of(args):
    """--controllers as a checked list: importable, existing, unique by name."""
    from flexsim.evaluation.runner import _check_controllers

    controllers = [c.strip() for c in args.controllers.split(",") if c.strip()]
    if not controllers:
        raise SpecError("--controllers: give one or more controller files, comma-separated")
    _check_controllers(controllers)
    return controllers


def _check_fast(controllers, suite):
    """--fast must earn its place: per controller, a few cases on both paths first."""
    from flexsim.evaluation.fast_path import check_fast_path

    print("--fast: checking the discrete integrator against the accurate path on 3 cases per controller …",
          file=sys.stderr, flush=True)

    def show(e):
        print(f"  {e['controller']}: joint angles within {e['max_theta_diff_rad']:.2g} rad, tip deflection within "
              f"{100 * e['max_tip_diff_rel']:.2g} % of its peak, settling times within "
              f"{e['max_settling_diff_s']:.2g} s ({', '.join(e['cases'])})"
              + ("" if e["agree"] else f"; OUTCOME DIFFERS on {', '.join(e['disagree'])}"), file=sys.stderr)
    return check_fast_path(controllers, suite, report=show)


def _interruptible(run):
    """``run()`` with SIGTERM stopping it as Ctrl-C does, and Ctrl-C stopping it even where the
    process was started with SIGINT ignored (a background job of a non-interactive shell inherits
    that, and Python then installs no KeyboardInterrupt)."""
    import signal

    def terminated(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, terminated)
    previous_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return run()
    except KeyboardInterrupt:
        print(file=sys.stderr)                          # end the progress line
        raise
    finally:
        signal.signal(signal.SIGTERM, previous)
        signal.signal(signal.SIGINT, previous_int)


def _outputs(controllers, rows, suite, out, fast, args):
    """Figures, worst-case recordings and the report; (report text, files, worst cases)."""
    from pathlib import Path

    from flexsim.atomic import write_text_atomic
    from flexsim.evaluation import report_markdown
    from flexsim.evaluation.report import plot_boxes, plot_workspace
    from flexsim.evaluation.runner import record_worst_cases

    from flexsim.errors import FlexsimError

    files, failed = [], {}
    figures = (("boxplots.png", lambda p: plot_boxes(rows, p) is not False),
               ("workspace.png", lambda p: plot_workspace(rows, suite, p)),
               ("workspace_tip.png", lambda p: plot_workspace(rows, suite, p, metric="tip")))
    for name, draw in figures:
        try:
            if draw(out / name):
                files.append(out / name)
        except (FlexsimError, OSError) as exc:        # a full disk: the report still says what ran
            print(f"flexsim evaluate: {name} not written: {exc}", file=sys.stderr)
            failed[name] = str(exc)
    not_recorded = {}
    print(f"  recording each controller's worst case ({len(controllers)} run(s)) …", file=sys.stderr, flush=True)
    worst = record_worst_cases(controllers, rows, suite, out, fast=args.fast, failed=not_recorded)
    for name, (case_id, why) in not_recorded.items():
        print(f"flexsim evaluate: the worst case of {name} ({case_id}) was not recorded: {why}", file=sys.stderr)
    files += [Path(p) for _, p in worst.values()]
    from flexsim.evaluation.sensor_torque import sensor_torques

    text = report_markdown(rows, suite, fast=fast, files=[f.relative_to(out) for f in files],
                           sensor_torque=sensor_torques(controllers, suite), not_recorded=not_recorded,
                           not_written=failed, friction_compensation=_compensated(controllers))
    write_text_atomic(out / "report.md", text)
    return text, files, worst


def _cmd_evaluate(args):
    import logging
    from pathlib import Path

    from flexsim.evaluation import evaluate, load_suite
    from flexsim.evaluation.output_lock import output_lock

    controllers = _controllers_of(args)
    # A diverging case is a row (stable = false, with the reason), not a stream of MuJoCo warnings.
    logging.getLogger("flexsim.mujoco").setLevel(logging.ERROR)
    if args.scheduler is not None:
        from flexsim.evaluation.runner import _check_scheduler_address

        _check_scheduler_address(args.scheduler)          # before the banner names it
    suite = load_suite(args.suite)
    from flexsim.evaluation.runner import check_sample_rates

    check_sample_rates(suite)                             # before the banner: one line
    for w in suite.warnings:
        print(f"flexsim evaluate: warning: {w}", file=sys.stderr)
    if args.samples is not None:
        suite = suite.head(args.samples)
    out = Path(args.out)
    workers = args.workers or _cores()
    where = f"Dask scheduler {args.scheduler}" if args.scheduler else f"{workers} local process(es)"
    print(f"evaluating {len(controllers)} controller(s) × {len(suite.cases)} cases of {suite.name!r} on "
          f"{suite.arm_spec.name} ({'FAST: discrete integrator' if args.fast else 'accurate physics'}), "
          f"lock-step batches of up to {args.batch} on {where}; rows in {out / 'rows'}", file=sys.stderr, flush=True)
    fast = _check_fast(controllers, suite) if args.fast else None
    with output_lock(out):                # the rows, the report, the table and the recordings: one writer
        rows = _interruptible(lambda: evaluate(controllers, suite, out, workers=workers, progress=_print_progress,
                                               scheduler=args.scheduler, fast=args.fast, batch=args.batch))
        text, files, worst = _outputs(controllers, rows, suite, out, fast, args)
    if args.json:
        _print_json({"suite": suite.name, "rows": rows, "report": str(out / "report.md"),
                     "results": str(out / "results.parquet"), "fast_error": fast,
                     "worst_cases": {k: {"case_id": c, "recording": p} for k, (c, p) in worst.items()},
                     "figures": [str(f) for f in files if f.suffix == ".png"]})
        return 0
    print(text)
    recorded = (f"worst cases: {', '.join(p for _, p in worst.values())} (open with: rerun FILE)" if worst else
                "no worst case recorded (no case ran, or see above)")
    print(f"report: {out / 'report.md'}; table: {out / 'results.parquet'}; {recorded}")
    return 0


def register(add):
    """Add ``evaluate``: ``add(name, help)`` returns a subparser."""
    p = add("evaluate", "Run controllers over a scenario suite on the nonlinear MuJoCo arm: success, settling, "
                        "residual vibration, torque; resumable.")
    p.add_argument("--controllers", required=True, metavar="F1,F2,...", help="controller files or package.module:object references, comma-separated")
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
    p.add_argument("--out", type=_path, default="runs/evaluate", metavar="DIR", help="rows, results.parquet, report.md")
    p.add_argument("--json", action="store_true", help="print the rows as JSON on stdout")
    p.set_defaults(func=_cmd_evaluate)


def _compensated(controllers):
    """{controller: its friction compensation's starting estimate} for the files that carry one."""
    from flexsim.io.controller_files import controller_id, read_controller
    from flexsim.sim.friction_compensation import FrictionCompensation

    out = {}
    for c in controllers:
        _, record = read_controller(c)
        rule = FrictionCompensation.from_record(record)
        if rule is not None:
            out[controller_id(c)] = rule.coulomb_nm
    return out
