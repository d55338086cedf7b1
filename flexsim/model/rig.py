"""What a lab rig measures and what drives its joints: the ``[sensors]`` and ``[actuators]``
sections of an arm spec.

Both are part of the arm: the FEM plant (:func:`flexsim.model.fem.arm_fem`), the MJCF model
(:func:`flexsim.model.mjcf.build_mjcf`), the closed-loop engine and the loop analysis read them from the
spec, so a controller is designed, analysed and run against one definition. The defaults are the
ideal rig (exact encoders, torque sources, frictionless joints): a spec without these sections
gives the same numbers as before they existed, bit for bit.

Where each effect lives (linear plant / MuJoCo):

- encoder quantization and noise, strain-gauge noise and offset — the engine only (nonlinear and
  random); the loop analysis reports the torque they cause (RMS per joint,
  :func:`flexsim.linear.loop_analysis.noise_torque_rms`);
- the strain gauges' anti-alias filter and the motors' current-loop lag — first-order states in
  both (the FEM plant gains them as states; MuJoCo integrates the lag as the actuators'
  ``filterexact`` dynamics and the engine filters the strain over every physics substep);
- the sensor delay — whole samples in both (the loop analysis adds it to the computation delay);
- viscous friction and the back-EMF of voltage drive — joint damping in both;
- Coulomb friction — MuJoCo only (the joints' ``frictionloss``: a true stiction constraint that
  holds the joint at rest up to the breakaway torque, where a smooth tanh law would creep);
- gear backlash — MuJoCo only: the motor's rotor becomes a body of its own on the joint axis
  (its reflected inertia, the friction, the actuator and the encoder move to it) coupled to the
  link by a fixed tendon q_link − q_rotor limited to ±backlash/2 — a stiff one-sided constraint,
  no spring: inside the play the link turns freely, at its ends the gear drives it. The linear
  plant is the arm without play (the rotor rigidly on the joint).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from flexsim.errors import SpecError

__all__ = ["SensorSpec", "ActuatorSpec", "sensors_from_dict", "actuators_from_dict", "SENSOR_KEYS", "ACTUATOR_KEYS",
           "DRIVES"]

#: How a joint is driven: an ideal torque source; a current-loop amplifier (torque = the command
#: after a first-order lag of the loop's bandwidth); a voltage amplifier (torque = the command
#: minus the back-EMF's damping (N·kt)²/R·θ̇, the command being the stall torque V·N·kt/R).
DRIVES = ("torque", "current", "voltage")


def _pair(where, value, *, low=0.0, high=math.inf, integer=False, what="a number"):
    """A value per joint: a list of two, or one value for both."""
    values = list(value) if isinstance(value, (list, tuple)) else [value, value]
    if len(values) != 2:
        raise SpecError(f"{where} = {value!r}: one value per joint ([shoulder, elbow]) or one for both")
    out = []
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) or v == math.inf):
            raise SpecError(f"{where} = {value!r}: expected {what} per joint")
        if integer and v != int(v):
            raise SpecError(f"{where} = {value!r}: whole numbers")
        if not low <= v <= high:
            raise SpecError(f"{where} = {value!r}: each must lie in [{low:g}, {high:g}]")
        out.append(float(v))
    return tuple(out)


def _as_dict(spec):
    """A section's TOML table: every field, tuples as lists."""
    return {f.name: (list(v) if isinstance(v, tuple) else v) for f in fields(spec) for v in [getattr(spec, f.name)]}


