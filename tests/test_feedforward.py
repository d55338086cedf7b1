"""Feedforward, two-degree-of-freedom controllers and moves planned within the motor budget.

MuJoCo is the truth: the rigid feedforward equals its inverse dynamics with the links held
straight; a planned move's torque on the nonlinear arm stays within the budget it was planned for."""

import json
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

from flexsim.cli import main
from flexsim.io.controller_files import load_controller, read_controller
from flexsim.errors import SpecError
from flexsim.evaluation.suite import suite_from_dict
from flexsim.motion.feedforward import RigidArmModel
from flexsim.model.mujoco_arm import MujocoArm
from flexsim.motion.planning import plan_move
from flexsim.motion.shaping import ShapedReference, zv
from flexsim.sim.mujoco_loop import Reference, RunOptions, run_closed_loop
from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec
from flexsim.motion.two_dof import TwoDof

ROOT = Path(__file__).resolve().parent.parent
RECOMMENDED = ROOT / "controllers" / "robust.npz"   # a feedback file (the recommended one already shapes and feeds forward)


@pytest.fixture(scope="module")
def motors():
    return load_arm_spec(MOTORS_ARM_SPEC_PATH)


@pytest.fixture(scope="module")
def arm(motors):
    return MujocoArm.from_spec(motors)


def _inverse_dynamics(spec, count):
    """(θ, θ̇, θ̈, MuJoCo's joint torques for them with the links held straight), ``count`` draws."""
    arm = MujocoArm.from_spec(spec, 4)
    m, d = arm.model, mujoco.MjData(arm.model)
    dofs = [int(m.jnt_dofadr[m.joint(j).id]) for j in ("shoulder", "elbow")]
    rng = np.random.default_rng(0)
    for _ in range(count):
        th, qd, qdd = rng.uniform(-3, 3, 2), rng.normal(0, 2, 2), rng.normal(0, 5, 2)
        d.qpos[:], d.qvel[:], d.qacc[:] = 0.0, 0.0, 0.0
        d.qpos[arm.shoulder], d.qpos[arm.elbow] = th
        d.qvel[dofs], d.qacc[dofs] = qd, qdd
        mujoco.mj_inverse(m, d)
        yield th, qd, qdd, d.qfrc_inverse[dofs].copy()


def test_rigid_feedforward_is_mujocos_inverse_dynamics_with_the_links_straight(motors):
    spec = motors.variant(0.2, 1.0, 3e-4, 1.1)            # payload, hub and rotors all in it
    model = RigidArmModel.from_spec(spec)
    for th, qd, qdd, tau in _inverse_dynamics(spec, 6):
        np.testing.assert_allclose(model.torque(th, qd, qdd)[0], tau, rtol=1e-9, atol=1e-12)


def test_the_feedforward_cancels_the_rigs_joint_friction_as_mujocos_inverse_dynamics_does():
    """On the rig (viscous and Coulomb joint friction: MuJoCo's damping and frictionloss; torque
    drive, since inverse dynamics has no actuator lag) the feedforward along a reference moving at
    these rates is MuJoCo's inverse dynamics, friction included."""
    from flexsim.motion.feedforward import RigidFeedforward
    from flexsim.resources import MODELS_DIR
    from flexsim.model.spec import arm_spec_as_dict, arm_spec_from_dict

    d0 = arm_spec_as_dict(load_arm_spec(MODELS_DIR / "two_link_rig.toml"))
    d0["actuators"]["drive"] = "torque"
    spec = arm_spec_from_dict(d0).variant(0.2, 1.0)

    class Motion:                   # one instant of a reference: (θ, θ̇, θ̈)
        def __init__(self, *v):
            self.v = v

        def derivatives(self, t):
            return tuple(np.atleast_2d(x) for x in self.v)

    for th, qd, qdd, tau_mj in _inverse_dynamics(spec, 4):
        tau = RigidFeedforward(spec, Motion(th, qd, qdd))(np.zeros(1))[0]
        np.testing.assert_allclose(tau, tau_mj, rtol=1e-6, atol=1e-9)
        assert np.all(np.abs(tau - RigidArmModel.from_spec(spec).torque(th, qd, qdd)[0]) > 1e-3)   # friction counted


