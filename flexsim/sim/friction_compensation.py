"""Coulomb friction compensation at rest: what lets a soft, well-damped linear controller end a
move inside a tight band on joints with stiction.

A linear controller of DC stiffness k leaves a joint with Coulomb friction f stuck anywhere within
f / k of its target (on the rig, 2.3 / 1.8 mrad against a 0.17 mrad band), and no stiffness the
flexible modes allow closes that gap (``docs/rig.md``). Integral action closes it too slowly, and
winds up into overshoot (a stick-slip hunt) when it is fast. This compensator is the nonlinear
element a rig's servo adds beside its linear controller, acting only once the reference is at
rest, on the joint angle the encoder reads:

- outside a dead band δ about the target it adds f̂·sign(e) to the joint's torque, e = r − θ
  measured: the friction the joint will meet is cancelled, so the linear loop converges as it
  would without friction; inside the band it adds nothing, and the joint's own friction holds it;
- f̂ starts at the spec's Coulomb friction (``[actuators] coulomb_nm``, what the controller was
  designed for) and *adapts*: while the joint is stuck outside the band (its reading has not moved
  by more than ``resolution_rad`` for ``stuck_s``), f̂ ramps up at ``ramp_nm_s``, until it breaks
  the joint free (more friction than the spec says); each time the error leaves the band on the
  other side from where it last was — the compensator pushed the joint through the target (less
  friction than the spec says) — f̂ is multiplied by ``shrink``;
- while the reference moves it is off and reset (f̂ back to its start): the rigid feedforward's
  friction term and the linear loop carry the move.

On a frictionless joint f̂ shrinks at every overshoot and the linear loop's own equilibrium (inside
the band) is left; on a stuck joint the torque ramps until it breaks away, then holds. Its output
is part of the controller's: clipped at the torque limit and delayed with it. It is nonlinear, so
the linear analysis (grid, margins) and the linear twin do not include it — nor the Coulomb
friction it cancels, which lives only in MuJoCo; at rest inside the band it is zero, and the
linear certificates of the loop stand there.

:class:`FrictionCompensation` is the rule a controller file's record carries
(``friction_compensation``, written by ``flexsim shape --friction-compensation``);
:class:`FrictionStage` runs it for a batch of arms, one row each, inside the engine.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from flexsim.errors import SpecError

__all__ = ["FrictionCompensation", "FrictionStage", "DEFAULT_DEADBAND_RAD"]

#: The dead band's default (rad): half the evaluation's settling band of 0.01°.
DEFAULT_DEADBAND_RAD = 8.5e-5

_KEYS = ("coulomb_nm", "ramp_nm_s", "deadband_rad", "resolution_rad", "stuck_s", "shrink")


def _pair(name, value, low, what):
    values = list(value) if isinstance(value, (list, tuple)) else [value, value]
    if len(values) != 2:
        raise SpecError(f"friction_compensation {name} = {value!r}: one value per joint ([shoulder, elbow]) or one "
                        f"for both")
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < low:
            raise SpecError(f"friction_compensation {name} = {value!r}: {what}")
    return tuple(float(v) for v in values)


@dataclass(frozen=True)
class FrictionCompensation:
    """The compensator's rule (see the module's text); every field with its unit.

    Attributes
    ----------
    coulomb_nm : (float, float)
        The friction estimate f̂ each joint starts a rest with (N·m, joint side).
    ramp_nm_s : (float, float)
        How fast f̂ grows while the joint is stuck outside the dead band (N·m/s).
    deadband_rad : float
        Half-width of the band about the target inside which the compensator adds nothing (rad).
        It must exceed half the encoder's count step, or no reading lies inside it.
    resolution_rad : float
        The reading's step (rad): a reading that moves by more than half of it from where it came
        to rest has moved (the encoder's count step: any count; an unquantized reading: its noise).
    stuck_s : float
        How long a reading must be at rest to count as stuck (s).
    shrink : float
        The factor on f̂ each time the error leaves the band on the other side, in (0, 1].
    """

    coulomb_nm: tuple = (0.0, 0.0)
    ramp_nm_s: tuple = (0.0, 0.0)
    deadband_rad: float = DEFAULT_DEADBAND_RAD
    resolution_rad: float = 1e-5
    stuck_s: float = 0.01
    shrink: float = 0.5

    def __post_init__(self):
        object.__setattr__(self, "coulomb_nm", _pair("coulomb_nm", self.coulomb_nm, 0.0, "N·m >= 0 per joint"))
        object.__setattr__(self, "ramp_nm_s", _pair("ramp_nm_s", self.ramp_nm_s, 0.0, "N·m/s >= 0 per joint"))
        for name, low in (("deadband_rad", 0.0), ("resolution_rad", 0.0), ("stuck_s", 0.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= low:
                raise SpecError(f"friction_compensation {name} = {v!r}: a number > 0")
            object.__setattr__(self, name, float(v))
        if isinstance(self.shrink, bool) or not isinstance(self.shrink, (int, float)) or not 0 < self.shrink <= 1:
            raise SpecError(f"friction_compensation shrink = {self.shrink!r}: a factor in (0, 1]")
        object.__setattr__(self, "shrink", float(self.shrink))

    @classmethod
    def for_spec(cls, spec, ramp_time_s=0.1, deadband_rad=DEFAULT_DEADBAND_RAD, **overrides):
        """The rule for a controller designed on ``spec``: f̂ from its ``[actuators] coulomb_nm``,
        ramped by that much every ``ramp_time_s``; the reading's resolution its encoder count
        step (1e-5 rad without counts). A dead band no reading can fall into is refused."""
        act, sen = getattr(spec, "actuators", None), getattr(spec, "sensors", None)
        f0 = tuple(act.coulomb_nm) if act is not None else (0.0, 0.0)
        if not any(f0):
            raise SpecError(f"friction_compensation: the arm {getattr(spec, 'name', '?')!r} states no Coulomb friction "
                            f"([actuators] coulomb_nm); give the friction to start from (coulomb_nm = [f1, f2] N·m)")
        if not ramp_time_s > 0:
            raise SpecError(f"friction_compensation ramp time {ramp_time_s!r} s: a time > 0")
        q = [x for x in (sen.quantum_rad(act) if sen is not None and act is not None else ()) if x]
        resolution = max(q) if q else 1e-5
        if deadband_rad <= 0.5 * resolution:
            raise SpecError(f"friction_compensation deadband_rad = {deadband_rad:g} rad: no encoder reading of "
                            f"{resolution:.3g} rad steps need fall inside it; give more than half a step "
                            f"(> {0.5 * resolution:.3g} rad)")
        kw = dict(coulomb_nm=f0, ramp_nm_s=tuple(f / ramp_time_s for f in f0), deadband_rad=deadband_rad,
                  resolution_rad=resolution)
        return cls(**(kw | overrides))

    @classmethod
    def from_record(cls, record):
        """The record's ``friction_compensation`` block, or None."""
        block = (record or {}).get("friction_compensation")
        if not block:
            return None
        if not isinstance(block, dict):
            raise SpecError(f"controller record friction_compensation: {block!r} is not a table")
        unknown = set(block) - set(_KEYS) - {"designed"}
        if unknown:
            raise SpecError(f"controller record friction_compensation: unknown keys {sorted(unknown)}; allowed: "
                            f"{', '.join(_KEYS)}")
        return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in block.items() if k != "designed"})

    def to_dict(self):
        return {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self).items()} | {
            "designed": "Coulomb friction compensation at rest (flexsim.sim.friction_compensation): f̂·sign(e) outside "
                        "the dead band once the reference is at rest, f̂ from the spec's coulomb_nm, ramped while "
                        "the joint is stuck, shrunk when it overshoots"}