@dataclass(frozen=True)
class SensorSpec:
    """What the controller reads (``[sensors]``); every field with its unit, 0 for ideal.

    Attributes
    ----------
    encoder_counts_per_rev : (float, float)
        Counts per revolution of each encoder (after quadrature decoding), 0: no quantization.
        With a gear ratio in ``[actuators]`` the encoder sits on the motor shaft: a joint revolution
        is ``counts × gear_ratio`` counts.
    encoder_noise_rad : float
        Standard deviation of each joint angle reading (rad), on top of a run's own noise.
    strain_noise : float
        Standard deviation of each strain-gauge reading (strain, 1; 1e-6 is 1 µε).
    strain_offset : (float, float)
        Offset of each link's gauge bridge (strain, 1).
    strain_gain : (float, float)
        Each gauge's gain over its nominal one (1): its gauge factor and amplifier as they are, not
        as the data sheet says — a reading is gain × strain + offset.
    strain_filter_hz : float
        Corner of the gauges' first-order anti-alias filter (Hz), 0: none.
    accelerometers : (bool, bool)
        Whether link 1's and link 2's tip carry an accelerometer: it reads the tip's lateral
        acceleration (m/s², along the link's normal in the plane of motion), the controller
        channels ``accel_tip1``, ``accel_tip2``.
    accelerometer_noise_m_s2 : float
        Standard deviation of each accelerometer reading (m/s²).
    accelerometer_bias_m_s2 : (float, float)
        Each accelerometer's bias (m/s²).
    accelerometer_filter_hz : float
        Corner of the accelerometers' first-order anti-alias filter (Hz), 0: none (then the
        motors need a current loop: an acceleration read straight from an ideal torque has a
        direct feedthrough the linear loop does not carry).
    delay_samples : int
        Every sensor's reading reaches the controller this many samples late.
    seed_offset : int
        Added to a run's seed for the gauge noise (so encoder and gauge noise are independent).
    """

    encoder_counts_per_rev: tuple = (0.0, 0.0)
    encoder_noise_rad: float = 0.0
    strain_noise: float = 0.0
    strain_offset: tuple = (0.0, 0.0)
    strain_gain: tuple = (1.0, 1.0)
    strain_filter_hz: float = 0.0
    delay_samples: int = 0
    seed_offset: int = 7919
    accelerometers: tuple = (False, False)
    accelerometer_noise_m_s2: float = 0.0
    accelerometer_bias_m_s2: tuple = (0.0, 0.0)
    accelerometer_filter_hz: float = 0.0

    @property
    def ideal(self) -> bool:
        return self == SensorSpec()

    @property
    def strain_filter_s(self) -> float:
        """Time constant of the anti-alias filter (s), 0 without one."""
        return 1.0 / (2 * math.pi * self.strain_filter_hz) if self.strain_filter_hz else 0.0

    @property
    def accelerometer_filter_s(self) -> float:
        """Time constant of the accelerometers' anti-alias filter (s), 0 without one."""
        return 1.0 / (2 * math.pi * self.accelerometer_filter_hz) if self.accelerometer_filter_hz else 0.0

    def counts_per_joint_rev(self, actuators: "ActuatorSpec") -> tuple:
        """Counts per joint revolution (0: no quantization), through the gear where one is given."""
        return tuple(c * g for c, g in zip(self.encoder_counts_per_rev, actuators.gear_ratio))

    def quantum_rad(self, actuators: "ActuatorSpec") -> tuple:
        """The encoder step of each joint (rad), 0 without quantization."""
        return tuple(2 * math.pi / c if c else 0.0 for c in self.counts_per_joint_rev(actuators))

    def to_dict(self):
        return _as_dict(self)


@dataclass(frozen=True)
class ActuatorSpec:
    """What drives the joints (``[actuators]``); per joint [shoulder, elbow].

    Attributes
    ----------
    drive : {"torque", "current", "voltage"}
        See :data:`DRIVES`.
    gear_ratio : (float, float)
        Motor revolutions per joint revolution (1: direct drive).
    torque_constant_nm_a : (float, float)
        Motor torque constant (N·m/A), 0: not given (no current limit from it).
    current_limit_a : (float, float)
        The amplifier's current limit (A); the joint torque is limited to ``gear · kt · limit``.
    current_loop_hz : (float, float)
        ``current`` drive: the current loop's bandwidth (Hz); the joint torque lags the command
        with the time constant 1/(2π·bandwidth).
    resistance_ohm : (float, float)
        ``voltage`` drive: the armature resistance (Ω): back-EMF damping (gear·kt)²/R.
    viscous_nms_rad : (float, float)
        Viscous joint friction (N·m·s/rad).
    coulomb_nm : (float, float)
        Coulomb joint friction (N·m): MuJoCo only (the linear plant cannot carry it).
    backlash_rad : (float, float)
        The gear train's total play at the joint (rad; 0: none): with the motor held, the link
        turns this far between the flanks. MuJoCo only; the encoder then reads the motor side,
        ``shoulder_armature_kg_m2`` / ``elbow_armature_kg_m2`` is the rotor's inertia and must be
        > 0 (module notes).
    """

    drive: str = "torque"
    gear_ratio: tuple = (1.0, 1.0)
    torque_constant_nm_a: tuple = (0.0, 0.0)
    current_limit_a: tuple = (math.inf, math.inf)
    current_loop_hz: tuple = (math.inf, math.inf)
    resistance_ohm: tuple = (0.0, 0.0)
    viscous_nms_rad: tuple = (0.0, 0.0)
    coulomb_nm: tuple = (0.0, 0.0)
    backlash_rad: tuple = (0.0, 0.0)

    @property
    def ideal(self) -> bool:
        return self == ActuatorSpec()

    @property
    def has_backlash(self) -> bool:
        return any(b > 0 for b in self.backlash_rad)

    @property
    def lag_s(self) -> tuple:
        """Torque lag time constant per joint (s), 0: none (torque and voltage drive have none)."""
        if self.drive != "current":
            return (0.0, 0.0)
        return tuple(0.0 if math.isinf(f) else 1.0 / (2 * math.pi * f) for f in self.current_loop_hz)

    @property
    def back_emf_nms_rad(self) -> tuple:
        """Voltage drive: the back-EMF's damping (gear·kt)²/R per joint (N·m·s/rad)."""
        if self.drive != "voltage":
            return (0.0, 0.0)
        return tuple((g * k) ** 2 / r for g, k, r in zip(self.gear_ratio, self.torque_constant_nm_a,
                                                           self.resistance_ohm))

    @property
    def joint_damping_nms_rad(self) -> tuple:
        """What the joints' linear damping is: viscous friction plus back-EMF."""
        return tuple(v + b for v, b in zip(self.viscous_nms_rad, self.back_emf_nms_rad))

    @property
    def torque_limit_nm(self) -> tuple | None:
        """The joint torque each amplifier can give (N·m), or None if unlimited."""
        limits = tuple(g * k * i if k else math.inf for g, k, i in zip(self.gear_ratio, self.torque_constant_nm_a,
                                                                       self.current_limit_a))
        return None if all(math.isinf(x) for x in limits) else limits

    def to_dict(self):
        return _as_dict(self)


