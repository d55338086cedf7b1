"""The arm's robust designs: the paper's criterion made robust, over the model set, on the loop
that runs (sampled at the run's rate, with the computation delay).

Generalized plant (one per arm variant and loop condition), discrete, exact ZOH of the spec's own
full-order FEM (its damping, nothing added)::

    w = [r (2, rad); d (2, input torque / disturbance_nm); n (2, encoder noise / noise_rad)]
    z = [tracking·(r − θ) (2); effort·τ (2); tip·v_tip (1)]
    y = r − θ − n  (2)            [+ v_tip (m) for the structure that reads it]
    u = τ (2)                     (held one sample longer with a computation delay)

r → e is the sensitivity of the paper's mixed-sensitivity criterion; d → v_tip asks the loop to
damp the flexible modes (cancelling them leaves this channel at the open loop's resonant peaks,
so nothing is won by notching); n → τ bounds what encoder noise does to the torque. The H∞ norm
of w → z is minimized over the model set by :func:`flexsim.synthesis.hinfstruct`, subject to hard
pole constraints (decay rate everywhere and at the nominal point; damping of the poles up to
between flexible modes 2 and 3) and a bound on the controller's high-frequency gain per joint.

The model set is the robustness grid θ2 × payload × E (±θ2 are one plant: the planar linear arm
depends on cos θ2), under each loop condition (1 kHz with a one-sample delay, 500 Hz, 1 kHz).
It is handled as an active set: the design starts on corner points, the whole grid is checked
under every condition, the points that miss a target join the set, and the design is redone.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field

import control
import numpy as np

from flexsim.design.collocated import CollocatedGains, CollocatedStructure
from flexsim.errors import SynthesisError
from flexsim.model.fem import arm_fem
from flexsim.linear.linear_loop import delayed_measurements, plant_outputs
from flexsim.linear.linear_sim import delay_chain, zoh_discretize
from flexsim.linear.loop_analysis import GridSpec, controller_gains
from flexsim.linear.modal_truncation import cut_error, modal_truncation
from flexsim.design.robust_targets import (DEFAULT_CONDITIONS, SPREAD_CONDITIONS, SPREAD_CORNERS, LoopCondition, RobustTargets, _key,
                             check_targets, hardest_conditions, with_margin)
from flexsim.model.spec import ArmSpec
from flexsim.design.strain_structure import STRAIN_CHANNELS, StrainStructure
from flexsim.synthesis.structured import DampingBand, StructuredOptions, hinfstruct

__all__ = ["LoopCondition", "RobustWeights", "RobustTargets", "DEFAULT_CONDITIONS", "SPREAD_CORNERS",
           "SPREAD_CONDITIONS", "arm_generalized_plant", "design_robust", "check_targets", "synthesize_robust",
           "hardest_conditions", "with_margin", "least_missing_round"]


@dataclass(frozen=True)
class RobustWeights:
    """Scalings of the robust criterion's channels (see the module notes)."""

    tracking: float = 1.0            # z: per rad of tracking error
    effort_per_nm: float = 0.05      # z: per N·m of torque
    tip_per_m: float = 20.0          # z: per m of tip deflection
    disturbance_nm: float = 0.05     # w: N·m of input torque per unit
    noise_rad: float = 1e-3          # w: rad of encoder noise per unit
    strain_noise: float = 1e-6       # w: strain of gauge noise per unit (structures that read the gauges)

    def to_dict(self):
        return dict(self.__dict__)


def _flex_band(fem):
    w = fem.modes.omega_rad_s
    return float(math.sqrt(w[1] * w[2])) if len(w) > 2 else math.inf


def _channels(measure):
    """What the structure reads after e: True → v_tip (the legacy flag), False → nothing."""
    if measure is True:
        return ("v_tip",)
    return tuple(measure) if measure else ()


#: The most a design plant's modal cut may change its response below the first flexible mode
#: (relative, per output; :func:`~flexsim.linear.modal_truncation.cut_error`).
CUT_TOLERANCE = 1e-3


