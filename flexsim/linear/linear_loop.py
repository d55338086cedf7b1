"""The linear closed loop of an arm controller: continuous-time (the design's own view) and
sampled-data (what the MuJoCo runs do), both on the FEM plant, simulated exactly.
"""

from __future__ import annotations

import re

import numpy as np

from flexsim.linear.linear_sim import simulate_zoh, zoh_discretize

__all__ = ["closed_loop", "step_responses", "discretize_controller", "simulate_sampled_loop", "CHANNELS",
           "controller_channels", "controller_layout", "plant_outputs", "delayed_measurements", "measurement_matrices", "continuous_loop_matrix", "sampled_loop_matrix"]


#: The measured channels a controller may read after the tracking errors (e1, e2), by the FEM
#: output that models each: link 2's tip deflection (m), the strain-gauge bending strain at
#: each link's root (1), and a tip accelerometer's lateral acceleration on each link (m/s²).
CHANNELS = ("v_tip", "strain_root1", "strain_root2", "accel_tip1", "accel_tip2")


def controller_channels(K) -> tuple:
    """What a controller reads after the tracking error e = r − θ (its inputs 1–2): the names of
    its further inputs, each one of :data:`CHANNELS`; a three-input controller whose third input
    has no such name reads v_tip (the controllers written before the names were checked).

    Returns
    -------
    tuple of str
        () for a joint-only controller, ("v_tip",), ("strain_root1", "strain_root2"), …
    """
    from flexsim.errors import SpecError

    names = [str(n) for n in (getattr(K, "input_labels", None) or getattr(K, "inputs", None) or [])]
    if K.noutputs != 2 or K.ninputs < 2 or K.ninputs > 2 + len(CHANNELS):
        raise SpecError(f"controller has {K.ninputs} inputs and {K.noutputs} outputs: expected inputs (e1, e2[, "
                        f"measured channels: any of {', '.join(CHANNELS)}]) and outputs (tau1, tau2)")
    unnamed = len(names) != K.ninputs or all(re.fullmatch(r"u\[\d+\]", n) for n in names)   # python-control's own
    if unnamed:
        if K.ninputs == 2:
            return ()
        if K.ninputs == 3:
            return ("v_tip",)
        raise SpecError(f"controller with {K.ninputs} unnamed inputs: name them (e1, e2, then the channels it reads, "
                        f"any of {', '.join(CHANNELS)})")
    if names[:2] != ["e1", "e2"]:
        raise SpecError(f"controller inputs {names!r}: the first two must be e1, e2 (r − θ of the shoulder and the "
                        f"elbow, rad), in that order")
    extra = tuple(names[2:])
    if all(c in CHANNELS for c in extra) and len(set(extra)) == len(extra):
        return extra
    raise SpecError(f"controller inputs {names!r}: after e1, e2 each input must name a measured channel, one of "
                    f"{', '.join(CHANNELS)}, once")


def controller_layout(K):
    """What a controller reads after e = r − θ: :func:`controller_channels` (an empty tuple,
    falsy, for a joint-only controller)."""
    return controller_channels(K)


def plant_outputs(channels) -> tuple:
    """The FEM outputs a loop needs for a controller reading ``channels``: θ1, θ2, v_tip (always:
    the loop's tip signal), then the other channels in order."""
    return ("theta1", "theta2", "v_tip") + tuple(c for c in channels if c != "v_tip")


def measurement_matrices(C, channels):
    """Controller input y = Cm x + Rm r for a plant with outputs ``plant_outputs(channels)`` = C x
    (``channels`` True: the legacy v_tip reader)."""
    if channels is True:
        channels = ("v_tip",)
    if channels:
        outputs = plant_outputs(channels)
        rows = [outputs.index(c) for c in channels]
        return np.vstack([-C[:2], C[rows]]), np.vstack([np.eye(2), np.zeros((len(rows), 2))])
    return -C[:2], np.eye(2)


def delayed_measurements(Phi, Gam, Cm, C, delay_samples):
    """The sampled plant whose measurements reach the controller ``delay_samples`` late: a chain
    of the measured vectors m₁ … m_d after the plant state (m₁⁺ = Cm x, mᵢ⁺ = mᵢ₋₁), the
    controller reading m_d; (Φ', Γ', Cm', C') with C (the plant's outputs) padded."""
    d = int(delay_samples)
    if not d:
        return Phi, Gam, Cm, C
    n, ny = Phi.shape[0], Cm.shape[0]
    N = n + d * ny
    P = np.zeros((N, N))
    P[:n, :n] = Phi
    P[n:n + ny, :n] = Cm
    for i in range(1, d):
        P[n + i * ny:n + (i + 1) * ny, n + (i - 1) * ny:n + i * ny] = np.eye(ny)
    Cm2 = np.zeros((ny, N))
    Cm2[:, N - ny:] = np.eye(ny)
    return P, np.vstack([Gam, np.zeros((d * ny, Gam.shape[1]))]), Cm2, np.hstack([C, np.zeros((C.shape[0], d * ny))])


