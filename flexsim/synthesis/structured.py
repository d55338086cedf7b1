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
from dataclasses import dataclass, field

import control
import numpy as np
import scipy.linalg
import scipy.optimize

from ..errors import SynthesisError
from .lmi import PoleRegion
from .structures import Structure, as_structure, tustin

__all__ = ["hinfstruct", "StructuredOptions", "StructuredResult", "DampingBand", "closed_loop_poles"]


@dataclass(frozen=True)
class DampingBand:
    """Hard pole constraints of :func:`hinfstruct` (continuous-equivalent poles s, 1/s, rad/s).

    min_decay_rate : every pole has Re s ≤ −min_decay_rate.
    min_damping_ratio : every complex pole with |s| in ``band_rad_s`` has ζ ≥ min_damping_ratio.
    band_rad_s : (low, high) frequencies where the damping floor applies (default: all).
    max_frequency_rad_s : every pole has |s| ≤ this.
    """

    min_decay_rate: float = 0.0
    min_damping_ratio: float = 0.0
    band_rad_s: tuple = (0.0, math.inf)
    max_frequency_rad_s: float = math.inf

    def __post_init__(self):
        lo, hi = self.band_rad_s
        if not (self.min_decay_rate >= 0 and 0 <= self.min_damping_ratio < 1 and self.max_frequency_rad_s > 0
                and 0 <= lo < hi):
            raise SynthesisError(f"pole constraints {self}: need min_decay_rate >= 0, 0 <= min_damping_ratio < 1, "
                                 f"max_frequency_rad_s > 0 and a band (low, high) with 0 <= low < high")

    @classmethod
    def from_region(cls, region):
        if region is None:
            return cls()
        if isinstance(region, cls):
            return region
        if isinstance(region, PoleRegion):
            return cls(region.min_decay_rate, region.min_damping_ratio, (0.0, math.inf), region.max_frequency_rad_s)
        raise SynthesisError(f"region {region!r}: pass a DampingBand or a PoleRegion")


@dataclass(frozen=True)
class StructuredOptions:
    """Settings of :func:`hinfstruct`.

    Attributes
    ----------
    starts : int
        Starts of the local search (the first from the structure's own starting point, the
        others seeded random perturbations of it).
    seed : int
        Seed of the random starts.
    max_iterations : int
        SLSQP iterations per round.
    rounds : int
        Frequency-refinement rounds per start.
    grid_points : int
        Frequencies of the dense grid on which active frequencies are found.
    peaks_per_plant : int
        Local maxima of σ̄ kept per plant and round.
    tol : float
        Relative agreement of the exact and the sampled worst-case norm that ends the rounds.
    stability_margin : float
        Poles kept at Re s ≤ −margin (continuous-equivalent, 1/s) at least.
    pole_bundle : int
        Worst poles per pole constraint handed to the SQP model, each with its gradient.
    stabilize_iterations : int
        SLSQP iterations of the first phase (reaching the pole region).
    progress : callable or None
        Called with one line of text per round.
    """

    starts: int = 3
    seed: int = 0
    max_iterations: int = 150
    rounds: int = 6
    grid_points: int = 240
    peaks_per_plant: int = 6
    tol: float = 2e-3
    stability_margin: float = 1e-7
    pole_bundle: int = 3
    stabilize_iterations: int = 400
    progress: object = None


