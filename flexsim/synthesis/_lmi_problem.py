"""The LMI problems of :mod:`.lmi` (Scherer, Gahinet & Chilali 1997): the change of variables, the
H∞, H2 and pole-region LMIs, the controller's reconstruction, and one conditioned, scaled solve."""

from __future__ import annotations

import warnings

import cvxpy as cp
import numpy as np

from flexsim.errors import SynthesisError
from flexsim.synthesis.lmi_types import PoleRegion
from flexsim.synthesis.plant import Partition


def _sym(M):
    return 0.5 * (M + M.T)


class _Formulation:
    """cvxpy variables and closed-loop blocks in the Scherer–Gahinet–Chilali variables.

    With ``eliminate_ahat`` the variable Â is not created: it enters the closed-loop matrix only
    as Z = Â + (A + B2 D̂ C2)ᵀ in the off-diagonal block of sym(𝒜), and when a single LMI holds
    Z it is eliminated by the projection lemma (Gahinet & Apkarian 1994) and recovered in closed
    form afterwards (see :meth:`completion`).
    """

    def __init__(self, p: Partition, strictly_proper: bool, eliminate_ahat: bool):
        n, nu, ny = p.nx, p.B2.shape[1], p.C2.shape[0]
        self.p = p
        self.n = n
        self.X = cp.Variable((n, n), symmetric=True, name="X")
        self.Y = cp.Variable((n, n), symmetric=True, name="Y")
        self.Bh = cp.Variable((n, ny), name="Bhat")
        self.Ch = cp.Variable((nu, n), name="Chat")
        self.Dh = np.zeros((nu, ny)) if strictly_proper else cp.Variable((nu, ny), name="Dhat")
        self.Ah = None if eliminate_ahat else cp.Variable((n, n), name="Ahat")
        A, B2, C2 = p.A, p.B2, p.C2
        self.M11 = A @ self.Y + B2 @ self.Ch          # sym() of these are the diagonal blocks
        self.M22 = self.X @ A + self.Bh @ C2
        self.A0 = A + B2 @ self.Dh @ C2              # (1,2) block of 𝒜
        self.PP = cp.bmat([[self.Y, np.eye(n)], [np.eye(n), self.X]])
        self.completions = []                         # (W1, W2, W3) of the LMI that holds Z

    @property
    def AA(self):
        """The closed-loop matrix 𝒜 (only with Â kept)."""
        return cp.bmat([[self.M11, self.A0], [self.Ah, self.M22]])

    def BB(self, B1, D21):
        return self.p.B2 @ self.Dh @ D21 + B1, self.X @ B1 + self.Bh @ D21

    def CC(self, C1, D12):
        return C1 @ self.Y + D12 @ self.Ch, C1 + D12 @ self.Dh @ self.p.C2

    def DD(self, D11, D12, D21):
        return D11 + D12 @ self.Dh @ D21

    def lmi_with_z(self, W1, W2, W3, eps):
        """[[sym M11, Zᵀ, W1], [Z, sym M22, W2], [W1ᵀ, W2ᵀ, W3]] ≺ 0, with Z eliminated or kept."""
        n, k = self.n, W3.shape[0]
        if self.Ah is None:
            self.completions.append((W1, W2, W3))
            left = cp.bmat([[self.M11 + self.M11.T, W1], [W1.T, W3]])
            right = cp.bmat([[self.M22 + self.M22.T, W2], [W2.T, W3]])
            return [_sym(left) << -eps * np.eye(n + k), _sym(right) << -eps * np.eye(n + k)]
        Z = self.Ah + self.A0.T
        M = cp.bmat([[self.M11 + self.M11.T, Z.T, W1], [Z, self.M22 + self.M22.T, W2], [W1.T, W2.T, W3]])
        return [_sym(M) << -eps * np.eye(2 * n + k)]

    def ahat_value(self):
        """Â from the solution: kept variable, or the central completion Z = W2 W3⁻¹ W1ᵀ, which
        makes the Schur complement of W3 block diagonal and so the eliminated LMI hold."""
        if self.Ah is not None:
            return self.Ah.value
        W1, W2, W3 = (np.asarray(w.value if isinstance(w, cp.Expression) else w) for w in self.completions[0])
        W3 = 0.5 * (W3 + W3.T)
        Z = W2 @ np.linalg.solve(W3, W1.T)
        A0 = self.A0.value if isinstance(self.A0, cp.Expression) else self.A0
        return Z - A0.T


