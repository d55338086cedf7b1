"""Closed-loop runs of an arm controller on the nonlinear MuJoCo arm (digital control).

The controller is discretized at the sample rate (Tustin); at every sample it reads the joint
angles (and v_tip if its design measures it) from the simulation, with optional seeded sensor
noise, and its torques are held (zero-order hold, optional limits, optional one-sample
computation delay) over the physics substeps, which run in C. The loop itself is
:mod:`flexsim.sim.lockstep` (many arms at once, or one on its lean path: the same bits).
Nothing else happens in the loop: shapes, metrics, the linear twin and recordings are computed
afterwards from the stored arrays.

v_tip as the controller reads it at sample k is the sensor of the last physics substep before
it (one substep, ``1/(rate·substeps)`` s, old); v_tip as recorded is the sensor at the sample.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from flexsim.linear.control_laws import LinearLaw, as_law, fresh_law
from flexsim.errors import SimulationDiverged, SpecError
from flexsim.linear.linear_loop import plant_outputs, simulate_sampled_loop
from flexsim.sim.lockstep import run_lockstep
from flexsim.sim.loop_data import LoopInputs
from flexsim.sim.metrics import manoeuvre_metrics
from flexsim.model.mujoco_arm import JOINT_BOUND_RAD, RUNAWAY_DEFLECTION, MujocoArm
from flexsim.model.sensing import rig_sensors

__all__ = ["Reference", "RunOptions", "RunResult", "TorqueDisturbance", "ClosedLoopRun", "run_closed_loop",
           "run_closed_loops", "prepare_run", "loop_signals", "with_linear_twin", "rigid_shape"]


#: Below this sample rate a divergence is blamed on the rate (the arm's first flexible modes are
#: at 34–41 Hz: a loop sampled slower than a few times that cannot hold them).
SLOW_RATE_HZ = 100.0


@dataclass(frozen=True)
class Reference:
    """Joint references from ``start_rad`` to ``target_rad``: a step at t = 0 (as in the paper), a
    quintic rest-to-rest profile of ``move_time_s`` (zero velocity and acceleration at both ends),
    a septic one (zero jerk too), or a trapezoidal velocity (constant acceleration for
    ``accel_fraction`` of the move, coast, the same deceleration: the minimum-time move under
    velocity and acceleration bounds, :func:`flexsim.motion.planning.time_optimal_reference`).
    :class:`flexsim.motion.shaping.ShapedReference` shapes any of them.

    Attributes
    ----------
    start_rad, target_rad : tuple of float
        (θ1, θ2), within ±π.
    profile : {"quintic", "septic", "trapezoid", "step"}
    move_time_s : float
        Duration of the move.
    accel_fraction : float
        ``trapezoid`` only: the fraction of the move spent accelerating, in (0, 0.5] (0.5: a
        triangular velocity).
    """

    start_rad: tuple
    target_rad: tuple
    profile: str = "quintic"
    move_time_s: float = 1.0
    accel_fraction: float = 0.25

    def __post_init__(self):
        if self.profile not in ("step", "quintic", "septic", "trapezoid"):
            raise SpecError(f"profile {self.profile!r}: must be 'step', 'quintic', 'septic' or 'trapezoid'")
        if self.profile == "trapezoid" and not 0.0 < self.accel_fraction <= 0.5:
            raise SpecError(f"accel_fraction {self.accel_fraction!r}: the share of a trapezoidal move spent "
                            f"accelerating, in (0, 0.5]")
        for name in ("start_rad", "target_rad"):
            v = getattr(self, name)
            if len(v) != 2 or not all(np.isfinite(v)) or any(abs(x) > np.pi for x in v):
                raise SpecError(f"{name} = {v!r}: two joint angles within ±pi rad")
        if self.profile != "step" and not self.move_time_s > 0:
            raise SpecError(f"move time {self.move_time_s!r} s: must be > 0")

    @property
    def end_time_s(self):
        """When the reference stops moving."""
        return 0.0 if self.profile == "step" else float(self.move_time_s)

    def derivatives(self, t):
        """(r, ṙ, r̈) at times ``t``, each (K, 2) (rad, rad/s, rad/s²); a step has none."""
        if self.profile == "step":
            raise SpecError("a step reference has no velocity or acceleration to feed forward: use a quintic or "
                            "septic profile")
        t = np.asarray(t, float)
        a, b = np.asarray(self.start_rad), np.asarray(self.target_rad)
        T = float(self.move_time_s)
        x = np.clip(t / T, 0.0, 1.0)
        inside = (t > 0) & (t < T)
        if self.profile == "quintic":
            ds = (30 * x**2 - 60 * x**3 + 30 * x**4) / T
            dds = (60 * x - 180 * x**2 + 120 * x**3) / T**2
        elif self.profile == "trapezoid":
            f = self.accel_fraction
            k = 1.0 / (f * (1 - f))
            ds = np.where(x < f, k * x, np.where(x > 1 - f, k * (1 - x), 1.0 / (1 - f))) / T
            dds = np.where(x < f, k, np.where(x > 1 - f, -k, 0.0)) / T**2
        else:
            ds = (140 * x**3 - 420 * x**4 + 420 * x**5 - 140 * x**6) / T
            dds = (420 * x**2 - 1680 * x**3 + 2100 * x**4 - 840 * x**5) / T**2
        ds, dds = np.where(inside, ds, 0.0), np.where(inside, dds, 0.0)
        return self(t), np.outer(ds, b - a), np.outer(dds, b - a)

    def __call__(self, t):
        t = np.asarray(t, float)
        a, b = np.asarray(self.start_rad), np.asarray(self.target_rad)
        if self.profile == "step":
            s = np.ones_like(t)
        elif self.profile == "quintic":
            x = np.clip(t / self.move_time_s, 0.0, 1.0)
            s = x**3 * (10 - 15 * x + 6 * x**2)
        elif self.profile == "trapezoid":
            x, f = np.clip(t / self.move_time_s, 0.0, 1.0), self.accel_fraction
            k = 0.5 / (f * (1 - f))
            s = np.where(x < f, k * x**2, np.where(x > 1 - f, 1 - k * (1 - x)**2, (x - f / 2) / (1 - f)))
        else:                       # septic: zero velocity, acceleration and jerk at both ends
            x = np.clip(t / self.move_time_s, 0.0, 1.0)
            s = x**4 * (35 - 84 * x + 70 * x**2 - 20 * x**3)
        return a + np.outer(s, b - a)


@dataclass(frozen=True)
class RunOptions:
    """Sampling and disturbances of a run.

    Attributes
    ----------
    duration_s : float
        Simulated time of the run (s), from the first sample.
    rate_hz : float
        Controller sample rate (Hz).
    noise_std_rad : float
        Encoder noise (standard deviation per sample) on both joints.
    seed : int
        Seed of that noise.
    torque_limit_nm : float or None
        Each torque clipped at ±limit.
    shape_every : int
        Record the arm's shape every this many samples.
    disturbance : TorqueDisturbance or None
        An external torque pulse at the joints.
    delay_samples : int
        1: the torque computed at sample k is applied from sample k + 1.
    """

    duration_s: float = 3.0
    rate_hz: float = 1000.0
    noise_std_rad: float = 0.0
    seed: int = 0
    torque_limit_nm: float | None = None
    shape_every: int = 5            # record the arm's shape every this many samples
    disturbance: "TorqueDisturbance | None" = None
    delay_samples: int = 0          # 1: a torque computed at sample k is applied from sample k + 1

    def __post_init__(self):
        if not self.duration_s > 0:
            raise SpecError(f"duration {self.duration_s!r} s: must be > 0")
        if not self.rate_hz > 0:
            raise SpecError(f"rate {self.rate_hz!r} Hz: must be > 0")
        if self.noise_std_rad < 0:
            raise SpecError(f"noise {self.noise_std_rad!r} rad: must be >= 0")
        if self.torque_limit_nm is not None and not self.torque_limit_nm > 0:
            raise SpecError(f"torque limit {self.torque_limit_nm!r} N·m: must be > 0")
        if self.delay_samples not in (0, 1) or isinstance(self.delay_samples, bool):
            raise SpecError(f"delay {self.delay_samples!r} samples: 0 (torque applied at its own sample) or 1 "
                            f"(a one-sample computation delay)")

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
    """A closed-loop run, time-first; ``linear`` holds the FEM twin's θ, v_tip, τ (empty for a
    law with no linear form); ``controller_signals`` the law's own signals (name → (unit, array))."""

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
    controller_signals: dict = field(default_factory=dict)
    feedforward: np.ndarray | None = None


