"""The field's usual yardstick: an LQG controller (LQR state feedback on a Kalman filter) of the arm.

Designed in discrete time on the sampled plant of the loop it will run in, so that nothing is
lost between design and run:

- the plant is the spec's FEM in modal form (rigid double integrators and the flexible modes
  with the FEM's own damping, :func:`flexsim.design.weighted.arm_plant`), at the spec's configuration,
  keeping every mode below four times the Nyquist frequency (those above barely alias back),
  held by a zero-order hold at the rate, with ``delay_samples`` of computation delay as held
  torques in the state;
- LQR: cost Σ (θ − r)ᵀ(θ − r)·q_θ² + (q_tip·v_tip)² + (τ/τ_scale)²; Kalman filter (current
  estimator without delay — the measurement of sample k used for the torque of sample k — and
  the predictor form with a delay, whose held torques are states): process noise a
  white torque of ``torque_noise_nm`` (N·m/√Hz) at each motor, measurement noise the encoders'
  ``encoder_noise_rad`` and, where the design reads them, the tip sensor's ``tip_noise_m`` and the
  root strain gauges' ``strain_noise`` (a rig without a tip sensor: ``channels=STRAIN_CHANNELS``);
  Riccati equations by scipy (checked against SLICOT through python-control's ``dlqr`` / ``dlqe``);
- the discrete controller reads the tracking error e = r − θ (and v_tip), and is stored as its
  exact inverse-Tustin continuous equivalent: the run's Tustin discretization at the design rate
  gives back the designed controller to rounding, so the loop the MuJoCo runs close at that rate
  is the loop designed. At any other rate it is an approximation (that is what the yardstick
  shows).

Quanser's flexible-link rigs default to this structure (LQR on joint angle and link deflection,
an observer for the rates).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import control
import numpy as np
import scipy.linalg

from flexsim.design.weighted import DesignSpec, arm_plant
from flexsim.errors import SpecError, SynthesisError
from flexsim.linear.linear_sim import delay_chain, zoh_discretize
from flexsim.tustin import inverse_tustin

__all__ = ["LqgWeights", "LqgDesign", "lqg_design", "lqg_controller", "synthesize_lqg"]


@dataclass(frozen=True)
class LqgWeights:
    """The LQG design's weights and noise levels (units in the names)."""

    theta_per_rad: float = 3.0          # LQR: per rad of joint-angle error
    tip_per_m: float = 20.0             # LQR: per m of link 2's tip deflection
    torque_scale_nm: float = 0.1        # LQR: the torque that costs as much as 1 rad of error
    torque_noise_nm: float = 0.01       # Kalman: white torque at each motor (N·m/√Hz)
    encoder_noise_rad: float = 1e-3     # Kalman: encoder noise (rad, per sample)
    tip_noise_m: float = 1e-4           # Kalman: tip deflection sensor noise (m, per sample)
    strain_noise: float = 1e-6          # Kalman: root strain gauge noise (strain, 1; per sample)

    def __post_init__(self):
        for name, value in self.__dict__.items():
            if not (math.isfinite(value) and value > 0):
                raise SpecError(f"LQG weight {name} = {value!r}: must be a finite number > 0")

    def to_dict(self):
        return dict(self.__dict__)


def _modes_kept(fem, rate_hz, flexible_modes):
    if flexible_modes is not None:
        return int(flexible_modes)
    return int(np.count_nonzero(fem.modes.omega_rad_s < 4 * math.pi * rate_hz))


