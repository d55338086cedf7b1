"""The rig's sensors and actuators (flexsim.model.rig, flexsim.model.sensing): each effect against a hand
computation, the linear plant against MuJoCo, and the ideal rig unchanged."""

import math

import mujoco
import numpy as np
import pytest

from flexsim.linear.control_laws import CallableLaw
from flexsim.io.controller_files import load_controller
from flexsim.errors import SpecError
from flexsim.model.fem import arm_fem
from flexsim.linear.linear_loop import controller_channels, simulate_sampled_loop
from flexsim.model.mujoco_arm import MujocoArm
from flexsim.sim.mujoco_loop import ClosedLoopRun, Reference, RunOptions, prepare_run, run_closed_loops
from flexsim.linear.noise_torque import noise_torque_rms
from flexsim.resources import CONTROLLERS_DIR, MODELS_DIR
from flexsim.model.sensing import root_strain_weights
from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, arm_spec_as_dict, arm_spec_from_dict, load_arm_spec

RIG = MODELS_DIR / "two_link_rig.toml"


@pytest.fixture(scope="module")
def motors():
    return load_arm_spec(MOTORS_ARM_SPEC_PATH)


@pytest.fixture(scope="module")
def rig():
    return load_arm_spec(RIG)


def _with(spec, sensors=None, actuators=None):
    d = arm_spec_as_dict(spec)
    d.pop("sensors", None)
    d.pop("actuators", None)
    if sensors:
        d["sensors"] = sensors
    if actuators:
        d["actuators"] = actuators
    return arm_spec_from_dict(d, source=spec.source)


def test_the_ideal_rig_is_todays_arm_bit_for_bit(motors):
    """Sections stating the ideal rig change nothing: the same dict, MJCF, FEM and run."""
    explicit = _with(motors, {"encoder_counts_per_rev": [0, 0], "strain_noise": 0.0, "delay_samples": 0},
                     {"drive": "torque", "gear_ratio": [1, 1], "viscous_nms_rad": 0.0})
    assert explicit == motors and "sensors" not in arm_spec_as_dict(explicit)
    from flexsim.model.mjcf import build_mjcf

    assert build_mjcf(explicit) == build_mjcf(motors)
    K, _ = load_controller(CONTROLLERS_DIR / "recommended.npz")
    arm = MujocoArm.from_spec(motors)
    run = ClosedLoopRun(motors, arm, K, Reference((0.5, 1.0), (0.6, 1.1), "quintic", 0.1), RunOptions(0.15))
    assert prepare_run(run).rig is None                      # the engine's own arithmetic, no stage
    a, b = run_closed_loops([run, ClosedLoopRun(explicit, arm, K, run.reference, run.options)], linear_twin=False)
    assert np.array_equal(a.theta, b.theta) and np.array_equal(a.torque, b.torque)


@pytest.mark.parametrize("body, needle", [
    ({"sensors": {"strain_noise": 0.5}}, "sensors.strain_noise"),
    ({"sensors": {"encoder_counts_per_rev": [2000.5, 1]}}, "whole numbers"),
    ({"sensors": {"delay_samples": -1}}, "sensors.delay_samples"),
    ({"sensors": {"strain_gain": [0.1, 1.0]}}, "sensors.strain_gain"),
    ({"actuators": {"drive": "pwm"}}, "actuators.drive"),
    ({"actuators": {"gear_ratio": [0.5, 1]}}, "actuators.gear_ratio"),
    ({"actuators": {"current_limit_a": 2.0}}, "needs torque_constant_nm_a"),
    ({"actuators": {"drive": "voltage"}}, "needs resistance_ohm"),
    ({"actuators": {"coulomb_nm": [1e-3, 1e-3, 1e-3]}}, "one value per joint"),
    ({"sensors": {"strain_gian": 1.0}}, "unknown key sensors.strain_gian"),
])
def test_bad_rig_values_name_the_key(motors, body, needle):
    d = arm_spec_as_dict(motors)
    for section, values in body.items():
        d[section] = values
    with pytest.raises(SpecError, match=needle.replace(".", r"\.")):
        arm_spec_from_dict(d)


