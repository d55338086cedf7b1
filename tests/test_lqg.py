"""The LQG yardstick against scipy's Riccati solver, the separation principle, scipy's bilinear
discretization, and the spec's own full-order FEM at the loop it was designed for."""

import json

import numpy as np
import pytest
import scipy.signal

from flexsim.cli import main
from flexsim.errors import SpecError
from flexsim.model.fem import arm_fem
from flexsim.linear.linear_loop import controller_layout, measurement_matrices
from flexsim.linear.linear_sim import zoh_discretize
from flexsim.linear.loop_analysis import analyze_loop, loop_matrices, sampled_loop_matrix
from flexsim.design.lqg import LqgWeights, lqg_controller, lqg_design
from flexsim.tustin import inverse_tustin
from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec

RATE = 1000.0


@pytest.fixture(scope="module")
def motors():
    return load_arm_spec(MOTORS_ARM_SPEC_PATH)


@pytest.fixture(scope="module")
def fem(motors):
    return arm_fem(motors)


@pytest.mark.parametrize("delay", [0, 1])
def test_gains_equal_slicot_riccati_solutions(fem, delay):
    """LQR and Kalman gains against SLICOT's (python-control's dlqr / dlqe). SLICOT's solution is
    the less accurate one here (Riccati residual 3e-8 against scipy's 1e-14, rigid modes at
    z = 1), which sets the tolerance."""
    import control

    w = LqgWeights()
    d = lqg_design(fem, RATE, delay, True, w, flexible_modes=6)
    Q = np.vstack([w.theta_per_rad * d.Cm[:2], w.tip_per_m * d.Cm[2:3]])
    Q = Q.T @ Q
    Kr = control.dlqr(d.Phi, d.Gam, (Q + Q.T) / 2, np.eye(2) / w.torque_scale_nm ** 2)[0]
    np.testing.assert_allclose(d.Kr, Kr, rtol=1e-4, atol=1e-6 * np.abs(Kr).max())
    n = d.Phi.shape[0]
    Gw = np.vstack([zoh_discretize(*_modal(fem, d), 1.0 / RATE)[1], np.zeros((delay * 2, 2))])
    W = w.torque_noise_nm ** 2 * RATE * Gw @ Gw.T
    V = np.diag([w.encoder_noise_rad ** 2] * 2 + [w.tip_noise_m ** 2])
    Lp = control.dlqe(d.Phi, np.eye(n), d.Cm, (W + W.T) / 2 + 1e-18 * np.eye(n), V)[0]
    np.testing.assert_allclose(d.Lp, Lp, rtol=1e-4, atol=1e-6 * np.abs(Lp).max())
    assert np.abs(np.linalg.eigvals(d.Phi - d.Gam @ d.Kr)).max() < 1
    assert np.abs(np.linalg.eigvals(d.Phi - d.Lp @ d.Cm)).max() < 1


def _modal(fem, d):
    from flexsim.design.weighted import DesignSpec, arm_plant

    P = arm_plant(fem, DesignSpec(modal_damping_ratio=0.0, flexible_modes=d.flexible_modes), d.flexible_modes)
    return np.asarray(P.A), np.asarray(P.B)


@pytest.mark.parametrize("delay", [0, 1])
def test_separation_principle_on_the_design_model(fem, delay):
    """The designed controller on its own model: closed-loop poles = regulator ∪ estimator poles."""
    d = lqg_design(fem, RATE, delay, True, flexible_modes=6)
    Ad, Bd, Cd, Dd = d.discrete
    S = np.diag([-1.0, -1.0, 1.0])            # the controller reads (e, v_tip) = S (y deviation)
    n = d.Phi.shape[0]
    Acl = np.block([[d.Phi + d.Gam @ Dd @ S @ d.Cm, d.Gam @ Cd], [Bd @ S @ d.Cm, Ad]])
    ev = np.sort_complex(np.linalg.eigvals(Acl))
    ref = np.sort_complex(np.concatenate([np.linalg.eigvals(d.Phi - d.Gam @ d.Kr),
                                          np.linalg.eigvals(d.Phi - d.Lp @ d.Cm)]))
    assert ev.shape == (2 * n,)
    for z in ref:
        assert np.min(np.abs(ev - z)) < 1e-6


def test_inverse_tustin_is_undone_by_scipy_bilinear():
    rng = np.random.default_rng(5)
    Ad = rng.normal(size=(6, 6)) * 0.2
    Bd, Cd, Dd = rng.normal(size=(6, 3)), rng.normal(size=(2, 6)), rng.normal(size=(2, 3))
    A, B, C, D = inverse_tustin(Ad, Bd, Cd, Dd, 1e-3)
    back = scipy.signal.cont2discrete((A, B, C, D), 1e-3, method="bilinear")[:4]
    for x, y in zip(back, (Ad, Bd, Cd, Dd)):
        np.testing.assert_allclose(x, y, atol=1e-9)


