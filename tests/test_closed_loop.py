"""Committed controllers on the nonlinear MuJoCo arm; recordings; bad input."""

import json
import math
from pathlib import Path

import control
import numpy as np
import pytest

from flexsim.io.controller_files import load_controller
from flexsim.cli import main
from flexsim.errors import SimulationDiverged, SpecError
from flexsim.model.mujoco_arm import MujocoArm
from flexsim.io.record import read_recording, record_run
from flexsim.sim.mujoco_loop import Reference, RunOptions, run_closed_loop
from flexsim.model.spec import DAMPED_ARM_SPEC_PATH, load_arm_spec

ROOT = Path(__file__).resolve().parent.parent
NAMES = ("h2", "hinf", "mixed_n5")


@pytest.fixture(scope="module")
def spec():
    return load_arm_spec(DAMPED_ARM_SPEC_PATH)


@pytest.fixture(scope="module")
def arm(spec):
    return MujocoArm.from_spec(spec)


@pytest.fixture(scope="module")
def controllers():
    return {n: load_controller(ROOT / "controllers" / f"{n}.npz")[0] for n in NAMES}


def _tip_growth(r, move_end_s):
    """RMS tip deflection over the last 0.5 s over that of the 0.5 s after the move (> 1: growing)."""
    t, v = r.time_s, r.v_tip
    early = v[(t > move_end_s) & (t <= move_end_s + 0.5)]
    late = v[t > t[-1] - 0.5]
    return np.sqrt(np.mean(late**2)) / max(np.sqrt(np.mean(early**2)), 1e-12)


@pytest.mark.parametrize("name", NAMES)
def test_small_step_is_stable_and_matches_linear(spec, arm, controllers, name):
    th0 = spec.initial_angles_rad
    ref = Reference(th0, (th0[0] + math.radians(2), th0[1] + math.radians(2)), "step")
    r = run_closed_loop(spec, arm, controllers[name], ref, RunOptions(duration_s=2.0))
    assert r.stable
    lin = r.linear["theta"]
    for j in range(2):
        err = np.sqrt(np.mean((r.theta[:, j] - lin[:, j]) ** 2))
        scale = np.sqrt(np.mean((lin[:, j] - lin[0, j]) ** 2))
        assert err / scale < 0.10, (name, j, err / scale)
    assert abs(r.metrics["theta1"]["steady_state_error_rad"]) < math.radians(0.5)


@pytest.mark.parametrize("name", NAMES)
@pytest.mark.parametrize("move_deg", [(30, 0), (30, 30)], ids=["shoulder", "both"])
def test_thirty_degree_quintic(spec, arm, controllers, name, move_deg):
    """Large motion: the shoulder alone (θ1 drops out of the dynamics), and both joints (the
    elbow ends at 90°, away from the design's 60°)."""
    th0 = spec.initial_angles_rad
    target = (th0[0] + math.radians(move_deg[0]), th0[1] + math.radians(move_deg[1]))
    r = run_closed_loop(spec, arm, controllers[name], Reference(th0, target, "quintic", 1.0),
                        RunOptions(duration_s=3.0))
    assert r.stable and _tip_growth(r, 1.0) < 1.0
    assert np.all(np.abs(r.theta[-1] - target) < math.radians(3))


def test_h2_leaves_less_tip_vibration_than_hinf(spec, arm, controllers):
    th0 = spec.initial_angles_rad
    ref = Reference(th0, (th0[0] + math.radians(10), th0[1] + math.radians(5)), "step")
    tip = {n: run_closed_loop(spec, arm, controllers[n], ref, RunOptions(duration_s=2.0)).metrics["tip"]
           for n in ("h2", "hinf")}
    assert tip["h2"]["peak_m"] < tip["hinf"]["peak_m"]
    assert tip["h2"]["rms_m"] < tip["hinf"]["rms_m"]


def test_recording_holds_every_signal(spec, arm, controllers, tmp_path):
    th0 = spec.initial_angles_rad
    r = run_closed_loop(spec, arm, controllers["mixed_n5"], Reference(th0, (th0[0] + 0.2, th0[1] - 0.1), "quintic", 0.5),
                        RunOptions(duration_s=1.0))
    path = record_run(r, tmp_path / "run.rrd")
    rec = read_recording(path)
    n, nshape = len(r.time_s), len(r.shape_time_s)
    for entity in ("/signals/theta1/reference", "/signals/theta1/mujoco", "/signals/theta1/linear",
                   "/signals/theta2/mujoco", "/signals/v_tip/mujoco", "/signals/v_tip/linear", "/signals/torque/mujoco"):
        assert rec[entity]["rows"] == n, entity
    assert rec["/arm/mujoco"]["rows"] == nshape and rec["/arm/rigid"]["rows"] == nshape
    assert rec["__blueprints__"] == 1