@pytest.mark.parametrize("profile", ["quintic", "septic", "shaped"])
def test_reference_derivatives_are_the_references_own(profile):
    base = Reference((0.1, -0.3), (0.9, 0.4), "septic" if profile == "septic" else "quintic", 0.8)
    ref = ShapedReference(base, zv(17.5, 0.2)) if profile == "shaped" else base
    t = np.linspace(0.01, ref.end_time_s + 0.1, 400)
    h = 1e-5
    r, v, a = ref.derivatives(t)
    np.testing.assert_allclose(v, (ref(t + h) - ref(t - h)) / (2 * h), atol=1e-6)
    np.testing.assert_allclose(a, (ref(t + h) - 2 * ref(t) + ref(t - h)) / h**2, atol=2e-3)
    with pytest.raises(SpecError, match="step"):
        Reference((0, 0), (1, 1), "step").derivatives(t)


def test_feedforward_takes_what_the_shaper_leaves_on_mujoco(motors, arm):
    """0 → (30°, 30°) in 1 s, robust feedback design: the ZV-shaped move rings less with the rigid
    feedforward (the feedback no longer has to supply the move's torque)."""
    K, _ = load_controller(RECOMMENDED)
    base = Reference((0.0, 0.0), (math.radians(30), math.radians(30)), "quintic", 1.0)
    residual = {}
    for ff in ("none", "rigid"):
        ref, feedforward = TwoDof(shaper="zv", feedforward=ff).apply(motors, K, base, 1000.0)
        r = run_closed_loop(motors, arm, K, ref, RunOptions(duration_s=2.2), feedforward=feedforward)
        residual[ff] = float(np.abs(r.v_tip[r.time_s > ref.end_time_s]).max())
        assert np.abs(r.reference[-1] - r.theta[-1]).max() < 1.7e-4
        if feedforward is not None:                              # the twin has it too
            np.testing.assert_allclose(r.linear["torque"], r.torque, atol=0.02)
    assert residual["rigid"] < 0.6 * residual["none"] and residual["rigid"] < 2e-5


def test_a_planned_move_stays_within_its_budget_on_mujoco_and_settles(motors, arm):
    K, _ = load_controller(RECOMMENDED)
    start, target = (0.0, 0.0), (math.radians(60), math.radians(60))
    plan = plan_move(motors, K, start, target, 0.2)
    r = run_closed_loop(motors, arm, K, plan.reference, RunOptions(duration_s=2.5), feedforward=plan.feedforward)
    assert np.abs(r.torque).max() <= 0.2                           # unclipped, on the nonlinear arm
    assert np.abs(r.reference[-1] - r.theta[-1]).max() < 1.7e-4
    floor = plan_move(motors, K, start, target, 0.2, min_move_time_s=1.1 * plan.move_time_s)
    assert floor.move_time_s == pytest.approx(1.1 * plan.move_time_s)       # a floor above the plan is kept
    again = plan_move(motors, K, start, target, 0.2, min_move_time_s=0.9 * plan.move_time_s)
    assert again.move_time_s == pytest.approx(plan.move_time_s, rel=3e-3)    # below it, the same least time
    with pytest.raises(SpecError, match="within 0.2 N·m even in 0.3 s"):
        plan_move(motors, K, start, target, 0.2, max_move_time_s=0.3)   # none that fast: refused, by name


