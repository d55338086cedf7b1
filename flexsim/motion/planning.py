"""Moves planned within the motor budget: the fastest rest-to-rest move of a given shape whose
torque, as the linear closed loop on the FEM model says (the controller, its reference shaping and
feedforward, the payload, the sample rate and delay), stays within the budget.

For a time-scaled path the rigid torque falls as 1/T² and the loop's torque with it, so the peak is
monotone in the move time T and a bisection finds the least T within the budget. Joint velocity and
acceleration budgets bound T from below in closed form (peak speed |Δθ|·s'max/T, acceleration
|Δθ|·s''max/T²; a shaper's positive impulses only average the profile, never raise its peaks). The loop is
linearized at the move's start, halfway and at its target (the largest peak of the three counts);
along a large move the nonlinear arm's torques still differ somewhat, which ``margin`` (default
0.9 of the budget) leaves room for; the MuJoCo run clips at the budget itself either way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexsim.errors import SpecError
from flexsim.motion.two_dof import TwoDof

__all__ = ["PlannedMove", "plan_move", "kinematic_move_time", "time_optimal_reference"]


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
    limited_by : str
        What set the move time: "torque", "velocity", "acceleration" or "shortest" (the least allowed).
    """

    reference: object
    feedforward: object
    move_time_s: float
    peak_torque_nm: float
    budget_nm: float
    iterations: int
    limited_by: str = "torque"

    def to_dict(self):
        return {"move_time_s": self.move_time_s, "peak_torque_nm_linear": self.peak_torque_nm,
                "budget_nm": self.budget_nm, "iterations": self.iterations, "limited_by": self.limited_by,
                "planned_on": "the linear sampled loop on the FEM at the move's start, halfway and target (its payload)"}


def _peak(spec, fems, Kd, reads_v_tip, start, target, T, profile, plan, K, rate_hz, delay_samples, settle_s):
    """The largest motor torque of the move over the loop linearized at each configuration of ``fems``."""
    from flexsim.linear.linear_loop import simulate_sampled_loop
    from flexsim.sim.mujoco_loop import Reference

    ref, ff = plan.apply(spec, K, Reference(start, target, profile, T), rate_hz, delay_samples)
    dt = 1.0 / rate_hz
    t = np.arange(int(round((ref.end_time_s + settle_s) / dt))) * dt
    tau_ff = np.zeros((len(t), 2)) if ff is None else ff(t)
    r = ref(t)
    peak = 0.0
    for _, fem in fems:               # rigid joint angles carry no stiffness: any model starts at ``start``
        _, _, tau = simulate_sampled_loop(fem, Kd, r, dt, start, reads_v_tip, disturbance=tau_ff,
                                          delay_samples=delay_samples,
                                          sensor_delay_samples=spec.sensors.delay_samples)
        peak = max(peak, float(np.abs(tau + tau_ff).max()))
    return peak, ref, ff


#: Peaks of the unit rest-to-rest profiles s(τ), τ ∈ [0, 1]: (max s', max |s''|).
PROFILE_PEAKS = {"quintic": (15.0 / 8.0, 10.0 / np.sqrt(3.0)), "septic": (35.0 / 16.0, 84.0 * np.sqrt(5.0) / 25.0)}


def _joint_limit(name, limit):
    """A joint budget as one value per joint, finite and > 0 (else a one-line SpecError)."""
    lim = np.broadcast_to(np.asarray(limit, float), (2,))
    if not np.all(np.isfinite(lim) & (lim > 0)):
        raise SpecError(f"{name} limit {limit!r}: must be finite and > 0 (one value, or one per joint)")
    return lim


def kinematic_move_time(start_rad, target_rad, profile="septic", velocity_limit_rad_s=None,
                        acceleration_limit_rad_s2=None):
    """(least move time in s, "velocity" | "acceleration" | None) of a time-scaled ``profile`` move
    whose every joint stays within the velocity and acceleration limits (scalars or one per joint)."""
    d = np.abs(np.asarray(target_rad, float) - np.asarray(start_rad, float))
    sv, sa = PROFILE_PEAKS[profile]
    best, which = 0.0, None
    for name, limit, need in (("velocity", velocity_limit_rad_s, lambda v: float(np.max(d * sv / v))),
                              ("acceleration", acceleration_limit_rad_s2, lambda a: float(np.sqrt(np.max(d * sa / a))))):
        if limit is None:
            continue
        T = need(_joint_limit(name, limit))
        if T > best:
            best, which = T, name
    return best, which


