"""Coulomb friction compensation at rest (flexsim.sim.friction_compensation): the rule sample by
sample against hand computations, its breakaway on MuJoCo against the joint's stated friction, the
rig's stuck joints brought into the band and at rest, the frictionless arm left alone, and the
file rule, CLI and errors."""

import json
import math

import control
import numpy as np
import pytest

from flexsim.io.controller_files import load_controller
from flexsim.errors import SpecError
from flexsim.sim.friction_compensation import FrictionCompensation, FrictionStage
from flexsim.model.mujoco_arm import MujocoArm
from flexsim.sim.mujoco_loop import ClosedLoopRun, Reference, RunOptions, run_closed_loops
from flexsim.resources import CONTROLLERS_DIR, MODELS_DIR
from flexsim.model.spec import arm_spec_as_dict, arm_spec_from_dict, load_arm_spec

RIG = MODELS_DIR / "two_link_rig.toml"
BAND = math.radians(0.01)


def _rig(**actuators):
    spec = load_arm_spec(RIG)
    d = arm_spec_as_dict(spec)
    d["actuators"] = {**d["actuators"], **actuators}
    return arm_spec_from_dict(d, source=spec.source)


def _stage(rule, dt=1e-3):
    return FrictionStage([rule], dt)


def _step(stage, ref, reading):
    ref, reading = np.atleast_2d(ref).astype(float), np.atleast_2d(reading).astype(float)
    return stage.torque(slice(None), ref, reading, ref - reading)[0]


def test_the_rule_sample_by_sample():
    """Off while the reference moves; f̂·sign(e) outside the band; nothing inside; f̂ ramps by
    ramp·dt per sample once the reading has been still for stuck_s; it shrinks when the error leaves
    the band on the other side; a new move resets it."""
    rule = FrictionCompensation(coulomb_nm=(2e-3, 1e-3), ramp_nm_s=(0.5, 0.25), deadband_rad=1e-4,
                                resolution_rad=1e-5, stuck_s=0.005, shrink=0.5)
    s = _stage(rule)
    assert np.array_equal(_step(s, (0.0, 0.0), (0.0, 0.0)), [0, 0])          # the first sample: a move starts
    assert np.array_equal(_step(s, (0.1, 0.1), (0.0, 0.0)), [0, 0])          # the reference moved
    # at rest: error +1 mrad on the shoulder, −1 mrad on the elbow, inside the band … outside
    tau = _step(s, (0.1, 0.1), (0.099, 0.101))
    assert tau == pytest.approx([2e-3, -1e-3], abs=0)
    tau = _step(s, (0.1, 0.1), (0.1 - 5e-5, 0.101))                           # shoulder inside the band
    assert tau[0] == 0.0 and tau[1] == -1e-3
    # the elbow's reading stays put: the 5th sample at rest (stuck_s / dt) starts the ramp
    for n in range(2, 12):
        tau = _step(s, (0.1, 0.1), (0.1 - 5e-5, 0.101))
        ramps = max(0, n - 5 + 1)
        assert tau[1] == pytest.approx(-(1e-3 + ramps * 0.25e-3), rel=1e-12)
    f_before = -tau[1]
    # the elbow overshoots to the other side: f̂ halves, the push turns
    tau = _step(s, (0.1, 0.1), (0.1 - 5e-5, 0.0995))
    assert tau[1] == pytest.approx(0.5 * f_before, rel=1e-12)
    # a new move: off, and f̂ back to the spec's friction
    assert np.array_equal(_step(s, (0.2, 0.2), (0.1, 0.1)), [0, 0])
    tau = _step(s, (0.2, 0.2), (0.1, 0.1))
    assert tau == pytest.approx([2e-3, 1e-3], abs=0)


def test_a_row_without_the_rule_gets_nothing_and_rows_do_not_mix():
    rule = FrictionCompensation(coulomb_nm=(2e-3, 1e-3), ramp_nm_s=(0.02, 0.01))
    both = FrictionStage([rule, None], 1e-3)
    alone = FrictionStage([rule], 1e-3)
    ref = np.array([[0.1, 0.1], [0.1, 0.1]])
    reading = np.array([[0.099, 0.1011], [0.099, 0.1011]])
    for _ in range(30):
        tau = both.torque(slice(None), ref, reading, ref - reading)
        own = alone.torque(slice(None), ref[:1], reading[:1], ref[:1] - reading[:1])
        assert np.array_equal(tau[1], [0, 0]) and np.array_equal(tau[0], own[0])


def _p_controller(kp):
    return control.ss(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)), np.diag(kp))


