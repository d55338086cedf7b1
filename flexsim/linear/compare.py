"""FEM against MuJoCo: natural frequencies, and the response to the same torque input.

The input is a smooth bang-bang pulse on both joints — a positive then a negative torque lobe,
``τ(t) = τ̂ · sin(2πt/T) · sin²(πt/T)`` for t < T — with zero net impulse and zero slope at both
ends, scaled so that the rigid arm would move each joint by ``amplitude_deg`` and stop. Its
smooth ends keep the undamped residual vibration small, so a 1 s comparison measures the models
rather than a phase drift of ringing modes. Both models get the torque held over each physics
timestep; the FEM model is discretized exactly (zero-order hold) at that step.

What the linear model cannot predict, and this comparison shows: after the pulse the nonlinear
arm keeps a residual joint velocity of second order in the amplitude (the Coriolis and
centrifugal impulses do not cancel), so its joints drift while the linear model's stop; the
tip deflection stays well predicted to much larger motions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from flexsim.errors import SpecError
from flexsim.model.fem import arm_fem, arm_shape
from flexsim.linear.linear_sim import simulate_zoh
from flexsim.model.mujoco_arm import MujocoArm

__all__ = ["ModeComparison", "ResponseComparison", "compare_modes", "pulse_torque", "compare_response",
           "sweep_amplitudes", "nrmse", "SWEEP_AMPLITUDES_DEG", "DEFAULT_AMPLITUDE_DEG"]

#: Default joint excursion of the pulse: well inside the linear range (see the module notes).
DEFAULT_AMPLITUDE_DEG = 0.02
#: Joint excursions of ``flexsim compare --sweep``.
SWEEP_AMPLITUDES_DEG = (0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0)


@dataclass(frozen=True)
class ModeComparison:
    fem_hz: np.ndarray
    mujoco_hz: np.ndarray

    @property
    def rel_err(self):
        """(MuJoCo − FEM) / FEM, per flexible mode."""
        return self.mujoco_hz / self.fem_hz - 1.0


def compare_modes(spec, arm: MujocoArm, fem=None, count=6) -> ModeComparison:
    """First ``count`` flexible frequencies of both models at the spec's initial angles."""
    fem = arm_fem(spec) if fem is None else fem
    lin = arm.linearize(fem.theta_rad)
    return ModeComparison(fem.modes.frequencies_hz[:count].copy(), lin.frequencies_hz[:count].copy())


def nrmse(actual, reference):
    """RMS of (actual − reference) over the RMS of the reference's excursion from its start."""
    actual, reference = np.asarray(actual), np.asarray(reference)
    scale = np.sqrt(np.mean((reference - reference[0]) ** 2))
    return float(np.sqrt(np.mean((actual - reference) ** 2)) / scale) if scale > 0 else float("nan")


def pulse_torque(fem, time_s, amplitude_deg, pulse_time_s):
    """Smooth bang-bang torque (samples, 2) that moves the rigid arm by ``amplitude_deg`` per joint."""
    t = np.asarray(time_s)
    if not pulse_time_s > 0:
        raise SpecError(f"pulse_time_s = {pulse_time_s!r}: must be > 0")
    lobe = np.where(t < pulse_time_s, np.sin(2 * np.pi * t / pulse_time_s) * np.sin(np.pi * t / pulse_time_s) ** 2, 0.0)
    # Rest-to-rest displacement of the rigid arm per unit torque: ∫∫ lobe = 3T²/(16π) (exact).
    displacement = 3.0 * pulse_time_s**2 / (16.0 * np.pi)
    j = [fem.coordinate_names.index("theta1"), fem.coordinate_names.index("theta2")]
    rigid_inertia = fem.M[np.ix_(j, j)]
    peak = rigid_inertia @ np.radians([amplitude_deg, amplitude_deg]) / displacement
    return np.outer(lobe, peak)


