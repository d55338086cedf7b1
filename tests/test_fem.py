"""The FEM model against Euler–Bernoulli beam theory and rigid-body mechanics, never against itself."""

import math

import numpy as np
import pytest

from flexsim.errors import SpecError
from flexsim.model.fem import arm_fem, link_fem

CLAMPED_FREE_BL = [1.87510407, 4.69409113, 7.85475744]
PINNED_FREE_BL = [3.92660231, 7.06858275, 10.21017612]


def _omega(link, bl):
    return bl**2 * math.sqrt(link.flexural_rigidity_n_m2 / (link.mass_per_length_kg_m * link.length_m**4))


@pytest.mark.parametrize("which", ["link1", "link2"])
@pytest.mark.parametrize("clamped,betas", [(True, CLAMPED_FREE_BL), (False, PINNED_FREE_BL)])
def test_single_link_against_beam_theory(paper_spec, which, clamped, betas):
    link = getattr(paper_spec, which)
    omega = link_fem(link, 10, clamped=clamped).modes.omega_rad_s
    expected = np.array([_omega(link, b) for b in betas])
    # First modes within 0.2 % at 10 elements; the element is stiff, so from above.
    assert np.all(omega[:2] >= expected[:2] * (1 - 1e-9))
    np.testing.assert_allclose(omega[:2], expected[:2], rtol=2e-3)
    np.testing.assert_allclose(omega[2], expected[2], rtol=1e-2)


def test_link1_clamped_frequency_quoted_in_design(paper_spec):
    assert link_fem(paper_spec.link1, 10, clamped=True).modes.omega_rad_s[0] == pytest.approx(85.75, rel=1e-3)


def test_static_tip_deflection(paper_spec):
    link = paper_spec.link2
    cantilever = link_fem(link, 10, clamped=True)
    force = 0.37
    load = force * cantilever.output_rows["v_tip"]
    q = np.linalg.solve(cantilever.K, load)
    expected = force * link.length_m**3 / (3 * link.flexural_rigidity_n_m2)
    assert cantilever.output_rows["v_tip"] @ q == pytest.approx(expected, rel=1e-6)


def test_static_deflection_of_the_arm_link2_as_cantilever(paper_spec):
    model = arm_fem(paper_spec)
    load = 0.2 * model.output_rows["v_tip"]
    q = model.static_deflection(load)
    link = paper_spec.link2
    assert q @ model.output_rows["v_tip"] == pytest.approx(0.2 * link.length_m**3 / (3 * link.flexural_rigidity_n_m2), rel=1e-6)


def _rigid_arm_inertia(spec, theta2):
    m1, m2 = spec.link1.mass_kg, spec.link2.mass_kg
    L1, L2 = spec.link1.length_m, spec.link2.length_m
    I1, I2 = m1 * L1**2 / 3, m2 * L2**2 / 3
    c = math.cos(theta2)
    M11 = I1 + I2 + m2 * L1**2 + m2 * L1 * L2 * c
    M12 = I2 + m2 * L1 * L2 / 2 * c
    return np.array([[M11, M12], [M12, I2]])


@pytest.mark.parametrize("theta2", [0.0, math.pi / 3, 2.0, -1.2])
def test_joint_block_equals_rigid_two_link_inertia(paper_spec, theta2):
    model = arm_fem(paper_spec, (0.4, theta2))
    j = [model.coordinate_names.index("theta1"), model.coordinate_names.index("theta2")]
    np.testing.assert_allclose(model.M[np.ix_(j, j)], _rigid_arm_inertia(paper_spec, theta2), rtol=1e-12)