@dataclass(frozen=True)
class StructuredResult:
    """A verified fixed-structure controller over a plant set.

    Attributes
    ----------
    controller : control.StateSpace
        u = K y (discrete with the first plant's sample time when the plants are discrete; a
        continuous structure is discretized by Tustin then, at each plant's own sample time in
        the design and the checks, and ``controller_continuous`` keeps it).
    controller_continuous : control.StateSpace or None
    parameters : ndarray
    structure : Structure
    gamma, nu : float or None
        Certified worst case over the set: the largest per-plant H∞ norm (w → z∞) recomputed by
        SLICOT, the largest H2 norm (w → z2) recomputed from the Gramian.
    gammas, nus : list of float
        Per-plant norms (the same order as the plants).
    max_pole_real : list of float
        Per plant, the largest continuous-equivalent real part of the closed-loop poles (1/s).
    min_damping : list of float
        Per plant, the least damping ratio of the poles in the constraint band (nan: none there).
    peak_frequencies_rad_s : list of float
    objective : str
    iterations, rounds : int
    starts : list of dict
        Per start: its worst-case objective (or why it failed).
    time_s : float
    """

    controller: control.StateSpace
    controller_continuous: control.StateSpace | None
    parameters: np.ndarray
    structure: Structure
    gamma: float | None
    nu: float | None
    gammas: list
    nus: list
    max_pole_real: list
    min_damping: list
    peak_frequencies_rad_s: list
    objective: str
    iterations: int
    rounds: int
    starts: list = field(default_factory=list)
    time_s: float = 0.0

    def to_dict(self):
        f = _finite
        return {"structure": self.structure.describe(self.parameters), "gamma": f(self.gamma), "nu": f(self.nu),
                "gammas": [f(g) for g in self.gammas], "nus": [f(v) for v in self.nus],
                "max_pole_real": [f(v) for v in self.max_pole_real],
                "min_damping": [f(v) for v in self.min_damping], "objective": self.objective,
                "iterations": self.iterations, "rounds": self.rounds, "starts": self.starts,
                "time_s": self.time_s}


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

