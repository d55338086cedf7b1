"""Bring your own controller: a python-control StateSpace named ``module:object`` runs and is
evaluated like a committed file — equal to the file, the same rows."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from flexsim.cli import main
from flexsim.evaluation import evaluate
from flexsim.evaluation.suite import suite_from_dict

ROOT = Path(__file__).resolve().parent.parent
PD = str(ROOT / "controllers" / "pd.npz")
NAMING = ("controller", "controller_name", "controller_file", "case_key", "wall_s")


def _suite():
    return suite_from_dict({"suite": {"name": "own", "arm_spec": "models/two_link_motors.toml", "duration_s": 0.4},
                            "family": [{"name": "moves", "kind": "move", "move_time_s": 0.2,
                                        "moves_deg": [[[30, 60], [33, 62]], [[0, -90], [2, -88]]]},
                                       {"name": "noisy", "kind": "move", "move_time_s": 0.2, "noise_std_rad": 1e-4,
                                        "moves_deg": [[[30, 60], [33, 62]]]}]}, source=str(ROOT / "s.toml"))


def _strip(rows):
    return [{k: v for k, v in r.items() if k not in NAMING} for r in rows]


def test_a_statespace_equal_to_a_file_gives_the_files_rows(tmp_path):
    rows = evaluate([PD, "own_controllers:PD"], _suite(), tmp_path / "out")
    file_rows = [r for r in rows if r["controller"] == "pd"]
    obj_rows = [r for r in rows if r["controller"] == "PD"]
    assert len(file_rows) == len(obj_rows) == 3
    assert _strip(file_rows) == _strip(obj_rows)                           # the same bits
    assert {r["controller_file"] for r in obj_rows} == {"own_controllers:PD"}


def test_a_discrete_statespace_runs_at_its_own_rate_only(tmp_path, capsys):
    rows = evaluate(["own_controllers:PD_1KHZ", PD], _suite(), tmp_path / "out")
    a = [r for r in rows if r["controller"] == "PD_1KHZ"]
    b = [r for r in rows if r["controller"] == "pd"]
    for ra, rb in zip(a, b):                                            # inverse Tustin, then Tustin: to rounding
        assert ra["success"] == rb["success"]
        np.testing.assert_allclose(ra["final_error_rad"], rb["final_error_rad"], rtol=1e-6)
        np.testing.assert_allclose(ra["peak_torque_nm"], rb["peak_torque_nm"], rtol=1e-6)
    assert main(["run", "--controller", "own_controllers:PD_500HZ", "--duration", "0.1",
                 "--out", str(tmp_path / "r.rrd")]) == 2
    assert "discrete at 500 Hz; the run samples at 1000 Hz" in capsys.readouterr().err


def test_run_takes_a_reference_and_refuses_a_bad_one(tmp_path, capsys):
    assert main(["run", "--controller", "own_controllers:PD", "--config", str(ROOT / "models" / "two_link_motors.toml"),
                 "--duration", "0.2", "--out", str(tmp_path / "r.rrd"),
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["stable"] is True
    for ref, needle in (("own_controllers:NOT_A_CONTROLLER", "not a controller"),
                        ("no_such_module:K", "cannot import")):
        assert main(["run", "--controller", ref, "--out", str(tmp_path / "x.rrd")]) == 2
        err = capsys.readouterr().err
        assert needle in err and err.count("\n") == 1


def test_example_own_controller_runs(tmp_path):
    r = subprocess.run([sys.executable, "examples/own_controller.py", "--samples", "2", "--out", str(tmp_path / "o")],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "| K_PD | **all** |" in r.stdout and "| pd | **all** |" in r.stdout


def test_the_readme_own_controller_runs_as_written_on_the_arm_evaluate_uses(tmp_path):
    """``flexsim run --controller examples.own_controller:K_PD`` with its defaults (as the README
    writes it) runs on the motor preset, the standard suite's arm, says so, and settles; before,
    an object without a record fell back to the damped preset without motors and diverged at
    0.024 s."""
    from flexsim.evaluation import load_suite

    r = subprocess.run([sys.executable, "-m", "flexsim.cli", "run", "--controller", "examples.own_controller:K_PD",
                        "--out", str(tmp_path / "k.rrd"), "--json"], cwd=ROOT, capture_output=True, text=True,
                       timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout)
    motors = load_suite().arm_spec
    assert Path(motors).name == "two_link_motors.toml"
    assert "has no record: it runs on models/two_link_motors.toml" in r.stderr
    assert out["stable"] is True and out["mujoco_bounded"] is True
    assert max(abs(out["theta1"]["steady_state_error_rad"]), abs(out["theta2"]["steady_state_error_rad"])) < 1e-3


_LAW_ONLY = NAMING + ("linear_final_error_rad",)           # a law has no linear twin


def test_a_callable_computing_the_files_law_gives_the_files_rows(tmp_path):
    """A callable object stepping controllers/pd.npz's law (scipy's bilinear transform, numpy
    products: an independent path) is evaluated like the file: the same rows, to rounding."""
    rows = evaluate([PD, "own_controllers:PD_CALLABLE"], _suite(), tmp_path / "out")
    a = [r for r in rows if r["controller"] == "pd"]
    b = [r for r in rows if r["controller"] == "PD_CALLABLE"]
    assert len(a) == len(b) == 3 and all(r["linear_final_error_rad"] is None for r in b)
    for ra, rb in zip(a, b):
        for k, v in ra.items():
            if k in _LAW_ONLY:
                continue
            if isinstance(v, float):
                np.testing.assert_allclose(rb[k], v, rtol=1e-8, atol=1e-15, err_msg=k)
            else:
                assert rb[k] == v, k
    assert b[0]["controller_name"] == "PD_CALLABLE"


def test_run_takes_a_plain_function_and_robust_refuses_it(tmp_path, capsys):
    assert main(["run", "--controller", "own_controllers:p_law", "--config", str(ROOT / "models" / "two_link_motors.toml"),
                 "--duration", "0.3", "--out", str(tmp_path / "p.rrd"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["mujoco_bounded"] is True and out["linear_loop_stable"] is None
    assert main(["robust", "--controller", "own_controllers:p_law"]) == 2
    err = capsys.readouterr().err
    assert "without a linear form" in err and err.count("\n") == 1
    assert main(["run", "--controller", "own_controllers:p_law", "--shaper", "zv", "--out", str(tmp_path / "q.rrd")]) == 2
    assert "--shaper zv" in capsys.readouterr().err


def test_a_gain_scheduled_law_blends_and_keeps_every_state():
    from flexsim.linear.control_laws import GainScheduledLaw, LinearLaw
    from own_controllers import PD as pd_ss

    soft = pd_ss * 0.5
    law = GainScheduledLaw([soft, pd_ss], [-1.0, 1.0])
    np.testing.assert_allclose(law.weights(0.5), [0.25, 0.75])
    np.testing.assert_allclose(law.weights(-3.0), [1.0, 0.0])
    law.reset(1e-3)
    a, b = LinearLaw(soft), LinearLaw(pd_ss)
    a.reset(1e-3), b.reset(1e-3)
    rng = np.random.default_rng(1)
    for k in range(50):                                    # θ2 sweeping across the grid
        th2 = -1.5 + 3.0 * k / 49
        m = {"t_s": k * 1e-3, "theta_rad": np.array([0.1, th2]), "reference_rad": np.zeros(2),
             "error_rad": rng.normal(0, 1e-3, 2), "v_tip_m": 0.0}
        w = law.weights(th2)
        np.testing.assert_allclose(law.update(m), w[0] * a.update(m) + w[1] * b.update(m), rtol=1e-12, atol=1e-18)
    sig = law.signals()
    assert sig["schedule/theta2"][1][-1] == pytest.approx(1.5)
    np.testing.assert_allclose(sig["schedule/weight_0"][1] + sig["schedule/weight_1"][1], 1.0)
    with pytest.raises(Exception, match="increase strictly"):
        GainScheduledLaw([soft, pd_ss], [1.0, -1.0])


def test_example_scheduled_runs_and_its_recording_shows_the_schedule(tmp_path):
    """Two LMI H∞ designs at θ2 = ∓60°, blended on the measured θ2, on MuJoCo."""
    from flexsim.io.record import blueprint_names, read_recording

    out = tmp_path / "s.rrd"
    r = subprocess.run([sys.executable, "examples/scheduled.py", "--out", str(out), "--duration", "2",
                        "--flexible-modes", "2"], cwd=ROOT,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "scheduling signal -60.0°" in r.stdout
    steps = [line for line in r.stdout.splitlines() if line.startswith("[")]
    assert [s[:5] for s in steps] == ["[1/3]", "[2/3]", "[3/3]"]          # progress before each long step
    entities = read_recording(out)
    assert entities["/controller/schedule/theta2"]["rows"] == 2000
    assert any(n.startswith("controller: schedule") for n in blueprint_names(out))


def test_a_batched_law_serves_a_whole_batch_in_one_call_and_each_arm_is_as_alone():
    from own_controllers import FILTERED_P, FilteredP

    from flexsim.evaluation.cases import case_run
    from flexsim.sim.mujoco_loop import run_closed_loops

    suite = _suite()
    runs = [case_run("own_controllers:FILTERED_P", c, suite.arm_spec) for c in suite.cases]
    assert all(r.controller is runs[0].controller for r in runs)          # one law object for the batch
    together = run_closed_loops(runs, linear_twin=False)
    n = len(together[0].time_s)
    assert FilteredP.calls == n                                           # one call per sample, all arms
    for r, t in zip(runs, together):
        alone = run_closed_loops([r], linear_twin=False)[0]
        np.testing.assert_array_equal(alone.theta, t.theta)
        np.testing.assert_array_equal(alone.torque, t.torque)
    assert FILTERED_P.batched and together[0].stable
