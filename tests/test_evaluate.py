"""Scenario suites and `flexsim evaluate`: the same rows one case at a time, in lock-step batches,
over processes and on a Dask cluster that loses a worker; resume without repeating finished
cases; divergence recorded as a failure; the fast path checked against the accurate one; one-line
suite errors."""

import json
import os
from pathlib import Path

import numpy as np
import pytest

from flexsim.cli import main
from flexsim.design.collocated import pd_controller
from flexsim.io.controller_files import save_controller
from flexsim.errors import SpecError
from flexsim.evaluation import evaluate, load_suite
from flexsim.evaluation.suite import suite_from_dict

ROOT = Path(__file__).resolve().parent.parent
REC = str(ROOT / "controllers" / "recommended.npz")
TUNED = str(ROOT / "controllers" / "tuned.npz")
PD = str(ROOT / "controllers" / "pd.npz")

SMALL = """
[suite]
name = "small"
seed = 7
arm_spec = "models/two_link_motors.toml"
duration_s = 0.4

[[family]]
name = "moves"
kind = "move"
move_time_s = 0.2
moves_deg = [[[30, 60], [35, 62]], [[0, -120], [-3, -118]]]

[[family]]
name = "bump"
kind = "disturbance"
at_deg = [[10, 40]]
pulse = [0.05, 0.02, 0.02, -0.01]

[[family]]
name = "spread"
kind = "move"
move_time_s = 0.2
moves_deg = [[[20, 50], [22, 52]]]
draws = 2
payload_kg = [0.0, 0.1]
e_factor = [0.9, 1.1]
noise_std_rad = 1e-5

[[family]]
name = "ws"
kind = "workspace"
move_time_s = 0.2
theta2_deg = [-120, 0, 120]
steps_deg = [[3, 3]]
delay_samples = 1
"""


@pytest.fixture()
def suite_file(tmp_path):
    p = tmp_path / "small.toml"
    p.write_text(SMALL)
    return p


def _strip(rows):
    return [{k: v for k, v in r.items() if k != "wall_s"} for r in rows]


def test_suite_expands_deterministically(suite_file):
    a, b = load_suite(suite_file), load_suite(suite_file)
    assert [c.case_id for c in a.cases] == ["moves-000", "moves-001", "bump-000", "spread-000", "spread-001",
                                            "ws-000", "ws-001", "ws-002"]
    assert a.cases == b.cases
    ws = [c for c in a.cases if c.family == "ws"]
    # θ2 moves towards the straight arm: from −120° up, from 0° up, from 120° down.
    assert [round(np.degrees(c.target_rad[1] - c.start_rad[1])) for c in ws] == [3, 3, -3]
    assert all(c.delay_samples == 1 for c in ws) and a.kinds["ws"] == "workspace"
    draws = [c.payload_kg for c in a.cases if c.family == "spread"]
    assert len(set(draws)) == 2 and all(0.0 <= d <= 0.1 for d in draws)
    assert load_suite().cases                                   # the standard suite loads


def test_one_at_a_time_batched_and_two_processes_give_the_same_rows(suite_file, tmp_path):
    suite = load_suite(suite_file)
    alone = evaluate([REC, PD], suite, tmp_path / "alone", workers=1, batch=1)
    batched = evaluate([REC, PD], suite, tmp_path / "batched", workers=1, batch=16)
    pooled = evaluate([REC, PD], suite, tmp_path / "pooled", workers=2, batch=3)
    assert len(alone) == 16
    assert _strip(alone) == _strip(batched) == _strip(pooled)      # bit for bit, not within a tolerance
    assert len({r["final_error_rad"] for r in alone}) > 8           # the cases really differ
    assert (tmp_path / "alone" / "results.parquet").stat().st_size > 0