def test_total_mass(paper_spec):
    """Masses seen through two motions whose kinetic energy is known in closed form."""
    from flexsim.model.fem import hermite

    model = arm_fem(paper_spec, (0.0, 0.0))
    m1, m2 = paper_spec.link1.mass_kg, paper_spec.link2.mass_kg
    L1, L2 = paper_spec.link1.length_m, paper_spec.link2.length_m
    # (1) Every node of link 1 moves sideways at unit speed (φ = 0): link 1's points move with
    # the Hermite field (1 except on the clamped first element), link 2 translates bodily with
    # link 1's tip, so 2T = μ1 ∫ v² dx + m2.
    u = np.array([1.0 if n.startswith("l1_v") else 0.0 for n in model.coordinate_names])
    le = L1 / model.elements_per_link
    xi, w = np.polynomial.legendre.leggauss(6)
    N, _, _ = hermite(0.5 * (xi + 1), le)
    first_element = 0.5 * le * w @ (N @ np.array([0.0, 0.0, 1.0, 0.0])) ** 2
    expected = paper_spec.link1.mass_per_length_kg_m * (first_element + (L1 - le)) + m2
    assert u @ model.M @ u == pytest.approx(expected, rel=1e-12)
    # (2) The straight arm spun about the shoulder: a uniform-per-link line, I = Σ ∫ μ r² dr.
    assert model.M[0, 0] == pytest.approx(m1 * L1**2 / 3 + m2 * ((L1 + L2) ** 3 - L1**3) / (3 * L2), rel=1e-12)


def test_mass_and_stiffness_structure(paper_spec):
    model = arm_fem(paper_spec)
    M, K = model.M, model.K
    assert np.allclose(M, M.T, atol=0) and np.linalg.eigvalsh(M).min() > 0
    assert np.allclose(K, K.T, atol=0)
    ev = np.linalg.eigvalsh(K)
    assert ev.min() > -1e-9 * ev.max()
    null = np.linalg.svd(K)[1] < 1e-9 * ev.max()
    assert null.sum() == 2
    # The zero modes are exactly the two joint rotations.
    _, _, vt = np.linalg.svd(K)
    basis = vt[-2:]
    joints = np.zeros((2, model.ndof))
    joints[0, model.coordinate_names.index("theta1")] = 1
    joints[1, model.coordinate_names.index("theta2")] = 1
    assert np.linalg.matrix_rank(np.vstack([basis, joints]), tol=1e-9) == 2
    rigid = model.modes.rigid_shapes
    assert np.abs(K @ rigid).max() < 1e-9 * np.abs(K).max()
    assert model.ndof == 42 and model.coordinate_names[0] == "theta1" and model.coordinate_names[21] == "theta2"


def test_frequencies_depend_on_theta2_not_theta1(paper_spec):
    f = lambda th: arm_fem(paper_spec, th).modes.frequencies_hz[:6]
    np.testing.assert_allclose(f((0.0, 1.0)), f((2.5, 1.0)), rtol=1e-12)
    assert np.abs(f((0.0, 0.0)) / f((0.0, 1.5)) - 1).max() > 0.05


def test_frequencies_converge_with_elements(paper_spec):
    f = [arm_fem(paper_spec, elements=n).modes.frequencies_hz[:4] for n in (10, 20, 40)]
    d1 = np.abs(f[0] - f[2])
    d2 = np.abs(f[1] - f[2])
    assert np.all(d2 < d1 / 8)      # h⁴ convergence of the consistent-mass Hermite element
    assert np.all(np.abs(f[1] / f[2] - 1) < 1e-4)
    assert np.all(f[0] >= f[1]) and np.all(f[1] >= f[2])


def test_infinite_hub_clamps_the_shoulder(paper_spec):
    # One link: the pinned-free spectrum turns into the clamped-free one.
    link = paper_spec.link1
    clamped = link_fem(link, 10, clamped=True).modes.omega_rad_s[:4]
    heavy = link_fem(link, 10, hub_inertia_kg_m2=1e7).modes.omega_rad_s[:4]
    np.testing.assert_allclose(heavy, clamped, rtol=1e-6)
    np.testing.assert_allclose(heavy[0], _omega(link, CLAMPED_FREE_BL[0]), rtol=1e-4)
    # Whole arm: the same as the arm with θ1 removed.
    model = arm_fem(paper_spec.replace(hub_inertia_kg_m2=1e7))
    keep = np.arange(1, model.ndof)
    import scipy.linalg
    w2 = scipy.linalg.eigh(model.K[np.ix_(keep, keep)], arm_fem(paper_spec).M[np.ix_(keep, keep)], eigvals_only=True)
    expected = np.sqrt(np.sort(w2)[1:5]) / (2 * np.pi)
    np.testing.assert_allclose(model.modes.frequencies_hz[:4], expected, rtol=1e-5)


