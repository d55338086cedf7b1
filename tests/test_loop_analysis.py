"""Loop analysis on the spec's own full-order FEM: poles against python-control's own loop
closures, damping against beam damping theory, collocation theory for the PD baseline."""

import json
import math

import control
import numpy as np
import pytest

from flexsim.cli import main
from flexsim.design.collocated import CollocatedGains, JointGains, collocated_controller, pd_controller
from flexsim.model.fem import arm_fem
from flexsim.linear.loop_analysis import GridSpec, analyze_loop, loop_matrices, robustness_grid
from flexsim.model.spec import DAMPED_ARM_SPEC_PATH, MOTORS_ARM_SPEC_PATH, load_arm_spec

RATE = 1000.0


@pytest.fixture(scope="module")
def motors():
    return load_arm_spec(MOTORS_ARM_SPEC_PATH)


def _sorted(ev):
    return ev[np.lexsort((np.round(ev.imag, 6), np.round(ev.real, 6)))]


def _match(a, b):
    """Every eigenvalue of a has one in b within a relative 1e-6 (and the counts agree)."""
    assert len(a) == len(b)
    for x in a:
        assert np.min(np.abs(b - x)) <= 1e-6 * max(1.0, abs(x))


def test_continuous_loop_equals_python_control_feedback(motors):
    K, _ = pd_controller((1.0, 0.8), (0.1, 0.02), 2000.0)
    plant = arm_fem(motors).state_space()
    # u = K(r − θ): negative feedback of K on the joint outputs, by python-control.
    G = plant[0:2, :]
    cl = control.feedback(G * K, np.eye(2))
    ours = np.linalg.eigvals(loop_matrices(plant, K))
    _match(ours, np.linalg.eigvals(np.asarray(control.ss(cl).A)))


def test_sampled_loop_equals_c2d_zoh_and_tustin(motors):
    K, _ = pd_controller((1.0, 0.8), (0.1, 0.02), 2000.0)
    plant = arm_fem(motors).state_space()[0:2, :]
    Gd = control.c2d(plant, 1 / RATE, "zoh")
    Kd = control.c2d(K, 1 / RATE, "tustin")
    cl = control.feedback(Gd * Kd, np.eye(2))
    ours = np.linalg.eigvals(loop_matrices(arm_fem(motors).state_space(), K, RATE))
    _match(ours, np.linalg.eigvals(np.asarray(cl.A)))


def test_zero_controller_reports_the_arms_own_damping():
    """With K = 0 the loop is the open-loop arm: ζ of mode i is β ωᵢ / 2 (stiffness-proportional
    damping), in continuous time and through the exact ZOH."""
    spec = load_arm_spec(DAMPED_ARM_SPEC_PATH)
    K0 = control.ss(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)), np.zeros((2, 2)))
    fem = arm_fem(spec)
    expected = spec.stiffness_damping_s * fem.modes.omega_rad_s[:4] / 2
    for rate in (None, RATE):
        a = analyze_loop(spec, K0, rate)
        np.testing.assert_allclose(a.zeta_flex, expected, rtol=1e-6)
        np.testing.assert_allclose(a.omega_flex_rad_s, fem.modes.omega_rad_s[:4], rtol=1e-6)   # |s| = ωᵢ
        assert not a.stable            # the rigid double integrators sit at s = 0 (z = 1)


def test_collocated_pd_holds_every_mode_of_the_undamped_arm_in_continuous_time():
    """τ·θ̇ is power: a positive-real joint controller keeps the undamped arm stable at every
    configuration, payload and stiffness."""
    K, _ = pd_controller((1.0, 1.0), (0.05, 0.05), 2000.0)
    grid = GridSpec(theta2_rad=tuple(math.radians(a) for a in (-150, -60, 0, 90)), payload_kg=(0.0, 0.2),
                    e_factor=(0.8, 1.2))
    rep = robustness_grid(load_arm_spec(), K, grid, rate_hz=None)
    s = rep.summary("continuous")
    assert s["stable"] == s["total"] == 16
    assert s["max_pole_real"] < 0