def test_encoder_reading_is_the_count_of_the_angle(rig):
    """At rest at an angle between counts, a law reads round(θ/q)·q, q = 2π/(2000 · 50)."""
    spec = _with(rig, {"encoder_counts_per_rev": [2000, 500]}, {"gear_ratio": [50, 10]})
    seen = []
    law = CallableLaw(lambda t, m: seen.append(m["theta_rad"].copy()) or (0.0, 0.0), name="reader", reads_v_tip=False)
    start = (0.123456789, -0.4321)
    run = ClosedLoopRun(spec, MujocoArm.from_spec(spec), law, Reference(start, start, "quintic", 0.01),
                        RunOptions(0.003))
    run_closed_loops([run], linear_twin=False)
    q = (2 * math.pi / (2000 * 50), 2 * math.pi / (500 * 10))
    expected = [round(a / qi) * qi for a, qi in zip(start, q)]
    assert np.allclose(seen[0], expected, rtol=0, atol=1e-15)
    assert abs(seen[0][0] - start[0]) > 1e-7 and abs(seen[0][0] - start[0]) <= q[0] / 2


def test_coulomb_friction_breaks_away_at_its_torque():
    """The elbow with Coulomb friction f: under 0.8 f it stays put (stiction, not creep); under
    3 f it turns as the frictionless elbow does under 2 f (friction f against its motion, its
    reaction on link 1 like the motor's) — while it turns one way: over the first 10 ms (later,
    link 1's bending makes the elbow's relative velocity swing and the friction with it)."""
    base = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    f = 5e-3
    rough = MujocoArm.from_spec(_with(base, actuators={"coulomb_nm": [0.0, f]}))
    smooth = MujocoArm.from_spec(base)

    def moved(arm, tau, time_s):
        n = int(round(time_s / arm.timestep_s))
        return arm.simulate(np.tile(tau, (n, 1)), arm.timestep_s).theta[-1, 1] - arm.rest_qpos()[arm.elbow]

    assert abs(moved(rough, (0.0, 0.8 * f), 0.2)) < 1e-4 * abs(moved(smooth, (0.0, 0.8 * f), 0.2))
    assert abs(moved(rough, (0.0, 1.2 * f), 0.2)) > 100 * abs(moved(rough, (0.0, 0.8 * f), 0.2))
    assert moved(rough, (0.0, 3 * f), 0.01) == pytest.approx(moved(smooth, (0.0, 2 * f), 0.01), rel=1e-6)


def test_current_loop_lag_has_its_time_constant():
    """A torque step through a 100 Hz current loop reaches 1 − 1/e of itself at T = 1/(2π·100)."""
    base = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    arm = MujocoArm.from_spec(_with(base, actuators={"drive": "current", "current_loop_hz": [100.0, 400.0]}))
    m, d = arm.model, mujoco.MjData(arm.model)
    d.ctrl[:] = (1e-3, 1e-3)
    T, h = (1 / (2 * math.pi * 100), 1 / (2 * math.pi * 400)), m.opt.timestep
    steps = int(round(T[0] / h))
    for _ in range(steps):
        mujoco.mj_step(m, d)
    expected = [1e-3 * (1 - math.exp(-steps * h / Ti)) for Ti in T]
    assert np.allclose(d.act, expected, rtol=1e-9)          # the torque the next step applies
    # the FEM plant carries the same lag: a pole at −1/T per joint
    ev = np.linalg.eigvals(arm_fem(_with(base, actuators={"drive": "current", "current_loop_hz": [100.0, 400.0]}))
                           .state_matrices().A)
    for Ti in T:
        assert np.min(np.abs(ev + 1 / Ti)) < 1e-6 / Ti


def test_root_strain_of_a_bent_link_is_beam_theory():
    """A tip force F bends link 2 (joints held): the gauges read (h/2)·F·L/EI, in MuJoCo (its own
    Jacobian of the force, its hinge springs) and in the FEM."""
    spec = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    arm = MujocoArm.from_spec(spec)
    m, d = arm.model, mujoco.MjData(arm.model)
    d.qpos[:] = arm.rest_qpos()
    mujoco.mj_forward(m, d)
    n, link = arm.segments, spec.link2
    F = 0.02
    tip = m.site(f"link2_s{n + 1}").id
    normal = d.site_xmat[tip].reshape(3, 3)[:, 1]           # the tip's lateral direction
    qfrc = np.zeros(m.nv)
    mujoco.mj_applyFT(m, d, F * normal, np.zeros(3), d.site_xpos[tip], m.site_bodyid[tip], qfrc)
    hinges = [m.joint(f"link2_h{i}").id for i in range(1, n + 1)]
    phi = [qfrc[m.jnt_dofadr[j]] / m.jnt_stiffness[j] for j in hinges]     # small deflection: k φ = Jᵀ F
    w = root_strain_weights(link, n)
    beam = 0.5 * link.thickness_m * F * link.length_m / link.flexural_rigidity_n_m2
    assert w[0] * phi[0] + w[1] * phi[1] == pytest.approx(beam, rel=2e-3)
    fem = arm_fem(spec)
    load = np.zeros(fem.ndof)
    load[fem.coordinate_names.index(f"l2_v{fem.elements_per_link}")] = F
    assert fem.output_rows["strain_root2"] @ fem.static_deflection(load) == pytest.approx(beam, rel=1e-9)
    gained = arm_fem(_with(spec, {"strain_gain": [1.0, 1.1]}))          # a gauge 10 % hot reads 1.1 × that
    assert gained.output_rows["strain_root2"] @ gained.static_deflection(load) == pytest.approx(1.1 * beam, rel=1e-9)
    assert np.array_equal(gained.output_rows["strain_root1"], fem.output_rows["strain_root1"])