def test_payload_lowers_frequencies_and_enters_inertia(paper_spec):
    base = arm_fem(paper_spec)
    loaded = arm_fem(paper_spec.replace(payload_mass_kg=0.05))
    assert np.all(loaded.modes.frequencies_hz[:3] < base.modes.frequencies_hz[:3])
    L1, L2 = paper_spec.link1.length_m, paper_spec.link2.length_m
    c = math.cos(paper_spec.initial_angles_rad[1])
    i2 = base.coordinate_names.index("theta2")
    assert loaded.M[i2, i2] - base.M[i2, i2] == pytest.approx(0.05 * L2**2, rel=1e-12)
    assert loaded.M[0, 0] - base.M[0, 0] == pytest.approx(0.05 * (L1**2 + L2**2 + 2 * L1 * L2 * c), rel=1e-12)


def test_damping_laws(paper_spec):
    beta = 2e-5
    m = arm_fem(paper_spec.replace(stiffness_damping_s=beta)).modes
    np.testing.assert_allclose(m.damping_ratio, beta * m.omega_rad_s / 2, rtol=1e-9)
    m = arm_fem(paper_spec.replace(modal_damping_ratio=0.01)).modes
    np.testing.assert_allclose(m.damping_ratio, 0.01, rtol=1e-6)


def test_state_space_named_signals_and_poles(paper_spec):
    model = arm_fem(paper_spec)
    sys = model.state_space()
    assert sys.ninputs == 2 and sys.noutputs == 3 and sys.nstates == 84
    assert sys.input_labels == ["tau1", "tau2"] and sys.output_labels == ["theta1", "theta2", "v_tip"]
    poles = np.sort(np.abs(sys.poles().imag))
    flex = np.sort(np.concatenate([model.modes.omega_rad_s] * 2))
    np.testing.assert_allclose(poles[4:], flex, rtol=1e-6)
    extra = model.state_space(outputs=("v_tip1", "tip_x", "tip_y", "strain_root1", "strain_root2"))
    assert extra.noutputs == 5
    with pytest.raises(SpecError, match="unknown FEM output"):
        model.state_space(outputs=("elbow_speed",))


def test_rigid_dc_gain_matches_rigid_arm(paper_spec):
    """A steady torque accelerates the arm as the rigid two-link arm would: q̈ = M_rigid⁻¹ τ."""
    model = arm_fem(paper_spec)
    theta2 = paper_spec.initial_angles_rad[1]
    # Quasi-static: the flexible coordinates follow the acceleration; compare the low-frequency
    # limit of s² G(s) for the joint outputs with the rigid arm's inverse inertia.
    # (Evaluated in second-order form: (sI − A)⁻¹ at |s| = 1e-3 against ω_max ≈ 1.2e5 rad/s is
    # too ill-conditioned for a first-order evaluation to be a fair reference.)
    s = 1e-3j
    G = np.linalg.solve(s**2 * model.M + model.K, model.F)[[0, model.coordinate_names.index("theta2")]]
    np.testing.assert_allclose((s**2 * G).real, np.linalg.inv(_rigid_arm_inertia(paper_spec, theta2)), rtol=1e-5)


def test_tip_cartesian_output_is_the_rigid_jacobian(paper_spec):
    model = arm_fem(paper_spec)
    t1, t2 = model.theta_rad
    L1, L2 = paper_spec.link1.length_m, paper_spec.link2.length_m
    jac = np.array([[-L1 * math.sin(t1) - L2 * math.sin(t1 + t2), -L2 * math.sin(t1 + t2)],
                    [L1 * math.cos(t1) + L2 * math.cos(t1 + t2), L2 * math.cos(t1 + t2)]])
    j = [0, model.coordinate_names.index("theta2")]
    np.testing.assert_allclose([model.output_rows["tip_x"][j], model.output_rows["tip_y"][j]], jac, rtol=1e-12)


def test_bad_elements(paper_spec):
    with pytest.raises(SpecError, match="elements = 0"):
        arm_fem(paper_spec, elements=0)