def _hinf_lmi(f, p: Partition, g, eps):
    """The paper's Eq. 16 in the change of variables: ‖T‖∞² < g."""
    B1t, B2t = f.BB(p.B1, p.D21)
    C1t, C2t = f.CC(p.C1, p.D12)
    DD = f.DD(p.D11, p.D12, p.D21)
    nw, nz = p.B1.shape[1], p.C1.shape[0]
    W1 = cp.hstack([B1t, C1t.T])
    W2 = cp.hstack([B2t, C2t.T])
    W3 = cp.bmat([[-np.eye(nw), DD.T], [DD, -g * np.eye(nz)]])
    return f.lmi_with_z(W1, W2, W3, eps)


def _h2_lmis(f, p: Partition, eps, first=True, pp_margin=0.0):
    """Eq. 17–19: trace(Q) ≥ ‖T‖₂². ``first=False`` leaves out Eq. 17, a principal submatrix of
    Eq. 16 whenever both objectives share the Lyapunov pair."""
    B1t, B2t = f.BB(p.B1, p.D21)
    C1t, C2t = f.CC(p.C1, p.D12)
    DD = f.DD(p.D11, p.D12, p.D21)
    nw, nz = p.B1.shape[1], p.C1.shape[0]
    Q = cp.Variable((nz, nz), symmetric=True, name="Q")
    M2 = cp.bmat([[f.PP, cp.vstack([C1t.T, C2t.T])], [cp.hstack([C1t, C2t]), Q]])
    margin = np.diag(np.concatenate([np.full(2 * f.n, max(pp_margin, eps)), np.full(nz, eps)]))
    cons = [_sym(M2) >> margin]
    if first:
        cons += f.lmi_with_z(B1t, B2t, -np.eye(nw), eps)
    if isinstance(DD, cp.Expression):
        cons.append(DD == 0)
    elif np.abs(DD).max(initial=0) > 0:
        raise SynthesisError("H2 channel has a feedthrough D11 from w to z2 that no strictly proper controller "
                             "can cancel: the H2 norm is infinite; weight z2 through strictly proper filters")
    return cons, Q


def _region_lmis(f, region: PoleRegion, alpha_time, eps):
    """Pole-region LMIs on the closed-loop matrix, in the conditioned time scale."""
    cons = []
    AA, PP = f.AA, f.PP
    m = 2 * f.n
    if region.min_decay_rate > 0:
        a = region.min_decay_rate / alpha_time
        cons.append(_sym(AA + AA.T + 2 * a * PP) << -eps * np.eye(m))
    if np.isfinite(region.max_frequency_rad_s):
        r = region.max_frequency_rad_s / alpha_time
        M = cp.bmat([[-r * PP, AA], [AA.T, -r * PP]])
        cons.append(_sym(M) << -eps * np.eye(2 * m))
    if region.min_damping_ratio > 0:
        th = np.arccos(region.min_damping_ratio)
        s, c = np.sin(th), np.cos(th)
        M = cp.bmat([[s * (AA + AA.T), c * (AA - AA.T)], [c * (AA.T - AA), s * (AA + AA.T)]])
        cons.append(_sym(M) << -eps * np.eye(2 * m))
    return cons