def test_pd_at_1khz_without_rotor_inertia_is_unstable_and_with_it_stable(motors):
    """DESIGN.md: with no hub or rotor inertia the joints see almost no inertia at high frequency
    and the modes above Nyquist alias; rotor inertia restores the roll-off."""
    K, _ = pd_controller((1.0, 1.0), (0.02, 0.02), 2000.0)
    assert not analyze_loop(load_arm_spec(DAMPED_ARM_SPEC_PATH), K, RATE).stable
    a = analyze_loop(motors, K, RATE)
    assert a.stable and a.zeta_flex[0] > 0.05


def test_lowpass_and_derivative_terms_build_the_stated_transfer_function():
    g = CollocatedGains(JointGains(1.5, (0.1, 0.2), (3000.0, 50.0), (0.7,), (4.0,)),
                        JointGains(0.9, (0.02,), (9000.0,)))
    K = collocated_controller(g)
    for w in (0.3, 7.0, 120.0, 2500.0):
        s = 1j * w
        k1 = 1.5 + 0.1 * s / (s / 3000 + 1) + 0.2 * s / (s / 50 + 1) + 0.7 / (s / 4 + 1)
        k2 = 0.9 + 0.02 * s / (s / 9000 + 1)
        H = K(s)
        np.testing.assert_allclose([H[0, 0], H[1, 1]], [k1, k2], rtol=1e-10)
        assert abs(H[0, 1]) < 1e-12 and abs(H[1, 0]) < 1e-12
        assert H[0, 0].real > 0 and H[1, 1].real > 0        # positive real


def test_robust_cli_json_keys_and_plot(tmp_path, capsys):
    path = tmp_path / "pd.npz"
    assert main(["synth", "--method", "pd", "--kd", "0.1,0.025", "--out", str(path), "--json"]) == 0
    rec = json.loads(capsys.readouterr().out)
    assert rec["verification"]["sampled"]["rate_hz"] == RATE
    png = tmp_path / "heat.png"
    assert main(["robust", "--controller", str(path), "--grid", "theta2=-60:60:60deg payload=0,0.2 e=1",
                 "--json", "--plot", str(png)]) == 0
    data = json.loads(capsys.readouterr().out)
    for key in ("continuous", "sampled"):
        s = data[key]
        assert s["total"] == 6 and len(s["points"]) == 6
        assert {"stable", "min_zeta_flex12", "max_pole_real", "points"} <= set(s)
        assert {"theta2_rad", "payload_kg", "e_factor", "stable", "margin"} <= set(s["points"][0])
    assert "max_abs_z" in data["sampled"]
    assert png.stat().st_size > 10_000
    for bad in (["--grid", "theta2=1:0:1"], ["--grid", "mass=1"], ["--rate", "-5"], ["--rate", "nan"]):
        with pytest.raises(SystemExit) as exc:
            main(["robust", "--controller", str(path), *bad])
        assert exc.value.code == 2
        assert capsys.readouterr().err.count("\n") == 1          # one line


def test_linear_arm_depends_on_cos_theta2_only(motors):
    """The grid analyses ±θ2 once: check the physics that allows it."""
    K, _ = pd_controller((1.0, 0.8), (0.1, 0.02), 2000.0)
    for th2 in (0.4, 2.5):
        a = np.sort_complex(np.linalg.eigvals(loop_matrices(arm_fem(motors, (0.3, th2)).state_space(), K, RATE)))
        b = np.sort_complex(np.linalg.eigvals(loop_matrices(arm_fem(motors, (1.1, -th2)).state_space(), K, RATE)))
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12)