def rigid_shape(spec, theta):
    """Root, elbow and tip of the rigid arm for joint angles (K, 2): (K, 1, 3, 2)."""
    theta = np.atleast_2d(theta)
    L1, L2 = spec.link1.length_m, spec.link2.length_m
    e1 = np.stack([np.cos(theta[:, 0]), np.sin(theta[:, 0])], -1)
    g = theta[:, 0] + theta[:, 1]
    e2 = np.stack([np.cos(g), np.sin(g)], -1)
    pts = np.stack([np.zeros_like(e1), L1 * e1, L1 * e1 + L2 * e2], axis=1)
    return pts[:, None]


@dataclass(frozen=True)
class ClosedLoopRun:
    """One closed-loop run to do: the arm's spec and MuJoCo model, the controller (a state space
    on inputs e = r − θ [, v_tip], continuous or discrete at the run's rate, or any
    :class:`~flexsim.linear.control_laws.ControlLaw`: each run gets its own copy), the reference, the
    options, an optional feedforward (a callable of the sample times giving motor torques
    (K, 2), e.g. :class:`flexsim.motion.feedforward.RigidFeedforward`) and an optional Coulomb friction
    compensation at rest (:class:`flexsim.sim.friction_compensation.FrictionCompensation`; MuJoCo
    only: the linear twin has neither the friction nor the compensation)."""

    spec: object
    arm: MujocoArm
    controller: object
    reference: Reference
    options: RunOptions = RunOptions()
    feedforward: object = None
    friction_compensation: object = None