def _reconstruct(f, p: Partition):
    """Controller (Ak, Bk, Ck, Dk) from the solved variables, for D22 = 0."""
    X, Y = f.X.value, f.Y.value
    X, Y = 0.5 * (X + X.T), 0.5 * (Y + Y.T)
    Ah, Bh, Ch = f.ahat_value(), f.Bh.value, f.Ch.value
    Dk = f.Dh if isinstance(f.Dh, np.ndarray) else f.Dh.value
    n = f.n
    U, s, Vt = np.linalg.svd(np.eye(n) - X @ Y)
    if s.min() <= 1e-14 * s.max():
        raise SynthesisError(f"controller reconstruction failed: I − XY is singular (condition "
                             f"{s.max() / max(s.min(), 1e-300):.2e}); the LMI solution sits on its boundary")
    N = U * np.sqrt(s)
    Mt = (Vt.T * np.sqrt(s)).T          # Mᵀ
    A, B2, C2 = p.A, p.B2, p.C2
    Bk = np.linalg.solve(N, Bh - X @ B2 @ Dk)
    Ck = np.linalg.solve(Mt.T, (Ch - Dk @ C2 @ Y).T).T
    inner = Ah - N @ Bk @ C2 @ Y - X @ B2 @ Ck @ Mt - X @ (A + B2 @ Dk @ C2) @ Y
    Ak = np.linalg.solve(N, np.linalg.solve(Mt.T, inner.T).T)
    return Ak, Bk, Ck, Dk, s.max() / s.min()


def _solve(problem, options, what):
    """Solve with Clarabel; if it stalls short of the tolerance ("insufficient progress"), try
    again, fresh, at looser tolerances — the verification decides whether that is enough."""
    ladder = [options.tol] + [t for t in (1e-5, 1e-4) if t > options.tol]
    for i, tol in enumerate(ladder):
        try:
            # accept_unknown: a stall close to the optimum still returns its iterate (status
            # "optimal_inaccurate"), which verification then accepts or rejects on its merits.
            with warnings.catch_warnings():   # "may be inaccurate": status says so, verification decides
                warnings.simplefilter("ignore", UserWarning)
                problem.solve(solver=cp.CLARABEL, verbose=options.verbose, tol_gap_abs=tol, tol_gap_rel=tol,
                              tol_feas=tol, max_iter=options.max_iter, accept_unknown=True)
            break
        except cp.error.SolverError as exc:
            if i == len(ladder) - 1:
                raise SynthesisError(f"{what}: the solver stalled at every tolerance tried "
                                     f"({', '.join(f'{t:g}' for t in ladder)}); the problem is badly conditioned "
                                     f"or nearly infeasible ({exc})") from None
            # A fresh problem: cvxpy would otherwise hand the stalled solver object back.
            problem = cp.Problem(problem.objective, problem.constraints)
    stats = problem.solver_stats
    status = problem.status
    if status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        raise SynthesisError(f"{what}: the LMIs are infeasible (no controller meets the constraints; loosen "
                             f"the bound or the pole region, or check stabilizability/detectability)")
    if status in (cp.UNBOUNDED, cp.UNBOUNDED_INACCURATE):
        raise SynthesisError(f"{what}: the LMI problem is unbounded (a plant with no performance channel?)")
    if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        raise SynthesisError(f"{what}: solver returned status {status!r} after {stats.num_iters} iterations")
    return {"status": status, "iterations": int(stats.num_iters or 0), "solve_time_s": float(stats.solve_time or 0.0)}



NORM_TOLERANCE = 1e-6


def _scale_outputs(p: Partition, nz_inf, zs):
    """The plant with its z∞ rows scaled by zs[0] and its z2 rows by zs[1] (norms scale alike)."""
    if zs == (1.0, 1.0):
        return p
    d = np.concatenate([np.full(nz_inf, zs[0]), np.full(p.C1.shape[0] - nz_inf, zs[1])])[:, None]
    return Partition(p.A, p.B1, p.B2, d * p.C1, p.C2, d * p.D11, d * p.D12, p.D21, p.D22)


def _spread(M):
    e = np.linalg.eigvalsh(0.5 * (M + M.T))
    return np.inf if e[0] <= 0 else e[-1] / e[0]


