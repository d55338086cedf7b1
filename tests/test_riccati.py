"""The full-order H∞ controller by γ-iteration on the Riccati equations
(flexsim.synthesis.riccati) against COMPleib's SLICOT-verified optima, each closed loop rebuilt
here; and hinfstruct's full-order search, which starts from it."""

import math

import control
import numpy as np
import pytest

from flexsim.errors import SynthesisError
from flexsim.synthesis import StructuredOptions, hinfstruct
from flexsim.synthesis.compleib import load_compleib
from flexsim.synthesis.riccati import hinfsyn_riccati, norm_below


def _norm(P, K, ny, nu):
    cl = P.lft(K, nu=nu, ny=ny)
    ev = np.linalg.eigvals(np.asarray(cl.A))
    return float(control.linfnorm(cl, tol=1e-10)[0]) if ev.real.max() < 0 else math.inf


@pytest.mark.parametrize("name", ["AC4", "DIS5", "EB1", "HE7", "AC14"])
def test_the_gamma_iteration_brackets_the_verified_optimum(name):
    p = load_compleib(name)
    r = hinfsyn_riccati(p.system, p.ny, p.nu)
    cl = p.system.lft(r.controller, nu=p.nu, ny=p.ny)
    assert np.linalg.eigvals(np.asarray(cl.A)).real.max() < 0
    # σ̄ on a dense grid never exceeds the certified γ; SLICOT's own norm agrees to its accuracy
    w = np.logspace(-4, 5, 4000)
    sig = [np.linalg.norm(np.asarray(cl(1j * x)), 2) for x in w]
    assert max(sig) <= r.gamma
    assert _norm(p.system, r.controller, p.ny, p.nu) == pytest.approx(r.gamma, rel=1e-4)
    # the bracket holds COMPleib's verified optimum, and is tight
    assert r.gamma_lower <= p.hinf_opt * (1 + 1e-6) and p.hinf_opt * (1 - 1e-6) <= r.gamma
    assert r.gamma <= r.gamma_lower * (1 + 2e-5)
    assert r.controller.nstates == p.system.nstates


def test_refusals_name_what_does_not_fit():
    p = load_compleib("AC4")
    with pytest.raises(SynthesisError, match="discrete"):
        hinfsyn_riccati(control.c2d(p.system, 0.01), p.ny, p.nu)
    D = np.array(p.system.D, float)
    D[-p.ny:, -p.nu:] = 0.1
    with pytest.raises(SynthesisError, match="D22"):
        hinfsyn_riccati(control.ss(p.system.A, p.system.B, p.system.C, D), p.ny, p.nu)


def test_full_order_hinfstruct_on_40_states_starts_at_the_optimum_and_stops_there():
    """AC14 (40 states): the LMI alone took 82–432 s here; from the Riccati start, which is
    within tol of the γ-iteration's lower bound, the search returns that start, verified."""
    p = load_compleib("AC14")
    said = []
    r = hinfstruct(p.system, p.system.nstates, p.ny, p.nu, options=StructuredOptions(starts=1, progress=said.append))
    assert p.hinf_opt * (1 - 1e-6) <= r.gamma <= p.hinf_opt * 1.001
    assert _norm(p.system, r.controller, p.ny, p.nu) == pytest.approx(r.gamma, rel=1e-4)
    assert any(m.startswith("Riccati start") for m in said)
    assert "not searched further" in r.starts[0]["note"] and r.iterations == 0


def test_the_hamiltonian_level_test_against_a_first_order_lag():
    """|1/(s + a)| peaks at 1/a (ω = 0): below any level above it, not below any level under it;
    with feedthrough d, |d + 1/(s + a)| peaks at d + 1/a."""
    A, B, C = np.array([[-2.0]]), np.array([[1.0]]), np.array([[1.0]])
    for d, peak in ((0.0, 0.5), (0.3, 0.8)):
        D = np.array([[d]])
        assert norm_below(A, B, C, D, peak * (1 + 1e-6))
        assert not norm_below(A, B, C, D, peak * (1 - 1e-6))
    assert not norm_below(A, B, C, np.array([[2.0]]), 1.5)        # σ̄(D) above the level
