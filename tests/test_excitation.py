"""Excitation (flexsim.identify.excitation, flexsim excite): each signal within its band and amplitude, the
multisine's joints on disjoint frequencies, the experiment checked on MuJoCo against the joint
range and the budget, and the plan and the log written."""

import numpy as np
import pytest

from flexsim.errors import SpecError
from flexsim.identify.excitation import excitation
from flexsim.io.logs import read_log


def _spectrum(x, rate):
    X = np.fft.rfft(x, axis=0) / len(x)
    return np.fft.rfftfreq(len(x), 1 / rate), np.abs(X)


def test_the_multisine_excites_its_band_only_on_interleaved_bins():
    rate, T = 1000.0, 4.0
    u = excitation("multisine", T, rate, (2.0, 50.0), (0.02, 0.01))
    assert np.abs(u).max(axis=0) == pytest.approx([0.02, 0.01], rel=1e-12)       # the amplitude is its peak
    f, X = _spectrum(u, rate)
    power = X ** 2
    inside = (f >= 2.0 - 1e-9) & (f <= 50.0 + 1e-9)
    assert power[~inside].sum() < 1e-20 * power.sum()                              # nothing outside the band
    on1, on2 = power[:, 0] > 1e-6 * power[:, 0].max(), power[:, 1] > 1e-6 * power[:, 1].max()
    assert not np.any(on1 & on2)                                                   # disjoint: the inputs separate
    assert on1.sum() + on2.sum() == int(50 * T) - int(2 * T) + 1                   # every bin k/T of the band
    crest = np.abs(u[:, 0]).max() / np.sqrt(np.mean(u[:, 0] ** 2))
    assert crest < 2.0                                                             # Schroeder: ~1.4–1.8, not √(2N)


def test_the_chirp_and_the_prbs():
    rate = 1000.0
    c = excitation("chirp", 10.0, rate, (1.0, 40.0), 0.01)
    assert np.abs(c).max() <= 0.01 + 1e-15
    assert np.all(c[5000:, 0] == 0) and np.all(c[:5000, 1] == 0)                  # one joint, then the other
    f, X = _spectrum(c[:5000, 0], rate)
    assert (X[f > 60] ** 2).sum() < 1e-3 * (X ** 2).sum()
    p = excitation("prbs", 2.0, rate, (1.0, 100.0), 0.005, seed=3)
    assert set(np.unique(p)) == {-0.005, 0.005}
    assert np.all(p[::10] == p[9::10])                                             # held 10 samples at 100 Hz
    assert abs(p[:, 0].mean()) < 0.1 * 0.005 and not np.array_equal(p[:, 0], p[:, 1])
    for bad, words in [(dict(kind="sine"), "one of multisine"), (dict(band_hz=(10.0, 600.0)), "Nyquist"),
                       (dict(band_hz=(1.0, 1.2), duration_s=1.0), "fewer than two")]:
        args = dict(kind="multisine", duration_s=2.0, rate_hz=rate, band_hz=(1.0, 50.0), amplitude_nm=0.01) | bad
        with pytest.raises(SpecError, match=words):
            excitation(**args)


def test_excite_writes_the_plan_and_the_log_and_refuses_beyond_the_joint_range(tmp_path, capsys):
    from flexsim.cli import main

    plan, log = tmp_path / "plan.csv", tmp_path / "log.parquet"
    assert main(["excite", "--duration", "2", "--band", "2,60", "--out", str(plan), "--log", str(log)]) == 0
    lines = plan.read_text().splitlines()
    assert lines[1] == "time [s],excitation1 [N·m],excitation2 [N·m]" and len(lines) == 2 + 2000
    rows = np.array([[float(v) for v in line.split(",")] for line in lines[2:]])
    assert np.array_equal(rows[:, 1:], excitation("multisine", 2.0, 1000.0, (2.0, 60.0), 0.01))
    got = read_log(log)
    assert len(got) == 2000 and "strain_root1" in got.columns
    assert got.provenance["excitation"]["signal"] == "multisine"
    assert np.abs(got.columns["theta2"] - got.columns["theta2"][0]).max() < 0.1
    capsys.readouterr()
    assert main(["excite", "--duration", "2", "--amplitude", "0.3", "--joint-range", "0.001", "--out",
                 str(tmp_path / "p2.csv")]) == 2
    err = capsys.readouterr().err
    assert "beyond the joint range ±0.001 rad: lower the amplitude" in err and not (tmp_path / "p2.csv").exists()


def test_the_frequency_response_identified_from_a_mujoco_log_is_the_fems():
    """The rig's arm with ideal sensors and no Coulomb friction (its current loop and gauges'
    filter kept), a 5 s multisine twice beside the rig controller on MuJoCo, the log's indirect
    closed-loop estimate of the plant against the FEM plant sampled with the torques held (ZOH):
    every torque-to-output response within 6 % (median over the excited bins), and the flexible
    modes read from the strain responses' peaks at the FEM's frequencies within 1 %."""
    from flexsim.io.controller_files import load_controller
    from flexsim.identify.excitation import run_excitation
    from flexsim.model.fem import arm_fem
    from flexsim.identify.identification import closed_loop_frf, modal_peaks
    from flexsim.linear.linear_sim import zoh_discretize
    from flexsim.io.logs import log_from_run
    from flexsim.model.mujoco_arm import MujocoArm
    from flexsim.resources import CONTROLLERS_DIR, MODELS_DIR
    from flexsim.model.spec import arm_spec_as_dict, arm_spec_from_dict, load_arm_spec

    rig = load_arm_spec(MODELS_DIR / "two_link_rig.toml")
    d = arm_spec_as_dict(rig)
    d["sensors"] = {**d["sensors"], "encoder_counts_per_rev": [0, 0], "strain_noise": 0.0}
    d["actuators"] = {**d["actuators"], "coulomb_nm": [0.0, 0.0]}
    spec = arm_spec_from_dict(d, source=rig.source)
    K, _ = load_controller(CONTROLLERS_DIR / "rig_robust.npz")
    r = np.tile(excitation("multisine", 5.0, 1000.0, (5.0, 80.0), 0.01), (2, 1))
    run = run_excitation(spec, MujocoArm.from_spec(spec), K, spec.initial_angles_rad, r, 1000.0, 0.1)
    outputs = ("strain_root1", "strain_root2", "theta1", "theta2")
    frf = closed_loop_frf(log_from_run(run.result, spec), r, outputs)
    fem = arm_fem(spec)
    A, B, C = fem.state_matrices(outputs)
    Phi, Gam = zoh_discretize(A, B, 1e-3)
    z = np.exp(2j * np.pi * frf.frequency_hz * 1e-3)
    G = np.array([C @ np.linalg.solve(zi * np.eye(A.shape[0]) - Phi, Gam) for zi in z])
    err = np.median(np.abs(frf.response - G) / np.abs(G), axis=0)
    assert err.max() < 0.06, err
    modes = fem.modes.frequencies_hz[:3]
    seen = [f for f, _ in modal_peaks(frf, 1, 0, 2, min_hz=10)] + [f for f, _ in modal_peaks(frf, 0, 0, 2, min_hz=10)]
    for f_fem in modes:
        assert min(abs(f - f_fem) / f_fem for f in seen) < 0.01, (f_fem, seen)