def test_each_grid_point_is_the_arm_variant_built_by_hand(motors):
    """Every point of the grid against the loop of that one arm, built here field by field (payload
    mass replaced, both links' E scaled, nothing else changed), continuous and sampled with a delay."""
    import dataclasses

    K, _ = pd_controller()
    grid = GridSpec(theta2_rad=(0.0, math.radians(75)), payload_kg=(0.0, 0.2), e_factor=(0.8, 1.2))
    rep = robustness_grid(motors, K, grid, rate_hz=RATE, delay_samples=1)
    assert len(rep.points) == 8
    seen = set()
    for p in rep.points:
        links = {n: dataclasses.replace(getattr(motors, n),
                                        youngs_modulus_pa=getattr(motors, n).youngs_modulus_pa * p["e_factor"])
                 for n in ("link1", "link2")}
        arm = dataclasses.replace(motors, payload_mass_kg=p["payload_kg"], **links)
        fem = arm_fem(arm, (grid.theta1_rad, p["theta2_rad"]))
        for which, rate, delay in (("continuous", None, 0), ("sampled", RATE, 1)):
            direct = analyze_loop(arm, K, rate, fem=fem, delay_samples=delay)
            got = p[which]
            assert got.max_pole_real == pytest.approx(direct.max_pole_real, rel=1e-9, abs=1e-12)
            np.testing.assert_allclose(got.zeta_flex, direct.zeta_flex, rtol=1e-9)
            np.testing.assert_allclose(got.omega_flex_rad_s, direct.omega_flex_rad_s, rtol=1e-9)
        seen.add(round(p["continuous"].omega_flex_rad_s[0], 6))
    # θ2, payload and stiffness each move mode 1: eight points, eight frequencies
    assert len(seen) == 8


def test_each_mode_takes_its_own_nearest_pole():
    """Modes 1 and 2 at 200 and 230 rad/s; closed-loop poles at 205 and 300 rad/s: mode 1 takes
    205, mode 2 may not take it too and takes 300. And on modes far apart (10, 1000 rad/s) each
    takes the pole near it, whatever order the eigenvalues come in."""
    from flexsim.linear.loop_analysis import analyze_loop_matrix

    def loop(*poles):
        blocks = [np.array([[p.real, p.imag], [-p.imag, p.real]]) for p in poles]
        return scipy_block_diag(*blocks)

    def pole(w, zeta):
        return complex(-zeta * w, w * math.sqrt(1 - zeta**2))

    a = analyze_loop_matrix(loop(pole(300, 0.05), pole(205, 0.02)), [200.0, 230.0], None)
    np.testing.assert_allclose(a.omega_flex_rad_s, [205.0, 300.0], rtol=1e-12)
    np.testing.assert_allclose(a.zeta_flex, [0.02, 0.05], rtol=1e-9)
    far = analyze_loop_matrix(loop(pole(1000, 0.3), pole(10, 0.1), pole(990, 0.01)), [10.0, 1000.0], None)
    np.testing.assert_allclose(far.omega_flex_rad_s, [10.0, 1000.0], rtol=1e-12)
    np.testing.assert_allclose(far.zeta_flex, [0.1, 0.3], rtol=1e-9)


def scipy_block_diag(*blocks):
    import scipy.linalg

    return scipy.linalg.block_diag(*blocks)


def test_the_default_grid_and_its_checks():
    """132 points: θ2 from −150° to 150° by 30°, payloads 0–0.2 kg, E × 0.8/1/1.2, θ1 = 30°; points
    run payload-major as the report lists them; bad grids are refused naming the axis."""
    from flexsim.errors import SpecError

    g = GridSpec()
    assert [round(math.degrees(a)) for a in g.theta2_rad] == list(range(-150, 151, 30))
    assert g.payload_kg == (0.0, 0.05, 0.1, 0.2) and g.e_factor == (0.8, 1.0, 1.2)
    assert g.theta1_rad == pytest.approx(math.radians(30))
    assert g.size == 132 == len(list(g.points()))
    small = GridSpec(theta2_rad=(0.0, 1.0), payload_kg=(0.0, 0.1, 0.2), e_factor=(0.9,))
    assert small.size == 6 and list(small.points())[:3] == [(0.0, 0.0, 0.9), (1.0, 0.0, 0.9), (0.0, 0.1, 0.9)]
    GridSpec(theta2_rad=(-math.pi, math.pi))                                    # the straight-back arm is allowed
    for bad, words in [(dict(theta2_rad=(3.2,)), "theta2"), (dict(payload_kg=(-0.1,)), "payload"),
                       (dict(e_factor=(0.0,)), "E factor"), (dict(e_factor=(-1.0,)), "E factor"),
                       (dict(payload_kg=()), "at least one"), (dict(e_factor=(math.nan,)), "finite")]:
        with pytest.raises(SpecError, match=words):
            GridSpec(**bad)