def _cut_plant(fem, full, outputs, max_mode_hz):
    """The FEM's state space cut at ``max_mode_hz``, refused where the cut changes its response
    at a tenth and a half of its first flexible mode by more than :data:`CUT_TOLERANCE`."""
    cut = modal_truncation(*full, 2.0 * math.pi * max_mode_hz)
    w1 = float(fem.modes.omega_rad_s[fem.modes.omega_rad_s > 1e-6][0])
    err = cut_error(full, cut, (0.1 * w1, 0.5 * w1))
    if err > CUT_TOLERANCE:
        raise SynthesisError(
            f"max_mode_hz = {max_mode_hz:g}: the modal cut changes {fem.spec.name if fem.spec else 'the arm'}'s "
            f"response of {', '.join(outputs)} below its first mode by {err:.2g} (more than {CUT_TOLERANCE:g}): "
            f"the modes it drops carry a quasi-static part (a joint torque reaching the link root without "
            f"inertia between them); raise max_mode_hz or design on the full order (None)")
    return cut


def arm_generalized_plant(fem, condition: LoopCondition, weights: RobustWeights = RobustWeights(),
                          measure_v_tip=False, h2=False, max_mode_hz=None) -> control.StateSpace:
    """The discrete generalized plant of one arm variant under one loop condition (module notes).

    ``measure_v_tip``: what the structure reads after e — False (nothing), True (v_tip), or a
    tuple of channel names (``("strain_root1", "strain_root2")``: the strain gauges, each with
    its noise input of ``weights.strain_noise`` strain). The rig's linear parts (motor lag,
    viscous friction, the gauges' filter) are the FEM's states; a sensor delay delays every
    measurement by whole samples.

    With ``h2``, three H2 outputs follow z∞: z2 = [tip·v_tip; effort·τ] (the paper's H2 channel:
    the tip vibration and the torque the inputs w cause, as energies), for the γ/ν trade-off.

    With ``max_mode_hz`` the continuous plant keeps only its modes up to that frequency (Hz,
    :func:`~flexsim.linear.modal_truncation.modal_truncation`) before it is sampled: a cheaper *design*
    plant; every check of the design stays on the full order."""
    channels = _channels(measure_v_tip)
    outputs = plant_outputs(channels)
    A, B, C = fem.state_matrices(outputs)
    if max_mode_hz is not None:
        A, B, C = _cut_plant(fem, (A, B, C), outputs, max_mode_hz)
    dt = 1.0 / condition.rate_hz
    Phi, Gam = zoh_discretize(np.asarray(A, float), np.asarray(B, float), dt)
    n = Phi.shape[0]
    Cth, Cv = C[:2], C[2:3]
    Cch = C[[outputs.index(c) for c in channels]] if channels else np.zeros((0, n))
    wt, we, wu = weights.tracking, weights.effort_per_nm, weights.tip_per_m
    wd, wn = weights.disturbance_nm, weights.noise_rad
    strain = [i for i, c in enumerate(channels) if c.startswith("strain")]
    nw = 6 + len(strain)
    ny = 2 + len(channels)
    if condition.delay_samples:
        # state [x; τ held]: x⁺ = Φ x + Γ (τ_held + wd d), τ_held⁺ = u
        Ad, Bu = delay_chain(Phi, Gam, 1)
        Bw = np.vstack([np.hstack([np.zeros((n, 2)), wd * Gam, np.zeros((n, nw - 4))]), np.zeros((2, nw))])
        pad = np.zeros((1, 2))
        Cth_, Cv_ = np.hstack([Cth, np.zeros((2, 2))]), np.hstack([Cv, pad])
        Cch_ = np.hstack([Cch, np.zeros((len(channels), 2))])
    else:
        Ad = Phi
        Bw = np.hstack([np.zeros((n, 2)), wd * Gam, np.zeros((n, nw - 4))])
        Bu = Gam
        Cth_, Cv_, Cch_ = Cth, Cv, Cch
    nx = Ad.shape[0]
    Cz = np.vstack([-wt * Cth_, np.zeros((2, nx)), wu * Cv_])
    Dzw = np.vstack([np.hstack([wt * np.eye(2), np.zeros((2, nw - 2))]), np.zeros((3, nw))])
    Dzu = np.vstack([np.zeros((2, 2)), we * np.eye(2), np.zeros((1, 2))])
    if h2:
        Cz = np.vstack([Cz, wu * Cv_, np.zeros((2, nx))])
        Dzw = np.vstack([Dzw, np.zeros((3, nw))])
        Dzu = np.vstack([Dzu, np.zeros((1, 2)), we * np.eye(2)])
    Cy = np.vstack([-Cth_, Cch_])
    Dyw = np.zeros((ny, nw))
    Dyw[:2, :2] = np.eye(2)
    Dyw[:2, 4:6] = -wn * np.eye(2)
    for k, i in enumerate(strain):
        Dyw[2 + i, 6 + k] = weights.strain_noise
    delay = fem.spec.sensors.delay_samples if fem.spec is not None else 0
    if delay:                      # the measured plant part reaches the controller late (noise enters at the end)
        Ad, Bu, Cy, Cz = delayed_measurements(Ad, Bu, Cy, Cz, delay)
        Bw = np.vstack([Bw, np.zeros((Ad.shape[0] - Bw.shape[0], nw))])
    Bfull = np.hstack([Bw, Bu])
    Cfull = np.vstack([Cz, Cy])
    Dfull = np.block([[Dzw, Dzu], [Dyw, np.zeros((ny, 2))]])
    inputs = ["r1", "r2", "d1", "d2", "n1", "n2"] + [f"n_{channels[i]}" for i in strain] + ["tau1", "tau2"]
    outputs = (["z_e1", "z_e2", "z_tau1", "z_tau2", "z_tip"] + (["z2_tip", "z2_tau1", "z2_tau2"] if h2 else [])
               + ["e1", "e2"] + list(channels))
    return control.ss(Ad, Bfull, Cfull, Dfull, dt, inputs=inputs, outputs=outputs, name="arm_robust_plant")


