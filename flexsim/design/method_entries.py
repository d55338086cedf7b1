"""The built-in controller methods' entries (:mod:`flexsim.methods` registers them by name): one
signature each, ``f(spec, *, rate_hz, name, progress=None, **options)`` → an
:class:`~flexsim.design.arm_synthesis.ArmController`, adapting the synthesis functions of
:mod:`flexsim.design.arm_synthesis`, :mod:`flexsim.design.robust_design` and :mod:`flexsim.design.lqg`. Each imports its
synthesis stack inside the function: the registry is read by ``flexsim --help``, which must not
load cvxpy or python-control."""

from __future__ import annotations

import os

from flexsim.errors import SpecError

__all__ = ["h2", "hinf", "mixed", "pd", "tuned", "robust", "lqg", "READS"]


def _lmi(method):
    def entry(spec, *, rate_hz, name, progress=None, n=None, order=None, design=None):
        from flexsim.design.arm_synthesis import synthesize as lmi_synthesize
        from flexsim.design.weighted import load_design_spec

        spec_design = load_design_spec(design)
        if order is not None:
            flex = (order - 12) // 2
            if flex < 0 or 12 + 2 * flex != order:
                raise SpecError(f"order {order}: the design order is 4 rigid + 8 weight states + 2 per flexible mode, "
                                f"so an even number >= 12")
            spec_design = type(spec_design)(**{**spec_design.to_dict(), "flexible_modes": flex},
                                            source=spec_design.source)
        if method != "mixed" and n is not None:
            raise SpecError("n (the trade-off ‖T2‖₂ ≤ n·ν0) applies to method 'mixed' only")
        if progress:
            progress(f"synthesizing {method} controller (order {12 + 2 * spec_design.flexible_modes}) ...")
        return lmi_synthesize(spec, spec_design, method, n=5.0 if n is None else n, rate_hz=rate_hz, name=name)

    entry.__name__ = method
    return entry


h2, hinf, mixed = _lmi("h2"), _lmi("hinf"), _lmi("mixed")


def _collocated(method):
    def entry(spec, *, rate_hz, name, progress=None, kp=None, kd=None, derivative_pole=None):
        from flexsim.design.arm_synthesis import synthesize_collocated

        return synthesize_collocated(spec, method, rate_hz=rate_hz, kp_nm_rad=kp or (1.0, 1.0), kd_nms_rad=kd,
                                     pole_rad_s=derivative_pole or 2000.0, name=name, progress=progress)

    entry.__name__ = method
    return entry


pd, tuned = _collocated("pd"), _collocated("tuned")

#: What a controller reads, as ``reads`` names it: the channels after (e1, e2).
READS = ("theta", "theta+tip", "theta+strain")


def _measure(reads, what):
    if reads not in READS:
        raise SpecError(f"{what} reads = {reads!r}: one of {', '.join(READS)}")
    from flexsim.design.strain_structure import STRAIN_CHANNELS

    return {"theta": (), "theta+tip": ("v_tip",), "theta+strain": STRAIN_CHANNELS}[reads]


def robust_measure(reads):
    """What the robust structure's ``measure_v_tip`` is for ``reads``: False, True, or the strain channels."""
    channels = _measure(reads, "robust")
    return {(): False, ("v_tip",): True}.get(channels, channels)


def robust_conditions(rate_hz, delay_samples):
    """The loops a robust design holds: the three default ones at 1 kHz without a delay asked,
    else the one loop at ``rate_hz`` with ``delay_samples``."""
    from flexsim.design.robust_design import DEFAULT_CONDITIONS, LoopCondition

    return (DEFAULT_CONDITIONS if rate_hz == 1000.0 and delay_samples is None
            else (LoopCondition(rate_hz, delay_samples or 0),))


def robust(spec, *, rate_hz, name, progress=None, reads=None, terms=None, delay_samples=None, spread=None,
            nominal_decay=None, start=None):
    """robust: the structured design over the model set (:func:`flexsim.design.robust_design.synthesize_robust`);
    the three default loops at 1 kHz without ``delay_samples``, else the one loop asked; the gauges'
    structure (``reads='theta+strain'``) with every loop in its design set and ζ ≥ 0.10 nominal."""
    from flexsim.design.robust_design import SPREAD_CORNERS, RobustTargets, synthesize_robust

    reads, terms = reads or "theta+tip", terms or 4
    measure = robust_measure(reads)
    if isinstance(start, (str, os.PathLike)):                 # a robust controller file: its parameters
        start = _robust_start(start, measure, terms, reads)
    conditions = robust_conditions(rate_hz, delay_samples)
    strain = reads == "theta+strain"
    targets = RobustTargets(nominal_decay_rate_1_s=nominal_decay or RobustTargets().nominal_decay_rate_1_s,
                            nominal_zeta=0.10 if strain else 0.0)
    return synthesize_robust(spec, measure_v_tip=measure, terms=terms, conditions=conditions, targets=targets,
                             name=name or "robust", start_x=start, spread=SPREAD_CORNERS if spread else None,
                             design_conditions=conditions if strain else None, progress=progress)


def _robust_start(path, measure, terms, reads):
    """The parameters of a robust controller file, for a warm start of the same structure."""
    from flexsim.design.collocated import CollocatedStructure
    from flexsim.io.controller_files import read_controller
    from flexsim.design.strain_structure import StrainStructure

    _, record = read_controller(path)
    rounds = (record.get("robust") or {}).get("rounds") or []
    x = (record.get("robust") or {}).get("parameters") or (rounds[-1].get("parameters") if rounds else None)
    structure = StrainStructure(terms) if isinstance(measure, tuple) else CollocatedStructure(terms, tip_feedback=measure)
    if record.get("method") != "robust" or x is None or len(x) != structure.nparams:
        raise SpecError(f"start {path}: not a robust controller of this structure ({reads}, {terms} terms: "
                        f"{structure.nparams} parameters); pass a robust controller file of the same reads and terms")
    return x


def lqg(spec, *, rate_hz, name, progress=None, reads=None, delay_samples=None):
    """lqg: :func:`flexsim.design.lqg.synthesize_lqg` at the spec's own configuration, discrete at
    ``rate_hz`` with ``delay_samples`` (default 1)."""
    from flexsim.design.lqg import synthesize_lqg

    channels = _measure(reads or "theta+tip", "lqg")
    return synthesize_lqg(spec, rate_hz, 1 if delay_samples is None else delay_samples, name=name or "lqg",
                          channels=channels,
                          progress=progress)
