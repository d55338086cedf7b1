"""The independent verification every synthesis result passes, held to closed forms: the H2 and
H∞ norms of first-order systems, the refusal of a loop with a pole on the axis, and bounds that
must certify (a bound 1 % below the true norm refused, the true norm itself accepted)."""

import math

import control
import numpy as np
import pytest

from flexsim.errors import SynthesisError
from flexsim.synthesis.verify import BOUND_TOLERANCE, h2_norm, hinf_norm, verify


@pytest.mark.parametrize("a", [0.5, 2.0, 8.0])
def test_norms_of_a_first_order_lag_in_closed_form(a):
    G = control.ss([[-a]], [[1.0]], [[1.0]], [[0.0]])           # 1/(s + a)
    assert h2_norm(G) == pytest.approx(1 / math.sqrt(2 * a), rel=1e-10)
    assert hinf_norm(G) == pytest.approx(1 / a, rel=1e-6)
    two = control.ss([[-a]], [[1.0]], [[1.0], [3.0]], [[0.0], [0.0]])   # two outputs: ν² adds
    assert h2_norm(two) == pytest.approx(math.sqrt(10 / (2 * a)), rel=1e-10)


def test_h2_is_infinite_with_a_feedthrough_or_a_pole_on_or_right_of_the_axis():
    assert h2_norm(control.ss([[-1.0]], [[1.0]], [[1.0]], [[1e-3]])) == math.inf
    assert h2_norm(control.ss([[-1.0]], [[1.0]], [[1.0]], [[1e-13]])) < math.inf          # rounding only
    big = control.ss([[-1.0]], [[1.0]], [[1e6]], [[1e-7]])         # relative to C: rounding again
    assert h2_norm(big) == pytest.approx(1e6 / math.sqrt(2), rel=1e-6)
    assert h2_norm(control.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]])) == math.inf          # integrator
    assert h2_norm(control.ss([[1.0]], [[1.0]], [[1.0]], [[0.0]])) == math.inf
    assert h2_norm(control.ss([], [], [], [[0.0]])) == 0.0                               # no states
    assert hinf_norm(control.ss([[0.0]], [[1.0]], [[1.0]], [[0.0]])) == math.inf
    assert hinf_norm(control.ss([[1.0]], [[1.0]], [[1.0]], [[0.0]])) == math.inf
    assert hinf_norm(control.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]])) == math.inf     # |G(jω)| ≤ 2, but unstable
    # the feedthrough threshold is relative to C with a floor of 1: 1.5e-12 is a feedthrough, 5e-13 rounding
    assert h2_norm(control.ss([[-1.0]], [[1.0]], [[1.0]], [[1.5e-12]])) == math.inf
    assert h2_norm(control.ss([[-1.0]], [[1.0]], [[1e-3]], [[5e-13]])) == pytest.approx(1e-3 / math.sqrt(2))


def _plant(a=-1.0):
    """x' = a x + w + u; z∞ = x, z2 = x, y = x. With u = −y: 1/(s + 2) on both channels,
    γ = 1/2 and ν = 1/2 exactly."""
    return control.ss([[a]], [[1.0, 1.0]], [[1.0], [1.0], [1.0]], np.zeros((3, 2)))


def test_verify_recomputes_the_norms_of_the_closed_loop():
    v = verify(_plant(), control.ss([], [], [], [[-1.0]]), 1, 1, 1, 1)
    assert v.gamma == pytest.approx(0.5, rel=1e-6) and v.nu == pytest.approx(0.5, rel=1e-10)
    assert v.max_pole_real == pytest.approx(-2.0)


@pytest.mark.parametrize("which", ["gamma", "nu"])
def test_a_bound_that_does_not_certify_is_refused(which):
    K = control.ss([], [], [], [[-1.0]])
    verify(_plant(), K, 1, 1, 1, 1, **{f"{which}_bound": 0.5})                 # the true norm: certified
    verify(_plant(), K, 1, 1, 1, 1, **{f"{which}_bound": 0.5 / (1 + BOUND_TOLERANCE / 2)})   # within tolerance
    with pytest.raises(SynthesisError, match="H∞" if which == "gamma" else "H2"):
        verify(_plant(), K, 1, 1, 1, 1, **{f"{which}_bound": 0.5 * 0.99})      # 1 % below it: refused


def test_a_closed_loop_pole_on_the_axis_is_not_stable():
    # an integrating plant left open (K = 0): its pole stays at s = 0
    with pytest.raises(SynthesisError, match="not internally stable"):
        verify(_plant(a=0.0), control.ss([], [], [], [[0.0]]), 1, 1, 1, 1)
    # a static plant and a static controller: no pole at all, nothing unstable;
    # z = w + u, y = w, u = −y/2: z = w/2
    P = control.ss([], [], [], [[1.0, 1.0], [1.0, 0.0]])
    v = verify(P, control.ss([], [], [], [[-0.5]]), 1, 1, 1, 0)
    assert v.max_pole_real == -math.inf and v.gamma == pytest.approx(0.5, rel=1e-9)
