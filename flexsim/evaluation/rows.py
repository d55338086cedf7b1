"""What a case's row says: success (stable, settled in the band by the end, within the budget), the
settling time after the move, the residual and peak tip deflection, torques and energy."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["SETTLE_TOL_RAD"]

#: A joint is settled when its error stays below this (0.01°).
SETTLE_TOL_RAD = 1.7e-4


def _settle_time(t, err, after_s):
    """First time after ``after_s`` from which every joint error stays below the tolerance."""
    bad = np.nonzero(np.any(err >= SETTLE_TOL_RAD, axis=1) | (t < after_s))[0]
    if not bad.size:
        return float(t[0])
    return None if bad[-1] == len(t) - 1 else float(t[bad[-1] + 1])


def _row_values(case, r):
    """A case's row. A diverged run (:func:`flexsim.mujoco_arm.diverged`: a reset, NaN, runaway
    tip or joint) has ``diverged`` and ``diverged_at_s`` and no metrics: its truncated trace says
    nothing about how the controller moves the arm, and must not feed the report's worst columns."""
    ref, dist = r.reference_spec, r.options.disturbance
    limit = case.torque_limit_nm
    row = dict(error=None if r.stable else r.message, stable=bool(r.stable), diverged=not r.stable,
               diverged_at_s=None if r.stable else (float(len(r.time_s)) / case.rate_hz),
               reference_end_s=float(ref.end_time_s), reference_added_s=float(getattr(ref, "added_s", 0.0)),
               feedforward=r.feedforward is not None)
    if not r.stable:
        row.update(within_limits=False, time_at_limit_s=None, settled=False, settling_after_move_s=None,
                   final_error_rad=None, residual_tip_m=None, tip_peak_m=None, peak_torque_nm=None, energy_n2m2s=None,
                   linear_final_error_rad=None, success=False)
        return row
    err = np.abs(r.reference - r.theta)
    end = ref.end_time_s if dist is None else dist.start_s + dist.duration_s
    settle = _settle_time(r.time_s, err, end) if len(r.time_s) else None
    peak = float(np.abs(r.torque).max()) if len(r.torque) else math.nan
    row.update(
        # a real motor saturates: the run clips the torque at the budget; the row says how long
        # the torque sat there, and the case succeeds if the arm still settles, bounded
        within_limits=bool(limit is None or peak <= limit * (1 + 1e-9)),
        time_at_limit_s=(float(np.sum(np.any(np.abs(r.torque) >= 0.999 * limit, axis=1)) / case.rate_hz)
                         if limit is not None and len(r.torque) else 0.0),
        settled=settle is not None,
        settling_after_move_s=None if settle is None else settle - end,
        final_error_rad=float(err[-1].max()) if len(err) else None,
        residual_tip_m=float(np.abs(r.v_tip[r.time_s > end]).max()) if np.any(r.time_s > end) else None,
        tip_peak_m=float(np.abs(r.v_tip).max()) if len(r.v_tip) else None,
        peak_torque_nm=peak,
        energy_n2m2s=float(np.sum(r.torque**2) / case.rate_hz),
        linear_final_error_rad=(float(np.abs(r.reference[-1] - r.linear["theta"][-1]).max())
                                if r.linear else None))
    row["success"] = bool(row["stable"] and row["within_limits"] and row["settled"])
    return row
