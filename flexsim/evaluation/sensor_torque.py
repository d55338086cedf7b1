"""What each evaluated controller's motors do with the sensors' noise: the RMS torque per joint
the suite arm's encoder noise (the suite's noisiest case), quantization and gauge noise cause, on
the linear sampled loop at the arm's own configuration (:func:`flexsim.linear.noise_torque.noise_torque_rms`)."""

from __future__ import annotations

__all__ = ["sensor_torques"]


def sensor_torques(controllers, suite):
    """One dict per controller: ``controller`` (its id), ``rms_nm`` (per joint, or None for a law
    with no linear form), ``noise_rad`` (the run noise used), ``rate_hz``."""
    from flexsim.io.controller_files import controller_id, read_controller
    from flexsim.linear.noise_torque import noise_torque_rms
    from flexsim.model.spec import load_arm_spec

    spec = load_arm_spec(suite.arm_spec)
    noise = max((c.noise_std_rad for c in suite.cases), default=0.0)
    rate = suite.cases[0].rate_hz if suite.cases else 1000.0
    out = []
    for c in controllers:
        K, _ = read_controller(c)
        rms = noise_torque_rms(spec, K, rate, run_noise_rad=noise)["rms_nm"] if hasattr(K, "A") else None
        out.append({"controller": controller_id(c), "rms_nm": rms, "noise_rad": noise, "rate_hz": rate})
    return out
