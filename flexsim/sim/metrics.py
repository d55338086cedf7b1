"""Performance metrics of a manoeuvre, from time-first arrays (same for linear and MuJoCo runs)."""

from __future__ import annotations

import numpy as np

__all__ = ["joint_metrics", "tip_metrics", "torque_metrics", "manoeuvre_metrics"]


def _first_crossing(t, y, level):
    idx = np.nonzero(y >= level)[0]
    if not idx.size:
        return None
    i = idx[0]
    if i == 0:
        return float(t[0])
    # Linear interpolation between the samples around the crossing.
    y0, y1 = y[i - 1], y[i]
    return float(t[i - 1] + (level - y0) / (y1 - y0) * (t[i] - t[i - 1])) if y1 != y0 else float(t[i])


def joint_metrics(t, y, start, target, settle_band=0.02):
    """Rise time (10–90 %), 2 % settling time, overshoot and steady-state error of one joint.

    Parameters
    ----------
    t : (K,) time (s); y : (K,) angle (rad); start, target : float (rad)

    Returns
    -------
    dict
        ``rise_time_s``, ``settling_time_2pct_s`` (None if never settled), ``overshoot_pct``,
        ``steady_state_error_rad`` (mean error over the last 5 % of the run), ``final_rad``.
    """
    t, y = np.asarray(t, float), np.asarray(y, float)
    step = target - start
    out = {"start_rad": float(start), "target_rad": float(target), "final_rad": float(y[-1])}
    tail = y[int(0.95 * len(y)):]
    out["steady_state_error_rad"] = float(target - tail.mean())
    if abs(step) < 1e-12:
        out.update(rise_time_s=None, settling_time_2pct_s=None, overshoot_pct=None,
                   peak_deviation_rad=float(np.abs(y - target).max()))
        return out
    frac = (y - start) / step
    t10, t90 = _first_crossing(t, frac, 0.1), _first_crossing(t, frac, 0.9)
    out["rise_time_s"] = None if t10 is None or t90 is None else t90 - t10
    out["overshoot_pct"] = float(max(0.0, 100 * (frac.max() - 1)))
    outside = np.nonzero(np.abs(frac - 1) > settle_band)[0]
    if not outside.size:
        out["settling_time_2pct_s"] = float(t[0])
    elif outside[-1] == len(t) - 1:
        out["settling_time_2pct_s"] = None
    else:
        out["settling_time_2pct_s"] = float(t[outside[-1] + 1])
    return out


def tip_metrics(t, v_tip, settle_time_s=None):
    """Tip deflection: peak and RMS during the move, and residual vibration after ``settle_time_s``
    (the time the reference stops moving), in m."""
    t, v = np.asarray(t, float), np.asarray(v_tip, float)
    out = {"peak_m": float(np.abs(v).max()), "rms_m": float(np.sqrt(np.mean(v**2)))}
    if settle_time_s is not None and np.any(t > settle_time_s):
        after = v[t > settle_time_s]
        out["residual_peak_m"] = float(np.abs(after).max())
        out["residual_rms_m"] = float(np.sqrt(np.mean(after**2)))
    else:
        out["residual_peak_m"] = out["residual_rms_m"] = None
    return out


def torque_metrics(t, tau):
    """Peak torque per joint (N·m) and control energy ∫ τᵀτ dt (N²·m²·s)."""
    t, tau = np.asarray(t, float), np.asarray(tau, float)
    dt = np.diff(t, append=t[-1] + (t[-1] - t[-2] if len(t) > 1 else 0.0))
    return {"peak_nm": [float(x) for x in np.abs(tau).max(axis=0)],
            "energy_n2m2s": float(np.sum((tau**2).sum(axis=1) * dt))}


def manoeuvre_metrics(t, theta, v_tip, tau, start, target, reference_end_s):
    """All of the above for a two-joint manoeuvre; keys ``theta1``, ``theta2``, ``tip``, ``torque``."""
    return {
        "theta1": joint_metrics(t, theta[:, 0], start[0], target[0]),
        "theta2": joint_metrics(t, theta[:, 1], start[1], target[1]),
        "tip": tip_metrics(t, v_tip, reference_end_s),
        "torque": torque_metrics(t, tau),
    }