def test_resume_repeats_nothing_finished(suite_file, tmp_path):
    suite = load_suite(suite_file)
    out = tmp_path / "run"
    first = evaluate([REC], suite, out)
    rows = sorted((out / "rows" / "recommended").glob("*.json"))
    stamps = {p: p.stat().st_mtime_ns for p in rows}
    rows[1].unlink()                                            # as if interrupted before that case
    again = evaluate([REC], suite, out)
    assert _strip(again) == _strip(first)
    for p in rows:
        if p != rows[1]:
            assert p.stat().st_mtime_ns == stamps[p]            # not recomputed
    # Editing a case in the suite makes its stored row stale: recomputed, the others kept.
    edited = suite_file.read_text().replace("pulse = [0.05, 0.02, 0.02, -0.01]", "pulse = [0.05, 0.02, 0.03, -0.01]")
    suite_file.write_text(edited)
    stamps = {p: p.stat().st_mtime_ns for p in rows}
    third = evaluate([REC], load_suite(suite_file), out)
    assert all(p.stat().st_mtime_ns == stamps[p] for p in rows)             # every old row kept as it was
    new = sorted(set((out / "rows" / "recommended").glob("*.json")) - set(rows))
    assert [p.name.split("-")[0] for p in new] == ["bump"]                  # one row computed, under its new key
    assert _strip(third) != _strip(first)


def test_a_diverging_case_is_a_failure_not_a_crash(suite_file, tmp_path):
    K, _ = pd_controller((500.0, 500.0), (5.0, 5.0), 1e5)       # far beyond what 1 kHz can hold
    from flexsim.design.arm_synthesis import ArmController

    bad = tmp_path / "wild.npz"
    save_controller(bad, ArmController("pd", K, {"name": "wild", "method": "pd"}))
    rows = evaluate([str(bad)], load_suite(suite_file), tmp_path / "out")
    assert rows and not any(r["success"] for r in rows)
    assert all(r["stable"] is False and "diverged" in r["error"] for r in rows)


