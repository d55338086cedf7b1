"""Fixed-structure H∞ / H2 / mixed synthesis over a set of plants (MATLAB's ``hinfstruct`` /
``systune`` problem), verified like the LMI designs.

Problem. Plants P_1 … P_N share one signal layout (outputs [z∞; z2; y], inputs [w; u], as
:func:`flexsim.synthesis.h2hinfsyn` takes them), all continuous or all discrete with one sample
time. A controller of a given structure, u = K(x) y, is sought that

- minimizes the worst case over the set of ‖T_{w→z∞}‖∞ (``nz2 = 0``), of ‖T_{w→z2}‖₂
  (no z∞), or of a·γ² + b·ν² (both; or one of them under a bound on the other: the paper's
  trade-off, as in :func:`~flexsim.synthesis.h2hinfsyn`),
- subject to hard constraints on the closed-loop poles of every plant (decay rate, minimum
  damping ratio in a frequency band, maximum frequency; for discrete plants on s = ln z / T) and,
  optionally, a bound on the controller's own gain per control channel over frequency.

Method (Apkarian & Noll, "Nonsmooth H∞ synthesis", IEEE TAC 51(1), 2006, in its
frequency-sampling form). The worst case over plants and frequencies is a finite max once the
frequencies are fixed: ``t ≥ σ̄(T_i(jω_k))`` for every plant i and active frequency ω_k is an
epigraph the SQP solver (SLSQP) handles as smooth constraints. The active set per plant is the
local maxima of σ̄ on a dense grid plus the exact peak frequency of each round, computed by
SLICOT's ab13dd (``control.linfnorm``); rounds repeat until the exact worst-case norm is within
``tol`` of the sampled one. Several seeded starts; a first phase drives an unstable start into
the pole region. The result is never trusted: every plant's closed loop is rebuilt with
python-control, its poles recomputed, its H∞ norm recomputed by SLICOT and its H2 norm from the
Gramian, and a controller that fails any check raises :class:`~flexsim.errors.SynthesisError`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import control
import numpy as np
import scipy.linalg
import scipy.optimize

from flexsim.errors import SynthesisError
from flexsim.synthesis.lmi import PoleRegion
from flexsim.synthesis.structured_types import DampingBand, StructuredOptions, StructuredResult
from flexsim.synthesis.structures import Structure, as_structure

__all__ = ["hinfstruct", "StructuredOptions", "StructuredResult", "DampingBand", "closed_loop_poles"]


from flexsim.synthesis._structured_plant import _Plant, _finite
from flexsim.synthesis._structured_search import (OutOfBudget, _Problem, _backtrack, _bounds_ok, _polish, _solve_round,  # noqa: F401
                                 _stabilize, _worst)


def hinfstruct(plants, structure, nmeas, ncon, *, nz2=0, gamma_max=None, nu_max=None, weights=None,
               region=None, controller_gain_max=None, controller_gain_inputs=None, start=None, lmi_start="auto",
               constraint_only=None, options: StructuredOptions | None = None) -> StructuredResult:
    """Fixed-structure controller minimizing the worst case over ``plants`` (see the module notes).

    Parameters
    ----------
    plants : control.StateSpace or list of them
        Generalized plants with outputs [z∞; z2; y] and inputs [w; u]; the same layout, all
        continuous or all discrete with one sample time.
    structure : int or Structure
        An integer n: a full n-state controller. Or a :class:`~flexsim.synthesis.Pid`,
        :class:`~flexsim.synthesis.UserStructure`, :class:`~flexsim.design.collocated.CollocatedStructure`.
    nmeas, ncon : int
        Measurements (the last outputs) and controls (the last inputs).
    nz2 : int
        Outputs before y that are H2 channels (the others are z∞).
    gamma_max, nu_max : float, optional
        Bound the worst-case H∞ (H2) norm and minimize the other.
    weights : (a, b), optional
        With both channels and no bound: minimize a·γ² + b·ν² (default (1, 1)).
    region : DampingBand or PoleRegion, or a list of them (one per plant), optional
        Hard pole constraints on every plant's closed loop.
    controller_gain_max : float, optional
        Bound on the controller's gain per control channel (the 2-norm of its row of K(jω), over
        the plants' frequency grid up to the Nyquist frequency for discrete plants).
    controller_gain_inputs : list of int, optional
        The measurements that gain counts (default all).
    start : array_like or control.StateSpace, optional
        The first start: parameters, or a controller the structure can represent.
    lmi_start : bool or "auto"
        Full-order structures on one continuous plant: start from the optimum. ``"auto"``
        (default), where it applies (a full-order structure, one continuous plant, H∞ or H2 alone,
        no pole region or gain bound): for H∞ the γ-iteration on the Riccati equations
        (:func:`~flexsim.synthesis.riccati.hinfsyn_riccati`: within 3e-5 of the optimum in under
        0.4 s on COMPleib's regular plants up to 40 states), with its lower bound on the optimum —
        a start within ``options.tol`` of it is returned without a search, as no search can gain
        more —, else (H2, or where it does not verify) the LMI optimum
        (:func:`~flexsim.synthesis.hinfsyn_lmi` / ``h2syn_lmi``, within 0.15 %); True: always the
        LMI, refused where it does not apply.
    constraint_only : sequence of bool, optional
        One per plant: True holds that plant's closed loop to its pole region (and stability) but
        leaves it out of the worst case minimized and reported (``gamma``, ``nu``); its own norms
        are still in ``gammas`` / ``nus``. For off-nominal plants that must stay stable, whose
        norms would otherwise steer the whole design.
    options : StructuredOptions, optional

    Returns
    -------
    StructuredResult

    Raises
    ------
    SynthesisError
        If no start reaches a controller that meets the pole constraints on every plant, or the
        verification of the best one fails.

    Examples
    --------
    >>> import control
    >>> from flexsim.synthesis import Pid, StructuredOptions, hinfstruct
    >>> G = control.ss([[0.0, 1.0], [0.0, -1.0]], [[0.0], [1.0]], [[1.0, 0.0]], 0)   # 1/(s(s+1))
    >>> # generalized plant: w = (reference r, input disturbance d), z = (e, 0.1 u), y = e
    >>> P = control.ss(G.A, [[0, 0, 0], [0, 1, 1]], [[-1, 0], [0, 0], [-1, 0]],
    ...                [[1, 0, 0], [0, 0, 0.1], [1, 0, 0]])
    >>> r = hinfstruct(P, Pid(1, 1, integral=False), 1, 1, options=StructuredOptions(starts=1))
    >>> r.gamma >= 1.0 - 1e-9        # |S| → 1 at high frequency: no controller does better
    True
    """
    t0 = time.perf_counter()
    options = options or StructuredOptions()
    plants = [plants] if isinstance(plants, control.StateSpace) else list(plants)
    nz_inf, mode, discrete = _problem_shape(plants, structure, nmeas, ncon, nz2, gamma_max, nu_max)
    weights = tuple(weights) if weights is not None else (1.0, 1.0)
    if options.start_scale is not None and isinstance(structure, (int, np.integer)) and not isinstance(structure, bool):
        from flexsim.synthesis.structures import FullOrder

        structure = FullOrder(int(structure), nmeas, ncon, discrete=discrete,
                              scale=_plant_scale(plants[0], nmeas, ncon) if options.start_scale == "plant"
                              else float(options.start_scale))
    structure = as_structure(structure, nmeas, ncon, discrete=discrete)
    if isinstance(region, (list, tuple)):
        if len(region) != len(plants):
            raise SynthesisError(f"hinfstruct: {len(region)} pole regions for {len(plants)} plants; give one region, "
                                 f"or one per plant")
        band = [DampingBand.from_region(r) for r in region]
    else:
        band = DampingBand.from_region(region)
    if constraint_only is not None:
        constraint_only = [bool(c) for c in constraint_only]
        if len(constraint_only) != len(plants) or all(constraint_only):
            raise SynthesisError(f"hinfstruct: constraint_only has {len(constraint_only)} entries for {len(plants)} "
                                 f"plants and must leave at least one plant in the objective")
    prob = _Problem(plants, structure, nmeas, ncon, nz_inf, nz2, band, controller_gain_max, options,
                    controller_gain_inputs, constraint_only)
    prob.polish = (0 < structure.nparams <= options.polish_max_params and region is None
                   and controller_gain_max is None)

    firsts = []
    certified = {}            # start index → the optimum's lower bound that came with it (Riccati)
    if start is not None:
        x = structure.from_controller(start) if isinstance(start, control.StateSpace) else np.asarray(start, float)
        if x is None:
            raise SynthesisError(f"start controller: structure {structure.name!r} cannot represent it")
        firsts.append(x)
    if lmi_start == "auto":
        from flexsim.synthesis.structures import FullOrder

        if (isinstance(structure, FullOrder) and len(plants) == 1 and plants[0].isctime()
                and structure.order == plants[0].nstates and mode in ("hinf", "h2") and region is None
                and controller_gain_max is None and gamma_max is None and nu_max is None):
            riccati = _riccati_start(plants, structure, nmeas, ncon, mode, options)
            if riccati is not None:
                firsts.append(riccati[0])
                certified[len(firsts) - 1] = riccati[1]
            else:
                try:
                    firsts.append(_lmi_start(plants, structure, nmeas, ncon, nz2, mode))
                except (SynthesisError, ValueError, np.linalg.LinAlgError) as exc:     # the search starts as it would
                    if options.progress:
                        options.progress(f"no LMI start ({exc})")
    elif lmi_start:
        firsts.append(_lmi_start(plants, structure, nmeas, ncon, nz2, mode))
    prob.certified = certified
    rng = np.random.default_rng(options.seed)
    starts = firsts + [structure.initial(None)] + [structure.initial(rng) for _ in range(max(options.starts - 1, 0))]
    starts = starts[:max(options.starts, len(firsts))]

    if options.time_limit_s is not None:
        prob.deadline = t0 + options.time_limit_s
    best, log, counts = None, [], [0, 0]          # counts: SQP iterations, frequency rounds
    stabilizing, ended = [], []                  # per start: (x, objective) meeting the pole constraints, or None
    args = (mode, gamma_max, nu_max, weights)
    if options.workers > 1 and len(starts) > 1:
        outcomes = _parallel_starts(prob, starts, args, options.workers)
    else:
        outcomes = None
    for k, x0 in enumerate(starts):
        if outcomes is None and ended:        # one after the other: a cap reached stops the rest
            log.append({"start": k, "outcome": f"not run: {ended[0]} was reached"})
            stabilizing.append(None)
            continue
        if outcomes is None:
            found, entries, (iters, rounds), last, stopped, _ = _run_start(prob, k, x0, args)
        else:                                 # a forked start: its evaluations were counted there
            found, entries, (iters, rounds), last, stopped, evaluated = outcomes[k]
            prob.evaluations += evaluated
        log.extend(entries)
        counts[0] += iters
        counts[1] += rounds
        stabilizing.append(last)
        if stopped and outcomes is None:
            ended.append(stopped)
        if found is not None and (best is None or found[1] < best[1]):
            best = found[:2]
    kept = [s[0] if s is not None else None for s in stabilizing]
    if best is None:
        stable = [s for s in stabilizing if s is not None]
        near = min(stable, key=lambda s: s[1]) if stable else None
        raise SynthesisError(f"hinfstruct: no start reached a controller meeting the constraints on all "
                             f"{len(plants)} plants{' within the bounds' if near is not None else ''} "
                             f"({'; '.join(str(e) for e in log)})", best=_best_found(prob, near, log))
    try:
        return _verified(prob, plants, best[0], mode, nmeas, ncon, nz_inf, nz2, gamma_max, nu_max, counts[0],
                         counts[1], log, t0, kept)
    except SynthesisError as exc:
        raise SynthesisError(str(exc), best=_best_found(prob, best, log)) from None
    except (np.linalg.LinAlgError, ValueError, ArithmeticError) as exc:     # numerics of the final check
        raise SynthesisError(f"hinfstruct: verification failed numerically ({type(exc).__name__}: {exc}); the best "
                             f"controller found is in this error's best", best=_best_found(prob, best, log)) from None


def _plant_scale(P, nmeas, ncon):
    """0.1 × ‖A‖ / (‖B2‖·‖C2‖): a controller gain of the plant's own size."""
    A, B, C = (np.asarray(M, float) for M in (P.A, P.B, P.C))
    b2, c2 = np.linalg.norm(B[:, -ncon:], 2), np.linalg.norm(C[-nmeas:], 2)
    a = np.linalg.norm(A, 2)
    return 0.1 * a / (b2 * c2) if a > 0 and b2 > 0 and c2 > 0 else 1.0


def _run_start(prob, k, x0, args):
    """One start, its outcome kept whatever happens: (found or None, its log entries, (SQP
    iterations, rounds), the last point meeting the constraints (x, objective) or None, the cap
    that stopped it or None, the closed-loop evaluations it made)."""
    mode, gamma_max, nu_max, weights = args
    log, counts, held, stopped, evaluated = [], [0, 0], [], None, prob.evaluations
    try:
        found = _one_start(prob, k, np.asarray(x0, float), mode, gamma_max, nu_max, weights, log, counts, held)
    except OutOfBudget as exc:
        stopped = str(exc)
        found = held[-1] if held and _bounds_ok(*held[-1][2:], gamma_max, nu_max) else None
        log.append({"start": k, "outcome": f"stopped: {exc} was reached",
                    "objective": _finite(held[-1][1]) if held else None})
    except (np.linalg.LinAlgError, ValueError, ArithmeticError, SynthesisError) as exc:
        log.append({"start": k, "outcome": f"failed: {type(exc).__name__}: {exc}"})
        found = None
    return found, log, tuple(counts), (held[-1][:2] if held else None), stopped, prob.evaluations - evaluated


#: The problem a forked worker runs its starts on (set in the parent just before the fork).
_SHARED = {}


def _forked_start(k, x0):
    prob, args = _SHARED["prob"], _SHARED["args"]
    prob.evaluations = 0
    return _run_start(prob, k, x0, args)


def _parallel_starts(prob, starts, args, workers):
    """Every start in its own forked process, ``workers`` at a time; the outcomes in start order."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    _SHARED.update(prob=prob, args=args)
    try:
        context = multiprocessing.get_context("fork")
        with ProcessPoolExecutor(max_workers=min(workers, len(starts)), mp_context=context) as pool:
            futures = [pool.submit(_forked_start, k, np.asarray(x0, float)) for k, x0 in enumerate(starts)]
            return [f.result() for f in futures]
    finally:
        _SHARED.clear()


def _best_found(prob, found, log):
    """What a failed search keeps: the best controller that met the pole constraints (its
    parameters, state-space matrices and the worst-case objective the search computed), or None."""
    if found is None:
        return None
    x, obj = found
    return {"parameters": np.asarray(x, float), "matrices": prob.controller(x), "objective": _finite(obj),
            "structure": prob.structure.describe(x), "starts": log}


def _problem_shape(plants, structure, nmeas, ncon, nz2, gamma_max, nu_max):
    """(z∞ outputs, mode "hinf" | "h2" | "mixed", discrete?) of a model set, or a SynthesisError
    saying what does not fit."""
    if not plants:
        raise SynthesisError("hinfstruct: no plants given")
    dts = {None if P.isctime() else float(P.dt) for P in plants}
    if len(dts) != 1 and (None in dts or (isinstance(structure, Structure) and structure.discrete)):
        raise SynthesisError(f"hinfstruct: the plants mix sample times {sorted(map(str, dts))}; a continuous "
                             f"structure may be tuned on discrete plants of several sample times (Tustin at each), "
                             f"but not on continuous and discrete plants at once, and a discrete one needs one dt")
    shapes = {(P.ninputs, P.noutputs) for P in plants}
    if len(shapes) != 1:
        raise SynthesisError(f"hinfstruct: the plants have different signal layouts {sorted(shapes)}")
    nin, nout = shapes.pop()
    nz = nout - nmeas
    if not (0 < nmeas < nout and 0 < ncon < nin and 0 <= nz2 <= nz):
        raise SynthesisError(f"hinfstruct: nmeas = {nmeas}, ncon = {ncon}, nz2 = {nz2} do not fit plants with "
                             f"{nin} inputs and {nout} outputs")
    nz_inf = nz - nz2
    if nz_inf == 0 and nz2 == 0:
        raise SynthesisError("hinfstruct: no performance output (z) to minimize")
    mode = "hinf" if nz2 == 0 else ("h2" if nz_inf == 0 else "mixed")
    if mode == "mixed":
        if gamma_max is not None and nu_max is not None:
            raise SynthesisError("hinfstruct: bound gamma_max or nu_max, not both (the other is minimized)")
        if gamma_max is not None:
            mode = "h2"
        elif nu_max is not None:
            mode = "hinf"
    return nz_inf, mode, None not in dts


def _one_start(prob, k, x0, mode, gamma_max, nu_max, weights, log, counts, held):
    """One start: reach the pole region (phase 1), then frequency-refinement rounds of SQP on the
    worst case. Returns (x, objective, γ, ν) if it ends within the bounds, else None; ``log`` gets
    its outcome, ``counts`` its iterations and rounds, and ``held`` every accepted point
    (x, objective, γ, ν), so a search stopped by a cap keeps the last."""
    # the start itself is evaluated whatever the caps (a start that meets the constraints is kept
    # even if a slow LMI start used the whole time cap): the caps stop the search from there
    deadline, prob.deadline = prob.deadline, math.inf
    try:
        start_ok = prob.constraint_values(x0).min() >= 1e-9
        start_worst = _worst(prob, x0, mode, weights) if start_ok else None
    finally:
        prob.deadline = deadline
    if start_ok and math.isfinite(start_worst[0]):
        held.append((x0, *start_worst[:3]))
        lower = prob.certified.get(k)
        if lower is not None and start_worst[0] <= lower * (1 + prob.options.tol):
            # the start is within tol of the optimum's lower bound: no search can gain more
            log.append({"start": k, "outcome": "ok", "objective": _finite(start_worst[0]),
                        "gamma": _finite(start_worst[1]), "nu": _finite(start_worst[2]),
                        "note": f"the Riccati start is within tol = {prob.options.tol:g} of the optimum's "
                                f"lower bound {lower:.8g}: not searched further"})
            return (x0, *start_worst[:3])
    x, it = (x0, 0) if start_ok else _stabilize(prob, x0)
    counts[0] += it
    if prob.constraint_values(x).min() < -1e-6:
        log.append({"start": k, "outcome": "pole constraints not met",
                    "worst_violation": float(-prob.constraint_values(x).min())})
        return None
    prob.active = [np.zeros(0) for _ in prob.plants]
    prob._cache = (None, None)
    if start_ok:                                  # x is the start: its exact norms are known (SLICOT per plant)
        obj, g, nu, exact = start_worst
    else:
        obj, g, nu, exact = _worst(prob, x, mode, weights)
        if math.isfinite(obj):
            held.append((x, obj, g, nu))
    misses = 0
    for r in range(prob.options.rounds):
        counts[1] += 1
        prob.refresh_active(x, [e[1] for e in exact])
        x_new, it = _solve_round(prob, x, mode, gamma_max, nu_max, weights, label=f"start {k + 1}, round {r + 1}: ")
        counts[0] += it
        x_new, obj_new, g_new, nu_new, exact_new = _backtrack(prob, x, obj, x_new, mode, weights)
        if prob.options.progress:
            prob.options.progress(f"start {k + 1}, round {r + 1}: worst-case {mode} objective {obj_new:.6g}")
        # an SQP step may cut a pole constraint's corner: only a step that keeps every
        # pole where the constraints put it counts (else verification refuses the result)
        improved = (obj_new < obj and _bounds_ok(g_new, nu_new, gamma_max, nu_max)
                    and prob.constraint_values(x_new).min() >= -1e-6)
        if not improved:
            # the step's own peaks join the active sets; two misses in a row end the start
            prob.refresh_active(x_new, [e[1] for e in exact_new])
            misses += 1
            if misses >= 2:
                break
            continue
        misses = 0
        gain = (obj - obj_new) / max(abs(obj), 1e-300)
        x, obj, g, nu, exact = x_new, obj_new, g_new, nu_new, exact_new
        held.append((x, obj, g, nu))
        if gain < prob.options.tol:
            break
    if prob.polish and math.isfinite(obj):
        sqp = obj
        x, obj, g, nu = _polish(prob, x, obj, g, nu, mode, gamma_max, nu_max, weights)
        if obj < sqp:
            held.append((x, obj, g, nu))
            if prob.options.progress:
                prob.options.progress(f"start {k + 1}, polished (Nelder–Mead on the exact norms): {mode} objective "
                                      f"{sqp:.6g} -> {obj:.6g}")
    log.append({"start": k, "outcome": "ok", "objective": _finite(obj), "gamma": _finite(g), "nu": _finite(nu)})
    return (x, obj, g, nu) if _bounds_ok(g, nu, gamma_max, nu_max) else None


def _riccati_start(plants, structure, nmeas, ncon, mode, options):
    """(parameters, lower bound on the optimum) of the full-order H∞ controller by γ-iteration
    (:func:`~flexsim.synthesis.riccati.hinfsyn_riccati`), or None where it does not apply (not H∞
    alone, D22 ≠ 0) or does not verify."""
    from flexsim.synthesis.riccati import hinfsyn_riccati

    if mode != "hinf":
        return None
    try:
        r = hinfsyn_riccati(plants[0], nmeas, ncon)
    except (SynthesisError, ValueError, np.linalg.LinAlgError, ArithmeticError) as exc:
        if options.progress:
            options.progress(f"no Riccati start ({exc}); the LMI's instead")
        return None
    if options.progress:
        options.progress(f"Riccati start: γ {r.gamma:.8g} (the optimum ≥ {r.gamma_lower:.8g}), {r.solves} solves, "
                         f"{r.time_s:.2g} s")
    K = r.controller
    return structure.pack(K.A, K.B, K.C, K.D), r.gamma_lower


def _lmi_start(plants, structure, nmeas, ncon, nz2, mode):
    from flexsim.synthesis.lmi import h2syn_lmi, hinfsyn_lmi
    from flexsim.synthesis.structures import FullOrder

    if not isinstance(structure, FullOrder) or len(plants) != 1 or not plants[0].isctime() or \
            structure.order != plants[0].nstates:
        raise SynthesisError("lmi_start: needs a full-order structure (order = plant states) on one continuous plant")
    fn = h2syn_lmi if mode == "h2" else hinfsyn_lmi
    r = fn(plants[0], nmeas, ncon)
    return structure.pack(r.controller.A, r.controller.B, r.controller.C, r.controller.D)


def closed_loop_poles(P, K, nmeas, ncon):
    """Continuous-equivalent closed-loop poles of P with u = K y (s = ln z / T when discrete)."""
    p = _Plant(P, nmeas, ncon, P.noutputs - nmeas, 0, 4)
    Kd = tuple(np.atleast_2d(np.asarray(M, float)) for M in (K.A, K.B, K.C, K.D))
    return p.poles_s(p.loop(Kd)[0])


def lft(P, K, nmeas, ncon):
    """The closed loop of plant P (outputs [z; y], inputs [w; u]) with u = K y, assembled
    explicitly. With D22 = 0 (every COMPleib plant, every generalized plant flexsim builds) the
    loop is well posed at any controller gain, and no rank test is made: python-control's
    ``lft`` tests I − D22·Dk numerically and refuses loops whose static gains reach 1e7–1e8
    (COMPleib's HE1, REA1, REA2 at order 0), though nothing there is singular. With D22 ≠ 0,
    I − D22·Dk is solved, and refused when singular to working precision."""
    A, B, C, D = (np.asarray(M, float) for M in (P.A, P.B, P.C, P.D))
    nk = K.nstates
    Ak, Bk, Ck, Dk = (np.asarray(M, float).reshape(shape) for M, shape in
                      ((K.A, (nk, nk)), (K.B, (nk, nmeas)), (K.C, (ncon, nk)), (K.D, (ncon, nmeas))))
    nw, nz = B.shape[1] - ncon, C.shape[0] - nmeas
    B1, B2, C1, C2 = B[:, :nw], B[:, nw:], C[:nz], C[nz:]
    D11, D12, D21, D22 = D[:nz, :nw], D[:nz, nw:], D[nz:, :nw], D[nz:, nw:]
    Cy, Dyw, Cyk = C2, D21, np.zeros((nmeas, nk))           # y = Cy x + Dyw w + Cyk xk
    if np.any(D22):
        M = np.eye(nmeas) - D22 @ Dk
        if np.linalg.cond(M) > 1e12:
            raise SynthesisError(f"the loop is not well posed: I − D22·Dk is singular (condition "
                                 f"{np.linalg.cond(M):.3g})")
        Mi = np.linalg.inv(M)
        Cy, Dyw, Cyk = Mi @ C2, Mi @ D21, Mi @ D22 @ Ck
    Cu = np.hstack([Dk @ Cy, Ck + Dk @ Cyk])                # u = Cu [x; xk] + Du w
    Du = Dk @ Dyw
    Acl = np.vstack([np.hstack([A, np.zeros((A.shape[0], nk))]) + B2 @ Cu, np.hstack([Bk @ Cy, Ak + Bk @ Cyk])])
    Bcl = np.vstack([B1 + B2 @ Du, Bk @ Dyw])
    Ccl = np.hstack([C1, np.zeros((nz, nk))]) + D12 @ Cu
    Dcl = D11 + D12 @ Du
    return control.ss(Acl, Bcl, Ccl, Dcl, *(() if P.isctime() else (P.dt,)))


def _verified(prob, plants, x, mode, nmeas, ncon, nz_inf, nz2, gamma_max, nu_max, iterations, rounds, log, t0,
              kept=()):
    """Rebuild every closed loop (:func:`lft`) and recompute what the result claims."""
    from flexsim.synthesis.verify import h2_norm

    Ak, Bk, Ck, Dk = prob.controller(x)
    dt = prob.dt
    names_y = plants[0].output_labels[-nmeas:]
    names_u = plants[0].input_labels[-ncon:]
    K = control.ss(Ak, Bk, Ck, Dk, *(() if dt is None else (dt,)), inputs=names_y, outputs=names_u,
                   name="K_struct")
    Kc = None
    if dt is not None and not prob.structure.discrete:
        Kc = control.ss(*prob.structure.matrices(x), inputs=names_y, outputs=names_u, name="K_struct_c")
    gammas, nus, max_re, min_z, peaks = [], [], [], [], []
    for i, P in enumerate(plants):
        band = prob.region_of(i)
        dt = None if P.isctime() else float(P.dt)
        Ki = K if dt == prob.dt else control.ss(*prob.controller(x, dt), dt, inputs=names_y, outputs=names_u)
        cl = lft(P, Ki, nmeas, ncon)
        ev = np.linalg.eigvals(np.asarray(cl.A)) if cl.nstates else np.zeros(0)
        s = ev if dt is None else np.log(ev.astype(complex)) / dt
        mre = float(s.real.max()) if s.size else -math.inf
        # stable with the search's own margin (half of it): a pole on the axis to working precision
        # (a controller integrator over a plant zero at s = 0) is not stable, whatever the sign of
        # its round-off
        if not (np.all(np.isfinite(s)) and mre < -0.5 * prob.options.stability_margin):
            raise SynthesisError(f"hinfstruct: verification: the closed loop on plant {i} is not stable (largest "
                                 f"pole real part {mre:.3e} 1/s, not below -{0.5 * prob.options.stability_margin:g}); "
                                 f"the controller was not returned")
        if mre > -band.min_decay_rate * (1 - 1e-3):
            raise SynthesisError(f"hinfstruct: verification: plant {i} has a pole at Re s = {mre:.4g} 1/s, the "
                                 f"constraint asks <= {-band.min_decay_rate:g}; the controller was not returned")
        mag = np.abs(s)
        sel = (s.imag > 1e-9) & (mag >= band.band_rad_s[0]) & (mag <= band.band_rad_s[1])
        zmin = float((-s.real[sel] / mag[sel]).min()) if sel.any() else math.nan
        if band.min_damping_ratio > 0 and math.isfinite(zmin) and zmin < band.min_damping_ratio * (1 - 1e-3):
            raise SynthesisError(f"hinfstruct: verification: plant {i} has a pole with damping {zmin:.4g} in the "
                                 f"band, below the constraint {band.min_damping_ratio:g}")
        max_re.append(mre)
        min_z.append(zmin)
        if nz_inf:
            g, w = control.linfnorm(cl[:nz_inf, :], tol=1e-10)
            gammas.append(float(g))
            peaks.append(float(w))
        if nz2:
            sub = cl[nz_inf:nz_inf + nz2, :]
            if dt is None:
                nus.append(h2_norm(sub))
            else:
                A_, B_, C_, D_ = (np.asarray(M, float) for M in (sub.A, sub.B, sub.C, sub.D))
                W = scipy.linalg.solve_discrete_lyapunov(A_, B_ @ B_.T)
                nus.append(math.sqrt(max(float(np.trace(C_ @ W @ C_.T) + np.sum(D_ * D_)), 0.0)))
    counted = [i for i in range(len(plants)) if prob.in_objective[i]]
    gamma = max(gammas[i] for i in counted) if gammas else None
    nu = max(nus[i] for i in counted) if nus else None
    if not _bounds_ok(gamma, nu, gamma_max, nu_max):
        raise SynthesisError(f"hinfstruct: verification: worst-case norms (γ {gamma}, ν {nu}) exceed the bounds "
                             f"(γ ≤ {gamma_max}, ν ≤ {nu_max})")
    if prob.gain_max is not None:
        gain = prob.evaluate(x)["gain"]
        if gain.max() > prob.gain_max * (1 + 1e-3):
            raise SynthesisError(f"hinfstruct: verification: controller gain {gain.max():.4g} above the bound "
                                 f"{prob.gain_max:g}")
    return StructuredResult(K, Kc, np.asarray(x, float), prob.structure, gamma, nu, gammas, nus, max_re, min_z,
                            peaks, mode, iterations, rounds, log, time.perf_counter() - t0,
                            [None if k is None else np.asarray(k, float) for k in kept], prob.evaluations)
