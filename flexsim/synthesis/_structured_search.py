"""The search of :func:`flexsim.synthesis.hinfstruct` over a plant set: the worst-case problem
(active frequencies, pole constraints, gain bound), the phase into the pole region, one SQP round,
the step checked on the exact norms."""

from __future__ import annotations

import math
import time

import control
import numpy as np
import scipy.linalg
import scipy.optimize

from flexsim.errors import SynthesisError

from flexsim.synthesis._structured_plant import _Plant, _freq_response, _freq_response_derivatives, _local_maxima
from flexsim.synthesis.structured_types import DampingBand, StructuredOptions
from flexsim.synthesis.structures import Structure, tustin


class OutOfBudget(Exception):
    """The time or evaluation cap of :class:`~flexsim.synthesis.StructuredOptions` was reached."""




class _Problem:
    def __init__(self, plants, structure: Structure, nmeas, ncon, nz_inf, nz2, band: DampingBand,
                 gain_max, options: StructuredOptions, gain_inputs=None, constraint_only=None):
        self.plants = [_Plant(P, nmeas, ncon, nz_inf, nz2, options.grid_points) for P in plants]
        # plants held to their pole regions only: no active frequencies, no H2 norm in the objective
        self.in_objective = [True] * len(plants) if constraint_only is None else [not c for c in constraint_only]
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
        self.deadline = math.inf                    # time.perf_counter() by which the search stops
        self.polish = False                         # end each start with Nelder–Mead on the exact norm
        self.certified = {}                         # start index → a lower bound on the optimum (Riccati)
        self._cache = (None, None)

    def charge(self):
        """Count one evaluation against the caps (:class:`OutOfBudget` past either)."""
        self.evaluations += 1
        cap = self.options.max_evaluations
        if cap is not None and self.evaluations > cap:
            raise OutOfBudget(f"the evaluation cap ({cap})")
        self.check_time()

    def check_time(self):
        if time.perf_counter() > self.deadline:
            raise OutOfBudget(f"the time cap ({self.options.time_limit_s:g} s)")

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
        self.charge()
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
            if self.nz2 and not self.in_objective[i]:
                res["nu"].append(0.0)
                res["nu_J"].append(np.zeros(np_))
            elif self.nz2:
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
            if not self.in_objective[i]:
                continue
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
        for p, counted in zip(self.plants, self.in_objective):
            if not counted:
                res.append((0.0, None))            # not in the objective: γ ≥ 0 adds nothing to the max
                continue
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


#: Parameters up to which a failed first phase is retried derivative-free (Nelder–Mead).
DERIVATIVE_FREE_MAX_PARAMS = 60


def _stabilize(prob: _Problem, x0):
    """Phase 1: drive every pole constraint to ≥ 0 (minimize the worst violation t), and check
    that it did. SLSQP on the epigraph stalls where the worst pole's gradient jumps (the spectral
    abscissa is not smooth: on COMPleib's DIS2 it stopped after two iterations at Re s = +1.26
    while random static gains stabilize the plant); a small structure is then moved by
    Nelder–Mead on the worst violation, which needs no gradient, and SLSQP finishes from there."""
    x, it = _stabilize_sqp(prob, x0)
    if prob.constraint_values(x).min() >= -1e-6 or x.size > DERIVATIVE_FREE_MAX_PARAMS:
        return x, it

    def violation(z):
        c = prob.constraint_values(z)
        return float(np.clip(-c.min(), -1.0, 1e3)) if np.all(np.isfinite(c)) else 1e3
    best = min((x0, x), key=violation)
    res = scipy.optimize.minimize(violation, best, method="Nelder-Mead",
                                  options={"maxfev": 400 * (x.size + 1), "xatol": 1e-10, "fatol": 1e-12})
    x2, it2 = _stabilize_sqp(prob, res.x)
    return (x2 if violation(x2) <= violation(res.x) else res.x), it + int(res.nit) + it2


def _stabilize_sqp(prob: _Problem, x0):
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
                                  callback=lambda z: prob.check_time(),
                                  options={"maxiter": prob.options.stabilize_iterations, "ftol": 1e-10})
    return res.x[:-1], int(res.nit)


def _epigraph_rows(values, J, col, bound, z, nx):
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