def time_optimal_reference(start_rad, target_rad, velocity_limit_rad_s, acceleration_limit_rad_s2):
    """The minimum-time rest-to-rest move under joint velocity and acceleration bounds (scalars or
    one per joint), both joints on one path: a trapezoidal velocity (bang-coast-bang acceleration).

    With D_v = max |Δθ|/v and D_a = max |Δθ|/a over the joints, a trapezoid accelerating for a
    fraction f of T needs T ≥ D_v/(1 − f) and T² ≥ D_a/(f(1 − f)); the least T has both equal,
    f = D_a/(D_v² + D_a), T = D_v/(1 − f) = D_v + D_a/D_v; where that f exceeds 1/2 the move is
    triangular, T = 2√D_a.

    Returns
    -------
    Reference
        ``profile="trapezoid"``, its ``move_time_s`` and ``accel_fraction``.
    """
    from flexsim.sim.mujoco_loop import Reference

    d = np.abs(np.asarray(target_rad, float) - np.asarray(start_rad, float))
    limits = [_joint_limit("velocity", velocity_limit_rad_s), _joint_limit("acceleration", acceleration_limit_rad_s2)]
    Dv, Da = float(np.max(d / limits[0])), float(np.max(d / limits[1]))
    if Da == 0.0:
        raise SpecError(f"start {tuple(start_rad)} and target {tuple(target_rad)}: the same, no move to plan")
    f = Da / (Dv * Dv + Da)
    if f >= 0.5:
        return Reference(tuple(start_rad), tuple(target_rad), "trapezoid", 2.0 * float(np.sqrt(Da)), 0.5)
    return Reference(tuple(start_rad), tuple(target_rad), "trapezoid", Dv / (1.0 - f), f)
def plan_move(spec, K, start_rad, target_rad, budget_nm, rate_hz=1000.0, delay_samples=0, profile="septic",
              two_dof=None, min_move_time_s=0.05, max_move_time_s=20.0, margin=0.9, settle_s=0.5, rtol=1e-3,
              velocity_limit_rad_s=None, acceleration_limit_rad_s2=None):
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
        The controller's reference shaping and feedforward (default, or a rule with neither: rigid
        feedforward, no shaper).
    min_move_time_s, max_move_time_s : float
        The range searched; a move needing more than ``max_move_time_s`` is refused.
    margin : float
        Fraction of the budget the linear loop may use.
    settle_s : float
        Time simulated after the reference ends (the feedback's torque then).
    rtol : float
        Relative precision of the planned time.
    velocity_limit_rad_s, acceleration_limit_rad_s2 : float or pair, optional
        Joint speed and acceleration budgets (every joint, or one each).

    Returns
    -------
    PlannedMove

    Raises
    ------
    SpecError
        If even ``max_move_time_s`` asks more than the budget, or the budget is not positive.

    Examples
    --------
    The fastest septic move of 0.3 rad on both joints within 0.2 N·m per joint:

    >>> import flexsim as fx
    >>> from flexsim.resources import CONTROLLERS_DIR
    >>> spec = fx.load_arm_spec(fx.MOTORS_ARM_SPEC_PATH)
    >>> K, _ = fx.load_controller(CONTROLLERS_DIR / "recommended.npz")
    >>> plan = fx.plan_move(spec, K, (0.0, 0.0), (0.3, 0.3), 0.2)
    >>> 0.2 < plan.move_time_s < 1.0, bool(plan.peak_torque_nm <= 0.2)
    (True, True)
    """
    from flexsim.linear.control_laws import LinearLaw
    from flexsim.model.fem import arm_fem
    from flexsim.linear.linear_loop import plant_outputs

    if not hasattr(K, "A"):
        raise SpecError("a planned move ('optimal') is planned on the linear loop; this controller is a control "
                        "law without a linear form")
    if not budget_nm > 0:
        raise SpecError(f"torque budget {budget_nm!r} N·m: must be > 0 to plan a move within it")
    if profile not in ("septic", "quintic"):
        raise SpecError(f"planned profile {profile!r}: 'septic' or 'quintic' (a time-scaled rest-to-rest move)")
    plan = two_dof if two_dof is not None and two_dof.active else TwoDof(feedforward="rigid")
    law = LinearLaw(K)
    law.reset(1.0 / rate_hz)
    # the loop linearized at the start, halfway and at the target: the plan holds along the path
    points = [tuple(np.asarray(start_rad) + f * (np.asarray(target_rad) - np.asarray(start_rad))) for f in (0, 0.5, 1)]
    fems = [(p, arm_fem(spec, p).state_matrices(plant_outputs(law.channels))) for p in points]
    limit = margin * budget_nm
    args = (spec, fems, law.matrices, law.channels, tuple(start_rad), tuple(target_rad))
    rest = (profile, plan, K, rate_hz, delay_samples, settle_s)
    hi = max_move_time_s
    peak_hi, ref, ff = _peak(*args, hi, *rest)
    if peak_hi > limit:
        raise SpecError(f"no {profile} move from {start_rad} to {target_rad} rad within {budget_nm:g} N·m even in "
                        f"{max_move_time_s:g} s (the linear loop asks {peak_hi:.3g} N·m): the controller's own torque "
                        f"exceeds the budget; raise the budget")
    T_kin, kin = kinematic_move_time(start_rad, target_rad, profile, velocity_limit_rad_s, acceleration_limit_rad_s2)
    if T_kin > max_move_time_s:
        raise SpecError(f"the {kin} limit asks a {T_kin:.3g} s move, longer than the {max_move_time_s:g} s searched")
    lo, n = max(min_move_time_s, T_kin), 1
    peak_lo, ref_lo, ff_lo = _peak(*args, lo, *rest)
    if peak_lo <= limit:
        return PlannedMove(ref_lo, ff_lo, lo, peak_lo, float(budget_nm), 2, kin if T_kin > min_move_time_s else "shortest")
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
