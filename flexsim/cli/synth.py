"""``flexsim synth``: one controller by a registered method (:mod:`flexsim.methods`), verified and saved."""

from __future__ import annotations

import json
import sys

from flexsim.errors import SpecError
from flexsim.cli._common import _add_overwrite, _bounded, _claim_output, _fmt, _pair, _path, _print_json, _rate, _verification_lines


# --- synth, sweep ---------------------------------------------------------------------------------

def _synth_summary(d):
    r = d.record
    return {k: r[k] for k in ("name", "method", "n", "gamma", "nu", "gamma_bound", "nu_bound", "gamma_full_order",
                              "nu_full_order", "stable_full_order", "order", "full_order", "time_s")} | {
        "iterations": r["solver"]["iterations"], "status": r["solver"]["status"]}


def _synth_out(args, name):
    """Where the controller goes, checked before any solving. The default is under runs/, so the
    committed controllers/ are replaced only when asked for by name."""
    from pathlib import Path

    out = Path(args.out or f"runs/controllers/{name}.npz")
    if out.suffix != ".npz":
        raise SpecError(f"--out {str(out)!r}: controller files end in .npz")
    _claim_output(out, "--out", args)
    _claim_output(out.with_suffix(".json"), "--out's record", args)
    return str(out)


def _option_flags():
    """Every registered method option: its argparse destination → the flag a user types."""
    from flexsim.methods import OPTIONS

    return {name: o.flag for name, o in OPTIONS.items()}


def _add_method_options(p):
    """One flag per option the registered methods define, built from its registration
    (:class:`flexsim.methods.MethodOption`), with the methods that take it."""
    from flexsim.methods import METHODS, OPTIONS

    for name, o in OPTIONS.items():
        takers = ", ".join(m.name for m in METHODS.values() if name in m.options)
        kw = {"default": None, "help": f"{o.help} [{takers}]"}
        if o.kind in ("int", "float"):
            kw.update(type=_bounded(int if o.kind == "int" else float, o.low, o.high, low_open=o.low_open,
                                    unit=o.unit if o.kind == "float" else "", hint=o.unit if o.kind == "int" else ""))
        elif o.kind == "pair":
            kw.update(type=_pair)
        elif o.kind == "path":
            kw.update(type=_path)
        elif o.kind == "choice":
            kw.update(choices=list(o.choices), type=int if all(isinstance(c, int) for c in o.choices) else str)
        else:
            kw.update(action="store_const", const=True)
        if o.metavar and o.kind != "flag":
            kw["metavar"] = o.metavar
        p.add_argument(o.flag, **kw)


def _check_synth_options(args, method):
    """Every method-specific option given must be one the method takes (its registry entry)."""
    flags = _option_flags()
    for dest, flag in flags.items():
        if getattr(args, dest) is not None and dest not in method.options:
            takes = ", ".join(flags[o] for o in method.options) or "none beyond --rate and --config"
            raise SpecError(f"{flag} does not apply to --method {method.name} (its options: {takes})")


def _cmd_synth_robust(args):
    from pathlib import Path

    from flexsim.io.controller_files import save_controller
    from flexsim.design.method_entries import _robust_start, robust_conditions, robust_measure
    from flexsim.methods import synthesize
    from flexsim.design.robust_design import RobustTargets
    from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec

    spec = load_arm_spec(args.config or MOTORS_ARM_SPEC_PATH)
    out = _synth_out(args, "robust")
    reads, terms = args.reads or "theta+tip", args.terms or 4
    conditions = robust_conditions(args.rate, args.delay_samples)
    start = None
    if args.start:
        try:
            start = _robust_start(args.start, robust_measure(reads), terms, reads)
        except SpecError as exc:
            raise SpecError(f"--{exc}".replace("the same reads and terms", "the same --reads and --terms")) from None
    nominal = args.nominal_decay or RobustTargets().nominal_decay_rate_1_s
    print(f"robust structured H∞ design ({reads}, {terms} terms per joint) for {spec.name} over the grid"
          f"{' and the suite spread' if args.spread else ''}, loops: {', '.join(c.label() for c in conditions)}, "
          f"nominal decay {nominal:g} 1/s (several minutes) ...", file=sys.stderr, flush=True)
    d = synthesize(spec, "robust", rate_hz=args.rate, name=Path(out).stem, reads=args.reads, terms=args.terms,
                   delay_samples=args.delay_samples, spread=args.spread, nominal_decay=args.nominal_decay, start=start,
                   progress=lambda msg: print(msg, file=sys.stderr, flush=True))
    save_controller(out, d)
    r = d.record
    if args.json:
        _print_json({"name": r["name"], "method": r["method"], "gamma_worst_case": r["robust"]["gamma_worst_case"],
                     "grid_check": r["robust"]["grid_check"], "controller_gains": r["controller_gains"],
                     "verification": r["verification"], "file": out, "time_s": r["time_s"]})
        return 0
    held = sum(1 for q in r["robust"]["per_plant"] if q.get("in_objective") is False)
    print(f"{d.name}: worst-case γ {_fmt(r['robust']['gamma_worst_case'])} over {len(r['robust']['per_plant']) - held} "
          f"plants" + (f" (and {held} spread plants held stable, not in the criterion)" if held else ""))
    _grid_check_lines(r["robust"]["grid_check"])
    if "spread_check" in r["robust"]:
        sc = r["robust"]["spread_check"]
        print(f"  spread ({sc['loops']} loops at 1 kHz): least ζ(modes 1,2) {_fmt(sc['min_zeta_flex12'], '.4f')}, "
              f"least decay {_fmt(sc['min_decay_rate_1_s'], '.4g')} 1/s, {len(sc['misses'])} points missed")
    _gains_line(r["controller_gains"])
    print(f"  {r['time_s']:.1f} s; wrote {out}")
    return 0