def test_mujoco_strain_follows_the_fem_strain_on_a_small_pulse(rig):
    """Joint torques through the rig (lag, friction viscous, gauges' filter): the strain MuJoCo's
    chain gives, read by a law, against the FEM plant's filtered strain outputs under the same
    sampled torques."""
    spec = _with(rig, {"strain_filter_hz": 200.0}, {"drive": "current", "current_loop_hz": [1000.0, 1000.0],
                                                     "viscous_nms_rad": [2e-4, 1e-4]})
    rate, T = 1000.0, 0.3
    t = np.arange(int(rate * T)) / rate
    pulse = np.where(t < 0.1, np.sin(2 * np.pi * t / 0.1), 0.0)[:, None] * np.array([4e-3, 1e-3])
    seen = []
    law = CallableLaw(lambda ts, m: seen.append(m["strain"].copy()) or pulse[int(round(ts * rate))], name="pulse",
                      reads_v_tip=False)
    start = spec.initial_angles_rad
    run = ClosedLoopRun(spec, MujocoArm.from_spec(spec), law, Reference(start, start, "quintic", 0.01),
                        RunOptions(T, rate_hz=rate))
    run_closed_loops([run], linear_twin=False)
    fem = arm_fem(spec)
    P = fem.state_matrices(("theta1", "theta2", "v_tip", "strain_root1", "strain_root2"))
    from flexsim.linear.linear_sim import zoh_discretize

    Phi, Gam = zoh_discretize(P.A, P.B, 1 / rate)
    x, lin = np.zeros(P.A.shape[0]), []
    for u in pulse:
        lin.append(P.C[3:] @ x)
        x = Phi @ x + Gam @ u
    mj = np.array(seen) - np.asarray(spec.sensors.strain_offset) - spec.sensors.strain_noise * 0
    lin = np.array(lin)
    for k in range(2):
        err = np.sqrt(np.mean((mj[:, k] - lin[:, k]) ** 2)) / np.sqrt(np.mean(lin[:, k] ** 2))
        assert err < 0.12, (k, err)


def test_sensor_delay_in_the_twin_is_a_late_reading():
    """The twin's sensor delay: the controller sees θ of d samples ago, the reference now (a hand
    loop of a one-state plant)."""
    from flexsim.model.fem import PlantMatrices

    a, b, dt = -2.0, 3.0, 0.01
    P = PlantMatrices(np.diag([a, a, a]), np.array([[b, 0.0], [0.0, b], [0.0, 0.0]]), np.eye(3))
    Kd = (np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)), np.diag([1.5, 0.7]))
    r = np.ones((30, 2))
    theta, _, _ = simulate_sampled_loop(P, Kd, r, dt, (0.0, 0.0), (), sensor_delay_samples=2)
    phi, gam = math.exp(a * dt), b * (math.exp(a * dt) - 1) / a
    x, out = np.zeros(2), []
    hist = [np.zeros(2), np.zeros(2)]
    for k in range(30):
        out.append(x.copy())
        seen = hist[-2]
        hist.append(x.copy())
        x = phi * x + gam * np.array([1.5, 0.7]) * (r[k] - seen)
    assert np.allclose(theta, out, atol=1e-12)


