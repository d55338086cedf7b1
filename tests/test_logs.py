"""Rig logs (flexsim.io.logs): a run logged as a rig would log it, read back to the bit from CSV and
Parquet, and every malformed file refused in one line naming the column and row."""

import json
import math

import numpy as np
import pytest

from flexsim.io.controller_files import load_controller
from flexsim.errors import SpecError
from flexsim.io.logs import COLUMNS, RigLog, log_from_run, read_log, write_log
from flexsim.model.mujoco_arm import MujocoArm
from flexsim.sim.mujoco_loop import ClosedLoopRun, Reference, RunOptions, run_closed_loops
from flexsim.resources import CONTROLLERS_DIR, MODELS_DIR
from flexsim.model.spec import load_arm_spec


@pytest.fixture(scope="module")
def rig_run():
    spec = load_arm_spec(MODELS_DIR / "two_link_rig.toml")
    K, _ = load_controller(CONTROLLERS_DIR / "rig_robust.npz")
    ref = Reference((0.0, -math.pi / 2), (0.2, -1.4), "quintic", 0.3)
    run = run_closed_loops([ClosedLoopRun(spec, MujocoArm.from_spec(spec), K, ref, RunOptions(0.5, seed=4))],
                           linear_twin=False)[0]
    return spec, run


def test_a_run_logs_what_the_controller_was_given_and_reads_back_to_the_bit(rig_run, tmp_path):
    spec, run = rig_run
    log = log_from_run(run, spec, "controllers/rig_robust.npz")
    q = np.array(spec.sensors.quantum_rad(spec.actuators))
    # the encoders as the controller read them: round(θ/q)·q of the true angle (no noise in this run)
    assert np.array_equal(log.columns["theta1"], np.round(run.theta[:, 0] / q[0]) * q[0])
    assert np.array_equal(log.columns["tau2"], run.torque[:, 1])
    assert set(log.columns) == {"time", "tau1", "tau2", "theta1", "theta2", "strain_root1", "strain_root2", "v_tip",
                                "reference1", "reference2"}
    assert log.sample_period_s == pytest.approx(1e-3) and log.provenance["arm_spec"] == "two_link_rig"
    for suffix in (".csv", ".parquet"):
        back = read_log(write_log(log, tmp_path / f"run{suffix}"))
        assert list(back.columns) == list(log.columns)
        assert all(np.array_equal(back.columns[k], log.columns[k]) for k in log.columns), suffix
        assert back.provenance == json.loads(json.dumps(log.provenance))
    header = (tmp_path / "run.csv").read_text().splitlines()[1]
    assert header.startswith("time [s],tau1 [N·m],tau2 [N·m],theta1 [rad]")


def _csv(tmp_path, header, rows):
    p = tmp_path / "log.csv"
    p.write_text("\n".join([header] + [",".join(map(str, r)) for r in rows]) + "\n")
    return p


GOOD = "time [s],tau1 [N·m],tau2 [N·m],theta1 [rad],theta2 [rad]"
ROWS = [[0.0, 0, 0, 0, 0], [0.001, 0.1, 0, 0, 0], [0.002, 0.1, 0, 1e-4, 0]]


@pytest.mark.parametrize("header, rows, words", [
    ("time [s],tau1 [N·m],theta1 [rad],theta2 [rad]", [r[:2] + r[3:] for r in ROWS], "no column 'tau2' (N·m)"),
    (GOOD + ",torque3 [N·m]", [r + [0] for r in ROWS], "unknown column 'torque3'"),
    (GOOD.replace("theta1 [rad]", "theta1 [deg]"), ROWS, "column 'theta1' is in 'deg'; it must be in rad"),
    (GOOD.replace("theta2 [rad]", "theta2"), ROWS, "header 'theta2' names no unit"),
    (GOOD, [ROWS[0], [0.001, "nan", 0, 0, 0], ROWS[2]], "column 'tau1' row 2: nan is not a finite number"),
    (GOOD, [ROWS[0], [0.001, "x", 0, 0, 0], ROWS[2]], "column 'tau1' row 2: 'x' is not a number"),
    (GOOD, [ROWS[0], ROWS[2], ROWS[1]], "column 'time' row 3: 0.001 s does not increase"),
    (GOOD, ROWS + [[0.0045, 0, 0, 0, 0]], "column 'time' row 4: a step of 0.0025 s where the log's period is 0.001 s"),
    (GOOD, [ROWS[0], [0.001, 0, 0]], "row 2 has 3 values for 5 columns"),
    (GOOD, [ROWS[0]], "1 sample(s); a log needs two or more"),
])
def test_a_bad_csv_is_refused_naming_the_column(tmp_path, header, rows, words):
    with pytest.raises(SpecError, match=None) as info:
        read_log(_csv(tmp_path, header, rows))
    assert words in str(info.value) and "\n" not in str(info.value)


def test_units_written_another_common_way_are_read_and_a_good_csv_loads(tmp_path):
    log = read_log(_csv(tmp_path, GOOD.replace("N·m", "N m"), ROWS))
    assert log.columns["tau1"][1] == 0.1 and len(log) == 3


def test_a_parquet_log_needs_its_units(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    p = tmp_path / "log.parquet"
    pq.write_table(pa.table({k: [0.0, 1e-3] if k == "time" else [0.0, 0.0] for k in ("time", "tau1", "tau2", "theta1",
                                                                                     "theta2")}), str(p))
    with pytest.raises(SpecError, match="column 'time' states no unit"):
        read_log(p)
    (tmp_path / "junk.parquet").write_bytes(b"not parquet")
    with pytest.raises(SpecError, match="not a Parquet table"):
        read_log(tmp_path / "junk.parquet")
    with pytest.raises(SpecError, match="ends in .csv or .parquet"):
        read_log(tmp_path / "log.txt")


def test_every_column_has_a_unit_and_a_log_checks_itself():
    assert set(COLUMNS.values()) <= {"s", "N·m", "rad", "1", "m/s²", "m"}
    with pytest.raises(SpecError, match="column 'theta2' has 1 values for 2 times"):
        RigLog({"time": np.array([0.0, 1.0]), "tau1": np.zeros(2), "tau2": np.zeros(2), "theta1": np.zeros(2),
                "theta2": np.zeros(1)})


def test_run_log_writes_the_file_and_refuses_a_bad_one_before_any_work(tmp_path, capsys):
    from flexsim.cli import main

    base = ["run", "--controller", str(CONTROLLERS_DIR / "pd.npz"), "--duration", "0.3", "--out", str(tmp_path / "a.rrd")]
    assert main(base + ["--log", str(tmp_path / "a.csv")]) == 0
    log = read_log(tmp_path / "a.csv")
    assert len(log) == 300 and log.provenance["controller"].endswith("pd.npz") and "strain_root1" not in log.columns
    capsys.readouterr()
    assert main(base + ["--log", str(tmp_path / "a.txt"), "--overwrite"]) == 2
    assert "--log" in capsys.readouterr().err
    assert main(base + ["--log", str(tmp_path / "a.csv"), "--out", str(tmp_path / "b.rrd")]) == 2
    assert "--overwrite" in capsys.readouterr().err and not (tmp_path / "b.rrd").exists()