def test_read_signals_gives_back_the_runs_arrays_in_their_units(spec, arm, controllers, tmp_path):
    """What a user reads back from a .rrd (:func:`flexsim.io.record.read_signals`) is the run in
    memory: times, angles in rad, v_tip in mm, both torques, the linear twin; a missing file and
    a file that is not a recording are refused by name."""
    from flexsim.errors import SpecError
    from flexsim.io.record import read_signals

    th0 = spec.initial_angles_rad
    r = run_closed_loop(spec, arm, controllers["mixed_n5"], Reference(th0, (th0[0] + 0.2, th0[1] - 0.1), "quintic", 0.3),
                        RunOptions(duration_s=0.4))
    s = read_signals(record_run(r, tmp_path / "run.rrd"))
    t, theta2, unit, names = s["/signals/theta2/mujoco"]
    np.testing.assert_allclose(t, r.time_s, rtol=0, atol=1e-9)
    np.testing.assert_array_equal(theta2[:, 0], r.theta[:, 1])
    assert unit == "rad" and names == ("MuJoCo",)
    assert s["/signals/v_tip/mujoco"].unit == "mm"
    np.testing.assert_allclose(s["/signals/v_tip/mujoco"].values[:, 0], 1e3 * r.v_tip, rtol=1e-15)
    torque = s["/signals/torque/mujoco"]
    assert torque.unit == "N·m" and torque.names == ("tau1", "tau2")
    np.testing.assert_array_equal(torque.values, r.torque)
    np.testing.assert_array_equal(s["/signals/theta1/linear"].values[:, 0], r.linear["theta"][:, 0])
    np.testing.assert_array_equal(s["/signals/theta1/reference"].values[:, 0], r.reference[:, 0])
    with pytest.raises(SpecError, match="no such file"):
        read_signals(tmp_path / "none.rrd")
    (tmp_path / "x.rrd").write_text("not a recording")
    with pytest.raises(SpecError, match="not a rerun recording"):
        read_signals(tmp_path / "x.rrd")


def test_destabilizing_controller_is_stopped_with_partial_recording(spec, arm, tmp_path, capsys):
    # Positive feedback on the joint errors: τ = −50·e.
    bad = control.ss([], [], [], -50 * np.eye(2), inputs=["e1", "e2"], outputs=["tau1", "tau2"])
    th0 = spec.initial_angles_rad
    with pytest.raises(SimulationDiverged, match="diverged") as exc:
        run_closed_loop(spec, arm, bad, Reference(th0, (th0[0] + 0.1, th0[1]), "step"), RunOptions(duration_s=2.0))
    partial = exc.value.trace
    assert not partial.stable and 0 < len(partial.time_s) < 2000
    path = record_run(partial, tmp_path / "partial.rrd")
    assert read_recording(path)["/signals/theta1/mujoco"]["rows"] == len(partial.time_s)


def test_run_cli_json(tmp_path, capsys):
    out = tmp_path / "r.rrd"
    code = main(["run", "--controller", str(ROOT / "controllers" / "mixed_n5.npz"), "--target", "40deg,70deg",
                 "--duration", "1.5", "--move-time", "0.5", "--out", str(out), "--json"])
    assert code == 0
    data = json.loads(capsys.readouterr().out)
    for key in ("theta1", "theta2", "tip", "torque", "stable", "recording"):
        assert key in data
    assert data["stable"] is True and out.exists()


