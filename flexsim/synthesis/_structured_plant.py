"""One generalized plant of :func:`flexsim.synthesis.hinfstruct`: its closed loop with a
controller, frequency responses, H2 norm and their derivatives."""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg
import scipy.optimize



def _finite(x):
    return None if x is None or not math.isfinite(x) else float(x)


# --- one plant ---------------------------------------------------------------------------------

class _Plant:
    """One generalized plant, partitioned, with its frequency responses on demand."""

    def __init__(self, P, nmeas, ncon, nz_inf, nz2, grid_points):
        self.dt = None if P.isctime() else float(P.dt)
        A, B, C, D = (np.asarray(M, float) for M in (P.A, P.B, P.C, P.D))
        nw, nz = B.shape[1] - ncon, C.shape[0] - nmeas
        self.A = A
        self.B1, self.B2 = B[:, :nw], B[:, nw:]
        self.C1, self.C2 = C[:nz], C[nz:]
        self.D11, self.D12 = D[:nz, :nw], D[:nz, nw:]
        self.D21, self.D22 = D[nz:, :nw], D[nz:, nw:]
        self.nz_inf, self.nz2 = nz_inf, nz2
        self.grid = self._grid(grid_points)
        self._blocks = {}

    def _grid(self, npts):
        ev = np.abs(np.linalg.eigvals(self.A)) if self.A.size else np.zeros(0)
        if self.dt is None:
            ev = ev[ev > 1e-9]
            lo = (ev.min() if ev.size else 1.0) / 100.0
            hi = (ev.max() if ev.size else 1.0) * 100.0
            return np.logspace(math.log10(lo), math.log10(hi), npts)
        nyq = math.pi / self.dt
        return np.concatenate([np.logspace(math.log10(nyq * 1e-5), math.log10(nyq), npts - 1), [nyq]])

    def s(self, w):
        return 1j * w if self.dt is None else np.exp(1j * w * self.dt)

    def blocks(self, w):
        """(P11, P12, P21, P22) at frequencies w (rad/s), shapes (F, ·, ·), over z∞ rows."""
        key = w.tobytes()
        if key not in self._blocks:
            n = self.A.shape[0]
            s = self.s(w)
            Bs = np.hstack([self.B1, self.B2])
            if n:
                M = s[:, None, None] * np.eye(n) - self.A
                X = np.linalg.solve(M, np.broadcast_to(Bs, (w.size,) + Bs.shape))
                top = np.einsum("pi,fiq->fpq", np.vstack([self.C1[:self.nz_inf], self.C2]), X)
            else:
                top = np.zeros((w.size, self.nz_inf + self.C2.shape[0], Bs.shape[1]))
            D = np.block([[self.D11[:self.nz_inf], self.D12[:self.nz_inf]], [self.D21, self.D22]])
            G = top + D
            nzi, nw = self.nz_inf, self.B1.shape[1]
            self._blocks[key] = (G[:, :nzi, :nw], G[:, :nzi, nw:], G[:, nzi:, :nw], G[:, nzi:, nw:])
            if len(self._blocks) > 8:
                self._blocks.pop(next(iter(self._blocks)))
        return self._blocks[key]

    def loop(self, Kd):
        """Closed-loop (A, B, C, D) of w → z (all z rows) for a controller in the plant's time domain."""
        Ak, Bk, Ck, Dk = Kd
        nu = self.B2.shape[1]
        L = np.linalg.inv(np.eye(nu) - Dk @ self.D22)
        LD = L @ Dk
        Y = np.eye(self.D22.shape[0]) + self.D22 @ LD     # y = Y (C2 x + D21 w) + D22 L Ck xk
        Acl = np.block([[self.A + self.B2 @ LD @ self.C2, self.B2 @ L @ Ck],
                        [Bk @ Y @ self.C2, Ak + Bk @ self.D22 @ L @ Ck]])
        Bcl = np.vstack([self.B1 + self.B2 @ LD @ self.D21, Bk @ Y @ self.D21])
        Ccl = np.hstack([self.C1 + self.D12 @ LD @ self.C2, self.D12 @ L @ Ck])
        Dcl = self.D11 + self.D12 @ LD @ self.D21
        return Acl, Bcl, Ccl, Dcl

    def loop_derivatives(self, Kd, dK, Acl):
        """d Acl / dx_j for each parameter (exact: Acl is affine in the controller when D22 = 0)."""
        if np.abs(self.D22).max(initial=0) == 0:
            n = self.A.shape[0]
            out = []
            for dAk, dBk, dCk, dDk in dK:
                D = np.empty_like(Acl)
                D[:n, :n] = self.B2 @ dDk @ self.C2
                D[:n, n:] = self.B2 @ dCk
                D[n:, :n] = dBk @ self.C2
                D[n:, n:] = dAk
                out.append(D)
            return out
        h = 1e-6
        return [(self.loop(tuple(M + h * dM for M, dM in zip(Kd, dKj)))[0] - Acl) / h for dKj in dK]

    def poles_s(self, Acl):
        ev = np.linalg.eigvals(Acl) if Acl.size else np.zeros(0, complex)
        if self.dt is None:
            return ev
        with np.errstate(divide="ignore"):
            return np.log(ev.astype(complex)) / self.dt

    def sigma(self, Kf, w):
        """σ̄ of w → z∞ at frequencies w, for the controller's frequency response Kf (F, nu, ny)."""
        P11, P12, P21, P22 = self.blocks(w)
        ny = P22.shape[1]
        Q = np.linalg.solve(np.eye(ny) - P22 @ Kf, P21)
        T = P11 + P12 @ Kf @ Q
        return np.linalg.norm(T, ord=2, axis=(1, 2)) if T.shape[1] and T.shape[2] else np.zeros(w.size)

    def h2_and_gradient(self, Kd, dK, cl):
        """ν = ‖w → z2‖₂ and dν/dx_j for every parameter, by the adjoint: one controllability
        and one observability Gramian per plant instead of one Lyapunov solve per parameter.

        Discrete: P = A P Aᵀ + B Bᵀ, Q = Aᵀ Q A + Cᵀ C, ν² = tr(C P Cᵀ) + ‖D‖²,
        dν² = 2 tr(dC P Cᵀ + Q dA P Aᵀ + Q dB Bᵀ + dD Dᵀ); continuous: A P + P Aᵀ + B Bᵀ = 0,
        Aᵀ Q + Q A + Cᵀ C = 0, dν² = 2 tr(dC P Cᵀ + Q dA P + Q dB Bᵀ). The closed loop's
        derivatives: exact differences (the loop is affine in the controller when D22 = 0), else
        finite differences."""
        Acl, Bcl, Ccl, Dcl = cl
        rows = slice(self.nz_inf, self.nz_inf + self.nz2)
        C, D = Ccl[rows], Dcl[rows]
        if self.dt is None:
            if np.abs(D).max(initial=0) > 0:
                return math.inf, np.zeros(len(dK))
            P = scipy.linalg.solve_continuous_lyapunov(Acl, -Bcl @ Bcl.T)
            Q = scipy.linalg.solve_continuous_lyapunov(Acl.T, -C.T @ C)
            nu2 = float(np.trace(C @ P @ C.T))
        else:
            P = scipy.linalg.solve_discrete_lyapunov(Acl, Bcl @ Bcl.T)
            Q = scipy.linalg.solve_discrete_lyapunov(Acl.T, C.T @ C)
            nu2 = float(np.trace(C @ P @ C.T) + np.sum(D * D))
        nu = math.sqrt(max(nu2, 0.0))
        if nu == 0:
            return 0.0, np.zeros(len(dK))
        affine = np.abs(self.D22).max(initial=0) == 0
        step = 1.0 if affine else 1e-6
        PA = P @ Acl.T if self.dt is not None else P
        grad = np.empty(len(dK))
        for j, dKj in enumerate(dK):
            dA, dB, dC_, dD_ = ((M1 - M0) / step for M1, M0 in
                                zip(self.loop(tuple(M + step * dM for M, dM in zip(Kd, dKj))), cl))
            dC, dDz = dC_[rows], dD_[rows]
            g = np.sum(dC * (C @ P)) + np.sum(Q * (dA @ PA).T) + np.sum(Q * (dB @ Bcl.T).T)
            if self.dt is not None:
                g += np.sum(dDz * D)
            grad[j] = g / nu                   # dν = dν² / (2ν), and dν² = 2 g
        return nu, grad

    def h2(self, cl):
        Acl, Bcl, Ccl, Dcl = cl
        rows = slice(self.nz_inf, self.nz_inf + self.nz2)
        C, D = Ccl[rows], Dcl[rows]
        if self.dt is None:
            if np.abs(D).max(initial=0) > 0:
                return math.inf
            W = scipy.linalg.solve_continuous_lyapunov(Acl, -Bcl @ Bcl.T)
            return math.sqrt(max(float(np.trace(C @ W @ C.T)), 0.0))
        W = scipy.linalg.solve_discrete_lyapunov(Acl, Bcl @ Bcl.T)
        return math.sqrt(max(float(np.trace(C @ W @ C.T) + np.sum(D * D)), 0.0))