def loop_signals(reference, options: RunOptions):
    """What a run feeds its loop, sample by sample: (t, r, r − noise, external torques or None).
    The encoder noise is drawn from ``options.seed``: a run and an environment episode of one case
    see the same noise."""
    dt = 1.0 / options.rate_hz
    nsamples = int(round(options.duration_s / dt))
    t = np.arange(nsamples) * dt
    ref = reference(t)
    rng = np.random.default_rng(options.seed)
    noise = rng.normal(0.0, options.noise_std_rad, (nsamples, 2)) if options.noise_std_rad else 0.0
    dist = options.disturbance_torque(t) if options.disturbance is not None else None
    return t, ref, ref - noise, dist


def prepare_run(run: ClosedLoopRun) -> LoopInputs:
    """The arrays the engine needs for one run (:class:`flexsim.sim.lockstep.LoopInputs`)."""
    options = run.options
    dt = 1.0 / options.rate_hz
    arm = run.arm.for_sample_period(dt)
    t, ref, measured_ref, dist = loop_signals(run.reference, options)
    template = as_law(run.controller)
    law = fresh_law(template, arm.substeps(dt) * arm.timestep_s)
    ff = None if run.feedforward is None else np.asarray(run.feedforward(t), float).reshape(len(t), 2)
    spec = run.spec
    sensors = getattr(spec, "sensors", None)
    if sensors is not None and sensors.encoder_noise_rad:          # the rig's encoders' own noise
        rng = np.random.default_rng(options.seed + sensors.seed_offset + 1)
        measured_ref = measured_ref - rng.normal(0.0, sensors.encoder_noise_rad, measured_ref.shape)
    rig = None if sensors is None else rig_sensors(spec, arm, len(t), options.seed, arm.timestep_s, law.channels)
    return LoopInputs(arm=arm, substeps=arm.substeps(dt), controller=law, measured_reference=measured_ref,
                      reference=ref, start_qpos=arm.rest_qpos(run.reference.start_rad), disturbance=dist,
                      torque_limit_nm=torque_limits(options.torque_limit_nm, spec),
                      delay_samples=options.delay_samples, shape_every=options.shape_every, feedforward=ff,
                      law_template=template, rig=rig, friction_compensation=run.friction_compensation)


