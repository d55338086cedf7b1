"""The MuJoCo arm against the FEM model where linear theory holds, and against mechanics itself."""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from flexsim.linear.compare import compare_modes, compare_response
from flexsim.errors import SimulationDiverged, SpecError
from flexsim.model.fem import arm_fem
from flexsim.model.mjcf import build_mjcf
from flexsim.model.mujoco_arm import MujocoArm

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def arm10(paper_spec):
    return MujocoArm.from_spec(paper_spec, 10)


@pytest.fixture(scope="module")
def fem10(paper_spec):
    return arm_fem(paper_spec, elements=10)


def test_committed_model_is_a_fresh_build(paper_spec):
    committed = (ROOT / "models" / "two_link.xml").read_text()
    assert committed == build_mjcf(paper_spec), "models/two_link.xml is stale: run flexsim model build"
    model = mujoco.MjModel.from_xml_path(str(ROOT / "models" / "two_link.xml"))
    assert model.nu == 2 and model.nv == 22


def test_build_is_pure(paper_spec):
    assert build_mjcf(paper_spec, 6) == build_mjcf(paper_spec, 6)


def test_masses_and_geometry_match_the_spec(paper_spec, arm10):
    m = arm10.model
    link_mass = [sum(m.body_mass[m.body(f"link{k}_p{i}").id] for i in range(11)) for k in (1, 2)]
    np.testing.assert_allclose(link_mass, [paper_spec.link1.mass_kg, paper_spec.link2.mass_kg], rtol=1e-12)
    # The tip of the straight arm lies at L1 + L2 along the x axis at zero angles.
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    np.testing.assert_allclose(d.site_xpos[m.site("link2_s11").id], [0.6, 0.0, 0.0], atol=1e-12)
    # Hinge stiffness k = EI/ℓ.
    assert m.jnt_stiffness[m.joint("link1_h3").id] == pytest.approx(paper_spec.link1.flexural_rigidity_n_m2 / 0.03)


# Measured: within 0.04 % (10 segments) and 0.006 % (20); the tolerances are 2-3× that.
@pytest.mark.parametrize("segments,tolerance", [(10, 1e-3), (20, 2e-4)])
def test_first_four_frequencies_agree_with_fem(paper_spec, fem10, segments, tolerance):
    arm = MujocoArm.from_spec(paper_spec, segments)
    # Reference: a converged FEM model, so the check measures the chain, not the FEM's own error.
    reference = fem10 if segments == 10 else arm_fem(paper_spec, elements=20)
    modes = compare_modes(paper_spec, arm, reference, count=4)
    assert np.all(np.abs(modes.rel_err) < tolerance), modes.rel_err


def test_linearization_inertia_equals_rigid_arm(paper_spec, arm10, fem10):
    lin = arm10.linearize()
    j = [arm10.shoulder, arm10.elbow]
    jf = [0, fem10.coordinate_names.index("theta2")]
    # Boxes carry rotary inertia m(ℓ² + h²)/12; the thickness term is ~1e-5 of the total.
    np.testing.assert_allclose(lin.M[np.ix_(j, j)], fem10.M[np.ix_(jf, jf)], rtol=1e-4)


def test_small_pulse_matches_linear_fem(paper_spec, arm10, fem10):
    r = compare_response(paper_spec, arm10, fem10, amplitude_deg=0.02, duration_s=1.0, shapes=False)
    assert r.joint_excursion_deg.max() < 1.0
    nr = r.nrmse
    # Measured: v_tip 0.41 %, θ1 0.20 %, θ2 0.80 %, root strain 0.12 % / 0.24 %; the bounds are 3× that.
    assert nr["v_tip"] < 0.012 and nr["theta1"] < 0.006 and nr["theta2"] < 0.024, nr
    assert nr["strain_root1"] < 0.0036 and nr["strain_root2"] < 0.0072, nr
    assert np.abs(r.strain_fem).max(axis=0).min() > 1e-7          # both gauges see the pulse


def test_nonlinearity_grows_with_amplitude(paper_spec, arm10, fem10):
    small = compare_response(paper_spec, arm10, fem10, 0.02, 0.5, shapes=False).nrmse["theta2"]
    large = compare_response(paper_spec, arm10, fem10, 2.0, 0.5, shapes=False).nrmse["theta2"]
    assert large > 10 * small


def _free_run(arm, qpos0, duration_s):
    steps = int(duration_s / arm.timestep_s)
    return arm.simulate(np.zeros((steps, 2)), arm.timestep_s, qpos0=qpos0)


