"""Divergence is detected on every sample, by one rule, on every path: a MuJoCo reset is never a
result. Each test reproduces what used to pass as stable (a 2 Hz clock: MuJoCo resets the state
between the every-10-samples checks and the run reported θ = 0 as a final angle)."""

import json
import math

import mujoco
import numpy as np
import pytest

from flexsim.cli import main
from flexsim.io.controller_files import read_controller
from flexsim.evaluation import evaluate
from flexsim.evaluation.report import report_markdown, summary_rows
from flexsim.evaluation.suite import suite_from_dict
from flexsim.model.mujoco_arm import JOINT_BOUND_RAD, MujocoArm, diverged
from flexsim.sim.mujoco_loop import ClosedLoopRun, Reference, RunOptions, prepare_run, run_closed_loops
from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec

REC = "controllers/robust.npz"          # a feedback controller: what runs is what diverges
REC_2DOF = "controllers/recommended.npz"   # shapes its reference from the loop it runs in


def test_the_rule():
    L2 = 0.5
    ok = dict(time_s=1.0, expected_time_s=1.0, v_tip_m=0.01, theta_rad=(0.3, -1.0), link2_length_m=L2)
    assert not diverged(**ok)
    assert diverged(**(ok | {"time_s": 0.002}))                      # MuJoCo's reset restarts time
    assert diverged(**(ok | {"v_tip_m": 0.26}))                      # runaway tip
    assert diverged(**(ok | {"v_tip_m": math.nan}))
    assert diverged(**(ok | {"theta_rad": (JOINT_BOUND_RAD * 1.01, 0.0)}))
    assert diverged(**(ok | {"theta_rad": (0.0, math.nan)}))
    batch = diverged(np.array([1.0, 0.5]), 1.0, np.array([0.0, 0.0]), np.zeros((2, 2)), np.array([L2, L2]))
    assert batch.tolist() == [False, True]


def _runs(rate_hz, n_arms):
    spec = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    K, record = read_controller(REC)
    arm = MujocoArm.from_spec(spec)
    ref = Reference(tuple(spec.initial_angles_rad), tuple(a + math.radians(30) for a in spec.initial_angles_rad))
    options = RunOptions(duration_s=3.0, rate_hz=rate_hz)
    return [ClosedLoopRun(spec, arm, K, ref, options) for _ in range(n_arms)]


@pytest.mark.parametrize("n_arms", [1, 2])
def test_low_rate_divergence_is_caught_on_its_sample_single_and_batched(n_arms):
    """At 2 Hz the first sample's torque throws the arm; the sample where the state stops being
    the arm's is found by stepping MuJoCo directly, and both engines stop exactly there."""
    run = prepare_run(_runs(2.0, 1)[0])
    m, d = run.arm.model, mujoco.MjData(run.arm.model)
    d.qpos[:] = run.start_qpos
    mujoco.mj_forward(m, d)
    first_bad = None
    z = np.zeros(run.controller.matrices[0].shape[0])
    Ad, Bd, Cd, Dd = run.controller.matrices
    v_adr = int(run.arm._v_tip + 1)
    for k in range(run.nsamples):
        y = np.append(run.measured_reference[k] - d.qpos[[run.arm.shoulder, run.arm.elbow]], d.sensordata[v_adr])
        u = Cd @ z + Dd @ y
        z = Ad @ z + Bd @ y
        d.ctrl[:] = u
        mujoco.mj_step(m, d, nstep=run.substeps)
        if abs(d.time - (k + 1) * run.substeps * m.opt.timestep) > 1e-6 or not np.isfinite(d.qpos).all():
            first_bad = k
            break
    assert first_bad is not None and first_bad < 9          # the old check (every 10 samples) missed it
    results = run_closed_loops(_runs(2.0, n_arms), linear_twin=False)
    for r in results:
        assert not r.stable and "diverged" in r.message
        assert len(r.time_s) == first_bad


