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
    for ref, needle in (("own_controllers:NOT_A_CONTROLLER", "not a state space"),
                        ("no_such_module:K", "cannot import")):
        assert main(["run", "--controller", ref, "--out", str(tmp_path / "x.rrd")]) == 2
        err = capsys.readouterr().err
        assert needle in err and err.count("\n") == 1


def test_example_own_controller_runs(tmp_path):
    r = subprocess.run([sys.executable, "examples/own_controller.py", "--samples", "2", "--out", str(tmp_path / "o")],
                       cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "| K_PD | **all** |" in r.stdout and "| pd | **all** |" in r.stdout
