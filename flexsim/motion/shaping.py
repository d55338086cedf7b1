"""Input shapers designed from the loop that runs: the reference convolved with a few impulses
that cancel the residual vibration of the closed loop's lightly damped poles.

Pure functions and frozen data; the closed-loop engine only samples the shaped reference.

- :func:`zv`, :func:`zvd`, :func:`zvdd` (zero vibration, and zero derivatives of it: more robust
  to a frequency error, longer) and :func:`ei` (extra insensitive: the residual vibration at the
  design frequency held at ``v_tol`` with a flat maximum there, robust over a wider band) for one
  mode (natural frequency ω, damping ζ); :meth:`Shaper.convolve` for several modes.
- :func:`closed_loop_modes`: the oscillatory poles of the sampled loop (controller × the spec's
  full-order FEM at a configuration, with its payload) below the arm's first open-loop flexible
  mode — the closed-loop rigid modes whose ringing carries the links' bending past the end of a
  move; :func:`design_shaper` shapes for all of them.
- :class:`ShapedReference`: a :class:`flexsim.sim.mujoco_loop.Reference` convolved with a shaper (what
  ``flexsim run --shaper`` runs); its ``end_time_s`` includes the time the shaping adds.

The residual vibration of a unit impulse sequence on a mode (ω, ζ) after its last impulse, as a
fraction of one unshaped impulse's (Singer & Seering):
V = e^{−ζω t_N} |Σ A_i e^{(ζω + jω_d) t_i}|, ω_d = ω √(1 − ζ²) — :meth:`Shaper.residual`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flexsim.errors import SpecError

__all__ = ["Shaper", "zv", "zvd", "zvdd", "ei", "closed_loop_modes", "design_shaper", "ShapedReference"]


@dataclass(frozen=True)
class Shaper:
    """Impulses at ``times_s`` (the first at 0) with ``amplitudes`` summing to 1.

    Attributes
    ----------
    times_s, amplitudes : tuple of float
    kind : str
        "zv", "zvd", "zvdd", "ei" or "+"-joined for a convolution.
    modes : tuple of (float, float)
        The (ω in rad/s, ζ) each factor was designed for.
    """

    times_s: tuple
    amplitudes: tuple
    kind: str = "none"
    modes: tuple = ()

    @property
    def duration_s(self):
        """The time the shaper adds to a move."""
        return float(self.times_s[-1]) if self.times_s else 0.0

    def convolve(self, other: "Shaper") -> "Shaper":
        """The shaper that applies both (impulses at every sum of times, products of amplitudes)."""
        t = np.add.outer(self.times_s, other.times_s).ravel()
        a = np.multiply.outer(self.amplitudes, other.amplitudes).ravel()
        order = np.argsort(t, kind="stable")
        t, a = t[order], a[order]
        keep_t, keep_a = [], []
        for ti, ai in zip(t, a):                                  # merge coincident impulses
            if keep_t and abs(ti - keep_t[-1]) < 1e-12:
                keep_a[-1] += ai
            else:
                keep_t.append(float(ti))
                keep_a.append(float(ai))
        return Shaper(tuple(keep_t), tuple(keep_a), f"{self.kind}+{other.kind}", self.modes + other.modes)

    def residual(self, omega_rad_s, zeta):
        """Residual vibration of mode (ω, ζ) after the last impulse, relative to an unshaped
        impulse (module notes): 0 for a zero-vibration shaper at its own mode."""
        w = np.asarray(omega_rad_s, float)
        wd = w * math.sqrt(1 - zeta ** 2)
        t, a = np.asarray(self.times_s), np.asarray(self.amplitudes)
        s = np.sum(a[:, None] * np.exp((zeta * w[None] + 1j * wd[None]) * t[:, None]), axis=0) \
            if w.ndim else np.sum(a * np.exp((zeta * w + 1j * wd) * t))
        return np.exp(-zeta * w * t[-1]) * np.abs(s)

    def to_dict(self):
        return {"kind": self.kind, "times_s": list(self.times_s), "amplitudes": list(self.amplitudes),
                "modes": [{"omega_rad_s": w, "zeta": z} for w, z in self.modes], "added_s": self.duration_s}


def _check_mode(omega, zeta):
    if not (math.isfinite(omega) and omega > 0):
        raise SpecError(f"shaper mode frequency {omega!r} rad/s: must be a finite number > 0")
    if not 0 <= zeta < 1:
        raise SpecError(f"shaper mode damping {zeta!r}: an oscillatory mode has 0 <= zeta < 1")
    return math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2)), math.pi / (omega * math.sqrt(1 - zeta ** 2))


def zv(omega_rad_s, zeta) -> Shaper:
    """Zero vibration: 1/(1+K), K/(1+K) at 0 and half the damped period, K = e^{−ζπ/√(1−ζ²)}."""
    K, half = _check_mode(omega_rad_s, zeta)
    return Shaper((0.0, half), (1 / (1 + K), K / (1 + K)), "zv", ((float(omega_rad_s), float(zeta)),))


def zvd(omega_rad_s, zeta) -> Shaper:
    """Zero vibration and derivative: (1, 2K, K²)/(1+K)² at 0, T/2, T."""
    K, half = _check_mode(omega_rad_s, zeta)
    n = (1 + K) ** 2
    return Shaper((0.0, half, 2 * half), (1 / n, 2 * K / n, K * K / n), "zvd", ((float(omega_rad_s), float(zeta)),))


def zvdd(omega_rad_s, zeta) -> Shaper:
    """Zero vibration and two derivatives: (1, 3K, 3K², K³)/(1+K)³ at 0, T/2, T, 3T/2."""
    K, half = _check_mode(omega_rad_s, zeta)
    n = (1 + K) ** 3
    return Shaper(tuple(i * half for i in range(4)), (1 / n, 3 * K / n, 3 * K * K / n, K ** 3 / n), "zvdd",
                  ((float(omega_rad_s), float(zeta)),))


def ei(omega_rad_s, zeta, v_tol=0.05) -> Shaper:
    """Extra insensitive: three impulses at 0, T/2, T whose residual vibration at the design mode
    is ``v_tol`` with a flat maximum there (so it stays below ``v_tol`` over a band around it).
    Undamped: ((1+V)/4, (1−V)/2, (1+V)/4); damped: those two conditions solved numerically."""
    import scipy.optimize

    K, half = _check_mode(omega_rad_s, zeta)
    if not 0 < v_tol < 1:
        raise SpecError(f"EI shaper tolerance {v_tol!r}: between 0 and 1 (0.05 is usual)")
    times = (0.0, half, 2 * half)
    a0 = np.array([(1 + v_tol) / 4, (1 + v_tol) / 4])

    def shaper(x):
        return Shaper(times, (x[0], 1 - x[0] - x[1], x[1]), "ei", ((float(omega_rad_s), float(zeta)),))

    if zeta > 0:
        # V(ω) = v_tol and dV/dω = 0 at the design ω (times held at the damped half periods)
        def eqs(x):
            s, h = shaper(x), 1e-6 * omega_rad_s
            return [s.residual(omega_rad_s, zeta) - v_tol,
                    (s.residual(omega_rad_s + h, zeta) - s.residual(omega_rad_s - h, zeta)) / (2 * h) * omega_rad_s]
        sol = scipy.optimize.fsolve(eqs, a0, full_output=True)
        if sol[2] != 1:
            raise SpecError(f"EI shaper for ω = {omega_rad_s:g} rad/s, ζ = {zeta:g}: no solution ({sol[3]})")
        a0 = sol[0]
    return shaper(a0)


def closed_loop_modes(spec, K, rate_hz=1000.0, theta_rad=None, delay_samples=0, max_zeta=0.7):
    """(ω, ζ) of the oscillatory poles of the sampled loop on the spec's full-order FEM at
    ``theta_rad`` (default the spec's angles) below its first open-loop flexible mode, by
    frequency: the closed-loop rigid modes a rest-to-rest move leaves ringing."""
    from flexsim.model.fem import arm_fem
    from flexsim.linear.loop_analysis import analyze_loop

    fem = arm_fem(spec, theta_rad)
    a = analyze_loop(spec, K, rate_hz, theta_rad=theta_rad, fem=fem, delay_samples=delay_samples)
    if not a.stable:
        where = f" at {rate_hz:g} Hz" + (f" with a {delay_samples}-sample delay" if delay_samples else "")
        raise SpecError(f"the sampled loop{where} is unstable at that configuration (slowest pole "
                        f"{a.max_pole_real:+.3g} 1/s on the linear FEM): the arm would diverge, and there is "
                        f"nothing to shape for; run the controller at a rate its loop holds")
    with np.errstate(divide="ignore"):
        s = np.log(a.poles.astype(complex)) * rate_hz
    first_flex = float(fem.modes.omega_rad_s[0])
    s = s[np.isfinite(s) & (s.imag > 1e-6) & (np.abs(s) < first_flex)]
    modes = [(float(abs(p)), float(-p.real / abs(p))) for p in s]
    return sorted((m for m in modes if m[1] < max_zeta), key=lambda m: m[0])


def design_shaper(kind, modes) -> Shaper:
    """The ``kind`` shaper (a :data:`flexsim.motion_kinds.SHAPERS` name: zv, zvd, zvdd, ei, or one
    registered) for every mode (ω rad/s, ζ), convolved."""
    from flexsim.motion_kinds import SHAPERS

    if kind not in SHAPERS:
        raise SpecError(f"shaper {kind!r}: one of {', '.join(SHAPERS)} (or none)")
    if not modes:
        raise SpecError("no oscillatory closed-loop mode to shape for")
    design = SHAPERS[kind].load()
    out = None
    for w, z in modes:
        s = design(w, z)
        out = s if out is None else out.convolve(s)
    return out


@dataclass(frozen=True)
class ShapedReference:
    """A reference (:class:`flexsim.sim.mujoco_loop.Reference`) convolved with a :class:`Shaper`:
    r(t) = start + Σ A_i (r₀(t − t_i) − start), each term starting at its impulse."""

    base: object
    shaper: Shaper
    start_rad: tuple = field(init=False)
    target_rad: tuple = field(init=False)

    def __post_init__(self):
        object.__setattr__(self, "start_rad", tuple(self.base.start_rad))
        object.__setattr__(self, "target_rad", tuple(self.base.target_rad))

    @property
    def profile(self):
        return f"{self.base.profile}+{self.shaper.kind}"

    @property
    def move_time_s(self):
        return self.base.move_time_s

    @property
    def end_time_s(self):
        """When the shaped reference stops moving: the base's end plus the shaper's duration."""
        return float(self.base.end_time_s) + self.shaper.duration_s

    @property
    def added_s(self):
        return self.shaper.duration_s

    def derivatives(self, t):
        """(r, ṙ, r̈) at times ``t``: the base's, shifted and weighted by the impulses."""
        t = np.asarray(t, float)
        v, acc = np.zeros(t.shape + (2,)), np.zeros(t.shape + (2,))
        for ti, ai in zip(self.shaper.times_s, self.shaper.amplitudes):
            tau = t - ti
            on = tau >= 0
            if on.any():
                _, dv, da = self.base.derivatives(tau[on])
                v[on] += ai * dv
                acc[on] += ai * da
        return self(t), v, acc

    def __call__(self, t):
        t = np.asarray(t, float)
        a = np.asarray(self.start_rad)
        out = np.broadcast_to(a, t.shape + (2,)).copy()
        for ti, ai in zip(self.shaper.times_s, self.shaper.amplitudes):
            tau = t - ti
            on = tau >= 0
            if on.any():
                out[on] += ai * (self.base(tau[on]) - a)
        return out
