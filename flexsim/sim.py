"""Closed-loop runs of an arm controller on the nonlinear MuJoCo arm (digital control).

The controller is discretized at the sample rate (Tustin); at every sample it reads the joint
angles (and v_tip if its design measures it) from the simulation, with optional seeded sensor
noise, and its torques are held (zero-order hold, optional limits) over the physics substeps,
which run in C (``mj_step`` with ``nstep``). Nothing else happens in the loop: shapes, metrics,
the linear twin and recordings are computed afterwards from the stored arrays.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from .errors import SimulationDiverged, SpecError
from .fem import arm_fem
from .linear_loop import controller_layout, discretize_controller, simulate_sampled_loop
from .metrics import manoeuvre_metrics
from .mujoco_arm import RUNAWAY_DEFLECTION, MujocoArm

__all__ = ["Reference", "RunOptions", "RunResult", "TorqueDisturbance", "run_closed_loop", "rigid_shape"]


@dataclass(frozen=True)
class Reference:
    """Joint references from ``start_rad`` to ``target_rad``: a step at t = 0 (as in the paper) or
    a quintic rest-to-rest profile of ``move_time_s`` (zero velocity and acceleration at both
    ends)."""

    start_rad: tuple
    target_rad: tuple
    profile: str = "quintic"
    move_time_s: float = 1.0

    def __post_init__(self):
        if self.profile not in ("step", "quintic"):
            raise SpecError(f"profile {self.profile!r}: must be 'step' or 'quintic'")
        for name in ("start_rad", "target_rad"):
            v = getattr(self, name)
            if len(v) != 2 or not all(np.isfinite(v)) or any(abs(x) > np.pi for x in v):
                raise SpecError(f"{name} = {v!r}: two joint angles within ±pi rad")
        if self.profile == "quintic" and not self.move_time_s > 0:
            raise SpecError(f"move time {self.move_time_s!r} s: must be > 0")

    @property
    def end_time_s(self):
        """When the reference stops moving."""
        return 0.0 if self.profile == "step" else float(self.move_time_s)

    def __call__(self, t):
        t = np.asarray(t, float)
        a, b = np.asarray(self.start_rad), np.asarray(self.target_rad)
        if self.profile == "step":
            s = np.ones_like(t)
        else:
            x = np.clip(t / self.move_time_s, 0.0, 1.0)
            s = x**3 * (10 - 15 * x + 6 * x**2)
        return a + np.outer(s, b - a)


@dataclass(frozen=True)
class RunOptions:
    """Sampling and disturbances of a run."""

    duration_s: float = 3.0
    rate_hz: float = 1000.0
    noise_std_rad: float = 0.0
    seed: int = 0
    torque_limit_nm: float | None = None
    shape_every: int = 5            # record the arm's shape every this many samples
    disturbance: "TorqueDisturbance | None" = None

    def __post_init__(self):
        if not self.duration_s > 0:
            raise SpecError(f"duration {self.duration_s!r} s: must be > 0")
        if not self.rate_hz > 0:
            raise SpecError(f"rate {self.rate_hz!r} Hz: must be > 0")
        if self.noise_std_rad < 0:
            raise SpecError(f"noise {self.noise_std_rad!r} rad: must be >= 0")
        if self.torque_limit_nm is not None and not self.torque_limit_nm > 0:
            raise SpecError(f"torque limit {self.torque_limit_nm!r} N·m: must be > 0")

    def disturbance_torque(self, t):
        """External joint torques (K, 2) at the sample times ``t`` (zero without a disturbance)."""
        if self.disturbance is None:
            return np.zeros((len(t), 2))
        return self.disturbance(t)


@dataclass(frozen=True)
class TorqueDisturbance:
    """A rectangular torque pulse at the joints, on top of the motors' torques (N·m): from
    ``start_s`` for ``duration_s``, held sample by sample like the motor torques. It is an
    external torque (a bump, a load): torque limits apply to the motors only."""

    start_s: float
    duration_s: float
    torque_nm: tuple

    def __post_init__(self):
        vals = (self.start_s, self.duration_s, *self.torque_nm)
        if len(self.torque_nm) != 2 or not all(np.isfinite(vals)):
            raise SpecError(f"disturbance {vals!r}: START,DURATION,TAU1,TAU2 as four finite numbers (s, s, N·m, N·m)")
        if self.start_s < 0 or not self.duration_s > 0:
            raise SpecError(f"disturbance start {self.start_s!r} s, duration {self.duration_s!r} s: need start >= 0 "
                            f"and duration > 0")

    def __call__(self, t):
        t = np.asarray(t, float)
        on = (t >= self.start_s - 1e-12) & (t < self.start_s + self.duration_s - 1e-12)
        return on[:, None] * np.asarray(self.torque_nm, float)[None, :]


@dataclass(frozen=True)
class RunResult:
    """A closed-loop run, time-first; ``linear`` holds the FEM twin's θ, v_tip, τ."""

    time_s: np.ndarray
    reference: np.ndarray
    theta: np.ndarray
    v_tip: np.ndarray
    torque: np.ndarray
    shape_time_s: np.ndarray
    shape_xy: np.ndarray
    rigid_xy: np.ndarray
    linear: dict
    metrics: dict
    linear_metrics: dict
    stable: bool
    message: str = ""
    reference_spec: Reference | None = None
    options: RunOptions | None = None
    info: dict = field(default_factory=dict)