def torque_limits(limit_nm, spec):
    """The motors' torque limits of a run: the run's own (one for both joints, or None) and the
    amplifiers' (``spec.actuators``: gear · kt · current limit), the lower per joint."""
    rig = getattr(getattr(spec, "actuators", None), "torque_limit_nm", None)
    if rig is None:
        return limit_nm
    own = np.inf if limit_nm is None else float(limit_nm)
    return tuple(min(own, r) for r in rig)


def run_closed_loops(runs, linear_twin=True, nthread=1) -> list:
    """Run many :class:`ClosedLoopRun` in lock-step (:mod:`flexsim.sim.lockstep`); a
    :class:`RunResult` for each, in order. A run that diverged has ``stable = False``, its trace up
    to then and the reason in ``message``: one arm's divergence never stops the others."""
    inputs = [prepare_run(r) for r in runs]
    traces = run_lockstep(inputs, nthread=nthread)
    return [_finish(r, i, tr, linear_twin) for r, i, tr in zip(runs, inputs, traces)]


def run_closed_loop(spec, arm: MujocoArm, K, reference: Reference, options: RunOptions = RunOptions(),
                    linear_twin=True, feedforward=None, friction_compensation=None) -> RunResult:
    """Run controller K (continuous, inputs e = r − θ [, v_tip]) on the MuJoCo arm: a lock-step
    batch of one (:func:`run_closed_loops`).

    Parameters
    ----------
    spec : ArmSpec
        The arm (for the linear twin and the shapes).
    arm : MujocoArm
        Its MuJoCo model.
    K : control.StateSpace, ControllerMatrices or ControlLaw
        A continuous controller (Tustin-discretized at the run's rate), a discrete one at the
        run's rate, or any :class:`~flexsim.linear.control_laws.ControlLaw`.
    reference : Reference
    options : RunOptions
    linear_twin : bool
        Also simulate the linear FEM loop with the same inputs.
    feedforward : callable, optional
        Motor torques (K, 2) at the sample times, added to the controller's
        (:class:`flexsim.motion.feedforward.RigidFeedforward`).
    friction_compensation : FrictionCompensation, optional
        Coulomb friction compensation at rest, added to the controller's torques on MuJoCo
        (:mod:`flexsim.sim.friction_compensation`).

    Returns
    -------
    RunResult

    Raises
    ------
    SimulationDiverged
        On NaN, MuJoCo's bad-acceleration reset, or runaway tip deflection; ``exc.trace`` is the
        :class:`RunResult` up to that sample (stable = False).

    Examples
    --------
    The recommended controller moves both joints by 0.2 rad in 0.5 s on a 4-segment chain:

    >>> import flexsim as fx
    >>> from flexsim.resources import CONTROLLERS_DIR
    >>> spec = fx.load_arm_spec(fx.MOTORS_ARM_SPEC_PATH)
    >>> K, _ = fx.load_controller(CONTROLLERS_DIR / "recommended.npz")
    >>> arm = fx.MujocoArm.from_spec(spec, segments=4)
    >>> move = fx.Reference((0.0, 0.0), (0.2, 0.2), "quintic", 0.5)
    >>> result = fx.run_closed_loop(spec, arm, K, move, fx.RunOptions(duration_s=1.5))
    >>> result.stable, result.theta.shape, bool(abs(result.reference[-1] - result.theta[-1]).max() < 1e-3)
    (True, (1500, 2), True)
    """
    result = run_closed_loops([ClosedLoopRun(spec, arm, K, reference, options, feedforward, friction_compensation)],
                              linear_twin)[0]
    if not result.stable:
        raise SimulationDiverged(result.message, time_s=result.time_s, trace=result)
    return result


