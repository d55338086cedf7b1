"""Excitation signals that identify an arm's flexible modes safely, and the experiment that plays
them: a torque added to a stabilizing controller's at a configuration (closed-loop
identification), checked against the torque budget and the joint range before a rig plays it.

Signals (per joint, sampled at the controller's rate, amplitudes in N·m):

- ``multisine``: a sum of sines on the frequency grid k/T of the experiment within a band,
  Schroeder phases (a low crest factor), scaled to the amplitude asked as its peak; the two joints
  get interleaved bins (joint 1 the odd, joint 2 the even ones), so one experiment separates the
  two inputs' responses at every excited frequency — a periodic signal with no leakage for an FRF;
- ``chirp``: a logarithmic sweep through the band, with 5 % cosine tapers at both ends; the
  joints swept one after the other (joint 1 in the first half, joint 2 in the second);
- ``prbs``: a maximum-length pseudo-random binary sequence (±amplitude) clocked at the band's
  upper edge, independent sequences per joint (different seeds of one length).

:func:`excitation` makes the signal; :func:`run_excitation` plays it on the MuJoCo arm beside the
controller and checks the budget and the range (refused, with the figures, where the run exceeds
them); :func:`write_plan` writes the plan a rig plays (time, the excitation torque per joint).
"""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from flexsim.errors import SpecError

__all__ = ["SIGNALS", "excitation", "run_excitation", "write_plan", "read_plan", "ExcitationRun"]

SIGNALS = ("multisine", "chirp", "prbs")


def excitation(kind, duration_s, rate_hz, band_hz, amplitude_nm, seed=0):
    """The excitation torques (N, 2) at the sample times ``k / rate_hz``.

    Parameters
    ----------
    kind : {"multisine", "chirp", "prbs"}
    duration_s : float
        Its length (s).
    rate_hz : float
        The controller's sample rate (Hz).
    band_hz : (float, float)
        The band to excite (Hz), below the Nyquist frequency.
    amplitude_nm : float or (float, float)
        The peak torque per joint (N·m).
    seed : int
        The PRBS sequences' seed (the multisine's phases are Schroeder's, the chirp has none).

    Returns
    -------
    ndarray (N, 2)
    """
    if kind not in SIGNALS:
        raise SpecError(f"excitation {kind!r}: one of {', '.join(SIGNALS)}")
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise SpecError(f"excitation duration {duration_s!r} s: a time > 0")
    lo, hi = (float(b) for b in band_hz)
    if not 0 < lo < hi < 0.5 * rate_hz:
        raise SpecError(f"excitation band {lo:g}–{hi:g} Hz: 0 < low < high < the Nyquist frequency "
                        f"{0.5 * rate_hz:g} Hz")
    amp = np.broadcast_to(np.asarray(amplitude_nm, float), (2,))
    if not np.all(np.isfinite(amp)) or np.any(amp < 0):
        raise SpecError(f"excitation amplitude {amplitude_nm!r} N·m: a torque >= 0 per joint")
    n = int(round(duration_s * rate_hz))
    t = np.arange(n) / rate_hz
    if kind == "multisine":
        out = _multisine(t, duration_s, lo, hi)
    elif kind == "chirp":
        out = _chirp(t, duration_s, lo, hi)
    else:
        out = _prbs(n, rate_hz, hi, seed)
    return out * amp


def _multisine(t, T, lo, hi):
    k = np.arange(max(1, math.ceil(lo * T)), math.floor(hi * T) + 1)
    if len(k) < 2:
        raise SpecError(f"excitation band {lo:g}–{hi:g} Hz holds fewer than two of the experiment's frequencies "
                        f"k/T (T = {T:g} s): widen the band or lengthen the experiment")
    out = np.zeros((len(t), 2))
    for j, bins in enumerate((k[k % 2 == 1], k[k % 2 == 0])):
        if not len(bins):
            continue
        m = np.arange(1, len(bins) + 1)
        phase = -np.pi * m * (m - 1) / len(bins)                  # Schroeder's: a low crest factor
        x = np.cos(2 * np.pi * np.outer(t, bins / T) + phase).sum(axis=1)
        out[:, j] = x / np.abs(x).max()
    return out


