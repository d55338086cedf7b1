"""Frequency-domain robustness of the sampled loop: disk margins, delay margin, and the
sensitivities S, T and KS.

The loop is the one :func:`flexsim.linear.loop_analysis.loop_matrices` closes: the exact zero-order hold
of the spec's full-order FEM plant (its own damping) under the Tustin-sampled controller, with
``delay_samples`` of computation delay, broken at the plant input (the two joint torques):

    L(z) = −z^{−d} K(z) G_y(z),      G_y(z) = C_m (zI − Φ)^{−1} Γ,

where y = C_m x is what the controller reads with r = 0 (−θ, and v_tip for a controller that reads
it), so that the loop is u = −L u in the usual negative-feedback sense and S = (I + L)^{−1}.

- **Disk margin** (balanced, skew 0, as :func:`control.disk_margins`): the largest α such that
  the loop stays stable for independent complex gain perturbations of each input channel within
  the disk of that size: α = 1 / max_ω μ(S − I/2), μ over a diagonal of complex scalars (in
  closed form for two channels; python-control computes it with SLICOT AB13MD). Its gain
  margin (dB) and phase margin (deg) follow as in python-control.
- **Delay margin**: the smallest extra delay, the same in both torque channels, that
  destabilizes: the loop has an eigenvalue λ(ω) of L on the unit circle, and τ = ((arg λ − π)
  mod 2π) / ω. The delay is continuous time (e^{−jωτ} inserted in the sampled loop): exact at
  whole samples, the usual interpolation between.
- **S, T, KS** from the reference r (rad) to the tracking error e, the joint angles θ, and the
  torques the controller commands (N·m/rad) — the singular-value plots of the nominal point.

Frequencies run over (0, π·rate] rad/s, log-spaced, with points added around every lightly
damped open-loop and closed-loop pole so that resonance peaks are not stepped over; every
crossing of the delay margin is refined by bisection.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np

from flexsim.linear.linear_loop import controller_layout, discretize_controller, measurement_matrices, plant_outputs
from flexsim.linear.linear_sim import zoh_discretize

__all__ = ["LoopMargins", "SampledLoop", "sampled_loop", "loop_margins", "sensitivities", "nominal_sensitivities",
           "frequency_grid"]


@dataclass(frozen=True)
class LoopMargins:
    """Margins of one sampled loop at the plant input.

    Attributes
    ----------
    disk_margin : float
        α of the balanced multiloop disk margin (0 for an unstable loop).
    disk_gain_margin_db : float
        Gain change (±, dB) each input tolerates with the others, simultaneously.
    disk_phase_margin_deg : float
        Phase change (±, deg) each input tolerates, simultaneously.
    disk_frequency_rad_s : float
        Where the disk margin is smallest.
    delay_margin_s : float
        Smallest extra delay in both torque channels that destabilizes (inf: none does below
        the Nyquist frequency; 0 for an unstable loop).
    delay_frequency_rad_s : float
        The frequency of that crossing.
    rate_hz : float
    delay_samples : int
    """

    disk_margin: float
    disk_gain_margin_db: float
    disk_phase_margin_deg: float
    disk_frequency_rad_s: float
    delay_margin_s: float
    delay_frequency_rad_s: float
    rate_hz: float
    delay_samples: int

    @property
    def delay_margin_samples(self):
        return self.delay_margin_s * self.rate_hz

    def to_dict(self):
        out = {k: _finite(getattr(self, k)) for k in ("disk_margin", "disk_gain_margin_db", "disk_phase_margin_deg",
                                                       "disk_frequency_rad_s", "delay_margin_s",
                                                       "delay_frequency_rad_s")}
        out["delay_margin_samples"] = _finite(self.delay_margin_samples)
        return out


def _finite(x):
    return None if x is None or not math.isfinite(x) else float(x)


@dataclass(frozen=True)
class SampledLoop:
    """The pieces of one sampled loop, for frequency responses (see the module notes)."""

    plant: control.StateSpace        # τ → (θ1, θ2, v_tip), discrete (exact ZOH)
    measured: control.StateSpace     # τ → y = C_m x, discrete
    controller: control.StateSpace   # y → τ, discrete (Tustin)
    delay_samples: int
    rate_hz: float
    poles_s: np.ndarray              # open-loop plant poles (continuous), for the frequency grid

    def loop_response(self, omega):
        """L(e^{jωT}) at the plant input, shape (len(omega), 2, 2)."""
        G = _response(self.measured, omega)
        Kf = _response(self.controller, omega)
        zd = np.exp(-1j * omega * self.delay_samples / self.rate_hz)[:, None, None]
        return -zd * (Kf @ G)


def _response(sys, omega):
    """Frequency response (len(omega), outputs, inputs) of a discrete system at z = e^{jωT}.

    Complex Schur form A = U T Uᴴ, then one back substitution for all frequencies at once: as
    accurate as a dense solve per frequency (backward stable), about 20× faster here. (SLICOT
    TB05AD, behind python-control's frequency_response, loses digits near z = 1 on this plant:
    1e-5 relative on v_tip at 0.5 rad/s, where dense solves keep 1e-12.)
    """
    import scipy.linalg

    z = np.exp(1j * np.asarray(omega, float) * sys.dt)
    A, B, C, D = (np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    if not n:
        return np.broadcast_to(D.astype(complex), (z.size,) + D.shape).copy()
    T, U = scipy.linalg.schur(A.astype(complex), output="complex")
    Bt, Ct = U.conj().T @ B, C @ U
    X = np.empty((z.size, n, B.shape[1]), complex)
    for i in range(n - 1, -1, -1):                 # (zI − T) x = Bt, T upper triangular
        rhs = Bt[i][None, :] + np.einsum("j,fjm->fm", T[i, i + 1:], X[:, i + 1:, :])
        X[:, i, :] = rhs / (z - T[i, i])[:, None]
    return np.einsum("pj,fjm->fpm", Ct, X) + D


def sampled_loop(fem, K, rate_hz, delay_samples=0) -> SampledLoop:
    """The sampled loop of controller K on the FEM model ``fem`` at ``rate_hz``."""
    A, B, C = (np.asarray(M, float) for M in fem.state_matrices(plant_outputs(controller_layout(K))))
    dt = 1.0 / rate_hz
    Phi, Gam = zoh_discretize(A, B, dt)
    Cm, _ = measurement_matrices(C, controller_layout(K))
    Ad, Bd, Cd, Dd = discretize_controller(K, rate_hz)
    return SampledLoop(control.ss(Phi, Gam, C, 0, dt), control.ss(Phi, Gam, Cm, 0, dt),
                       control.ss(Ad, Bd, Cd, Dd, dt), int(delay_samples), float(rate_hz),
                       np.linalg.eigvals(A))


def frequency_grid(rate_hz, poles_s=(), points=1200, low_rad_s=0.05, per_pole=41):
    """Log-spaced (low, π·rate) plus ``per_pole`` points across ±8 half-power bandwidths of every
    pole (continuous s, 1/s) below Nyquist."""
    nyq = math.pi * rate_hz
    w = [np.geomspace(low_rad_s, nyq * (1 - 1e-9), points)]
    for p in np.asarray(poles_s, complex):
        wn = abs(p)
        if not (low_rad_s < wn < nyq) or p.imag <= 0:
            continue
        half = max(abs(p.real), 1e-4 * wn)
        w.append(np.clip(wn + half * np.linspace(-8, 8, per_pole), low_rad_s, nyq * (1 - 1e-9)))
    return np.unique(np.concatenate(w))


def _mu_diag2(M):
    """μ of 2×2 matrices M (..., 2, 2) over a diagonal of two complex scalars, in closed form.

    μ = min over D = diag(d, 1) of σ̄(D M D⁻¹) (exact for two blocks). det is invariant under the
    scaling and, at fixed det, σ̄ grows with the Frobenius norm, which is smallest at
    d² = |m21|/|m12|: F = |m11|² + |m22|² + 2|m12||m21|, σ̄² = (F + √(F² − 4|det M|²)) / 2.
    """
    a, b, c, e = M[..., 0, 0], M[..., 0, 1], M[..., 1, 0], M[..., 1, 1]
    F = np.abs(a) ** 2 + np.abs(e) ** 2 + 2 * np.abs(b) * np.abs(c)
    det2 = np.abs(a * e - b * c) ** 2
    return np.sqrt((F + np.sqrt(np.maximum(F * F - 4 * det2, 0.0))) / 2)


def _disk(alpha):
    """Disk-based gain (dB) and phase (deg) margins of a balanced disk of size α
    (python-control's formulas, skew 0)."""
    if alpha >= 2:
        return math.inf, 90.0
    g_min, g_max = (1 - alpha / 2) / (1 + alpha / 2), (1 + alpha / 2) / (1 - alpha / 2)
    gm = 20 * math.log10(min(1 / g_min, g_max))
    c = (1 + g_min * g_max) / (g_min + g_max)
    return gm, (math.degrees(math.acos(c)) if abs(c) < 1 else math.inf)


def _delay_of(lam, w):
    """Smallest τ ≥ 0 with λ e^{−jωτ} = −1 for |λ| = 1."""
    return ((np.angle(lam) - math.pi) % (2 * math.pi)) / w


def _unit_crossing(loop, w_lo, w_hi, which, rounds=3, points=17):
    """Where the ``which``-th eigenvalue (by modulus) of L crosses |λ| = 1 in [w_lo, w_hi]:
    ``rounds`` batched evaluations on ``points`` frequencies, each narrowing the bracket to the
    sign change, then linear interpolation. Returns (ω, λ)."""
    for _ in range(rounds):
        w = np.geomspace(w_lo, w_hi, points)
        lam = np.linalg.eigvals(loop.loop_response(w))
        f = np.sort(np.abs(lam), axis=1)[:, which] - 1.0
        k = np.nonzero((f[1:] > 0) != (f[:-1] > 0))[0]
        if not k.size:                     # the crossing moved out of the bracket: keep the ends
            break
        w_lo, w_hi = w[k[0]], w[k[0] + 1]
        f_lo, f_hi = f[k[0]], f[k[0] + 1]
    t = f_lo / (f_lo - f_hi) if k.size and f_lo != f_hi else 0.5
    w = float(w_lo + t * (w_hi - w_lo))
    lam = np.linalg.eigvals(loop.loop_response(np.array([w]))[0])
    return w, lam[np.argmin(np.abs(np.abs(lam) - 1.0))]


def loop_margins(loop: SampledLoop, closed_loop_poles_s=(), omega=None) -> LoopMargins:
    """Disk and delay margins of a (stable) sampled loop; see the module notes.

    Parameters
    ----------
    loop : SampledLoop
    closed_loop_poles_s : array_like
        Closed-loop poles (continuous equivalents, 1/s) to resolve around; optional.
    omega : array_like, optional
        Frequencies (rad/s) instead of :func:`frequency_grid`.
    """
    if omega is None:
        omega = frequency_grid(loop.rate_hz, np.concatenate([loop.poles_s, np.asarray(closed_loop_poles_s, complex)]))
    L = loop.loop_response(omega)
    S = np.linalg.inv(np.eye(2) + L)
    M = S - 0.5 * np.eye(2)
    mu = _mu_diag2(M)
    i = int(np.argmax(mu))
    alpha = 1.0 / mu[i]
    gm, pm = _disk(alpha)
    lam = np.linalg.eigvals(L)
    mags = np.sort(np.abs(lam), axis=1)
    best, w_best = math.inf, math.nan
    for which in range(mags.shape[1]):
        above = mags[:, which] > 1.0
        for k in np.nonzero(above[1:] != above[:-1])[0]:
            w, lam_k = _unit_crossing(loop, omega[k], omega[k + 1], which)
            tau = _delay_of(lam_k, w)
            if tau < best:
                best, w_best = float(tau), float(w)
    return LoopMargins(float(alpha), gm, pm, float(omega[i]), best, w_best, loop.rate_hz, loop.delay_samples)


def sensitivities(loop: SampledLoop, omega):
    """S (r → e), T (r → θ) and KS (r → the torque the controller commands) of the sampled loop,
    each (len(omega), 2, 2).

    Parameters
    ----------
    loop : SampledLoop
    omega : ndarray
        Frequencies, rad/s (up to π·rate).

    Notes
    -----
    With τ_applied = z^{−d} τ_cmd and the controller's first two inputs e = r − θ:
    (I + L) τ_cmd = K_e r, so KS = (I + L)^{−1} K_e, T = G_θ z^{−d} KS, S = I − T.
    """
    G = _response(loop.plant, omega)                 # τ → (θ1, θ2, v_tip)
    Kf = _response(loop.controller, omega)           # y → τ
    zd = np.exp(-1j * omega * loop.delay_samples / loop.rate_hz)[:, None, None]
    KS = np.linalg.solve(np.eye(2) + loop.loop_response(omega), Kf[:, :, :2])
    T = zd * (G[:, :2, :] @ KS)
    return {"S": np.eye(2) - T, "T": T, "KS": KS}


def nominal_sensitivities(spec, K, rate_hz, delay_samples=0, points=1500):
    """S, T and KS of K on the full-order FEM of ``spec`` at its own configuration, sampled at
    ``rate_hz``, from 0.01 Hz to Nyquist. Returns (frequencies in Hz, dict of responses)."""
    from flexsim.model.fem import arm_fem

    loop = sampled_loop(arm_fem(spec), K, rate_hz, delay_samples)
    omega = frequency_grid(rate_hz, loop.poles_s, points=points, low_rad_s=2 * math.pi * 0.01)
    return omega / (2 * math.pi), sensitivities(loop, omega)
