"""Output-feedback H∞, H2 and mixed H2/H∞ synthesis by LMI optimization (cvxpy + Clarabel).

The LMIs are those of Scherer, Gahinet & Chilali (1997), "Multiobjective output-feedback control
via LMI optimization", IEEE TAC 42(7): the change of variables (X, Y, Â, B̂, Ĉ, D̂) makes the
closed-loop conditions linear, with one common Lyapunov pair for every objective (the paper's
Eq. 16–19) and for the pole-region constraints. The controller is reconstructed from an SVD of
I − XY.

Entry points, with python-control's and MATLAB's signatures: :func:`hinfsyn_lmi`,
:func:`h2syn_lmi`, :func:`h2hinfsyn`. Each verifies its controller (:mod:`.verify`) before
returning it, and raises :class:`~flexsim.errors.SynthesisError` otherwise.

Numerics that decide speed and accuracy here (measured on the arm: about 4× faster than the
plain formulation, and within 0.01 % of SLICOT on regular plants):

- the LMIs are in the paper's γ² form (Eq. 16 with −I on the w block), so Eq. 17 is a principal
  submatrix of Eq. 16 and is dropped in mixed problems;
- Â enters only as Z = Â + (A + B2 D̂ C2)ᵀ in one off-diagonal block; wherever a single LMI holds
  it (all but pole-region problems) it is eliminated by the projection lemma — two cones of size
  n + nw + nz instead of one of 2n + nw + nz, and n² fewer variables — and recovered in closed
  form from the solution;
- the plant is balanced and time-scaled first (:func:`.plant.condition`), which leaves H∞ norms
  unchanged and scales H2 norms exactly;
- a small trace penalty keeps X and Y bounded; the margin on [[Y, I], [I, X]] (what conditions
  the reconstruction from I − XY) starts at 1e-6 and grows only if the reconstructed controller
  fails verification;
- a solve that stalls near the optimum keeps its iterate ("optimal_inaccurate") for
  verification to judge, and one that fails is retried, fresh, at looser tolerances.
"""

from __future__ import annotations

import time
from typing import NamedTuple

import control
import numpy as np

from flexsim.errors import SynthesisError
from flexsim.synthesis._lmi_problem import (NORM_TOLERANCE, _balancing_transform, _reconstruct, _scale_outputs, _score,
                           _solve_problem, _spread, _transform_states)
from flexsim.synthesis.lmi_types import LmiOptions, PoleRegion, SynthesisResult
from flexsim.synthesis.plant import Partition, condition, partition
from flexsim.synthesis.verify import BOUND_TOLERANCE, verify

__all__ = ["PoleRegion", "SynthesisResult", "hinfsyn_lmi", "h2syn_lmi", "h2hinfsyn", "LmiOptions"]

class _Attempt(NamedTuple):
    """One verified solve: the controller, its verification, the bounds in original units, and
    the solution it came from (for re-solves in other coordinates)."""

    controller: control.StateSpace
    check: object
    gamma_bound: float | None
    nu_bound: float | None
    solution: dict | None


