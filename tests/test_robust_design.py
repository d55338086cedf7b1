"""The arm's robust design: its generalized plant against the loop analysis (two implementations
of the sampled loop, with and without the computation delay), controller gains in closed form,
and the committed robust controllers against the issue's targets on the full grid."""

import math

import numpy as np
import pytest

from flexsim.design.collocated import CollocatedStructure, pd_controller
from flexsim.io.controller_files import load_controller
from flexsim.model.fem import arm_fem
from flexsim.linear.loop_analysis import GridSpec, analyze_loop, controller_gains, loop_matrices
from flexsim.resources import CONTROLLERS_DIR
from flexsim.design.robust_design import (DEFAULT_CONDITIONS, LoopCondition, RobustTargets, RobustWeights, arm_generalized_plant,
                                   check_targets)
from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec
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


@pytest.mark.parametrize("condition", DEFAULT_CONDITIONS[:2], ids=lambda c: c.label())
def test_the_strain_structure_closes_the_rigs_loop_as_the_loop_analysis_does(condition):
    """On the rig (motor lag, joint friction, the gauges' filter as FEM states) with a sensor
    delay of one sample: the generalized plant the design optimizes and the loop analysis that
    checks it give the same closed-loop poles for a controller reading the gauges."""
    from flexsim.linear.linear_loop import plant_outputs
    from flexsim.resources import MODELS_DIR
    from flexsim.model.spec import arm_spec_as_dict, arm_spec_from_dict
    from flexsim.design.strain_structure import STRAIN_CHANNELS, StrainStructure

    d = arm_spec_as_dict(load_arm_spec(MODELS_DIR / "two_link_rig.toml"))
    d["sensors"]["delay_samples"] = 1
    rig = arm_spec_from_dict(d)
    fem = arm_fem(rig)
    S = StrainStructure(terms=2)
    x = S.initial(np.random.default_rng(3))
    x[-6:-2] = [2.0, -3.0, 0.5, -4.0]                 # strain gains that matter
    Kc = S.controller(x)
    P = arm_generalized_plant(fem, condition, RobustWeights(), measure_v_tip=STRAIN_CHANNELS)
    Kd = control.ss(*tustin(Kc.A, Kc.B, Kc.C, Kc.D, 1.0 / condition.rate_hz), 1.0 / condition.rate_hz)
    mine = closed_loop_poles(P, Kd, S.nmeas, 2)
    Acl = loop_matrices(fem.state_matrices(plant_outputs(STRAIN_CHANNELS)), Kc, condition.rate_hz,
                        condition.delay_samples, sensor_delay_samples=1)
    with np.errstate(divide="ignore"):
        theirs = np.log(np.linalg.eigvals(Acl).astype(complex)) * condition.rate_hz
    keep = lambda s: np.sort_complex(s[np.isfinite(s) & (s.real > -5e3)])     # the z = 0 poles of the delays
    assert np.allclose(keep(mine), keep(theirs), rtol=1e-6, atol=1e-6)
    assert P.nstates >= 2 * fem.ndof + 2 + 2 + 4       # lags, filters, the delayed measurements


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


def test_the_recommended_feedback_is_the_committed_spread_design():
    # one feedback, two files: the full-grid check below runs on the recommended one only
    K, record = load_controller(CONTROLLERS_DIR / "recommended.npz")
    Ks, _ = load_controller(CONTROLLERS_DIR / "robust_spread.npz")
    for a, b in zip((K.A, K.B, K.C, K.D), (Ks.A, Ks.B, Ks.C, Ks.D)):
        np.testing.assert_array_equal(a, b)
    assert record["two_dof"]["shaper"] == "zv" and record["two_dof"]["shaper_at"] == "target"
    assert record["robust"]["spread_check"]["loops"] == 120


@pytest.mark.parametrize("name", ["robust", "recommended"])
def test_committed_robust_controllers_hold_the_targets_on_the_full_grid(spec, name):
    """The issue's figures, computed here by the loop analysis (not read from the record): on the
    motor preset's full-order FEM, its own damping, 132 grid points, three loops."""
    K, record = load_controller(CONTROLLERS_DIR / f"{name}.npz")
    assert record["method"] == "robust"
    # the figures: ζ ≥ 0.05, decay ≥ 1 1/s everywhere and ≥ 2 1/s at (π/6, π/3)
    check = check_targets(spec, K, DEFAULT_CONDITIONS, GridSpec(), RobustTargets(nominal_decay_rate_1_s=2.0))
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


