"""Disk and delay margins and the sensitivities of the sampled loop, against python-control's own
disk margins (SLICOT AB13MD on its own feedback interconnection), against the poles of the loop
closed with whole samples of extra delay or scaled gains, and against python-control's loop
closures for S, T and KS."""

import json
import math

import control
import numpy as np
import pytest
from slycot import ab13md

from flexsim.cli import main
from flexsim.io.controller_files import load_controller
from flexsim.model.fem import arm_fem
from flexsim.linear.linear_loop import discretize_controller, measurement_matrices
from flexsim.linear.linear_sim import zoh_discretize
from flexsim.linear.loop_analysis import GridSpec, analyze_loop, robustness_grid, sampled_loop_matrix
from flexsim.linear.margins import _mu_diag2, frequency_grid, loop_margins, sampled_loop, sensitivities
from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec

RATE = 1000.0


@pytest.fixture(scope="module")
def motors():
    return load_arm_spec(MOTORS_ARM_SPEC_PATH)


@pytest.fixture(scope="module")
def robust():
    return load_controller("controllers/robust.npz")[0]


def _poles_s(spec, K, delay):
    an = analyze_loop(spec, K, RATE, delay_samples=delay)
    return np.log(an.poles.astype(complex)) * RATE


def test_mu_closed_form_equals_slicot_ab13md():
    rng = np.random.default_rng(3)
    M = rng.normal(size=(40, 2, 2)) + 1j * rng.normal(size=(40, 2, 2))
    M[0, 0, 1] = 0.0                                          # a triangular one: μ = max |m_ii|
    ref = [ab13md(m, np.array([1, 1]), np.array([2, 2]))[0] for m in M]
    np.testing.assert_allclose(_mu_diag2(M), ref, rtol=1e-6)
    assert _mu_diag2(M[:1])[0] == pytest.approx(max(abs(M[0, 0, 0]), abs(M[0, 1, 1])), rel=1e-12)


@pytest.mark.parametrize("delay", [0, 1])
def test_disk_margin_equals_python_control(motors, robust, delay):
    loop = sampled_loop(arm_fem(motors), robust, RATE, delay)
    omega = frequency_grid(RATE, np.concatenate([loop.poles_s, _poles_s(motors, robust, delay)]), points=300, per_pole=9)
    ours = loop_margins(loop, omega=omega)
    # python-control: L from its own interconnection of the discrete plant, controller and delay
    z1 = control.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]], 1.0 / RATE)
    L = -(loop.controller * loop.measured)
    if delay:
        L = control.append(z1, z1) * L
    dm, dgm, dpm = control.disk_margins(L, omega)
    assert ours.disk_margin == pytest.approx(dm, rel=1e-6)
    assert ours.disk_gain_margin_db == pytest.approx(dgm, rel=1e-6)
    assert ours.disk_phase_margin_deg == pytest.approx(dpm, rel=1e-6)


def test_delay_margin_against_poles_with_whole_samples_of_delay(motors, robust):
    """The recommended design's delay margin (beyond none) lies between the whole-sample delays
    its sampled loop holds and the first it does not; one sample of delay leaves one sample less."""
    m0 = loop_margins(sampled_loop(arm_fem(motors), robust, RATE, 0), _poles_s(motors, robust, 0))
    m1 = loop_margins(sampled_loop(arm_fem(motors), robust, RATE, 1), _poles_s(motors, robust, 1))
    d = math.floor(m0.delay_margin_samples)
    assert d >= 1                                             # the one-sample computation delay
    assert analyze_loop(motors, robust, RATE, delay_samples=d).stable
    assert not analyze_loop(motors, robust, RATE, delay_samples=d + 1).stable
    assert m1.delay_margin_s == pytest.approx(m0.delay_margin_s - 1.0 / RATE, rel=1e-6)


def test_disk_gain_margin_is_held_by_the_sampled_loop(motors, robust):
    """Both torques scaled by any gain inside the disk-based gain margin: the loop stays stable;
    the disk margin is a guarantee, so the real gain margin can only be larger."""
    fem = arm_fem(motors)
    m = loop_margins(sampled_loop(fem, robust, RATE, 1), _poles_s(motors, robust, 1))
    A, B, C = fem.state_matrices(("theta1", "theta2", "v_tip"))
    Phi, Gam = zoh_discretize(A, B, 1.0 / RATE)
    Cm, _ = measurement_matrices(C, True)
    Ad, Bd, Cd, Dd = discretize_controller(robust, RATE)
    g = 10 ** (0.99 * m.disk_gain_margin_db / 20)
    for scale in ((g, g), (1 / g, 1 / g), (g, 1 / g), (1 / g, g)):
        S = np.diag(scale)
        Acl = sampled_loop_matrix(Phi, Gam, Cm, (Ad, Bd, S @ Cd, S @ Dd), 1)
        assert np.abs(np.linalg.eigvals(Acl)).max() < 1.0, scale