def _freq_response(Kd, s):
    Ak, Bk, Ck, Dk = Kd
    n = Ak.shape[0]
    if n == 0:
        return np.broadcast_to(Dk, (s.size,) + Dk.shape).astype(complex)
    M = s[:, None, None] * np.eye(n) - Ak
    X = np.linalg.solve(M, np.broadcast_to(Bk, (s.size,) + Bk.shape))
    return Ck @ X + Dk


def _freq_response_derivatives(Kd, dK, s):
    """d/dx_j of K(s) = C (sI − A)⁻¹ B + D for every parameter j: shape (F, nparams, nu, ny).

    ``dK`` is the list of (dA, dB, dC, dD) per parameter; dK = dC Φ B + C Φ dA Φ B + C Φ dB + dD
    with Φ = (sI − A)⁻¹, all parameters at once."""
    Ak, Bk, Ck, Dk = Kd
    dA, dB, dC, dD = (np.stack([d[i] for d in dK]) for i in range(4))
    n = Ak.shape[0]
    out = np.broadcast_to(dD[None], (s.size,) + dD.shape).astype(complex)
    if n == 0:
        return out
    M = s[:, None, None] * np.eye(n) - Ak
    X = np.linalg.solve(M, np.broadcast_to(Bk, (s.size,) + Bk.shape))        # Φ B   (F, n, ny)
    Y = np.linalg.solve(np.transpose(M, (0, 2, 1)), np.broadcast_to(Ck.T, (s.size,) + Ck.T.shape))
    CPhi = np.transpose(Y, (0, 2, 1))                                         # C Φ   (F, nu, n)
    out = out + np.einsum("pan,fnb->fpab", dC, X) + np.einsum("fan,pnb->fpab", CPhi, dB)
    out = out + np.einsum("fan,pnm,fmb->fpab", CPhi, dA, X, optimize=True)
    return out


def _local_maxima(values, k):
    v = np.asarray(values)
    idx = [i for i in range(len(v)) if (i == 0 or v[i] >= v[i - 1]) and (i == len(v) - 1 or v[i] >= v[i + 1])]
    idx.sort(key=lambda i: -v[i])
    return idx[:k]


# --- the problem -------------------------------------------------------------------------------
