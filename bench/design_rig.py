"""The rig's robust controller, committed as controllers/rig_robust.npz: the collocated structure
with root-strain-rate feedback (`--reads theta+strain`) for models/two_link_rig.toml, designed as
`flexsim synth --method robust --reads theta+strain --config models/two_link_rig.toml` designs it
(the design set holding all three loops — the strain-rate feedback breaks the rule that a loop
holding 1 kHz with a delay holds 1 kHz without — and the rig's nominal damping target, ζ ≥ 0.10
at the spec's configuration), five active-set rounds, but written even if grid points miss a
target: its record then says which (``robust.grid_met``, ``robust.grid_misses``). The command
refuses such a design; this script is how the committed one, which misses one point, was made.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python bench/design_rig.py [--out controllers/rig_robust.npz]

About 5 minutes on 2 cores with one BLAS thread (``--refine``: a second stage, about an hour).
``--also models/two_link_motors.toml --strain-filter-hz 200 --start controllers/rig_robust.npz``
designs a controller that holds the rig and the arm without its lag and filter (74 plants: its first
round had not ended after 63 minutes); ``--checkpoint FILE.npy`` keeps each round's parameters as
it ends, ``--start-x FILE.npy`` resumes from them. Then `flexsim shape --controller
controllers/rig_robust.npz --shaper zv --shaper-at target --feedforward rigid --out
controllers/rig_robust_2dof.npz` makes its two-degree-of-freedom form. ``--parameters FILE.npy``
writes the file of given parameters (its checks computed from them) without the search.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main():
    from flexsim.io.controller_files import save_controller
    from flexsim.design.robust_design import DEFAULT_CONDITIONS, SPREAD_CORNERS, RobustTargets, synthesize_robust
    from flexsim.model.spec import load_arm_spec
    from flexsim.design.strain_structure import STRAIN_CHANNELS

    ap = argparse.ArgumentParser()
    ap.add_argument("--out", default=str(ROOT / "controllers" / "rig_robust.npz"))
    ap.add_argument("--refine", action="store_true",
                    help="a second stage from the first's design: margin 1.10 and the suite's hub-inertia and rotor "
                         "spread held stable (SPREAD_CORNERS), five rounds, the round that misses least kept")
    ap.add_argument("--search-s", type=float, metavar="S",
                    help="with --parameters: the wall time the search took, for the record's time_s")
    ap.add_argument("--also", action="append", default=[], metavar="SPEC.toml",
                    help="another arm the grid's targets must hold on (repeatable), e.g. models/two_link_motors.toml: "
                         "the rig without its motor lag and gauge filter")
    ap.add_argument("--strain-filter-hz", type=float, metavar="HZ",
                    help="the controller's own first-order filter on each strain (its roll-off, not the gauges')")
    ap.add_argument("--max-mode-hz", type=float, metavar="HZ",
                    help="the design plants keep their modes up to HZ only (a modal cut: several times faster); "
                         "every grid check stays on the full-order FEM")
    ap.add_argument("--decay", type=float, metavar="1/S",
                    help="the slowest pole's decay rate every grid point must reach (default the targets' 1 1/s): "
                         "a faster rigid loop settles the suite's heavy-payload spread sooner")
    ap.add_argument("--checkpoint", metavar="FILE.npy",
                    help="write each round's parameters here as it ends (resume with --parameters or --start-x)")
    ap.add_argument("--start-x", metavar="FILE.npy", help="start from these parameters (a --checkpoint)")
    ap.add_argument("--start", metavar="FILE.npz",
                    help="start from this strain-structure controller's parameters (skips stage 1)")
    ap.add_argument("--parameters", metavar="FILE.npy",
                    help="skip the search: the structure's parameters (numpy .npy); the record's grid checks are "
                         "computed from them")
    args = ap.parse_args()
    spec = load_arm_spec(ROOT / "models" / "two_link_rig.toml")
    also = tuple(load_arm_spec(a) for a in args.also)
    targets = RobustTargets(nominal_zeta=0.10, **({"decay_rate_1_s": args.decay} if args.decay else {}))
    if args.parameters:
        return _from_parameters(spec, targets, args, also)

    def say(m):
        print(m, file=sys.stderr, flush=True)

    def keep(r, x, record):
        if args.checkpoint:
            import numpy as np

            np.save(args.checkpoint, x)
            say(f"  round {r}: parameters kept in {args.checkpoint} ({len(record['grid_misses'])} grid misses)")

    common = dict(measure_v_tip=STRAIN_CHANNELS, terms=4, targets=targets, name=Path(args.out).stem,
                  design_conditions=DEFAULT_CONDITIONS, rounds=5, allow_misses=True, progress=say, also_arms=also,
                  strain_filter_hz=args.strain_filter_hz, on_round=keep, max_mode_hz=args.max_mode_hz)
    if args.start or args.start_x:
        import numpy as np

        from flexsim.io.controller_files import read_controller

        start = (np.load(args.start_x) if args.start_x else
                 read_controller(args.start)[1]["robust"]["rounds"][-1]["parameters"])
        say(f"from {args.start or args.start_x}: margin 1.10, the suite's spread held stable"
            + (f", also on {', '.join(a.name for a in also)}" if also else ""))
        d = synthesize_robust(spec, start_x=start, spread=SPREAD_CORNERS, margin=1.10, **common)
        save_controller(args.out, d)
        return _report(d.record, args.out)
    d = synthesize_robust(spec, **common)
    if args.refine:
        say("stage 2: from stage 1, margin 1.10, the suite's spread held stable")
        d = synthesize_robust(spec, start_x=d.record["robust"]["parameters"], spread=SPREAD_CORNERS, margin=1.10,
                              **common)
    save_controller(args.out, d)
    _report(d.record, args.out)


def _from_parameters(spec, targets, args, also=()):
    """The controller file of given parameters: its record's checks computed here (the search's
    own history is not: the record says so)."""
    import time

    import numpy as np

    from flexsim.design.arm_synthesis import ArmController, controller_record, system_name
    from flexsim.io.controller_files import save_controller
    from flexsim.linear.loop_analysis import GridSpec, controller_gains
    from flexsim.design.robust_design import DEFAULT_CONDITIONS, SPREAD_CORNERS, check_targets
    from flexsim.design.strain_structure import StrainStructure

    t0 = time.perf_counter()
    x = np.load(args.parameters)
    margin = 1.10 if (args.refine or args.start or args.start_x) else 1.03
    structure = StrainStructure(4, targets.dc_stiffness_nm_rad * margin, targets.max_pole_rad_s,
                                strain_filter_hz=args.strain_filter_hz)
    name = Path(args.out).stem
    K = structure.controller(x, name=system_name(name))
    spread = SPREAD_CORNERS if (args.refine or args.start or args.start_x) else None
    check = check_targets(spec, K, DEFAULT_CONDITIONS, GridSpec(), targets, spread=spread, also_arms=also)
    robust = {"made_by": f"bench/design_rig.py{' --refine' if args.refine else ''} --parameters "
                         f"{Path(args.parameters).name}: the parameters its search reached, the checks computed "
                         f"from them, the search's history not kept",
              "design_margin": margin,
              **({"spread_points": [list(p) for p in SPREAD_CORNERS],
                  "spread_check": {k: ([list(p) for p in v] if k == "misses" else v)
                                   for k, v in check["spread"].items()}} if spread else {}),
              "targets": targets.to_dict(), "conditions": [c.to_dict() for c in DEFAULT_CONDITIONS],
              "design_conditions": [c.to_dict() for c in DEFAULT_CONDITIONS], "grid_check": check["conditions"],
              "grid_met": not check["misses"], "grid_misses": [list(p) for p in check["misses"]],
              **({"also_arms": [{"arm": o.name, "source": o.source} for o in also],
                  "also_check": check["also"]} if also else {}),
              "rounds": [{"parameters": [float(v) for v in x]}]}
    record = controller_record(spec, K, "robust", name, 1000.0, t0, **structure.describe(x), robust=robust,
                               controller_gains=controller_gains(K, 1000.0))
    if args.search_s:
        record["time_s"] = args.search_s + record["time_s"]
        robust["search_time_s"] = args.search_s
    save_controller(args.out, ArmController("robust", K, record))
    _report(record, args.out)


def _report(record, out):
    r = record["robust"]
    for c in r["grid_check"] + [c for o in r.get("also_check", []) for c in o["conditions"]]:
        print(f"  {c['rate_hz']:g} Hz, {c['delay_samples']}-sample delay: {c['stable']}/{c['total']} stable, least "
              f"ζ(1,2) {c['min_zeta_flex12']:.4f}, slowest {c['max_pole_real']:.3f} 1/s, nominal decay "
              f"{c['nominal_decay_rate_1_s']:.3f} 1/s, {c['misses']} points miss a target")
    print(f"grid met: {r['grid_met']}; misses: {r['grid_misses']}; wrote {out}")


if __name__ == "__main__":
    main()
