"""The collocated joint controller with strain-gauge feedback: what a rig that measures its
links' root strain (and no tip deflection) can run.

Per joint, the collocated terms of :class:`~flexsim.design.collocated.CollocatedStructure` on its own
error (positive real: they damp every mode whatever the arm), plus, from each link's root strain
εₖ, a rate term to both joints::

    τⱼ = Kⱼ(s) eⱼ + Σₖ gⱼₖ · s/(s/pₖ + 1) · εₖ

The root strain is the link's root bending moment over its section modulus — the torque the
link's flexure exerts on its joint — so its rate fed back to the joint torque damps the flexible
modes of each link directly, with little dependence on their shapes (which payload, E and the
configuration change); the high-pass leaves the static strain (a payload's, a gauge offset) alone.

With ``strain_filter_hz`` the controller low-passes each strain first, 1/(s/ω_f + 1) at that
corner (ω_f = 2π·f): its own roll-off, so the rate term's high-frequency gain g·p does not rest on
the gauges' analog anti-alias filter (a rig's, absent from an ideal arm's strain).

With ``lowpass_min_nm_rad`` each joint also has a low-pass stiffness term k/(s/b + 1) on its error
of at least that k: static stiffness beyond kp, for joints with Coulomb friction f, which stop
anywhere within f / (DC stiffness) of their target (:func:`friction_stiffness`).
"""

from __future__ import annotations

import math

import control
import numpy as np
import scipy.linalg

from flexsim.design.collocated import CollocatedStructure, collocated_matrices

__all__ = ["StrainStructure", "STRAIN_CHANNELS", "friction_stiffness"]

#: The channels the structure reads after (e1, e2).
STRAIN_CHANNELS = ("strain_root1", "strain_root2")

def friction_stiffness(spec, band_rad):
    """The DC stiffness per joint (N·m/rad) that breaks a joint with the spec's Coulomb friction
    away before its error falls below ``band_rad``: f / band."""
    return tuple(f / band_rad for f in spec.actuators.coulomb_nm)


#: Gains are parameterized in units of this (N·m·s per unit strain).
_GAIN_SCALE = 10.0


class StrainStructure(CollocatedStructure):
    """:class:`~flexsim.design.collocated.CollocatedStructure` reading ``strain_root1``,
    ``strain_root2`` too (module notes). Parameters: the collocated ones, then the four gains
    gⱼₖ (signed, in units of 10 N·m·s) and the logarithms of the two poles pₖ (rad/s)."""

    def __init__(self, terms=4, dc_stiffness_nm_rad=0.33, max_pole_rad_s=2000.0, start=None, lowpass_terms=0,
                 lowpass_min_nm_rad=None, strain_filter_hz=None):
        if lowpass_min_nm_rad is not None:
            lowpass_terms = max(1, lowpass_terms)
        super().__init__(terms, dc_stiffness_nm_rad, max_pole_rad_s, tip_feedback=False, start=start,
                         lowpass_terms=lowpass_terms)
        self.lowpass_min = None if lowpass_min_nm_rad is None else tuple(float(k) for k in lowpass_min_nm_rad)
        if strain_filter_hz is not None and not (math.isfinite(strain_filter_hz) and strain_filter_hz > 0):
            raise ValueError(f"strain_filter_hz = {strain_filter_hz!r}: a corner frequency in Hz, finite and > 0 "
                             f"(or None for no filter in the controller)")
        self.strain_filter_hz = None if strain_filter_hz is None else float(strain_filter_hz)
        self.nmeas = 4
        self.nparams = 2 * self.per + 6
        self.name = self.name[:-1] + ", root-strain-rate feedback)"

    def strain_terms(self, x):
        """(gains (2 joints × 2 links) in N·m·s per unit strain, poles per link in rad/s)."""
        t = np.asarray(x, float)[2 * self.per:]
        return _GAIN_SCALE * t[:4].reshape(2, 2), np.exp(t[4:6])

    def matrices(self, x):
        A, B, C, D = collocated_matrices(self.gains(x))
        g, p = self.strain_terms(x)
        n = A.shape[0]
        # g s/(s/p + 1) ε = g p ε − g p² x_ε with x_ε' = −p x_ε + ε: one state per link
        A2 = scipy.linalg.block_diag(A, np.diag(-p))
        B2 = np.zeros((n + 2, 4))
        B2[:n, :2] = B
        B2[n:, 2:] = np.eye(2)
        C2 = np.hstack([C, -g * p[None, :] ** 2])
        D2 = np.hstack([D, g * p[None, :]])
        if self.strain_filter_hz is None:
            return A2, B2, C2, D2
        # ε first through x_f' = ω_f (ε − x_f); the rate term reads x_f: its D becomes C's on x_f
        wf = 2 * math.pi * self.strain_filter_hz
        A3 = scipy.linalg.block_diag(A2, -wf * np.eye(2))
        A3[n:n + 2, n + 2:] = np.eye(2)
        B3 = np.zeros((n + 4, 4))
        B3[:n, :2] = B
        B3[n + 2:, 2:] = wf * np.eye(2)
        C3 = np.hstack([C2, D2[:, 2:]])
        D3 = np.hstack([D, np.zeros((2, 2))])
        return A3, B3, C3, D3

    def initial(self, rng=None):
        x = super().initial(None)
        x = np.concatenate([x, [0.0, 0.0, 0.0, 0.0, math.log(30.0), math.log(30.0)]])
        if rng is not None:
            x = x + rng.normal(scale=0.3, size=x.size)
        lo, hi = self.bounds()
        return np.clip(x, lo + 1e-9, hi - 1e-9)

    def bounds(self):
        lo, hi = super().bounds()
        if self.lowpass_min is not None:       # the first low-pass term of each joint: at least this stiffness
            for j, k in enumerate(self.lowpass_min):
                i = j * self.per + 1 + 2 * self.terms
                lo[i] = max(lo[i], math.log(k))
        return (np.concatenate([lo, [-100.0] * 4 + [math.log(1.0)] * 2]),
                np.concatenate([hi, [100.0] * 4 + [math.log(self.max_pole)] * 2]))

    def describe(self, x):
        g, p = self.strain_terms(x)
        return {"structure": self.name, "gains": self.gains(x).to_dict(),
                "strain_feedback": {"gain_nms": [[float(v) for v in row] for row in g],
                                    "pole_rad_s": [float(v) for v in p],
                                    **({} if self.strain_filter_hz is None else
                                       {"filter_hz": self.strain_filter_hz}),
                                    "reads": list(STRAIN_CHANNELS)}}

    def controller(self, x, name="K_robust"):
        A, B, C, D = self.matrices(x)
        return control.ss(A, B, C, D, inputs=["e1", "e2", *STRAIN_CHANNELS], outputs=["tau1", "tau2"], name=name)
