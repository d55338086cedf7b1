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
    # one measurement, one control: a PID's shape fits — without its integrator, which no gain can
    # stabilize here (y/u has a zero at s = 0: the integrator's pole stays at 0, a hidden mode, and
    # the verification refuses it; before, the sign of its round-off let it pass)
    q = load_compleib("EB1")
    r = hinfstruct(q.system, Pid(1, 1, integral=False), q.ny, q.nu, options=StructuredOptions(starts=2))
    assert r.gamma >= q.hinf_opt * (1 - 1e-6)
    assert r.controller.nstates == 1 and _norm_on(q.system, r.controller, q.ny, q.nu) == pytest.approx(r.gamma, rel=1e-6)
    with pytest.raises(SynthesisError, match="not stable"):
        hinfstruct(q.system, Pid(1, 1), q.ny, q.nu, options=StructuredOptions(starts=2))


def _perturbed(P, factor):
    return control.ss(np.asarray(P.A) * factor, P.B, P.C, P.D)


def test_two_plant_worst_case_is_no_worse_than_each_single_plant_optimum_on_both():
    p = load_compleib("AC4")
    plants = [p.system, _perturbed(p.system, 1.3)]
    singles = [hinfsyn_lmi(P, p.ny, p.nu).controller for P in plants]
    worst_single = [max(_norm_on(P, K, p.ny, p.nu) for P in plants) for K in singles]
    r = hinfstruct(plants, 4, p.ny, p.nu, options=StructuredOptions(starts=1))      # one start reaches it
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
    free = hinfstruct(p.system, 2, p.ny, p.nu, options=StructuredOptions(starts=1))
    ev0 = np.linalg.eigvals(np.asarray(p.system.lft(free.controller, nu=p.nu, ny=p.ny).A))
    c0 = ev0[ev0.imag > 1e-9]
    assert c0.size and (-c0.real / np.abs(c0)).min() < 0.8      # the constraint is active
    r = hinfstruct(p.system, 2, p.ny, p.nu, region=region, options=StructuredOptions(starts=1))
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

    r = hinfstruct(Pd, FullOrder(4, p.ny, p.nu, discrete=True), p.ny, p.nu, options=StructuredOptions(starts=1))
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


def _random_plant(rng, n, nw, nu, nz, ny, d22, dt=None):
    A = rng.normal(size=(n, n)) - 3 * np.eye(n)
    if dt is not None:
        A = A / (1.2 * np.abs(np.linalg.eigvals(A)).max())
    D = rng.normal(size=(nz + ny, nw + nu))
    if not d22:
        D[nz:, nw:] = 0.0
    return control.ss(A, rng.normal(size=(n, nw + nu)), rng.normal(size=(nz + ny, n)), D, *(() if dt is None else (dt,)))


@pytest.mark.parametrize("d22, nk, dt", [(False, 0, None), (False, 3, None), (True, 2, None), (True, 0, 0.01),
                                          (False, 2, 0.01)])
def test_the_explicit_lft_is_python_controls_where_that_one_is_well_posed(d22, nk, dt):
    """flexsim's closed-loop assembly (used by the verification) against python-control's
    ``lft`` on random plants: with and without D22, static and dynamic controllers, continuous
    and discrete — the same frequency response (the state bases may differ)."""
    from flexsim.synthesis.structured import lft

    rng = np.random.default_rng(7 + nk + 10 * d22)
    P = _random_plant(rng, 4, 2, 2, 3, 2, d22, dt)
    Ak = rng.normal(size=(nk, nk)) - 2 * np.eye(nk) if nk else np.zeros((0, 0))
    K = control.ss(Ak, rng.normal(size=(nk, 2)), rng.normal(size=(2, nk)), 0.1 * rng.normal(size=(2, 2)),
                   *(() if dt is None else (dt,)))
    mine, theirs = lft(P, K, 2, 2), P.lft(K, nu=2, ny=2)
    s = 1j * np.logspace(-2, 2, 9) if dt is None else np.exp(1j * np.linspace(0.01, 3.1, 9))
    for z in s:
        np.testing.assert_allclose(mine(z), theirs(z), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(np.asarray(mine.A))),
                               np.sort_complex(np.linalg.eigvals(np.asarray(theirs.A))), rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("name", ["HE1", "REA1", "REA2", "DIS2"])
