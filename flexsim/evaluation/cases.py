"""A case's run: its arm variant (cached), its reference and options, the controller's own
shaping, feedforward or planned move — what :mod:`.runner` batches and the Gymnasium environment
steps."""

from __future__ import annotations

import functools

from flexsim.evaluation.suite import Case

__all__ = ["case_run", "case_setting", "with_rig", "FAST_TIMESTEP_S"]

#: Physics timestep of an evaluation's fast path (MuJoCo ``discrete`` integrator; lowered to divide
#: the sample period): :mod:`.fast_path` checks it earns its place.
FAST_TIMESTEP_S = 1e-3


@functools.lru_cache(maxsize=32)
def _arm(spec_path, payload_kg, e_factor, beta, hub, armature_factor, fast, rig=None):
    from flexsim.model.mujoco_arm import MujocoArm
    from flexsim.model.spec import load_arm_spec

    spec = load_arm_spec(spec_path)
    if rig is not None:
        spec = with_rig(spec, rig)
    spec = spec.variant(spec.payload_mass_kg if payload_kg is None else payload_kg, e_factor, hub,
                       armature_factor, beta)
    options = {"integrator": "discrete", "timestep_s": FAST_TIMESTEP_S} if fast else {}
    return spec, MujocoArm.from_spec(spec, **options)


def with_rig(spec, rig_json):
    """The spec with a case's ``[sensors]`` / ``[actuators]`` keys (JSON text) replacing its own."""
    import json

    from flexsim.model.spec import arm_spec_as_dict, arm_spec_from_dict

    d = arm_spec_as_dict(spec)
    for section, body in json.loads(rig_json).items():
        d[section] = {**d.get(section, {}), **body}
    return arm_spec_from_dict(d, source=spec.source)


@functools.lru_cache(maxsize=8)
def _controller(path):
    from flexsim.io.controller_files import read_controller

    return read_controller(path)


def case_run(controller_path, case: Case, arm_spec_path, fast=False):
    """The :class:`flexsim.sim.mujoco_loop.ClosedLoopRun` of one case (its arm variant, controller, reference
    and options)."""
    from flexsim.io.controller_files import check_rate
    from flexsim.sim.friction_compensation import FrictionCompensation
    from flexsim.sim.mujoco_loop import ClosedLoopRun
    from flexsim.motion.planning import plan_move
    from flexsim.motion.two_dof import TwoDof

    K, record = _controller(str(controller_path))
    check_rate(record, case.rate_hz)
    spec, arm, ref, options = case_setting(case, arm_spec_path, fast)
    plan = TwoDof.from_record(record) if hasattr(K, "A") else TwoDof()
    ff = None
    known = _known_arm(str(arm_spec_path), case.payload_kg)    # the nominal arm with the case's payload
    if case.profile == "optimal":    # the fastest move within the budget, planned for this controller
        planned = plan_move(known, K, ref.start_rad, ref.target_rad, case.torque_limit_nm, case.rate_hz,
                            case.delay_samples, "septic", plan, min_move_time_s=case.move_time_s)
        ref, ff = planned.reference, planned.feedforward
    elif plan.active:
        ref, ff = plan.apply(known, K, ref, case.rate_hz, case.delay_samples)
    return ClosedLoopRun(spec, arm, K, ref, options, ff, FrictionCompensation.from_record(record))


@functools.lru_cache(maxsize=32)
def _known_arm(spec_path, payload_kg):
    """What a two-degree-of-freedom controller knows of a case's arm: the nominal spec, the payload."""
    from flexsim.model.spec import load_arm_spec

    spec = load_arm_spec(spec_path)
    return spec if payload_kg is None else spec.variant(payload_kg, 1.0)


def case_setting(case: Case, arm_spec_path, fast=False):
    """What a case is, controller aside: (arm spec variant, its MuJoCo arm, reference, run options).
    The evaluation and the Gymnasium environment (:mod:`flexsim.envs`) build a case's run from this."""
    from flexsim.sim.mujoco_loop import Reference, RunOptions, TorqueDisturbance

    spec, arm = _arm(str(arm_spec_path), case.payload_kg, case.e_factor, case.stiffness_damping_s,
                     case.hub_inertia_kg_m2, case.armature_factor, bool(fast), case.rig)
    dist = TorqueDisturbance(case.disturbance[0], case.disturbance[1], tuple(case.disturbance[2:])) \
        if case.disturbance else None
    options = RunOptions(duration_s=case.duration_s, rate_hz=case.rate_hz, noise_std_rad=case.noise_std_rad,
                         seed=case.seed, torque_limit_nm=case.torque_limit_nm, disturbance=dist,
                         delay_samples=case.delay_samples, shape_every=10**9)
    # an 'optimal' case is planned per controller (case_run); without one, its septic shape at the
    # family's move time stands in (the Gymnasium environment)
    ref = Reference(tuple(case.start_rad), tuple(case.target_rad),
                    "septic" if case.profile == "optimal" else case.profile, case.move_time_s)
    return spec, arm, ref, options