def test_noise_torque_is_what_mujoco_applies(motors):
    """The linear RMS of the torque encoder noise causes, against the torque MuJoCo's arm gets at
    rest under the same noise (the recommended controller, 1 kHz)."""
    K, _ = load_controller(CONTROLLERS_DIR / "recommended.npz")
    lin = noise_torque_rms(motors, K, 1000.0, run_noise_rad=1e-4)["rms_nm"]
    start = motors.initial_angles_rad
    run = ClosedLoopRun(motors, MujocoArm.from_spec(motors), K, Reference(start, start, "quintic", 0.01),
                        RunOptions(2.0, noise_std_rad=1e-4, seed=11))
    tau = run_closed_loops([run], linear_twin=False)[0].torque[500:]
    assert np.allclose(tau.std(axis=0), lin, rtol=0.1)
    # quantization alone: q²/12 per encoder, half the torque variance of a noise of q/√6
    q = 2 * math.pi / (2000 * 50)
    spec = _with(motors, {"encoder_counts_per_rev": [2000, 2000]}, {"gear_ratio": [50, 50]})
    quant = noise_torque_rms(spec, K, 1000.0)["rms_nm"]
    assert np.allclose(quant, noise_torque_rms(motors, K, 1000.0, run_noise_rad=q / math.sqrt(12))["rms_nm"])


def test_controller_inputs_name_the_channels():
    import control

    K = control.ss(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((2, 0)), np.zeros((2, 4)),
                   inputs=["e1", "e2", "strain_root1", "strain_root2"], outputs=["tau1", "tau2"])
    assert controller_channels(K) == ("strain_root1", "strain_root2")
    bad = control.ss(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((2, 0)), np.zeros((2, 4)),
                     inputs=["e1", "e2", "x", "y"], outputs=["tau1", "tau2"])
    with pytest.raises(SpecError, match="measured channel"):
        controller_channels(bad)
    # a copy of a committed file with its inputs renamed is refused, not run as the original
    from flexsim.io.controller_files import ControllerMatrices

    K3, _ = load_controller(CONTROLLERS_DIR / "recommended.npz")
    for names, needle in ((("e2", "e1", "v_tip"), "first two must be e1, e2"), (("x", "y", "z"), "first two"),
                          (("e1", "e2", "v_tip1"), "measured channel")):
        M = ControllerMatrices(K3.A, K3.B, K3.C, K3.D, names, ("tau1", "tau2"))
        with pytest.raises(SpecError, match=needle):
            controller_channels(M)
    unnamed = control.ss(K3.A, K3.B, K3.C, K3.D)                  # python-control's u[0], u[1], u[2]: v_tip
    assert controller_channels(unnamed) == ("v_tip",)


def test_a_rig_family_edits_the_arm_case_by_case():
    """``rig_variants`` replace the suite arm's keys per case; a case without them keys its rows as
    before the field existed (no 'rig' in its dict)."""
    from flexsim.evaluation.cases import case_setting
    from flexsim.evaluation.suite import load_suite, suite_from_dict

    suite = load_suite(MODELS_DIR / "scenarios" / "rig.toml")
    friction = [c for c in suite.cases if c.family == "rig-friction"]
    assert len(friction) == 8 and len({c.rig for c in friction}) == 4
    spec, arm, _, _ = case_setting(friction[3], suite.arm_spec)
    assert spec.actuators.coulomb_nm == (5e-3, 2.5e-3)
    assert spec.actuators.current_loop_hz == (1000.0, 1000.0)          # the rest is the rig's own
    assert float(arm.model.dof_frictionloss[arm.model.jnt_dofadr[arm.model.joint("shoulder").id]]) == 5e-3
    plain = next(c for c in suite.cases if c.family == "rig-delay")
    assert plain.rig is None and "rig" not in plain.to_dict()
    bad = {"suite": {"name": "x", "arm_spec": "models/two_link_rig.toml"},
           "family": [{"name": "f", "moves_deg": [[[0, 0], [1, 1]]],
                       "rig_variants": [{"actuators": {"coulomb_nm": -1.0}}]}]}
    with pytest.raises(SpecError, match=r"rig_variants\[0\]\.actuators\.coulomb_nm"):
        suite_from_dict(bad)


def test_a_strain_reading_run_does_not_depend_on_its_batch(rig):
    """A controller on the gauges (noise, offset, filter, quantized encoders) gives the same bits
    alone and beside another arm."""
    import control

    K = control.ss(np.diag([-50.0, -50.0]), np.hstack([np.zeros((2, 2)), np.eye(2)]),
                   np.array([[-2e4, 0.0], [0.0, -5e3]]), np.array([[1.0, 0.0, 400.0, 0.0], [0.0, 0.4, 0.0, 100.0]]),
                   inputs=["e1", "e2", "strain_root1", "strain_root2"], outputs=["tau1", "tau2"])
    arm = MujocoArm.from_spec(rig)
    ref = Reference((0.5, 1.0), (0.55, 1.05), "quintic", 0.1)
    a = ClosedLoopRun(rig, arm, K, ref, RunOptions(0.2, noise_std_rad=1e-5, seed=4))
    b = ClosedLoopRun(rig, arm, K, Reference((0.0, 0.5), (0.1, 0.4), "quintic", 0.1), RunOptions(0.3, seed=9))
    alone = run_closed_loops([a], linear_twin=False)[0]
    both = run_closed_loops([b, a], linear_twin=False)[1]
    assert alone.stable and np.array_equal(alone.torque, both.torque) and np.array_equal(alone.theta, both.theta)