SENSOR_KEYS = tuple(f.name for f in fields(SensorSpec))
ACTUATOR_KEYS = tuple(f.name for f in fields(ActuatorSpec))


def sensors_from_dict(body: dict, where="") -> SensorSpec:
    """The ``[sensors]`` table, validated (names the key, the value and the range)."""
    kw = {}
    w = f"{where}sensors."
    if "encoder_counts_per_rev" in body:
        kw["encoder_counts_per_rev"] = _pair(w + "encoder_counts_per_rev", body["encoder_counts_per_rev"],
                                             high=1e9, integer=True, what="a whole number of counts (0: exact)")
    for key, high, what in (("encoder_noise_rad", 0.1, "radians"), ("strain_noise", 0.01, "a strain (1; 1e-6 is 1 µε)"),
                            ("strain_filter_hz", 1e6, "hertz (0: no filter)"),
                            ("accelerometer_noise_m_s2", 100.0, "m/s²"),
                            ("accelerometer_filter_hz", 1e6, "hertz (0: no filter)")):
        if key in body:
            v = body[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not 0 <= v <= high:
                raise SpecError(f"{w}{key} = {v!r}: one number in [0, {high:g}], {what}")
            kw[key] = float(v)
    if "strain_gain" in body:
        kw["strain_gain"] = _pair(w + "strain_gain", body["strain_gain"], low=0.5, high=2.0,
                                  what="a gain over the gauge's nominal one (1)")
    if "strain_offset" in body:
        kw["strain_offset"] = _pair(w + "strain_offset", body["strain_offset"], low=-0.01, high=0.01,
                                    what="a strain (1; 1e-6 is 1 µε)")
    if "accelerometer_bias_m_s2" in body:
        kw["accelerometer_bias_m_s2"] = _pair(w + "accelerometer_bias_m_s2", body["accelerometer_bias_m_s2"],
                                              low=-100.0, high=100.0, what="m/s²")
    if "accelerometers" in body:
        v = body["accelerometers"]
        if not (isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(b, bool) for b in v)):
            raise SpecError(f"{w}accelerometers = {v!r}: whether each link's tip carries one, [false, true] "
                            f"(shoulder link, elbow link)")
        kw["accelerometers"] = tuple(v)
    for key in ("delay_samples", "seed_offset"):
        if key in body:
            v = body[key]
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= (10 if key == "delay_samples" else 2**31):
                raise SpecError(f"{w}{key} = {v!r}: a whole number" +
                                (" of samples, 0 … 10" if key == "delay_samples" else " >= 0"))
            kw[key] = v
    return SensorSpec(**kw)


def actuators_from_dict(body: dict, where="") -> ActuatorSpec:
    """The ``[actuators]`` table, validated."""
    w = f"{where}actuators."
    kw = {}
    if "drive" in body:
        if body["drive"] not in DRIVES:
            raise SpecError(f"{w}drive = {body['drive']!r}: one of {', '.join(DRIVES)}")
        kw["drive"] = body["drive"]
    ranges = {"gear_ratio": (1.0, 1e4, "a ratio >= 1 (motor turns per joint turn)"),
              "torque_constant_nm_a": (0.0, 100.0, "N·m/A (0.0071 is 7.1 mN·m/A)"),
              "current_limit_a": (0.0, math.inf, "amperes (inf: none)"),
              "current_loop_hz": (1.0, math.inf, "hertz (inf: no lag)"),
              "resistance_ohm": (0.0, 1e4, "ohms"),
              "viscous_nms_rad": (0.0, 10.0, "N·m·s/rad"),
              "coulomb_nm": (0.0, 100.0, "N·m"),
              "backlash_rad": (0.0, 0.1, "radians of play at the joint (0.0052 is 0.3°)")}
    for key, (low, high, what) in ranges.items():
        if key in body:
            kw[key] = _pair(w + key, body[key], low=low, high=high, what=what)
    spec = ActuatorSpec(**kw)
    if spec.drive == "voltage" and not all(r > 0 and k > 0 for r, k in zip(spec.resistance_ohm,
                                                                          spec.torque_constant_nm_a)):
        raise SpecError(f"{w}drive = 'voltage' needs resistance_ohm and torque_constant_nm_a > 0 for both joints "
                        f"(the back-EMF damping is (gear·kt)²/R)")
    if any(i < math.inf for i in spec.current_limit_a) and not all(spec.torque_constant_nm_a):
        raise SpecError(f"{w}current_limit_a = {list(spec.current_limit_a)!r} needs torque_constant_nm_a > 0 for "
                        f"both joints (the joint torque limit is gear · kt · current limit)")
    return spec