def test_shape_writes_a_two_dof_file_that_run_applies_and_flags_override(tmp_path, capsys):
    out = tmp_path / "rec_zv.npz"
    assert main(["shape", "--controller", str(RECOMMENDED), "--shaper", "zv", "--feedforward", "rigid",
                 "--out", str(out)]) == 0
    capsys.readouterr()
    K, record = read_controller(out)
    assert TwoDof.from_record(record) == TwoDof(shaper="zv", feedforward="rigid")
    args = ["run", "--controller", str(out), "--start", "0,0", "--target", "10deg,10deg", "--duration", "1.5",
            "--out", str(tmp_path / "r.rrd"), "--json"]
    assert main(args) == 0
    own = json.loads(capsys.readouterr().out)["reference"]
    assert own["shaper"]["kind"] == "zv" and own["feedforward"]["kind"] == "rigid" and own["added_s"] > 0.1
    assert main(args + ["--shaper", "none", "--feedforward", "none", "--overwrite"]) == 0
    plain = json.loads(capsys.readouterr().out)["reference"]
    assert plain["shaper"] is None and plain["feedforward"] is None and plain["added_s"] == 0.0


def test_planned_suite_cases_succeed_within_their_budget_and_say_when_the_move_ends(tmp_path):
    from flexsim.evaluation import evaluate

    fam = {"name": "limits", "kind": "move", "profile": "optimal", "move_time_s": 0.5,
           "moves_deg": [[[0, 0], [60, 60]]], "torque_limit_nm": 0.2}
    suite = suite_from_dict({"suite": {"name": "planned", "arm_spec": "models/two_link_motors.toml", "duration_s": 2.5},
                             "family": [fam]}, source=str(ROOT / "s.toml"))
    row, = evaluate([str(RECOMMENDED)], suite, tmp_path / "out")
    assert row["success"] and row["within_limits"] and row["feedforward"]
    assert 0.5 < row["reference_end_s"] < 1.0 and row["peak_torque_nm"] <= 0.2
    with pytest.raises(SpecError, match="torque_limit_nm"):
        suite_from_dict({"suite": {"name": "x", "arm_spec": "models/two_link_motors.toml"},
                         "family": [dict(fam, torque_limit_nm=None)]}, source="s.toml")


def test_a_path_shaper_cancels_the_modes_at_both_ends(motors):
    from flexsim.motion.shaping import closed_loop_modes

    K, _ = load_controller(RECOMMENDED)
    base = Reference((math.radians(30), math.radians(60)), (math.radians(90), math.radians(-60)), "quintic", 1.0)
    ref, _ = TwoDof(shaper="zv", shaper_at="path").apply(motors, K, base, 1000.0)
    # θ2 = ±60° have the same modes (the arm depends on cos θ2): the start's and the halfway θ2 = 0's
    ends = [closed_loop_modes(motors, K, 1000.0, at)[0] for at in (base.start_rad, (math.radians(60), 0.0))]
    assert abs(ends[0][0] - ends[1][0]) > 0.5                       # two distinct modes
    assert len(ref.shaper.amplitudes) == 4 and sum(ref.shaper.amplitudes) == pytest.approx(1.0)
    half_periods = sum(math.pi / (w * math.sqrt(1 - z * z)) for w, z in ends)
    assert ref.added_s == pytest.approx(half_periods, rel=1e-9)
    for w, z in ends:                                    # no residual at either end's mode
        assert ref.shaper.residual(w, z) < 1e-9