class _Problem:
    def __init__(self, plants, structure: Structure, nmeas, ncon, nz_inf, nz2, band: DampingBand,
                 gain_max, options: StructuredOptions, gain_inputs=None):
        self.plants = [_Plant(P, nmeas, ncon, nz_inf, nz2, options.grid_points) for P in plants]
        self.dt = self.plants[0].dt
        self.structure = structure
        self.nz_inf, self.nz2 = nz_inf, nz2
        self.band = band
        self.gain_max = gain_max
        self.gain_inputs = list(range(nmeas)) if gain_inputs is None else list(gain_inputs)
        self.options = options
        self.active = [np.zeros(0) for _ in self.plants]
        self.gain_grid = self.plants[0].grid
        self.evaluations = 0
        self._cache = (None, None)

    def controller(self, x, dt="first"):
        """The controller in the time domain of plants of sample time ``dt`` (default: the first
        plant's): a continuous structure is discretized there by Tustin."""
        dt = self.dt if dt == "first" else dt
        A, B, C, D = self.structure.matrices(x)
        if dt is not None and not self.structure.discrete:
            return tustin(A, B, C, D, dt)
        if dt is None and self.structure.discrete:
            raise SynthesisError(f"structure {self.structure.name!r} is discrete; the plants are continuous")
        return A, B, C, D

    def _controller_jacobian(self, x, Kd, dt):
        """Forward differences of the (discretized) controller matrices in each parameter: the
        controller is small, so this is cheap; everything downstream is differentiated exactly."""
        out = []
        for j in range(x.size):
            h = 1e-7 * max(1.0, abs(x[j]))
            xj = x.copy()
            xj[j] += h
            Kj = self.controller(xj, dt)
            out.append(tuple((Mj - M) / h for Mj, M in zip(Kj, Kd)))
        return out

    def _by_sample_time(self, x):
        """Per sample time: the controller, its derivatives, and its response on the union of
        the active frequencies of that sample time's plants."""
        groups = {}
        for dt in {p.dt for p in self.plants}:
            Kd = self.controller(x, dt)
            dK = self._controller_jacobian(x, Kd, dt)
            act = [a for p, a in zip(self.plants, self.active) if p.dt == dt and a.size]
            union = np.unique(np.concatenate(act)) if (self.nz_inf and act) else np.zeros(0)
            zu = np.exp(1j * union * dt) if dt is not None else 1j * union
            Kfu = _freq_response(Kd, zu) if union.size else None
            dKfu = _freq_response_derivatives(Kd, dK, zu) if union.size else None
            groups[dt] = (Kd, dK, union, Kfu, dKfu)
        return groups

    def evaluate(self, x):
        """Values and exact Jacobians (given the controller's) at x.

        Returns a dict: ``poles`` (per plant), ``pole_c`` (per plant, 3 scaled pole-constraint
        values) and ``pole_J`` (3 × nparams), ``sigma`` / ``sigma_J`` (per plant, at the active
        frequencies), ``nu`` / ``nu_J`` (per plant), ``gain`` / ``gain_J`` (per control channel).
        """
        if self._cache[0] is not None and np.array_equal(self._cache[0], x):
            return self._cache[1]
        self.evaluations += 1
        x = np.asarray(x, float)
        groups = self._by_sample_time(x)
        np_ = x.size
        res = {"poles": [], "pole_c": [], "pole_J": [], "sigma": [], "sigma_J": [], "nu": [], "nu_J": []}
        for i, (p, w) in enumerate(zip(self.plants, self.active)):
            Kd, dK, union, Kfu, dKfu = groups[p.dt]
            cl = p.loop(Kd)
            Acl = cl[0]
            dA = p.loop_derivatives(Kd, dK, Acl)
            c, J, poles = self._pole_constraints(p, Acl, dA, self.region_of(i))
            res["poles"].append(poles)
            res["pole_c"].append(c)
            res["pole_J"].append(J)
            if self.nz_inf and w.size:
                idx = np.searchsorted(union, w)
                sig, sJ = self._sigma(p, Kfu[idx], dKfu[idx], w)
            else:
                sig, sJ = np.zeros(0), np.zeros((0, np_))
            res["sigma"].append(sig)
            res["sigma_J"].append(sJ)
            if self.nz2:
                stable = bool(poles.size == 0 or (np.isfinite(poles).all() and poles.real.max() < 0))
                nu, nJ = p.h2_and_gradient(Kd, dK, cl) if stable else (math.inf, np.zeros(np_))
                if not math.isfinite(nu):
                    nJ = np.zeros(np_)
                res["nu"].append(nu)
                res["nu_J"].append(nJ)
        res["gain"] = res["gain_J"] = None
        if self.gain_max is not None:
            Kd, dK = groups[self.dt][:2]
            res["gain"], res["gain_J"] = self._gain(Kd, dK)
        self._cache = (np.array(x, copy=True), res)
        return res

    def region_of(self, i):
        return self.band[i] if isinstance(self.band, (list, tuple)) else self.band

    def _pole_constraints(self, p, Acl, dA, b):
        """Scaled pole-constraint values (≥ 0 where met) and their gradients, by the first-order
        perturbation of each active eigenvalue (left and right eigenvectors)."""
        np_ = len(dA)
        if not Acl.size:
            return np.ones(3 * self.options.pole_bundle), np.zeros((3 * self.options.pole_bundle, np_)), np.zeros(0)
        ev, wl, vr = scipy.linalg.eig(Acl, left=True, right=True)
        if not np.all(np.isfinite(ev)):
            return np.full(3 * self.options.pole_bundle, -10.0), np.zeros((3 * self.options.pole_bundle, np_)), ev
        if p.dt is None:
            s = ev
            ds_dz = np.ones_like(ev)
        else:
            with np.errstate(divide="ignore"):
                s = np.log(ev.astype(complex)) / p.dt
            s = np.where(np.isfinite(s), s, -1e6 + 0j)
            ds_dz = 1.0 / (np.where(ev == 0, 1e-300, ev) * p.dt)

        def dlam(k):
            denom = np.vdot(wl[:, k], vr[:, k])
            if abs(denom) < 1e-14:
                return np.zeros(np_, complex)
            return np.array([np.vdot(wl[:, k], dAj @ vr[:, k]) / denom for dAj in dA]) * ds_dz[k]

        # A bundle of the nb worst poles per constraint, each with its own gradient: near-ties
        # (two poles trading places, a pair about to merge) stay visible to the SQP model.
        nb = self.options.pole_bundle
        c = np.ones(3 * nb)          # rows without a pole or a constraint: met, with slack
        J = np.zeros((3 * nb, np_))
        decay = max(b.min_decay_rate, self.options.stability_margin)
        order = np.argsort(-s.real)
        upper = [k for k in order if s[k].imag >= -1e-9]          # one of each conjugate pair
        for m, k in enumerate(upper[:nb]):
            c[m] = (-s[k].real - decay) / max(decay, 1.0)
            J[m] = -dlam(k).real / max(decay, 1.0)
        c[len(upper[:nb]):nb] = c[0] if upper else 1.0
        mag = np.abs(s)
        if b.min_damping_ratio > 0:
            sel = np.nonzero((s.imag > 1e-9) & (mag >= b.band_rad_s[0]) & (mag <= b.band_rad_s[1]))[0]
            if sel.size:
                zeta = -s.real[sel] / mag[sel]
                for m, k in enumerate(sel[np.argsort(zeta)][:nb]):
                    d = dlam(k)
                    dmag = (np.conj(s[k]) * d).real / mag[k]
                    dzeta = -(d.real * mag[k] - s[k].real * dmag) / mag[k] ** 2
                    c[nb + m] = (-s[k].real / mag[k] - b.min_damping_ratio) / b.min_damping_ratio
                    J[nb + m] = dzeta / b.min_damping_ratio
        if math.isfinite(b.max_frequency_rad_s):
            for m, k in enumerate(np.argsort(-mag)[:nb]):
                d = dlam(k)
                c[2 * nb + m] = (b.max_frequency_rad_s - mag[k]) / b.max_frequency_rad_s
                J[2 * nb + m] = -(np.conj(s[k]) * d).real / mag[k] / b.max_frequency_rad_s
        return c, J, s

    def _sigma(self, p, Kf, dKf, w):
        """σ̄(T(jω)) at w and its gradient: dσ̄ = Re(uᴴ P12 (I − K P22)⁻¹ dK (I − P22 K)⁻¹ P21 v),
        given the controller's response Kf (F, nu, ny) and its derivatives dKf (F, np, nu, ny)."""
        P11, P12, P21, P22 = p.blocks(w)
        nu_, ny = Kf.shape[1], Kf.shape[2]
        R = np.linalg.solve(np.eye(ny) - P22 @ Kf, P21)                 # (I − P22 K)⁻¹ P21
        Lh = np.linalg.solve(np.conj(np.transpose(np.eye(nu_) - Kf @ P22, (0, 2, 1))),
                             np.conj(np.transpose(P12, (0, 2, 1))))     # ((I − K P22)⁻¹)ᴴ P12ᴴ
        T = P11 + P12 @ Kf @ R
        U, S, Vh = np.linalg.svd(T)
        u = U[:, :, 0]
        v = np.conj(Vh[:, 0, :])
        q = np.conj(np.einsum("fai,fi->fa", Lh, u))                    # uᴴ L  (F, nu)
        r = np.einsum("fbj,fj->fb", R, v)                               # R v   (F, ny)
        grad = np.einsum("fa,fpab,fb->fp", q, dKf, r).real
        return S[:, 0], grad

    def _gain(self, Kd, dK):
        z = self.plants[0].s(self.gain_grid)
        Kf = _freq_response(Kd, z)
        row = np.sqrt((np.abs(Kf[:, :, self.gain_inputs]) ** 2).sum(axis=2))     # (F, nu)
        f = np.argmax(row, axis=0)
        ch = np.arange(row.shape[1])
        g = row[f, ch]
        dKf = _freq_response_derivatives(Kd, dK, z[f])                 # (channels, np, nu, ny) at each peak
        cols = self.gain_inputs
        J = np.array([[(np.conj(Kf[f[c], c, cols]) @ dKf[c, j, c, cols]).real / max(g[c], 1e-300)
                       for j in range(len(dK))] for c in ch])
        return g, J

    def constraints(self, x):
        """All pole and gain constraints (≥ 0 where met) and their Jacobian."""
        e = self.evaluate(x)
        c = list(e["pole_c"])
        J = list(e["pole_J"])
        if e["gain"] is not None:
            c.append((self.gain_max - e["gain"]) / self.gain_max)
            J.append(-e["gain_J"] / self.gain_max)
        return np.concatenate(c), np.vstack(J)

    def constraint_values(self, x):
        return self.constraints(x)[0]

    def refresh_active(self, x, exact_peaks=None):
        """Each plant's active set: the dense grid, the exact peaks of every round so far, and
        points beside the dense-grid local maxima of σ̄ (where a peak between grid points hides)."""
        for i, p in enumerate(self.plants):
            Kd = self.controller(x, p.dt)
            sig = p.sigma(_freq_response(Kd, p.s(p.grid)), p.grid)
            new = [p.grid]
            step = (p.grid[1] / p.grid[0]) ** 0.5 if p.grid.size > 1 else 1.0
            for j in _local_maxima(sig, self.options.peaks_per_plant):
                new.append(p.grid[j] * np.array([step ** -0.5, step ** 0.5]))
            if exact_peaks is not None and exact_peaks[i] is not None and math.isfinite(exact_peaks[i]):
                wp = float(exact_peaks[i])
                hi = math.pi / p.dt if p.dt else math.inf
                new.append([min(max(wp, p.grid[0] * 1e-3), hi)])
            merged = np.unique(np.round(np.concatenate([self.active[i]] + [np.ravel(a) for a in new]), 12))
            if p.dt:
                merged = merged[merged <= math.pi / p.dt * (1 + 1e-12)]
            self.active[i] = merged
        self._cache = (None, None)

    def exact_hinf(self, x):
        """Per plant (norm, peak frequency) by SLICOT on the closed loop (inf if unstable)."""
        res = []
        for p in self.plants:
            cl = p.loop(self.controller(x, p.dt))
            res.append(_exact_hinf(cl, p, self.nz_inf))
        return res


