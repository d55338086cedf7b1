"""The closed-loop engine: N arms advanced together, sample by sample (lock-step).

At every sample each arm's sampled controller is updated — one ``numpy.einsum`` per distinct
controller for all the arms that use it — and one ``mujoco.rollout`` call then holds the torques
over the physics substeps of every arm, in C (over threads if asked). ``einsum`` computes each
row on its own, and a rollout steps each arm exactly as ``mj_step`` would, so an arm's numbers do
not depend on which other arms share its batch: a case run alone, in a batch of 64, in another
process or on a Dask worker gives the same bits (tested). A group of one arm takes a lean path
(:func:`_run_one`: the same einsum, ``mj_step`` instead of a rollout, no batch bookkeeping).

This module knows MuJoCo and arrays only. :mod:`flexsim.mujoco_loop` prepares the runs (references,
noise, discretized controllers), and turns the traces into results (linear twin, metrics, shapes).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from .control_laws import ControlLaw, LinearLaw
from .mujoco_arm import MujocoArm, diverged

__all__ = ["LoopInputs", "LoopTrace", "run_lockstep", "size_signature", "sample_step", "measurements"]



@dataclass(frozen=True)
class LoopInputs:
    """Everything one arm's loop needs, prepared by :func:`flexsim.mujoco_loop.prepare_run`.

    ``arm`` has a timestep dividing the sample period (``substeps`` physics steps per sample);
    ``controller`` is the run's own :class:`~flexsim.control_laws.ControlLaw`, reset (a
    :class:`~flexsim.control_laws.LinearLaw` is batched with one einsum per distinct controller);
    ``measured_reference`` is r − noise at every sample (N, 2) so the error is
    measured_reference − θ; ``reference`` r itself (what a general law reads); ``disturbance`` the
    external joint torques (N, 2) or None; ``torque_limit_nm`` None, one limit or one per joint;
    ``rig`` the rig's sensors between the arm and the controller
    (:class:`flexsim.sensing.RigSensors`; None: the joints and v_tip as they are);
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
    rig: object = None                     # the rig's sensors (flexsim.sensing.RigSensors), None: ideal
    #: the controller's Coulomb friction compensation at rest
    #: (:class:`flexsim.friction_compensation.FrictionCompensation`), None: none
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
    ``signals`` the law's own (:meth:`~flexsim.control_laws.ControlLaw.signals`)."""

    theta: np.ndarray
    v_tip: np.ndarray
    torque: np.ndarray
    shape_qpos: np.ndarray
    failed_at: int | None
    signals: dict = field(default_factory=dict)
    #: why it stopped at ``failed_at``: "torque" (the controller's torque was NaN or inf), or ""
    #: (the divergence rule, :func:`flexsim.mujoco_arm.diverged`)
    reason: str = ""

    @property
    def nsamples(self):
        return len(self.theta)


def size_signature(model):
    """Every ``n…`` size of an ``MjModel``: models that share it can share ``MjData`` scratch in one
    ``mujoco.rollout`` call. (Arms of one layout can still differ: a payload of zero mass has no
    body; stepping with another model's data then gives wrong numbers silently.)"""
    return tuple((k, getattr(model, k)) for k in sorted(dir(model))
                 if k.startswith("n") and isinstance(getattr(model, k, None), int))


def run_lockstep(runs, nthread=1):
    """Run every :class:`LoopInputs` of ``runs`` to its end or its divergence; a list of
    :class:`LoopTrace` in the same order. Runs with different physics steps per sample, or with
    models of different sizes, go in separate lock-step groups; runs of different lengths leave the
    batch as they finish."""
    groups, signatures = {}, {}
    for i, r in enumerate(runs):
        m = r.arm.model
        sig = signatures.setdefault(id(m), size_signature(m))
        groups.setdefault((r.substeps, float(r.arm.timestep_s), sig, r.rig is not None), []).append(i)
    traces = [None] * len(runs)
    for key, idx in groups.items():
        group = [runs[i] for i in idx]
        # the rig's sensors and the friction compensation live in the batch path only
        lean = len(group) == 1 and not key[-1] and group[0].friction_compensation is None
        for i, trace in zip(idx, _run_one(group[0]) if lean else _run_group(group, nthread)):
            traces[i] = trace
    return traces


def sample_step(m, d, u, disturbance_nm, dofs, substeps, v_adr):
    """Hold torques ``u`` (and the external ``disturbance_nm`` at the joint dofs, or None) over
    one sample: ``substeps`` physics steps. Returns v_tip at the sample (the sensors of the first
    substep); ``d.sensordata[v_adr]`` afterwards is what the controller reads at the next sample.
    The lean path and the Gymnasium environment step the arm with this one function."""
    d.ctrl[:] = u
    if disturbance_nm is not None:
        d.qfrc_applied[dofs[0]], d.qfrc_applied[dofs[1]] = disturbance_nm
    mujoco.mj_step(m, d)                           # the first substep: its sensors are at sample k
    v_at_sample = d.sensordata[v_adr]
    if substeps > 1:
        mujoco.mj_step(m, d, nstep=substeps - 1)
    return v_at_sample