def test_velocity_and_acceleration_budgets_bound_the_planned_move_in_closed_form(motors, tmp_path, capsys):
    from flexsim.motion.planning import PROFILE_PEAKS, kinematic_move_time

    # the unit profiles' peaks, against a dense grid of the references' own derivatives
    for profile in ("quintic", "septic"):
        _, v, a = Reference((0.0, 0.0), (1.0, 1.0), profile, 1.0).derivatives(np.linspace(0, 1, 200001))
        assert PROFILE_PEAKS[profile] == pytest.approx((np.abs(v).max(), np.abs(a).max()), rel=1e-8)
    T, which = kinematic_move_time((0.0, 0.0), (1.0, -0.5), "septic", 2.0, 5.0)
    assert which == "acceleration" and T == pytest.approx(math.sqrt(84 * math.sqrt(5) / 25 / 5))
    assert kinematic_move_time((0.0, 0.0), (1.0, -0.5), "septic", (2.0, 0.1))[0] == pytest.approx(0.5 * 2.1875 / 0.1)
    # a loose torque budget and a speed limit: the limit sets the time, and the move reaches it
    K, _ = load_controller(RECOMMENDED)
    plan = plan_move(motors, K, (0.0, 0.0), (0.5, 0.5), 5.0, velocity_limit_rad_s=1.0)
    assert plan.limited_by == "velocity" and plan.move_time_s == pytest.approx(0.5 * 2.1875)
    _, v, _ = plan.reference.derivatives(np.linspace(0, plan.move_time_s, 20001))
    assert np.abs(v).max() == pytest.approx(1.0, rel=1e-6)
    with pytest.raises(SpecError, match="velocity limit"):
        plan_move(motors, K, (0.0, 0.0), (0.5, 0.5), 5.0, velocity_limit_rad_s=-1.0)
    # on the command line, a budget without a planned move is refused in one line
    assert main(["run", "--controller", str(RECOMMENDED), "--velocity-limit", "60deg", "--out",
                 str(tmp_path / "r.rrd")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--velocity-limit" in err and "--profile optimal" in err


def test_the_time_optimal_move_is_bang_coast_bang_at_its_limits(tmp_path, capsys):
    from flexsim.motion.planning import time_optimal_reference

    # Δ = 1 rad at v = 2 rad/s, a = 5 rad/s²: T = Δ/v + v/a = 0.9 s, accelerating for 0.4 s
    r = time_optimal_reference((0.0, 0.0), (1.0, -0.5), 2.0, 5.0)
    assert r.profile == "trapezoid" and r.move_time_s == pytest.approx(0.9) and r.accel_fraction == pytest.approx(0.4 / 0.9)
    t = np.linspace(0.0, r.move_time_s, 90001)
    pos, vel, acc = r.derivatives(t)
    assert np.abs(vel[:, 0]).max() == pytest.approx(2.0) and np.abs(acc[:, 0]).max() == pytest.approx(5.0)
    np.testing.assert_allclose(pos[-1], (1.0, -0.5), atol=1e-12)
    np.testing.assert_allclose(np.gradient(pos[:, 0], t)[1:-1], vel[1:-1, 0], atol=2e-4)      # its own derivative
    # too short for the top speed: triangular, T = 2√(Δ/a)
    tri = time_optimal_reference((0.0, 0.0), (0.1, 0.05), 2.0, 5.0)
    assert tri.accel_fraction == 0.5 and tri.move_time_s == pytest.approx(2 * math.sqrt(0.1 / 5.0))
    with pytest.raises(SpecError, match="accel_fraction"):
        Reference((0.0, 0.0), (1.0, 1.0), "trapezoid", 1.0, 0.7)
    # flexsim run: both budgets or a one-line refusal; the move ends when the closed form says
    assert main(["run", "--controller", str(RECOMMENDED), "--profile", "time-optimal", "--velocity-limit", "60deg",
                 "--out", str(tmp_path / "x.rrd")]) == 2
    assert "--acceleration-limit" in capsys.readouterr().err
    assert main(["run", "--controller", str(RECOMMENDED), "--start", "0,0", "--target", "30deg,30deg", "--profile",
                 "time-optimal", "--velocity-limit", "60deg", "--acceleration-limit", "200deg", "--shaper", "none",
                 "--feedforward", "none", "--duration", "1.2", "--json", "--out", str(tmp_path / "t.rrd")]) == 0
    assert json.loads(capsys.readouterr().out)["reference"]["end_s"] == pytest.approx(30 / 60 + 60 / 200)