@dataclass
class _ModelSet:
    spec: ArmSpec
    conditions: tuple
    weights: RobustWeights
    targets: RobustTargets
    measure_v_tip: bool
    theta1_rad: float
    nominal: tuple
    h2: bool = False
    spread_conditions: tuple = SPREAD_CONDITIONS
    #: other arms the grid targets hold on: points (θ2, payload, E, k) are on also_arms[k − 1]
    also_arms: tuple = ()
    #: the design plants' modal cut (Hz; None: full order)
    max_mode_hz: float | None = None
    points: list = field(default_factory=list)
    plants: list = field(default_factory=list)
    regions: list = field(default_factory=list)
    #: per plant: held to its pole region only (the spread points: off-nominal arms that must stay
    #: stable, whose lightly damped norms would otherwise steer the criterion)
    constraint_only: list = field(default_factory=list)
    labels: list = field(default_factory=list)
    _fem: dict = field(default_factory=dict)

    def fem(self, point):
        k = _key(point)
        if k not in self._fem:
            th2, m, e, *extra = point
            if len(extra) == 1:
                spec = self.also_arms[int(extra[0]) - 1].variant(m, e)
            else:
                hub, arm = extra if extra else (None, 1.0)
                spec = self.spec.variant(m, e, hub, arm)
            self._fem[k] = arm_fem(spec, (self.theta1_rad, th2))
        return self._fem[k]

    def add(self, point):
        if any(_key(p) == _key(point) for p in self.points):
            return False
        self.points.append(point)
        spread = len(point) == 5
        for c in (self.spread_conditions if spread else self.conditions):
            self._append(point, c)
        return True

    def add_conditions(self, conditions):
        """Hold every grid point of the set (the spread points keep their own loop) under these
        loop conditions too, from now on."""
        new = [c for c in conditions if c not in self.conditions]
        self.conditions = self.conditions + tuple(new)
        for point in self.points:
            if len(point) != 5:
                for c in new:
                    self._append(point, c)
        return new

    def _append(self, point, c):
        """The point's plant under loop condition c, its pole region and its label."""
        fem = self.fem(point)
        spread = len(point) == 5
        other = len(point) == 4          # on also_arms[k − 1]: the grid's targets, as constraints
        nominal = _key(point[:3]) == _key(self.nominal)
        t = self.targets
        if spread:
            band = DampingBand(t.spread_decay_rate_1_s, t.spread_zeta, (0.0, _flex_band(fem)))
        else:
            band = DampingBand(t.nominal_decay_rate_1_s if nominal else t.decay_rate_1_s,
                               max(t.zeta, t.nominal_zeta) if nominal else t.zeta, (0.0, _flex_band(fem)))
        self.plants.append(arm_generalized_plant(fem, c, self.weights, self.measure_v_tip, self.h2,
                                                 self.max_mode_hz))
        self.regions.append(band)
        self.constraint_only.append(spread or other)
        self.labels.append({"theta2_rad": point[0], "payload_kg": point[1], "e_factor": point[2],
                            **({"hub_inertia_kg_m2": point[3], "armature_factor": point[4],
                                "in_objective": False} if spread else {}),
                            **({"arm": self.also_arms[int(point[3]) - 1].name, "in_objective": False}
                               if other else {}), **c.to_dict()})