class _Synthesis:
    """One LMI synthesis on plant P: solves at output scalings, penalty refinement, balancing
    re-solves and the stall retries, every solve verified on the original plant."""

    def __init__(self, P, nmeas, ncon, nz_inf, nz2, objective, gamma_max, nu_max, h2_weight, region, options,
                 method):
        self.P, self.nmeas, self.ncon, self.nz_inf, self.nz2 = P, nmeas, ncon, nz_inf, nz2
        self.objective, self.gamma_max, self.nu_max, self.h2_weight = objective, gamma_max, nu_max, h2_weight
        self.options = options or LmiOptions()
        self.region = region or PoleRegion()
        self.method = method
        self.full = partition(P, nmeas, ncon)
        nz = self.full.C1.shape[0]
        if nz_inf + nz2 != nz:
            raise SynthesisError(f"z∞ ({nz_inf}) and z2 ({nz2}) outputs do not add up to the plant's {nz} "
                                 f"performance outputs (outputs must be ordered [z∞; z2; y])")
        self.regularity = _check_plant(self.full)
        self.solves = []

    def attempt(self, cond, scaling, zs, penalty_weight) -> _Attempt:
        """One solve (and reconstruction, verification on the original plant) of the plant whose
        z∞ rows are scaled by zs[0] and z2 rows by zs[1]; bounds returned in original units."""
        s_inf, s_2 = zs
        gmax = None if self.gamma_max is None else self.gamma_max * s_inf
        nmax = None if self.nu_max is None else self.nu_max * s_2
        weight = self.h2_weight * (s_inf / s_2) ** 2
        # The margin on [[Y, I], [I, X]] trades optimality for a well-conditioned reconstruction:
        # start small, and grow it only if the reconstructed controller fails verification.
        margin = self.options.pp_margin
        while True:
            f, gamma, Q, nu2_scale = _solve_problem(cond, scaling, self.nz_inf, self.nz2, self.objective, gmax, nmax,
                                                    weight, self.region, self.options, margin, self.method,
                                                    self.solves, penalty_weight)
            last = self.solves[-1]
            solution = {"X": np.array(f.X.value), "Y": np.array(f.Y.value), "cond": cond, "scaling": scaling,
                        "zs": zs, "penalty_weight": last["penalty_weight"], "objective": last["objective"],
                        "trace_term": last["trace_term"]}
            gamma_bound = float(np.sqrt(max(gamma.value, 0.0))) / s_inf if gamma is not None else None
            nu_bound = float(np.sqrt(max(np.trace(Q.value), 0) / nu2_scale)) / s_2 if Q is not None else None
            try:
                return self._verified(f, cond, scaling, gamma_bound, nu_bound, solution)
            except SynthesisError:
                if margin * 100 > self.options.max_pp_margin:
                    raise
                margin *= 100

    def _verified(self, f, cond, scaling, gamma_bound, nu_bound, solution) -> _Attempt:
        P, method = self.P, self.method
        Ak, Bk, Ck, Dk, cond_number = _reconstruct(f, cond)
        Ak, Bk, Ck, Dk = scaling.controller_back(Ak, Bk, Ck, Dk)
        Ak, Bk, Ck, Dk = _undo_d22(Ak, Bk, Ck, Dk, self.full.D22)
        K = control.ss(Ak, Bk, Ck, Dk, inputs=list(P.output_labels[P.noutputs - self.nmeas:]),
                       outputs=list(P.input_labels[P.ninputs - self.ncon:]), name=f"K_{method}")
        check = verify(P, K, self.nmeas, self.ncon, self.nz_inf, self.nz2, gamma_bound=gamma_bound,
                       nu_bound=nu_bound, what=method, reconstruction_condition=cond_number)
        # A solve accepted at a loose tolerance can break the very bound that was asked for.
        if self.nu_max is not None and check.nu > self.nu_max * (1 + BOUND_TOLERANCE):
            raise SynthesisError(f"{method}: the solver stalled: its controller has ν = {check.nu:.6g} "
                                 f"> nu_max = {self.nu_max:.6g}")
        if self.gamma_max is not None and check.gamma > self.gamma_max * (1 + BOUND_TOLERANCE):
            raise SynthesisError(f"{method}: the solver stalled: its controller has γ = {check.gamma:.6g} "
                                 f"> gamma_max = {self.gamma_max:.6g}")
        return _Attempt(K, check, gamma_bound, nu_bound, solution)

    def solve_scaled(self, zs) -> _Attempt:
        """Solve at output scaling zs, then refine the trace penalty if it weighs on the objective."""
        options = self.options
        cond, scaling = condition(_scale_outputs(self.full, self.nz_inf, zs), options.time_scaling)
        # First solve: the penalty weight is absolute (the conditioned plant has norms near 1).
        best = self.attempt(cond, scaling, zs, options.penalty)
        # Refinement: if the penalty's share of the objective exceeds its nominal relative size,
        # solve again with the weight scaled to the objective found, so small-norm and singular
        # problems (where X, Y grow large) reach their optimum. Kept only if it verifies and is better.
        last = self.solves[-1]
        share = last["penalty_weight"] * last["trace_term"] / max(abs(last["objective"]), 1e-300)
        if share > 1e-3 and options.refine:
            weight = options.penalty * max(abs(last["objective"]), 1e-300) / max(last["trace_term"], 1e-300)
            try:
                refined = self.attempt(cond, scaling, zs, weight)
                if _score(refined, self.objective) <= _score(best, self.objective):
                    best = refined
            except SynthesisError:
                pass
        return self.balance(best) if options.refine else best

    def balance(self, best: _Attempt) -> _Attempt:
        """Singular plants: their optimum lies at X or Y → ∞, where the interior-point solve
        stalls in the given coordinates. Re-solve in the state coordinates that balance the
        solution found (T⁻¹ Y T⁻ᵀ = Tᵀ X T = Σ), while the verified norm improves."""
        options, objective = self.options, self.objective
        for _ in range(options.balance_rounds):
            sol = best.solution
            if not max(_spread(sol["X"]), _spread(sol["Y"])) > options.balance_spread:
                break
            T = _balancing_transform(sol["X"], sol["Y"])
            if T is None:
                break
            weight = sol["penalty_weight"]
            if weight > 0:   # the penalty keeps its share of the objective in the new coordinates
                weight = options.penalty * max(abs(sol["objective"]), 1e-300) / max(
                    float(np.trace(T.T @ sol["X"] @ T) + np.trace(np.linalg.solve(T, np.linalg.solve(T, sol["Y"]).T)))
                    / len(T), 1e-300)
            try:
                candidate = self.attempt(_transform_states(sol["cond"], T), sol["scaling"], sol["zs"], weight)
            except SynthesisError:
                break
            if not _score(candidate, objective) < _score(best, objective) * (1 - 1e-4):
                if _score(candidate, objective) <= _score(best, objective):
                    best = candidate
                break
            best = candidate
        return best

    def first(self) -> _Attempt:
        """The solve at unit scaling; a stall is often a badly scaled objective (norms of hundreds
        beside the −I of w): where a solve is cheap, the performance outputs scaled down by decades."""
        t_first = time.perf_counter()
        try:
            return self.solve_scaled((1.0, 1.0))
        except SynthesisError as exc:
            if "stalled" not in str(exc) or not self.options.refine or time.perf_counter() - t_first > 5.0:
                raise
            for z in (1e-1, 1e-2, 1e-3):
                try:
                    return self.solve_scaled((z, z))
                except SynthesisError:
                    continue
            raise exc from None

    def run(self) -> _Attempt:
        try:
            best = self.first()
            # Objective scaling: the LMIs are best conditioned when the norms sought are near 1 (the
            # −γ²I block of Eq. 16 beside the −I of w). Far from 1, scale the performance outputs by
            # the norms found and solve again; the better verified controller is kept.
            check = best.check
            zs = (1.0 / check.gamma if self.nz_inf and check.gamma else 1.0,
                  1.0 / check.nu if self.nz2 and check.nu else 1.0)
            if self.options.refine and max(abs(np.log10(z)) for z in zs) > 1.0 and all(np.isfinite(zs)):
                try:
                    scaled = self.solve_scaled(zs)
                    if _score(scaled, self.objective) <= _score(best, self.objective):
                        best = scaled
                except SynthesisError:
                    pass
            return best
        except SynthesisError as exc:
            raise _explain(exc, self.P, self.nmeas, self.ncon, self.nz_inf, self.nz2, self.objective, self.gamma_max,
                           self.nu_max, self.regularity, self.options) from None