def test_static_feedback_on_hard_plants_returns_a_stabilizing_controller(name):
    """Order 0 on HE1, REA1, REA2 drove the gains to 4e7–6e8 and python-control's rank test in the
    final LFT raised a raw ValueError; on DIS2 the first phase stalled at Re s = +1.26 (random
    static gains stabilize it). Now each returns a controller, checked here: A + B2·K·C2 (D22 = 0)
    stable, and its norm recomputed by SLICOT on the loop assembled here."""
    p = load_compleib(name)
    r = hinfstruct(p.system, 0, p.ny, p.nu, options=StructuredOptions(starts=2))
    A, B, C, D = (np.asarray(M, float) for M in (p.system.A, p.system.B, p.system.C, p.system.D))
    K = np.asarray(r.controller.D, float)
    nw, nz = B.shape[1] - p.nu, C.shape[0] - p.ny
    Acl = A + B[:, nw:] @ K @ C[nz:]
    assert np.linalg.eigvals(Acl).real.max() < 0
    cl = control.ss(Acl, B[:, :nw] + B[:, nw:] @ K @ D[nz:, :nw], C[:nz] + D[:nz, nw:] @ K @ C[nz:],
                    D[:nz, :nw] + D[:nz, nw:] @ K @ D[nz:, :nw])
    assert float(control.linfnorm(cl, tol=1e-10)[0]) == pytest.approx(r.gamma, rel=1e-6)
    assert len(r.start_parameters) == 2 and any(x is not None for x in r.start_parameters)


def test_static_dlr2_reaches_the_published_optimum_by_the_polish_on_the_exact_norm():
    """COMPleib's DLR2 at order 0 (40 states, 4 gains): MATLAB's hinfstruct and HIFOO publish
    γ ≈ 4,010. The SQP on sampled frequencies stops at 8,178 from the default start (several peaks
    tie there); its Nelder–Mead polish on SLICOT's exact norm reaches the published value. The
    γ is recomputed here on the loop assembled here; a bad polish setting is refused by name."""
    p = load_compleib("DLR2")
    said = []
    r = hinfstruct(p.system, 0, p.ny, p.nu, options=StructuredOptions(starts=1, progress=said.append))
    sqp = [float(m.split("->")[0].split()[-1]) for m in said if "polished" in m]
    assert len(sqp) == 1 and sqp[0] > 1.5 * 4010                 # where the SQP alone ends
    assert r.gamma <= 4010
    assert _norm_on(p.system, r.controller, p.ny, p.nu) == pytest.approx(r.gamma, rel=1e-6)
    for bad in (-1, 1.5, True):
        with pytest.raises(SynthesisError, match="polish_max_params"):
            StructuredOptions(polish_max_params=bad)


def test_caps_stop_the_search_and_keep_what_it_found():
    """An evaluation cap or a time cap ends the search: the best controller so far is verified and
    returned (or a SynthesisError carries it); the starts say which cap stopped them; bad caps are
    refused naming the option."""
    p = load_compleib("AC4")
    for options, words in ((StructuredOptions(starts=3, max_evaluations=40), "the evaluation cap (40)"),
                           (StructuredOptions(starts=3, time_limit_s=0.2), "the time cap (0.2 s)")):
        try:
            r = hinfstruct(p.system, 1, p.ny, p.nu, options=options)
            log, got = r.starts, r
        except SynthesisError as exc:
            log, got = (exc.best or {}).get("starts", []), exc
        assert any(words in str(e.get("outcome")) for e in log), log
        assert any("not run" in str(e.get("outcome")) for e in log) or len(log) == 3
        if isinstance(got, SynthesisError):
            assert "cap" in str(got)
        else:
            assert _norm_on(p.system, got.controller, p.ny, p.nu) == pytest.approx(got.gamma, rel=1e-6)
            assert options.max_evaluations is None or got.evaluations <= options.max_evaluations + 1
    for bad, field in (({"time_limit_s": 0.0}, "time_limit_s"), ({"max_evaluations": 0}, "max_evaluations"),
                       ({"starts": 0}, "starts"), ({"time_limit_s": math.inf}, "time_limit_s")):
        with pytest.raises(SynthesisError, match=field):
            StructuredOptions(**bad)