def closed_loop(arm, K):
    """r → [θ1, θ2, v_tip, τ1, τ2] for u = K(r − θ); ``arm`` has outputs (θ1, θ2, v_tip).

    Controllers that also measure v_tip (three inputs) get y = [r − θ; v_tip].
    """
    A, B, C = (np.asarray(M, float) for M in (arm.A, arm.B, arm.C))
    Cy, Dyr = measurement_matrices(C, controller_layout(K))
    Ak, Bk, Ck, Dk = (np.asarray(M, float) for M in (K.A, K.B, K.C, K.D))
    nk = Ak.shape[0]
    Acl = continuous_loop_matrix(A, B, Cy, (Ak, Bk, Ck, Dk))
    Bcl = np.vstack([B @ Dk @ Dyr, Bk @ Dyr])
    Ccl = np.vstack([np.hstack([C, np.zeros((3, nk))]), np.hstack([Dk @ Cy, Ck])])
    Dcl = np.vstack([np.zeros((3, 2)), Dk @ Dyr])
    import control

    return control.ss(Acl, Bcl, Ccl, Dcl, inputs=["r1", "r2"],
                      outputs=["theta1", "theta2", "v_tip", "tau1", "tau2"], name="closed_loop")


def continuous_loop_matrix(A, B, Cm, K):
    """State matrix of the continuous loop ẋ = A x + B u, u = Ck xk + Dk y, ẋk = Ak xk + Bk y with
    y = Cm x (+ the reference, which does not enter the state matrix); ``K`` = (Ak, Bk, Ck, Dk).
    The one assembly of the continuous closed loop (the linear twin's and the loop analysis')."""
    Ak, Bk, Ck, Dk = K
    return np.block([[A + B @ Dk @ Cm, B @ Ck], [Bk @ Cm, Ak]])


def sampled_loop_matrix(Phi, Gam, Cm, Kd, delay_samples=0):
    """Sample-to-sample state matrix of the ZOH plant (Φ, Γ) under the discrete controller
    Kd = (Ad, Bd, Cd, Dd) reading y = Cm x, with ``delay_samples`` (an integer ≥ 0) of computation
    delay: the torque computed at sample k is applied over [t_k+d, t_k+d+1), a chain of d held
    torques, the last one applied, after the plant and controller states."""
    from flexsim.errors import SpecError

    Ad, Bd, Cd, Dd = Kd
    d = int(delay_samples)
    if d < 0 or d != delay_samples:
        raise SpecError(f"delay_samples = {delay_samples!r}: a whole number of samples >= 0")
    if not d:
        return np.block([[Phi + Gam @ Dd @ Cm, Gam @ Cd], [Bd @ Cm, Ad]])
    n, nk, nu = Phi.shape[0], Ad.shape[0], Gam.shape[1]
    N = n + nk + d * nu
    M = np.zeros((N, N))
    M[:n, :n] = Phi
    M[:n, N - nu:] = Gam                                   # the oldest command is applied
    M[n:n + nk, :n], M[n:n + nk, n:n + nk] = Bd @ Cm, Ad
    M[n + nk:n + nk + nu, :n], M[n + nk:n + nk + nu, n:n + nk] = Dd @ Cm, Cd
    for i in range(1, d):                                  # the chain moves one sample along
        r = n + nk + i * nu
        M[r:r + nu, r - nu:r] = np.eye(nu)
    return M


def step_responses(arm, K, duration_s=3.0, dt_s=1e-3, amplitude_rad=1.0):
    """Each reference stepped separately (the paper's Fig. 5–8).

    Returns
    -------
    t : (K,) ; y : (2, K, 5)
        y[j] is the response to a step on r_j: columns θ1, θ2, v_tip, τ1, τ2 (deviations).
    """
    cl = closed_loop(arm, K)
    t = np.arange(int(round(duration_s / dt_s)) + 1) * dt_s
    ys = []
    for j in range(2):
        r = np.zeros((len(t), 2))
        r[:, j] = amplitude_rad
        _, y = simulate_zoh(cl, r, dt_s)
        ys.append(y)
    return t, np.array(ys)