def test_arms_with_and_without_the_gauges_filter_share_a_batch(rig):
    """In one batch, an arm whose gauges have no filter reads the same strain as it does alone."""
    import control

    K = control.ss(np.zeros((0, 0)), np.zeros((0, 4)), np.zeros((2, 0)),
                   np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.4, 0.0, 0.0]]),
                   inputs=["e1", "e2", "strain_root1", "strain_root2"], outputs=["tau1", "tau2"])
    plain = _with(rig, {**rig.sensors.to_dict(), "strain_filter_hz": 0.0}, rig.actuators.to_dict())
    arm = MujocoArm.from_spec(rig)
    ref = Reference((0.5, 1.0), (0.55, 1.05), "quintic", 0.1)
    a = ClosedLoopRun(plain, arm, K, ref, RunOptions(0.15, seed=2))
    b = ClosedLoopRun(rig, arm, K, ref, RunOptions(0.15, seed=2))
    alone = run_closed_loops([a], linear_twin=False)[0]
    both = run_closed_loops([b, a], linear_twin=False)
    read = "strain_gauges/strain_root2_read"
    assert np.array_equal(alone.controller_signals[read][1], both[1].controller_signals[read][1])
    assert not np.array_equal(both[0].controller_signals[read][1], both[1].controller_signals[read][1])


def test_a_runs_budget_and_the_amplifiers_limit_the_lower_wins_per_joint():
    """Where the candidates differ: a case's 0.2 N·m budget below the rig's 0.53 N·m amplifiers
    binds; a 1 N·m budget above them does not; without a budget the amplifiers alone, per joint;
    an ideal arm keeps the run's own."""
    from flexsim.sim.mujoco_loop import torque_limits

    rig = load_arm_spec(RIG)
    amp = 50 * 7.1e-3 * 1.5
    np.testing.assert_allclose(torque_limits(0.2, rig), (0.2, 0.2))
    np.testing.assert_allclose(torque_limits(1.0, rig), (amp, amp), rtol=1e-12)
    np.testing.assert_allclose(torque_limits(None, rig), (amp, amp), rtol=1e-12)
    uneven = rig.replace(actuators=rig.actuators.__class__(**{**rig.actuators.__dict__, "current_limit_a": (1.5, 0.5)}))
    np.testing.assert_allclose(torque_limits(0.3, uneven), (0.3, 50 * 7.1e-3 * 0.5), rtol=1e-12)
    assert torque_limits(0.2, load_arm_spec(MOTORS_ARM_SPEC_PATH)) == 0.2


def test_a_delayed_sensor_reads_the_arm_at_rest_until_its_first_reading_arrives():
    """With a delay of d samples the controller reads, at sample k, the sensors of sample k − d;
    before any has arrived (k < d) the arm at rest, as at sample 0 — not zeros (a zero encoder
    reading at θ = (0.5, 1.0) rad would be a 1 rad step in the controller's error). By hand, on a
    sensor stage of two arms with delays 1 and 2."""
    from flexsim.model.sensing import RigSensors, SensorStage

    def rig(delay):
        return RigSensors(quantum_rad=np.zeros(2), strain_qpos=np.array([[0, 1], [2, 3]]),
                          strain_weights=np.array([[1.5, -0.5], [1.5, -0.5]]), strain_offset=np.zeros(2),
                          strain_noise=None, filter_alpha=0.0, delay_samples=delay)
    stage = SensorStage([rig(1), rig(2)], q_off=0, start_states=np.zeros((2, 4)))
    thetas = [np.array([[0.5, 1.0], [0.5, 1.0]]) + 0.1 * k for k in range(4)]
    states = [np.full((2, 4), 1e-3 * (k + 1)) for k in range(4)]
    reads = [stage.read(k, thetas[k], np.zeros((2, 2)), np.zeros((2, 2)), states[k], np.zeros(2)) for k in range(4)]
    for k, (angles, channels) in enumerate(reads):
        for arm, d in ((0, 1), (1, 2)):
            src = max(k - d, 0)                                   # the reading of sample k − d, or sample 0's
            np.testing.assert_allclose(angles[arm], thetas[src][arm], rtol=0, atol=1e-15)
            np.testing.assert_allclose(channels[arm, 1:], [1e-3 * (src + 1)] * 2, rtol=1e-12)   # (1.5 − 0.5) · x