def test_run_records_through_the_forked_writer_or_in_process(tmp_path, capsys, monkeypatch):
    """`flexsim run` hands its result to a writer forked at start (rerun's and the FEM's imports
    overlap the run; the linear twin is computed there); without one it does both itself. The same
    recording and the same twin either way, and the writer is reaped, also on an error."""
    import os

    from flexsim.io import recorder_process

    real_start = recorder_process.start
    summaries, started = {}, []
    for forked in (True, False):
        def start():
            handle = real_start() if forked else None
            started.append(handle)
            return handle
        monkeypatch.setattr(recorder_process, "start", start)
        out = tmp_path / f"r{forked}.rrd"
        assert main(["run", "--controller", str(ROOT / "controllers" / "pd.npz"), "--duration", "0.3",
                     "--move-time", "0.1", "--out", str(out), "--json"]) == 0
        summaries[forked] = json.loads(capsys.readouterr().out)
        rec = read_recording(out)
        assert rec["/signals/theta1/mujoco"]["rows"] == 300 and rec["/signals/theta1/linear"]["rows"] == 300
        assert main(["run", "--controller", str(tmp_path / "nope.npz"), "--out", str(tmp_path / "x.rrd")]) == 2
        assert not (tmp_path / "x.rrd").exists()
    assert summaries[True]["linear"] == summaries[False]["linear"] and summaries[True]["linear"]
    assert summaries[True]["theta1"] == summaries[False]["theta1"]
    assert [h is not None for h in started] == [True, True, False, False]
    for handle in filter(None, started):                       # recorded, or cancelled on the error: reaped
        with pytest.raises(ChildProcessError):
            os.waitpid(handle.pid, os.WNOHANG)


@pytest.mark.parametrize("argv,needle", [
    (["run", "--controller", "controllers/nope.npz"], "not found"),
    (["run", "--controller", "controllers/h2.npz", "--duration", "-1"], "--duration"),
])
def test_run_cli_bad_input(argv, needle, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    try:
        code = main(argv)
    except SystemExit as exc:          # argparse refuses the value itself
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and err.count("\n") == 0


def test_target_outside_pi_is_refused(capsys):
    with pytest.raises(SystemExit):
        main(["run", "--controller", "controllers/h2.npz", "--target", "4,0"])
    assert "within" in capsys.readouterr().err


def test_reference_profiles():
    ref = Reference((0.0, 0.0), (1.0, -1.0), "quintic", 2.0)
    y = ref(np.array([0.0, 1.0, 2.0, 3.0]))
    np.testing.assert_allclose(y[:, 0], [0.0, 0.5, 1.0, 1.0])
    with pytest.raises(SpecError):
        Reference((0.0, 0.0), (4.0, 0.0))


def test_view_without_display(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    f = tmp_path / "x.rrd"
    f.write_bytes(b"")
    assert main(["view", str(f)]) == 2
    assert "rerun" in capsys.readouterr().err


def test_torque_limit_and_seeded_noise(spec, arm, controllers):
    th0 = spec.initial_angles_rad
    ref = Reference(th0, (th0[0] + 0.3, th0[1]), "step")
    limited = run_closed_loop(spec, arm, controllers["hinf"], ref, RunOptions(duration_s=0.5, torque_limit_nm=0.05))
    assert np.abs(limited.torque).max() <= 0.05 + 1e-12
    free = run_closed_loop(spec, arm, controllers["hinf"], ref, RunOptions(duration_s=0.5))
    assert np.abs(free.torque).max() > 0.2      # the limit was active, and slows the move
    assert limited.theta[-1, 0] < free.theta[-1, 0]
    noisy = [run_closed_loop(spec, arm, controllers["h2"], ref, RunOptions(duration_s=0.3, noise_std_rad=1e-3, seed=s))
             for s in (7, 7, 8)]
    np.testing.assert_array_equal(noisy[0].torque, noisy[1].torque)
    assert not np.array_equal(noisy[0].torque, noisy[2].torque)


def test_paper_figures_and_table(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)                  # from anywhere: the controllers come from the project
    assert main(["paper", "--out", str(tmp_path), "--duration", "0.5"]) == 0
    for name in ("fig5_h2", "fig6_hinf", "fig7_mixed_sweep", "fig8_mixed_n5"):
        assert (tmp_path / f"{name}.png").read_bytes()[:4] == b"\x89PNG"
    table = (tmp_path / "metrics.md").read_text()
    assert "| hinf | r1 |" in table and "| mixed_n5 | r2 |" in table
    # H∞ after its r2 step sits where its sampled loop is unstable (+1.07 1/s on the full FEM at
    # θ2 + 1 rad): bounded for the half second on MuJoCo, growing; the table says both
    hinf_r2 = next(line for line in table.splitlines() if line.startswith("| hinf | r2 |"))
    assert hinf_r2.endswith("| True / False |")
    assert next(line for line in table.splitlines() if line.startswith("| h2 | r2 |")).endswith("| True / True |")