def _chirp(t, T, lo, hi):
    out = np.zeros((len(t), 2))
    half = T / 2
    for j in range(2):
        tau = t - j * half
        on = (tau >= 0) & (tau < half)
        r = np.log(hi / lo)
        phase = 2 * np.pi * lo * half / r * (np.exp(r * tau[on] / half) - 1)
        x = np.sin(phase)
        taper = np.minimum(1.0, np.minimum(tau[on], half - tau[on]) / (0.05 * half))
        out[on, j] = x * (0.5 - 0.5 * np.cos(np.pi * taper))
    return out


def _prbs(n, rate_hz, clock_hz, seed):
    """±1, a 15-bit maximum-length LFSR (x¹⁵ + x¹⁴ + 1) clocked at ``clock_hz``, per joint."""
    hold = max(1, int(round(rate_hz / clock_hz)))
    out = np.zeros((n, 2))
    for j in range(2):
        state = (seed * 7919 + 12345 * (j + 1)) % (2 ** 15 - 1) + 1
        bits = []
        for _ in range(n // hold + 1):
            bit = ((state >> 14) ^ (state >> 13)) & 1
            state = ((state << 1) | bit) & 0x7FFF
            bits.append(1.0 if bit else -1.0)
        out[:, j] = np.repeat(bits, hold)[:n]
    return out


class ExcitationRun:
    """The excitation played on MuJoCo: the run (:class:`flexsim.sim.mujoco_loop.RunResult`), the
    excitation torques, the largest joint excursion (rad) and torque (N·m) per joint."""

    def __init__(self, result, torques, excursion_rad, peak_torque_nm):
        self.result, self.torques = result, torques
        self.excursion_rad, self.peak_torque_nm = excursion_rad, peak_torque_nm


def run_excitation(spec, arm, controller, at_rad, torques, rate_hz, joint_range_rad, torque_budget_nm=None,
                   seed=0, noise_std_rad=0.0):
    """Play ``torques`` (N, 2) on top of ``controller`` holding the arm at ``at_rad`` on MuJoCo.

    Refused (:class:`~flexsim.errors.SpecError`, the figures in the message) if a joint leaves
    ``at_rad ± joint_range_rad`` or the torque exceeds ``torque_budget_nm`` (default: the spec's
    amplifiers), or if the run diverges: lower the amplitude.
    """
    from flexsim.sim.mujoco_loop import ClosedLoopRun, Reference, RunOptions, run_closed_loops, torque_limits

    torques = np.asarray(torques, float)
    n = len(torques)
    options = RunOptions(duration_s=n / rate_hz, rate_hz=rate_hz, seed=seed, noise_std_rad=noise_std_rad)

    def feed(t):
        k = np.clip(np.round(np.asarray(t) * rate_hz).astype(int), 0, n - 1)
        return torques[k]

    run = ClosedLoopRun(spec, arm, controller, Reference(tuple(at_rad), tuple(at_rad), "step", 0.0), options, feed)
    result = run_closed_loops([run], linear_twin=False)[0]
    if not result.stable:
        raise SpecError(f"the excitation destabilized the arm ({result.message}); lower the amplitude")
    excursion = np.abs(result.theta - np.asarray(at_rad)).max(axis=0)
    peak = np.abs(result.torque).max(axis=0)
    rng = np.broadcast_to(np.asarray(joint_range_rad, float), (2,))
    over = np.nonzero(excursion > rng)[0]
    if over.size:
        j = int(over[0])
        raise SpecError(f"the excitation moves joint {j + 1} {excursion[j]:.3g} rad from its configuration, beyond the "
                        f"joint range ±{rng[j]:.3g} rad: lower the amplitude (× {rng[j] / excursion[j]:.2g} or less) "
                        f"or allow a wider joint range")
    budget = torque_limits(torque_budget_nm, spec)
    if budget is not None:
        b = np.broadcast_to(np.asarray(budget, float), (2,))
        over = np.nonzero(peak > b * (1 + 1e-9))[0]
        if over.size:
            j = int(over[0])
            raise SpecError(f"the excitation with the controller asks {peak[j]:.3g} N·m of joint {j + 1}, beyond its "
                            f"{b[j]:.3g} N·m budget: lower the amplitude")
    return ExcitationRun(result, torques, excursion, peak)


def write_plan(path, torques, rate_hz, provenance):
    """The plan a rig plays: CSV of time (s) and the excitation torque per joint (N·m) to add to
    its controller's, written atomically; provenance in the first comment line."""
    import json

    from flexsim.atomic import atomic_path

    path = Path(path)
    if path.suffix != ".csv":
        raise SpecError(f"excitation plan {str(path)!r}: a plan is a .csv file")
    buf = io.StringIO()
    buf.write("# flexsim excitation plan: " + json.dumps(provenance, sort_keys=True, default=str) + "\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["time [s]", "excitation1 [N·m]", "excitation2 [N·m]"])
    for k, (a, b) in enumerate(np.asarray(torques, float)):
        w.writerow([repr(k / rate_hz), repr(float(a)), repr(float(b))])
    with atomic_path(path) as tmp:
        Path(tmp).write_text(buf.getvalue(), encoding="utf-8")
    return path


def read_plan(path):
    """A plan :func:`write_plan` wrote (or a rig's own in its format).

    Parameters
    ----------
    path : str or Path
        The plan's CSV: a header ``time [s], excitation1 [N·m], excitation2 [N·m]``, one row per
        sample at one rate.

    Returns
    -------
    (ndarray (N, 2), float, dict)
        The torques (N·m), the sample rate (Hz), the provenance of its first comment line.

    Raises
    ------
    SpecError
        In one line naming the row or the header at fault.
    """
    import json

    path = Path(path)
    if not path.is_file():
        raise SpecError(f"excitation plan {str(path)!r} not found; write one with flexsim.identify.excitation.write_plan (the CLI's excite)")
    text = path.read_text(encoding="utf-8")
    lines = text.splitlines()
    provenance = {}
    if lines and lines[0].startswith("# flexsim excitation plan: "):
        try:
            provenance = json.loads(lines[0][len("# flexsim excitation plan: "):])
        except ValueError:
            provenance = {}
    rows = list(csv.reader(ln for ln in lines if not ln.startswith("#")))
    header = ["time [s]", "excitation1 [N·m]", "excitation2 [N·m]"]
    if not rows or [h.strip() for h in rows[0]] != header:
        raise SpecError(f"excitation plan {str(path)!r}: the header must be {', '.join(header)}")
    values = []
    for i, row in enumerate(rows[1:], start=2):
        try:
            v = [float(x) for x in row]
        except ValueError:
            raise SpecError(f"excitation plan {str(path)!r} row {i}: {row!r} is not three numbers") from None
        if len(v) != 3 or not all(math.isfinite(x) for x in v):
            raise SpecError(f"excitation plan {str(path)!r} row {i}: {row!r} is not three finite numbers")
        values.append(v)
    if len(values) < 2:
        raise SpecError(f"excitation plan {str(path)!r}: fewer than two samples")
    a = np.array(values)
    dt = np.diff(a[:, 0])
    if not np.all(dt > 0) or np.ptp(dt) > 1e-6 * dt.mean():
        raise SpecError(f"excitation plan {str(path)!r}: the times do not step at one rate")
    return a[:, 1:], 1.0 / float(dt.mean()), provenance
