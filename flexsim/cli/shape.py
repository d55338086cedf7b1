"""``flexsim shape``: a two-degree-of-freedom controller — a copy of a controller file whose record
carries its reference shaping and feedforward rule (:mod:`flexsim.motion.two_dof`), and optionally its
Coulomb friction compensation at rest (:mod:`flexsim.sim.friction_compensation`)."""

from __future__ import annotations

from flexsim.errors import SpecError
from flexsim.motion_kinds import feedforward_choices, shaper_choices
from flexsim.cli._common import _add_overwrite, _claim_output, _path, _positive_int


def register(add):
    """Add ``shape``: ``add(name, help)`` returns a subparser."""
    p = add("shape", "Make a two-degree-of-freedom controller: a copy of a controller file that shapes its "
                     "reference and feeds forward (run, evaluate and the linear twin apply it).")
    p.add_argument("--controller", type=_path, required=True, metavar="FILE.npz",
                   help="the feedback controller file")
    p.add_argument("--shaper", choices=shaper_choices(), default="zv",
                   help="the input shaper on the reference, designed on the closed loop's slowest modes "
                        "(default zv; zvd, zvdd and ei are more robust to a mode's shift and slower)")
    p.add_argument("--shaper-modes", type=_positive_int, default=1, metavar="N",
                   help="the N slowest closed-loop modes (default 1)")
    p.add_argument("--shaper-at", choices=["start", "target", "path"], default="start",
                   help="whose closed-loop modes: the move's start, its target, or both (path)")
    p.add_argument("--feedforward", choices=feedforward_choices(), default="rigid",
                   help="rigid: the rigid arm's inverse dynamics (and its joints' own friction) along the shaped "
                        "reference, added to the feedback's torque (default)")
    p.add_argument("--friction-compensation", choices=["none", "spec"], default="none",
                   help="spec: add Coulomb friction compensation at rest, from the controller's own arm spec "
                        "([actuators] coulomb_nm, its encoders' count step); default none")
    p.add_argument("--friction-ramp-time", type=float, default=0.1, metavar="S",
                   help="with --friction-compensation: the time in which a stuck joint's friction estimate grows by "
                        "the spec's friction (s, default 0.1)")
    p.add_argument("--out", type=_path, required=True, metavar="FILE.npz")
    _add_overwrite(p)
    p.set_defaults(func=_cmd_shape)


def _cmd_shape(args):
    from pathlib import Path

    from flexsim.io.controller_files import is_reference, load_controller, save_controller
    from flexsim.motion.two_dof import TwoDof

    if is_reference(args.controller):
        raise SpecError(f"--controller {args.controller!r}: give a controller file; an object's shaping is passed "
                        f"to flexsim run (--shaper, --feedforward)")
    plan = TwoDof(args.shaper, args.shaper_modes, args.shaper_at, args.feedforward)
    if not plan.active and args.friction_compensation == "none":
        raise SpecError("--shaper none --feedforward none: nothing to add; name a shaper, a feedforward or "
                        "--friction-compensation spec")
    out = Path(args.out)
    if out.suffix != ".npz":
        raise SpecError(f"--out {str(out)!r}: controller files end in .npz")
    source = Path(args.controller)
    if out.resolve() in (source.resolve(), source.with_suffix(".npz").resolve()):
        raise SpecError(f"--out {str(out)!r} is the --controller file itself: it would be replaced by its shaped "
                        f"copy; write the copy to another file")
    _claim_output(out, "--out", args)
    _claim_output(out.with_suffix(".json"), "--out's record", args)
    K, record = load_controller(args.controller)
    extra = {}
    if args.friction_compensation == "spec":
        from flexsim.io.controller_files import run_arm_spec_path
        from flexsim.sim.friction_compensation import FrictionCompensation
        from flexsim.model.spec import load_arm_spec

        fc = FrictionCompensation.for_spec(load_arm_spec(run_arm_spec_path(record)), ramp_time_s=args.friction_ramp_time)
        extra["friction_compensation"] = fc.to_dict()

    from types import SimpleNamespace

    save_controller(out, SimpleNamespace(controller=K, record=dict(record, name=out.stem, two_dof=plan.to_dict(),
                                                                   feedback_from=str(args.controller), **extra)))
    with_fc = ("; Coulomb friction compensation at rest from " + str(fc.coulomb_nm) + " N·m") if extra else ""
    print(f"{out}: {record.get('name')} with its reference shaped ({plan.shaper}, {plan.shaper_modes} mode(s) at the "
          f"move's {plan.shaper_at}) and {plan.feedforward} feedforward, designed per move{with_fc}")
    return 0
