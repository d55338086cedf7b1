"""The lock-step batch of :func:`flexsim.sim.lockstep.run_lockstep`: N arms of one model size and one
physics step per sample, advanced together — one einsum per distinct linear controller, one
``mujoco.rollout`` call for every arm's substeps, the divergence rule on every sample.

A :class:`Batch` holds the arrays of the whole run; :meth:`Batch.run` is the per-sample loop, each
of its stages one method (record, control, actuate, physics, check). The arithmetic is the lean
path's (:func:`flexsim.sim.lockstep._run_one`) row by row, so an arm's numbers do not depend on which
other arms share its batch (tested to the bit).
"""

from __future__ import annotations

import copy

import mujoco
import mujoco.rollout
import numpy as np

from flexsim.linear.control_laws import LinearLaw
from flexsim.sim.friction_compensation import FrictionStage
from flexsim.sim.loop_data import LoopTrace, _law_signals, measurements
from flexsim.model.mujoco_arm import diverged
from flexsim.model.sensing import SensorStage

#: Where each channel sits in the sensor stage's readings (v_tip, strain_root1, strain_root2[, accel_tip1, accel_tip2]).
_CHANNEL_COLUMN = {"v_tip": 0, "strain_root1": 1, "strain_root2": 2, "accel_tip1": 3, "accel_tip2": 4}

_STATE = mujoco.mjtState.mjSTATE_FULLPHYSICS
_CONTROL = mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_QFRC_APPLIED


def _padded(runs, nmax, get):
    """(N, nmax, 2) of ``get(run)`` per run (zeros past its end and where it is None)."""
    out = np.zeros((len(runs), nmax, 2))
    for j, r in enumerate(runs):
        a = get(r)
        if a is not None:
            out[j, :r.nsamples] = a
    return out


