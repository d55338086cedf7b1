"""Moves planned within the motor budget: the fastest rest-to-rest move of a given shape whose
torque, as the linear closed loop on the FEM model says (the controller, its reference shaping and
feedforward, the payload, the sample rate and delay), stays within the budget.

For a time-scaled path the rigid torque falls as 1/T² and the loop's torque with it, so the peak is
monotone in the move time T and a bisection finds the least T within the budget. The loop is
linearized at the move's start, halfway and at its target (the largest peak of the three counts);
along a large move the nonlinear arm's torques still differ somewhat, which ``margin`` (default
0.9 of the budget) leaves room for; the MuJoCo run clips at the budget itself either way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import SpecError

__all__ = ["PlannedMove", "plan_move"]


@dataclass(frozen=True)
class PlannedMove:
    """A planned move: the reference (shaped if the plan shapes), its feedforward (or None) and
    what the plan found.

    Attributes
    ----------
    reference : Reference or ShapedReference
    feedforward : RigidFeedforward or None
    move_time_s : float
        The base profile's planned duration.
    peak_torque_nm : float
        The linear loop's largest motor torque (feedback + feedforward) on that move.
    budget_nm : float
    iterations : int
    """

    reference: object
    feedforward: object
    move_time_s: float
    peak_torque_nm: float
    budget_nm: float
    iterations: int

    def to_dict(self):
        return {"move_time_s": self.move_time_s, "peak_torque_nm_linear": self.peak_torque_nm,
                "budget_nm": self.budget_nm, "iterations": self.iterations,
                "planned_on": "the linear sampled loop on the FEM at the move's start, halfway and target (its payload)"}


def _peak(spec, fems, Kd, reads_v_tip, start, target, T, profile, plan, K, rate_hz, delay_samples, settle_s):
    """The largest motor torque of the move over the loop linearized at each configuration of ``fems``."""
    from .linear_loop import simulate_sampled_loop
    from .mujoco_loop import Reference

    ref, ff = plan.apply(spec, K, Reference(start, target, profile, T), rate_hz, delay_samples)
    dt = 1.0 / rate_hz
    t = np.arange(int(round((ref.end_time_s + settle_s) / dt))) * dt
    tau_ff = np.zeros((len(t), 2)) if ff is None else ff(t)
    r = ref(t)
    peak = 0.0
    for _, fem in fems:               # rigid joint angles carry no stiffness: any model starts at ``start``
        _, _, tau = simulate_sampled_loop(fem, Kd, r, dt, start, reads_v_tip, disturbance=tau_ff,
                                          delay_samples=delay_samples)
        peak = max(peak, float(np.abs(tau + tau_ff).max()))
    return peak, ref, ff


def plan_move(spec, K, start_rad, target_rad, budget_nm, rate_hz=1000.0, delay_samples=0, profile="septic",
              two_dof=None, min_move_time_s=0.05, max_move_time_s=20.0, margin=0.9, settle_s=0.5, rtol=1e-3):
    """The fastest move from ``start_rad`` to ``target_rad`` within ``margin · budget_nm``.

    Parameters
    ----------
    spec : ArmSpec
        The arm as the controller knows it (its payload).
    K : control.StateSpace or ControllerMatrices
        The feedback controller (continuous, inputs e1, e2[, v_tip]).
    start_rad, target_rad : tuple of float
    budget_nm : float
        Each motor's torque limit (N·m).
    rate_hz : float
    delay_samples : int
    profile : {"septic", "quintic"}
        The move's shape, time-scaled.
    two_dof : TwoDof, optional
        The controller's reference shaping and feedforward (default: rigid feedforward, no shaper).
    min_move_time_s, max_move_time_s : float
        The range searched; a move needing more than ``max_move_time_s`` is refused.
    margin : float
        Fraction of the budget the linear loop may use.
    settle_s : float
        Time simulated after the reference ends (the feedback's torque then).
    rtol : float
        Relative precision of the planned time.

    Returns
    -------
    PlannedMove

    Raises
    ------
    SpecError
        If even ``max_move_time_s`` asks more than the budget, or the budget is not positive.
    """
    from .control_laws import LinearLaw
    from .fem import arm_fem
    from .two_dof import TwoDof

    if not budget_nm > 0:
        raise SpecError(f"torque budget {budget_nm!r} N·m: must be > 0 to plan a move within it")
    if profile not in ("septic", "quintic"):
        raise SpecError(f"planned profile {profile!r}: 'septic' or 'quintic' (a time-scaled rest-to-rest move)")
    plan = two_dof or TwoDof(feedforward="rigid")
    law = LinearLaw(K)
    law.reset(1.0 / rate_hz)
    # the loop linearized at the start, halfway and at the target: the plan holds along the path
    points = [tuple(np.asarray(start_rad) + f * (np.asarray(target_rad) - np.asarray(start_rad))) for f in (0, 0.5, 1)]
    fems = [(p, arm_fem(spec, p).state_matrices()) for p in points]
    limit = margin * budget_nm
    args = (spec, fems, law.matrices, law.reads_v_tip, tuple(start_rad), tuple(target_rad))
    rest = (profile, plan, K, rate_hz, delay_samples, settle_s)
    hi = max_move_time_s
    peak_hi, ref, ff = _peak(*args, hi, *rest)
    if peak_hi > limit:
        raise SpecError(f"no {profile} move from {start_rad} to {target_rad} rad within {budget_nm:g} N·m even in "
                        f"{max_move_time_s:g} s (the linear loop asks {peak_hi:.3g} N·m): the controller's own torque "
                        f"exceeds the budget; raise the budget")
    lo, n = min_move_time_s, 1
    peak_lo, ref_lo, ff_lo = _peak(*args, lo, *rest)
    if peak_lo <= limit:
        return PlannedMove(ref_lo, ff_lo, lo, peak_lo, float(budget_nm), 2)
    best = (hi, peak_hi, ref, ff)
    while hi - lo > rtol * hi:
        mid = np.sqrt(lo * hi)                         # torque ~ 1/T²: bisect in log time
        peak, ref, ff = _peak(*args, mid, *rest)
        n += 1
        if peak <= limit:
            hi, best = mid, (mid, peak, ref, ff)
        else:
            lo = mid
    T, peak, ref, ff = best
    return PlannedMove(ref, ff, float(T), peak, float(budget_nm), n + 1)