@dataclass(frozen=True)
class ResponseComparison:
    """Both models' responses to one pulse, sampled at ``time_s`` (time-first arrays)."""

    amplitude_deg: float
    time_s: np.ndarray
    torque: np.ndarray
    theta_fem: np.ndarray
    theta_mujoco: np.ndarray
    v_tip_fem: np.ndarray
    v_tip_mujoco: np.ndarray
    shape_fem: np.ndarray | None
    shape_mujoco: np.ndarray | None
    #: the root strain gauges' bending strain (K, 2), links 1 and 2 (FEM ``strain_root{k}``, the
    #: chain's extrapolated root curvature: :func:`flexsim.model.sensing.root_strain_weights`), through the
    #: spec's anti-alias filter if it has one
    strain_fem: np.ndarray | None = None
    strain_mujoco: np.ndarray | None = None

    @property
    def nrmse(self):
        out = {
            "theta1": nrmse(self.theta_mujoco[:, 0], self.theta_fem[:, 0]),
            "theta2": nrmse(self.theta_mujoco[:, 1], self.theta_fem[:, 1]),
            "v_tip": nrmse(self.v_tip_mujoco, self.v_tip_fem),
        }
        if self.strain_fem is not None:
            for k in range(2):
                out[f"strain_root{k + 1}"] = nrmse(self.strain_mujoco[:, k], self.strain_fem[:, k])
        return out

    @property
    def joint_excursion_deg(self):
        """Largest joint motion of the nonlinear arm from its start, per joint."""
        return np.degrees(np.abs(self.theta_mujoco - self.theta_mujoco[0]).max(axis=0))


def compare_response(spec, arm: MujocoArm, fem=None, amplitude_deg=DEFAULT_AMPLITUDE_DEG,
                     duration_s=1.0, pulse_time_s=0.2, record_dt_s=1e-3, shapes=True) -> ResponseComparison:
    """Apply the same pulse to the linear FEM model and to MuJoCo, from rest at the spec's angles.

    Parameters
    ----------
    record_dt_s : float
        Spacing of the returned samples (rounded to a whole number of physics steps).
    shapes : bool
        Also return both models' arm shapes at each returned sample.
    """
    if not duration_s > 0:
        raise SpecError(f"duration = {duration_s!r} s: must be > 0")
    if not np.isfinite(amplitude_deg) or amplitude_deg == 0:
        raise SpecError(f"amplitude = {amplitude_deg!r} deg: must be a finite, non-zero joint excursion")
    fem = arm_fem(spec) if fem is None else fem
    h = arm.timestep_s
    steps = int(round(duration_s / h))
    t = np.arange(steps) * h
    tau = pulse_torque(fem, t, amplitude_deg, pulse_time_s)
    traj = arm.simulate(tau, h, qpos0=arm.rest_qpos(fem.theta_rad))
    x, y = simulate_zoh(fem.state_space(("theta1", "theta2", "v_tip", "strain_root1", "strain_root2")), tau, h)
    strain_mj = _chain_strain(spec, arm, traj.qpos)
    every = max(1, int(round(record_dt_s / h)))
    sel = np.arange(0, steps, every)
    theta0 = np.asarray(fem.theta_rad)
    shape_fem = shape_mj = None
    if shapes:
        q = x[sel, :fem.ndof].copy()
        q[:, 0] += theta0[0]
        q[:, fem.coordinate_names.index("theta2")] += theta0[1]
        shape_fem = arm_shape(spec, q, fem.elements_per_link)
        shape_mj = traj.shape_xy[sel]
    return ResponseComparison(float(amplitude_deg), t[sel], tau[sel], y[sel, :2] + theta0, traj.theta[sel],
                              y[sel, 2], traj.v_tip[sel], shape_fem, shape_mj, y[sel, 3:5], strain_mj[sel])


def _chain_strain(spec, arm, qpos):
    """The root strain of both links of the chain for qpos rows (K, nq) → (K, 2), as the gauges
    read it (:mod:`flexsim.model.sensing`: the first two hinges of each link, through the spec's filter
    at every physics step)."""
    from flexsim.model.sensing import rig_sensors

    rig = rig_sensors(spec, arm, len(qpos), 0, arm.timestep_s, ("strain_root1", "strain_root2"))
    out = rig.strain(qpos)
    if rig.filter_alpha:
        y = out[0].copy()
        for j in range(len(out)):
            y += rig.filter_alpha * (out[j] - y)
            out[j] = y
    return out


def sweep_amplitudes(spec, arm, fem=None, amplitudes_deg=SWEEP_AMPLITUDES_DEG, progress=None, **kwargs):
    """:func:`compare_response` at each amplitude (no shapes); ``progress(i, n, amplitude)`` is
    called before each run."""
    fem = arm_fem(spec) if fem is None else fem
    out = []
    for i, a in enumerate(amplitudes_deg):
        if progress:
            progress(i, len(amplitudes_deg), a)
        out.append(compare_response(spec, arm, fem, a, shapes=False, **kwargs))
    return out