def test_run_at_2_hz_exits_2_saying_diverged(tmp_path, capsys):
    code = main(["run", "--controller", REC, "--rate", "2", "--out", str(tmp_path / "r.rrd"), "--json"])
    out, err = capsys.readouterr()
    assert code == 2
    assert "diverged" in err.splitlines()[-1]
    assert "the sample rate 2 Hz is far too slow" in err.splitlines()[-1] and "timestep" not in err.splitlines()[-1]
    assert json.loads(out)["stable"] is False
    # a two-degree-of-freedom controller designs its shaper from that loop first: refused before
    # any step, in one line saying why
    assert main(["run", "--controller", REC_2DOF, "--rate", "2", "--out", str(tmp_path / "s.rrd")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "at 2 Hz is unstable" in err and "would diverge" in err
    assert not (tmp_path / "s.rrd").exists()


def test_diverged_rows_have_no_metrics_and_their_own_column(tmp_path):
    suite = suite_from_dict({"suite": {"name": "slow", "arm_spec": "models/two_link_motors.toml", "duration_s": 3.0},
                             "family": [{"name": "slow", "kind": "move", "move_time_s": 1.0, "rate_hz": 100.0,
                                         "moves_deg": [[[30, 60], [60, 90]]]},
                                        {"name": "fine", "kind": "move", "move_time_s": 0.2, "duration_s": 0.4,
                                         "moves_deg": [[[30, 60], [32, 62]]]}]}, source=str(tmp_path / "s.toml"))
    rows = evaluate([REC], suite, tmp_path / "out")
    slow = next(r for r in rows if r["family"] == "slow")
    fine = next(r for r in rows if r["family"] == "fine")
    assert slow["diverged"] and not slow["stable"] and not slow["success"]
    assert slow["diverged_at_s"] < 3.0
    for key in ("final_error_rad", "peak_torque_nm", "residual_tip_m", "settling_after_move_s", "energy_n2m2s"):
        assert slow[key] is None, key
    assert not fine["diverged"] and fine["peak_torque_nm"] is not None
    total = next(s for s in summary_rows(rows) if s["family"] is None)
    assert total["diverged"] == 1 and total["unsettled"] == 1          # fine did not settle in 0.2 s either
    assert total["peak_torque_nm"] == pytest.approx(fine["peak_torque_nm"])
    md = report_markdown(rows, suite)
    assert "| diverged |" in md and "| robust | **all** | 0/2 | 1 |" in md


def test_run_stable_says_bounded_and_linear_loop_apart(tmp_path, capsys):
    """H∞'s r2 step ends where its sampled loop is unstable (+1.07 1/s at θ2 + 1 rad): bounded on
    MuJoCo for a second, and not stable — the JSON says both."""
    assert main(["run", "--controller", "controllers/hinf.npz", "--start", "30deg,60deg", "--target",
                 "30deg,117.2958deg", "--profile", "step", "--duration", "1", "--json",
                 "--out", str(tmp_path / "h.rrd")]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["mujoco_bounded"] is True and d["linear_loop_stable"] == {"start": True, "target": False}
    assert d["stable"] is False


@pytest.mark.parametrize("alone", [True, False])
def test_a_non_finite_torque_ends_the_run_as_a_failure(alone):
    """A law that returns NaN (then inf) at 20 ms is not a stable run (MuJoCo would zero the torque
    with a warning and go on): it stops there, alone (the lean path) or in a batch, and says why."""
    from flexsim.linear.control_laws import CallableLaw

    spec = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    arm = MujocoArm.from_spec(spec)

    def bad(t, m):
        return (0.0, math.nan) if 0.02 <= t < 0.03 else (math.inf, 0.0) if t >= 0.03 else (1e-3, 0.0)

    ref = Reference((0.5, 1.0), (0.5, 1.0), "quintic", 0.1)
    runs = [ClosedLoopRun(spec, arm, CallableLaw(bad, name="bad"), ref, RunOptions(0.1))]
    if not alone:
        runs.append(ClosedLoopRun(spec, arm, read_controller(REC)[0], ref, RunOptions(0.1)))
    results = run_closed_loops(runs, linear_twin=False)
    r = results[0]
    assert not r.stable and len(r.time_s) == 20 and "not finite" in r.message
    assert np.all(np.isfinite(r.torque))
    if not alone:
        assert results[1].stable and len(results[1].time_s) == 100