def rigid_shape(spec, theta):
    """Root, elbow and tip of the rigid arm for joint angles (K, 2): (K, 1, 3, 2)."""
    theta = np.atleast_2d(theta)
    L1, L2 = spec.link1.length_m, spec.link2.length_m
    e1 = np.stack([np.cos(theta[:, 0]), np.sin(theta[:, 0])], -1)
    g = theta[:, 0] + theta[:, 1]
    e2 = np.stack([np.cos(g), np.sin(g)], -1)
    pts = np.stack([np.zeros_like(e1), L1 * e1, L1 * e1 + L2 * e2], axis=1)
    return pts[:, None]


def run_closed_loop(spec, arm: MujocoArm, K, reference: Reference, options: RunOptions = RunOptions(),
                    linear_twin=True) -> RunResult:
    """Run controller K (continuous, inputs e = r − θ [, v_tip]) on the MuJoCo arm.

    Raises
    ------
    SimulationDiverged
        On NaN, MuJoCo's bad-acceleration reset, or runaway tip deflection; ``exc.trace`` is the
        :class:`RunResult` up to that sample (stable = False).
    """
    measure_v_tip = controller_layout(K)
    dt = 1.0 / options.rate_hz
    arm = arm.for_sample_period(dt)
    substeps = arm.substeps(dt)
    nsamples = int(round(options.duration_s / dt))
    t = np.arange(nsamples) * dt
    ref = reference(t)
    Ad, Bd, Cd, Dd = discretize_controller(K, options.rate_hz)
    rng = np.random.default_rng(options.seed)
    noise = rng.normal(0.0, options.noise_std_rad, (nsamples, 2)) if options.noise_std_rad else np.zeros((nsamples, 2))
    limit = options.torque_limit_nm
    dist = options.disturbance_torque(t)
    has_dist = options.disturbance is not None

    m = arm.model
    d = mujoco.MjData(m)
    d.qpos[:] = arm.rest_qpos(reference.start_rad)
    mujoco.mj_forward(m, d)
    i1, i2 = int(arm.shoulder), int(arm.elbow)
    dof1, dof2 = int(m.jnt_dofadr[m.joint("shoulder").id]), int(m.jnt_dofadr[m.joint("elbow").id])
    v_adr = int(arm._v_tip + 1)
    runaway = RUNAWAY_DEFLECTION * arm.link2_length_m
    # One matrix for the controller's whole update: [x⁺; u] = [[Ad, Bd], [Cd, Dd]] [x; y].
    nk, ny = Ad.shape[0], Bd.shape[1]
    step = np.block([[Ad, Bd], [Cd, Dd]])
    z = np.zeros(nk + ny)
    meas_ref = ref - noise                       # y = r − (θ + noise), precomputed where it can be
    qpos = np.empty((nsamples, m.nq))
    tau = np.empty((nsamples, 2))
    v_meas = np.empty(nsamples) if measure_v_tip else None
    failed_at = None
    check_every = 10
    time_expected = d.time
    sample_s = substeps * m.opt.timestep
    # --- the loop: measure, control, hold, step in C ---------------------------------------------
    for k in range(nsamples):
        q = d.qpos
        qpos[k] = q
        z[nk] = meas_ref[k, 0] - q[i1]
        z[nk + 1] = meas_ref[k, 1] - q[i2]
        if measure_v_tip:
            z[nk + 2] = v_meas[k] = d.sensordata[v_adr]
        out = step @ z
        u = out[nk:]
        if limit is not None:
            np.clip(u, -limit, limit, out=u)
        tau[k] = u
        z[:nk] = out[:nk]
        d.ctrl[:] = u
        if has_dist:
            d.qfrc_applied[dof1], d.qfrc_applied[dof2] = dist[k]
        mujoco.mj_step(m, d, nstep=substeps)
        time_expected += sample_s
        if k % check_every == 0:
            # MuJoCo resets the state (and its clock) on a bad acceleration; NaN shows as such.
            vt = d.sensordata[v_adr]
            if not (abs(vt) < runaway and abs(d.time - time_expected) < 1e-6):
                failed_at = max(k - check_every + 1, 0)
                break
    # ----------------------------------------------------------------------------------------------
    n = nsamples if failed_at is None else failed_at
    theta = qpos[:n][:, [i1, i2]]
    v_tip = _v_tip(arm, qpos[:n])
    n = nsamples if failed_at is None else failed_at
    result = _finish(spec, arm, K, reference, options, t[:n], ref[:n], theta, v_tip, tau[:n], qpos[:n],
                     Ad, Bd, Cd, Dd, measure_v_tip, linear_twin, stable=failed_at is None)
    if failed_at is not None:
        raise SimulationDiverged(
            f"closed loop diverged at t = {failed_at * dt:.4g} s (NaN, MuJoCo reset or tip deflection > "
            f"{RUNAWAY_DEFLECTION:g}·L2): the controller destabilizes the arm, or the timestep "
            f"{arm.timestep_s:g} s is too large for its gains; the trace up to then is kept",
            time_s=result.time_s, trace=result)
    return result


