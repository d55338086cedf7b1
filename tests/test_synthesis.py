"""LMI synthesis against SLICOT's Riccati solvers (python-control) and against its own claims."""

import control
import numpy as np
import pytest

from flexsim.errors import SynthesisError
from flexsim.synthesis import PoleRegion, h2_norm, h2hinfsyn, h2syn_lmi, hinf_norm, hinfsyn_lmi, verify


def sgc97_plant():
    """Scherer, Gahinet & Chilali (1997), the multiobjective example: outputs [z∞ (2); z2 (3); y]."""
    A = np.array([[0, 10, 2], [-1, 1, 0], [0, 2, -5.0]])
    B = np.array([[1, 0], [0, 1], [1, 0.0]])
    C = np.array([[1, 0, 0], [0, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 0], [0, 1, 0.0]])
    D = np.array([[0, 0], [0, 1], [0, 0], [0, 0], [0, 1], [2, 0.0]])
    return control.ss(A, B, C, D)


def random_plant(seed, n, nw=3, nz=3, nu=2, ny=2):
    """A seeded random plant meeting the Riccati solvers' assumptions, open-loop unstable."""
    rng = np.random.default_rng(seed)
    A = rng.standard_normal((n, n))
    A -= (np.max(np.linalg.eigvals(A).real) - 0.5) * np.eye(n)
    B1, B2 = rng.standard_normal((n, nw)), rng.standard_normal((n, nu))
    C1, C2 = rng.standard_normal((nz, n)), rng.standard_normal((ny, n))
    C1[nz - nu:] = 0
    B1[:, nw - ny:] = 0
    D12 = np.vstack([np.zeros((nz - nu, nu)), np.eye(nu)])
    D21 = np.hstack([np.zeros((ny, nw - ny)), np.eye(ny)])
    D = np.block([[np.zeros((nz, nw)), D12], [D21, np.zeros((ny, nu))]])
    return control.ss(A, np.hstack([B1, B2]), np.vstack([C1, C2]), D)


def test_sgc97_hinf_matches_riccati_and_published_value():
    P = sgc97_plant()[[0, 1, 5], :]
    _, _, gamma_ric, _ = control.hinfsyn(P, 1, 1)
    r = hinfsyn_lmi(P, 1, 1)
    assert gamma_ric == pytest.approx(9.51, abs=0.01)          # the published optimum
    assert r.gamma == pytest.approx(gamma_ric, rel=0.01)
    assert r.gamma >= gamma_ric * (1 - 1e-4)                    # an optimum cannot be beaten
    assert r.max_pole_real < 0 and r.status.startswith("optimal")


def test_sgc97_h2_matches_riccati():
    P = sgc97_plant()[[2, 3, 4, 5], :]
    K = control.h2syn(P, 1, 1)
    nu_ric = h2_norm(P.lft(K, 1, 1))
    r = h2syn_lmi(P, 1, 1)
    assert r.nu == pytest.approx(nu_ric, rel=0.01)
    assert np.allclose(r.controller.D, 0)                       # strictly proper, as H2 requires


@pytest.mark.parametrize("seed,n", [(0, 3), (1, 6), (2, 10)])
def test_random_plants_match_riccati(seed, n):
    P = random_plant(seed, n)
    _, _, gamma_ric, _ = control.hinfsyn(P, 2, 2)
    nu_ric = h2_norm(P.lft(control.h2syn(P, 2, 2), 2, 2))
    rh, r2 = hinfsyn_lmi(P, 2, 2), h2syn_lmi(P, 2, 2)
    assert rh.gamma == pytest.approx(gamma_ric, rel=0.01)
    assert r2.nu == pytest.approx(nu_ric, rel=0.01)
    # Reported norms are the recomputed ones, and the LMI certificates bound them.
    assert rh.gamma == pytest.approx(hinf_norm(P.lft(rh.controller, 2, 2)), rel=1e-6)
    assert rh.gamma <= rh.gamma_bound * 1.002 and r2.nu <= r2.nu_bound * 1.002


def test_mixed_trades_hinf_for_h2():
    P = sgc97_plant()
    nu0 = h2syn_lmi(P[[2, 3, 4, 5], :], 1, 1).nu
    gammas, nus = [], []
    for n in (1.5, 3.0, 10.0):
        r = h2hinfsyn(P, 1, 1, 3, nu_max=n * nu0)
        assert r.nu <= n * nu0 * 1.002
        gammas.append(r.gamma)
        nus.append(r.nu)
    assert gammas[0] >= gammas[1] >= gammas[2] and nus[0] <= nus[1] <= nus[2]


def test_pole_region_is_respected():
    P = random_plant(3, 4)
    region = PoleRegion(min_decay_rate=0.5, min_damping_ratio=0.5, max_frequency_rad_s=50.0)
    r = hinfsyn_lmi(P, 2, 2, region=region)
    poles = np.linalg.eigvals(r.closed_loop.A)
    assert np.all(poles.real < -0.5 + 1e-6)
    assert np.all(np.abs(poles) < 50.0 + 1e-6)
    assert np.all(-poles.real / np.abs(poles) > 0.5 - 1e-6)
    assert r.gamma >= hinfsyn_lmi(P, 2, 2).gamma * (1 - 1e-4)   # constraints cost performance


def test_verification_rejects_a_destabilizing_controller():
    P = random_plant(4, 4)
    bad = control.ss([], [], [], np.zeros((2, 2)))   # open loop: A is unstable
    with pytest.raises(SynthesisError, match="not internally stable"):
        verify(P, bad, 2, 2, 3, 0)
    good = hinfsyn_lmi(P, 2, 2)
    with pytest.raises(SynthesisError, match="exceeds the LMI bound"):
        verify(P, good.controller, 2, 2, 3, 0, gamma_bound=0.5 * good.gamma)


def test_infeasible_constraint_is_reported():
    P = sgc97_plant()
    # Far below the H∞ optimum 9.51: named as such, with the optimum (SLICOT: 9.5081).
    with pytest.raises(SynthesisError, match=r"gamma_max = 1 is at or below the achievable H∞ optimum γ\* = 9\.5"):
        h2hinfsyn(P, 1, 1, 3, gamma_max=1.0)


def test_bad_partition():
    with pytest.raises(SynthesisError, match="do not fit"):
        hinfsyn_lmi(sgc97_plant(), 6, 1)
