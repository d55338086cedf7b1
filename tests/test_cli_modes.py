"""`flexsim modes` end to end, through the console entry point's function."""

import json

import numpy as np
import pytest

from flexsim.cli import main
from flexsim.model.fem import link_fem


def test_modes_json(capsys, paper_spec):
    assert main(["modes", "--json", "--count", "6"]) == 0
    data = json.loads(capsys.readouterr().out)
    f = data["frequencies_hz"]
    assert data["elements"] == 10 and data["theta"] == pytest.approx(list(paper_spec.initial_angles_rad))
    assert len(f) == 6 and f == sorted(f) and f[0] > 0
    # The arm's fundamental lies below link 1's own clamped-free fundamental carrying nothing
    # (≈13.6 Hz) times a few: a coarse physical bracket, not a copied number.
    assert 5.0 < f[0] < 100.0


def test_modes_options_change_the_model(capsys):
    main(["modes", "--json", "--elements", "4", "--theta", "0,0deg"])
    a = json.loads(capsys.readouterr().out)
    main(["modes", "--json", "--elements", "4", "--theta", "0,90deg"])
    b = json.loads(capsys.readouterr().out)
    assert a["elements"] == 4 and b["theta"][1] == pytest.approx(np.pi / 2)
    assert not np.allclose(a["frequencies_hz"], b["frequencies_hz"])


def test_modes_table_and_plot(capsys, tmp_path):
    png = tmp_path / "modes.png"
    assert main(["modes", "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "f (Hz)" in out and str(png) in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not list(tmp_path.glob(".*"))  # no temporary left behind


def test_bad_input_is_one_line(capsys, tmp_path):
    assert main(["modes", "--config", str(tmp_path / "none.toml")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "not found" in err
    with pytest.raises(SystemExit):
        main(["modes", "--theta", "4,0"])
    assert "within" in capsys.readouterr().err


@pytest.mark.parametrize("cmd", [[], ["modes"]])
def test_help(cmd, capsys):
    with pytest.raises(SystemExit) as exc:
        main(cmd + ["--help"])
    assert exc.value.code == 0
    assert "usage" in capsys.readouterr().out


@pytest.mark.parametrize("cmd", [["model", "build"], ["compare"], ["synth"], ["sweep"], ["run"], ["paper"],
                                 ["demo"], ["view"]])
def test_every_subcommand_has_help(cmd, capsys):
    with pytest.raises(SystemExit) as exc:
        main(cmd + ["--help"])
    assert exc.value.code == 0 and "usage" in capsys.readouterr().out


def test_compare_json(tmp_path, capsys):
    assert main(["compare", "--segments", "6", "--elements", "6", "--duration", "0.3", "--out", str(tmp_path),
                 "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert len(data["modes"]["fem_hz"]) == len(data["modes"]["mujoco_hz"]) == len(data["modes"]["rel_err"])
    assert set(data["response"]["nrmse"]) == {"theta1", "theta2", "v_tip", "strain_root1", "strain_root2"}
    assert (tmp_path / "compare.png").exists() and (tmp_path / "compare.rrd").exists()
