"""Non-parametric identification from a rig log: the plant's frequency response from the torques
to the measured outputs, and its modes (frequency, damping) from the response's peaks.

The experiment is :func:`flexsim.identify.excitation.excitation`'s multisine added to a stabilizing
controller (closed loop): the torque a joint receives is the excitation *and* the controller's
reaction, so the response Y/U at one bin is not the plant's. The indirect method is: with the
excitation r known, the closed loop's responses T_yr = Y/R and T_ur = U/R are estimated at the
excited bins, and the plant's G = T_yr · T_ur⁻¹. The multisine puts joint 1 on the odd bins and
joint 2 on the even ones, so each bin gives one column of T_yr and T_ur; a pair of neighbouring
bins (k odd, k + 1 even, 1/T apart) gives both columns, taken at the pair's mean frequency — the
responses are smooth on that scale wherever a mode's half-power band spans several bins.

Why not ERA or N4SID: the multisine is periodic and leakage-free, so its DFT at the excited bins
is exact, the method needs no model order, and the indirect estimate is unbiased by the feedback
(a direct Y/U estimate is biased wherever the loop feeds noise back). Modes are read from the
peaks of |G| (parabolic interpolation of the frequency in log-magnitude, damping from the
half-power bandwidth): enough for well-separated, lightly damped flexible modes, which the arm's
are.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flexsim.errors import SpecError

__all__ = ["FrequencyResponse", "closed_loop_frf", "modal_peaks"]


@dataclass(frozen=True)
class FrequencyResponse:
    """The plant's response estimated at the excited bin pairs.

    Attributes
    ----------
    frequency_hz : ndarray (F,)
    response : ndarray (F, n_outputs, 2), complex
        Output per joint torque (the outputs' units per N·m).
    outputs : tuple of str
        The log columns the rows are.
    """

    frequency_hz: np.ndarray
    response: np.ndarray
    outputs: tuple


def closed_loop_frf(log, excitation_nm, outputs=("strain_root1", "strain_root2"), periods_skipped=1):
    """The plant's frequency response from the joint torques to ``outputs`` (indirect method).

    Parameters
    ----------
    log : RigLog
        The experiment's log (:mod:`flexsim.io.logs`): its ``tau1``, ``tau2`` are the torques applied.
    excitation_nm : ndarray (N, 2)
        The multisine added to the controller's torque (the plan's), sample for sample with the log.
    outputs : sequence of str
        Log columns to take as the plant's outputs.
    periods_skipped : int
        Leading periods dropped (the transient): the log must then hold whole periods; a
        multisine of T seconds repeated, or one period of it (``0``) for a log that starts at
        rest and settles fast against T.

    Returns
    -------
    FrequencyResponse
    """
    r = np.asarray(excitation_nm, float)
    n = len(log)
    if r.shape != (n, 2):
        raise SpecError(f"excitation of shape {r.shape}: one row per log sample ({n}) and one column per joint")
    missing = [o for o in outputs if o not in log.columns]
    if missing:
        raise SpecError(f"log has no column {missing[0]!r}; it holds {', '.join(log.columns)}")
    period = _period(r)
    start = periods_skipped * period
    whole = (n - start) // period
    if whole < 1:
        raise SpecError(f"log of {n} samples: no whole period of the excitation ({period} samples) after skipping "
                        f"{periods_skipped}")
    sl = slice(start, start + whole * period)

    def spectrum(x):                       # the periods averaged, then one DFT per period
        x = np.asarray(x, float)[sl].reshape(whole, period, *np.shape(x)[1:]).mean(axis=0)
        return np.fft.rfft(x, axis=0)

    R, U = spectrum(r), spectrum(np.column_stack([log.columns["tau1"], log.columns["tau2"]]))
    Y = spectrum(np.column_stack([log.columns[o] for o in outputs]))
    power = np.abs(R) ** 2
    on = [np.nonzero(power[:, j] > 1e-6 * power[:, j].max())[0] for j in (0, 1)]
    dt = float(log.sample_period_s)
    freqs, G = [], []
    for k1 in on[0]:
        k2 = k1 + 1
        if k2 not in set(on[1]):
            continue
        Tyr = np.column_stack([Y[k1] / R[k1, 0], Y[k2] / R[k2, 1]])
        Tur = np.column_stack([U[k1] / R[k1, 0], U[k2] / R[k2, 1]])
        try:
            G.append(Tyr @ np.linalg.inv(Tur))
        except np.linalg.LinAlgError:
            continue
        freqs.append((k1 + 0.5) / (period * dt))
    if len(freqs) < 3:
        raise SpecError("fewer than three excited bin pairs (joint 1 on bin k, joint 2 on k + 1): the excitation is "
                        "not flexsim's multisine, or its band is too narrow")
    return FrequencyResponse(np.array(freqs), np.array(G), tuple(outputs))


def _period(r):
    """The excitation's period in samples: the shortest shift that repeats it (the whole log if none)."""
    n = len(r)
    scale = np.abs(r).max() or 1.0
    for p in range(2, n // 2 + 1):
        if n % p == 0 and np.allclose(r[p:], r[:-p], atol=1e-9 * scale):
            return p
    return n


def modal_peaks(frf: FrequencyResponse, output=0, joint=0, count=2, min_hz=None):
    """The modes seen on one output's response to one joint's torque: the ``count`` largest local
    maxima of |G| above ``min_hz``, each with its frequency (parabolic interpolation in log-magnitude
    over the three bins about the peak) and its damping ratio from the half-power bandwidth
    (ζ ≈ Δf / (2 f), the −3 dB crossings interpolated linearly).

    Parameters
    ----------
    frf : FrequencyResponse
    output, joint : int
        The row (output) and column (torque) of the response.
    count : int
    min_hz : float, optional
        Ignore peaks below this (the rigid modes' roll-off).

    Returns
    -------
    list of (frequency_hz, damping_ratio)
        Ordered by frequency.
    """
    f = frf.frequency_hz
    mag = np.abs(frf.response[:, output, joint])
    lo = 0 if min_hz is None else int(np.searchsorted(f, min_hz))
    peaks = [i for i in range(max(lo, 1), len(f) - 1) if mag[i] > mag[i - 1] and mag[i] >= mag[i + 1]]
    peaks = sorted(sorted(peaks, key=lambda i: -mag[i])[:count])
    out = []
    for i in peaks:
        a, b, c = np.log(mag[i - 1:i + 2])
        denom = a - 2 * b + c
        shift = 0.5 * (a - c) / denom if denom else 0.0
        fp = f[i] + shift * 0.5 * (f[i + 1] - f[i - 1])
        half = mag[i] / math.sqrt(2)
        left = i
        while left > 0 and mag[left] > half:
            left -= 1
        right = i
        while right < len(f) - 1 and mag[right] > half:
            right += 1
        fl = np.interp(half, [mag[left], mag[left + 1]], [f[left], f[left + 1]]) if mag[left] <= half else f[left]
        fr = np.interp(half, [mag[right], mag[right - 1]], [f[right], f[right - 1]]) if mag[right] <= half else f[right]
        out.append((float(fp), float((fr - fl) / (2 * fp))))
    return out