def test_a_grid_reports_its_progress_and_its_rate(motors):
    K, _ = pd_controller((1.0, 0.8), (0.1, 0.02), 2000.0)
    seen = []
    rep = robustness_grid(motors, K, GridSpec(theta2_rad=(0.0, 0.5), payload_kg=(0.0,), e_factor=(1.0,)),
                          progress=lambda i, n: seen.append((i, n)))
    assert seen == [(1, 2), (2, 2)] and rep.rate_hz == 1000.0 and rep.to_dict()["sampled"]["rate_hz"] == 1000.0
    assert rep.delay_samples == 0 and rep.to_dict()["sampled"]["delay_samples"] == 0
    slow = robustness_grid(motors, K, GridSpec(theta2_rad=(0.0,), payload_kg=(0.0,), e_factor=(1.0,)), rate_hz=0.5,
                           continuous=False)
    assert slow.rate_hz == 0.5 and not slow.points[0]["sampled"].stable          # any rate > 0 is a rate


def test_an_arm_variant_changes_exactly_what_it_names(motors):

    v = motors.variant(0.15, 1.1, hub_inertia_kg_m2=3e-4, armature_factor=1.3, stiffness_damping_s=4e-5)
    assert v.payload_mass_kg == 0.15 and v.hub_inertia_kg_m2 == 3e-4 and v.stiffness_damping_s == 4e-5
    for n in ("link1", "link2"):
        assert getattr(v, n).youngs_modulus_pa == pytest.approx(1.1 * getattr(motors, n).youngs_modulus_pa)
        assert getattr(v, n).length_m == getattr(motors, n).length_m
    assert v.shoulder_armature_kg_m2 == pytest.approx(1.3 * motors.shoulder_armature_kg_m2)
    assert v.elbow_armature_kg_m2 == pytest.approx(1.3 * motors.elbow_armature_kg_m2)
    for factor in (0.7, 2.0):
        assert motors.variant(0.0, 1.0, armature_factor=factor).elbow_armature_kg_m2 == pytest.approx(
            factor * motors.elbow_armature_kg_m2)
    same = motors.variant(motors.payload_mass_kg, 1.0)
    assert same.hub_inertia_kg_m2 == motors.hub_inertia_kg_m2 and same.shoulder_armature_kg_m2 == \
        motors.shoulder_armature_kg_m2 and same.stiffness_damping_s == motors.stiffness_damping_s


def test_whole_samples_of_delay_against_the_characteristic_polynomial():
    """A scalar ZOH plant x⁺ = a x + b u, y = x, under the static law u = −k y applied d samples
    late: z^d (z − a) + b k = 0."""
    from flexsim.linear.loop_analysis import sampled_loop_matrix

    a, b, k = 0.95, 0.2, 1.5
    Kd = (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[-k]]))
    np.testing.assert_array_equal(sampled_loop_matrix(np.array([[a]]), np.array([[b]]), np.array([[1.0]]), Kd),
                                  [[a - b * k]])                             # no delay unless asked
    for d in (0, 1, 2, 3):
        M = sampled_loop_matrix(np.array([[a]]), np.array([[b]]), np.array([[1.0]]), Kd, d)
        assert M.shape == (1 + d, 1 + d)
        expected = np.roots(np.r_[1.0, -a, np.zeros(d)] + np.r_[np.zeros(d + 1), b * k])
        np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(M)), np.sort_complex(expected), atol=1e-12)
    # a dynamic controller (one state) with two inputs: the delay chain carries the whole command
    Phi, Gam = np.diag([0.9, 0.8]), np.array([[0.1, 0.0], [0.0, 0.3]])
    Kd2 = (np.array([[0.5]]), np.array([[1.0, 0.0]]), np.array([[0.2], [0.0]]), np.diag([-0.4, -0.6]))
    M = sampled_loop_matrix(Phi, Gam, np.eye(2), Kd2, 2)
    # simulate the loop by hand: x, controller state c, commands u_{k-1}, u_{k-2}
    x, c, u1, u2 = np.array([1.0, -0.5]), np.array([0.3]), np.zeros(2), np.zeros(2)
    state = np.r_[x, c, u1, u2]
    for _ in range(5):
        u = Kd2[2] @ c + Kd2[3] @ x
        x, c, u1, u2 = Phi @ x + Gam @ u2, Kd2[0] @ c + Kd2[1] @ x, u, u1
        state = M @ state
        np.testing.assert_allclose(state, np.r_[x, c, u1, u2], atol=1e-14)