def _grid_check_lines(checks):
    from flexsim.design.robust_design import LoopCondition

    for c in checks:
        print(f"  {LoopCondition(c['rate_hz'], c['delay_samples']).label():<24} stable {c['stable']}/{c['total']}, "
              f"min ζ(modes 1,2) {_fmt(c['min_zeta_flex12'], '.4f')}, slowest pole {_fmt(c['max_pole_real'], '.4g')} 1/s")


def _gains_line(g):
    print(f"  high-frequency gain {g['hf_gain_nm_rad'][0]:.3g} / {g['hf_gain_nm_rad'][1]:.3g} N·m/rad, DC stiffness "
          f"{g['dc_stiffness_nm_rad'][0]:.3g} / {g['dc_stiffness_nm_rad'][1]:.3g} N·m/rad")


def _cmd_synth_lqg(args):
    from pathlib import Path

    from flexsim.io.controller_files import save_controller
    from flexsim.methods import synthesize
    from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec

    spec = load_arm_spec(args.config or MOTORS_ARM_SPEC_PATH)
    out = _synth_out(args, "lqg")
    reads = args.reads or "theta+tip"
    delay = 1 if args.delay_samples is None else args.delay_samples
    print(f"LQG ({reads}) for {spec.name} at its own configuration, discrete at {args.rate:g} Hz with a "
          f"{delay}-sample delay ...", file=sys.stderr, flush=True)
    d = synthesize(spec, "lqg", rate_hz=args.rate, name=Path(out).stem, reads=args.reads,
                   delay_samples=args.delay_samples, progress=lambda msg: print(msg, file=sys.stderr, flush=True))
    save_controller(out, d)
    r = d.record
    if args.json:
        _print_json({k: r[k] for k in ("name", "method", "controller_order", "lqg", "grid_check", "controller_gains",
                                       "verification", "time_s")} | {"file": out})
        return 0
    info = r["lqg"]
    print(f"{d.name}: {info['design_states']}-state design (rigid + {info['flexible_modes']} flexible modes), "
          f"controller order {r['controller_order']}")
    _print_verification(spec, r, "nominal configuration")
    print("  over the grid (an LQG is made for one model):")
    _grid_check_lines(r["grid_check"])
    _gains_line(r["controller_gains"])
    print(f"  {r['time_s']:.1f} s; wrote {out}")
    return 0


def _cmd_synth_registered(args, method):
    """A method registered beyond the built-in ones: its function called with the spec, the rate,
    the file's name and the options it takes (those given)."""
    from pathlib import Path

    from flexsim.io.controller_files import save_controller
    from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec

    from flexsim.methods import synthesize

    spec = load_arm_spec(args.config or MOTORS_ARM_SPEC_PATH)
    out = _synth_out(args, method.name)
    options = {o: getattr(args, o) for o in method.options}
    print(f"{method.name}: {method.summary} ...", file=sys.stderr, flush=True)
    d = synthesize(spec, method.name, rate_hz=args.rate, name=Path(out).stem,
                   progress=lambda msg: print(msg, file=sys.stderr, flush=True), **options)
    save_controller(out, d)
    if args.json:
        _print_json(d.record | {"file": out})
        return 0
    print(f"{d.name}: {method.name}, controller order {d.controller.nstates}; wrote {out}")
    if "verification" in d.record:
        print("\n".join(_verification_lines(d.record["verification"])))
    return 0


