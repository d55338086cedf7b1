"""The tuned collocated controller (controllers/tuned.npz, the recommended one until the robust design) held to issue 8's targets: on the
spec's own full-order FEM (no added damping) over the 132-point θ2 × payload × E grid, and on
the nonlinear MuJoCo arm (motor preset, 10 segments, 1 kHz)."""

import math
from pathlib import Path

import numpy as np
import pytest

from flexsim.io.controller_files import load_controller
from flexsim.design.collocated import CollocatedGains, collocated_controller
from flexsim.linear.loop_analysis import GridSpec, analyze_loop, robustness_grid
from flexsim.model.mujoco_arm import MujocoArm
from flexsim.sim.mujoco_loop import Reference, RunOptions, TorqueDisturbance, run_closed_loop
from flexsim.model.spec import DAMPED_ARM_SPEC_PATH, DEFAULT_ARM_SPEC_PATH, MOTORS_ARM_SPEC_PATH, load_arm_spec

ROOT = Path(__file__).resolve().parent.parent
RATE = 1000.0
DEG = math.pi / 180
TOL_RAD = 1.7e-4          # 0.01°


@pytest.fixture(scope="module")
def recommended():
    return load_controller(ROOT / "controllers" / "tuned.npz")


@pytest.fixture(scope="module")
def motors():
    return load_arm_spec(MOTORS_ARM_SPEC_PATH)


@pytest.fixture(scope="module")
def motors_grid(recommended, motors):
    return robustness_grid(motors, recommended[0], GridSpec(), rate_hz=RATE)


def test_record_gains_rebuild_the_stored_matrices(recommended):
    K, record = recommended
    rebuilt = collocated_controller(CollocatedGains.from_dict(record["gains"]))
    for w in (0.5, 20.0, 300.0, 3000.0):
        np.testing.assert_allclose(K(1j * w), rebuilt(1j * w), rtol=1e-9)
    assert record["method"] == "tuned" and record["arm_spec"] == "models/two_link_motors.toml"


@pytest.mark.parametrize("preset", [DEFAULT_ARM_SPEC_PATH, DAMPED_ARM_SPEC_PATH, MOTORS_ARM_SPEC_PATH],
                         ids=["undamped-paper", "damped-paper", "motors"])
def test_continuous_time_stable_at_every_grid_point(recommended, preset):
    rep = robustness_grid(load_arm_spec(preset), recommended[0], GridSpec(), rate_hz=None)
    s = rep.summary("continuous")
    assert (s["stable"], s["total"]) == (132, 132)
    assert s["max_pole_real"] < 0


def test_sampled_1khz_motor_preset_holds_and_damps_everywhere(motors_grid):
    s = motors_grid.summary("sampled")
    assert (s["stable"], s["total"]) == (132, 132)
    assert s["max_abs_z"] < 1
    assert s["min_zeta_flex12"] >= 0.05                     # modes 1 and 2, every point
    assert s["max_pole_real"] <= -1.0                       # no pole above −1 1/s anywhere


def test_sampled_1khz_nominal_point(recommended, motors):
    a = analyze_loop(motors, recommended[0], RATE, theta_rad=(math.pi / 6, math.pi / 3))
    assert a.stable
    assert min(a.zeta_flex[:2]) >= 0.10
    assert a.max_pole_real <= -2.0
    # 20–40× what the committed LMI designs give at the same point (ζ1 ≈ 0.0025 there).
    assert a.zeta_flex[0] >= 20 * 0.0025


@pytest.fixture(scope="module")
def arm(motors):
    return MujocoArm.from_spec(motors)


def _check_move(result, move_end_s):
    err = np.abs(result.reference[-1] - result.theta[-1])
    assert np.all(err < TOL_RAD), err
    assert np.abs(result.torque).max() <= 0.5
    return float(np.abs(result.v_tip[result.time_s > move_end_s]).max())


MOVES = {"0-to-30-30": ((0.0, 0.0), (30 * DEG, 30 * DEG)),
         "workspace-crossing": ((math.pi / 6, math.pi / 3), (math.pi / 6 + 60 * DEG, -60 * DEG))}


@pytest.fixture(scope="module", params=list(MOVES))
def move(request, motors, arm, recommended):
    """A 1 s quintic rest-to-rest move on MuJoCo, 2.5 s simulated, run once for the tests below."""
    start, target = MOVES[request.param]
    return run_closed_loop(motors, arm, recommended[0], Reference(start, target, "quintic", 1.0),
                           RunOptions(duration_s=2.5, rate_hz=RATE))


def test_mujoco_rest_to_rest_final_error_and_torque(move):
    _check_move(move, 1.0)
    # The linear twin agrees with MuJoCo at the end of the move (same sampled controller).
    assert np.abs(move.linear["theta"][-1] - move.theta[-1]).max() < TOL_RAD