def test_the_sensor_stage_reads_what_each_sensor_makes_by_hand():
    """A batch of two arms, one a full rig (a count, gain, offset, noise, filter), one ideal but read
    through the stage: each reading against its hand computation — the count of the noisy angle,
    the gain times the filtered strain plus offset plus its sample's noise, the filter over a sample's substeps as
    a loop over them; the ideal arm reads its angle and its raw strain untouched by the other's
    count, offset or noise."""
    from flexsim.model.sensing import RigSensors, SensorStage

    S, q, a = 4, 1e-3, 0.3
    noise = np.array([[2e-6, -1e-6], [5e-7, 3e-6], [-4e-6, 1e-6]])
    full = RigSensors(quantum_rad=np.array([q, 2 * q]), strain_qpos=np.array([[0, 1], [2, 3]]),
                      strain_weights=np.array([[1.5, -0.5], [3.0, -1.0]]), strain_offset=np.array([1e-5, -2e-5]),
                      strain_noise=noise, filter_alpha=a, delay_samples=0, strain_gain=np.array([1.1, 0.95]))
    ideal = RigSensors(quantum_rad=np.zeros(2), strain_qpos=full.strain_qpos,
                       strain_weights=np.array([[1.5, -0.5], [3.0, -1.0]]), strain_offset=np.zeros(2),
                       strain_noise=None, filter_alpha=0.0, delay_samples=0)
    x0 = np.array([[1e-4, 2e-4, -1e-4, 3e-4], [1e-4, 2e-4, -1e-4, 3e-4]])
    stage = SensorStage([full, ideal], q_off=0, start_states=x0, substeps=S)

    def raw(x, w):                                         # (1.5 φ1 − 0.5 φ2, 3 φ1 − φ2) by hand
        return np.array([w[0, 0] * x[0] + w[0, 1] * x[1], w[1, 0] * x[2] + w[1, 1] * x[3]])
    y = raw(x0[0], full.strain_weights)                    # the filter at rest
    rng = np.random.default_rng(3)
    for k in range(3):
        sub = rng.normal(0, 1e-4, (2, S, 4))               # the substeps' states of this sample
        stage.substeps(sub, np.array([0, 1]))
        for i in range(S):                                 # the filter, one substep at a time
            y = (1 - a) * y + a * raw(sub[0, i], full.strain_weights)
        theta, ref, mref = rng.normal(0, 1, (3, 2, 2))
        X = sub[:, -1]
        angles, channels = stage.read(k, theta, ref, mref, X, np.array([7e-3, 8e-3]))
        seen = theta + (ref - mref)                         # the run's encoder noise: r − r_measured
        np.testing.assert_allclose(angles[0], np.round(seen[0] / [q, 2 * q]) * [q, 2 * q], rtol=0, atol=1e-15)
        np.testing.assert_array_equal(angles[1], seen[1])
        np.testing.assert_allclose(channels[0, 1:], full.strain_gain * y + full.strain_offset + noise[k], rtol=1e-12,
                                   atol=1e-18)
        np.testing.assert_allclose(channels[1, 1:], raw(X[1], ideal.strain_weights), rtol=1e-12, atol=1e-18)
        assert channels[:, 0].tolist() == [7e-3, 8e-3]      # v_tip passes through