def _balancing_transform(X, Y):
    """T with T⁻¹ Y T⁻ᵀ = Tᵀ X T = Σ (diagonal): Y enters the LMIs as A Y (it transforms like a
    controllability Gramian), X as X A (like an observability one). None if X or Y is not
    positive definite."""
    try:
        Ly = np.linalg.cholesky(0.5 * (Y + Y.T))
        Lx = np.linalg.cholesky(0.5 * (X + X.T))
    except np.linalg.LinAlgError:
        return None
    _, sv, Vt = np.linalg.svd(Lx.T @ Ly)
    if not sv.min() > 0:
        return None
    return Ly @ Vt.T @ np.diag(sv ** -0.5)


def _transform_states(p: Partition, T):
    """The plant in state coordinates x = T x̃ (the controller, an I/O object, is unchanged)."""
    Ti = np.linalg.inv(T)
    return Partition(Ti @ p.A @ T, Ti @ p.B1, Ti @ p.B2, p.C1 @ T, p.C2 @ T, p.D11, p.D12, p.D21, p.D22)


def _score(attempt, objective):
    _, check, _, _, _ = attempt
    if objective == "h2":
        return check.nu
    if objective == "hinf":
        return check.gamma
    return check.gamma + (check.nu or 0.0)


def _solve_problem(cond, scaling, nz_inf, nz2, objective, gamma_max, nu_max, h2_weight, region, options,
                   pp_margin, method, solves, penalty_weight):
    nz = nz_inf + nz2
    p_inf = cond.rows(slice(0, nz_inf)) if nz_inf else None
    p_2 = cond.rows(slice(nz_inf, nz)) if nz2 else None
    # Â can be eliminated when one LMI alone holds it: not with pole regions, nor when the
    # H2 problem's Eq. 17 would sit beside Eq. 16.
    f = _Formulation(cond, strictly_proper=p_2 is not None,
                     eliminate_ahat=options.eliminate and not region.active)
    eps = options.margin
    cons = []
    g = cp.Variable(nonneg=True, name="gamma_sq") if p_inf else None
    if p_inf:
        cons += _hinf_lmi(f, p_inf, g, eps)
    Q = None
    if p_2:
        h2_cons, Q = _h2_lmis(f, p_2, eps, first=p_inf is None, pp_margin=pp_margin)
        cons += h2_cons
    else:
        # [[Y, I], [I, X]] kept away from singularity keeps the reconstruction from I − XY sound
        # (with an H2 channel the same margin sits inside its second LMI).
        cons.append(_sym(f.PP) >> pp_margin * np.eye(2 * f.n))
    if region.active:
        cons += _region_lmis(f, region, scaling.alpha, eps)
    # H2 norms of the conditioned plant are ν/√α: bounds move with them.
    nu2_scale = 1.0 / scaling.alpha
    if objective == "hinf":
        obj_expr = g
        if nu_max is not None:
            cons.append(cp.trace(Q) <= nu_max**2 * nu2_scale)
    elif objective == "h2":
        obj_expr = cp.trace(Q)
        if gamma_max is not None:
            cons.append(g <= gamma_max**2)
    elif objective == "mixed":
        obj_expr = g + h2_weight * cp.trace(Q) / nu2_scale
    else:
        raise SynthesisError(f"objective {objective!r}: must be 'hinf', 'h2' or 'mixed'")
    # A small trace penalty keeps X and Y bounded (as MATLAB's hinfmix does); its weight is set
    # relative to the objective by the caller (see _synthesize).
    trace_term = (cp.trace(f.X) + cp.trace(f.Y)) / f.n
    problem = cp.Problem(cp.Minimize(obj_expr + penalty_weight * trace_term), cons)
    solves.append(_solve(problem, options, method))
    solves[-1].update(objective=float(obj_expr.value), trace_term=float(trace_term.value),
                      penalty_weight=float(penalty_weight))
    return f, g, Q, nu2_scale