def initial_model_set(spec, conditions, grid, targets, weights, measure_v_tip, spread=None, h2=False,
                      spread_conditions=SPREAD_CONDITIONS, also_arms=(), max_mode_hz=None):
    """The design set a robust design starts from: the grid's corners (payload × E × θ2 in
    {0, the largest |θ2|}), the spec's own configuration, the spread points at the payload
    corners, and the same corners and configuration on each of ``also_arms``; each under every
    loop condition, with its pole region."""
    nominal = (float(spec.initial_angles_rad[1]), spec.payload_mass_kg, 1.0)
    ms = _ModelSet(spec, tuple(conditions), weights, targets, measure_v_tip, grid.theta1_rad, nominal, h2,
                   tuple(spread_conditions), tuple(also_arms), max_mode_hz)
    pay = sorted({min(grid.payload_kg), max(grid.payload_kg)})
    ef = sorted({min(grid.e_factor), max(grid.e_factor)})
    th = [0.0, max(abs(a) for a in grid.theta2_rad)]
    for m in pay:
        for e in ef:
            for a in th:
                ms.add((a, m, e))
    ms.add(nominal)
    for hub, arm in (spread or ()):
        for m in pay:
            for a in th:
                ms.add((a, m, 1.0, hub, arm))
    for k in range(1, len(also_arms) + 1):
        for m in pay:
            for e in ef:
                for a in th:
                    ms.add((a, m, e, float(k)))
        ms.add((*nominal, float(k)))
    return ms


def _say(progress, message):
    if progress:
        progress(message)


def _add_misses(ms, misses, most):
    """Add up to ``most`` of the grid points the design missed to the model set; how many were new."""
    added = 0
    for p in misses:
        if added >= most:
            break
        added += ms.add(p)
    return added


def _round_record(ms, result, x, check):
    """What a round of the design leaves in the record: the set, γ, the parameters, the misses."""
    spread = check.get("spread")
    return {"set_size": len(ms.points), "plants": len(ms.plants), "gamma": result.gamma,
            "parameters": [float(v) for v in x], "grid_misses": [list(p) for p in check["misses"]],
            "spread_misses": [list(p) for p in (spread or {}).get("misses", [])],
            **({"spread": {k: v for k, v in spread.items() if k != "misses"}} if spread else {}),
            **({"also": check["also"]} if "also" in check else {}),
            "conditions": check["conditions"]}