def test_energy_is_conserved_without_damping(paper_spec, arm10):
    lin = arm10.linearize()
    q0 = lin.qpos + 0.02 * lin.shapes[:, 0] / np.abs(lin.shapes[:, 0]).max() \
        + 0.01 * lin.shapes[:, 2] / np.abs(lin.shapes[:, 2]).max()
    traj = _free_run(arm10, q0, 1.0)
    e = arm10.energy(traj.qpos[::7], traj.qvel[::7])
    assert e[0] > 0
    # Semi-implicit Euler keeps a bounded O(ωh) oscillation of the energy read at whole steps;
    # drift is the change of its mean from the first to the last tenth of the run.
    tenth = len(e) // 10
    drift = abs(e[-tenth:].mean() / e[:tenth].mean() - 1)
    assert drift < 0.01
    assert np.abs(e / e.mean() - 1).max() < 0.05


def test_damping_beta_gives_beta_omega_over_two(paper_spec):
    beta = 1.5e-4
    arm = MujocoArm.from_spec(paper_spec.replace(stiffness_damping_s=beta), 10)
    lin = arm.linearize()
    omega1 = lin.omega_rad_s[0]
    phi = lin.shapes[:, 0]
    q0 = lin.qpos + 1e-3 * phi / np.abs(phi).max()
    traj = _free_run(arm, q0, 0.3)
    eta = (traj.qpos - lin.qpos) @ lin.M @ phi            # modal coordinate of mode 1
    # Logarithmic decrement over the positive peaks.
    peaks = [i for i in range(1, len(eta) - 1) if eta[i] > eta[i - 1] and eta[i] >= eta[i + 1] and eta[i] > 0]
    t_p, a_p = traj.time_s[peaks], eta[peaks]
    slope = np.polyfit(t_p, np.log(a_p), 1)[0]
    zeta = -slope / omega1
    # Measured: 0.02 % off; 1 % still catches a hinge damping law off by a few per cent.
    assert zeta == pytest.approx(beta * omega1 / 2, rel=0.01)


def test_too_large_timestep_reports_divergence(paper_spec):
    arm = MujocoArm.from_spec(paper_spec, 10, timestep_s=5e-4)   # ≈ 4× the explicit limit
    lin = arm.linearize()
    q0 = lin.qpos + 1e-3 * lin.shapes[:, -1]
    with pytest.raises(SimulationDiverged, match="timestep") as exc:
        _free_run(arm, q0, 0.5)
    assert exc.value.trace is not None and len(exc.value.time_s) < int(0.5 / 5e-4)


def test_bad_build_options(paper_spec):
    with pytest.raises(SpecError, match="segments = 0"):
        build_mjcf(paper_spec, 0)
    with pytest.raises(SpecError, match="integrator = 'Verlet'"):
        build_mjcf(paper_spec, 4, integrator="Verlet")
    with pytest.raises(SpecError, match="timestep_s = -1"):
        build_mjcf(paper_spec, 4, timestep_s=-1)


def test_v_tip_is_measured_in_link2_root_frame(paper_spec, arm10):
    """Bend only link 2's hinges: the sensor equals the analytic chain's tip offset."""
    m = arm10.model
    q = arm10.rest_qpos()
    hinges = [m.joint(f"link2_h{i}").qposadr[0] for i in range(1, 11)]
    q[hinges] = 0.001
    d = mujoco.MjData(m)
    d.qpos[:] = q
    mujoco.mj_forward(m, d)
    _, v_tip, shape = arm10.signals(d.sensordata)
    le = 0.03
    x = (np.arange(1, 11) - 0.5) * le           # hinge positions along link 2
    angles = 0.001 * np.arange(1, 11)
    # Tip: sum of piece vectors after each hinge.
    pieces = np.diff(np.concatenate([x, [0.3]]))
    expected = np.sum(pieces * np.sin(angles))
    assert v_tip == pytest.approx(expected, rel=1e-9)
    assert shape.shape == (2, 12, 2)


def test_missing_model_file(tmp_path):
    with pytest.raises(SpecError, match="not found"):
        MujocoArm.from_file(tmp_path / "none.xml")


def test_extra_inertias_map_the_same_way_in_both_models(paper_spec):
    """Hub, motor armatures, elbow motor and payload: MuJoCo and FEM still agree (20 vs 20)."""
    spec = paper_spec.replace(hub_inertia_kg_m2=2e-3, shoulder_armature_kg_m2=1e-3, elbow_armature_kg_m2=5e-4,
                              elbow_motor_mass_kg=0.08, elbow_motor_inertia_kg_m2=2e-5,
                              payload_mass_kg=0.05, payload_inertia_kg_m2=1e-5)
    fem = arm_fem(spec, elements=20)
    arm = MujocoArm.from_spec(spec, 20)
    modes = compare_modes(spec, arm, fem, count=4)
    assert np.all(np.abs(modes.rel_err) < 0.005), modes.rel_err
    # The extra inertia really entered: frequencies moved by more than the agreement.
    bare = arm_fem(paper_spec, elements=20).modes.frequencies_hz[:4]
    assert np.all(np.abs(modes.fem_hz / bare - 1) > 0.02)
    j = [arm.shoulder, arm.elbow]
    jf = [0, fem.coordinate_names.index("theta2")]
    np.testing.assert_allclose(arm.linearize().M[np.ix_(j, j)], fem.M[np.ix_(jf, jf)], rtol=1e-3)


