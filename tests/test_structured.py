"""flexsim.synthesis.hinfstruct held to references: SLICOT's verified H∞ optima of COMPleib plants
(a full-order structure cannot beat them and must come within 1 %), per-plant norms recomputed
here by SLICOT, pole constraints checked on poles computed here, and the two-plant worst case
against the single-plant optimal controllers."""

import math

import control
import numpy as np
import pytest

from flexsim.errors import SynthesisError
from flexsim.synthesis import DampingBand, Pid, StructuredOptions, UserStructure, hinfstruct, hinfsyn_lmi
from flexsim.synthesis.compleib import load_compleib
from flexsim.synthesis.structured import _Problem

FAST = StructuredOptions(starts=3)


def _norm_on(P, K, ny, nu):
    cl = P.lft(K, nu=nu, ny=ny)
    ev = np.linalg.eigvals(np.asarray(cl.A))
    stable = ev.real.max() < 0 if cl.isctime() else np.abs(ev).max() < 1
    return float(control.linfnorm(cl)[0]) if stable else math.inf


@pytest.mark.parametrize("name", ["AC4", "EB1"])
def test_full_order_structure_reaches_but_never_beats_the_optimum(name):
    p = load_compleib(name)
    r = hinfstruct(p.system, p.system.nstates, p.ny, p.nu, options=FAST)
    assert r.gamma >= p.hinf_opt * (1 - 1e-6)
    assert r.gamma <= p.hinf_opt * 1.01
    # the certified value is the norm of the controller returned, recomputed here
    assert _norm_on(p.system, r.controller, p.ny, p.nu) == pytest.approx(r.gamma, rel=1e-6)


def test_reduced_orders_and_pid_report_gamma_at_or_above_the_optimum():
    p = load_compleib("AC4")
    for structure in (0, 1):
        r = hinfstruct(p.system, structure, p.ny, p.nu, options=StructuredOptions(starts=2))
        assert r.gamma >= p.hinf_opt * (1 - 1e-6)
        assert _norm_on(p.system, r.controller, p.ny, p.nu) == pytest.approx(r.gamma, rel=1e-6)
    q = load_compleib("EB1")                      # one measurement, one control: a PID fits
    r = hinfstruct(q.system, Pid(1, 1), q.ny, q.nu, options=StructuredOptions(starts=2))
    assert r.gamma >= q.hinf_opt * (1 - 1e-6)
    assert r.controller.nstates == 2 and _norm_on(q.system, r.controller, q.ny, q.nu) == pytest.approx(r.gamma, rel=1e-6)


def _perturbed(P, factor):
    return control.ss(np.asarray(P.A) * factor, P.B, P.C, P.D)


def test_two_plant_worst_case_is_no_worse_than_each_single_plant_optimum_on_both():
    p = load_compleib("AC4")
    plants = [p.system, _perturbed(p.system, 1.3)]
    singles = [hinfsyn_lmi(P, p.ny, p.nu).controller for P in plants]
    worst_single = [max(_norm_on(P, K, p.ny, p.nu) for P in plants) for K in singles]
    r = hinfstruct(plants, 4, p.ny, p.nu, options=StructuredOptions(starts=3))
    per_plant = [_norm_on(P, r.controller, p.ny, p.nu) for P in plants]
    assert per_plant == pytest.approx(r.gammas, rel=1e-6)
    assert r.gamma == pytest.approx(max(per_plant), rel=1e-9)
    assert r.gamma <= min(worst_single) * (1 + 1e-6)
    assert r.gamma >= max(p.hinf_opt, hinfsyn_lmi(plants[1], p.ny, p.nu).gamma) * (1 - 1e-6)


