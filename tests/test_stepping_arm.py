"""The stepping arm (MujocoArm.reset/read/apply/step/diverged) against MuJoCo driven directly, and
the closed-loop engine's samples against a loop written on the stepping interface."""

import math

import mujoco
import numpy as np
import pytest

from flexsim.io.controller_files import read_controller
from flexsim.errors import SpecError
from flexsim.model.mujoco_arm import MujocoArm
from flexsim.sim.mujoco_loop import ClosedLoopRun, Reference, RunOptions, prepare_run, run_closed_loops
from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec


@pytest.fixture(scope="module")
def arm():
    return MujocoArm.from_spec(load_arm_spec(MOTORS_ARM_SPEC_PATH))


def test_steps_equal_mujoco_directly(arm):
    with pytest.raises(SpecError, match="reset"):
        MujocoArm(arm.model).read()
    q0 = arm.rest_qpos((0.3, -0.5))
    first = arm.reset(q0)
    assert set(first) == set(MujocoArm.SIGNALS) and first["time_s"] == 0.0
    np.testing.assert_allclose(first["theta_rad"], [0.3, -0.5])
    d = mujoco.MjData(arm.model)
    d.qpos[:] = q0
    mujoco.mj_forward(arm.model, d)
    for k in range(50):
        tau = [0.02 * math.sin(k / 7), -0.01]
        arm.apply(tau)
        d.ctrl[:] = tau
        arm.step(3)
        mujoco.mj_step(arm.model, d, nstep=3)
    now = arm.read()
    assert now["time_s"] == d.time and now["v_tip_m"] == d.sensordata[arm.v_tip_sensor]
    np.testing.assert_array_equal(now["theta_rad"], [d.qpos[arm.shoulder], d.qpos[arm.elbow]])
    th1, th2 = now["theta_rad"]
    rigid = 0.3 * np.array([math.cos(th1), math.sin(th1)]) + 0.3 * np.array([math.cos(th1 + th2), math.sin(th1 + th2)])
    assert np.linalg.norm(now["tip_xy_m"] - rigid) < 5e-3                   # the rigid arm's tip, give or take bending
    assert not arm.diverged()
    arm.data.time = 0.0                                                  # what MuJoCo's reset does
    assert arm.diverged()


def test_engine_equals_a_loop_on_the_stepping_interface(arm):
    spec = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    K, _ = read_controller("controllers/recommended.npz")
    ref = Reference(tuple(spec.initial_angles_rad), tuple(a + 0.2 for a in spec.initial_angles_rad), "quintic", 0.2)
    run = ClosedLoopRun(spec, arm, K, ref, RunOptions(duration_s=0.15))
    inputs = prepare_run(run)
    engine = run_closed_loops([run], linear_twin=False)[0]
    Ad, Bd, Cd, Dd = inputs.controller.matrices
    step = np.block([[Ad, Bd], [Cd, Dd]])
    a = inputs.arm
    obs = a.reset(inputs.start_qpos)
    z = np.zeros((1, step.shape[1]))
    nk = Ad.shape[0]
    theta = []
    for k in range(inputs.nsamples):
        theta.append(obs["theta_rad"])
        z[0, nk:nk + 2] = inputs.measured_reference[k] - obs["theta_rad"]
        z[0, nk + 2] = obs["v_tip_m"]
        out = np.einsum("kj,ij->ki", z, step)
        z[0, :nk] = out[0, :nk]
        a.apply(out[0, nk:])
        a.step(inputs.substeps)
        obs = a.read()
        assert not a.diverged()
    np.testing.assert_array_equal(np.array(theta), engine.theta)          # the same bits
