"""Gear backlash (``[actuators] backlash_rad``): the rotor on its own body, a fixed tendon limited to
the play, the encoder on the rotor — against hand computations on MuJoCo."""

import math

import mujoco
import numpy as np
import pytest

from flexsim.linear.control_laws import CallableLaw
from flexsim.errors import SpecError
from flexsim.model.mjcf import build_mjcf
from flexsim.model.mujoco_arm import MujocoArm
from flexsim.sim.lockstep import run_lockstep
from flexsim.sim.mujoco_loop import ClosedLoopRun, Reference, RunOptions, prepare_run
from flexsim.resources import MODELS_DIR
from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, arm_spec_as_dict, arm_spec_from_dict, load_arm_spec


def _spec(actuators, base=MOTORS_ARM_SPEC_PATH):
    d = arm_spec_as_dict(load_arm_spec(base))
    d["actuators"] = actuators
    return arm_spec_from_dict(d, source=str(base))


def _pushed(arm, torque_nm, time_s, d=None):
    """Push link 2 about the elbow with an external torque (the rotor and the shoulder held by
    their friction): (elbow − elbow rotor, elbow) at the end, in rad."""
    m = arm.model
    if d is None:
        d = mujoco.MjData(m)
        d.qpos[:] = arm.rest_qpos()
        mujoco.mj_forward(m, d)
    d.qfrc_applied[:] = 0.0
    d.qfrc_applied[m.jnt_dofadr[m.joint("elbow").id]] = torque_nm
    mujoco.mj_step(m, d, nstep=int(round(time_s / m.opt.timestep)))
    rotor = arm.encoder_qpos[1]
    return d.qpos[arm.elbow] - d.qpos[rotor], d.qpos[arm.elbow], d


def test_the_link_turns_through_the_play_and_no_further():
    """The elbow rotor held by 1 N·m of gear friction, link 2 pushed by ±2 mN·m: it turns freely to
    one flank, +b/2 from the rotor, and back to the other, −b/2 — lost motion b — and no further
    (the tendon's limit holds it; the soft constraint yields less than 1 % of b). Without play the
    same pushes move the elbow by the link's own compliance only, 50 times less."""
    b = 4e-3
    play = MujocoArm.from_spec(_spec({"coulomb_nm": [1.0, 1.0], "backlash_rad": [0.0, b]}))
    stiff = MujocoArm.from_spec(_spec({"coulomb_nm": [1.0, 1.0]}))
    gap_up, up, d = _pushed(play, 2e-3, 0.6)
    gap_down, down, _ = _pushed(play, -2e-3, 0.6, d)
    assert gap_up == pytest.approx(b / 2, abs=0.01 * b)
    assert gap_down == pytest.approx(-b / 2, abs=0.01 * b)
    assert up - down == pytest.approx(b, rel=0.01)
    _, s_up, sd = _pushed(stiff, 2e-3, 0.6)
    _, s_down, _ = _pushed(stiff, -2e-3, 0.6, sd)
    assert abs(s_up - s_down) < b / 50
    assert abs(play.model.qpos0[play.encoder_qpos[1]]) == 0.0    # the rotor's own qpos: after every chain joint
    assert play.encoder_qpos[1] == play.model.nq - 1 and play.encoder_qpos[0] == play.shoulder


def test_the_encoders_read_the_rotors():
    """With play, what a controller reads as the joint angles is the rotors' angles, sample by
    sample (the link turns by up to half the play from them); the trace's θ is the links'."""
    b = 6e-3
    spec = _spec({"backlash_rad": [b, b]})
    arm = MujocoArm.from_spec(spec)
    seen = []

    def law(t, meas):
        seen.append(meas["theta_rad"].copy())
        return (0.02 * math.sin(40 * t), -0.01 * math.sin(55 * t))

    start = spec.initial_angles_rad
    run = ClosedLoopRun(spec, arm, CallableLaw(law, name="shaker", reads_v_tip=False),
                        Reference(start, start, "quintic", 0.01), RunOptions(0.2, shape_every=1))
    trace = run_lockstep([prepare_run(run)])[0]            # the engine's trace: θ and every sample's qpos
    seen, q = np.array(seen), trace.shape_qpos
    rotors = list(arm.encoder_qpos)
    assert rotors == [arm.model.nq - 1, arm.model.nq - 2]
    np.testing.assert_array_equal(seen, q[:len(seen)][:, rotors])
    np.testing.assert_array_equal(trace.theta, q[:, [arm.shoulder, arm.elbow]])
    gap = trace.theta[:len(seen)] - seen
    assert np.abs(gap).max() > 0.3 * b and np.all(np.abs(gap) <= b / 2 * 1.1)


def test_backlash_needs_a_rotor_inertia_and_a_small_play():
    """A play without rotor inertia, or beyond 0.1 rad, is refused naming the key; zero play is
    today's arm, text for text; an arm with play has no linearization at rest (refused, saying why)."""
    with pytest.raises(SpecError, match=r"inertia\.elbow_armature_kg_m2 > 0"):
        _spec({"backlash_rad": [0.0, 1e-3]}, MODELS_DIR / "two_link.toml")
    with pytest.raises(SpecError, match=r"actuators\.backlash_rad"):
        _spec({"backlash_rad": [0.5, 0.0]})
    motors = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    assert build_mjcf(_spec({"backlash_rad": [0.0, 0.0]})) == build_mjcf(motors)
    with pytest.raises(SpecError, match="backlash"):
        MujocoArm.from_spec(_spec({"backlash_rad": [1e-3, 0.0]})).linearize()