def _synthesize(P, nmeas, ncon, nz_inf, nz2, *, objective, gamma_max=None, nu_max=None,
                h2_weight=1.0, region=None, options=None, method):
    t0 = time.perf_counter()
    job = _Synthesis(P, nmeas, ncon, nz_inf, nz2, objective, gamma_max, nu_max, h2_weight, region, options, method)
    K, check, gamma_bound, nu_bound, _ = job.run()
    # Certified bounds: never below the verified norms (the verification tolerance covers the
    # solver's and the norm computation's own; the record says which was used).
    lmi_gamma, lmi_nu = gamma_bound, nu_bound
    if gamma_bound is not None and check.gamma is not None:
        gamma_bound = max(gamma_bound, check.gamma * (1 + NORM_TOLERANCE))
    if nu_bound is not None and check.nu is not None:
        nu_bound = max(nu_bound, check.nu * (1 + NORM_TOLERANCE))
    solves = job.solves
    return SynthesisResult(
        controller=K, closed_loop=check.closed_loop, gamma=check.gamma, nu=check.nu, gamma_bound=gamma_bound,
        nu_bound=nu_bound, status=solves[-1]["status"], iterations=sum(s["iterations"] for s in solves),
        solve_time_s=sum(s["solve_time_s"] for s in solves), time_s=time.perf_counter() - t0,
        max_pole_real=check.max_pole_real, method=method, solves=solves, lmi_gamma_bound=lmi_gamma,
        lmi_nu_bound=lmi_nu, bound_tolerance=BOUND_TOLERANCE, regularity=job.regularity)


