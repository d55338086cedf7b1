"""The torque a rig's sensor noise and quantization cause: RMS per joint, on the sampled loop.

Each sensor's error is taken as white at the sample rate — an encoder's noise σ and its
quantization, uniform over one count q (variance q²/12, the standard model when the angle moves
over many counts per sample period or carries noise beyond a count); a gauge's noise — and
propagated through the closed loop of the controller and the spec's own full-order FEM plant (its
motor lag, friction, filter and delays) by the discrete Lyapunov equation::

    P = A P Aᵀ + Bₙ W Bₙᵀ,   E[τ τᵀ] = Cτ P Cτᵀ + Dτ W Dτᵀ

The torque is the one the motors apply (after the computation delay).
"""

from __future__ import annotations

import math

import numpy as np

from flexsim.model.fem import arm_fem
from flexsim.linear.linear_loop import (controller_layout, delayed_measurements, discretize_controller, measurement_matrices,
                          plant_outputs, sampled_loop_matrix)
from flexsim.linear.linear_sim import zoh_discretize

__all__ = ["sensor_noise_variances", "noise_torque_rms"]


def sensor_noise_variances(spec, channels, run_noise_rad=0.0):
    """Variance of each controller input's sensor error: the encoders (σ² of the run's and the
    spec's noise, plus q²/12 of the count), then each channel (a gauge's σ²; v_tip: 0, a perfect
    sensor)."""
    s = spec.sensors
    q = s.quantum_rad(spec.actuators)
    enc = [run_noise_rad ** 2 + s.encoder_noise_rad ** 2 + qi ** 2 / 12.0 for qi in q]
    return np.array(enc + [s.strain_noise ** 2 if c.startswith("strain") else
                           s.accelerometer_noise_m_s2 ** 2 if c.startswith("accel") else 0.0 for c in channels])


def noise_torque_rms(spec, K, rate_hz, delay_samples=0, run_noise_rad=0.0, theta_rad=None, fem=None):
    """RMS motor torque per joint (N·m) that the sensors' noise and quantization cause.

    Parameters
    ----------
    spec : ArmSpec
        The arm and its ``[sensors]`` (noise, counts, delay).
    K : control.StateSpace or ControllerMatrices
        Continuous controller (Tustin at ``rate_hz``).
    rate_hz : float
    delay_samples : int
        Computation delay.
    run_noise_rad : float
        A run's own encoder noise (``RunOptions.noise_std_rad``), added to the spec's.
    theta_rad : pair of float, optional
        The configuration (default: the spec's).
    fem : FemModel, optional

    Returns
    -------
    dict
        ``rms_nm`` (per joint), ``variances`` (per controller input) and ``stable``; an unstable
        loop has no stationary torque: ``rms_nm`` is inf.

    Examples
    --------
    >>> from flexsim.io.controller_files import CONTROLLERS_DIR, load_controller
    >>> from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec
    >>> K, _ = load_controller(CONTROLLERS_DIR / "pd.npz")
    >>> r = noise_torque_rms(load_arm_spec(MOTORS_ARM_SPEC_PATH), K, 1000.0, run_noise_rad=1e-4)
    >>> r["rms_nm"][0] > 0
    True
    """
    import scipy.linalg

    channels = controller_layout(K)
    fem = fem or arm_fem(spec, theta_rad)
    A, B, C = fem.state_matrices(plant_outputs(channels))
    Phi, Gam = zoh_discretize(np.asarray(A, float), np.asarray(B, float), 1.0 / rate_hz)
    Cm, _ = measurement_matrices(C, channels)
    Phi, Gam, Cm, _ = delayed_measurements(Phi, Gam, Cm, C, spec.sensors.delay_samples)
    Kd = discretize_controller(K, rate_hz)
    Ad, Bd, Cd, Dd = Kd
    Acl = sampled_loop_matrix(Phi, Gam, Cm, Kd, delay_samples)
    n, nk, nu, ny = Phi.shape[0], Ad.shape[0], Gam.shape[1], Cm.shape[0]
    W = np.diag(sensor_noise_variances(spec, channels, run_noise_rad))
    d = int(delay_samples)
    if d:
        Bn = np.vstack([np.zeros((n, ny)), Bd, Dd, np.zeros(((d - 1) * nu, ny))])
        Cu = np.zeros((nu, Acl.shape[0]))
        Cu[:, -nu:] = np.eye(nu)
        Du = np.zeros((nu, ny))
    else:
        Bn = np.vstack([Gam @ Dd, Bd])
        Cu = np.hstack([Dd @ Cm, Cd])
        Du = Dd
    stable = bool(np.abs(np.linalg.eigvals(Acl)).max() < 1.0)
    if not stable:
        return {"rms_nm": [math.inf] * nu, "variances": [float(v) for v in np.diag(W)], "stable": False}
    P = scipy.linalg.solve_discrete_lyapunov(Acl, Bn @ W @ Bn.T)
    var = np.diag(Cu @ P @ Cu.T + Du @ W @ Du.T)
    return {"rms_nm": [float(math.sqrt(max(v, 0.0))) for v in var], "variances": [float(v) for v in np.diag(W)],
            "stable": True}