def _finish(run, inputs, trace, linear_twin):
    spec, arm, reference, options = run.spec, inputs.arm, run.reference, run.options
    dt = 1.0 / options.rate_hz
    n = trace.nsamples
    t = np.arange(n) * dt
    ref = reference(t)
    theta, v_tip, tau = trace.theta, trace.v_tip, trace.torque
    every = max(1, int(options.shape_every))
    sel = np.arange(0, n, every)
    shapes = _shapes(arm, trace.shape_qpos)
    law = inputs.controller
    twin = linear_twin and n > 1 and isinstance(law, LinearLaw)        # a general law has no linear twin
    linear, lin_metrics = (_linear_twin(spec, law.matrices, law.channels, reference, options, t, ref,
                                        inputs.feedforward) if twin else ({}, {}))
    metrics = (manoeuvre_metrics(t, theta, v_tip, tau, reference.start_rad, reference.target_rad,
                                 reference.end_time_s) if n > 1 else {})
    stable = trace.failed_at is None
    message = "" if stable else (
        f"the controller's torque at t = {trace.failed_at * dt:.4g} s is not finite (NaN or inf): the run stops "
        f"there (MuJoCo would zero it and go on); the trace up to then is kept"
        if getattr(trace, "reason", "") == "torque" else
        f"closed loop diverged at t = {trace.failed_at * dt:.4g} s (NaN, MuJoCo reset, tip deflection > "
        f"{RUNAWAY_DEFLECTION:g}·L2 or a joint beyond {JOINT_BOUND_RAD:.3g} rad): " + (
            f"the sample rate {options.rate_hz:g} Hz is far too slow for a loop around an arm whose first modes "
            f"ring at tens of Hz (the committed designs run at 500 Hz–1 kHz)" if options.rate_hz < SLOW_RATE_HZ else
            f"the controller destabilizes the arm, or the timestep {arm.timestep_s:g} s is too large for its gains")
        + "; the trace up to then is kept")
    return RunResult(t, ref, theta, v_tip, tau, t[sel], shapes, rigid_shape(spec, theta[sel]), linear, metrics,
                     lin_metrics, stable, message=message, reference_spec=reference, options=options,
                     info={"timestep_s": arm.timestep_s, "substeps": inputs.substeps, "segments": arm.segments,
                           "integrator": mujoco.mjtIntegrator(arm.model.opt.integrator).name[6:].lower()},
                     controller_signals=trace.signals,
                     feedforward=None if inputs.feedforward is None else inputs.feedforward[:n])


def with_linear_twin(result: RunResult, spec, controller) -> RunResult:
    """``result`` (run with ``linear_twin=False``) with its linear FEM twin and the twin's metrics:
    the same numbers as a run with the twin (``flexsim run`` computes it in its recording process)."""
    import dataclasses

    options, reference, t = result.options, result.reference_spec, result.time_s
    law = as_law(controller)
    if len(t) < 2 or not isinstance(law, LinearLaw):
        return result
    law = fresh_law(law, 1.0 / options.rate_hz)
    linear, metrics = _linear_twin(spec, law.matrices, law.channels, reference, options, t, result.reference,
                                   result.feedforward)
    return dataclasses.replace(result, linear=linear, linear_metrics=metrics)


def _linear_twin(spec, Kd, channels, reference, options, t, ref, feedforward=None):
    """The FEM plant under the same sampled controller, reference, disturbance, feedforward and
    delays (the feedforward, planned ahead, is not delayed: it enters as the disturbance does).
    The rig's linear parts are the FEM's (motor lag, viscous friction, the gauges' filter, the
    sensor delay); its noise, quantization, offsets and Coulomb friction are MuJoCo's alone."""
    from flexsim.model.fem import arm_fem          # here: the FEM (and scipy) load only when a twin is asked for

    with np.errstate(over="ignore", invalid="ignore"):           # an unstable twin grows to inf: reported
        fem = arm_fem(spec, reference.start_rad)
        theta_l, v_l, tau_l = simulate_sampled_loop(fem.state_matrices(plant_outputs(channels)), Kd, ref, t[1] - t[0],
                                                    reference.start_rad, channels,
                                                    disturbance=options.disturbance_torque(t) + (
                                                        0.0 if feedforward is None else feedforward[:len(t)]),
                                                    delay_samples=options.delay_samples,
                                                    sensor_delay_samples=spec.sensors.delay_samples)
        if feedforward is not None:                           # the motors' torque: feedback + feedforward
            tau_l = tau_l + feedforward[:len(t)]
        metrics = manoeuvre_metrics(t, theta_l, v_l, tau_l, reference.start_rad, reference.target_rad,
                                    reference.end_time_s)
    return {"theta": theta_l, "v_tip": v_l, "torque": tau_l}, metrics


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