def test_loop_analysis_edge_cases():
    from flexsim.linear.loop_analysis import analyze_loop_matrix

    z = analyze_loop_matrix(np.diag([0.99, 0.5]), [], RATE)
    assert z.stable and z.max_abs_z == 0.99 and z.max_pole_real == pytest.approx(math.log(0.99) * RATE)
    assert z.margin == pytest.approx(0.01)
    s = analyze_loop_matrix(np.diag([-2.0, -5.0]), [], None)
    assert s.stable and s.max_pole_real == -2.0 and s.margin == 2.0 and s.max_abs_z is None
    empty = analyze_loop_matrix(np.zeros((0, 0)), [], None)
    assert empty.stable and empty.max_pole_real == -math.inf
    dead = analyze_loop_matrix(np.zeros((2, 2)), [], RATE)                  # deadbeat: every z = 0
    assert dead.stable and dead.max_abs_z == 0.0 and dead.max_pole_real == -math.inf
    nothing = analyze_loop_matrix(np.zeros((0, 0)), [], RATE)
    assert nothing.stable and nothing.max_abs_z == 0.0 and nothing.max_pole_real == -math.inf
    slow = analyze_loop_matrix(np.array([[-0.1, 0.5], [-0.5, -0.1]]), [0.5], None)   # a mode below 1 rad/s
    assert slow.omega_flex_rad_s[0] == pytest.approx(math.hypot(0.1, 0.5))
    for rate in (None, RATE):                                   # a loop so large its eigenvalues overflow
        bad = analyze_loop_matrix(np.full((2, 2), 1.7e308), [200.0, 230.0], rate)
        assert not bad.stable and bad.max_pole_real == math.inf and len(bad.zeta_flex) == 2
        assert all(math.isnan(v) for v in bad.zeta_flex + bad.omega_flex_rad_s)
        assert (bad.max_abs_z == math.inf) if rate else (bad.max_abs_z is None)
        d = bad.to_dict()                                                   # JSON-ready: no inf, no NaN
        assert d["max_pole_real"] is None and d["zeta_flex"] == [None, None]
    # a real pole is no flexible mode's: 200 rad/s takes the complex pair at 300, not the real pole at −205
    M = scipy_block_diag(np.array([[-205.0]]), np.array([[-15.0, 300.0], [-300.0, -15.0]]))
    a = analyze_loop_matrix(M, [200.0], None)
    assert a.omega_flex_rad_s[0] == pytest.approx(math.hypot(15, 300)) and a.zeta_flex[0] == pytest.approx(
        15 / math.hypot(15, 300))


def test_a_static_controllers_gains_and_the_nominal_report(motors):
    from flexsim.linear.loop_analysis import controller_gains, nominal_report

    K = control.ss(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((2, 0)), np.array([[2.0, 0.5], [0.0, 3.0]]))
    g = controller_gains(K, RATE)
    np.testing.assert_allclose(g["hf_gain_nm_rad"], [math.hypot(2.0, 0.5), 3.0], rtol=1e-12)
    D = np.array([[2.0, 0.5], [0.0, 3.0]])
    np.testing.assert_allclose(g["dc_stiffness_nm_rad"], 1.0 / np.diag(np.linalg.inv(D)), rtol=1e-12)
    r = nominal_report(motors, pd_controller((1.0, 0.8), (0.1, 0.02), 2000.0)[0])
    fem = arm_fem(motors)
    assert r["plant_states"] == 2 * fem.ndof == fem.state_space().nstates
    assert r["sampled"]["rate_hz"] == 1000.0 and r["theta_rad"] == list(fem.theta_rad)