def measurements(t_s, theta_rad, measured_reference, reference, v_tip_m):
    """The dict a :class:`~flexsim.control_laws.ControlLaw` reads (:data:`~flexsim.control_laws.MEASUREMENTS`):
    the error exactly as the linear path forms it (measured reference − θ); the angles as the
    encoders read them (θ + noise, the noise being reference − measured reference)."""
    error = measured_reference - theta_rad
    return {"t_s": t_s, "theta_rad": theta_rad + (reference - measured_reference), "reference_rad": reference,
            "error_rad": error, "v_tip_m": float(v_tip_m)}


def _run_one(run):
    """A group of one arm: the same arithmetic as :func:`_run_group` — the same einsum on a
    one-row array, the same steps, since a rollout steps exactly as ``mj_step`` does — without
    the batch's array bookkeeping (about 10 % of a single run's time). Tests hold the two to the
    same bits. A law other than a :class:`~flexsim.control_laws.LinearLaw` is called through
    its ``update``."""
    arm, m = run.arm, run.arm.model
    substeps, n = run.substeps, run.nsamples
    i1, i2 = int(arm.shoulder), int(arm.elbow)
    dofs = tuple(int(m.jnt_dofadr[m.joint(j).id]) for j in ("shoulder", "elbow"))
    v_adr = arm.v_tip_sensor
    law = run.controller
    linear = isinstance(law, LinearLaw)
    if linear:
        step, z, nk = _linear_update(law)
    meas_ref = run.measured_reference
    ref = meas_ref if run.reference is None else run.reference
    dist = run.disturbance
    limit = run.torque_limit_nm
    ff = run.feedforward
    pre_limit = limit if ff is None else None          # with feedforward the sum is clipped
    every = max(1, int(run.shape_every))
    L2 = arm.link2_length_m
    dt = run.sample_period_s
    theta, v_tip, torque = np.zeros((n, 2)), np.zeros(n), np.zeros((n, 2))
    shape_qpos = []
    held = np.zeros(2)
    d = _data_at(m, run.start_qpos)
    v_meas = d.sensordata[v_adr]
    h = float(m.opt.timestep)
    failed_at, reason = None, ""
    for k in range(n):
        q = d.qpos
        theta[k, 0] = q[i1]
        theta[k, 1] = q[i2]
        if k % every == 0:
            shape_qpos.append(q.copy())
        if linear:
            z[0, nk] = meas_ref[k, 0] - theta[k, 0]
            z[0, nk + 1] = meas_ref[k, 1] - theta[k, 1]
            if run.measures_v_tip:
                z[0, nk + 2] = v_meas
            out = np.einsum("kj,ij->ki", z, step)
            z[0, :nk] = out[0, :nk]
            u = out[0, nk:]
        else:
            u = np.array(law.update(measurements(k * dt, theta[k].copy(), meas_ref[k], ref[k], v_meas)), float)
        if pre_limit is not None:
            np.clip(u, -limit, limit, out=u)
        if run.delay_samples:
            u, held = held, u
        if ff is not None:
            u = u + ff[k]
            if limit is not None:
                np.clip(u, -limit, limit, out=u)
        torque[k] = u
        if not (np.isfinite(u[0]) and np.isfinite(u[1])):     # MuJoCo would zero it with a warning
            failed_at, reason = k, "torque"
            break
        v_tip[k] = sample_step(m, d, u, None if dist is None else dist[k], dofs, substeps, v_adr)
        v_meas = d.sensordata[v_adr]
        if diverged(d.time, (k + 1) * substeps * h, v_meas, (d.qpos[i1], d.qpos[i2]), L2):
            failed_at = k                          # samples 0 … k − 1 are the arm's; k's step is not
            break
    trace = _trace(theta, v_tip, torque, shape_qpos, every, n if failed_at is None else failed_at, failed_at, m.nq, law)
    trace.reason = reason
    return [trace]


def _data_at(m, qpos):
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    return d


def _linear_update(law):
    """One sample of a linear law as one product: [x⁺; u] = [[A, B], [C, D]] [x; y] on a row z
    whose first ``nk`` entries are the state."""
    Ad, Bd, Cd, Dd = law.matrices
    step = np.block([[Ad, Bd], [Cd, Dd]])
    return step, np.zeros((1, step.shape[1])), Ad.shape[0]


def _trace(theta, v_tip, torque, shape_qpos, every, kept, failed_at, nq, law):
    """The first ``kept`` samples as a :class:`LoopTrace` (a diverged run keeps the arm's own)."""
    rows = shape_qpos[:(kept + every - 1) // every]
    return LoopTrace(theta[:kept].copy(), v_tip[:kept].copy(), torque[:kept].copy(),
                     np.array(rows).reshape(len(rows), nq), failed_at, _law_signals(law, kept))


def _law_signals(law, kept):
    return {name: (unit, np.asarray(values)[:kept]) for name, (unit, values) in law.signals().items()}


def _run_group(runs, nthread):
    """A lock-step group of several arms (:class:`flexsim._lockstep_batch.Batch`)."""
    from ._lockstep_batch import Batch

    return Batch(runs, nthread).run()