def test_rig_sensors_take_their_hinges_filter_and_seeded_noise_from_the_spec(rig):
    """What a run's sensors are made of, against their definitions: the first two hinges of each
    link (by MuJoCo's own names), the filter's step 1 − exp(−h/T), the gauges' noise N(0, σ) per
    sample and link drawn from the run's seed plus ``seed_offset``; none without noise; and the
    strain a recording or `compare` reads (``RigSensors.strain``) is w₁φ₁ + w₂φ₂."""
    from flexsim.model.sensing import rig_sensors

    spec = _with(rig, sensors={"strain_noise": 2e-6, "strain_filter_hz": 200.0, "seed_offset": 11})
    arm = MujocoArm.from_spec(spec, 10)
    m, h = arm.model, 1e-4
    r = rig_sensors(spec, arm, 50, 5, h, ["v_tip", "strain_root1", "strain_root2"])
    assert r.strain_qpos.tolist() == [[int(m.jnt_qposadr[m.joint(f"link{k}_h{i}").id]) for i in (1, 2)]
                                      for k in (1, 2)]
    assert r.filter_alpha == pytest.approx(1 - math.exp(-h * 2 * math.pi * 200.0), rel=1e-12)
    np.testing.assert_array_equal(r.strain_noise, np.random.default_rng(5 + 11).normal(0.0, 2e-6, (50, 2)))
    quiet = rig_sensors(_with(rig, sensors={"strain_filter_hz": 200.0}), arm, 50, 5, h, ["strain_root1"])
    assert quiet.strain_noise is None
    qpos = np.random.default_rng(1).normal(0, 1e-3, m.nq)
    w = r.strain_weights
    by_hand = [w[k, 0] * qpos[r.strain_qpos[k, 0]] + w[k, 1] * qpos[r.strain_qpos[k, 1]] for k in (0, 1)]
    np.testing.assert_allclose(r.strain(qpos), by_hand, rtol=1e-12)


def test_noise_torque_with_a_delay_and_from_the_gauges_is_what_mujoco_applies(rig):
    """The two paths the first noise-torque test leaves out, each against MuJoCo at rest under the
    same noise: a one-sample computation delay (the recommended controller, encoder noise), and a
    controller reading the gauges with only the gauges' noise (rig_robust on the rig without
    Coulomb friction, whose stick would make the loop nonlinear). The spec's encoder noise and a
    run's add as variances; an unstable loop has no stationary torque (inf per joint)."""
    import control

    motors = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    K, _ = load_controller(CONTROLLERS_DIR / "recommended.npz")
    start = motors.initial_angles_rad
    lin = noise_torque_rms(motors, K, 1000.0, delay_samples=1, run_noise_rad=1e-4)["rms_nm"]
    run = ClosedLoopRun(motors, MujocoArm.from_spec(motors), K, Reference(start, start, "quintic", 0.01),
                        RunOptions(1.2, noise_std_rad=1e-4, seed=5, delay_samples=1))
    tau = run_closed_loops([run], linear_twin=False)[0].torque[300:]
    np.testing.assert_allclose(tau.std(axis=0), lin, rtol=0.1)
    gauges = _with(rig, {"strain_noise": 2e-6}, {**arm_spec_as_dict(rig)["actuators"], "coulomb_nm": [0.0, 0.0]})
    Ks, _ = load_controller(CONTROLLERS_DIR / "rig_robust.npz")
    lin_s = noise_torque_rms(gauges, Ks, 1000.0)["rms_nm"]
    run = ClosedLoopRun(gauges, MujocoArm.from_spec(gauges), Ks, Reference(start, start, "quintic", 0.01),
                        RunOptions(1.2, seed=5))
    tau = run_closed_loops([run], linear_twin=False)[0].torque[300:]
    np.testing.assert_allclose(tau.std(axis=0), lin_s, rtol=0.1)
    both = noise_torque_rms(_with(motors, {"encoder_noise_rad": 3e-4}), K, 1000.0, run_noise_rad=4e-4)["rms_nm"]
    np.testing.assert_allclose(both, noise_torque_rms(motors, K, 1000.0, run_noise_rad=5e-4)["rms_nm"], rtol=1e-12)
    for gain in (50.0, 0.05):             # far from and barely past the unit circle (|z| just above 1)
        bad = control.ss([], [], [], -gain * np.eye(2), inputs=["e1", "e2"], outputs=["tau1", "tau2"])
        r = noise_torque_rms(motors, bad, 1000.0, run_noise_rad=1e-4)
        assert r["stable"] is False and r["rms_nm"] == [math.inf, math.inf]


class _ReadsAccelerometers(CallableLaw):
    @property
    def channels(self):
        return ("accel_tip1", "accel_tip2")