def _finish(spec, arm, K, reference, options, t, ref, theta, v_tip, tau, qpos, Ad, Bd, Cd, Dd, measure_v_tip,
            linear_twin, stable):
    every = max(1, int(options.shape_every))
    sel = np.arange(0, len(t), every)
    shapes = _shapes(arm, qpos[sel])
    linear = {}
    lin_metrics = {}
    if linear_twin and len(t) > 1:
        fem = arm_fem(spec, reference.start_rad)
        theta_l, v_l, tau_l = simulate_sampled_loop(fem.state_space(), (Ad, Bd, Cd, Dd), ref, t[1] - t[0],
                                                    reference.start_rad, measure_v_tip,
                                                    disturbance=options.disturbance_torque(t))
        linear = {"theta": theta_l, "v_tip": v_l, "torque": tau_l}
        lin_metrics = manoeuvre_metrics(t, theta_l, v_l, tau_l, reference.start_rad, reference.target_rad,
                                        reference.end_time_s)
    metrics = (manoeuvre_metrics(t, theta, v_tip, tau, reference.start_rad, reference.target_rad,
                                 reference.end_time_s) if len(t) > 1 else {})
    return RunResult(t, ref, theta, v_tip, tau, t[sel], shapes, rigid_shape(spec, theta[sel]), linear, metrics,
                     lin_metrics, stable, reference_spec=reference, options=options,
                     info={"timestep_s": arm.timestep_s, "substeps": arm.substeps(1.0 / options.rate_hz),
                           "segments": arm.segments})


def _v_tip(arm, qpos):
    """Link 2's tip deflection in its root frame for each qpos row (the v_tip sensor)."""
    m = arm.model
    d = mujoco.MjData(m)
    out = np.empty(len(qpos))
    for i, q in enumerate(qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        mujoco.mj_sensorPos(m, d)
        out[i] = d.sensordata[arm._v_tip + 1]
    return out


def _shapes(arm, qpos):
    """Root, hinge and tip points of both links for each qpos row, by forward kinematics."""
    m = arm.model
    d = mujoco.MjData(m)
    n = arm.segments
    sites = np.array([[m.site(f"link{k}_s{i}").id for i in range(n + 2)] for k in (1, 2)])
    out = np.empty((len(qpos), 2, n + 2, 2))
    for i, q in enumerate(qpos):
        d.qpos[:] = q
        mujoco.mj_kinematics(m, d)
        out[i] = d.site_xpos[sites][..., :2]
    return out