def test_breakaway_is_where_the_compensation_meets_the_joints_friction():
    """A high-friction elbow held off its target by a P controller whose torque kp·e0 is below
    its friction f: alone it never moves (stiction); with the compensation ramping from f̂₀, the
    elbow stays put while kp·e + f̂ < f and starts to turn once the torque reaches f (MuJoCo's
    ``frictionloss`` constraint, which the compensation knows nothing of)."""
    f, kp, e0, f0, r = 0.02, (0.0, 2.0), 4e-3, 2e-3, 0.1            # kp·e0 = 8 mN·m < f
    spec = _rig(coulomb_nm=[0.05, f])
    arm = MujocoArm.from_spec(spec)
    start = (0.5, 1.0)
    ref = Reference(start, (0.5, 1.0 + e0), "step", 0.0)
    rule = FrictionCompensation(coulomb_nm=(0.0, f0), ramp_nm_s=(0.0, r),
                                resolution_rad=spec.sensors.quantum_rad(spec.actuators)[1], stuck_s=0.01)
    run = run_closed_loops([ClosedLoopRun(spec, arm, _p_controller(kp), ref, RunOptions(0.3), None, rule)],
                           linear_twin=False)[0]
    moved = np.nonzero(np.abs(run.theta[:, 1] - start[1]) > 1e-5)[0]
    assert moved.size, "the compensation never broke the elbow free"
    tau = run.torque[:, 1]
    assert tau[:moved[0]].max() < f * 1.02 and tau[moved[0]] >= f           # moves only once f is reached …
    assert tau[moved[0] - 5] < f <= tau[moved[0]]                           # … and within a few samples of it
    comp = run.controller_signals["friction_compensation/torque2"][1]
    assert comp[1] == f0 and comp[moved[0]] == pytest.approx(f - kp[1] * e0, rel=0.05)
    # without the compensation the elbow never moves
    still = run_closed_loops([ClosedLoopRun(spec, arm, _p_controller(kp), ref, RunOptions(0.3))], linear_twin=False)[0]
    assert np.abs(still.theta[:, 1] - start[1]).max() < 1e-5


@pytest.fixture(scope="module")
def rig_controller():
    return load_controller(CONTROLLERS_DIR / "rig_robust.npz")[0]


def _move(spec, K, rule, duration=3.5):
    arm = MujocoArm.from_spec(spec)
    ref = Reference((0.0, -math.pi / 2), (math.radians(30), -math.radians(60)), "quintic", 1.0)
    return run_closed_loops([ClosedLoopRun(spec, arm, K, ref, RunOptions(duration, seed=3), None, rule)],
                            linear_twin=False)[0]


def test_stuck_joints_end_in_the_band_and_at_rest(rig_controller):
    """2.5× the rig's friction: the linear controller alone leaves a joint stuck out of the
    settling band (within f/k, far beyond it); with the compensation both joints end inside the
    dead band plus half a count, at rest for the last second (no stick-slip hunt)."""
    spec = _rig(coulomb_nm=[5e-3, 2.5e-3])
    rule = FrictionCompensation.for_spec(_rig())
    plain, compensated = _move(spec, rig_controller, None), _move(spec, rig_controller, rule)
    target = np.array([math.radians(30), -math.radians(60)])
    assert np.abs(plain.theta[-1] - target).max() > 5 * BAND
    final = np.abs(compensated.theta[-1] - target)
    assert final.max() < rule.deadband_rad + 0.5 * rule.resolution_rad
    last = compensated.theta[-1000:]
    assert np.ptp(last, axis=0).max() < 1e-5                     # stuck inside the band: not a count moves


def test_on_a_frictionless_arm_the_estimate_shrinks_away(rig_controller):
    """No friction: every push overshoots, f̂ shrinks, and the joints end inside the band; the
    compensation's last second is a small fraction of the spec's friction."""
    spec = _rig(coulomb_nm=[0.0, 0.0])
    rule = FrictionCompensation.for_spec(_rig())
    run = _move(spec, rig_controller, rule)
    target = np.array([math.radians(30), -math.radians(60)])
    assert np.abs(run.theta[-300:] - target).max() < BAND
    for j in (1, 2):
        estimate = run.controller_signals[f"friction_compensation/estimate{j}"][1]
        assert estimate[-1] < 0.3 * rule.coulomb_nm[j - 1]


def test_the_rule_round_trips_and_bad_values_name_the_field():
    rule = FrictionCompensation.for_spec(_rig())
    assert rule.coulomb_nm == (2e-3, 1e-3) and rule.ramp_nm_s == pytest.approx((0.02, 0.01))
    assert rule.resolution_rad == pytest.approx(2 * math.pi / 100_000)
    assert FrictionCompensation.from_record({"friction_compensation": json.loads(json.dumps(rule.to_dict()))}) == rule
    assert FrictionCompensation.from_record({}) is None
    for body, needle in [({"shrink": 1.5}, "shrink"), ({"deadband_rad": 0.0}, "deadband_rad"),
                         ({"coulomb_nm": [1e-3]}, "coulomb_nm"), ({"stuck_s": float("nan")}, "stuck_s"),
                         ({"gain": 1.0}, "unknown keys")]:
        with pytest.raises(SpecError, match=needle):
            FrictionCompensation.from_record({"friction_compensation": {**rule.to_dict(), **body}})
    with pytest.raises(SpecError, match="deadband_rad .*half a step"):
        FrictionCompensation.for_spec(_rig(), deadband_rad=3e-5)
    with pytest.raises(SpecError, match="coulomb_nm"):
        FrictionCompensation.for_spec(load_arm_spec(MODELS_DIR / "two_link_motors.toml"))