@pytest.mark.parametrize("actuators, sensors", [
    ({"viscous_nms_rad": [2e-4, 1e-4]}, {"accelerometer_filter_hz": 200.0}),                  # torque drive, filtered
    ({"drive": "current", "current_loop_hz": [1000.0, 1000.0]}, {}),                          # the lag: no filter needed
])
def test_mujoco_tip_accelerometers_follow_the_fem_on_a_small_pulse(rig, actuators, sensors):
    """Each link's tip accelerometer (MuJoCo's, at the tip site, its lateral axis) read by a law
    against the FEM plant's accel_tip outputs (q̈ rows of the tips' lateral displacement) under the
    same sampled torques, with the bias added by the sensor stage."""
    spec = _with(rig, {"accelerometers": [True, True], "accelerometer_bias_m_s2": [0.05, -0.02], **sensors}, actuators)
    rate, T = 1000.0, 0.3
    t = np.arange(int(rate * T)) / rate
    pulse = np.where(t < 0.1, np.sin(2 * np.pi * t / 0.1), 0.0)[:, None] * np.array([4e-3, 1e-3])
    seen = []
    law = _ReadsAccelerometers(lambda ts, m: seen.append(m["accel_m_s2"].copy()) or pulse[int(round(ts * rate))],
                               name="pulse", reads_v_tip=False)
    start = spec.initial_angles_rad
    run = ClosedLoopRun(spec, MujocoArm.from_spec(spec), law, Reference(start, start, "quintic", 0.01),
                        RunOptions(T, rate_hz=rate))
    result = run_closed_loops([run], linear_twin=False)[0]
    P = arm_fem(spec).state_matrices(("theta1", "theta2", "v_tip", "accel_tip1", "accel_tip2"))
    from flexsim.linear.linear_sim import zoh_discretize

    Phi, Gam = zoh_discretize(P.A, P.B, 1 / rate)
    x, lin = np.zeros(P.A.shape[0]), []
    for u in pulse:
        lin.append(P.C[3:] @ x)
        x = Phi @ x + Gam @ u
    mj, lin = np.array(seen) - np.array([0.05, -0.02]), np.array(lin)
    for k in range(2):
        err = np.sqrt(np.mean((mj[:, k] - lin[:, k]) ** 2)) / np.sqrt(np.mean(lin[:, k] ** 2))
        assert err < 0.08, (k, err)
    assert result.controller_signals["accelerometers/accel_tip2_read"][0] == "m/s²"


def test_the_fem_acceleration_is_the_second_derivative_of_the_tip_displacement(rig):
    """accel_tip{k} (a q̈ row with the torques' feedthrough, here through the current loop's lag
    states) equals the second time derivative of lateral_tip{k} along a response, to the finite
    difference's accuracy."""
    spec = _with(rig, {"accelerometers": [True, True]}, {"drive": "current", "current_loop_hz": [1000.0, 1000.0]})
    P = arm_fem(spec).state_matrices(("lateral_tip1", "lateral_tip2", "accel_tip1", "accel_tip2"))
    from flexsim.linear.linear_sim import zoh_discretize

    h = 2e-6
    Phi, Gam = zoh_discretize(P.A, P.B, h)
    x, y = np.zeros(P.A.shape[0]), []
    for k in range(6000):
        u = np.array([3e-3, -1e-3]) if k * h < 0.006 else np.zeros(2)
        y.append(P.C @ x)
        x = Phi @ x + Gam @ u
    y = np.array(y)
    second = (y[2:, :2] - 2 * y[1:-1, :2] + y[:-2, :2]) / h ** 2
    for k in range(2):
        scale = np.abs(y[1:-1, 2 + k]).max()
        assert np.abs(second[:, k] - y[1:-1, 2 + k]).max() < 2e-3 * scale, k


def test_accelerometers_are_refused_where_they_cannot_be_read(rig):
    torque_drive = _with(rig, {"accelerometers": [False, True]}, {"drive": "torque"})
    with pytest.raises(SpecError, match="accelerometer_filter_hz"):
        arm_fem(torque_drive).state_matrices(("theta1", "theta2", "v_tip", "accel_tip2"))
    d = arm_spec_as_dict(rig)
    d["sensors"] = {**d["sensors"], "accelerometers": [1, 0]}
    with pytest.raises(SpecError, match=r"sensors\.accelerometers = \[1, 0\]"):
        arm_spec_from_dict(d)
    no_accel = _with(rig, {"accelerometer_filter_hz": 200.0}, {"drive": "current", "current_loop_hz": [1e3, 1e3]})
    law = _ReadsAccelerometers(lambda ts, m: (0.0, 0.0), name="reader", reads_v_tip=False)
    start = no_accel.initial_angles_rad
    run = ClosedLoopRun(no_accel, MujocoArm.from_spec(no_accel), law, Reference(start, start, "quintic", 0.01),
                        RunOptions(0.01))
    with pytest.raises(SpecError, match="no accelerometer on link 1's tip"):
        run_closed_loops([run], linear_twin=False)
