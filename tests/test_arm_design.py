"""The paper's claims on the linear FEM closed loop, and the arm's design plant itself."""

import json

import numpy as np
import pytest

from flexsim.design.arm_synthesis import paper_workflow, synthesize
from flexsim.io.controller_files import load_controller, save_controller
from flexsim.cli import main
from flexsim.design.weighted import DesignSpec, arm_plant, weighted_plants, load_design_spec
from flexsim.errors import SpecError
from flexsim.model.fem import arm_fem
from flexsim.linear.linear_loop import closed_loop, step_responses
from flexsim.sim.metrics import joint_metrics
from flexsim.synthesis import h2_norm

from pathlib import Path

CONTROLLERS = Path(__file__).resolve().parent.parent / "controllers"


@pytest.fixture(scope="module")
def plants(paper_spec):
    return weighted_plants(arm_fem(paper_spec), load_design_spec())


@pytest.fixture(scope="module")
def committed():
    return {name: load_controller(CONTROLLERS / f"{name}.npz") for name in ("h2", "hinf", "mixed_n5")}


def test_modal_plant_matches_fem_state_space(paper_spec):
    """The full modal realization is the FEM model of Eq. 10 (same frequency response)."""
    fem = arm_fem(paper_spec)
    modal = arm_plant(fem, DesignSpec(modal_damping_ratio=0.0), None)
    C = np.array([fem.output_rows[o] for o in ("theta1", "theta2", "v_tip")])
    for w in (30.0, 400.0, 3000.0):
        # Second-order form, (K − ω²M)⁻¹F: an independent route to the same frequency response.
        direct = C @ np.linalg.solve(fem.K - w**2 * fem.M, fem.F)
        np.testing.assert_allclose(modal(1j * w).real, direct, rtol=1e-8, atol=1e-14)


def test_design_plant_sizes(plants):
    assert plants.reduced.nstates == 24 and plants.full.nstates == 92
    assert plants.reduced.ninputs == 4 and plants.reduced.noutputs == 6 + 5 + 2
    assert plants.reduction_error_hinf > 0


def test_committed_controllers_are_verified_on_the_full_plant(plants, committed):
    for name, (K, record) in committed.items():
        cl = plants.full.lft(K, nu=2, ny=2)
        assert np.linalg.eigvals(cl.A).real.max() < 0, name
        assert record["stable_full_order"] is True


def _steps(plants, K):
    t, y = step_responses(plants.arm_full, K, duration_s=3.0)
    return t, y


def test_h2_gives_less_tip_deflection_than_hinf(plants, committed):
    tip_h2 = h2_norm(closed_loop(plants.arm_full, committed["h2"][0])[2, :])
    tip_hinf = h2_norm(closed_loop(plants.arm_full, committed["hinf"][0])[2, :])
    assert tip_h2 < 0.2 * tip_hinf
    _, y2 = _steps(plants, committed["h2"][0])
    _, yi = _steps(plants, committed["hinf"][0])
    for j in range(2):
        assert np.abs(y2[j][:, 2]).max() < np.abs(yi[j][:, 2]).max()


def test_hinf_rises_faster_than_h2(plants, committed):
    t, y2 = _steps(plants, committed["h2"][0])
    _, yi = _steps(plants, committed["hinf"][0])
    for j in range(2):
        rise_h2 = joint_metrics(t, y2[j][:, j], 0.0, 1.0)["rise_time_s"]
        rise_hinf = joint_metrics(t, yi[j][:, j], 0.0, 1.0)["rise_time_s"]
        assert rise_hinf < rise_h2


def test_mixed_moves_from_h2_like_to_hinf_like(paper_spec):
    """Fresh designs on a smaller design plant (order 16): γ non-increasing, ν non-decreasing."""
    design = DesignSpec(flexible_modes=2)
    res = paper_workflow(paper_spec, design, ns=(2, 5, 20))
    rows = [d.record for _, d in res["mixed"]]
    gam = [r["gamma"] for r in rows]
    nu = [r["nu"] for r in rows]
    assert all(a >= b * (1 - 1e-3) for a, b in zip(gam, gam[1:]))
    assert all(a <= b * (1 + 1e-3) for a, b in zip(nu, nu[1:]))
    assert gam[-1] >= res["hinf"].record["gamma"] * (1 - 1e-3)   # never better than pure H∞
    assert nu[0] >= res["h2"].record["nu"] * (1 - 1e-3)         # never better than pure H2
    for (n, d) in res["mixed"]:
        assert d.record["nu"] <= n * res["nu0"] * 1.002


def test_controller_file_round_trip(tmp_path, paper_spec):
    d = synthesize(paper_spec, DesignSpec(flexible_modes=2), "hinf")
    path = save_controller(tmp_path / "k.npz", d)
    K, record = load_controller(path)
    np.testing.assert_array_equal(K.A, d.controller.A)
    assert record["gamma"] == d.record["gamma"] and K.input_labels == ["e1", "e2"]
    assert json.loads((tmp_path / "k.json").read_text())["method"] == "hinf"
    with pytest.raises(SpecError, match="not found"):
        load_controller(tmp_path / "missing.npz")


def test_synth_cli_json(tmp_path, capsys):
    out = tmp_path / "h.npz"
    assert main(["synth", "--method", "hinf", "--order", "16", "--out", str(out), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    for key in ("gamma", "nu", "gamma_full_order", "nu_full_order", "stable_full_order", "order", "time_s"):
        assert key in data
    assert data["order"] == 16 and data["stable_full_order"] is True and out.exists()


def test_synth_cli_bad_input(capsys):
    assert main(["synth", "--method", "hinf", "--order", "13"]) == 2
    assert "even number" in capsys.readouterr().err


def test_design_plant_can_measure_the_tip(paper_spec):
    plants = weighted_plants(arm_fem(paper_spec), DesignSpec(measure_v_tip=True, flexible_modes=2))
    assert plants.nmeas == 3 and plants.reduced.output_labels[-1] == "v_tip_meas"


def test_design_spec_errors(tmp_path):
    from flexsim.design.weighted import design_spec_from_dict

    with pytest.raises(SpecError, match="did you mean 'w1_peak'"):
        design_spec_from_dict({"w1_peek": 2.0})
    with pytest.raises(SpecError, match="w2_per_nm = -1"):
        design_spec_from_dict({"w2_per_nm": -1})
    with pytest.raises(SpecError, match="not found"):
        load_design_spec(tmp_path / "none.toml")