@pytest.mark.xfail(strict=True, reason="issue 8's residual tip target (< 0.1 mm after the move) is not reached: "
                                       "0.35 mm / 0.12 mm on these moves, see docs/controllers.md (closed-loop rigid "
                                       "modes of a collocated controller ring at 20-25 rad/s; docs/shaping.md "
                                       "removes them with a shaper)")
def test_mujoco_residual_tip_target(move):
    assert _check_move(move, 1.0) < 1e-4


def test_mujoco_torque_disturbance_recovers(motors, arm, recommended):
    start = (math.pi / 6, math.pi / 3)
    pulse = TorqueDisturbance(0.2, 0.05, (0.05, 0.05))
    r = run_closed_loop(motors, arm, recommended[0], Reference(start, start, "quintic", 1.0),
                        RunOptions(duration_s=1.9, rate_hz=RATE, disturbance=pulse))
    err = np.abs(r.theta - np.asarray(start)).max(axis=1)
    assert err.max() > 10 * TOL_RAD                          # the pulse did move the arm
    after = r.time_s >= pulse.start_s + 1.5
    assert after.any() and err[after].max() < TOL_RAD
    assert np.abs(r.torque).max() <= 0.5
    # The same pulse in the linear twin: it moves the arm the same way (small motion at rest).
    lin = np.abs(r.linear["theta"] - np.asarray(start)).max(axis=1)
    assert abs(lin.max() - err.max()) < 0.05 * err.max()


@pytest.mark.slow
def test_recommended_is_what_synth_tuned_makes(recommended, motors, tuned_synthesis):
    """The committed design is reproducible: `flexsim synth --method tuned` (about a minute, run
    in the background from the start of the session: tests/conftest.py) makes the same loop — the
    figures the tuning optimizes, on the full-order FEM, within 2 %. The command refuses unless
    every grid point meets its targets."""
    K, record = load_controller(tuned_synthesis)
    assert record["tuning"]["grid_met"]
    # The optimum is flat in some directions: the derivative poles above the sample rate move with
    # the floating-point order of the BLAS (seen: 23.4 and 14.8 krad/s for the shoulder's fastest,
    # on two machines with the same library versions) while the loop they make does not. So the
    # loops are compared, not the gains: nominal decay and damping of modes 1–2 sampled at 1 kHz
    # and the grid's slowest pole (measured 0.1–1.3 % apart), and the grid's least damping above
    # its target in both (0.068 committed, 0.070 remade: not a figure the tuning pins).
    def figures(K):
        a = analyze_loop(motors, K, RATE)
        g = robustness_grid(motors, K, GridSpec(), RATE, continuous=False).summary("sampled")
        assert g["stable"] == g["total"] and g["min_zeta_flex12"] >= 0.05
        return [-a.max_pole_real, *a.zeta_flex[:2], -g["max_pole_real"]]

    np.testing.assert_allclose(figures(K), figures(recommended[0]), rtol=0.02)


def test_pd_baseline_kd_tuned_for_first_mode_damping(motors):
    from flexsim.design.arm_synthesis import synthesize_collocated
    from flexsim.design.collocated import pd_controller

    d = synthesize_collocated(motors, "pd", rate_hz=RATE)
    kd = (d.record["gains"]["shoulder"]["derivative_nms_rad"][0], d.record["gains"]["elbow"]["derivative_nms_rad"][0])
    z_best = min(d.record["verification"]["sampled"]["zeta_flex"][:2])
    # No neighbouring kd does better on the first two modes (a local optimum of what it claims).
    for f1, f2 in ((1.2, 1), (0.8, 1), (1, 1.2), (1, 0.8)):
        K, _ = pd_controller((1.0, 1.0), (kd[0] * f1, kd[1] * f2), 2000.0)
        a = analyze_loop(motors, K, RATE)
        assert not a.stable or min(a.zeta_flex[:2]) <= z_best + 1e-6


def test_disturbance_option_errors(tmp_path):
    from flexsim.cli import main
    from flexsim.errors import SpecError

    for bad in ("1,2,3", "a,b,c,d", "-1,0.05,0.1,0", "0,0,0.1,0", "0,nan,0,0"):
        with pytest.raises(SystemExit) as exc:
            main(["run", "--controller", str(ROOT / "controllers" / "tuned.npz"), "--disturbance", bad])
        assert exc.value.code == 2
    with pytest.raises(SpecError):
        TorqueDisturbance(0.0, -1.0, (0.1, 0.0))
    pulse = TorqueDisturbance(0.010, 0.005, (0.3, -0.2))
    t = np.arange(20) * 1e-3
    held = pulse(t)
    assert np.count_nonzero(held[:, 0]) == 5 and held[10, 1] == -0.2 and held[15, 0] == 0.0