def _exact_hinf(cl, p: _Plant, nz_inf):
    Acl, Bcl, Ccl, Dcl = cl
    ev = np.linalg.eigvals(Acl) if Acl.size else np.zeros(0)
    if ev.size and ((p.dt is None and ev.real.max() >= 0) or (p.dt is not None and np.abs(ev).max() >= 1)):
        return math.inf, None
    sys = control.ss(Acl, Bcl, Ccl[:nz_inf], Dcl[:nz_inf], *(() if p.dt is None else (p.dt,)))
    g, w = control.linfnorm(sys, tol=1e-9)
    return float(g), float(w)


# --- the search --------------------------------------------------------------------------------

def _bounds_list(structure):
    lo, hi = structure.bounds()
    return [(None if not math.isfinite(a) else a, None if not math.isfinite(b) else b) for a, b in zip(lo, hi)]


def _stabilize(prob: _Problem, x0):
    """Phase 1: drive every pole constraint to ≥ 0 (minimize the worst violation t)."""
    c0 = prob.constraint_values(x0)
    if c0.min() >= 1e-9:
        return x0, 0
    nx = x0.size

    def cons(z):
        c, _ = prob.constraints(z[:-1])
        return np.clip(c, -1e3, 1e3) + z[-1]

    def cons_jac(z):
        _, J = prob.constraints(z[:-1])
        return np.hstack([J, np.ones((J.shape[0], 1))])

    z0 = np.concatenate([x0, [max(-c0.min(), 0.0) + 1e-3]])
    res = scipy.optimize.minimize(lambda z: z[-1], z0, method="SLSQP", jac=lambda z: np.r_[np.zeros(nx), 1.0],
                                  constraints=[{"type": "ineq", "fun": cons, "jac": cons_jac}],
                                  bounds=_bounds_list(prob.structure) + [(-0.02, None)],
                                  options={"maxiter": prob.options.stabilize_iterations, "ftol": 1e-10})
    return res.x[:-1], int(res.nit)