def test_gravity_option_acts_in_the_plane(paper_spec):
    arm = MujocoArm.from_spec(paper_spec.replace(gravity=True), 4)
    assert np.allclose(arm.model.opt.gravity, [0, -9.81, 0])
    assert np.allclose(MujocoArm.from_spec(paper_spec, 4).model.opt.gravity, 0)


def test_simulate_with_several_physics_steps_per_sample(paper_spec):
    """A sample period spanning several physics steps: one row per sample, at the sample times,
    and the same motion as one step per sample with the torque repeated."""
    from flexsim.model.mujoco_arm import MujocoArm

    arm = MujocoArm.from_spec(paper_spec)
    h = arm.timestep_s
    tau = np.zeros((50, 2))
    tau[:10, 0] = 1e-3
    coarse = arm.simulate(tau, 4 * h)
    np.testing.assert_allclose(coarse.time_s, np.arange(50) * 4 * h, rtol=0, atol=1e-12)
    fine = arm.simulate(np.repeat(tau, 4, axis=0), h)
    np.testing.assert_allclose(coarse.theta, fine.theta[::4], rtol=0, atol=1e-12)


def test_ten_segment_chain_with_a_payload(paper_spec):
    """With a 0.1 kg payload the 10-segment chain keeps the first four modes within 0.2 % of the
    FEM and is 0.6 % / 1.5 % off on modes 5 and 6 (README); 20 segments cut the error 3-4×."""
    from flexsim.linear.compare import compare_modes
    from flexsim.model.fem import arm_fem
    from flexsim.model.mujoco_arm import MujocoArm

    spec = paper_spec.replace(payload_mass_kg=0.1, payload_inertia_kg_m2=1e-5)
    errs = {n: np.abs(compare_modes(spec, MujocoArm.from_spec(spec, n), arm_fem(spec, elements=n)).rel_err)
            for n in (10, 20)}
    assert np.all(errs[10][:4] < 2e-3)
    assert np.all(errs[10][4:6] < 2e-2) and errs[10][5] > 1e-2       # the stated 1.5 %, not hidden
    assert np.all(errs[20][4:6] < errs[10][4:6] / 3)


@pytest.mark.parametrize("variant", ["motors", "gravity, payload, hub, odd angles", "paper, 3 segments"])
def test_the_timestep_rules_chain_is_mujocos_own_linearization(paper_spec, variant):
    """flexsim.model.chain computes the chain's M and K from the spec alone; MuJoCo (mj_fullM, central
    differences of its forces) is the truth. The automatic timestep rests on it."""
    import dataclasses

    from flexsim.model.chain import chain_matrices, chain_max_omega_rad_s
    from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec

    motors = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    spec, n = {"motors": (motors, 6),
               "gravity, payload, hub, odd angles": (dataclasses.replace(
                   motors.variant(0.15, 0.8, 2e-4, 0.7, 3e-5), gravity=True, initial_angles_rad=(-2.0, 2.5)), 5),
               "paper, 3 segments": (paper_spec, 3)}[variant]
    lin = MujocoArm.from_xml(build_mjcf(spec, n, timestep_s=1e-5)).linearize()
    M, K = chain_matrices(spec, n)
    np.testing.assert_allclose(M, lin.M, rtol=0, atol=1e-12 * np.abs(lin.M).max())
    np.testing.assert_allclose(K, lin.K, rtol=0, atol=1e-9 * np.abs(lin.K).max())
    if spec.gravity:
        assert np.abs(K[:2, :2]).max() > 0.01                   # the gravity terms are there, and right
    assert chain_max_omega_rad_s(spec, n) == pytest.approx(lin.omega_rad_s.max(), rel=1e-9)


def test_the_mjcf_generator_does_not_import_the_simulator():
    import subprocess
    import sys

    code = ("import sys; from flexsim.model.mjcf import build_mjcf; from flexsim.model.spec import load_arm_spec; "
            "build_mjcf(load_arm_spec()); print('mujoco' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.stdout.strip() == "False", out.stderr[-500:]