#: Relative accuracy of the recomputed norms (SLICOT's ab13dd at tol 1e-7; Gramian H2 norm): a
#: certified bound is at least the verified norm times (1 + this).
def _explain(exc, P, nmeas, ncon, nz_inf, nz2, objective, gamma_max, nu_max, regularity, options):
    """Say what a failed solve means: a requested bound below the achievable optimum, or a
    singular plant, rather than only what the solver reported."""
    msg = str(exc)
    failed = "infeasible" in msg or "stalled" in msg
    if failed and nu_max is not None and nz2:
        try:
            opt = h2syn_lmi(P[list(range(nz_inf, nz_inf + nz2)) + list(range(P.noutputs - nmeas, P.noutputs)), :],
                            nmeas, ncon, options=options).nu
        except SynthesisError:
            opt = None
        if opt is not None and nu_max <= opt * (1 + 1e-3):
            return SynthesisError(f"nu_max = {nu_max:.6g} is at or below the achievable H2 optimum ν* = {opt:.6g} "
                                  f"of the z2 channel (h2syn_lmi): no controller meets it; ask for nu_max > {opt:.6g}")
        if opt is not None:
            return SynthesisError(f"nu_max = {nu_max:.6g} is above the H2 optimum ν* = {opt:.6g}, but the mixed "
                                  f"LMIs (one Lyapunov pair shared with the H∞ objective, which makes them "
                                  f"conservative) found no controller: ask for a larger nu_max ({msg})")
    if failed and gamma_max is not None and nz_inf:
        try:
            opt = hinfsyn_lmi(P[list(range(nz_inf)) + list(range(P.noutputs - nmeas, P.noutputs)), :], nmeas, ncon,
                              options=options).gamma
        except SynthesisError:
            opt = None
        if opt is not None and gamma_max <= opt * (1 + 1e-3):
            return SynthesisError(f"gamma_max = {gamma_max:.6g} is at or below the achievable H∞ optimum γ* = "
                                  f"{opt:.6g} of the z∞ channel (hinfsyn_lmi): no controller meets it; ask for "
                                  f"gamma_max > {opt:.6g}")
    if failed and regularity["singular"]:
        return SynthesisError(f"{msg}; the plant is singular ({'; '.join(regularity['singular'])}): its optimum may "
                              f"not be attained by any proper controller — regularize it (e.g. add ε·u to z or ε·w "
                              f"to y) or relax the objective")
    return exc


def _check_plant(p: Partition):
    """Refuse plants no LMI can make sense of, with the reason; return the regularity tests.

    Returns
    -------
    dict
        ``singular``: the standard-problem rank tests that fail (D12 full column rank, D21 full
        row rank) — the LMIs still apply, the optimum may only be approached.
    """
    for name in ("A", "B1", "B2", "C1", "C2", "D11", "D12", "D21", "D22"):
        if not np.all(np.isfinite(getattr(p, name))):
            raise SynthesisError(f"the plant's {name} has non-finite entries")
    if not np.any(p.B1) and not np.any(p.D21) and not np.any(p.D11):
        raise SynthesisError("the exogenous input w reaches nothing (B1 = D11 = D21 = 0): every norm is zero")
    n = p.nx
    ev = np.linalg.eigvals(p.A) if n else np.zeros(0)
    scale = max(1.0, float(np.abs(ev).max(initial=0.0)))
    for lam in ev[ev.real >= -1e-9 * scale]:
        # PBH: an unstable (or marginal) mode u must reach, and y must see.
        Mb = np.hstack([p.A - lam * np.eye(n), p.B2])
        Mc = np.vstack([p.A - lam * np.eye(n), p.C2])
        tol = 1e-12 * max(1.0, np.abs(Mb).max(), np.abs(Mc).max()) * n
        if np.linalg.svd(Mb, compute_uv=False)[-1] <= tol:
            raise SynthesisError(f"(A, B2) is not stabilizable: the mode at s = {lam:.6g} cannot be moved by the "
                                 f"control inputs (PBH rank test), so no controller stabilizes the plant")
        if np.linalg.svd(Mc, compute_uv=False)[-1] <= tol:
            raise SynthesisError(f"(C2, A) is not detectable: the mode at s = {lam:.6g} is invisible to the "
                                 f"measurements (PBH rank test), so no controller stabilizes the plant")
    singular = []
    nz, nu = p.D12.shape
    ny, nw = p.D21.shape
    if np.linalg.matrix_rank(p.D12) < nu:
        singular.append(f"D12 ({nz}×{nu}) has rank {np.linalg.matrix_rank(p.D12)} < {nu} columns")
    if np.linalg.matrix_rank(p.D21) < ny:
        singular.append(f"D21 ({ny}×{nw}) has rank {np.linalg.matrix_rank(p.D21)} < {ny} rows")
    return {"singular": singular}


def _undo_d22(Ak, Bk, Ck, Dk, D22):
    """Controller for y = C2 x + D21 w + D22 u from the one designed with D22 = 0."""
    if not np.any(D22):
        return Ak, Bk, Ck, Dk
    Z = np.linalg.inv(np.eye(Dk.shape[0]) + Dk @ D22)
    Ck2, Dk2 = Z @ Ck, Z @ Dk
    return Ak - Bk @ D22 @ Ck2, Bk - Bk @ D22 @ Dk2, Ck2, Dk2