def test_a_constraint_only_plant_is_held_stable_but_left_out_of_the_worst_case():
    # 1/(s(s+1)) with the input disturbance scaled 1 and 3: with the second plant constraint-only
    # the worst case is the first plant's own optimum (a PD reaches it alone), the second's loop
    # is stable and its norm, recomputed here, is reported but not counted
    G = control.ss([[0.0, 1.0], [0.0, -1.0]], [[0.0], [1.0]], [[1.0, 0.0]], 0)

    def plant(g):
        return control.ss(G.A, [[0, 0, 0], [0, g, g]], [[-1, 0], [0, 0], [-1, 0]],
                          [[1, 0, 0], [0, 0, 0.1], [1, 0, 0]])

    pd, o = Pid(1, 1, integral=False), StructuredOptions(starts=1)
    both = hinfstruct([plant(1.0), plant(3.0)], pd, 1, 1, options=o)
    alone = hinfstruct(plant(1.0), pd, 1, 1, options=o)
    held = hinfstruct([plant(1.0), plant(3.0)], pd, 1, 1, options=o, constraint_only=[False, True],
                      region=DampingBand(min_decay_rate=0.05))
    assert held.gamma == pytest.approx(alone.gamma, rel=1e-3) and held.gamma < both.gamma * (1 - 1e-3)
    cl = plant(3.0).lft(held.controller, nu=1, ny=1)
    assert np.linalg.eigvals(np.asarray(cl.A)).real.max() <= -0.05 * (1 - 1e-3)
    assert held.gammas[1] == pytest.approx(control.linfnorm(cl[:2, :], tol=1e-10)[0], rel=1e-6)
    assert held.gammas[1] > held.gamma
    with pytest.raises(SynthesisError, match="at least one plant"):
        hinfstruct([plant(1.0), plant(3.0)], pd, 1, 1, options=o, constraint_only=[True, True])


def test_pole_constraints_hold_on_poles_computed_here():
    p = load_compleib("AC4")
    # AC4 keeps an open-loop pole at −0.05 no controller moves: the decay floor sits below it
    region = DampingBand(min_decay_rate=0.04, min_damping_ratio=0.8)
    free = hinfstruct(p.system, 2, p.ny, p.nu, options=StructuredOptions(starts=2))
    ev0 = np.linalg.eigvals(np.asarray(p.system.lft(free.controller, nu=p.nu, ny=p.ny).A))
    c0 = ev0[ev0.imag > 1e-9]
    assert c0.size and (-c0.real / np.abs(c0)).min() < 0.8      # the constraint is active
    r = hinfstruct(p.system, 2, p.ny, p.nu, region=region, options=StructuredOptions(starts=2))
    ev = np.linalg.eigvals(np.asarray(p.system.lft(r.controller, nu=p.nu, ny=p.ny).A))
    assert ev.real.max() <= -0.04 * (1 - 1e-3)
    cplx = ev[ev.imag > 1e-9]
    assert (cplx.size == 0) or (-cplx.real / np.abs(cplx)).min() >= 0.8 * (1 - 1e-3)
    assert r.gamma >= free.gamma * (1 - 1e-6)      # constraints cost, never help


def test_discrete_plants_match_the_continuous_optimum_through_the_bilinear_map():
    """The H∞ norm is invariant under the bilinear map: the Tustin image of a continuous plant
    has the same optimal γ, which a full-order discrete structure must reach."""
    p = load_compleib("AC4")
    Pd = control.c2d(p.system, 0.1, method="tustin")
    from flexsim.synthesis.structures import FullOrder

    r = hinfstruct(Pd, FullOrder(4, p.ny, p.nu, discrete=True), p.ny, p.nu, options=FAST)
    assert r.controller.dt == pytest.approx(0.1)
    assert p.hinf_opt * (1 - 1e-6) <= r.gamma <= p.hinf_opt * 1.01