class _Epigraph:
    """The SQP model of one round: z = [x; t∞ (scaled γ); t2 (scaled ν)], minimize the mode's
    objective of (t∞, t2) subject to the pole and gain constraints and σ̄ ≤ t∞ at every active
    frequency of every plant (ν ≤ t2 for every plant)."""

    def __init__(self, prob: _Problem, x0, mode, gamma_max, nu_max, weights):
        self.prob, self.mode, self.weights = prob, mode, weights
        self.gamma_max, self.nu_max = gamma_max, nu_max
        e = prob.evaluate(x0)
        self.use_g, self.use_n = prob.nz_inf > 0, prob.nz2 > 0
        self.g0 = max((sg.max() for sg in e["sigma"] if sg.size), default=1.0) if self.use_g else 1.0
        self.n0 = max(e["nu"]) if self.use_n else 1.0
        self.gs = self.g0 if math.isfinite(self.g0) and self.g0 > 1e-12 else 1.0
        self.ns = self.n0 if math.isfinite(self.n0) and self.n0 > 1e-12 else 1.0
        self.nx = x0.size
        self.it = self.nx + (1 if self.use_g else 0)          # index of t2
        self._last = {}

    def objective(self, z):
        if self.mode == "hinf":
            return z[self.nx]
        if self.mode == "h2":
            return z[self.it]
        return self.weights[0] * z[self.nx] ** 2 + self.weights[1] * z[self.it] ** 2

    def objective_jac(self, z):
        g = np.zeros(z.size)
        if self.mode == "hinf":
            g[self.nx] = 1.0
        elif self.mode == "h2":
            g[self.it] = 1.0
        else:
            g[self.nx], g[self.it] = 2 * self.weights[0] * z[self.nx], 2 * self.weights[1] * z[self.it]
        return g

    def constraints(self, z):
        """(values, Jacobian) of every constraint row at z; SLSQP asks for both at the same point,
        one after the other, so the last is kept."""
        if "z" in self._last and np.array_equal(self._last["z"], z):
            return self._last["parts"]
        nx, prob = self.nx, self.prob
        x = z[:nx]
        e = prob.evaluate(x)
        c, J = prob.constraints(x)
        rows, jacs = [np.clip(c, -1e3, 1e3)], [np.hstack([J, np.zeros((J.shape[0], z.size - nx))])]
        if self.use_g:
            r, j = _epigraph_rows(np.concatenate(e["sigma"]) / self.gs, np.vstack(e["sigma_J"]) / self.gs, nx,
                                  None if self.gamma_max is None else self.gamma_max / self.gs, z, nx)
            rows += r
            jacs += j
        if self.use_n:
            r, j = _epigraph_rows(np.nan_to_num(np.array(e["nu"]) / self.ns, nan=1e3, posinf=1e3),
                                  np.vstack(e["nu_J"]) / self.ns, self.it,
                                  None if self.nu_max is None else self.nu_max / self.ns, z, nx)
            rows += r
            jacs += j
        self._last["z"], self._last["parts"] = np.array(z, copy=True), (np.concatenate(rows), np.vstack(jacs))
        return self._last["parts"]

    def start(self, x0):
        z0 = [x0]
        if self.use_g:
            z0.append([self.g0 / self.gs * 1.001 if math.isfinite(self.g0) else 1.0])
        if self.use_n:
            z0.append([self.n0 / self.ns * 1.001 if math.isfinite(self.n0) else 1.0])
        return np.concatenate(z0)


#: SQP iterations between two progress lines within a round.
PROGRESS_EVERY = 25


def _solve_round(prob: _Problem, x0, mode, gamma_max, nu_max, weights, label=""):
    """One SLSQP run on the epigraph over the current active frequency sets (exact Jacobians);
    ``options.progress`` hears of it every :data:`PROGRESS_EVERY` iterations (``label`` first)."""
    model = _Epigraph(prob, x0, mode, gamma_max, nu_max, weights)
    z0 = model.start(x0)
    bounds = _bounds_list(prob.structure) + [(0.0, None)] * (z0.size - model.nx)
    say, count = prob.options.progress, [0]

    def callback(z):
        count[0] += 1
        if say and count[0] % PROGRESS_EVERY == 0:
            say(f"{label}SQP iteration {count[0]}, {prob.evaluations} evaluations")
        prob.check_time()                        # an SQP iteration on many parameters takes seconds
    res = scipy.optimize.minimize(model.objective, z0, jac=model.objective_jac, method="SLSQP",
                                  constraints=[{"type": "ineq", "fun": lambda z: model.constraints(z)[0],
                                                "jac": lambda z: model.constraints(z)[1]}],
                                  bounds=bounds, callback=callback,
                                  options={"maxiter": prob.options.max_iterations, "ftol": 1e-10})
    x = res.x[:model.nx]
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


#: Nelder–Mead evaluations per parameter of the polish (:func:`_polish`).
POLISH_EVALUATIONS_PER_PARAM = 500

#: What the polish's Nelder–Mead sees at a point that breaks a constraint (finite: its simplex
#: tests subtract values).
_REFUSED = 1e300


def _polish(prob: _Problem, x, obj, g, nu, mode, gamma_max, nu_max, weights):
    """Nelder–Mead from x on the exact worst-case objective (SLICOT's norms), every plant's
    closed loop stable within the stability margin and the bounds held (a point that breaks them
    counts as +inf; the polish runs only where no pole region is asked for). Returns the best point
    (x, objective, γ, ν), never worse than x; the time and evaluation caps stop it early (each
    exact evaluation is charged), with the best point so far kept."""
    best = [np.array(x, float), obj, g, nu]
    margin = prob.options.stability_margin

    def stable(z):
        for p in prob.plants:
            ev = np.linalg.eigvals(p.loop(prob.controller(z, p.dt))[0])
            if ev.size:
                s = ev.real if p.dt is None else np.log(np.maximum(np.abs(ev), 1e-300)) / p.dt
                if s.max() > -margin:
                    return False
        return True

    def f(z):
        prob.charge()
        if not stable(z):
            return _REFUSED
        o, gz, nz, _ = _worst(prob, z, mode, weights)
        if not (math.isfinite(o) and _bounds_ok(gz, nz, gamma_max, nu_max)):
            return _REFUSED
        if o < best[1]:
            best[:] = [np.array(z, float), o, gz, nz]
        return o

    n = len(x)
    try:
        scipy.optimize.minimize(f, np.asarray(x, float), method="Nelder-Mead",
                                options={"maxfev": POLISH_EVALUATIONS_PER_PARAM * n, "xatol": 1e-10, "fatol": 0.0,
                                         "adaptive": n > 2})
    except OutOfBudget:
        pass
    return tuple(best)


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
