"""What a robust arm design must hold, and the check that says whether it does: the loop
conditions (rate, computation delay), the targets (decay, damping, gains), every grid point and
the suite's parameter spread analysed on the spec's own full-order FEM (:mod:`flexsim.linear.loop_analysis`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from flexsim.errors import SpecError
from flexsim.model.fem import arm_fem
from flexsim.linear.loop_analysis import GridSpec, controller_gains, robustness_grid
from flexsim.model.spec import ArmSpec

__all__ = ["LoopCondition", "DEFAULT_CONDITIONS", "RobustTargets", "SPREAD_CORNERS", "SPREAD_CONDITIONS",
           "check_targets", "with_margin", "hardest_conditions"]

@dataclass(frozen=True)
class LoopCondition:
    """How the loop runs: controller clock and computation delay (samples)."""

    rate_hz: float
    delay_samples: int = 0

    def __post_init__(self):
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise SpecError(f"loop condition rate {self.rate_hz!r} Hz: must be a finite number > 0")
        if self.delay_samples not in (0, 1):
            raise SpecError(f"loop condition delay {self.delay_samples!r} samples: 0 or 1")

    def label(self):
        return f"{self.rate_hz:g} Hz" + (f", {self.delay_samples}-sample delay" if self.delay_samples else "")

    def to_dict(self):
        return {"rate_hz": self.rate_hz, "delay_samples": self.delay_samples}


#: The loops a controller must hold: a one-sample delay at 1 kHz, a 500 Hz clock, 1 kHz.
DEFAULT_CONDITIONS = (LoopCondition(1000.0, 1), LoopCondition(500.0, 0), LoopCondition(1000.0, 0))




@dataclass(frozen=True)
class RobustTargets:
    """What a robust design must hold at every grid point under every loop condition (the
    design itself aims a margin beyond them, see :func:`design_robust`)."""

    decay_rate_1_s: float = 1.0               # slowest pole, every point and condition
    # at the spec's own configuration: the issue asks 2 1/s; the suite's 0.01°-in-1.5 s settling
    # asks more of the unloaded arm (measured: 31/60 successes at 2 1/s, 51/60 at 3.2 1/s)
    nominal_decay_rate_1_s: float = 3.2
    zeta: float = 0.05                        # poles up to between flexible modes 2 and 3
    hf_gain_nm_rad: float = 50.0              # per joint, over the Nyquist band
    dc_stiffness_nm_rad: float = 0.3          # per joint
    max_pole_rad_s: float = 2000.0            # derivative poles
    # at the spread points beyond the grid (hub inertia, armature: off-nominal arms, designs with
    # ``spread`` only): stable with this much decay and damping. Measured on the motor preset: a
    # damping floor there, even ζ ≥ 0.01, costs every other target 6 % (the nominal decay stops at
    # 3.0 1/s), so stability with a little decay is what is asked
    spread_decay_rate_1_s: float = 0.05
    spread_zeta: float = 0.0
    # at the spec's own configuration, if above ``zeta``: the rig's recommended design asks 0.10
    nominal_zeta: float = 0.0

    def to_dict(self):
        return dict(self.__dict__)




def _key(point):
    th2, m, e, *extra = point
    return (round(math.cos(th2), 9), float(m), float(e)) + tuple(float(v) for v in extra)


#: Points of the suite's parameter spread beyond the grid (hub inertia kg·m², armature factor): a
#: design that reads v_tip is not collocated, and must be held to them explicitly. A middle hub
#: inertia too: the recommended design is unstable from 2e-4 kg·m² (3 % of the shoulder's
#: inertia) up, so the corners alone do not bound it.
SPREAD_CORNERS = ((2e-3, 0.7), (2e-3, 1.3), (0.0, 0.7), (0.0, 1.3), (4e-4, 1.0))

#: The loop the spread points are held in: the suite's spread family runs at 1 kHz without a
#: delay. Asking the delay loop to hold them too asks the impossible of any design: with the
#: rotors × 0.7, a one-sample delay already destabilizes the collocated loop (its high-frequency
#: gain over the lighter rotor), whatever reads the tip.
SPREAD_CONDITIONS = (LoopCondition(1000.0, 0),)




def check_targets(spec: ArmSpec, K, conditions=DEFAULT_CONDITIONS, grid: GridSpec = GridSpec(),
                  targets: RobustTargets = RobustTargets(), margin=1.0, spread=None,
                  spread_conditions=SPREAD_CONDITIONS, also_arms=()):
    """Every grid point under every loop condition against the targets (divided by ``margin``
    for the hard floor, so margin > 1 checks the issue's own figures).

    Parameters
    ----------
    spec : ArmSpec
        The arm; every point is its full-order FEM (its own damping) at that variant.
    K : control.StateSpace
        Continuous controller, inputs (e1, e2[, v_tip]), outputs (tau1, tau2).
    conditions : tuple of LoopCondition
        The sampled loops checked (rate, computation delay).
    grid : GridSpec
        θ2 × payload × E.
    targets : RobustTargets
    margin : float
        Divides every floor (the design's own margin, or 1 for the targets as stated).
    spread : sequence of (hub inertia kg·m², armature factor), optional
        Also check these arm variants (every payload and E corner, every |θ2|) against the spread
        targets, in ``spread_conditions``.
    spread_conditions : tuple of LoopCondition
        The loops the spread points are held in (default: the suite's spread family, 1 kHz).
    also_arms : sequence of ArmSpec
        Other arms the same grid and targets are checked on (e.g. a rig's spec without its motor
        lag and gauge filter: a controller that rests on neither). Their misses are
        (θ2, payload, E, k), k = 1, 2, … the arm's place in ``also_arms``; their loops are under
        ``also``.

    Returns
    -------
    dict
        Per condition the stable count, least ζ of modes 1–2, slowest pole (all and nominal),
        and ``misses``: the grid points (θ2, payload, E) that miss a target; ``gains``: the
        controller's high-frequency gain and DC stiffness per joint; with ``spread``, ``spread``:
        its loops, least ζ and decay, and its own ``misses`` (θ2, payload, E, hub, armature).
    """
    out = _check_grid(spec, K, conditions, grid, targets, margin)
    if also_arms:
        out["also"] = []
        for k, other in enumerate(also_arms, 1):
            o = _check_grid(other, K, conditions, grid, targets, margin)
            out["also"].append({"arm": other.name, "conditions": o["conditions"]})
            out["misses"] += [(*m, float(k)) for m in o["misses"]]
    if spread:
        # apart from the grid's: the targets are the grid's, the spread's are the suite's
        out["spread"] = _check_spread(spec, K, spread_conditions, grid, targets, spread)
    out["gains"] = controller_gains(K, max(c.rate_hz for c in conditions))
    return out


def _check_grid(spec, K, conditions, grid, targets, margin):
    """One arm's grid under every loop condition: per condition its counts, and the misses."""
    nominal = (float(spec.initial_angles_rad[1]), spec.payload_mass_kg, 1.0)
    out = {"conditions": [], "misses": []}
    for c in conditions:
        rep = robustness_grid(spec, K, grid, rate_hz=c.rate_hz, continuous=False, delay_samples=c.delay_samples)
        summ = rep.summary("sampled")
        misses, nominal_decay = [], None
        for p in rep.points:
            a = p["sampled"]
            pt = (p["theta2_rad"], p["payload_kg"], p["e_factor"])
            is_nom = _key(pt) == _key(nominal)          # ±θ2: one plant, so both are nominal
            decay_target = (targets.nominal_decay_rate_1_s if is_nom else targets.decay_rate_1_s) / margin
            zeta_target = max(targets.zeta, targets.nominal_zeta if is_nom else 0.0) / margin
            zeta_ok = a.stable and min(a.zeta_flex[:2]) >= zeta_target
            if is_nom:
                nominal_decay = -a.max_pole_real
            if not (a.stable and zeta_ok and -a.max_pole_real >= decay_target):
                misses.append(pt)
        out["conditions"].append({**c.to_dict(), "stable": summ["stable"], "total": summ["total"],
                                  "min_zeta_flex12": summ["min_zeta_flex12"],
                                  "max_pole_real": summ["max_pole_real"], "nominal_decay_rate_1_s": nominal_decay,
                                  "misses": len(misses)})
        out["misses"] += [m for m in misses if all(_key(m) != _key(q) for q in out["misses"])]
    return out


def _check_spread(spec, K, conditions, grid, targets, spread):
    """The spread points (hub inertia × armature) × payload × E × θ2 of the grid, in the spread's
    loop conditions: stable, the spread ζ and decay targets (off-nominal arms)."""
    from flexsim.linear.loop_analysis import analyze_loop

    misses, worst_zeta, worst_decay, n = [], math.inf, math.inf, 0
    th = sorted({round(abs(a), 12) for a in grid.theta2_rad})
    for hub, arm in spread:
        for m in (min(grid.payload_kg), max(grid.payload_kg)):
            for e in (min(grid.e_factor), max(grid.e_factor)):
                variant = spec.variant(m, e, hub, arm)
                for a in th:
                    fem = arm_fem(variant, (grid.theta1_rad, a))
                    for c in conditions:
                        r = analyze_loop(variant, K, c.rate_hz, fem=fem, delay_samples=c.delay_samples)
                        n += 1
                        z = min(r.zeta_flex[:2]) if r.stable else -math.inf
                        worst_zeta, worst_decay = min(worst_zeta, z), min(worst_decay, -r.max_pole_real)
                        if not (r.stable and z >= targets.spread_zeta and
                                -r.max_pole_real >= targets.spread_decay_rate_1_s):
                            pt = (a, m, e, hub, arm)
                            if all(_key(pt) != _key(q) for q in misses):
                                misses.append(pt)
    return {"loops": n, "misses": misses, "min_zeta_flex12": worst_zeta, "min_decay_rate_1_s": worst_decay}


def with_margin(targets: RobustTargets, margin):
    """The targets a design aims at: every floor raised and every cap lowered by ``margin``, so
    that the grid points between the design set's land on the right side."""
    return dataclasses.replace(
        targets, decay_rate_1_s=targets.decay_rate_1_s * margin,
        nominal_decay_rate_1_s=targets.nominal_decay_rate_1_s * margin, zeta=targets.zeta * margin,
        hf_gain_nm_rad=targets.hf_gain_nm_rad / margin, dc_stiffness_nm_rad=targets.dc_stiffness_nm_rad * margin,
        spread_decay_rate_1_s=targets.spread_decay_rate_1_s * margin, spread_zeta=targets.spread_zeta * margin,
        nominal_zeta=targets.nominal_zeta * margin)


def hardest_conditions(conditions, chosen=None):
    """The loops a design set holds: ``chosen``, else all but those at the top rate without delay
    (a controller holding 1 kHz with a delay usually holds 1 kHz too; where a round's grid check
    finds it does not, :func:`~flexsim.design.robust_design.design_robust` adds that loop to the set)."""
    top = max(d.rate_hz for d in conditions)
    return tuple(chosen or [c for c in conditions if c.delay_samples or c.rate_hz < top] or conditions)
