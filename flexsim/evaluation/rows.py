"""What a case's row says: success (stable, settled in the band by the end, within the budget), the
settling time after the move, the residual and peak tip deflection, torques and energy."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["SETTLE_TOL_RAD", "CaseRow"]


@dataclass(frozen=True, kw_only=True)
class CaseRow:
    """What one case of one controller came to: the one definition of a result row's fields
    (stored as strict JSON, one file per row; ``None`` where a value does not exist, e.g. every
    metric of a diverged run).

    Attributes
    ----------
    controller, controller_name, controller_file : str
        The controller's id (file stem or reference), the name its record gives, its file.
    case_id, family : str
    case_key : str or None
        What the row was computed from (:func:`flexsim.evaluation.runner.case_key`); set when stored.
    fast : bool
        MuJoCo's fast path (discrete integrator at 1 ms) instead of the accurate one.
    error : str or None
        Why the run failed (divergence, a bad controller or case), else None.
    stable, diverged : bool
        The run stayed bounded; it diverged (a reset, NaN, a runaway tip or joint).
    diverged_at_s : float or None
    success : bool
        Stable, settled and within the torque budget.
    settled, within_limits : bool
    settling_after_move_s : float or None
        From the end of the reference (or disturbance) until every joint stays within 0.01°.
    time_at_limit_s : float or None
        Time the torque sat at the case's budget (clipped).
    final_error_rad, linear_final_error_rad : float or None
        Largest joint error at the end, on MuJoCo and on the linear twin (FEM).
    residual_tip_m, tip_peak_m : float or None
        Largest tip deflection after the move, and over the run.
    peak_torque_nm : float or None
    energy_n2m2s : float or None
        ∫ ‖τ‖² dt.
    reference_end_s, reference_added_s : float or None
        When the (shaped) reference ends, and what shaping added.
    feedforward : bool or None
        A feedforward torque ran.
    wall_s : float or None
        Wall time per case of its batch.
    """

    controller: str
    controller_name: str
    controller_file: str
    case_id: str
    family: str
    fast: bool
    case_key: str | None = None
    error: str | None = None
    # outcome: success is stable and settled and within limits
    stable: bool = False
    diverged: bool = False
    diverged_at_s: float | None = None
    success: bool = False
    settled: bool = False
    # times (s): settling after the move's end; the reference the controller followed (shaping adds time)
    settling_after_move_s: float | None = None
    reference_end_s: float | None = None
    reference_added_s: float | None = None
    # errors at the end of the run (rad) and the tip's motion (m)
    final_error_rad: float | None = None
    linear_final_error_rad: float | None = None
    residual_tip_m: float | None = None
    tip_peak_m: float | None = None
    # the torque budget and the effort
    time_at_limit_s: float | None = None
    within_limits: bool = False
    peak_torque_nm: float | None = None
    energy_n2m2s: float | None = None
    feedforward: bool | None = None
    wall_s: float | None = None

    def __post_init__(self):
        if self.success and not (self.stable and self.settled and self.within_limits):
            raise ValueError(f"row {self.controller}/{self.case_id}: success without stable, settled and within limits")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> "CaseRow":
        """A stored row, every field present and no other (else ValueError: a row of another
        version or someone else's file, to be computed again)."""
        names = {f.name for f in dataclasses.fields(cls)}
        if not isinstance(data, dict) or set(data) != names:
            got = set(data) if isinstance(data, dict) else set()
            raise ValueError(f"not a result row: missing {sorted(names - got)}, unknown {sorted(got - names)}")
        return cls(**data)

#: A joint is settled when its error stays below this (0.01°).
SETTLE_TOL_RAD = 1.7e-4


def _settle_time(t, err, after_s):
    """First time after ``after_s`` from which every joint error stays below the tolerance."""
    bad = np.nonzero(np.any(err >= SETTLE_TOL_RAD, axis=1) | (t < after_s))[0]
    if not bad.size:
        return float(t[0])
    return None if bad[-1] == len(t) - 1 else float(t[bad[-1] + 1])


def _row_values(case, r):
    """A case's row. A diverged run (:func:`flexsim.model.mujoco_arm.diverged`: a reset, NaN, runaway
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