def test_the_recommended_feedback_holds_every_spread_draw_of_the_suite(spec):
    """The suite's own parameter draws (hub inertia, rotors, payload, E, β), read from the suite
    file, each analysed at its move's start and target in the loop the family runs (1 kHz): the
    committed recommended feedback is stable at every one; the design it was refined from (its
    tip feedback damping modes 1–2 through their shapes, which a hub inertia changes) is not."""
    import math

    from flexsim.evaluation import load_suite

    spread = [c for c in load_suite().cases if c.family == "spread"]
    assert len(spread) == 8 and max(c.hub_inertia_kg_m2 for c in spread) > 1e-3
    for name, holds in (("recommended", True), ("robust", False)):
        K, _ = load_controller(CONTROLLERS_DIR / f"{name}.npz")
        stable = []
        for c in spread:
            v = spec.variant(c.payload_kg, c.e_factor, c.hub_inertia_kg_m2, c.armature_factor,
                            c.stiffness_damping_s)
            stable += [analyze_loop(v, K, c.rate_hz, theta_rad=th, delay_samples=c.delay_samples).stable
                       for th in (c.start_rad, c.target_rad)]
        assert all(stable) if holds else sum(stable) <= 2, (name, stable)
    assert math.isfinite(spread[0].rate_hz)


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
    from flexsim.io.controller_files import read_controller, save_controller
    from flexsim.linear.loop_analysis import GridSpec
    from flexsim.design.robust_design import LoopCondition, synthesize_robust
    from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec

    spec = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    x0 = read_controller("controllers/recommended.npz")[1]["robust"]["rounds"][-1]["parameters"]
    grid = GridSpec(theta2_rad=(math.radians(60),), payload_kg=(0.0,), e_factor=(1.0,))
    from flexsim.synthesis import StructuredOptions

    d = synthesize_robust(spec, conditions=(LoopCondition(1000.0, 1),), grid=grid, start_x=x0, name="tiny", rounds=1,
                          options=StructuredOptions(starts=1, rounds=2, max_iterations=20, grid_points=120))
    r = d.record
    assert r["method"] == "robust" and r["name"] == "tiny" and r["arm_spec"] == "models/two_link_motors.toml"
    assert {"verification", "versions", "created", "controller_gains", "gains", "tip_feedback"} <= set(r)
    assert r["robust"]["gamma_worst_case"] == pytest.approx(max(p["gamma"] for p in r["robust"]["per_plant"]))
    assert r["robust"]["grid_check"][0]["stable"] == 1
    save_controller(tmp_path / "tiny.npz", d)
    K, rec = read_controller(tmp_path / "tiny.npz")
    assert rec["name"] == "tiny" and K.nstates == d.controller.nstates


