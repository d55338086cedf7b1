"""The closed-loop engine's plain values: what one arm's loop needs (:class:`LoopInputs`), what it
stored (:class:`LoopTrace`), and the measurements a control law reads — shared by the lean path
(:mod:`flexsim.sim.lockstep`) and the batch (:mod:`flexsim.sim._lockstep_batch`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from flexsim.linear.control_laws import ControlLaw
from flexsim.model.mujoco_arm import MujocoArm

__all__ = ["LoopInputs", "LoopTrace", "measurements"]


@dataclass(frozen=True)
class LoopInputs:
    """Everything one arm's loop needs, prepared by :func:`flexsim.sim.mujoco_loop.prepare_run`.

    ``arm`` has a timestep dividing the sample period (``substeps`` physics steps per sample);
    ``controller`` is the run's own :class:`~flexsim.linear.control_laws.ControlLaw`, reset (a
    :class:`~flexsim.linear.control_laws.LinearLaw` is batched with one einsum per distinct controller);
    ``measured_reference`` is r − noise at every sample (N, 2) so the error is
    measured_reference − θ; ``reference`` r itself (what a general law reads); ``disturbance`` the
    external joint torques (N, 2) or None; ``torque_limit_nm`` None, one limit or one per joint;
    ``rig`` the rig's sensors between the arm and the controller
    (:class:`flexsim.model.sensing.RigSensors`; None: the joints and v_tip as they are);
    ``delay_samples`` 0 or 1 (a torque computed at sample k
    is applied from sample k + delay; zero before the first one arrives); ``feedforward`` motor
    torques (N, 2) planned ahead, added to the feedback's at the sample they are meant for (after
    its delay), the sum clipped at the torque limit.
    """

    arm: MujocoArm
    substeps: int
    controller: ControlLaw
    measured_reference: np.ndarray
    start_qpos: np.ndarray
    reference: np.ndarray | None = None
    disturbance: np.ndarray | None = None
    torque_limit_nm: float | None = None
    delay_samples: int = 0
    shape_every: int = 10**9
    feedforward: np.ndarray | None = None
    law_template: object = None            # the law object the run was given (a batched law's batch key)
    rig: object = None                     # the rig's sensors (flexsim.model.sensing.RigSensors), None: ideal
    #: the controller's Coulomb friction compensation at rest
    #: (:class:`flexsim.sim.friction_compensation.FrictionCompensation`), None: none
    friction_compensation: object = None

    @property
    def nsamples(self):
        return len(self.measured_reference)

    @property
    def measures_v_tip(self):
        return bool(self.controller.reads_v_tip)

    @property
    def sample_period_s(self):
        return self.substeps * self.arm.timestep_s


@dataclass
class LoopTrace:
    """What the loop stored for one arm: ``nsamples`` samples (fewer if it diverged at
    ``failed_at``); ``shape_qpos`` holds qpos at samples 0, shape_every, 2·shape_every, …;
    ``signals`` the law's own (:meth:`~flexsim.linear.control_laws.ControlLaw.signals`)."""

    theta: np.ndarray
    v_tip: np.ndarray
    torque: np.ndarray
    shape_qpos: np.ndarray
    failed_at: int | None
    signals: dict = field(default_factory=dict)
    #: why it stopped at ``failed_at``: "torque" (the controller's torque was NaN or inf), or ""
    #: (the divergence rule, :func:`flexsim.model.mujoco_arm.diverged`)
    reason: str = ""

    @property
    def nsamples(self):
        return len(self.theta)


def measurements(t_s, theta_rad, measured_reference, reference, v_tip_m):
    """The dict a :class:`~flexsim.linear.control_laws.ControlLaw` reads (:data:`~flexsim.linear.control_laws.MEASUREMENTS`):
    the error exactly as the linear path forms it (measured reference − θ); the angles as the
    encoders read them (θ + noise, the noise being reference − measured reference)."""
    error = measured_reference - theta_rad
    return {"t_s": t_s, "theta_rad": theta_rad + (reference - measured_reference), "reference_rad": reference,
            "error_rad": error, "v_tip_m": float(v_tip_m)}


def _law_signals(law, kept):
    return {name: (unit, np.asarray(values)[:kept]) for name, (unit, values) in law.signals().items()}