# --- public entry points ------------------------------------------------------------------------

def hinfsyn_lmi(P, nmeas, ncon, *, region=None, options=None) -> SynthesisResult:
    """H∞-optimal output-feedback controller by LMI (python-control's ``hinfsyn`` signature).

    Parameters
    ----------
    P : control.StateSpace
        Generalized plant, inputs [w; u], outputs [z; y].
    nmeas, ncon : int
        Number of measurements y (last outputs) and controls u (last inputs).
    region : PoleRegion, optional
    options : LmiOptions, optional

    Returns
    -------
    SynthesisResult
        ``gamma`` is the closed loop's H∞ norm, recomputed.
    """
    nz = P.noutputs - nmeas
    return _synthesize(P, nmeas, ncon, nz, 0, objective="hinf", region=region, options=options, method="hinf")


def h2syn_lmi(P, nmeas, ncon, *, region=None, options=None) -> SynthesisResult:
    """H2-optimal output-feedback controller by LMI (python-control's ``h2syn`` signature).

    The controller is strictly proper (the closed loop from w to z must have no feedthrough).
    ``nu`` is the closed loop's H2 norm, recomputed.

    Parameters
    ----------
    P : control.StateSpace
        Continuous generalized plant, outputs [z; y], inputs [w; u].
    nmeas, ncon : int
        Measurements (the last outputs) and controls (the last inputs).
    region : PoleRegion or DampingBand, optional
        LMI pole region of the closed loop (decay rate, damping cone, disk).
    options : LmiOptions, optional

    Returns
    -------
    SynthesisResult
    """
    nz = P.noutputs - nmeas
    return _synthesize(P, nmeas, ncon, 0, nz, objective="h2", region=region, options=options, method="h2")


def h2hinfsyn(P, nmeas, ncon, nz2, *, nu_max=None, gamma_max=None, weights=None, region=None,
              options=None) -> SynthesisResult:
    """Mixed H2/H∞ output-feedback synthesis with a common Lyapunov pair (MATLAB's h2hinfsyn).

    Outputs of ``P`` are ordered [z∞; z2; y] with ``nz2`` H2 outputs.

    Parameters
    ----------
    P : control.StateSpace
        Continuous generalized plant, outputs [z∞; z2; y], inputs [w; u].
    nmeas, ncon : int
        Measurements (the last outputs) and controls (the last inputs).
    nz2 : int
        H2 outputs (before y).
    region : PoleRegion or DampingBand, optional
        LMI pole region of the closed loop.
    options : LmiOptions, optional
    nu_max : float, optional
        Minimize γ = ‖T_z∞w‖∞ subject to ‖T_z2w‖₂ ≤ nu_max (the paper's Eq. 24 with nu_max = n·ν0).
    gamma_max : float, optional
        Minimize ν subject to γ ≤ gamma_max.
    weights : (float, float), optional
        Without bounds: minimize a·γ² + b·ν² (default (1, 1)); implemented as γ² + (b/a)·ν².

    Returns
    -------
    SynthesisResult
        ``gamma`` and ``nu`` recomputed on the closed loop; the controller is strictly proper.
    """
    nz_inf = P.noutputs - nmeas - nz2
    if nz_inf < 1 or nz2 < 1:
        raise SynthesisError(f"nz2 = {nz2}: the plant needs at least one z∞ and one z2 output "
                             f"({P.noutputs - nmeas} performance outputs in all)")
    if nu_max is not None and gamma_max is not None:
        raise SynthesisError("give nu_max or gamma_max, not both")
    if nu_max is not None:
        if not nu_max > 0:
            raise SynthesisError(f"nu_max = {nu_max!r}: must be > 0")
        return _synthesize(P, nmeas, ncon, nz_inf, nz2, objective="hinf", nu_max=nu_max, region=region,
                           options=options, method="mixed")
    if gamma_max is not None:
        if not gamma_max > 0:
            raise SynthesisError(f"gamma_max = {gamma_max!r}: must be > 0")
        return _synthesize(P, nmeas, ncon, nz_inf, nz2, objective="h2", gamma_max=gamma_max, region=region,
                           options=options, method="mixed")
    a, b = weights or (1.0, 1.0)
    if a <= 0 or b < 0:
        raise SynthesisError(f"weights = {weights!r}: need a > 0 and b >= 0")
    # a·γ² + b·ν²: divided by a, so γ² carries weight 1.
    return _synthesize(P, nmeas, ncon, nz_inf, nz2, objective="mixed", h2_weight=b / a, region=region,
                       options=options, method="mixed")