def _solve_round(prob: _Problem, x0, mode, gamma_max, nu_max, weights):
    """One SLSQP run on the epigraph over the current active frequency sets (exact Jacobians)."""
    e = prob.evaluate(x0)
    use_g, use_n = prob.nz_inf > 0, prob.nz2 > 0
    g0 = max((sg.max() for sg in e["sigma"] if sg.size), default=1.0) if use_g else 1.0
    n0 = max(e["nu"]) if use_n else 1.0
    gs = g0 if math.isfinite(g0) and g0 > 1e-12 else 1.0
    ns = n0 if math.isfinite(n0) and n0 > 1e-12 else 1.0
    nx = x0.size
    it = nx + (1 if use_g else 0)          # index of tn

    def objective(z):
        if mode == "hinf":
            return z[nx]
        if mode == "h2":
            return z[it]
        return weights[0] * z[nx] ** 2 + weights[1] * z[it] ** 2

    def objective_jac(z):
        g = np.zeros(z.size)
        if mode == "hinf":
            g[nx] = 1.0
        elif mode == "h2":
            g[it] = 1.0
        else:
            g[nx], g[it] = 2 * weights[0] * z[nx], 2 * weights[1] * z[it]
        return g

    def epigraph(values, J, col, bound, z):
        """Rows t − value ≥ 0 (and bound − t ≥ 0) of the epigraph variable in column ``col``."""
        rows = [np.clip(z[col] - values, -1e3, 1e3)]
        jac = np.zeros((values.size, z.size))
        jac[:, :nx] = -J
        jac[:, col] = 1.0
        jacs = [jac]
        if bound is not None:
            rows.append(np.array([bound - z[col]]))
            jb = np.zeros((1, z.size))
            jb[0, col] = -1.0
            jacs.append(jb)
        return rows, jacs

    last = {}

    def parts(z):
        # SLSQP asks for the values and the Jacobian at the same point, one after the other
        if "z" in last and np.array_equal(last["z"], z):
            return last["parts"]
        x = z[:nx]
        e = prob.evaluate(x)
        c, J = prob.constraints(x)
        rows, jacs = [np.clip(c, -1e3, 1e3)], [np.hstack([J, np.zeros((J.shape[0], z.size - nx))])]
        if use_g:
            r, j = epigraph(np.concatenate(e["sigma"]) / gs, np.vstack(e["sigma_J"]) / gs, nx,
                            None if gamma_max is None else gamma_max / gs, z)
            rows += r
            jacs += j
        if use_n:
            r, j = epigraph(np.nan_to_num(np.array(e["nu"]) / ns, nan=1e3, posinf=1e3), np.vstack(e["nu_J"]) / ns,
                            it, None if nu_max is None else nu_max / ns, z)
            rows += r
            jacs += j
        last["z"], last["parts"] = np.array(z, copy=True), (np.concatenate(rows), np.vstack(jacs))
        return last["parts"]

    z0 = [x0]
    if use_g:
        z0.append([g0 / gs * 1.001 if math.isfinite(g0) else 1.0])
    if use_n:
        z0.append([n0 / ns * 1.001 if math.isfinite(n0) else 1.0])
    z0 = np.concatenate(z0)
    bounds = _bounds_list(prob.structure) + [(0.0, None)] * (z0.size - nx)

    res = scipy.optimize.minimize(objective, z0, jac=objective_jac, method="SLSQP",
                                  constraints=[{"type": "ineq", "fun": lambda z: parts(z)[0],
                                                "jac": lambda z: parts(z)[1]}],
                                  bounds=bounds, options={"maxiter": prob.options.max_iterations, "ftol": 1e-10})
    x = res.x[:nx]
    if not np.all(np.isfinite(x)):
        return x0, int(res.nit)
    return x, int(res.nit)