class FrictionStage:
    """The compensator for a batch of arms (rows; None for a row without one): :meth:`torque`
    once per sample gives what each row adds to its controller's torques."""

    def __init__(self, rules, sample_period_s):
        n = len(rules)
        on = np.array([r is not None for r in rules])
        rules_or_zero = [r if r is not None else FrictionCompensation() for r in rules]
        self.on = on[:, None]
        self.f0 = np.array([r.coulomb_nm for r in rules_or_zero])
        self.ramp = np.array([r.ramp_nm_s for r in rules_or_zero]) * sample_period_s
        self.band = np.array([r.deadband_rad for r in rules_or_zero])[:, None]
        self.resolution = np.array([r.resolution_rad for r in rules_or_zero])[:, None]
        self.stuck_n = np.array([max(1, int(round(r.stuck_s / sample_period_s))) for r in rules_or_zero])[:, None]
        self.shrink = np.array([r.shrink for r in rules_or_zero])[:, None]
        self.f = self.f0.copy()
        self.side = np.zeros((n, 2))
        self.anchor = np.full((n, 2), np.nan)
        self.still = np.zeros((n, 2), dtype=int)
        self.last_ref = np.full((n, 2), np.nan)
        self.log_torque, self.log_f = [], []

    def torque(self, rows, reference, reading, error):
        """What rows ``rows`` (a slice or index array) add at this sample, from the reference, the
        encoder reading and the error the controller sees (arrays (len(rows), 2))."""
        moving = np.any(reference != self.last_ref[rows], axis=1, keepdims=True)   # the first sample counts as moving
        self.last_ref[rows] = reference
        anchor = self.anchor[rows]
        moved = ~(np.abs(reading - anchor) <= 0.5 * self.resolution[rows])        # NaN anchor: moved
        self.anchor[rows] = np.where(moved, reading, anchor)
        still = np.where(moved, 0, self.still[rows] + 1)
        out = np.abs(error) > self.band[rows]
        side = np.sign(error)
        f, last_side = self.f[rows], self.side[rows]
        flipped = out & (last_side != 0) & (side != last_side)
        f = np.where(flipped, f * self.shrink[rows], f)
        f = f + np.where(out & (still >= self.stuck_n[rows]), self.ramp[rows], 0.0)
        new_side = np.where(out, side, last_side)
        f0 = self.f0[rows]
        f = np.where(moving, f0, f)
        new_side = np.where(moving, 0.0, new_side)
        tau = np.where(out & ~moving & self.on[rows], side * f, 0.0)
        self.f[rows], self.side[rows], self.still[rows] = f, new_side, np.where(moving, 0, still)
        return tau

    def record(self, k, tau_all):
        """Keep this sample's compensation torques (all rows) for the recordings."""
        self.log_torque.append(tau_all.copy())
        self.log_f.append(self.f.copy())

    def signals(self, j, n):
        """Row j's signals over its first n samples (name → (unit, values))."""
        if not self.on[j, 0] or not self.log_torque:
            return {}
        T, F = np.array(self.log_torque)[:n, j], np.array(self.log_f)[:n, j]
        return {"friction_compensation/torque1": ("N·m", T[:, 0]), "friction_compensation/torque2": ("N·m", T[:, 1]),
                "friction_compensation/estimate1": ("N·m", F[:, 0]), "friction_compensation/estimate2": ("N·m", F[:, 1])}