@pytest.mark.parametrize("delay", [0, 1])
def test_designed_loop_is_the_run_loop_on_the_full_order_fem(motors, fem, delay):
    """The stored continuous controller, Tustin-sampled at the design rate as the runs do, closes
    the same loop on the full-order FEM as the discrete design itself; and that loop is stable
    (the modes left out above four times Nyquist do not spill over)."""
    K, info = lqg_controller(fem, RATE, delay)
    assert info["flexible_modes"] < fem.modes.omega_rad_s.size
    d = lqg_design(fem, RATE, delay)
    A, B, C = fem.state_matrices(("theta1", "theta2", "v_tip"))
    Phi, Gam = zoh_discretize(np.asarray(A), np.asarray(B), 1.0 / RATE)
    Cm, _ = measurement_matrices(np.asarray(C), controller_layout(K))
    direct = np.linalg.eigvals(sampled_loop_matrix(Phi, Gam, Cm, d.discrete, delay))
    via_run = np.linalg.eigvals(loop_matrices(fem.state_space(), K, RATE, delay))
    np.testing.assert_allclose(np.sort(np.abs(direct)), np.sort(np.abs(via_run)), atol=1e-7)
    an = analyze_loop(motors, K, RATE, fem=fem, delay_samples=delay)
    assert an.stable and an.max_pole_real < -1.0


def test_synth_lqg_cli(tmp_path, capsys):
    out = tmp_path / "lqg.npz"
    assert main(["synth", "--method", "lqg", "--reads", "theta", "--delay-samples", "0", "--out", str(out),
                 "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["method"] == "lqg" and rec["lqg"]["delay_samples"] == 0
    assert rec["lqg"]["design_loop"]["stable"]
    assert [c["total"] for c in rec["grid_check"]] == [132, 132, 132]
    saved = json.loads(out.with_suffix(".json").read_text())
    assert saved["inputs"] == ["e1", "e2"]
    assert main(["synth", "--method", "lqg", "--terms", "3", "--out", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert "--terms does not apply to --method lqg" in err and err.count("\n") == 1


def test_a_file_name_with_dots_is_a_controller_name(tmp_path):
    """`--out runs/lqg.v2.npz`: python-control refuses '.' in a system name; the synthesis must
    not fail at the end over it."""
    from flexsim.design.arm_synthesis import system_name
    from flexsim.design.collocated import CollocatedStructure

    assert system_name("lqg.v2 final") == "K_lqg_v2_final"
    st = CollocatedStructure(1, 0.3, 2000.0)
    assert st.controller(st.initial(None), name=system_name("robust.v2")).name == "K_robust_v2"
    out = tmp_path / "lqg.v2.npz"
    assert main(["synth", "--method", "lqg", "--reads", "theta", "--out", str(out)]) == 0
    assert out.is_file()


def test_an_lqg_reading_the_strain_gauges_holds_the_rig_and_damps_its_first_mode(tmp_path, capsys):
    """A rig without a tip sensor: the LQG reads the encoders and both root gauges. Its Kalman
    gain is SLICOT's for the strain rows (the gauges' noise in V), its inputs name the gauges, and
    on the rig's own full-order FEM (motor lag, gauge filter, friction's viscous part), sampled with
    the delay it was made for, the loop is stable and damps mode 1 beyond the rig's own damping."""
    import control

    from flexsim.resources import MODELS_DIR
    from flexsim.design.strain_structure import STRAIN_CHANNELS

    rig = load_arm_spec(MODELS_DIR / "two_link_rig.toml")
    rfem = arm_fem(rig)
    w = LqgWeights()
    d = lqg_design(rfem, RATE, 1, weights=w, flexible_modes=6, channels=STRAIN_CHANNELS)
    assert d.Cm.shape[0] == 4
    n = d.Phi.shape[0]
    Gw = np.vstack([zoh_discretize(*_modal(rfem, d), 1.0 / RATE)[1], np.zeros((2, 2))])
    W = w.torque_noise_nm ** 2 * RATE * Gw @ Gw.T
    V = np.diag([w.encoder_noise_rad ** 2] * 2 + [w.strain_noise ** 2] * 2)
    Lp = control.dlqe(d.Phi, np.eye(n), d.Cm, (W + W.T) / 2 + 1e-18 * np.eye(n), V)[0]
    np.testing.assert_allclose(d.Lp, Lp, rtol=1e-4, atol=1e-6 * np.abs(Lp).max())
    K, _ = lqg_controller(rfem, RATE, 1, channels=STRAIN_CHANNELS)
    assert list(K.input_labels) == ["e1", "e2", "strain_root1", "strain_root2"]
    loop = analyze_loop(rig, K, RATE, fem=rfem, delay_samples=1)
    assert loop.stable
    open_zeta = rfem.modes.damping_ratio[0]
    assert loop.to_dict()["zeta_flex"][0] > 5 * open_zeta                  # 0.068 against the rig's 0.006
    with pytest.raises(SpecError, match="each once"):
        lqg_design(rfem, RATE, 1, channels=("strain_root1", "strain_root1"))
    assert main(["synth", "--method", "lqg", "--reads", "theta+strain", "--config", str(MODELS_DIR / "two_link_rig.toml"),
                 "--out", str(tmp_path / "l.npz"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["verification"]["sampled"]["stable"] is True