def test_sensitivities_equal_the_output_loop_closed_directly(motors):
    """S, T, KS from the reference against the loop broken at the angles instead of the torques,
    S = (I + G_θ z⁻¹ K)⁻¹ from dense solves at each frequency, for a controller that reads θ only."""
    K = load_controller("controllers/pd.npz")[0]
    loop = sampled_loop(arm_fem(motors), K, RATE, 1)
    omega = np.array([0.5, 7.0, 60.0, 240.0, 1300.0, 3000.0])
    ours = sensitivities(loop, omega)
    Phi, Gam, C = (np.asarray(M) for M in (loop.plant.A, loop.plant.B, loop.plant.C))
    Ad, Bd, Cd, Dd = (np.asarray(M) for M in (loop.controller.A, loop.controller.B, loop.controller.C, loop.controller.D))
    for i, w in enumerate(omega):
        z = np.exp(1j * w / RATE)
        G = C[:2] @ np.linalg.solve(z * np.eye(Phi.shape[0]) - Phi, Gam) / z      # applied one sample late
        Kz = Cd @ np.linalg.solve(z * np.eye(Ad.shape[0]) - Ad, Bd) + Dd
        S = np.linalg.inv(np.eye(2) + G @ Kz)
        KS = Kz @ S
        for key, ref in (("S", S), ("KS", KS), ("T", G @ KS)):
            assert np.abs(ours[key][i] - ref).max() <= 1e-6 * np.abs(ref).max(), (key, w)


def test_grid_margins_equal_direct_analysis_of_each_variant(motors, robust):
    grid = GridSpec(theta2_rad=(0.0, math.radians(90)), payload_kg=(0.0, 0.2), e_factor=(0.8,))
    rep = robustness_grid(motors, robust, grid, rate_hz=RATE, continuous=False, delay_samples=1, margins=True)
    data = rep.to_dict()["sampled"]
    for p in data["points"]:
        spec = motors.variant(p["payload_kg"], p["e_factor"])
        fem = arm_fem(spec, (grid.theta1_rad, p["theta2_rad"]))
        an = analyze_loop(spec, robust, RATE, fem=fem, delay_samples=1)
        direct = loop_margins(sampled_loop(fem, robust, RATE, 1), np.log(an.poles.astype(complex)) * RATE)
        assert p["margins"]["disk_margin"] == pytest.approx(direct.disk_margin, rel=1e-9)
        assert p["margins"]["delay_margin_s"] == pytest.approx(direct.delay_margin_s, rel=1e-9)
    assert data["min_disk_margin"] == pytest.approx(min(p["margins"]["disk_margin"] for p in data["points"]))
    # the payload costs margin: the 0.2 kg points are not those of the bare arm
    bare = [p["margins"]["delay_margin_s"] for p in data["points"] if p["payload_kg"] == 0.0]
    loaded = [p["margins"]["delay_margin_s"] for p in data["points"] if p["payload_kg"] == 0.2]
    assert bare != pytest.approx(loaded, rel=1e-3)


def test_robust_cli_prints_margins_and_draws_sigma_plot(tmp_path, capsys):
    png = tmp_path / "heat.png"
    assert main(["robust", "--controller", "controllers/robust.npz", "--grid", "theta2=0,60deg payload=0 e=1",
                 "--delay-samples", "1", "--json", "--plot", str(png)]) == 0
    data = json.loads(capsys.readouterr().out)
    s = data["sampled"]
    assert s["min_disk_margin"] > 0 and s["min_delay_margin_s"] > 0
    assert {"disk_margin", "disk_gain_margin_db", "delay_margin_s", "delay_margin_samples"} <= set(s["points"][0]["margins"])
    assert png.stat().st_size > 10_000
    assert (tmp_path / "heat_sigma.png").stat().st_size > 10_000
    assert main(["robust", "--controller", "controllers/robust.npz", "--grid", "theta2=0 payload=0 e=1",
                 "--no-margins"]) == 0
    assert "disk margin" not in capsys.readouterr().out
