"""Collocated joint controllers: the PD baseline and the multi-model tuned design.

Joint angle and joint torque are collocated (τ·θ̇ is power), so a controller that is positive
real from θ to −τ keeps every mode of the continuous-time arm stable, damped or not, whatever
the payload, configuration or stiffness. The controllers here are sums of positive-real terms,
per joint::

    τᵢ = Kᵢ(s) eᵢ,   Kᵢ(s) = kpᵢ + Σₖ kₖ s / (s/pₖ + 1)      (e = r − θ)

- :func:`pd_controller` — one derivative term: the filtered PD of the paper's baseline.
- :func:`flexsim.design.collocated_tuning.tune_collocated` — several derivative (lead) terms per joint,
  their gains and poles tuned together on a set of full-order FEM plants sampled at the run's rate (exact ZOH, Tustin
  controller), to maximize the worst, over the set, of the decay rate of the slowest closed-loop
  pole and the damping of the poles nearest flexible modes 1–2 (each against its target). The
  model set spans θ2, payload and E: one linear controller for the whole workspace
  (multi-model, fixed-structure synthesis, as MATLAB's ``systune`` does over model arrays).

What limits such a design on the paper's arm is measured and stated in the README: with no rotor
inertia the joints see almost no inertia at high frequency, and at 1 kHz no collocated
controller is stable (the motor preset, ``models/two_link_motors.toml``, restores the roll-off).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np
import scipy.linalg

from flexsim.errors import SpecError
from flexsim.synthesis.structures import Structure

__all__ = ["JointGains", "CollocatedGains", "collocated_controller", "pd_controller", "CollocatedStructure"]


@dataclass(frozen=True)
class JointGains:
    """Kᵢ(s) = kp + Σ gains[k]·s/(s/poles[k] + 1) + Σ lowpass[k]/(s/lowpass_poles[k] + 1) for
    one joint (N·m/rad, N·m·s/rad, rad/s). The low-pass terms add stiffness below their corner
    only (tracking), the derivative terms damping up to theirs; every term is positive real."""

    kp_nm_rad: float
    derivative_nms_rad: tuple
    poles_rad_s: tuple
    lowpass_nm_rad: tuple = ()
    lowpass_poles_rad_s: tuple = ()

    def __post_init__(self):
        if len(self.lowpass_nm_rad) != len(self.lowpass_poles_rad_s):
            raise SpecError("low-pass gains and poles: one pole per low-pass term")
        if any(k < 0 for k in self.lowpass_nm_rad) or any(p <= 0 for p in self.lowpass_poles_rad_s):
            raise SpecError(f"low-pass terms {self.lowpass_nm_rad!r} N·m/rad at {self.lowpass_poles_rad_s!r} rad/s: "
                            f"gains must be >= 0 and poles > 0")
        vals = (self.kp_nm_rad, *self.derivative_nms_rad, *self.poles_rad_s, *self.lowpass_nm_rad,
                *self.lowpass_poles_rad_s)
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in vals):
            raise SpecError(f"gains {self}: every gain and pole must be a finite number")
        if self.kp_nm_rad <= 0:
            raise SpecError(f"kp = {self.kp_nm_rad!r} N·m/rad: must be > 0 (the rigid modes need stiffness)")
        if len(self.derivative_nms_rad) != len(self.poles_rad_s):
            raise SpecError("derivative gains and poles: one pole per derivative term")
        if any(k < 0 for k in self.derivative_nms_rad):
            raise SpecError(f"derivative gains {self.derivative_nms_rad!r}: must be >= 0 (negative damping)")
        if any(p <= 0 for p in self.poles_rad_s):
            raise SpecError(f"derivative poles {self.poles_rad_s!r} rad/s: must be > 0")

    def to_dict(self):
        return {"kp_nm_rad": self.kp_nm_rad, "derivative_nms_rad": list(self.derivative_nms_rad),
                "poles_rad_s": list(self.poles_rad_s), "lowpass_nm_rad": list(self.lowpass_nm_rad),
                "lowpass_poles_rad_s": list(self.lowpass_poles_rad_s)}

    @property
    def dc_stiffness_nm_rad(self):
        return self.kp_nm_rad + float(sum(self.lowpass_nm_rad))


@dataclass(frozen=True)
class CollocatedGains:
    shoulder: JointGains
    elbow: JointGains

    def to_dict(self):
        return {"shoulder": self.shoulder.to_dict(), "elbow": self.elbow.to_dict()}

    @classmethod
    def from_dict(cls, d):
        return cls(**{j: JointGains(d[j]["kp_nm_rad"], tuple(d[j]["derivative_nms_rad"]), tuple(d[j]["poles_rad_s"]),
                                    tuple(d[j].get("lowpass_nm_rad", ())), tuple(d[j].get("lowpass_poles_rad_s", ())))
                      for j in ("shoulder", "elbow")})


def _joint_matrices(g: JointGains):
    # k s/(s/p + 1) = k p − k p²/(s + p), and k/(s/b + 1) = k b/(s + b): one state per term.
    p = np.asarray(g.poles_rad_s, float)
    k = np.asarray(g.derivative_nms_rad, float)
    b = np.asarray(g.lowpass_poles_rad_s, float)
    kl = np.asarray(g.lowpass_nm_rad, float)
    A = np.diag(np.concatenate([-p, -b]))
    B = np.ones((len(p) + len(b), 1))
    C = np.concatenate([-k * p * p, kl * b])[None, :]
    D = np.array([[g.kp_nm_rad + float(np.sum(k * p))]])
    return A, B, C, D


def collocated_matrices(gains: CollocatedGains):
    """(A, B, C, D) of the decentralized controller (e1, e2) → (tau1, tau2), continuous."""
    mats = [_joint_matrices(g) for g in (gains.shoulder, gains.elbow)]
    return tuple(scipy.linalg.block_diag(*[m[i] for m in mats]) for i in range(4))


def collocated_controller(gains: CollocatedGains, name="K_collocated") -> control.StateSpace:
    """The decentralized controller (e1, e2) → (tau1, tau2) as a continuous state space."""
    A, B, C, D = collocated_matrices(gains)
    states = [name for j, g in (("shoulder", gains.shoulder), ("elbow", gains.elbow))
              for name in [f"{j}_d{k + 1}" for k in range(len(g.poles_rad_s))] +
              [f"{j}_lp{k + 1}" for k in range(len(g.lowpass_poles_rad_s))]]
    return control.ss(A, B, C, D, inputs=["e1", "e2"], outputs=["tau1", "tau2"], states=states, name=name)


def pd_controller(kp_nm_rad=(1.0, 1.0), kd_nms_rad=(0.05, 0.05), pole_rad_s=2000.0, name="K_pd"):
    """τ = kp e + kd s e/(s/pole + 1) per joint (the collocated filtered PD baseline)."""
    kp = np.broadcast_to(np.asarray(kp_nm_rad, float), (2,))
    kd = np.broadcast_to(np.asarray(kd_nms_rad, float), (2,))
    gains = CollocatedGains(*(JointGains(float(kp[i]), (float(kd[i]),), (float(pole_rad_s),)) for i in range(2)))
    return collocated_controller(gains, name=name), gains


# --- tuning on a set of sampled full-order plants ---------------------------------------------------

def _gains_from_x(x, terms):
    """Gains from log-parameters; ``terms`` = (derivative terms, low-pass terms) per joint."""
    nd, nl = terms
    v = np.exp(x)
    joints = []
    per = 1 + 2 * nd + 2 * nl
    for j in range(2):
        w = v[j * per:(j + 1) * per]
        d, lp = w[1:1 + 2 * nd], w[1 + 2 * nd:]
        joints.append(JointGains(float(w[0]), tuple(float(a) for a in d[0::2]), tuple(float(a) for a in d[1::2]),
                                 tuple(float(a) for a in lp[0::2]), tuple(float(a) for a in lp[1::2])))
    return CollocatedGains(*joints)


def _terms(g: CollocatedGains):
    t = (len(g.shoulder.poles_rad_s), len(g.shoulder.lowpass_poles_rad_s))
    if t != (len(g.elbow.poles_rad_s), len(g.elbow.lowpass_poles_rad_s)):
        raise SpecError("start gains: both joints need the same number of derivative and low-pass terms")
    return t


def _x_from_gains(g: CollocatedGains):
    x = []
    for j in (g.shoulder, g.elbow):
        x.append(j.kp_nm_rad)
        for k, p in zip(j.derivative_nms_rad, j.poles_rad_s):
            x += [k, p]
        for k, p in zip(j.lowpass_nm_rad, j.lowpass_poles_rad_s):
            x += [k, p]
    return np.log(np.asarray(x, float))


#: Starting point of the tuning: per joint a fast derivative term (damping of the flexible
#: modes, limited by the rotor inertia at the sample rate) and two slower lead terms (damping of
#: the rigid modes with a payload, at low frequency only).
DEFAULT_START = CollocatedGains(JointGains(1.0, (0.1, 0.2, 0.05), (5000.0, 150.0, 50.0)),
                                JointGains(1.0, (0.015, 0.1, 0.01), (20000.0, 10.0, 5.0)))


def _spread_start(terms, max_pole):
    """As many terms as asked: poles spread from below the cap down to 2 rad/s."""
    poles = tuple(float(p) for p in np.geomspace(0.9 * max_pole, 2.0, terms))
    return CollocatedGains(JointGains(1.0, tuple(0.2 / (1 + p / 50) for p in poles), poles),
                           JointGains(0.5, tuple(0.05 / (1 + p / 50) for p in poles), poles))


class CollocatedStructure(Structure):
    """The collocated multi-term controller as a :class:`~flexsim.synthesis.Structure`.

    Parameters are logarithms of kp and of each derivative term's gain and pole per joint (the
    order of :func:`_x_from_gains`), so every term stays positive real. Bounds carry the design
    rules: ``kp ≥ dc_stiffness_nm_rad`` (static stiffness against a load) and every derivative
    pole ``≤ max_pole_rad_s`` (no pole far above the sample rate: such a pole only adds noise gain).

    With ``tip_feedback`` the controller also reads v_tip (its third input, m) and adds, per joint,
    ``k_tip·s/(s/p_tip + 1)·v_tip`` (tip-rate feedback; k_tip signed, in N·m·s/m). With
    ``tip_rolloff_rad_s`` = q that term is also low-passed, ``·1/(s/q + 1)²``, and p_tip ≤ q: the
    tip feedback then acts on the slow payload dynamics only and leaves the flexible modes to the
    collocated terms (a non-collocated feedback that damps them depends on their shapes, which
    inertia at the joints changes).
    """

    def __init__(self, terms=3, dc_stiffness_nm_rad=0.33, max_pole_rad_s=2000.0, tip_feedback=False,
                 start: CollocatedGains = None, tip_rolloff_rad_s=None, lowpass_terms=0):
        self.terms = int(terms)
        self.lowpass = int(lowpass_terms)
        self.dc_min = float(dc_stiffness_nm_rad)
        self.max_pole = float(max_pole_rad_s)
        self.tip = bool(tip_feedback)
        self.nmeas = 3 if self.tip else 2
        self.ncon = 2
        self.per = 1 + 2 * self.terms + 2 * self.lowpass
        self.nparams = 2 * self.per + (4 if self.tip else 0)
        self.rolloff = None if tip_rolloff_rad_s is None else float(tip_rolloff_rad_s)
        if self.rolloff is not None and not (self.tip and math.isfinite(self.rolloff) and self.rolloff > 10.0):
            raise SpecError(f"tip_rolloff_rad_s {tip_rolloff_rad_s!r}: needs tip_feedback and a finite value > 10 rad/s")
        tip = (f", tip-rate feedback rolled off at {self.rolloff:g} rad/s" if self.rolloff
               else ", tip-rate feedback" if self.tip else "")
        lag = f", {self.lowpass} low-pass" if self.lowpass else ""
        self.name = f"collocated ({self.terms} derivative{lag} terms per joint{tip})"
        self.start = start

    def gains(self, x):
        return _gains_from_x(np.asarray(x, float)[:2 * self.per], (self.terms, self.lowpass))

    def tip_terms(self, x):
        """(k_tip per joint in N·m·s/m, p_tip per joint in rad/s), or None."""
        if not self.tip:
            return None
        t = np.asarray(x, float)[2 * self.per:]
        return (10.0 * t[0], 10.0 * t[1]), (float(np.exp(t[2])), float(np.exp(t[3])))

    def matrices(self, x):
        A, B, C, D = collocated_matrices(self.gains(x))
        if not self.tip:
            return A, B, C, D
        (k1, k2), (p1, p2) = self.tip_terms(x)
        n = A.shape[0]
        if self.rolloff:
            return self._rolled_off(A, B, C, D, (k1, k2), (p1, p2))
        A2 = scipy.linalg.block_diag(A, np.diag([-p1, -p2]))
        B2 = np.zeros((n + 2, 3))
        B2[:n, :2] = B
        B2[n:, 2] = 1.0
        C2 = np.hstack([C, np.diag([-k1 * p1 * p1, -k2 * p2 * p2])])
        D2 = np.hstack([D, [[k1 * p1], [k2 * p2]]])
        return A2, B2, C2, D2

    def _rolled_off(self, A, B, C, D, k, p):
        """Per joint k·p·s/(s + p)·q²/(s + q)² from v_tip: states (high-pass, two low-passes)."""
        q, n = self.rolloff, A.shape[0]
        blocks, Bt, Ct = [], [], []
        for j in range(2):
            kp = k[j] * p[j]
            # x1' = −p x1 + v;  y1 = kp (v − p x1);  x2' = q (y1 − x2);  x3' = q (x2 − x3);  τ_j += x3
            blocks.append(np.array([[-p[j], 0.0, 0.0], [-q * kp * p[j], -q, 0.0], [0.0, q, -q]]))
            Bt.append(np.array([1.0, q * kp, 0.0]))
            c = np.zeros((2, 3))
            c[j, 2] = 1.0
            Ct.append(c)
        A2 = scipy.linalg.block_diag(A, *blocks)
        B2 = np.zeros((n + 6, 3))
        B2[:n, :2] = B
        B2[n:, 2] = np.concatenate(Bt)
        C2 = np.hstack([C] + Ct)
        D2 = np.hstack([D, np.zeros((2, 1))])
        return A2, B2, C2, D2

    def initial(self, rng=None):
        start = self.start or DEFAULT_START
        if _terms(start)[0] != self.terms:
            start = _spread_start(self.terms, self.max_pole)
        lag = [(0.05, float(b)) for b in np.geomspace(1.0, 10.0, self.lowpass)]
        g = CollocatedGains(*(JointGains(max(j.kp_nm_rad, self.dc_min * 1.05), j.derivative_nms_rad,
                                         tuple(min(p, 0.9 * self.max_pole) for p in j.poles_rad_s),
                                         (tuple(j.lowpass_nm_rad) + tuple(k for k, _ in lag))[:self.lowpass],
                                         (tuple(j.lowpass_poles_rad_s) + tuple(b for _, b in lag))[:self.lowpass])
                              for j in (start.shoulder, start.elbow)))
        x = _x_from_gains(g)
        if self.tip:
            p0 = math.log(min(300.0, 0.5 * self.rolloff) if self.rolloff else 300.0)
            x = np.concatenate([x, [0.0, 0.0, p0, p0]])
        if rng is not None:
            x = x + rng.normal(scale=0.3, size=x.size)
        lo, hi = CollocatedStructure.bounds(self)        # this structure's own (a subclass adds its terms)
        return np.clip(x, lo + 1e-9, hi - 1e-9)

    def bounds(self):
        lo, hi = [], []
        for _ in range(2):
            lo.append(math.log(self.dc_min))
            hi.append(math.log(100.0))
            for _ in range(self.terms):
                lo += [math.log(1e-6), math.log(0.5)]
                hi += [math.log(10.0), math.log(self.max_pole)]
            for _ in range(self.lowpass):         # lag terms: stiffness below a slow corner
                lo += [math.log(1e-6), math.log(0.05)]
                hi += [math.log(100.0), math.log(50.0)]
        if self.tip:
            lo += [-20.0, -20.0, math.log(10.0), math.log(10.0)]
            top = math.log(self.rolloff or self.max_pole)
            hi += [20.0, 20.0, top, top]
        return np.array(lo), np.array(hi)

    def describe(self, x):
        d = {"structure": self.name, "gains": self.gains(x).to_dict()}
        if self.tip:
            (k1, k2), (p1, p2) = self.tip_terms(x)
            d["tip_feedback"] = {"gain_nms_m": [float(k1), float(k2)], "pole_rad_s": [float(p1), float(p2)],
                                 **({"rolloff_rad_s": self.rolloff} if self.rolloff else {})}
        return d

    def controller(self, x, name="K_robust"):
        A, B, C, D = self.matrices(x)
        inputs = ["e1", "e2", "v_tip"] if self.tip else ["e1", "e2"]
        return control.ss(A, B, C, D, inputs=inputs, outputs=["tau1", "tau2"], name=name)