def design_robust(spec: ArmSpec, conditions=DEFAULT_CONDITIONS, grid: GridSpec = GridSpec(),
                  targets: RobustTargets = RobustTargets(), weights: RobustWeights = RobustWeights(),
                  measure_v_tip=False, terms=3, start: CollocatedGains = None, rounds=4, add_per_round=6,
                  options: StructuredOptions | None = None, design_conditions=None, start_x=None, margin=1.03,
                  spread=None, tip_rolloff_rad_s=None, progress=None, lowpass_min_nm_rad=None, also_arms=(),
                  strain_filter_hz=None, on_round=None, max_mode_hz=None):
    """Robust collocated design (with tip-rate feedback if ``measure_v_tip``) over the grid.

    ``max_mode_hz``: the design plants keep their modes up to this frequency only (Hz; None: full
    order), several times cheaper to search over; the grid checks stay on the full-order plants.

    Returns
    -------
    structure, x, info
        The :class:`~flexsim.design.collocated.CollocatedStructure`, its parameters, and how the design
        went: per round the set size, the worst-case γ over the set and the grid misses, the last
        :class:`~flexsim.synthesis.StructuredResult` as a dict, the final check.
    """
    t0 = time.perf_counter()
    if start_x is None and targets.nominal_decay_rate_1_s > 2.0 * targets.decay_rate_1_s:
        # Continuation: the first phase does not reach a fast nominal loop from the default start
        # (seen: 23 % short at 3.2 1/s), but does from the design with the nominal target at twice
        # the everywhere target.
        easier = dataclasses.replace(targets, nominal_decay_rate_1_s=2.0 * targets.decay_rate_1_s)
        _say(progress, f"continuation: first with the nominal decay target at {easier.nominal_decay_rate_1_s:g} 1/s")
        _, start_x, _ = design_robust(spec, conditions, grid, easier, weights, measure_v_tip, terms, start=start,
                                      rounds=1, add_per_round=add_per_round, options=options,
                                      design_conditions=design_conditions, margin=margin, spread=spread,
                                      tip_rolloff_rad_s=tip_rolloff_rad_s, progress=progress,
                                      lowpass_min_nm_rad=lowpass_min_nm_rad, also_arms=also_arms,
                                      strain_filter_hz=strain_filter_hz, max_mode_hz=max_mode_hz)
        _say(progress, f"continuation: then {targets.nominal_decay_rate_1_s:g} 1/s from there")
    if _channels(measure_v_tip) == STRAIN_CHANNELS:
        structure = StrainStructure(terms, targets.dc_stiffness_nm_rad * margin, targets.max_pole_rad_s, start=start,
                                    lowpass_min_nm_rad=lowpass_min_nm_rad, strain_filter_hz=strain_filter_hz)
    else:
        structure = CollocatedStructure(terms, targets.dc_stiffness_nm_rad * margin, targets.max_pole_rad_s,
                                        tip_feedback=bool(measure_v_tip), start=start,
                                        tip_rolloff_rad_s=tip_rolloff_rad_s)
    design_targets = with_margin(targets, margin)
    design_conditions = hardest_conditions(conditions, design_conditions)
    ms = initial_model_set(spec, design_conditions, grid, design_targets, weights, measure_v_tip, spread,
                           also_arms=also_arms, max_mode_hz=max_mode_hz)
    options = options or StructuredOptions(starts=1, rounds=3, max_iterations=60, grid_points=160)
    x = None if start_x is None else np.asarray(start_x, float)
    history, kept = [], []
    result = None
    for r in range(rounds):
        _say(progress, f"round {r + 1}: {len(ms.points)} arm variants x {len(design_conditions)} loop conditions "
                       f"= {len(ms.plants)} plants")
        try:
            result = hinfstruct(ms.plants, structure, structure.nmeas, 2, region=ms.regions,
                                controller_gain_max=design_targets.hf_gain_nm_rad, controller_gain_inputs=[0, 1],
                                start=x, options=options,
                                constraint_only=ms.constraint_only if any(ms.constraint_only) else None)
        except SynthesisError as exc:
            if result is None:
                raise
            # the grown set is out of reach from the last design: keep that one (its misses stand)
            history[-1]["next_round"] = f"failed on {len(ms.plants)} plants: {exc}"
            _say(progress, f"  round {r + 1} failed; the design of round {r} is kept ({exc})")
            break
        x = result.parameters
        check = check_targets(spec, structure.controller(x), conditions, grid, targets, spread=spread,
                              also_arms=also_arms)
        history.append(_round_record(ms, result, x, check))
        kept.append((np.array(x, copy=True), result.to_dict(), list(ms.labels)))
        if on_round is not None:           # a long design's rounds, kept as they end (to resume from)
            on_round(r + 1, np.array(x, copy=True), history[-1])
        _say(progress, f"  worst-case gamma {result.gamma:.4g}; grid misses: " +
             ", ".join(f"{c['misses']} at {LoopCondition(c['rate_hz'], c['delay_samples']).label()}"
                       for c in check["conditions"]) + (f"; spread misses: {len(history[-1]['spread_misses'])}"
                                                        if spread else ""))
        misses = check["misses"] + check.get("spread", {}).get("misses", [])
        # a loop the design set does not hold, missed on the grid: adding points under the loops it
        # holds cannot help there, so the set holds that loop too from now on
        unheld = [LoopCondition(c["rate_hz"], c["delay_samples"])
                  for c in check["conditions"] + [c for o in check.get("also", []) for c in o["conditions"]]
                  if c["misses"] and LoopCondition(c["rate_hz"], c["delay_samples"]) not in ms.conditions]
        held = ms.add_conditions([c for i, c in enumerate(unheld) if c not in unheld[:i]]) if unheld else []
        if held:
            design_conditions = ms.conditions
            _say(progress, "  the grid misses in " + ", ".join(c.label() for c in held) + ", a loop the design set "
                           "did not hold: it holds it from now on")
        if not misses or (not _add_misses(ms, misses, add_per_round) and not held):
            break
    best = least_missing_round(history)
    x, result_dict, labels = kept[best]
    if best != len(history) - 1:
        _say(progress, f"  the design of round {best + 1} misses least: kept")
    info = {"rounds": history, "result": result_dict, "plants": labels, "time_s": time.perf_counter() - t0,
            "targets": targets.to_dict(), "design_margin": margin, "weights": weights.to_dict(),
            "conditions": [c.to_dict() for c in conditions],
            "design_conditions": [c.to_dict() for c in design_conditions], "grid_met": not history[best]["grid_misses"],
            "spread_met": not history[best]["spread_misses"], "kept_round": best + 1,
            "final_check": history[best]}
    return structure, x, info


