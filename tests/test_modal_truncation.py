"""The modal cut of design plants (flexsim.linear.modal_truncation) against independent references: a
state space built from known modes, and the FEM's own generalized eigenproblem."""

import math

import numpy as np
import pytest

from flexsim.model.fem import arm_fem
from flexsim.linear.linear_loop import plant_outputs
from flexsim.linear.modal_truncation import modal_truncation


def _modal_system(rng, omegas, zetas):
    """A real state space with the given lightly damped modes in a random basis, and the exact
    transfer function of any subset of its modes (the sum of their residues)."""
    n, m, p = 2 * len(omegas), 2, 3
    lam = np.concatenate([[-z * w + 1j * w * math.sqrt(1 - z * z), -z * w - 1j * w * math.sqrt(1 - z * z)]
                          for w, z in zip(omegas, zetas)])
    blocks = [np.array([[l.real, l.imag], [-l.imag, l.real]]) for l in lam[::2]]
    Am = np.zeros((n, n))
    for k, b in enumerate(blocks):
        Am[2 * k:2 * k + 2, 2 * k:2 * k + 2] = b
    S = rng.standard_normal((n, n)) + 3 * np.eye(n)
    Bm, Cm = rng.standard_normal((n, m)), rng.standard_normal((p, n))
    A, B, C = S @ Am @ np.linalg.inv(S), S @ Bm, Cm @ np.linalg.inv(S)

    def exact(s, keep):
        G = np.zeros((p, m), complex)
        for k in keep:                       # each 2×2 block on its own: the modal (exact) response
            blk = slice(2 * k, 2 * k + 2)
            G += Cm[:, blk] @ np.linalg.solve(s * np.eye(2) - blocks[k], Bm[blk])
        return G

    return A, B, C, exact


def test_the_cut_keeps_exactly_the_slow_modes_and_their_response():
    rng = np.random.default_rng(3)
    omegas, zetas = [10.0, 45.0, 300.0, 2000.0, 9000.0], [0.02, 0.05, 0.01, 0.03, 0.1]
    A, B, C, exact = _modal_system(rng, omegas, zetas)
    Ar, Br, Cr = modal_truncation(A, B, C, 1000.0)
    assert Ar.shape == (6, 6) and Br.shape == (6, 2) and Cr.shape == (3, 6)
    kept = np.sort(np.abs(np.linalg.eigvals(Ar)))
    assert np.allclose(kept, np.repeat(omegas[:3], 2), rtol=1e-9)
    for f in (0.3, 10.0, 44.0, 300.0, 5000.0):
        s = 1j * f
        Gr = Cr @ np.linalg.solve(s * np.eye(6) - Ar, Br)
        ref = exact(s, range(3))
        assert np.abs(Gr - ref).max() <= 1e-8 * np.abs(ref).max()
    # a cut above every mode is the model itself; below every mode, an error that names the field
    Af, Bf, Cf = modal_truncation(A, B, C, 1e5)
    assert np.array_equal(Af, A) and np.array_equal(Bf, B) and np.array_equal(Cf, C)
    with pytest.raises(ValueError, match="max_rad_s = 1: no mode"):
        modal_truncation(A, B, C, 1.0)
    with pytest.raises(ValueError, match="max_rad_s = nan"):
        modal_truncation(A, B, C, float("nan"))


def test_the_cut_fem_keeps_the_fems_own_modes_below_the_cut(paper_spec):
    fem = arm_fem(paper_spec, paper_spec.initial_angles_rad)
    A, B, C = fem.state_matrices(plant_outputs(("strain_root1", "strain_root2")))
    cut_hz = 1500.0
    Ar, Br, Cr = modal_truncation(A, B, C, 2 * math.pi * cut_hz)
    ev = np.linalg.eigvals(Ar)
    flex = np.sort(np.abs(ev[ev.imag > 1e-6]))                  # one of each damped pair, |λ| = ω_n
    ref = fem.modes.omega_rad_s[fem.modes.omega_rad_s <= 2 * math.pi * cut_hz]
    ref = ref[ref > 1e-3]                                        # the generalized eigenproblem K φ = ω² M φ
    assert len(flex) == len(ref) >= 8
    assert np.allclose(flex, ref, rtol=1e-3)                    # |λ| of a lightly damped mode ≈ its ω_n
    full = np.linalg.eigvals(A)                                  # and exactly the full state space's poles
    full = full[(np.abs(full) <= 2 * math.pi * cut_hz) & (full.imag > 1e-6)]
    kept = ev[ev.imag > 1e-6]
    assert len(kept) == len(full)
    assert max(np.abs(full - k).min() / abs(k) for k in kept) <= 1e-9
    assert np.sum(np.abs(ev) < 1e-6) == 4                        # the two rigid joints stay: a double zero each


def test_a_cut_that_loses_the_quasi_static_strain_is_refused_and_one_that_keeps_it_converges(paper_spec):
    """On the rig (motor armature between torque and link) the cut's error falls as the cut rises;
    on the paper's arm (the torque straight onto the link root) the root strain is the torque at
    every frequency, through the stiff modes a cut drops: the design plant refuses the cut."""
    from flexsim.errors import SynthesisError
    from flexsim.linear.modal_truncation import cut_error
    from flexsim.design.robust_design import DEFAULT_CONDITIONS, arm_generalized_plant
    from flexsim.model.spec import load_arm_spec
    from flexsim.design.strain_structure import STRAIN_CHANNELS

    rig = load_arm_spec("models/two_link_rig.toml")
    fem = arm_fem(rig, rig.initial_angles_rad)
    full = fem.state_matrices(plant_outputs(STRAIN_CHANNELS))
    w = (2 * math.pi * 1.0, 2 * math.pi * 10.0, 2 * math.pi * 25.0)      # below its first mode, 33 Hz
    errors = [cut_error(full, modal_truncation(*full, 2 * math.pi * c), w) for c in (500.0, 1500.0, 4000.0)]
    assert errors[0] > errors[1] > errors[2] and errors[1] <= 2e-4 and errors[2] <= 2e-6, errors
    cut = arm_generalized_plant(fem, DEFAULT_CONDITIONS[0], measure_v_tip=STRAIN_CHANNELS, max_mode_hz=1500.0)
    whole = arm_generalized_plant(fem, DEFAULT_CONDITIONS[0], measure_v_tip=STRAIN_CHANNELS)
    assert cut.nstates == whole.nstates - 52 and cut.ninputs == whole.ninputs and cut.noutputs == whole.noutputs

    paper = arm_fem(paper_spec, paper_spec.initial_angles_rad)
    pfull = paper.state_matrices(plant_outputs(STRAIN_CHANNELS))
    assert cut_error(pfull, modal_truncation(*pfull, 2 * math.pi * 4000.0), w) > 0.5
    with pytest.raises(SynthesisError, match="max_mode_hz = 1500: the modal cut changes .* raise max_mode_hz"):
        arm_generalized_plant(paper, DEFAULT_CONDITIONS[0], measure_v_tip=STRAIN_CHANNELS, max_mode_hz=1500.0)
