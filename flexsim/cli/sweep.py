"""``flexsim sweep``: the paper's γ/ν trade-off over n, nominal or (``--robust``) over the model set."""

from __future__ import annotations

import sys
import time

from flexsim.errors import SpecError
from flexsim.cli._common import _bounded, _fmt, _grid, _parse_ns, _path, _print_json
from flexsim.cli.synth import _synth_summary


def _cmd_sweep_robust(args):
    from pathlib import Path

    from flexsim.atomic import write_text_atomic
    from flexsim.io.plots import plot_robust_tradeoff
    from flexsim.design.robust_sweep import robust_tradeoff
    from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec

    if args.design is not None or args.save is not None:
        raise SpecError("--design and --save apply to the paper's sweep, not --robust")
    spec = load_arm_spec(args.config or MOTORS_ARM_SPEC_PATH)
    out = Path(args.out)
    start = None
    start_file = args.start or ("controllers/robust.npz" if args.terms == 4 else None)
    if start_file:
        from flexsim.io.controller_files import read_controller

        record = read_controller(start_file)[1]
        try:
            start = record["robust"].get("parameters") or record["robust"]["rounds"][-1]["parameters"]
        except (KeyError, IndexError):
            raise SpecError(f"--start {start_file}: not a robust design's record (no robust.rounds parameters)") from None
    t_start = time.perf_counter()

    def progress(msg):
        print(f"  [{time.perf_counter() - t_start:5.0f} s] {msg}", file=sys.stderr, flush=True)

    print(f"robust γ/ν trade-off for {spec.name} over the model set, n = {', '.join(f'{n:g}' for n in args.n or (1.05, 1.1, 1.15, 1.2))} "
          f"(minutes per design) ...", file=sys.stderr, flush=True)
    from flexsim.linear.loop_analysis import GridSpec

    res = robust_tradeoff(spec, ns=args.n or (1.05, 1.1, 1.15, 1.2), grid=args.grid or GridSpec(), terms=args.terms,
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


def _sweep_figures(res, rows, out):
    """The trade-off (Fig. 7) and the step responses (Fig. 5–7) of the paper's designs."""
    from flexsim.linear.linear_loop import step_responses
    from flexsim.io.plots import plot_pareto, plot_step_responses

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


def _cmd_sweep(args):
    from pathlib import Path

    if args.robust:
        return _cmd_sweep_robust(args)
    if args.start is not None or args.grid is not None or args.terms != 4:
        raise SpecError("--start, --grid and --terms apply to --robust only")

    from flexsim.design.arm_synthesis import paper_workflow
    from flexsim.io.controller_files import save_controller
    from flexsim.atomic import write_text_atomic
    from flexsim.design.weighted import load_design_spec
    from flexsim.model.spec import load_arm_spec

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
    _sweep_figures(res, rows, out)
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


def register(add):
    """Add ``sweep``: ``add(name, help)`` returns a subparser."""
    p = add("sweep", "The paper's workflow: H2, H∞ and mixed designs over n (Fig. 7 trade-off); with --robust, "
                     "the trade-off as the worst case over the robust design's model set.")
    p.add_argument("--n", type=_parse_ns, default=None, metavar="N1,N2,...",
                   help="factors n of ‖T2‖₂ ≤ n·ν0 (default 1,2,3,5,7,10,20; --robust: 1.05,1.1,1.15,1.2)")
    p.add_argument("--robust", action="store_true",
                   help="the trade-off over the model set (arm variants × loop conditions) with the robust "
                        "designs' structure and pole regions, on models/two_link_motors.toml (tens of minutes)")
    p.add_argument("--start", metavar="F.npz", help="--robust: warm-start the designs from this robust controller "
                                                     "(default controllers/robust.npz with --terms 4)")
    p.add_argument("--grid", type=_grid, metavar="'theta2=.. payload=.. e=..'",
                   help="--robust: the model set's grid (default: flexsim robust's 132 points)")
    p.add_argument("--terms", type=_bounded(int, 1, 6), default=4, metavar="N",
                   help="--robust: derivative/lead terms per joint (default 4)")
    p.add_argument("--config", metavar="F", help="arm spec TOML (default models/two_link.toml)")
    p.add_argument("--design", metavar="F", help="design spec TOML (default models/design.toml)")
    p.add_argument("--out", type=_path, default="runs/sweep", metavar="DIR", help="figures and table (default runs/sweep)")
    p.add_argument("--save", type=_path, metavar="DIR", help="also save every controller into DIR")
    p.add_argument("--json", action="store_true", help="print the table as JSON on stdout")
    p.set_defaults(func=_cmd_sweep)
