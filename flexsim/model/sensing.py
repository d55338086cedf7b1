"""The rig's sensors in the closed-loop engine: what the controller reads of the MuJoCo arm.

:class:`RigSensors` is prepared once per run (:func:`rig_sensors`) from the spec's ``[sensors]``
and ``[actuators]`` (:mod:`flexsim.model.rig`) and the arm's chain; :class:`SensorStage` applies it to a
lock-step batch, sample by sample, vectorized over the arms:

- encoders: the joint angle plus its noise (the run's and the spec's), rounded to the count
  (``round(θ/q)·q``, q = 2π / (counts · gear ratio));
- strain gauges: the bending strain at each link's root, (h/2)·κ(0), read from the chain — the
  hinge at the middle of segment i carries the moment k·φᵢ = EI·φᵢ/ℓ, so κᵢ = φᵢ/ℓ at
  xᵢ = (i − ½)ℓ, and the root value is extrapolated linearly from the first two hinges,
  κ(0) = 1.5 κ₁ − 0.5 κ₂ (exact for the linear moment of a tip load) —, through the
  first-order anti-alias filter integrated over every physics substep, plus offset and noise;
- tip accelerometers (where ``[sensors] accelerometers`` puts them): MuJoCo's accelerometer at the
  link's tip site, its lateral (y) axis, through its own first-order anti-alias filter integrated
  over every physics substep, plus bias and noise;
- a sensor delay: the controller reads the sensors' values of ``delay_samples`` samples ago (the
  values at rest before the first ones arrive).

An ideal rig whose controller reads only the joints and v_tip has no stage: the engine's own
arithmetic, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["RigSensors", "rig_sensors", "SensorStage", "root_strain_weights"]


def root_strain_weights(link, segments):
    """(w₁, w₂): the root strain of a chain link is w₁ φ₁ + w₂ φ₂ of its first two hinge angles."""
    le = link.length_m / segments
    c = 0.5 * link.thickness_m / le
    return 1.5 * c, -0.5 * c


@dataclass(frozen=True)
class RigSensors:
    """One run's sensors (see the module notes).

    Attributes
    ----------
    quantum_rad : ndarray (2,)
        Encoder step per joint (0: exact).
    strain_qpos : ndarray (2, 2) of int
        qpos addresses of the first two hinges of each link.
    strain_weights : ndarray (2, 2)
        Their weights (:func:`root_strain_weights`).
    strain_offset : ndarray (2,)
    strain_gain : ndarray (2,) or None
        Each gauge's gain (None: 1, the nominal).
    strain_noise : ndarray (N, 2) or None
        The gauges' noise at every sample.
    filter_alpha : float
        Per physics substep, the filter's step 1 − exp(−h/T) (0: no filter).
    delay_samples : int
    accel_adr : ndarray (2,) of int
        The sensordata address of each link's accelerometer's lateral axis (−1: none).
    accel_bias : ndarray (2,)
    accel_noise : ndarray (N, 2) or None
    accel_alpha : float
        The accelerometers' filter step per substep, as ``filter_alpha``.
    encoder_qpos : ndarray (2,) of int or None
        Where a gear has play, the qpos addresses the encoders read (the rotors'); None: the joints.
    """

    quantum_rad: np.ndarray
    strain_qpos: np.ndarray
    strain_weights: np.ndarray
    strain_offset: np.ndarray
    strain_noise: np.ndarray | None
    filter_alpha: float
    delay_samples: int
    accel_adr: np.ndarray = None
    accel_bias: np.ndarray = None
    accel_noise: np.ndarray | None = None
    accel_alpha: float = 0.0
    encoder_qpos: np.ndarray | None = None
    strain_gain: np.ndarray | None = None

    def strain(self, qpos):
        """Root strain of both links for qpos rows (..., nq) → (..., 2)."""
        return (qpos[..., self.strain_qpos] * self.strain_weights).sum(axis=-1)


def rig_sensors(spec, arm, nsamples, seed, timestep_s, channels):
    """The run's :class:`RigSensors`, or None where the engine needs none (an ideal rig read
    through the joints and v_tip only)."""
    sensors = spec.sensors
    reads_gauges = any(c.startswith(("strain", "accel")) for c in channels)
    backlash = any(r is not None for r in arm.rotor_qpos)
    if sensors.ideal and not reads_gauges and not backlash:
        return None
    m = arm.model
    n = arm.segments
    qpos = np.array([[int(m.jnt_qposadr[m.joint(f"link{k}_h{i}").id]) for i in (1, 2)] for k in (1, 2)])
    weights = np.array([root_strain_weights(link, n) for link in spec.links])
    noise = None
    if sensors.strain_noise:
        rng = np.random.default_rng(seed + sensors.seed_offset)
        noise = rng.normal(0.0, sensors.strain_noise, (nsamples, 2))
    tf = sensors.strain_filter_s
    adr = np.full(2, -1)
    for k in (1, 2):
        if f"accel_tip{k}" in channels:
            if not sensors.accelerometers[k - 1]:
                from flexsim.errors import SpecError

                raise SpecError(f"the controller reads accel_tip{k}, and the arm {spec.name!r} has no accelerometer on "
                                f"link {k}'s tip: set [sensors] accelerometers")
            adr[k - 1] = int(m.sensor_adr[m.sensor(f"accel_tip{k}").id]) + 1         # the site frame's y axis
    accel_noise = None
    if sensors.accelerometer_noise_m_s2 and (adr >= 0).any():
        rng = np.random.default_rng(seed + sensors.seed_offset + 2)
        accel_noise = rng.normal(0.0, sensors.accelerometer_noise_m_s2, (nsamples, 2))
    ta = sensors.accelerometer_filter_s
    return RigSensors(np.asarray(sensors.quantum_rad(spec.actuators), float), qpos, weights,
                      np.asarray(sensors.strain_offset, float), noise,
                      0.0 if not tf else -math.expm1(-timestep_s / tf), int(sensors.delay_samples),
                      adr, np.asarray(sensors.accelerometer_bias_m_s2, float), accel_noise,
                      0.0 if not ta else -math.expm1(-timestep_s / ta),
                      np.asarray(arm.encoder_qpos, int) if backlash else None,
                      None if sensors.strain_gain == (1.0, 1.0) else np.asarray(sensors.strain_gain, float))


class SensorStage:
    """The sensors of a lock-step batch (every run has its :class:`RigSensors`)."""

    def __init__(self, rigs, q_off, start_states, substeps=1, start_sensordata=None):
        self.rigs = rigs
        self.q_off = q_off
        self.quantum = np.array([r.quantum_rad for r in rigs])
        self.quantized = bool((self.quantum > 0).any())
        self.offset = np.array([r.strain_offset for r in rigs])
        gains = [r.strain_gain for r in rigs]
        self.gain_strain = (None if all(g is None for g in gains) else
                            np.array([np.ones(2) if g is None else g for g in gains]))
        self.alpha = np.array([r.filter_alpha for r in rigs])[:, None]
        self.filtered = bool((self.alpha > 0).any())
        # the filter over one sample in closed form: y ← (1 − a)^S y + Σᵢ a (1 − a)^(S−1−i) sᵢ
        keep = 1.0 - self.alpha
        self.carry = keep ** substeps                                          # (nb, 1)
        self.gain = self.alpha * keep ** np.arange(substeps - 1, -1, -1)[None, :]   # (nb, S)
        self.delay = np.array([r.delay_samples for r in rigs])
        self.dmax = int(self.delay.max())
        # one batch, one chain layout: the hinges' addresses are shared, the weights per arm
        self.index = q_off + rigs[0].strain_qpos
        self.encoder_index = None if rigs[0].encoder_qpos is None else q_off + rigs[0].encoder_qpos
        self.weights = np.array([r.strain_weights for r in rigs])
        self.state = self._strain(start_states)          # the filters' outputs, at rest
        self.history = None
        n = max((len(r.strain_noise) for r in rigs if r.strain_noise is not None), default=0)
        self.noise = np.zeros((len(rigs), n, 2))           # every arm's gauge noise, zeros past its end
        for j, r in enumerate(rigs):
            if r.strain_noise is not None:
                self.noise[j, :len(r.strain_noise)] = r.strain_noise
        # the tip accelerometers (one sensordata layout per batch, like the hinges)
        adr = [r.accel_adr if r.accel_adr is not None else np.full(2, -1) for r in rigs]
        self.accel_adr = np.asarray(adr[0])
        self.accel = bool((self.accel_adr >= 0).any())
        if self.accel:
            self.accel_cols = np.nonzero(self.accel_adr >= 0)[0]
            self.accel_bias = np.array([r.accel_bias for r in rigs])
            a = np.array([r.accel_alpha for r in rigs])[:, None]
            self.accel_alpha, keep_a = a, 1.0 - a
            self.accel_carry = keep_a ** substeps
            self.accel_gain = a * keep_a ** np.arange(substeps - 1, -1, -1)[None, :]
            self.accel_now = np.zeros((len(rigs), 2))       # the last substep's reading
            if start_sensordata is not None:
                self.accel_now[:, self.accel_cols] = start_sensordata[:, self.accel_adr[self.accel_cols]]
            self.accel_state = self.accel_now.copy()         # the filters' outputs, at rest
            na = max((len(r.accel_noise) for r in rigs if r.accel_noise is not None), default=0)
            self.accel_noise = np.zeros((len(rigs), na, 2))
            for j, r in enumerate(rigs):
                if r.accel_noise is not None:
                    self.accel_noise[j, :len(r.accel_noise)] = r.accel_noise

    def _strain(self, states, rows=slice(None)):
        """Root strain of both links (rows, 2) from full states (rows, nstate)."""
        return (states[:, self.index] * self.weights[rows]).sum(axis=-1)

    def read(self, k, theta, reference, measured_reference, X, v_meas):
        """What the controllers read at sample k: (encoder angles (nb, 2), channels (nb, 3 or 5): v_tip,
        strain_root1, strain_root2[, accel_tip1, accel_tip2])."""
        if self.encoder_index is not None:             # a gear with play: the encoders are on the rotors
            theta = X[:, self.encoder_index]
        angles = theta + (reference - measured_reference)               # the encoder noise
        if self.quantized:
            q = self.quantum
            angles = np.where(q > 0, np.round(angles / np.where(q > 0, q, 1.0)) * q, angles)
        strain = self._strain(X)
        if self.filtered:                              # arms with a filter read its output, the others the strain
            strain = np.where(self.alpha > 0, self.state, strain)
        if self.gain_strain is not None:
            strain = self.gain_strain * strain
        strain = strain + self.offset
        if k < self.noise.shape[1]:
            strain = strain + self.noise[:, k]
        if self.accel:
            accel = np.where(self.accel_alpha > 0, self.accel_state, self.accel_now) + self.accel_bias
            if k < self.accel_noise.shape[1]:
                accel = accel + self.accel_noise[:, k]
            values = np.column_stack([angles, v_meas, strain, accel])
        else:
            values = np.column_stack([angles, v_meas, strain])
        if not self.dmax:
            return values[:, :2], values[:, 2:]
        if self.history is None:                       # before the first readings arrive: the ones at rest
            self.history = np.repeat(values[None], self.dmax + 1, axis=0)
        self.history = np.roll(self.history, 1, axis=0)
        self.history[0] = values
        out = self.history[self.delay, np.arange(len(self.rigs))]
        return out[:, :2], out[:, 2:]

    def substeps(self, states, rows, sensordata=None):
        """The filters over one sample's substeps: ``states`` (len(rows), substeps, nstate), and
        ``sensordata`` (len(rows), substeps, nsensordata) for the accelerometers."""
        if self.accel:
            cols = self.accel_cols                     # only the links that carry one
            acc = sensordata[:, :, self.accel_adr[cols]]                                   # (rows, S, m)
            now, state = self.accel_now[rows], self.accel_state[rows]
            now[:, cols] = acc[:, -1]
            state[:, cols] = self.accel_carry[rows] * state[:, cols] + np.einsum("rs,rsk->rk", self.accel_gain[rows], acc)
            self.accel_now[rows], self.accel_state[rows] = now, state
        if not self.filtered:
            return
        strain = (states[:, :, self.index] * self.weights[rows][:, None]).sum(axis=-1)       # (rows, S, 2)
        self.state[rows] = self.carry[rows] * self.state[rows] + np.einsum("rs,rsk->rk", self.gain[rows], strain)
