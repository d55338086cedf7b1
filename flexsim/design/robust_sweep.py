"""The paper's γ/ν trade-off over n, redone as the worst case over the model set: the figure of
the paper for controllers that hold the arm.

The paper (its Eq. 24) bounds the H2 norm of its performance channel by n·ν0, ν0 the H2-optimal
value, and minimizes the H∞ norm of its mixed-sensitivity channel under that bound, one nominal
plant. Here both norms are worst cases over the robust design's model set (the arm variants and
loop conditions of :mod:`flexsim.design.robust_design`, with their pole regions and the controller's
gain bound), over the collocated structure of the robust designs:

- z∞: the robust criterion (tracking, effort, tip; w = reference, input torque, encoder noise);
- z2: the tip deflection and the torque, as energies (the paper's H2 channel);
- ν0 = the least worst-case ‖w → z2‖₂ the structure reaches in the set;
- per n: the least worst-case ‖w → z∞‖∞ with worst-case ‖w → z2‖₂ ≤ n·ν0,

each design warm-started from the previous (from the recommended design's parameters when given);
n ascending, a design that comes out worse than the previous one (which meets its looser bound
too) is replaced by it, so the front never rises. Each is checked over the whole grid under every
loop condition afterwards.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from flexsim.errors import SynthesisError
from flexsim.linear.loop_analysis import GridSpec
from flexsim.design.robust_design import (DEFAULT_CONDITIONS, RobustTargets, RobustWeights, check_targets, hardest_conditions,
                            initial_model_set, with_margin)
from flexsim.model.spec import ArmSpec
from flexsim.synthesis.structured import StructuredOptions, hinfstruct

__all__ = ["TradeoffPoint", "robust_tradeoff"]


@dataclass(frozen=True)
class TradeoffPoint:
    """One design of the robust trade-off.

    Attributes
    ----------
    n : float or None
        The bound factor (None: the H2-optimal design that defines ν0).
    gamma, nu : float
        Worst case over the design set of ‖w → z∞‖∞ and ‖w → z2‖₂ (SLICOT / Gramian).
    grid : list of dict
        Per loop condition over the whole grid: stable count, least ζ(1, 2), slowest pole.
    parameters : list of float
    error : str or None
        Why this n has no design (the others still do).
    """

    n: float | None
    gamma: float | None
    nu: float | None
    grid: list
    parameters: list
    error: str | None = None

    def to_dict(self):
        return dict(self.__dict__)


def robust_tradeoff(spec: ArmSpec, ns=(1.05, 1.1, 1.15, 1.2), conditions=DEFAULT_CONDITIONS, grid: GridSpec = GridSpec(),
                    targets: RobustTargets = RobustTargets(), weights: RobustWeights = RobustWeights(),
                    measure_v_tip=True, terms=4, start_x=None, options: StructuredOptions | None = None,
                    margin=1.03, progress=None):
    """The robust γ/ν trade-off (module notes).

    Parameters
    ----------
    spec : ArmSpec
    ns : sequence of float
        The bound factors n (designs in ascending order).
    conditions : tuple of LoopCondition
        The loops; the design set holds the hardest ones, the grid check all.
    grid : GridSpec
    targets : RobustTargets
        The pole and gain constraints, as for :func:`flexsim.design.robust_design.synthesize_robust`.
    weights : RobustWeights
    measure_v_tip : bool
    terms : int
    start_x : array_like, optional
        Parameters of the collocated structure to start from (e.g. the recommended design's).
    options : StructuredOptions, optional
    margin : float
        Every target tightened by this factor in the design.
    progress : callable, optional

    Returns
    -------
    dict
        ``nu0`` (the least worst-case ν of any design found), ``nu0_bound_basis`` (the H2
        design's ν, which the bounds n·ν0 were computed from), ``points`` (the H2 design first,
        then one :class:`TradeoffPoint` per n), ``plants`` (the design set's size), ``time_s``.
    """
    from flexsim.design.collocated import CollocatedStructure

    t0 = time.perf_counter()
    say = progress or (lambda msg: None)
    design_targets = with_margin(targets, margin)
    ms = initial_model_set(spec, hardest_conditions(conditions), grid, design_targets, weights, measure_v_tip, h2=True)
    structure = CollocatedStructure(terms, design_targets.dc_stiffness_nm_rad, targets.max_pole_rad_s,
                                    tip_feedback=measure_v_tip)
    options = options or StructuredOptions(starts=1, rounds=3, max_iterations=60, grid_points=160)
    common = dict(nz2=3, region=ms.regions, controller_gain_max=design_targets.hf_gain_nm_rad,
                  controller_gain_inputs=[0, 1], options=options)
    say(f"ν0: least worst-case H2 norm over {len(ms.plants)} plants")
    first = hinfstruct(ms.plants, structure, structure.nmeas, 2, weights=(0.0, 1.0),
                       start=None if start_x is None else np.asarray(start_x, float), **common)
    nu0 = first.nu
    points = [_point(spec, structure, None, first, conditions, grid, targets)]
    x, prev = first.parameters, first
    for n in sorted(ns):
        say(f"n = {n:g}: least worst-case γ with ν ≤ {n * nu0:.4g}")
        try:
            r = hinfstruct(ms.plants, structure, structure.nmeas, 2, nu_max=n * nu0, start=x, **common)
        except SynthesisError as exc:
            points.append(TradeoffPoint(float(n), None, None, [], [], str(exc)))
            continue
        # the previous design meets this looser bound too: a local search that ends worse
        # (its starts are perturbed) does not make the front rise
        if prev.gamma < r.gamma and prev.nu <= n * nu0:
            r = prev
        x, prev = r.parameters, r
        points.append(_point(spec, structure, n, r, conditions, grid, targets))
    # A local optimizer: a bounded design may come out below the ν0 design's own ν. The least ν
    # found is the honest ν0 (the record says which design reached it).
    best = min((p for p in points if p.nu is not None), key=lambda p: p.nu)
    return {"nu0": best.nu, "nu0_bound_basis": nu0, "nu0_from_n": best.n, "points": points,
            "plants": len(ms.plants), "time_s": time.perf_counter() - t0}


def _point(spec, structure, n, result, conditions, grid, targets):
    check = check_targets(spec, structure.controller(result.parameters), conditions, grid, targets)
    rows = [{k: c[k] for k in ("rate_hz", "delay_samples", "stable", "total", "min_zeta_flex12", "max_pole_real")}
            for c in check["conditions"]]
    return TradeoffPoint(None if n is None else float(n), _finite(result.gamma), _finite(result.nu), rows,
                         [float(v) for v in result.parameters])


def _finite(x):
    return None if x is None or not math.isfinite(x) else float(x)