def test_an_unstable_grid_point_has_no_margin(motors):
    """Margins exist only for a stable loop: an unstable point reports zero disk and delay margins."""
    K, _ = pd_controller()                       # kd 0.05 with a 2000 rad/s derivative: unstable at 1 kHz
    rep = robustness_grid(motors, K, GridSpec(theta2_rad=(math.radians(60),), payload_kg=(0.0,), e_factor=(1.0,)),
                          margins=True)
    p = rep.points[0]
    assert not p["sampled"].stable
    m = p["margins"]
    assert (m.disk_margin, m.disk_gain_margin_db, m.disk_phase_margin_deg, m.delay_margin_s) == (0.0, 0.0, 0.0, 0.0)
    assert math.isnan(m.disk_frequency_rad_s) and math.isnan(m.delay_frequency_rad_s)
    assert rep.to_dict()["sampled"]["min_disk_margin"] == 0.0


@pytest.mark.parametrize("delay", [0, 1, 2])
def test_the_linear_twin_is_the_sampled_loop_simulated_by_hand(motors, delay):
    """simulate_sampled_loop against a sample-by-sample loop written out here: x⁺ = Φ x + Γ u_{k−d},
    u_k = Cd xk + Dd e_k, xk⁺ = Ad xk + Bd e_k, e = r − θ."""
    from flexsim.linear.linear_loop import discretize_controller, simulate_sampled_loop
    from flexsim.linear.linear_sim import zoh_discretize

    K, _ = pd_controller((1.0, 0.8), (0.1, 0.02), 2000.0)
    fem = arm_fem(motors)
    plant = fem.state_space()
    Kd = discretize_controller(K, RATE)
    ref = np.tile([0.02, -0.01], (60, 1)) + np.asarray(fem.theta_rad)
    theta, v_tip, tau = simulate_sampled_loop(plant, Kd, ref, 1 / RATE, fem.theta_rad, delay_samples=delay)
    Phi, Gam = zoh_discretize(np.asarray(plant.A), np.asarray(plant.B), 1 / RATE)
    C = np.asarray(plant.C)
    Ad, Bd, Cd, Dd = Kd
    x, xk, queue = np.zeros(Phi.shape[0]), np.zeros(Ad.shape[0]), [np.zeros(2)] * delay
    for k in range(len(ref)):
        y = C @ x
        np.testing.assert_allclose(theta[k], y[:2] + fem.theta_rad, rtol=1e-10, atol=1e-13)
        assert v_tip[k] == pytest.approx(y[2], rel=1e-10, abs=1e-13)
        e = ref[k] - (y[:2] + fem.theta_rad)
        u = Cd @ xk + Dd @ e
        queue.append(u)
        applied = queue.pop(0)
        np.testing.assert_allclose(tau[k], applied, rtol=1e-10, atol=1e-13)
        x, xk = Phi @ x + Gam @ applied, Ad @ xk + Bd @ e
    assert np.abs(theta[-1] - theta[0]).max() > 1e-3          # the arm moved


def test_loop_checks_refuse_what_is_not_a_loop(motors):
    from flexsim.errors import SpecError
    from flexsim.linear.loop_analysis import sampled_loop_matrix

    Kd = (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[-1.0]]))
    for d in (-1, -0.5, 1.5):
        with pytest.raises(SpecError, match="whole number of samples"):
            sampled_loop_matrix(np.eye(1), np.eye(1), np.eye(1), Kd, d)
    K, _ = pd_controller((1.0, 0.8), (0.1, 0.02), 2000.0)
    for rate in (0.0, -5.0, math.inf, math.nan):
        with pytest.raises(SpecError, match="rate"):
            robustness_grid(motors, K, GridSpec(theta2_rad=(0.0,), payload_kg=(0.0,), e_factor=(1.0,)), rate_hz=rate)