def test_a_failed_search_carries_the_best_stabilizing_controller():
    """Bounds no controller meets: the error says so and carries the best stabilizing controller
    the search found (its matrices and objective), checked stable here."""
    p = load_compleib("AC4")
    with pytest.raises(SynthesisError) as exc:
        hinfstruct(p.system, 0, p.ny, p.nu, gamma_max=0.5 * p.hinf_opt, options=StructuredOptions(starts=1))
    best = exc.value.best
    assert best is not None and best["objective"] > 0.5 * p.hinf_opt
    Ak, Bk, Ck, Dk = best["matrices"]
    A, B, C = (np.asarray(M, float) for M in (p.system.A, p.system.B, p.system.C))
    assert np.linalg.eigvals(A + B[:, -p.nu:] @ np.atleast_2d(Dk) @ C[-p.ny:]).real.max() < 0


def test_progress_is_reported_within_rounds():
    p = load_compleib("HE1")
    lines = []
    hinfstruct(p.system, 0, p.ny, p.nu, options=StructuredOptions(starts=1, progress=lines.append))
    assert any("SQP iteration" in line and "evaluations" in line for line in lines), lines
    assert any(line.startswith("start 1, round 1") for line in lines)


def test_parallel_starts_give_the_sequential_search_start_for_start():
    """workers = 2: every start in its own forked process; the result is the one-after-the-other
    search's, to the bit: the best γ, each start's outcome and kept controller, the counts."""
    p = load_compleib("AC15")
    one = hinfstruct(p.system, 0, p.ny, p.nu, options=StructuredOptions(starts=2))
    two = hinfstruct(p.system, 0, p.ny, p.nu, options=StructuredOptions(starts=2, workers=2))
    assert two.gamma == one.gamma and np.array_equal(two.parameters, one.parameters)
    assert two.starts == one.starts and two.evaluations == one.evaluations and two.iterations == one.iterations
    assert all(np.array_equal(a, b) for a, b in zip(one.start_parameters, two.start_parameters))
    with pytest.raises(SynthesisError, match="workers = 0"):
        StructuredOptions(workers=0)


def test_plant_scaled_starts_use_the_plants_own_gain_size():
    """start_scale="plant": the random starts of an integer-order structure are spread at 0.1 ×
    ‖A‖/(‖B2‖·‖C2‖), computed here from the plant; None leaves today's unit scale."""
    from flexsim.synthesis.structured import _plant_scale

    p = load_compleib("AC15")
    A, B, C = (np.asarray(M, float) for M in (p.system.A, p.system.B, p.system.C))
    expected = 0.1 * np.linalg.norm(A, 2) / (np.linalg.norm(B[:, -p.nu:], 2) * np.linalg.norm(C[-p.ny:], 2))
    assert _plant_scale(p.system, p.ny, p.nu) == pytest.approx(expected, rel=1e-12)
    r = hinfstruct(p.system, 0, p.ny, p.nu, options=StructuredOptions(starts=1, start_scale="plant"))
    assert r.gamma >= 15.17 * (1 - 1e-3)                                    # never below the published optimum
    with pytest.raises(SynthesisError, match="start_scale"):
        StructuredOptions(start_scale=-1.0)