def test_shape_writes_the_rule_and_run_turns_it_off(tmp_path, capsys):
    from flexsim.cli import main

    out = tmp_path / "fc.npz"
    assert main(["shape", "--controller", str(CONTROLLERS_DIR / "rig_robust.npz"), "--friction-compensation", "spec",
                 "--out", str(out)]) == 0
    capsys.readouterr()
    record = json.loads(out.with_suffix(".json").read_text())
    assert FrictionCompensation.from_record(record) == FrictionCompensation.for_spec(_rig())
    common = ["run", "--controller", str(out), "--start", "0,-90deg", "--target", "30deg,-60deg", "--duration", "2.5",
              "--json", "--overwrite"]
    assert main(common + ["--out", str(tmp_path / "a.rrd")]) == 0
    on = json.loads(capsys.readouterr().out)
    assert main(common + ["--out", str(tmp_path / "b.rrd"), "--friction-compensation", "none"]) == 0
    off = json.loads(capsys.readouterr().out)
    err_on = max(abs(on["theta1"]["steady_state_error_rad"]), abs(on["theta2"]["steady_state_error_rad"]))
    err_off = max(abs(off["theta1"]["steady_state_error_rad"]), abs(off["theta2"]["steady_state_error_rad"]))
    assert err_on < BAND < err_off


def test_the_committed_rig_controller_with_compensation_settles_where_the_feedback_alone_sticks():
    """controllers/rig_robust_fc.npz is rig_robust's feedback with the rig spec's own rule; on the
    rig suite's 2.5×-friction move and its frictionless one (MuJoCo, the suite's own rows) it
    settles in the 0.01° band, where rig_robust_2dof — the same feedback, shaping and feedforward
    without it — sticks out of the band at 2.5× friction."""
    from flexsim.evaluation.runner import case_rows
    from flexsim.evaluation.suite import load_suite

    K_fc, record = load_controller(CONTROLLERS_DIR / "rig_robust_fc.npz")
    K, _ = load_controller(CONTROLLERS_DIR / "rig_robust.npz")
    assert np.array_equal(K_fc.A, K.A) and np.array_equal(K_fc.D, K.D)
    assert FrictionCompensation.from_record(record) == FrictionCompensation.for_spec(_rig())
    suite = load_suite(MODELS_DIR / "scenarios" / "rig.toml")
    cases = [c for c in suite.cases if c.case_id in ("rig-friction-004", "rig-friction-007")]
    items = [(str(CONTROLLERS_DIR / f), c) for f in ("rig_robust_fc.npz", "rig_robust_2dof.npz") for c in cases]
    rows = case_rows(items, suite.arm_spec)
    fc, plain = rows[:2], rows[2:]
    assert all(r["success"] for r in fc), [(r["case_id"], r["final_error_rad"]) for r in fc]
    assert not plain[1]["settled"] and plain[1]["final_error_rad"] > 5 * BAND


def test_the_evaluation_names_the_controllers_that_compensate():
    from flexsim.cli.evaluate import _compensated

    files = [str(CONTROLLERS_DIR / f) for f in ("rig_robust_fc.npz", "rig_robust_2dof.npz")]
    assert _compensated(files) == {"rig_robust_fc": (2e-3, 1e-3)}


def test_the_rig_recommended_controller_settles_the_noise_case_the_rig_robust_one_misses():
    """controllers/rig_recommended.npz is rig_both's feedback (held stable on the rig and on the
    arm without lag and filter) with ZV, rigid feedforward and the rig's compensation rule. On
    the standard suite's arm (MuJoCo, the suite's own row) its noise-001 run ends in the band, where
    rig_robust_fc — the rig-only feedback with the same two-DOF parts — ends 0.25 mrad off."""
    from flexsim.evaluation.runner import case_rows
    from flexsim.evaluation.suite import load_suite

    K_rec, record = load_controller(CONTROLLERS_DIR / "rig_recommended.npz")
    K, _ = load_controller(CONTROLLERS_DIR / "rig_both.npz")
    assert np.array_equal(K_rec.A, K.A) and np.array_equal(K_rec.D, K.D)
    assert FrictionCompensation.from_record(record) == FrictionCompensation.for_spec(_rig())
    suite = load_suite(MODELS_DIR / "scenarios" / "standard.toml")
    case = next(c for c in suite.cases if c.case_id == "noise-001")
    rec, fc = case_rows([(str(CONTROLLERS_DIR / f), case) for f in ("rig_recommended.npz", "rig_robust_fc.npz")],
                        suite.arm_spec)
    assert rec["success"] and rec["final_error_rad"] < BAND
    assert not fc["success"] and fc["final_error_rad"] > BAND