@pytest.mark.parametrize("text,needle", [
    ("[suite]\nname='x'\n", "no [[family]]"),
    ("[suite]\nsped = 1\n[[family]]\nmoves_deg=[[[0,0],[1,1]]]\n", "sped"),
    ("[[family]]\nname='m'\nkind='jump'\nmoves_deg=[[[0,0],[1,1]]]\n", "kind"),
    ("[[family]]\nname='m'\nmoves_deg=[[[0,0],[1,400]]]\n", "moves_deg[0]"),
    ("[[family]]\nname='m'\nmoves_deg=[[[0,0],[1,1]]]\ndraws=0\n", "draws"),
    ("[[family]]\nname='m'\nmoves_deg=[[[0,0],[1,1]]]\ne_factor=[1.2, 0.8]\n", "e_factor"),
    ("[[family]]\nname='d'\nkind='disturbance'\nat_deg=[[0,0]]\npulse=[0,0.1]\n", "pulse"),
    ("[[family]]\nname='w'\nkind='workspace'\ntheta2_deg=[0]\nsteps_deg=[[1]]\n", "steps_deg[0]"),
    ("[[family]]\nname='w'\nkind='workspace'\nsteps_deg=[[1, 1]]\n", "theta2_deg"),
    ("[[family]]\nname='m'\nmoves_deg=[[[0,0],[1,1]]]\ndelay_samples=2\n", "delay_samples"),
    ("[[family]]\nname='m'\nmoves_deg=[[[0,0],[1,1]]]\nrate_hz=0\n", "rate_hz"),
    ("[[family]]\nname='m'\nmoves_deg=[[[0,0],[1,1]]]\narmature_factor=[0, 1]\n", "armature_factor"),
])
def test_bad_suite_files_name_the_field(text, needle, tmp_path, capsys):
    import tomllib

    with pytest.raises(SpecError, match=None) as exc:
        suite_from_dict(tomllib.loads(text), source="s.toml")
    assert needle in str(exc.value) and "\n" not in str(exc.value)
    f = tmp_path / "s.toml"
    f.write_text(text)
    assert main(["evaluate", "--controllers", REC, "--suite", str(f), "--out", str(tmp_path / "o")]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_evaluate_cli_writes_report(suite_file, tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["evaluate", "--controllers", f"{REC},{PD}", "--suite", str(suite_file), "--samples", "2",
                 "--out", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert len(data["rows"]) == 4
    report = (out / "report.md").read_text()
    assert "| recommended | **all** |" in report and "| pd | moves |" in report
    assert np.isfinite([r["final_error_rad"] for r in data["rows"]]).all()
    assert (out / "boxplots.png").stat().st_size > 10_000
    for stem in ("recommended", "pd"):                              # each controller's worst case, replayable
        w = data["worst_cases"][stem]
        assert Path(w["recording"]).stat().st_size > 10_000 and w["case_id"] in ("moves-000", "moves-001")


def test_workspace_heat_map_and_its_cases(suite_file, tmp_path, capsys):
    out = tmp_path / "ws"
    assert main(["evaluate", "--controllers", PD, "--suite", str(suite_file), "--out", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert str(out / "workspace.png") in data["figures"] and str(out / "workspace_tip.png") in data["figures"]
    assert [r["case_id"] for r in data["rows"] if r["family"] == "ws"] == ["ws-000", "ws-001", "ws-002"]


def test_fast_path_is_measured_and_refused_where_it_changes_outcomes(suite_file, tmp_path, capsys):
    from flexsim.evaluation import fast_path_error

    suite = load_suite(suite_file)
    pd = fast_path_error(PD, suite)
    assert pd["agree"] and pd["timestep_s"] == pytest.approx(1e-3)
    assert 0 < pd["max_theta_diff_rad"] < 0.05                  # different physics numerics, same outcomes
    # The tuned design's fast collocated loop diverges on the discrete integrator at 1 ms
    # (measured: at every step from 1.25e-4 s up), where the accurate path holds it.
    rec = fast_path_error(TUNED, suite)
    assert not rec["agree"]
    assert main(["evaluate", "--controllers", f"{PD},{TUNED}", "--suite", str(suite_file), "--fast",
                 "--out", str(tmp_path / "f")]) == 2
    assert "not a valid stand-in for tuned" in capsys.readouterr().err
    # outcomes alike, but the joints 5e-4 rad and the tip 18 % apart (measured): refused too
    assert main(["evaluate", "--controllers", PD, "--suite", str(suite_file), "--fast", "--out", str(tmp_path / "g")]) == 2
    assert "off by" in capsys.readouterr().err.splitlines()[-1]
    fast = evaluate([PD], suite, tmp_path / "fast", fast=True)
    assert all(r["fast"] for r in fast)
    with pytest.raises(SpecError, match="fast path"):           # an accurate resume must not mix in fast rows
        evaluate([PD], suite, tmp_path / "fast", fast=False)


def test_dask_local_cluster_gives_the_same_rows_even_when_a_worker_dies(suite_file, tmp_path):
    distributed = pytest.importorskip("distributed")
    suite = load_suite(suite_file)
    serial = evaluate([REC, PD], suite, tmp_path / "serial")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        import os
        import signal

        pids = client.run(os.getpid)                          # worker address → process id
        killed = []

        def progress(done, total, rate, eta):
            if rate > 0 and done < total and not killed:   # mid-evaluation: lose a worker, hard
                addr, pid = next(iter(pids.items()))
                os.kill(pid, signal.SIGKILL)
                killed.append(addr)

        rows = evaluate([REC, PD], suite, tmp_path / "dask", scheduler=client, progress=progress, batch=2)
    assert killed
    assert _strip(rows) == _strip(serial)


def test_a_clipped_torque_budget_is_a_success_when_the_arm_still_settles():
    """A real motor saturates: under a 0.2 N·m budget the tuned design's torque sits at the limit
    during the 60° move, and the case succeeds because the arm settles anyway (it would fail under
    "never touched the limit"); the row says how long the torque was clipped."""
    from flexsim.evaluation.runner import case_row

    suite = suite_from_dict({"suite": {"name": "clipped", "arm_spec": "models/two_link_motors.toml", "duration_s": 2.5},
                             "family": [{"name": "limits", "kind": "move", "profile": "quintic", "move_time_s": 0.5,
                                         "moves_deg": [[[0, 120], [-60, 60]]], "torque_limit_nm": 0.2}]},
                            source=str(ROOT / "s.toml"))
    case = suite.cases[0]
    row = case_row(TUNED, case, suite.arm_spec)
    assert row["stable"] and row["settled"] and row["success"]
    assert row["peak_torque_nm"] == pytest.approx(0.2, rel=1e-9)
    assert row["within_limits"] and 0 < row["time_at_limit_s"] < case.move_time_s + 1e-9


def _suite(name, pulse):
    return suite_from_dict({"suite": {"name": name, "arm_spec": "models/two_link_motors.toml", "duration_s": 0.3},
                            "family": [{"name": "bump", "kind": "disturbance", "at_deg": [[10, 40]],
                                        "pulse": pulse},
                                       {"name": "moves", "kind": "move", "move_time_s": 0.2,
                                        "moves_deg": [[[30, 60], [32, 61]]]}]}, source=str(ROOT / "s.toml"))


def test_two_same_named_suites_into_one_directory_lose_nothing(tmp_path):
    """Two suites both named 'suite' (case ids alike, one case different) into one directory:
    each gets all its rows, the shared case is shared, neither overwrites the other."""
    a, b = _suite("suite", [0.05, 0.02, 0.02, -0.01]), _suite("suite", [0.05, 0.02, 0.03, -0.01])
    ra = evaluate([REC], a, tmp_path / "out")
    rb = evaluate([REC], b, tmp_path / "out")
    assert [r["case_id"] for r in ra] == [r["case_id"] for r in rb] == ["bump-000", "moves-000"]
    assert ra[0]["case_key"] != rb[0]["case_key"] and ra[1] == rb[1]                # shared: the same stored row
    stored = sorted(p.name for p in (tmp_path / "out" / "rows" / "recommended").glob("*.json"))
    assert len(stored) == 3                                               # 2 + 2, one shared
    assert _strip(evaluate([REC], a, tmp_path / "out")) == _strip(ra)     # a's rows are still a's


def test_a_copied_controller_is_its_own_line(tmp_path):
    import shutil

    from flexsim.evaluation.report import summary_rows

    copy = tmp_path / "my_controller.npz"
    shutil.copy(ROOT / "controllers" / "hinf.npz", copy)
    shutil.copy(ROOT / "controllers" / "hinf.json", copy.with_suffix(".json"))
    rows = evaluate([str(ROOT / "controllers" / "hinf.npz"), str(copy)], _suite("s", [0.05, 0.02, 0.02, 0.0]),
                    tmp_path / "out")
    assert sorted({r["controller"] for r in rows}) == ["hinf", "my_controller"]
    assert {r["controller_name"] for r in rows} == {"hinf"}                 # the record's name, beside
    assert {r["controller_file"] for r in rows} == {str(ROOT / "controllers" / "hinf.npz"), str(copy)}
    assert sorted(s["controller"] for s in summary_rows(rows) if s["family"] is None) == ["hinf", "my_controller"]


def test_a_damaged_row_is_computed_again_and_a_lost_one_is_an_error(tmp_path, monkeypatch):
    from flexsim.errors import EvaluationError
    from flexsim.evaluation import runner

    suite = _suite("s", [0.05, 0.02, 0.02, 0.0])
    first = evaluate([REC], suite, tmp_path / "out")
    victim = next((tmp_path / "out" / "rows" / "recommended").glob("moves-000-*.json"))
    victim.write_text("[]\n")                                              # valid JSON, not a row
    assert _strip(evaluate([REC], suite, tmp_path / "out")) == _strip(first)
    # a row of another meaning (a field renamed, one more field) under the same key: computed again
    row = json.loads(victim.read_text())
    for edit in ({"settling_time_s": row["settling_after_move_s"]}, {"extra": 1}):
        stale = {k: v for k, v in row.items() if k not in ("settling_after_move_s",) or "extra" in edit}
        victim.write_text(json.dumps({**stale, **edit, "success": "yes"}) + "\n")
        assert _strip(evaluate([REC], suite, tmp_path / "out")) == _strip(first)
        again = json.loads(victim.read_text())
        assert set(again) == set(row) and {**again, "wall_s": 0} == {**row, "wall_s": 0}
    real = runner.write_text_atomic
    monkeypatch.setattr(runner, "write_text_atomic",
                        lambda p, text: None if "bump-000" in str(p) else real(p, text))   # a writer that loses one
    with pytest.raises(EvaluationError, match="bump-000"):
        evaluate([REC], suite, tmp_path / "other")


def test_a_relative_arm_spec_is_the_suite_files_neighbour(tmp_path):
    import shutil

    shutil.copy(ROOT / "models" / "two_link_motors.toml", tmp_path / "my_arm.toml")
    (tmp_path / "s.toml").write_text("[suite]\narm_spec = 'my_arm.toml'\n[[family]]\nname='m'\nmoves_deg=[[[0,0],[1,1]]]\n")
    assert load_suite(tmp_path / "s.toml").arm_spec == tmp_path / "my_arm.toml"
    # and the project's models/ when the suite's folder has no such file (the standard suite's way)
    assert load_suite().arm_spec.resolve() == (ROOT / "models" / "two_link_motors.toml").resolve()


def test_two_concurrent_evaluations_into_one_directory_lose_nothing(tmp_path):
    """Two `flexsim evaluate` processes started together into one --out, with two different suites
    both named 'suite': the second is refused in one line (exit 2) while the first runs; the first
    keeps every row and its report; run afterwards, the second shares the row that is the same."""
    import subprocess
    import sys
    import time

    for name, pulse in (("a", 0.02), ("b", 0.03)):
        (tmp_path / f"{name}.toml").write_text(
            '[suite]\nname = "suite"\narm_spec = "models/two_link_motors.toml"\nduration_s = 0.6\n'
            f'[[family]]\nname = "bump"\nkind = "disturbance"\nat_deg = [[10, 40]]\npulse = [0.05, 0.02, {pulse}, -0.01]\n'
            '[[family]]\nname = "moves"\nkind = "move"\nmove_time_s = 0.2\nmoves_deg = [[[30, 60], [32, 61]], [[0, 0], [5, 5]]]\n')
    out = tmp_path / "out"

    def start(name):                     # one case per batch: the first is busy for its other cases yet
        return subprocess.Popen([sys.executable, "-m", "flexsim.cli", "evaluate", "--controllers", REC, "--suite",
                                 str(tmp_path / f"{name}.toml"), "--workers", "1", "--batch", "1", "--out", str(out)],
                                cwd=ROOT,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=dict(os.environ, OPENBLAS_NUM_THREADS="1"))
    first = start("a")
    t0 = time.monotonic()
    while not list(out.glob("rows/*/*.json")) and time.monotonic() - t0 < 120:   # the first is writing
        assert first.poll() is None, first.stderr.read()
        time.sleep(0.05)
    second = start("b")
    _, err2 = second.communicate(timeout=120)
    _, err1 = first.communicate(timeout=300)
    assert first.returncode == 0, err1
    assert second.returncode == 2
    last = err2.strip().splitlines()[-1]
    assert "is in use by another evaluation running now" in last and "Traceback" not in err2
    rows_a = [json.loads(p.read_text()) for p in out.glob("rows/recommended/*.json")]
    assert sorted(r["case_id"] for r in rows_a) == ["bump-000", "moves-000", "moves-001"]
    assert "(3 cases per controller)" in (out / "report.md").read_text()
    # afterwards the second runs, shares the two moves (the same rows) and adds its own bump
    again = start("b")
    _, err3 = again.communicate(timeout=300)
    assert again.returncode == 0, err3
    assert len(list(out.glob("rows/recommended/*.json"))) == 4