def discretize_controller(K, rate_hz, method="tustin"):
    """Sampled controller x[k+1] = Ad x[k] + Bd y[k], u[k] = Cd x[k] + Dd y[k] (Tustin by default,
    which maps every stable controller pole inside the unit circle at any rate).

    ``K`` is anything with A, B, C, D (a ``control.StateSpace`` or a
    :class:`~flexsim.io.controller_files.ControllerMatrices`). Tustin is computed here, as
    ``scipy.signal.cont2discrete`` does it (the bilinear transform, α = 1/2), with numpy only, so a
    run need not import python-control or scipy; other methods go through ``control.c2d``.
    """
    A, B, C, D = (np.atleast_2d(np.asarray(M, float)) for M in (K.A, K.B, K.C, K.D))
    dt = 1.0 / rate_hz
    if method != "tustin":
        import control

        Kd = control.c2d(control.ss(A, B, C, D), dt, method=method)
        return tuple(np.asarray(M, float) for M in (Kd.A, Kd.B, Kd.C, Kd.D))
    from flexsim.tustin import tustin

    return tustin(A, B, C, D, dt)


def simulate_sampled_loop(fem_ss, Kd, reference, dt_s, theta0, measure_v_tip=False, disturbance=None,
                          delay_samples=0, sensor_delay_samples=0):
    """The FEM plant (exact ZOH) under a sampled controller: the linear twin of a MuJoCo run.

    Parameters
    ----------
    fem_ss : control.StateSpace or :class:`~flexsim.model.fem.PlantMatrices`
        Outputs (θ1, θ2, v_tip) as deviations from ``theta0`` (A, B, C are used).
    Kd : tuple
        From :func:`discretize_controller`.
    measure_v_tip : bool or tuple of str
        What the controller reads after e (:func:`controller_channels`; True: v_tip); the plant's
        outputs are then :func:`plant_outputs` of it.
    reference : (K, 2)
        Absolute joint references (rad) at each sample.
    disturbance : (K, 2), optional
        External joint torques (N·m) held over each sample, added to the controller's.
    delay_samples : int
        d ≥ 0: the torque computed at sample k is applied over [t_k+d, t_k+d+1) (zero before).
    sensor_delay_samples : int
        The measurements reach the controller this many samples late (the reference does not).

    Returns
    -------
    theta : (K, 2) absolute; v_tip : (K,); tau : (K, 2) applied
    """
    Phi, Gam = zoh_discretize(np.asarray(fem_ss.A), np.asarray(fem_ss.B), dt_s)
    C = np.asarray(fem_ss.C)
    Ad, Bd, Cd, Dd = Kd
    n, nu = Phi.shape[0], Gam.shape[1]
    # The sampled loop is itself linear: y = C x, e = r − θ, meas = [e (; v_tip)],
    # u = Cd xk + Dd meas, xk⁺ = Ad xk + Bd meas, x⁺ = Φ x + Γ u  →  one matrix per sample
    # (sampled_loop_matrix). With d samples of delay the commands are states, a chain w1 … wd:
    # w1⁺ = u, wi⁺ = wi−1, x⁺ = Φ x + Γ wd.
    Cm, Rm = measurement_matrices(C, measure_v_tip)
    Phi, Gam, Cm, C = delayed_measurements(Phi, Gam, Cm, C, sensor_delay_samples)
    n = Phi.shape[0]
    U_x, U_k, U_r = Dd @ Cm, Cd, Dd @ Rm
    Acl = sampled_loop_matrix(Phi, Gam, Cm, Kd, delay_samples)
    if delay_samples:                       # the command enters the chain; the oldest one is applied
        Bcl = np.vstack([np.zeros((n, 2)), Bd @ Rm, U_r, np.zeros(((delay_samples - 1) * nu, 2))])
    else:
        Bcl = np.vstack([Gam @ U_r, Bd @ Rm])
    nx = Acl.shape[0]
    ref = np.asarray(reference) - np.asarray(theta0)
    xs = np.empty((len(ref), nx))
    x = np.zeros(nx)
    if disturbance is not None and np.any(disturbance):
        Bcl = np.hstack([Bcl, np.vstack([Gam, np.zeros((nx - n, nu))])])
        ref_in = np.hstack([ref, np.asarray(disturbance, float)])
    else:
        ref_in = ref
    for k in range(len(ref)):
        xs[k] = x
        x = Acl @ x + Bcl @ ref_in[k]
    y = xs[:, :n] @ C.T
    if delay_samples:
        u = xs[:, nx - nu:]
    else:
        u = xs[:, :n] @ U_x.T + xs[:, n:] @ U_k.T + ref @ U_r.T
    return y[:, :2] + np.asarray(theta0), y[:, 2], u