def _cmd_synth_collocated(args):
    """pd, tuned: the collocated designs on the motor preset."""
    from pathlib import Path

    from flexsim.io.controller_files import save_controller
    from flexsim.methods import synthesize
    from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec

    spec = load_arm_spec(args.config or MOTORS_ARM_SPEC_PATH)
    out = _synth_out(args, args.method)
    what = ("PD (kd tuned for first-mode damping)" if args.kd is None else "PD") if args.method == "pd" else \
        "multi-model tuned collocated controller (a few minutes)"
    print(f"{what} for {spec.name}, sampled at {args.rate:g} Hz ...", file=sys.stderr, flush=True)
    options = {"kp": args.kp, "kd": args.kd, "derivative_pole": args.derivative_pole} if args.method == "pd" else {}
    d = synthesize(spec, args.method, rate_hz=args.rate, name=Path(out).stem,
                   progress=lambda msg: print(msg, file=sys.stderr, flush=True), **options)
    save_controller(out, d)
    r = d.record
    if args.json:
        _print_json({"name": r["name"], "method": r["method"], "gains": r["gains"], "verification": r["verification"],
                     "file": out, "time_s": r["time_s"]})
        return 0
    print(f"{d.name}: gains {json.dumps(r['gains'])}")
    _print_verification(spec, r, "nominal configuration")
    print(f"  {r['time_s']:.1f} s; wrote {out}; check the workspace with: flexsim robust --controller {out}")
    return 0


def _print_verification(spec, record, where):
    print(f"  on the spec's own full-order FEM ({spec.name}, {where}):")
    print("\n".join(_verification_lines(record["verification"])))


def _cmd_synth_lmi(args):
    """h2, hinf, mixed: the paper's LMI designs."""
    from flexsim.io.controller_files import save_controller
    from flexsim.methods import synthesize
    from flexsim.model.spec import load_arm_spec

    spec = load_arm_spec(args.config)
    if args.method != "mixed" and args.n is not None:
        raise SpecError("--n applies to --method mixed only")
    if args.order is not None and (args.order < 12 or args.order % 2):
        raise SpecError(f"--order {args.order}: the design order is 4 rigid + 8 weight states + 2 per "
                        f"flexible mode, so an even number >= 12")
    n = args.n if args.n is not None else 5.0
    out = _synth_out(args, args.method if args.method != "mixed" else f"mixed_n{n:g}")
    from pathlib import Path

    d = synthesize(spec, args.method, rate_hz=args.rate, name=Path(out).stem, n=args.n, order=args.order,
                   design=args.design,
                   progress=lambda msg: print(msg, file=sys.stderr, flush=True))
    save_controller(out, d)
    if args.json:
        _print_json(_synth_summary(d) | {"file": out, "verification": d.record["verification"]})
        return 0
    r = d.record
    print(f"{d.name}: γ = {_fmt(r['gamma'])} (bound {_fmt(r['gamma_bound'])}), ν = {_fmt(r['nu'])} "
          f"(bound {_fmt(r['nu_bound'])}) on the {r['order']}-state design plant")
    print(f"  all FEM modes with the design's damping ({r['full_order']} states): stable = {r['stable_full_order']}, "
          f"γ = {_fmt(r['gamma_full_order'])}, ν = {_fmt(r['nu_full_order'])}")
    _print_verification(spec, r, "its own damping, weights excluded")
    print(f"  solver {r['solver']['status']}, {r['solver']['iterations']} iterations, {r['time_s']:.1f} s; wrote {out}")
    return 0


def _cmd_synth(args):
    from flexsim.methods import get_method

    method = get_method(args.method)
    _check_synth_options(args, method)
    handler = {"robust": _cmd_synth_robust, "lqg": _cmd_synth_lqg, "pd": _cmd_synth_collocated,
               "tuned": _cmd_synth_collocated, "h2": _cmd_synth_lmi, "hinf": _cmd_synth_lmi,
               "mixed": _cmd_synth_lmi}.get(args.method)
    return handler(args) if handler is not None else _cmd_synth_registered(args, method)


def register(add):
    """Add ``synth``: ``add(name, help)`` returns a subparser."""
    from flexsim.methods import METHODS

    p = add("synth", "Synthesize an arm controller by one of the registered methods (--method); each verified on "
                     "the spec's own full-order FEM.")
    p.add_argument("--method", required=True, choices=list(METHODS), metavar="METHOD",
                   help="; ".join(f"{m.name}: {m.summary}" for m in METHODS.values()))
    p.add_argument("--rate", type=_rate, default=1000.0, metavar="HZ",
                   help="sample rate of the sampled-data verification (and of the pd/tuned design); default 1000")
    _add_method_options(p)
    p.add_argument("--config", metavar="F", help="arm spec TOML (default models/two_link.toml for the LMI methods, "
                                                 "models/two_link_motors.toml for the others)")
    p.add_argument("--out", type=_path, metavar="FILE.npz", help="default runs/controllers/METHOD.npz (mixed: mixed_nN.npz); "
                                                   "--out controllers/NAME.npz --overwrite replaces a committed one")
    _add_overwrite(p)
    p.add_argument("--json", action="store_true", help="print a summary as JSON on stdout")
    p.set_defaults(func=_cmd_synth)
