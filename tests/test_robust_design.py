"""The arm's robust design: its generalized plant against the loop analysis (two implementations
of the sampled loop, with and without the computation delay), controller gains in closed form,
and the committed robust controllers against the issue's targets on the full grid."""

import math

import numpy as np
import pytest

from flexsim.collocated import CollocatedStructure, pd_controller
from flexsim.controller_files import load_controller
from flexsim.fem import arm_fem
from flexsim.loop_analysis import GridSpec, analyze_loop, controller_gains, loop_matrices
from flexsim.resources import CONTROLLERS_DIR
from flexsim.robust_design import DEFAULT_CONDITIONS, LoopCondition, RobustWeights, arm_generalized_plant, check_targets
from flexsim.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec
from flexsim.synthesis.structured import closed_loop_poles
from flexsim.synthesis.structures import tustin

import control


@pytest.fixture(scope="module")
def spec():
    return load_arm_spec(MOTORS_ARM_SPEC_PATH)


@pytest.mark.parametrize("condition", DEFAULT_CONDITIONS, ids=lambda c: c.label())
@pytest.mark.parametrize("tip", [False, True])
def test_generalized_plant_closes_the_same_loop_as_the_loop_analysis(spec, condition, tip):
    fem = arm_fem(spec)
    S = CollocatedStructure(terms=3, tip_feedback=tip)
    x = S.initial(np.random.default_rng(1))
    if tip:
        x[-4:-2] = [0.3, -0.2]                   # tip-rate gains that matter
    Kc = S.controller(x)
    P = arm_generalized_plant(fem, condition, RobustWeights(), measure_v_tip=tip)
    Kd = control.ss(*tustin(Kc.A, Kc.B, Kc.C, Kc.D, 1.0 / condition.rate_hz), 1.0 / condition.rate_hz)
    mine = closed_loop_poles(P, Kd, S.nmeas, 2)
    Acl = loop_matrices(fem.state_space(), Kc, condition.rate_hz, condition.delay_samples)
    with np.errstate(divide="ignore"):
        theirs = np.log(np.linalg.eigvals(Acl).astype(complex)) * condition.rate_hz
    keep = lambda s: np.sort_complex(s[np.isfinite(s) & (s.real > -5e3)])     # the z = 0 poles of the delay
    assert np.allclose(keep(mine), keep(theirs), rtol=1e-6, atol=1e-6)


def test_controller_gains_in_closed_form():
    K, _ = pd_controller((0.7, 0.4), (0.02, 0.01), 1500.0)
    g = controller_gains(K, 1000.0)
    # Tustin maps s = ∞ to z = −1: the gain at Nyquist is K(∞) = kp + kd·p, the most a sum of
    # positive-real lead terms reaches; at DC the stiffness is kp.
    assert g["hf_gain_nm_rad"] == pytest.approx([0.7 + 0.02 * 1500, 0.4 + 0.01 * 1500], rel=1e-9)
    assert g["dc_stiffness_nm_rad"] == pytest.approx([0.7, 0.4], rel=1e-12)


def test_delay_and_rate_change_the_loop_as_expected(spec):
    """A one-sample delay costs phase: a PD that damps the first mode at 1 kHz damps it less with
    the delay, and the loop matrix with a delay has the delay's extra states."""
    K, _ = pd_controller((1.0, 1.0), (0.02, 0.02), 2000.0)
    a0 = analyze_loop(spec, K, 1000.0)
    a1 = analyze_loop(spec, K, 1000.0, delay_samples=1)
    assert a1.zeta_flex[0] < a0.zeta_flex[0]
    fem = arm_fem(spec)
    assert loop_matrices(fem.state_space(), K, 1000.0, 1).shape[0] == loop_matrices(fem.state_space(), K, 1000.0).shape[0] + 2
    with pytest.raises(Exception, match="sampled"):
        loop_matrices(fem.state_space(), K, None, 1)


@pytest.mark.parametrize("name", ["robust", "recommended"])
def test_committed_robust_controllers_hold_the_targets_on_the_full_grid(spec, name):
    """The issue's figures, computed here by the loop analysis (not read from the record): on the
    motor preset's full-order FEM, its own damping, 132 grid points, three loops."""
    K, record = load_controller(CONTROLLERS_DIR / f"{name}.npz")
    assert record["method"] == "robust"
    check = check_targets(spec, K, DEFAULT_CONDITIONS, GridSpec())
    for c in check["conditions"]:
        assert c["stable"] == c["total"] == 132, c
        assert c["min_zeta_flex12"] >= 0.05, c
        assert c["max_pole_real"] <= -1.0, c
        assert c["nominal_decay_rate_1_s"] >= 2.0, c
    assert not check["misses"]
    g = check["gains"]
    assert max(g["hf_gain_nm_rad"]) <= 50.0
    assert min(g["dc_stiffness_nm_rad"]) >= 0.3
    # the record's claim agrees with the check
    assert record["robust"]["gamma_worst_case"] > 0
    assert [c["stable"] for c in record["robust"]["grid_check"]] == [132, 132, 132]


def test_recommended_was_chosen_by_the_suite():
    _, record = load_controller(CONTROLLERS_DIR / "recommended.npz")
    chosen = record["chosen_by"]
    counts = {c: v["success"] for c, v in chosen["candidates"].items()}
    assert counts[chosen["source"]] == max(counts.values())


def test_loop_condition_errors():
    with pytest.raises(Exception, match="rate"):
        LoopCondition(0.0)
    with pytest.raises(Exception, match="delay"):
        LoopCondition(1000.0, 2)


def test_synthesize_robust_writes_a_verified_record(tmp_path):
    """The whole path of ``flexsim synth --method robust`` on a one-point grid and one loop,
    warm-started from the committed design: a record with the shared fields, the worst-case γ
    equal to the largest per-plant γ, and a file that reads back."""
    from flexsim.controller_files import read_controller, save_controller
    from flexsim.loop_analysis import GridSpec
    from flexsim.robust_design import LoopCondition, synthesize_robust
    from flexsim.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec

    spec = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    x0 = read_controller("controllers/recommended.npz")[1]["robust"]["rounds"][-1]["parameters"]
    grid = GridSpec(theta2_rad=(math.radians(60),), payload_kg=(0.0,), e_factor=(1.0,))
    d = synthesize_robust(spec, conditions=(LoopCondition(1000.0, 1),), grid=grid, start_x=x0, name="tiny")
    r = d.record
    assert r["method"] == "robust" and r["name"] == "tiny" and r["arm_spec"] == "models/two_link_motors.toml"
    assert {"verification", "versions", "created", "controller_gains", "gains", "tip_feedback"} <= set(r)
    assert r["robust"]["gamma_worst_case"] == pytest.approx(max(p["gamma"] for p in r["robust"]["per_plant"]))
    assert r["robust"]["grid_check"][0]["stable"] == 1
    save_controller(tmp_path / "tiny.npz", d)
    K, rec = read_controller(tmp_path / "tiny.npz")
    assert rec["name"] == "tiny" and K.nstates == d.controller.nstates