class Batch:
    """One lock-step group's state; ``Batch(runs, nthread).run()`` gives their traces."""

    def __init__(self, runs, nthread):
        self.runs = runs
        arm = runs[0].arm
        m0 = arm.model
        self.nb, self.substeps = len(runs), runs[0].substeps
        self.nq, self.nu = m0.nq, m0.nu
        self.dofs = tuple(int(m0.jnt_dofadr[m0.joint(j).id]) for j in ("shoulder", "elbow"))
        self.v_adr = arm.v_tip_sensor
        self.q_off = mujoco.mj_stateSize(m0, mujoco.mjtState.mjSTATE_TIME)   # state = [time, qpos, qvel, …]
        self.joint_columns = [self.q_off + int(arm.shoulder), self.q_off + int(arm.elbow)]
        self.h, self.dt = float(m0.opt.timestep), runs[0].sample_period_s
        self._start_states(m0)
        self.stage = (SensorStage([r.rig for r in runs], self.q_off, self.X, self.substeps, self.sd0)
                      if runs[0].rig is not None else None)
        width = 6 if self.stage is not None and self.stage.accel else 4
        self.readings = (np.zeros((self.nb, max(r.nsamples for r in runs), width)) if self.stage is not None else None)
        self._controllers()
        rules = [r.friction_compensation for r in runs]
        self.friction = FrictionStage(rules, self.dt) if any(x is not None for x in rules) else None
        self._inputs()
        self._outputs(m0, nthread)

    # --- set-up ---------------------------------------------------------------------------------

    def _start_states(self, m0):
        """Initial states and the first v_tip reading (mj_forward at rest)."""
        self.X = np.empty((self.nb, mujoco.mj_stateSize(m0, _STATE)))
        self.v_meas = np.empty(self.nb)
        self.sd0 = np.empty((self.nb, m0.nsensordata))             # every sensor at rest
        for j, r in enumerate(self.runs):
            d = mujoco.MjData(r.arm.model)
            d.qpos[:] = r.start_qpos
            mujoco.mj_forward(r.arm.model, d)
            mujoco.mj_getState(r.arm.model, d, self.X[j], _STATE)
            self.v_meas[j] = d.sensordata[self.v_adr]
            self.sd0[j] = d.sensordata

    def _controllers(self):
        """One contraction per distinct linear controller (z = [x_k; y] per arm); general laws apart."""
        groups, self.laws, shared = {}, [], {}
        for j, r in enumerate(self.runs):
            if getattr(r.controller, "batched", False):      # one copy for every arm that runs this law
                shared.setdefault(id(r.law_template if r.law_template is not None else r.controller), []).append(j)
                continue
            if not isinstance(r.controller, LinearLaw):
                self.laws.append((j, r.controller))            # a general law: its own update, arm by arm
                continue
            Ad, Bd, Cd, Dd = r.controller.matrices
            groups.setdefault((Ad.shape, Bd.shape, Ad.tobytes(), Bd.tobytes(), Cd.tobytes(), Dd.tobytes()), []).append(j)
        self.batched = []
        for rows in shared.values():
            law = copy.deepcopy(self.runs[rows[0]].law_template or self.runs[rows[0]].controller)
            law.reset_batch(self.runs[rows[0]].sample_period_s, len(rows))
            self.batched.append((np.asarray(rows), law))
        self.ctrl = []
        for rows in groups.values():
            Ad, Bd, Cd, Dd = self.runs[rows[0]].controller.matrices
            step = np.block([[Ad, Bd], [Cd, Dd]])
            # Contiguous rows as a slice: views instead of fancy-index copies every sample.
            index = slice(rows[0], rows[-1] + 1) if rows == list(range(rows[0], rows[-1] + 1)) else np.asarray(rows)
            channels = [_CHANNEL_COLUMN[c] for c in self.runs[rows[0]].controller.channels]
            self.ctrl.append((index, step, Ad.shape[0], self.runs[rows[0]].measures_v_tip,
                              np.zeros((len(rows), step.shape[1])), channels))

    def _inputs(self):
        runs = self.runs
        self.nmax = max(r.nsamples for r in runs)
        self.lengths = np.array([r.nsamples for r in runs])
        self.meas_ref = _padded(runs, self.nmax, lambda r: r.measured_reference)
        self.dist = _padded(runs, self.nmax, lambda r: r.disturbance)
        self.has_dist = any(r.disturbance is not None for r in runs)
        self.refs = _padded(runs, self.nmax, lambda r: r.measured_reference if r.reference is None else r.reference) \
            if self.laws or self.batched or self.stage or self.friction else None
        limit = np.array([np.broadcast_to(np.inf if r.torque_limit_nm is None else np.asarray(r.torque_limit_nm, float),
                                          (2,)) for r in runs])
        self.has_ff = any(r.feedforward is not None for r in runs)
        if self.has_ff:                          # feedforward rows: their sum is clipped, after the delay
            self.ff = _padded(runs, self.nmax, lambda r: r.feedforward)
            with_ff = np.array([r.feedforward is not None for r in runs])[:, None]
            self.post_limit, limit = np.where(with_ff, limit, np.inf), np.where(with_ff, np.inf, limit)
        self.limit, self.has_limit = limit, bool(np.isfinite(limit).any())
        self.delayed = np.array([r.delay_samples for r in runs]) == 1
        self.any_delay, self.all_delay = bool(self.delayed.any()), bool(self.delayed.all())
        self.every = np.array([max(1, int(r.shape_every)) for r in runs])
        self.shape_every = int(self.every.min())
        self.L2 = np.array([r.arm.link2_length_m for r in runs])

    def _outputs(self, m0, nthread):
        nb, nmax = self.nb, self.nmax
        self.theta, self.v_tip, self.torque = np.zeros((nb, nmax, 2)), np.zeros((nb, nmax)), np.zeros((nb, nmax, 2))
        self.shape_qpos = [[] for _ in self.runs]
        self.failed_at = [None] * nb
        self.reasons = [""] * nb
        self.u = np.zeros((nb, self.nu))
        self.held = np.zeros((nb, self.nu))          # the torque waiting one sample (delay_samples = 1)
        self.active = np.arange(nb)
        self.everyone = True                         # all arms still running: plain slices below
        self.models = [r.arm.model for r in self.runs]
        self.models_active = self.models
        self.datas = [mujoco.MjData(m0) for _ in range(max(1, nthread))]
        # One rollout object for the whole group (nthread = 0: no pool, the calling thread), called
        # with skip_checks: every array below is already of the exact shape and contiguous.
        self.pool = mujoco.rollout.Rollout(nthread=nthread if nthread > 1 else 0)
        self.st = np.empty((nb, self.substeps, self.X.shape[1]))
        self.sd = np.empty((nb, self.substeps, m0.nsensordata))
        self.control = np.zeros((nb, self.substeps, self.nu + m0.nv))   # torques and disturbance, held
        self.next_end = int(self.lengths.min())

    # --- one sample -----------------------------------------------------------------------------

    def record(self, k):
        self.theta[:, k] = self.X[:, self.joint_columns]
        if k % self.shape_every == 0:
            q = self.X[:, self.q_off:self.q_off + self.nq]
            for j in self.active:
                if k % self.every[j] == 0:
                    self.shape_qpos[j].append(q[j].copy())

    def compute(self, k):
        """Measure and control: one einsum per linear controller, then the general laws; then the
        friction compensation, on what the encoders read."""
        if self.stage is not None:
            angles = self._compute_rig(k)
        else:
            self._compute(k)
            angles = self.theta[:, k] + (self.refs[:, k] - self.meas_ref[:, k]) if self.friction else None
        if self.friction is not None:
            ref = self.refs[:, k]
            tau = self.friction.torque(slice(None), ref, angles, ref - angles)
            self.u += tau
            self.friction.record(k, tau)

    def _compute(self, k):
        theta, u = self.theta, self.u
        for rows, step, nk, with_v, z, _ in self.ctrl:
            np.subtract(self.meas_ref[rows, k], theta[rows, k], out=z[:, nk:nk + 2])
            if with_v:
                z[:, nk + 2] = self.v_meas[rows]
            out = np.einsum("kj,ij->ki", z, step)
            z[:, :nk] = out[:, :nk]
            u[rows] = out[:, nk:]
        for rows, law in self.batched:      # every row each sample: a finished arm's torque is never applied
            th, mr, rf = theta[rows, k], self.meas_ref[rows, k], self.refs[rows, k]
            u[rows] = law.update_batch({"t_s": np.full(len(rows), k * self.dt), "theta_rad": th + (rf - mr),
                                        "reference_rad": rf, "error_rad": mr - th, "v_tip_m": self.v_meas[rows]})
        for j, law in self.laws:
            if self.failed_at[j] is None and k < self.lengths[j]:
                u[j] = law.update(measurements(k * self.dt, theta[j, k].copy(), self.meas_ref[j, k], self.refs[j, k],
                                               self.v_meas[j]))

    def _compute_rig(self, k):
        """:meth:`compute` through the rig's sensors (:class:`flexsim.model.sensing.SensorStage`)."""
        u, ref = self.u, self.refs[:, k]
        angles, readings = self.stage.read(k, self.theta[:, k], ref, self.meas_ref[:, k], self.X, self.v_meas)
        self.readings[:, k, :2], self.readings[:, k, 2:] = angles, readings[:, 1:]
        error = ref - angles
        for rows, step, nk, _, z, channels in self.ctrl:
            z[:, nk:nk + 2] = error[rows]
            for i, c in enumerate(channels):
                z[:, nk + 2 + i] = readings[rows, c]
            out = np.einsum("kj,ij->ki", z, step)
            z[:, :nk] = out[:, :nk]
            u[rows] = out[:, nk:]
        for rows, law in self.batched:
            u[rows] = law.update_batch({"t_s": np.full(len(rows), k * self.dt), "theta_rad": angles[rows],
                                        "reference_rad": ref[rows], "error_rad": error[rows],
                                        "v_tip_m": readings[rows, 0], "strain": readings[rows, 1:3],
                                        **({"accel_m_s2": readings[rows, 3:5]} if readings.shape[1] > 3 else {})})
        for j, law in self.laws:
            if self.failed_at[j] is None and k < self.lengths[j]:
                u[j] = law.update({"t_s": k * self.dt, "theta_rad": angles[j].copy(), "reference_rad": ref[j].copy(),
                                   "error_rad": error[j].copy(), "v_tip_m": float(readings[j, 0]),
                                   "strain": readings[j, 1:3].copy(),
                                   **({"accel_m_s2": readings[j, 3:5].copy()} if readings.shape[1] > 3 else {})})
        return angles

    def actuate(self, k):
        """The torques applied at sample k: limited, delayed, the feedforward added; into the controls."""
        u = self.u
        if self.has_limit:
            np.clip(u, -self.limit, self.limit, out=u)
        if not self.any_delay:
            applied = u
        elif self.all_delay:
            applied = self.held.copy()
            self.held[:] = u
        else:
            applied = np.where(self.delayed[:, None], self.held, u)
            self.held[:] = u
        if self.has_ff:
            applied = applied + self.ff[:, k]
            np.clip(applied, -self.post_limit, self.post_limit, out=applied)
        self.torque[:, k] = applied
        self.control[:, :, :self.nu] = applied[:, None, :]
        if self.has_dist:
            self.control[:, :, self.nu + self.dofs[0]] = self.dist[:, k, 0:1]
            self.control[:, :, self.nu + self.dofs[1]] = self.dist[:, k, 1:2]

    def physics(self, k):
        """Hold the torques over the substeps of every active arm, in C."""
        active, v = self.active, self.v_adr
        if self.everyone:
            self.pool.rollout(self.models, self.datas, self.X, self.control, control_spec=_CONTROL,
                              nstep=self.substeps, state=self.st, sensordata=self.sd, skip_checks=True)
            self.X[:] = self.st[:, -1]
            self.v_tip[:, k] = self.sd[:, 0, v]        # sensors of the first substep: at sample k
            self.v_meas[:] = self.sd[:, -1, v]         # what the controller reads at k + 1
            if self.stage is not None:
                self.stage.substeps(self.st, slice(None), self.sd)
        else:
            na = len(active)
            self.pool.rollout(self.models_active, self.datas, np.ascontiguousarray(self.X[active]),
                              np.ascontiguousarray(self.control[active]), control_spec=_CONTROL, nstep=self.substeps,
                              state=self.st[:na], sensordata=self.sd[:na], skip_checks=True)
            self.X[active] = self.st[:na, -1]
            self.v_tip[active, k] = self.sd[:na, 0, v]
            self.v_meas[active] = self.sd[:na, -1, v]
            if self.stage is not None:
                self.stage.substeps(self.st[:na], active, self.sd[:na])

    def check(self, k):
        """Divergence (every sample) and completion; True when no arm is left."""
        active = self.active
        bad = diverged(self.X[active, 0], (k + 1) * self.substeps * self.h, self.v_meas[active],
                       self.X[active][:, self.joint_columns], self.L2[active])
        nan_torque = ~np.isfinite(self.torque[active, k]).all(axis=1)     # MuJoCo zeroed it with a warning
        if nan_torque.any():
            for j in active[nan_torque]:
                self.reasons[j] = "torque"
            bad = bad | nan_torque
        if not bad.any() and k + 1 < self.next_end:
            return False
        done = (self.lengths[active] == k + 1) | bad
        for j in active[bad]:
            self.failed_at[j] = k                  # samples 0 … k − 1 are the arm's; k's step is not
        if done.any():
            self.active = active[~done]
            if not len(self.active):
                return True
            self.everyone = False
            self.models_active = [self.models[j] for j in self.active]
            self.next_end = int(self.lengths[self.active].min())
        return False

    def _rig_signals(self, j, n):
        """What the rig's sensors gave arm j's controller, per sample (recorded beside its signals)."""
        if self.readings is None:
            return {}
        r = self.readings[j, :n]
        out = {"encoders/theta1_read": ("rad", r[:, 0].copy()), "encoders/theta2_read": ("rad", r[:, 1].copy()),
               "strain_gauges/strain_root1_read": ("1 (strain)", r[:, 2].copy()),
               "strain_gauges/strain_root2_read": ("1 (strain)", r[:, 3].copy())}
        for k in self.stage.accel_cols if self.stage.accel else ():
            out[f"accelerometers/accel_tip{k + 1}_read"] = ("m/s²", r[:, 4 + k].copy())
        return out

    # --- the run ----------------------------------------------------------------------------------

    def run(self):
        try:
            for k in range(self.nmax):
                self.record(k)
                self.compute(k)
                self.actuate(k)
                self.physics(k)
                if self.check(k):
                    break
        finally:
            self.pool.close()
        traces = []
        for j, r in enumerate(self.runs):
            n = r.nsamples if self.failed_at[j] is None else self.failed_at[j]
            rows = self.shape_qpos[j][:(n + self.every[j] - 1) // self.every[j]]
            traces.append(LoopTrace(self.theta[j, :n].copy(), self.v_tip[j, :n].copy(), self.torque[j, :n].copy(),
                                    np.array(rows).reshape(len(rows), self.nq), self.failed_at[j],
                                    {**_law_signals(r.controller, n), **self._rig_signals(j, n),
                                     **(self.friction.signals(j, n) if self.friction is not None else {})},
                                    self.reasons[j]))
        return traces
