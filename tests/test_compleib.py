"""flexsim.synthesis held to the COMPleib benchmark (../shared/compleib): SLICOT's verified
optima, certified bounds, and the errors that say what is wrong. Fast plants only (≤ 10 states);
bench/bench_compleib.py runs them all."""

import warnings

import control
import numpy as np
import pytest

from flexsim.errors import SynthesisError
from flexsim.synthesis import h2hinfsyn, h2syn_lmi, hinf_norm, hinfsyn_lmi
from flexsim.synthesis.compleib import COMPLEIB_DIR, load_compleib
from flexsim.synthesis.plant import partition

pytestmark = pytest.mark.skipif(not COMPLEIB_DIR.is_dir(), reason=f"COMPleib plants not found at {COMPLEIB_DIR}")

REGULAR_FAST = ["AC4", "DIS5", "EB1", "EB2", "HE5", "NN13"]
ANY_FAST = ["AC1", "AC2", "AC11", "AC12", "AC15", "AC17", "DIS2", "DIS3", "HE1", "HE2", "MFP", "NN2", "NN4", "NN8",
            "REA1", "REA2", "ROC6", "ROC7"]


@pytest.mark.parametrize("name", REGULAR_FAST)
def test_regular_plants_reach_the_slicot_hinf_optimum(name):
    p = load_compleib(name)
    r = hinfsyn_lmi(p.system, p.ny, p.nu)
    assert r.gamma >= p.hinf_opt * (1 - 1e-6) - 1e-9        # nobody beats the optimum
    assert r.gamma <= p.hinf_opt * (1 + 1e-3)               # within 0.1 %
    assert r.regularity["singular"] == []


@pytest.mark.parametrize("name", [n for n in REGULAR_FAST if n not in ("AC4", "NN13")])   # the others: D11 ≠ 0
def test_regular_plants_reach_the_slicot_h2_optimum(name):
    p = load_compleib(name)
    r = h2syn_lmi(p.system, p.ny, p.nu)
    assert p.h2_opt * (1 - 1e-6) <= r.nu <= p.h2_opt * (1 + 1e-3)


@pytest.mark.parametrize("name", REGULAR_FAST + ANY_FAST)
def test_returned_bounds_certify_the_verified_norms(name):
    """A bound the user reads is never below the norm of the controller returned — recomputed
    here once more, independently of the result's own fields."""
    p = load_compleib(name)
    for fn, field in ((hinfsyn_lmi, "gamma"), (h2syn_lmi, "nu")):
        try:
            r = fn(p.system, p.ny, p.nu)
        except SynthesisError:
            continue
        cl = p.system.lft(r.controller, nu=p.nu, ny=p.ny)
        assert np.max(np.linalg.eigvals(cl.A).real) < 0
        if field == "gamma":
            assert r.gamma_bound >= hinf_norm(cl) >= r.gamma * (1 - 1e-6)
        else:
            W = control.gram(control.ss(cl.A, cl.B, cl.C, 0 * cl.D), "c")
            nu = float(np.sqrt(np.trace(np.asarray(cl.C) @ W @ np.asarray(cl.C).T)))
            assert r.nu_bound >= nu * (1 - 1e-9)
        assert r.bound_tolerance > 0


def test_bound_below_the_h2_optimum_is_named():
    p = load_compleib("EB1")
    P = control.ss(p.system.A, p.system.B, np.vstack([p.system.C[:p.nz], p.system.C[:p.nz], p.system.C[p.nz:]]),
                   np.vstack([p.system.D[:p.nz], p.system.D[:p.nz], p.system.D[p.nz:]]))
    # Outputs [z∞; z2; y] with z∞ = z2 = EB1's z: the H2 optimum of z2 is EB1's h2_opt.
    with pytest.raises(SynthesisError, match=r"at or below the achievable H2 optimum ν\* = 1\.98"):
        h2hinfsyn(P, p.ny, p.nu, p.nz, nu_max=0.99 * p.h2_opt)


def test_unstabilizable_plant_is_named():
    p = load_compleib("REA4")
    with pytest.raises(SynthesisError, match=r"\(A, B2\) is not stabilizable"):
        hinfsyn_lmi(p.system, p.ny, p.nu)


def test_singular_plant_names_the_rank_test():
    p = load_compleib("HE1")                                  # D21 = 0
    r = hinfsyn_lmi(p.system, p.ny, p.nu)
    assert any("D21" in s for s in r.regularity["singular"])


def _regularized(p, eps):
    q = partition(p.system, p.ny, p.nu)
    nx, nw, nu, nz, ny = q.nx, q.B1.shape[1], q.B2.shape[1], q.C1.shape[0], q.C2.shape[0]
    B = np.hstack([q.B1, np.zeros((nx, ny)), q.B2])
    C = np.vstack([q.C1, np.zeros((nu, nx)), q.C2])
    D = np.block([[q.D11, np.zeros((nz, ny)), q.D12],
                  [np.zeros((nu, nw + ny)), eps * np.eye(nu)],
                  [q.D21, eps * np.eye(ny), np.zeros((ny, nu))]])
    return control.ss(q.A, B, C, D)


def test_singular_plant_within_one_percent_of_the_regularized_reference():
    """HE1 (D21 = 0): its optimum lies at Y → ∞; the balanced re-solves get within 1 % of SLICOT on
    the ε = 1e-4 regularized plant (which only adds channels: its optimum is at or above the
    singular plant's infimum). Before them the LMI stopped at 0.0791, 7 % above."""
    p = load_compleib("HE1")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        _, cl, _, _ = control.hinfsyn(_regularized(p, 1e-4), p.ny, p.nu)
    reference = hinf_norm(cl)
    assert hinfsyn_lmi(p.system, p.ny, p.nu).gamma <= reference * 1.01


def test_singular_plant_h2_within_one_percent_of_the_regularized_reference():
    p = load_compleib("HE1")
    reg = _regularized(p, 1e-4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        K = control.h2syn(reg, p.ny, p.nu)
    cl = reg.lft(K, p.nu, p.ny)
    W = control.gram(control.ss(cl.A, cl.B, cl.C, 0 * cl.D), "c")
    reference = float(np.sqrt(np.trace(np.asarray(cl.C) @ W @ np.asarray(cl.C).T)))
    assert h2syn_lmi(p.system, p.ny, p.nu).nu <= reference * 1.01