def least_missing_round(history) -> int:
    """The index of the round to keep: the fewest grid misses, then the fewest spread misses, the
    later of equals. A grown model set can pull the search to a worse design than the round before
    (seen on the strain structure: round 2 met every grid target, round 3 missed 42 points).

    Parameters
    ----------
    history : list of dict
        Per round, ``grid_misses`` and ``spread_misses`` (lists).

    Examples
    --------
    >>> least_missing_round([{"grid_misses": [1], "spread_misses": []},
    ...                      {"grid_misses": [], "spread_misses": [1, 2]},
    ...                      {"grid_misses": [3, 4], "spread_misses": []}])
    1
    """
    return min(range(len(history)), key=lambda i: (len(history[i]["grid_misses"]), len(history[i]["spread_misses"]),
                                                   -i))


def synthesize_robust(spec: ArmSpec, measure_v_tip=True, terms=4, conditions=DEFAULT_CONDITIONS,
                      targets: RobustTargets = RobustTargets(), weights: RobustWeights = RobustWeights(),
                      grid: GridSpec = GridSpec(), name="robust", start_x=None, spread=None, progress=None,
                      design_conditions=None, margin=1.03, options=None, rounds=4, allow_misses=False,
                      lowpass_min_nm_rad=None, also_arms=(), strain_filter_hz=None, on_round=None, max_mode_hz=None):
    """:func:`design_robust`, refused unless every grid point meets every target under every
    loop condition, as an :class:`~flexsim.design.arm_synthesis.ArmController` with its record.

    Parameters
    ----------
    spec : ArmSpec
        The arm (its full-order FEM, its own damping).
    measure_v_tip : bool
        The structure also reads link 2's tip deflection (tip-rate feedback).
    terms : int
        Derivative/lead terms per joint.
    conditions : tuple of LoopCondition
        The loops every grid point is checked in (rate, delay).
    targets : RobustTargets
    weights : RobustWeights
    grid : GridSpec
        θ2 × payload × E.
    name : str
        The controller's name in its record.
    start_x : array_like, optional
        Parameters to start from (skips the continuation).
    spread : sequence of (hub inertia kg·m², armature factor), optional
        Also hold these arm variants (the suite's parameter spread, e.g. :data:`SPREAD_CORNERS`)
        stable with the spread targets in the spread's loop, as constraints only; what they still
        miss is in the record (``spread_check``), not a refusal: the grid's targets decide.
    progress : callable, optional
        Called with one line of text per step.
    design_conditions, margin, options, rounds : see :func:`design_robust`
        Passed to :func:`design_robust` (the loops in the design set, the margin the design aims
        beyond the targets, the search's options, the active-set rounds).
    allow_misses : bool
        Return the controller even if grid points miss a target (its record says which:
        ``robust.grid_met`` false and ``robust.grid_misses``), instead of raising.
    lowpass_min_nm_rad : pair of float, optional
        The strain structure only: a low-pass stiffness term per joint of at least this gain
        (N·m/rad), for joints with Coulomb friction
        (:func:`flexsim.design.strain_structure.friction_stiffness`).
    also_arms : sequence of ArmSpec
        Other arms the controller must meet the grid's targets on, held as constraints (their
        grid points in the design set, their misses added by the rounds like the spec's): e.g. a
        rig's spec without its motor lag and gauge filter, for a controller that rests on neither.
        Their misses count in ``grid_met``.
    strain_filter_hz : float, optional
        The strain structure only: the controller's own first-order filter on each strain
        (:class:`~flexsim.design.strain_structure.StrainStructure`).
    on_round : callable, optional
        Called as each active-set round ends with (round number, its parameters, its record):
        where a long design keeps its rounds to resume from (``start_x``).
    max_mode_hz : float, optional
        The design plants' modal cut (Hz, :func:`design_robust`); the checks stay full order.

    Returns
    -------
    ArmController
        The controller and its record: each round's worst point, the grid and spread checks.

    Raises
    ------
    SynthesisError
        When grid points still miss a target after the rounds (no controller is returned), unless
        ``allow_misses``.
    """
    from flexsim.design.arm_synthesis import ArmController, controller_record, system_name

    t0 = time.perf_counter()
    structure, x, info = design_robust(spec, conditions, grid, targets, weights, measure_v_tip, terms,
                                       start_x=start_x, spread=spread, progress=progress,
                                       design_conditions=design_conditions, margin=margin, options=options,
                                       rounds=rounds, lowpass_min_nm_rad=lowpass_min_nm_rad, also_arms=also_arms,
                                       strain_filter_hz=strain_filter_hz, on_round=on_round,
                                       max_mode_hz=max_mode_hz)
    if not info["grid_met"] and not allow_misses:
        misses = info["final_check"]["grid_misses"]
        raise SynthesisError(f"robust: {len(misses)} grid points still miss a target after {len(info['rounds'])} "
                             f"rounds (first: θ2 = {math.degrees(misses[0][0]):.0f}°, payload {misses[0][1]:g} kg, "
                             f"E × {misses[0][2]:g}); no controller was written")
    K = structure.controller(x, name=system_name(name))
    rate = max(c.rate_hz for c in conditions)
    robust = {"gamma_worst_case": info["result"]["gamma"], "criterion": __doc__.split("\n\n")[1].strip(),
              "per_plant": [{**lab, "gamma": g} for lab, g in zip(info["plants"], info["result"]["gammas"])],
              "rounds": info["rounds"], "targets": info["targets"], "weights": info["weights"],
              "conditions": info["conditions"], "design_conditions": info["design_conditions"],
              "grid_check": info["final_check"]["conditions"], "time_s": info["time_s"],
              **({"also_arms": [{"arm": o.name, "source": o.source}
                                for o in also_arms],
                  "also_check": info["final_check"]["also"]} if also_arms else {}),
              "grid_met": info["grid_met"], "grid_misses": info["final_check"]["grid_misses"],
              "kept_round": info["kept_round"], "parameters": [float(v) for v in x],
              **({"design_max_mode_hz": max_mode_hz} if max_mode_hz is not None else {}),
              **({"spread_points": [list(p) for p in spread], "spread_conditions": [c.to_dict() for c in SPREAD_CONDITIONS],
                  "spread_check": {**info["final_check"].get("spread", {}),
                                   "misses": info["final_check"]["spread_misses"]}} if spread else {})}
    record = controller_record(spec, K, "robust", name, rate, t0, **structure.describe(x), robust=robust,
                               controller_gains=controller_gains(K, rate))
    return ArmController("robust", K, record)