def test_analytic_gradients_match_finite_differences():
    p = load_compleib("AC4")
    from flexsim.synthesis.structures import FullOrder

    st = FullOrder(2, p.ny, p.nu)
    for P in (p.system, control.c2d(p.system, 0.05)):
        prob = _Problem([P], st, p.ny, p.nu, P.noutputs - p.ny, 0, DampingBand(0.1, 0.2), 5.0, StructuredOptions())
        x = st.initial(np.random.default_rng(3)) * 0.3
        prob.refresh_active(x)
        e = prob.evaluate(x)
        c, J = prob.constraints(x)
        sig, sJ = e["sigma"][0], e["sigma_J"][0]
        h = 1e-6
        for j in range(x.size):
            xj = x.copy()
            xj[j] += h
            cj, _ = prob.constraints(xj)
            assert np.allclose((cj - c) / h, J[:, j], rtol=1e-3, atol=1e-3 * max(1.0, np.abs(J).max()))
            sj = prob.evaluate(xj)["sigma"][0]
            assert np.allclose((sj - sig) / h, sJ[:, j], rtol=1e-3, atol=1e-3 * max(1.0, np.abs(sJ).max()))


def test_a_bound_below_the_optimum_is_refused():
    p = load_compleib("AC4")
    with pytest.raises(SynthesisError):
        # mixed form: an H∞ channel bounded below what any controller reaches
        P = p.system
        hinfstruct(P, 1, p.ny, p.nu, nz2=1, gamma_max=0.5 * p.hinf_opt, options=StructuredOptions(starts=1))


def test_user_structure_and_errors():
    p = load_compleib("EB1")

    def lead(x):          # K(s) = k (s + a)/(s + b)
        k, a, b = x
        return [[-b]], [[1.0]], [[k * (a - b)]], [[k]]

    st = UserStructure(lead, [0.1, 1.0, 10.0], 1, 1, lower=[-100, 1e-3, 1e-3], upper=[100, 1e3, 1e3])
    r = hinfstruct(p.system, st, p.ny, p.nu, options=StructuredOptions(starts=2))
    assert r.gamma >= p.hinf_opt * (1 - 1e-6)
    assert _norm_on(p.system, r.controller, p.ny, p.nu) == pytest.approx(r.gamma, rel=1e-6)
    with pytest.raises(SynthesisError, match="structure"):
        hinfstruct(p.system, "pid", p.ny, p.nu)
    with pytest.raises(SynthesisError, match="sample times"):
        hinfstruct([p.system, control.c2d(p.system, 0.1)], 1, p.ny, p.nu)


def test_docstring_examples_run():
    import doctest

    import flexsim.synthesis.structured as module

    assert doctest.testmod(module).failed == 0


@pytest.mark.parametrize("dt", [None, 0.01])
def test_h2_gradient_is_the_adjoints_against_central_differences(dt):
    """dν/dx by the Gramian adjoint against central differences, continuous and discrete (a
    finite difference of step 1e-6, as an earlier version took, is noise on lightly damped loops)."""
    G = control.ss([[0.0, 1.0], [-4.0, -0.4]], [[0.0], [1.0]], [[1.0, 0.0]], 0)
    # w = (r, d), z∞ = (e, 0.1 u), z2 = (x1, x2) (no feedthrough: finite in continuous time), y = e
    P = control.ss(G.A, [[0, 0, 0], [0, 1, 1]], [[-1, 0], [0, 0], [1, 0], [0, 1], [-1, 0]],
                   [[1, 0, 0], [0, 0, 0.1], [0, 0, 0], [0, 0, 0], [1, 0, 0]])
    if dt:
        P = P.sample(dt)
    st = Pid(1, 1, integral=False)
    prob = _Problem([P], st, 1, 1, 2, 2, DampingBand(), None, StructuredOptions())
    x0 = np.asarray(st.initial(None), float) + 0.1
    J = np.asarray(prob.evaluate(x0)["nu_J"][0])
    h = 1e-4
    for j in range(x0.size):
        vals = []
        for s in (1, -1):
            x = x0.copy()
            x[j] += s * h
            prob._cache = (None, None)
            vals.append(prob.evaluate(x)["nu"][0])
        assert J[j] == pytest.approx((vals[0] - vals[1]) / (2 * h), rel=1e-5, abs=1e-9)
