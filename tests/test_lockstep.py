"""The lock-step engine: an arm's numbers do not depend on its batch (bit for bit, with arm
variants of different model sizes, controllers of different orders, different lengths and a
diverging neighbour), it steps exactly as ``mj_step`` does, and the one-sample computation delay
agrees with the linear twin's own (independent) state-space model of it."""

from pathlib import Path

import mujoco
import numpy as np
import pytest

from flexsim.io.controller_files import load_controller
from flexsim.design.collocated import pd_controller
from flexsim.sim.lockstep import size_signature
from flexsim.model.mujoco_arm import MujocoArm
from flexsim.sim.mujoco_loop import ClosedLoopRun, Reference, RunOptions, TorqueDisturbance, prepare_run, run_closed_loops
from flexsim.model.spec import load_arm_spec

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def setup():
    spec = load_arm_spec(ROOT / "models" / "two_link_motors.toml")
    heavy = spec.variant(0.1, 1.0)                         # a payload body the bare arm does not have
    arms = {"bare": (spec, MujocoArm.from_spec(spec)), "heavy": (heavy, MujocoArm.from_spec(heavy))}
    rec, _ = load_controller(ROOT / "controllers" / "tuned.npz")
    h2, _ = load_controller(ROOT / "controllers" / "h2.npz")   # measures v_tip too
    wild, _ = pd_controller((500.0, 500.0), (5.0, 5.0), 1e5)
    return arms, {"rec": rec, "h2": h2, "wild": wild}


def _runs(setup):
    arms, K = setup
    out = []
    for i, (arm_name, ctrl, dur) in enumerate([("bare", "rec", 0.3), ("heavy", "rec", 0.25), ("bare", "h2", 0.3),
                                               ("heavy", "h2", 0.2), ("bare", "wild", 0.3), ("bare", "rec", 0.3)]):
        spec, arm = arms[arm_name]
        opts = RunOptions(duration_s=dur, noise_std_rad=1e-5 * (i % 2), seed=i,
                          torque_limit_nm=0.4 if ctrl != "wild" else None,
                          delay_samples=i % 2 if ctrl != "wild" else 0,
                          disturbance=TorqueDisturbance(0.05, 0.02, (0.02, -0.01)) if i == 5 else None)
        out.append(ClosedLoopRun(spec, arm, K[ctrl], Reference((0.3, 0.8), (0.35, 0.85), "quintic", 0.1), opts))
    return out


def test_a_run_does_not_depend_on_its_batch(setup):
    runs = _runs(setup)
    assert size_signature(runs[0].arm.model) != size_signature(runs[1].arm.model)
    together = run_closed_loops(runs, nthread=2)
    for run, both in zip(runs, together):
        alone = run_closed_loops([run])[0]
        assert alone.stable == both.stable
        for a, b in ((alone.theta, both.theta), (alone.v_tip, both.v_tip), (alone.torque, both.torque)):
            assert np.array_equal(a, b)
    assert [r.stable for r in together] == [True, True, True, True, False, True]
    assert "diverged" in together[4].message


def test_the_loop_steps_as_mj_step_does(setup):
    """Replay the recorded torques with plain mj_step: the same joint angles, bit for bit."""
    run = _runs(setup)[5]
    result = run_closed_loops([run], linear_twin=False)[0]
    inputs = prepare_run(run)
    m = inputs.arm.model
    d = mujoco.MjData(m)
    d.qpos[:] = inputs.start_qpos
    mujoco.mj_forward(m, d)
    dist = inputs.disturbance
    dof = [int(m.jnt_dofadr[m.joint(j).id]) for j in ("shoulder", "elbow")]
    for k in range(len(result.time_s)):
        assert d.qpos[inputs.arm.shoulder] == result.theta[k, 0] and d.qpos[inputs.arm.elbow] == result.theta[k, 1]
        d.ctrl[:] = result.torque[k]
        d.qfrc_applied[dof] = dist[k]
        mujoco.mj_step(m, d, nstep=inputs.substeps)


def test_one_sample_delay_matches_the_linear_twin(setup):
    """A small step: MuJoCo with the delay agrees with the FEM twin with the delay far better than
    with the twin without it — the two implementations are independent (a held torque in the
    engine, an augmented state in the twin). And both say the same of the tuned collocated
    design: a 1 ms computation delay at 1 kHz destabilizes it (its derivative terms reach 2000 rad/s)."""
    arms, K = setup
    spec, arm = arms["bare"]
    ref = Reference((0.3, 0.8), (0.305, 0.805), "step")

    def run(ctrl, delay):
        return run_closed_loops([ClosedLoopRun(spec, arm, K[ctrl], ref, RunOptions(duration_s=0.5,
                                                                                    delay_samples=delay))])[0]
    delayed, prompt = run("h2", 1), run("h2", 0)
    assert delayed.stable and prompt.stable
    assert delayed.torque[0].tolist() == [0.0, 0.0] and delayed.linear["torque"][0].tolist() == [0.0, 0.0]
    assert np.all(prompt.torque[0] != 0)
    vs_own = np.abs(delayed.torque - delayed.linear["torque"]).max()
    vs_other = np.abs(delayed.torque - prompt.linear["torque"]).max()
    assert vs_own < 0.1 * vs_other
    rec = run("rec", 1)
    assert not rec.stable and np.abs(rec.linear["theta"] - ref.target_rad).max() > 20 * 0.005   # the twin grows too
    assert run("rec", 0).stable