def _dare_gain(A, B, Q, R, what):
    """The stabilizing solution X of the discrete Riccati equation and its gain
    (R + BᵀXB)⁻¹ BᵀXA. scipy's solver: on this plant (rigid modes at z = 1) its residual is
    1e-14 where SLICOT SG02AD's, through python-control's ``dlqr``, is 3e-8."""
    try:
        X = scipy.linalg.solve_discrete_are(A, B, (Q + Q.T) / 2, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise SynthesisError(f"LQG: the {what} Riccati equation has no stabilizing solution ({exc})") from None
    return np.linalg.solve(R + B.T @ X @ B, B.T @ X @ A)


@dataclass(frozen=True)
class LqgDesign:
    """One discrete LQG design: its model, gains and controller (module notes).

    Attributes
    ----------
    Phi, Gam, Cm : ndarray
        The design model x⁺ = Φ x + Γ u, y = C_m x (delay states included); y the deviations
        (θ − r, and v_tip where read).
    Kr : ndarray
        LQR gain, u = −Kr x̄.
    Lp : ndarray
        Kalman predictor gain (python-control's ``dlqe`` convention): x̂⁺ = Φ x̂ + Γ u + Lp (y − C_m x̂).
    discrete : tuple
        (Ad, Bd, Cd, Dd) of the controller from (e1, e2[, v_tip]) to τ at ``dt_s``.
    """

    Phi: np.ndarray
    Gam: np.ndarray
    Cm: np.ndarray
    Kr: np.ndarray
    Lp: np.ndarray
    discrete: tuple
    dt_s: float
    flexible_modes: int
    delay_samples: int


#: What an LQG may read besides the joint angles: its noise weight per channel.
_CHANNEL_NOISE = {"v_tip": "tip_noise_m", "strain_root1": "strain_noise", "strain_root2": "strain_noise"}


def _channels(measure_v_tip, channels):
    """The channels read besides (e1, e2): ``channels`` if given, else v_tip or none."""
    chosen = tuple(channels) if channels is not None else (("v_tip",) if measure_v_tip else ())
    bad = [c for c in chosen if c not in _CHANNEL_NOISE]
    if bad or len(set(chosen)) != len(chosen):
        raise SpecError(f"lqg channels {list(chosen)!r}: each once, of {', '.join(_CHANNEL_NOISE)}")
    return chosen


def lqg_design(fem, rate_hz, delay_samples=0, measure_v_tip=True, weights: LqgWeights = LqgWeights(),
               flexible_modes=None, channels=None) -> LqgDesign:
    """The discrete LQG design for the loop at ``rate_hz`` with ``delay_samples`` (module notes);
    ``channels``: what it reads besides the joints (default: v_tip if ``measure_v_tip``)."""
    if delay_samples not in (0, 1, 2):
        raise SpecError(f"delay_samples = {delay_samples!r}: 0, 1 or 2")
    chosen = _channels(measure_v_tip, channels)
    nflex = _modes_kept(fem, rate_hz, flexible_modes)
    # the regulator weighs v_tip whether or not it is read; the filter reads the chosen channels
    outputs = ("theta1", "theta2", "v_tip") + tuple(c for c in chosen if c != "v_tip")
    P = arm_plant(fem, DesignSpec(modal_damping_ratio=0.0, flexible_modes=nflex), nflex, outputs=outputs)
    A, B, C = (np.asarray(M, float) for M in (P.A, P.B, P.C))
    dt = 1.0 / rate_hz
    Phi0, Gam0 = zoh_discretize(A, B, dt)
    Phi, Gam = delay_chain(Phi0, Gam0, delay_samples)
    n = Phi.shape[0]
    Cx = np.hstack([C, np.zeros((len(outputs), n - C.shape[1]))])
    Cm = Cx[[0, 1] + [outputs.index(c) for c in chosen]]
    w = weights
    Cz = np.vstack([w.theta_per_rad * Cx[:2], w.tip_per_m * Cx[2:3]])
    Q = Cz.T @ Cz
    Kr = _dare_gain(Phi, Gam, Q, np.eye(2) / w.torque_scale_nm ** 2, "regulator")
    # process noise: the white motor torque integrated over one sample enters like u
    Gw = np.vstack([Gam0, np.zeros((n - A.shape[0], 2))])
    W = w.torque_noise_nm ** 2 / dt * Gw @ Gw.T
    V = np.diag([w.encoder_noise_rad ** 2] * 2 + [getattr(w, _CHANNEL_NOISE[c]) ** 2 for c in chosen])
    # the filter's Riccati equation is the regulator's dual; its gain transposed is Φ·M = Lp
    Lp = _dare_gain(Phi.T, Cm.T, W + 1e-18 * np.eye(n), V, "Kalman filter").T
    if delay_samples:
        # predictor (the torque of sample k is applied later anyway): x̂⁺ = Φ x̂ + Γ u + L(y − C x̂)
        Ad, Bd, Cd, Dd = Phi - Gam @ Kr - Lp @ Cm, Lp, -Kr, np.zeros((2, Cm.shape[0]))
    else:
        # current estimator: x̄ = x̂ + M(y − C x̂), u = −Kr x̄, x̂⁺ = Φ x̄ + Γ u, with L = Φ M
        M = np.linalg.solve(Phi, Lp)
        IM = np.eye(n) - M @ Cm
        Ad, Bd, Cd, Dd = (Phi - Gam @ Kr) @ IM, (Phi - Gam @ Kr) @ M, -Kr @ IM, -Kr @ M
    # y is the deviation (θ − r, channels) = S (e, channels)
    S = np.diag([-1.0, -1.0] + [1.0] * len(chosen))
    return LqgDesign(Phi, Gam, Cm, Kr, Lp, (Ad, Bd @ S, Cd, Dd @ S), dt, nflex, int(delay_samples))


def lqg_controller(fem, rate_hz, delay_samples=0, measure_v_tip=True, weights: LqgWeights = LqgWeights(),
                   flexible_modes=None, channels=None):
    """The LQG controller of the arm model ``fem`` for the loop at ``rate_hz`` with
    ``delay_samples`` of computation delay (module notes, :func:`lqg_design`).

    Parameters
    ----------
    fem : FemModel
        The arm at the configuration (and payload) it is designed for.
    rate_hz : float
        The loop's sample rate.
    delay_samples : {0, 1, 2}
        Computation delay of the loop.
    measure_v_tip : bool
        Read link 2's tip deflection besides the joint angles.
    weights : LqgWeights
    flexible_modes : int, optional
        Modes kept in the design model (default: those below four times Nyquist).
    channels : tuple of str, optional
        What it reads besides the joints: any of ``v_tip``, ``strain_root1``, ``strain_root2``
        (default: v_tip where ``measure_v_tip``). A rig without a tip sensor reads the gauges.

    Returns
    -------
    K : control.StateSpace
        Continuous (inverse Tustin at the rate), inputs (e1, e2, then the channels), outputs
        (tau1, tau2).
    info : dict
        ``flexible_modes``, ``design_states``, the regulator's and the estimator's slowest and
        fastest discrete poles (as continuous equivalents, 1/s).
    """
    d = lqg_design(fem, rate_hz, delay_samples, measure_v_tip, weights, flexible_modes, channels)
    Ac, Bc, Cc, Dc = inverse_tustin(*d.discrete, d.dt_s)
    inputs = ["e1", "e2"] + list(_channels(measure_v_tip, channels))
    K = control.ss(Ac, Bc, Cc, Dc, inputs=inputs, outputs=["tau1", "tau2"], name="K_lqg")

    def poles(Acl):
        z = np.linalg.eigvals(Acl)
        s = np.log(z[np.abs(z) > 0].astype(complex)) / d.dt_s      # z = 0 (a delay's state): no s equivalent
        return {"slowest_1_s": float(s.real.max()), "fastest_rad_s": float(np.abs(s).max())}

    info = {"flexible_modes": d.flexible_modes, "design_states": d.Phi.shape[0], "rate_hz": float(rate_hz),
            "delay_samples": d.delay_samples, "regulator_poles": poles(d.Phi - d.Gam @ d.Kr),
            "estimator_poles": poles(d.Phi - d.Lp @ d.Cm), "weights": weights.to_dict()}
    return K, info


def synthesize_lqg(spec, rate_hz=1000.0, delay_samples=1, measure_v_tip=True, weights: LqgWeights = LqgWeights(),
                   name="lqg", grid=None, progress=None, channels=None):
    """:func:`lqg_controller` at the spec's own configuration and payload, verified on the spec's
    full-order FEM, with what it holds over the robustness grid in its record (an LQG is made for
    one model: the record says how far that carries), as an
    :class:`~flexsim.design.arm_synthesis.ArmController`.

    Parameters
    ----------
    spec : ArmSpec
    rate_hz, delay_samples, measure_v_tip, weights, channels : see :func:`lqg_controller`
    name : str
        The controller's name in its record.
    grid : GridSpec, optional
        The grid its coverage is checked on (default: 132 points).
    progress : callable, optional

    Returns
    -------
    ArmController
        The controller (continuous, inverse Tustin at the rate) and its record: the regulator's and
        the estimator's poles and the grid coverage.

    Raises
    ------
    SynthesisError
        When the Riccati solutions are inaccurate, or the nominal sampled loop at the design's
        own rate and delay is not stable on the full-order FEM.
    """
    import time

    from flexsim.design.arm_synthesis import ArmController, controller_record
    from flexsim.model.fem import arm_fem
    from flexsim.linear.loop_analysis import GridSpec, analyze_loop, controller_gains, robustness_grid

    t0 = time.perf_counter()
    fem = arm_fem(spec)
    K, info = lqg_controller(fem, rate_hz, delay_samples, measure_v_tip, weights, channels=channels)
    own = analyze_loop(spec, K, rate_hz, fem=fem, delay_samples=delay_samples)
    if not own.stable:
        raise SynthesisError(f"lqg: the designed loop ({rate_hz:g} Hz, {delay_samples}-sample delay) is unstable on the "
                             f"full-order FEM (max |z| = {own.max_abs_z:.6f}): the modes left out of the design spill "
                             f"over; no controller was written")
    if progress:
        progress("lqg: designed; checking the robustness grid")
    checks = []
    for rate, delay in ((1000.0, 1), (500.0, 0), (1000.0, 0)):
        s = robustness_grid(spec, K, grid or GridSpec(), rate, continuous=False, delay_samples=delay).summary("sampled")
        checks.append({k: s[k] for k in ("stable", "total", "min_zeta_flex12", "max_pole_real", "rate_hz",
                                         "delay_samples")})
    record = controller_record(spec, K, "lqg", name, rate_hz, t0, lqg=info | {"design_loop": own.to_dict()},
                               grid_check=checks, controller_gains=controller_gains(K, rate_hz))
    return ArmController("lqg", K, record)