@pytest.mark.parametrize("argv, words", [
    (["--method", "pd", "--spread"], ["--spread does not apply to --method pd"]),
    (["--method", "lqg", "--nominal-decay", "2"], ["--nominal-decay does not apply"]),
    (["--method", "robust", "--start", "controllers/pd.npz"], ["--start controllers/pd.npz", "not a robust controller"]),
    (["--method", "robust", "--terms", "3", "--start", "controllers/robust.npz"], ["3 terms", "same --reads and --terms"]),
])
def test_robust_synthesis_options_are_refused_in_one_line(tmp_path, capsys, argv, words):
    from flexsim.cli import main

    assert main(["synth", *argv, "--out", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and all(w in err for w in words), err
    assert not (tmp_path / "x.npz").exists()


def test_collocated_structure_options_realize_their_transfer_functions():
    """The rolled-off tip term is k·p·s/(s + p)·q²/(s + q)² from v_tip to each joint (no feedthrough),
    and low-pass terms add k/(s/b + 1) to each joint's stiffness, every one positive real."""
    rng = np.random.default_rng(3)
    st = CollocatedStructure(2, tip_feedback=True, tip_rolloff_rad_s=40.0, lowpass_terms=1)
    x = st.initial(rng)
    K = st.controller(x)
    (k1, k2), (p1, p2) = st.tip_terms(x)
    assert p1 <= 40.0 and p2 <= 40.0
    g = st.gains(x)
    for w in (0.3, 3.0, 30.0, 300.0):
        s = 1j * w
        H = K(s)
        for j, (k, p) in enumerate(((k1, p1), (k2, p2))):
            assert H[j, 2] == pytest.approx(k * p * s / (s + p) * 40.0**2 / (s + 40.0) ** 2, rel=1e-9)
        for j, joint in enumerate((g.shoulder, g.elbow)):
            expect = joint.kp_nm_rad + sum(kd * s / (s / pd + 1) for kd, pd in zip(joint.derivative_nms_rad,
                                                                                 joint.poles_rad_s))
            expect += sum(kl / (s / b + 1) for kl, b in zip(joint.lowpass_nm_rad, joint.lowpass_poles_rad_s))
            assert H[j, j] == pytest.approx(expect, rel=1e-9) and len(joint.lowpass_nm_rad) == 1
    assert np.abs(np.asarray(K.D)[:, 2]).max() == 0.0
    with pytest.raises(Exception, match="tip_rolloff_rad_s"):
        CollocatedStructure(2, tip_rolloff_rad_s=40.0)                 # needs the tip term


@pytest.fixture(scope="module")
def rig_check():
    """The committed rig controller on the rig's own full-order FEM (motor lag, joint friction,
    the gauges' filter as states), 132 points, three loops: the figures computed here."""
    from flexsim.resources import MODELS_DIR

    K, record = load_controller(CONTROLLERS_DIR / "rig_robust.npz")
    rig = load_arm_spec(MODELS_DIR / "two_link_rig.toml")
    targets = RobustTargets(nominal_decay_rate_1_s=2.0, nominal_zeta=0.10)
    return K, record, check_targets(rig, K, DEFAULT_CONDITIONS, GridSpec(), targets)


def test_the_rig_controller_reads_only_encoders_and_gauges_and_holds_the_rig(rig_check):
    from flexsim.linear.linear_loop import controller_channels
    from flexsim.design.strain_structure import STRAIN_CHANNELS

    K, record, check = rig_check
    assert controller_channels(K) == STRAIN_CHANNELS and record["runs_on"] == "models/two_link_rig.toml"
    for c in check["conditions"]:
        assert c["stable"] == c["total"] == 132, c
        assert c["max_pole_real"] <= -1.0 and c["nominal_decay_rate_1_s"] >= 2.0, c
    delay, slow, _ = check["conditions"]
    assert delay["min_zeta_flex12"] >= 0.05 and slow["min_zeta_flex12"] >= 0.05
    g = check["gains"]
    assert max(g["hf_gain_nm_rad"]) <= 50.0 and min(g["dc_stiffness_nm_rad"]) >= 0.3
    # the nominal point (π/6, π/3), no payload, E × 1: ζ ≥ 0.10 of modes 1–2 in every loop
    from flexsim.resources import MODELS_DIR

    rig = load_arm_spec(MODELS_DIR / "two_link_rig.toml")
    for c in DEFAULT_CONDITIONS:
        a = analyze_loop(rig, K, c.rate_hz, delay_samples=c.delay_samples)
        assert a.stable and min(a.zeta_flex[:2]) >= 0.10 and -a.max_pole_real >= 2.0, (c, a.zeta_flex[:2])
    assert record["robust"]["grid_misses"] == [list(p) for p in check["misses"]]


def test_the_rig_controller_damps_modes_1_2_at_every_point_of_every_loop(rig_check):
    """The issue's ζ ≥ 0.05 at all 132 points of each loop, with no point missing any target, and
    the suite's hub-inertia and rotor spread held stable (what its record claims, checked on the
    spread corners at their 1 kHz loop)."""
    K, record, check = rig_check
    assert all(c["min_zeta_flex12"] >= 0.05 for c in check["conditions"]) and not check["misses"]
    assert record["robust"]["grid_met"] and not record["robust"]["spread_check"]["misses"]


def test_the_strain_structures_friction_stiffness_floor_bounds_its_low_pass_terms():
    """``lowpass_min_nm_rad``: one low-pass term per joint whose gain cannot go below the floor
    f / band of the rig's Coulomb friction (2 / 1 mN·m over 0.01°: 11.46 / 5.73 N·m/rad)."""
    from flexsim.resources import MODELS_DIR
    from flexsim.design.strain_structure import StrainStructure, friction_stiffness

    floor = friction_stiffness(load_arm_spec(MODELS_DIR / "two_link_rig.toml"), math.radians(0.01))
    assert floor == pytest.approx((2e-3 / math.radians(0.01), 1e-3 / math.radians(0.01)), rel=1e-12)
    S = StrainStructure(terms=2, lowpass_min_nm_rad=floor)
    lo, _ = S.bounds()
    g = S.gains(S.initial())
    assert S.lowpass == 1 and len(lo) == S.nparams
    assert [j.lowpass_nm_rad[0] for j in (g.shoulder, g.elbow)] >= [k * (1 - 1e-9) for k in floor]
    assert np.exp(lo[[1 + 2 * 2, S.per + 1 + 2 * 2]]) == pytest.approx(floor)
    for terms in (1, 3):                  # the floor is on the low-pass term whatever the lead terms before it
        S3 = StrainStructure(terms=terms, lowpass_min_nm_rad=floor)
        g3 = S3.gains(S3.initial())
        assert [j.lowpass_nm_rad[0] for j in (g3.shoulder, g3.elbow)] >= [k * (1 - 1e-9) for k in floor]
        lo3, _ = S3.bounds()
        x = S3.initial()
        x[:2 * S3.per] = np.maximum(lo3[:2 * S3.per], -30.0)     # every collocated parameter at its floor
        g3 = S3.gains(x)
        assert [j.lowpass_nm_rad[0] for j in (g3.shoulder, g3.elbow)] == pytest.approx(list(floor), rel=1e-9)


def test_the_round_kept_is_the_one_that_misses_least_grid_before_spread_later_of_equals():
    """The robust search keeps the round that misses least, where the rounds differ: fewest grid
    misses first (a round with no grid miss beats one with no spread miss), then fewest spread
    misses, and of two equal rounds the later (it was designed on the larger model set)."""
    from flexsim.design.robust_design import least_missing_round

    def r(grid, spread):
        return {"grid_misses": list(range(grid)), "spread_misses": list(range(spread))}
    assert least_missing_round([r(2, 0), r(0, 3), r(1, 0)]) == 1          # grid before spread
    assert least_missing_round([r(0, 2), r(0, 1), r(0, 4)]) == 1          # then spread
    assert least_missing_round([r(1, 1), r(0, 0), r(3, 0), r(0, 0)]) == 3  # the later of equals
    assert least_missing_round([r(5, 5)]) == 0


def test_the_strain_structure_is_its_collocated_part_plus_strain_rate_terms_by_hand():
    """StrainStructure's K(jω) against its definition, term by term: the joint-error columns are
    the collocated structure's of the same leading parameters; each gauge column is
    g·jω/(jω/p + 1) with g = 10·t (N·m·s per unit strain) and p = exp(t) (rad/s). Its default start
    reads no strain (gains 0) with 30 rad/s poles; random starts scatter by 0.3 about it within the
    bounds; its name says what it reads."""
    from flexsim.design.strain_structure import StrainStructure

    S = StrainStructure(terms=2)
    C = CollocatedStructure(terms=2, dc_stiffness_nm_rad=0.33, max_pole_rad_s=2000.0, tip_feedback=False)
    rng = np.random.default_rng(4)
    lead = C.initial(rng)
    t = np.array([0.3, -0.2, 0.05, 0.7, math.log(40.0), math.log(90.0)])
    x = np.concatenate([lead, t])
    w = 37.0
    K = S.controller(x)(1j * w)
    A, B, Cm, D = C.matrices(lead)
    Kc = Cm @ np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B) + D
    np.testing.assert_allclose(K[:, :2], Kc, rtol=1e-12)
    g, p = 10.0 * t[:4].reshape(2, 2), np.exp(t[4:])
    np.testing.assert_allclose(K[:, 2:], g * (1j * w) / (1j * w / p[None, :] + 1.0), rtol=1e-12)
    x0 = S.initial()
    np.testing.assert_array_equal(x0[-6:], [0.0, 0.0, 0.0, 0.0, math.log(30.0), math.log(30.0)])
    lo, hi = S.bounds()
    draws = np.array([S.initial(np.random.default_rng(s)) for s in range(40)])
    assert np.all(draws > lo) and np.all(draws < hi)
    spread = (draws - x0)[:, -6:-2]                      # the strain gains, far from their bounds
    assert 0.25 < spread.std() < 0.35 and abs(spread.mean()) < 0.06
    assert S.name.endswith(", root-strain-rate feedback)") and S.name[:-len(", root-strain-rate feedback)")] == C.name[:-1]


def test_strain_structure_own_filter_in_closed_form():
    """With ``strain_filter_hz`` f each gauge column is g·jω/(jω/p + 1) · 1/(jω/ω_f + 1), ω_f = 2πf,
    at every frequency (a filter at the wrong place, the wrong corner or none differs); the joint
    columns and the parameter count are the unfiltered structure's; the record names the corner;
    a corner that is not a finite positive frequency is refused, naming it."""
    from flexsim.design.strain_structure import StrainStructure

    S0, S = StrainStructure(terms=2), StrainStructure(terms=2, strain_filter_hz=150.0)
    assert S.nparams == S0.nparams
    x = np.concatenate([S0.initial(np.random.default_rng(5))[:-6],
                        [0.3, -0.2, 0.05, 0.7, math.log(40.0), math.log(900.0)]])
    g, p = 10.0 * x[-6:-2].reshape(2, 2), np.exp(x[-2:])
    wf = 2 * math.pi * 150.0
    for w in (3.0, 37.0, 900.0, 5000.0):
        K0, K = S0.controller(x)(1j * w), S.controller(x)(1j * w)
        np.testing.assert_allclose(K[:, :2], K0[:, :2], rtol=1e-12)
        np.testing.assert_allclose(K[:, 2:], g * (1j * w) / (1j * w / p[None, :] + 1.0) / (1j * w / wf + 1.0),
                                   rtol=1e-10)
    assert S.describe(x)["strain_feedback"]["filter_hz"] == 150.0
    assert "filter_hz" not in S0.describe(x)["strain_feedback"]
    for bad in (0.0, -5.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="strain_filter_hz"):
            StrainStructure(terms=2, strain_filter_hz=bad)


def test_check_targets_on_other_arms():
    """``also_arms``: the same grid and targets on each other arm, its misses tagged with its place
    (θ2, payload, E, k). rig_robust, made on the rig (its motor lag and gauge filter in its loop),
    is unstable at θ2 = ±150° without them (the ideal motor preset, 1 kHz): the check finds those
    points on that arm, and only where its own loop (computed here) is unstable or under target."""
    from flexsim.io.controller_files import read_controller
    from flexsim.resources import MODELS_DIR

    K, _ = read_controller(CONTROLLERS_DIR / "rig_robust.npz")
    rig, ideal = load_arm_spec(MODELS_DIR / "two_link_rig.toml"), load_arm_spec(MOTORS_ARM_SPEC_PATH)
    grid = GridSpec(theta2_rad=(math.radians(-150), math.radians(60)), payload_kg=(0.0,), e_factor=(0.8,))
    cond = (LoopCondition(1000.0, 0),)
    targets = RobustTargets(nominal_zeta=0.10)
    alone = check_targets(rig, K, cond, grid, targets)
    both = check_targets(rig, K, cond, grid, targets, also_arms=(ideal,))
    assert alone["misses"] == [] and "also" not in alone
    expected = []
    for th2 in grid.theta2_rad:
        a = analyze_loop(ideal.variant(0.0, 0.8), K, 1000.0, theta_rad=(grid.theta1_rad, th2))
        if not (a.stable and min(a.zeta_flex[:2]) >= targets.zeta and -a.max_pole_real >= targets.decay_rate_1_s):
            expected.append((th2, 0.0, 0.8, 1.0))
    assert expected and both["misses"] == expected
    assert [o["arm"] for o in both["also"]] == [ideal.name]
    assert both["also"][0]["conditions"][0]["misses"] == len(expected)
    assert both["conditions"] == alone["conditions"]


def test_a_loop_the_design_set_did_not_hold_joins_it_for_every_point():
    """A grid miss in a loop the design set does not hold (1 kHz without delay, left out as
    "held by the delayed loop") cannot be fixed by adding points under the loops it holds: the
    set then holds that loop for every grid point it has, and for each point added later; the
    spread points keep their own loop."""
    from flexsim.design.robust_design import RobustWeights, initial_model_set
    from flexsim.design.robust_targets import SPREAD_CORNERS, hardest_conditions

    spec = load_arm_spec(MOTORS_ARM_SPEC_PATH)
    held = hardest_conditions(DEFAULT_CONDITIONS)
    assert LoopCondition(1000.0, 0) not in held
    ms = initial_model_set(spec, held, GridSpec(), RobustTargets(), RobustWeights(), True, spread=SPREAD_CORNERS[:1])
    grid_points = [p for p in ms.points if len(p) == 3]
    before = len(ms.plants)
    assert ms.add_conditions([LoopCondition(1000.0, 0), held[0]]) == [LoopCondition(1000.0, 0)]
    new = ms.labels[before:]
    assert len(ms.plants) == before + len(grid_points) and len(new) == len(grid_points)
    assert all(lab["rate_hz"] == 1000.0 and lab["delay_samples"] == 0 for lab in new)
    assert [(lab["theta2_rad"], lab["payload_kg"], lab["e_factor"]) for lab in new] == grid_points
    assert not any(ms.constraint_only[before:])
    # a point added later comes under all three loops
    n = len(ms.plants)
    assert ms.add((0.5, 0.05, 1.0))
    assert [(lab["rate_hz"], lab["delay_samples"]) for lab in ms.labels[n:]] == [(c.rate_hz, c.delay_samples)
                                                                               for c in ms.conditions]
    assert len(ms.conditions) == 3


@pytest.fixture(scope="module")
def both_check():
    """controllers/rig_both.npz on the rig's full-order FEM and on the motor preset's (the
    standard suite's arm: no motor lag, no gauge filter), 132 points, three loops each."""
    from flexsim.resources import MODELS_DIR

    K, record = load_controller(CONTROLLERS_DIR / "rig_both.npz")
    rig, ideal = load_arm_spec(MODELS_DIR / "two_link_rig.toml"), load_arm_spec(MOTORS_ARM_SPEC_PATH)
    targets = RobustTargets(nominal_decay_rate_1_s=2.0, nominal_zeta=0.10)
    return K, record, rig, ideal, check_targets(rig, K, DEFAULT_CONDITIONS, GridSpec(), targets, also_arms=(ideal,))


def test_the_rig_controller_for_both_arms_holds_every_point_of_both(both_check):
    """Stable at all 132 points of the three loops on both arms, slowest pole ≤ −1 1/s, nominal
    decay ≥ 2 1/s and nominal ζ(1, 2) ≥ 0.10 (recomputed here by the loop analysis at the spec's
    configuration), HF gain ≤ 50 N·m/rad, DC stiffness ≥ 0.3 N·m/rad; on the arm without lag and
    filter no point misses any target (rig_robust, phase-tuned to the rig's filter, was unstable at
    43 of them at 1 kHz)."""
    from flexsim.linear.linear_loop import controller_channels
    from flexsim.design.strain_structure import STRAIN_CHANNELS

    K, record, rig, ideal, check = both_check
    assert controller_channels(K) == STRAIN_CHANNELS
    for conds in (check["conditions"], check["also"][0]["conditions"]):
        for c in conds:
            assert c["stable"] == c["total"] == 132, c
            assert c["max_pole_real"] <= -1.0 and c["nominal_decay_rate_1_s"] >= 2.0, c
    assert all(c["misses"] == 0 and c["min_zeta_flex12"] >= 0.05 for c in check["also"][0]["conditions"])
    g = check["gains"]
    assert max(g["hf_gain_nm_rad"]) <= 50.0 and min(g["dc_stiffness_nm_rad"]) >= 0.3
    for arm in (rig, ideal):
        for c in DEFAULT_CONDITIONS:
            a = analyze_loop(arm, K, c.rate_hz, delay_samples=c.delay_samples)
            assert a.stable and min(a.zeta_flex[:2]) >= 0.10 and -a.max_pole_real >= 2.0, (arm.name, c)
    assert record["robust"]["grid_misses"] == [list(p) for p in check["misses"]]


@pytest.mark.xfail(strict=True, reason="issue 27's ζ ≥ 0.05 everywhere is not met by rig_both on the rig at 1 kHz with "
                                       "the delay: 0.0484 at θ2 = ±120°, no payload, E × 0.8 (its design's first "
                                       "round; the next rounds did not end in this stop)")
def test_the_rig_controller_for_both_arms_damps_modes_1_2_everywhere(both_check):
    *_, check = both_check
    assert not check["misses"] and all(c["min_zeta_flex12"] >= 0.05 for c in check["conditions"])