def test_stability_and_modes_beyond_the_poles():
    from flexsim.linear.loop_analysis import analyze_loop_matrix

    up = analyze_loop_matrix(np.diag([0.5, -3.0]), [], None)
    assert not up.stable and up.max_pole_real == 0.5 and up.margin == -0.5
    at_zero = analyze_loop_matrix(np.diag([0.0, -3.0]), [], None)
    assert not at_zero.stable                                       # a pole on the axis is not stable
    outside = analyze_loop_matrix(np.diag([1.01, 0.5]), [], RATE)
    assert not outside.stable and outside.margin == pytest.approx(-0.01)
    # more flexible modes than complex poles: the ones left over get NaN, every mode is reported
    few = analyze_loop_matrix(np.array([[-1.0, 50.0], [-50.0, -1.0]]), [50.0, 120.0, 300.0], None)
    assert len(few.zeta_flex) == len(few.omega_flex_rad_s) == 3
    assert few.omega_flex_rad_s[0] == pytest.approx(math.hypot(1, 50))
    assert math.isnan(few.zeta_flex[1]) and math.isnan(few.zeta_flex[2])


def test_a_controllers_gain_is_its_largest_over_the_band_and_integral_action_is_infinitely_stiff():
    from flexsim.linear.loop_analysis import controller_gains

    # a lag 1/(s/10 + 1) per joint: largest gain at DC (1 N·m/rad), not at high frequency
    lag = control.ss(np.diag([-10.0, -10.0]), np.diag([10.0, 10.0]), np.eye(2), np.zeros((2, 2)))
    g = controller_gains(lag, RATE)
    np.testing.assert_allclose(g["hf_gain_nm_rad"], [1.0, 1.0], rtol=1e-9)
    np.testing.assert_allclose(g["dc_stiffness_nm_rad"], [1.0, 1.0], rtol=1e-12)
    tip = control.ss(np.zeros((0, 0)), np.zeros((0, 3)), np.zeros((2, 0)), np.array([[2.0, 0.0, 5.0], [0.0, 3.0, 7.0]]))
    gt = controller_gains(tip, RATE)                # stiffness and HF gain of the angle errors, not of v_tip
    np.testing.assert_allclose(gt["dc_stiffness_nm_rad"], [2.0, 3.0]) and np.testing.assert_allclose(
        gt["hf_gain_nm_rad"], [2.0, 3.0])
    lag_tip = control.ss(np.diag([-10.0, -10.0]), np.array([[10.0, 0, 1.0], [0, 10.0, 1.0]]), np.eye(2),
                         np.zeros((2, 3)))
    np.testing.assert_allclose(controller_gains(lag_tip, RATE)["dc_stiffness_nm_rad"], [1.0, 1.0], rtol=1e-12)
    integral = control.ss(np.zeros((2, 2)), np.eye(2), np.eye(2), np.zeros((2, 2)))
    assert controller_gains(integral, RATE)["dc_stiffness_nm_rad"] == [math.inf, math.inf]


def test_the_grid_summary_takes_both_of_modes_1_and_2(motors):
    """min ζ(modes 1, 2) over the stable points is the smaller of the two at each point (here mode
    2's at one point), unstable points left out; margins are reported for the sampled loop only."""
    from flexsim.linear.loop_analysis import LoopAnalysis, RobustnessReport

    def point(z1, z2, stable=True):
        a = LoopAnalysis(stable, -1.0 if stable else 2.0, None, [z1, z2, 0.001, 0.5], [200.0, 230.0, 600.0, 900.0])
        return {"theta2_rad": 0.0, "payload_kg": 0.0, "e_factor": 1.0, "continuous": a, "sampled": None}
    rep = RobustnessReport(GridSpec(), None, [point(0.3, 0.08), point(0.05, 0.2), point(0.01, 0.01, False)], "arm")
    s = rep.summary("continuous")
    assert s["min_zeta_flex12"] == 0.05 and s["stable"] == 2 and s["total"] == 3 and s["max_pole_real"] == 2.0
    rep2 = RobustnessReport(GridSpec(), None, [point(0.3, 0.08)], "arm")
    assert rep2.summary("continuous")["min_zeta_flex12"] == 0.08
    assert rep.summary("sampled") is None

    K, _ = pd_controller((1.0, 0.8), (0.1, 0.02), 2000.0)
    grid = GridSpec(theta2_rad=(0.0, math.radians(120)), payload_kg=(0.0,), e_factor=(1.0,))
    d = robustness_grid(motors, K, grid, margins=True).to_dict()
    assert all("margins" not in p for p in d["continuous"]["points"])
    assert all("margins" in p for p in d["sampled"]["points"])
