"""One episode of the arm: a case's arm, reference, noise and disturbance, and the stepped state.

Shared by the single environment and the vector one; the physics of a sample is
:func:`flexsim.sim.lockstep.sample_step` (the engine's lean path), so an episode driven by a
controller is the engine's run of that case, bit for bit.
"""

from __future__ import annotations

import functools

import mujoco
import numpy as np

from flexsim.errors import SpecError

__all__ = ["Episode", "OBSERVATION", "REWARD_WEIGHTS", "reset_option", "reward_terms"]

#: The observation vector: name → unit.
OBSERVATION = {"theta1": "rad", "theta2": "rad", "theta1_dot": "rad/s", "theta2_dot": "rad/s", "v_tip": "m",
               "v_tip_dot": "m/s", "reference1": "rad", "reference2": "rad"}

#: Default reward weights: per rad² of tracking error, per m² of tip deflection, per (N·m)² of torque.
REWARD_WEIGHTS = {"tracking": 1e4, "vibration": 1e6, "effort": 1.0}


@functools.lru_cache(maxsize=64)
def _sampled_arm(arm, dt):
    return arm.for_sample_period(dt)


class Episode:
    """A case set up for stepping: ``k`` samples done of ``nsamples``."""

    def __init__(self, case, arm_spec_path, torque_budget_nm, fast=False):
        from flexsim.evaluation.cases import case_setting
        from flexsim.sim.mujoco_loop import loop_signals

        self.case = case
        spec, arm, reference, options = case_setting(case, arm_spec_path, fast)
        self.dt = 1.0 / options.rate_hz
        self.arm = arm = _sampled_arm(arm, self.dt)
        self.model = m = arm.model
        self.substeps, self.h = arm.substeps(self.dt), float(m.opt.timestep)
        _, self.reference, self.measured_reference, self.disturbance = loop_signals(reference, options)
        self.nsamples = len(self.reference)
        self.final_reference = reference(np.array([self.nsamples * self.dt]))[0]
        limit = options.torque_limit_nm
        self.limit = torque_budget_nm if limit is None else min(limit, torque_budget_nm)
        self.delay_samples = options.delay_samples
        self.i1, self.i2 = int(arm.shoulder), int(arm.elbow)
        self.dofs = tuple(int(m.jnt_dofadr[m.joint(j).id]) for j in ("shoulder", "elbow"))
        self.v_adr, self.L1, self.L2 = arm.v_tip_sensor, spec.link1.length_m, arm.link2_length_m
        self.data = d = mujoco.MjData(m)
        d.qpos[:] = arm.rest_qpos(reference.start_rad)
        mujoco.mj_forward(m, d)
        self.v_meas = self.v_prev = float(d.sensordata[self.v_adr])
        self.held = np.zeros(2)
        self.k, self.failed = 0, False
        self.torque = np.zeros(2)
        self.v_at_sample = self.v_meas
        self.last_obs = self.observation()

    def advance(self, torque, v_at_sample):
        """Book-keeping after one sample's physics."""
        self.k += 1
        self.torque, self.v_at_sample = torque, v_at_sample
        self.v_prev, self.v_meas = self.v_meas, float(self.data.sensordata[self.v_adr])
        self.last_obs = None

    def joints(self):
        """True joint angles and rates now, from the stepped ``MjData``."""
        d = self.data
        return (np.array([d.qpos[self.i1], d.qpos[self.i2]]),
                np.array([d.qvel[self.dofs[0]], d.qvel[self.dofs[1]]]))

    def reference_now(self):
        """The reference at sample ``k`` (held at the end after the last sample)."""
        return self.reference[self.k] if self.k < self.nsamples else self.final_reference

    def observation(self, theta=None, rates=None):
        """The observation at sample ``k`` (:data:`OBSERVATION`), from the true joint angles and
        rates (default: this episode's ``MjData``; the vector environment passes its own state)."""
        if theta is None:
            theta, rates = self.joints()
        k = self.k
        noise = self.reference[k] - self.measured_reference[k] if k < self.nsamples else 0.0
        return np.array([*(theta + noise), rates[0], rates[1], self.v_meas, (self.v_meas - self.v_prev) / self.dt,
                         *self.reference_now()])

    def info(self):
        return {"case_id": self.case.case_id, "family": self.case.family, "time_s": self.k * self.dt,
                "sample_period_s": self.dt, "torque_nm": np.array(self.torque), "v_tip_m": self.v_at_sample}


def reward_terms(ep, theta, torque, weights):
    """The reward's terms after a step: tracking error at the new sample (true angles ``theta``),
    tip deflection, the torque applied; each −dt·weight·square."""
    r = ep.reference_now()
    e1, e2 = r[0] - theta[0], r[1] - theta[1]
    return {"tracking": -ep.dt * weights["tracking"] * float(e1 * e1 + e2 * e2),
            "vibration": -ep.dt * weights["vibration"] * ep.v_meas * ep.v_meas,
            "effort": -ep.dt * weights["effort"] * float(torque[0] ** 2 + torque[1] ** 2)}


def reset_option(options, name):
    """The one option ``reset(options=...)`` takes, or None; any other key is a :class:`SpecError`."""
    others = sorted(set(options or {}) - {name})
    if others:
        raise SpecError(f"reset options {others!r}: the only option is {name!r}")
    return (options or {}).get(name)