def _worst(prob: _Problem, x, mode, weights):
    """Exact worst-case values at x: (objective, γ_wc, ν_wc, per-plant exact (γ, ω))."""
    exact = prob.exact_hinf(x) if prob.nz_inf else [(None, None)] * len(prob.plants)
    g = max(e[0] for e in exact) if prob.nz_inf else None
    nu = max(prob.evaluate(x)["nu"]) if prob.nz2 else None
    if mode == "hinf":
        obj = g
    elif mode == "h2":
        obj = nu
    else:
        obj = weights[0] * g * g + weights[1] * nu * nu
    return obj, g, nu, exact


def hinfstruct(plants, structure, nmeas, ncon, *, nz2=0, gamma_max=None, nu_max=None, weights=None,
               region=None, controller_gain_max=None, controller_gain_inputs=None, start=None, lmi_start=False,
               options: StructuredOptions | None = None) -> StructuredResult:
    """Fixed-structure controller minimizing the worst case over ``plants`` (see the module notes).

    Parameters
    ----------
    plants : control.StateSpace or list of them
        Generalized plants with outputs [z∞; z2; y] and inputs [w; u]; the same layout, all
        continuous or all discrete with one sample time.
    structure : int or Structure
        An integer n: a full n-state controller. Or a :class:`~flexsim.synthesis.Pid`,
        :class:`~flexsim.synthesis.UserStructure`, :class:`~flexsim.collocated.CollocatedStructure`.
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
    lmi_start : bool
        Full-order structures on one continuous plant: start from the LMI optimum
        (:func:`~flexsim.synthesis.hinfsyn_lmi` / ``h2syn_lmi``).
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
    weights = tuple(weights) if weights is not None else (1.0, 1.0)
    discrete = None not in dts
    structure = as_structure(structure, nmeas, ncon, discrete=discrete)
    if isinstance(region, (list, tuple)):
        if len(region) != len(plants):
            raise SynthesisError(f"hinfstruct: {len(region)} pole regions for {len(plants)} plants; give one region, "
                                 f"or one per plant")
        band = [DampingBand.from_region(r) for r in region]
    else:
        band = DampingBand.from_region(region)
    prob = _Problem(plants, structure, nmeas, ncon, nz_inf, nz2, band, controller_gain_max, options,
                    controller_gain_inputs)

    firsts = []
    if start is not None:
        x = structure.from_controller(start) if isinstance(start, control.StateSpace) else np.asarray(start, float)
        if x is None:
            raise SynthesisError(f"start controller: structure {structure.name!r} cannot represent it")
        firsts.append(x)
    if lmi_start:
        firsts.append(_lmi_start(plants, structure, nmeas, ncon, nz2, mode))
    rng = np.random.default_rng(options.seed)
    starts = firsts + [structure.initial(None)] + [structure.initial(rng) for _ in range(max(options.starts - 1, 0))]
    starts = starts[:max(options.starts, len(firsts))]

    best, log, iterations, rounds_done = None, [], 0, 0
    for k, x0 in enumerate(starts):
        try:
            x, it = _stabilize(prob, np.asarray(x0, float))
            iterations += it
            if prob.constraint_values(x).min() < -1e-6:
                log.append({"start": k, "outcome": "pole constraints not met",
                            "worst_violation": float(-prob.constraint_values(x).min())})
                continue
            prob.active = [np.zeros(0) for _ in prob.plants]
            prob._cache = (None, None)
            obj, g, nu, exact = _worst(prob, x, mode, weights)
            misses = 0
            for r in range(options.rounds):
                rounds_done += 1
                prob.refresh_active(x, [e[1] for e in exact])
                x_new, it = _solve_round(prob, x, mode, gamma_max, nu_max, weights)
                iterations += it
                x_new, obj_new, g_new, nu_new, exact_new = _backtrack(prob, x, obj, x_new, mode, weights)
                if options.progress:
                    options.progress(f"start {k + 1}, round {r + 1}: worst-case {mode} objective {obj_new:.6g}")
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
                if gain < options.tol:
                    break
            log.append({"start": k, "outcome": "ok", "objective": _finite(obj), "gamma": _finite(g),
                        "nu": _finite(nu)})
            if _bounds_ok(g, nu, gamma_max, nu_max) and (best is None or obj < best[1]):
                best = (x, obj)
        except (np.linalg.LinAlgError, ValueError, SynthesisError) as exc:
            log.append({"start": k, "outcome": f"failed: {exc}"})
    if best is None:
        raise SynthesisError(f"hinfstruct: no start reached a controller meeting the constraints on all "
                             f"{len(plants)} plants ({'; '.join(str(e) for e in log)})")
    return _verified(prob, plants, best[0], mode, nmeas, ncon, nz_inf, nz2, gamma_max, nu_max, iterations,
                     rounds_done, log, t0)


def _backtrack(prob, x, obj, x_new, mode, weights, halvings=6):
    """The SQP step, halved until the exact worst-case objective improves (the sampled
    frequencies may hide a peak the step created); the last try if none does."""
    step = x_new - x
    full = None
    for k in range(halvings + 1):
        xt = x + step * 0.5 ** k
        if prob.constraint_values(xt).min() < -1e-6:
            continue
        worst = _worst(prob, xt, mode, weights)
        if k == 0:
            full = worst
        if worst[0] < obj:
            return (xt,) + worst
    return (x_new,) + (full if full is not None else _worst(prob, x_new, mode, weights))


def _bounds_ok(g, nu, gamma_max, nu_max):
    ok = True
    if gamma_max is not None and g is not None:
        ok &= g <= gamma_max * (1 + 1e-6)
    if nu_max is not None and nu is not None:
        ok &= nu <= nu_max * (1 + 1e-6)
    return bool(ok)


def _lmi_start(plants, structure, nmeas, ncon, nz2, mode):
    from .lmi import h2syn_lmi, hinfsyn_lmi
    from .structures import FullOrder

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


def _verified(prob, plants, x, mode, nmeas, ncon, nz_inf, nz2, gamma_max, nu_max, iterations, rounds, log, t0):
    """Rebuild every closed loop with python-control and recompute what the result claims."""
    from .verify import h2_norm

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
        cl = P.lft(Ki, nu=ncon, ny=nmeas)
        ev = np.linalg.eigvals(np.asarray(cl.A)) if cl.nstates else np.zeros(0)
        s = ev if dt is None else np.log(ev.astype(complex)) / dt
        mre = float(s.real.max()) if s.size else -math.inf
        if not (np.all(np.isfinite(s)) and mre < 0):
            raise SynthesisError(f"hinfstruct: verification: the closed loop on plant {i} is not stable (largest "
                                 f"pole real part {mre:.3e} 1/s); the controller was not returned")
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
    gamma = max(gammas) if gammas else None
    nu = max(nus) if nus else None
    if not _bounds_ok(gamma, nu, gamma_max, nu_max):
        raise SynthesisError(f"hinfstruct: verification: worst-case norms (γ {gamma}, ν {nu}) exceed the bounds "
                             f"(γ ≤ {gamma_max}, ν ≤ {nu_max})")
    if prob.gain_max is not None:
        gain = prob.evaluate(x)["gain"]
        if gain.max() > prob.gain_max * (1 + 1e-3):
            raise SynthesisError(f"hinfstruct: verification: controller gain {gain.max():.4g} above the bound "
                                 f"{prob.gain_max:g}")
    return StructuredResult(K, Kc, np.asarray(x, float), prob.structure, gamma, nu, gammas, nus, max_re, min_z,
                            peaks, mode, iterations, rounds, log, time.perf_counter() - t0)
