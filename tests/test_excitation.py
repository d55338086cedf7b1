"""Excitation (flexsim.excitation, flexsim excite): each signal within its band and amplitude, the
multisine's joints on disjoint frequencies, the experiment checked on MuJoCo against the joint
range and the budget, and the plan and the log written."""

import numpy as np
import pytest

from flexsim.errors import SpecError
from flexsim.excitation import excitation
from flexsim.logs import read_log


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
