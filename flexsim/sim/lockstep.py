"""The closed-loop engine: N arms advanced together, sample by sample (lock-step).

At every sample each arm's sampled controller is updated — one ``numpy.einsum`` per distinct
controller for all the arms that use it — and one ``mujoco.rollout`` call then holds the torques
over the physics substeps of every arm, in C (over threads if asked). ``einsum`` computes each
row on its own, and a rollout steps each arm exactly as ``mj_step`` would, so an arm's numbers do
not depend on which other arms share its batch: a case run alone, in a batch of 64, in another
process or on a Dask worker gives the same bits (tested). A group of one arm takes a lean path
(:func:`_run_one`: the same einsum, ``mj_step`` instead of a rollout, no batch bookkeeping).

This module knows MuJoCo and arrays only. :mod:`flexsim.sim.mujoco_loop` prepares the runs (references,
noise, discretized controllers), and turns the traces into results (linear twin, metrics, shapes).
"""

from __future__ import annotations

import mujoco
import numpy as np

from flexsim.sim._lockstep_batch import Batch
from flexsim.linear.control_laws import LinearLaw
from flexsim.sim.loop_data import LoopInputs, LoopTrace, _law_signals, measurements
from flexsim.model.mujoco_arm import diverged

__all__ = ["run_lockstep", "size_signature", "sample_step"]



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


def _run_one(run):
    """A group of one arm: the same arithmetic as :func:`_run_group` — the same einsum on a
    one-row array, the same steps, since a rollout steps exactly as ``mj_step`` does — without
    the batch's array bookkeeping (about 10 % of a single run's time). Tests hold the two to the
    same bits. A law other than a :class:`~flexsim.linear.control_laws.LinearLaw` is called through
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


def _run_group(runs, nthread):
    """A lock-step group of several arms (:class:`flexsim.sim._lockstep_batch.Batch`)."""
    return Batch(runs, nthread).run()
