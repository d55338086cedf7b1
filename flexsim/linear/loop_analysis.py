"""Closed-loop analysis of an arm controller on the FEM plant of a spec: poles, damping, robustness.

This is the honest verification of a controller: the loop is the FEM plant built from the arm
spec itself (its own damping law, nothing added) times the controller — no weights, no design
damping, no reduction. It is analysed

- in continuous time (what the design sees): poles of the plant × controller loop;
- in sampled data at a rate (what the MuJoCo runs close): the exact zero-order hold of the
  full-order FEM plant and the controller discretized as :func:`flexsim.sim.mujoco_loop.run_closed_loop` does
  (Tustin), closed sample to sample.

For each, :func:`analyze_loop` reports stability, the slowest pole and the damping ratio of the
closed-loop poles nearest the arm's flexible modes 1–4; :func:`robustness_grid` repeats it over
θ2 × payload × E. Everything is linear algebra on small dense matrices: the 132-point grid takes
seconds. Nothing here simulates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flexsim.errors import SpecError
from flexsim.model.fem import arm_fem
from flexsim.linear.linear_loop import (continuous_loop_matrix, controller_layout, delayed_measurements,  # noqa: F401
                          discretize_controller, measurement_matrices, plant_outputs, sampled_loop_matrix)
from flexsim.linear.linear_sim import zoh_discretize
from flexsim.model.spec import ArmSpec

__all__ = ["LoopAnalysis", "analyze_loop", "loop_matrices", "sampled_loop_matrix", "analyze_loop_matrix", "controller_gains", "GridSpec", "robustness_grid",
           "RobustnessReport", "nominal_report", "FLEX_MODES_REPORTED"]

#: Flexible modes whose nearest closed-loop pole is reported.
FLEX_MODES_REPORTED = 4


@dataclass(frozen=True)
class LoopAnalysis:
    """Poles of one closed loop (plant × controller).

    Attributes
    ----------
    stable : bool
    max_pole_real : float
        Largest real part of the continuous-equivalent poles (1/s): −(decay rate of the slowest
        pole). For a sampled loop, ln|z|max / T.
    max_abs_z : float or None
        Spectral radius of the sampled loop (None in continuous time).
    zeta_flex : list of float
        Damping ratio of the closed-loop pole nearest each of flexible modes 1…4 (by frequency).
    omega_flex_rad_s : list of float
        Frequency of those poles.
    rate_hz : float or None
        Sample rate (None: continuous time).
    """

    stable: bool
    max_pole_real: float
    max_abs_z: float | None
    zeta_flex: list
    omega_flex_rad_s: list
    rate_hz: float | None = None
    poles: np.ndarray = field(default=None, repr=False, compare=False)

    @property
    def margin(self):
        """Stability margin: −max Re s (continuous) or 1 − max |z| (sampled); > 0 is stable."""
        return -self.max_pole_real if self.max_abs_z is None else 1.0 - self.max_abs_z

    def to_dict(self):
        d = {"stable": self.stable, "max_pole_real": _finite(self.max_pole_real),
             "zeta_flex": [_finite(z) for z in self.zeta_flex],
             "omega_flex_rad_s": [_finite(w) for w in self.omega_flex_rad_s]}
        if self.max_abs_z is not None:
            d["max_abs_z"] = _finite(self.max_abs_z)
            d["rate_hz"] = self.rate_hz
        return d


def _finite(x):
    return None if x is None or not math.isfinite(x) else float(x)


def _controller_matrices(K):
    return tuple(np.asarray(M, float) for M in (K.A, K.B, K.C, K.D))


def loop_matrices(plant, K, rate_hz=None, delay_samples=0, sensor_delay_samples=0):
    """State matrix of the plant × controller loop (u = K(r − θ)), continuous or sampled.

    Parameters
    ----------
    plant : control.StateSpace or PlantMatrices
        Inputs (τ1, τ2), outputs :func:`~flexsim.linear.linear_loop.plant_outputs` of what K reads
        (θ1, θ2, v_tip, …), continuous time.
    K : control.StateSpace
        Continuous controller, inputs e (and v_tip), outputs τ.
    rate_hz : float, optional
        Sample the loop: exact ZOH of the plant, Tustin controller (as the MuJoCo runs do).
    delay_samples : int
        Computation delay in samples (1: the torque computed at sample k is applied over
        [t_k+1, t_k+2)); the held torques are states of the loop. Sampled loops only.
    """
    A, B, C = (np.asarray(M, float) for M in (plant.A, plant.B, plant.C))
    Cm, _ = measurement_matrices(C, controller_layout(K))
    if rate_hz is None:
        if delay_samples:
            raise SpecError("a computation delay needs a sampled loop (give a rate)")
        return continuous_loop_matrix(A, B, Cm, _controller_matrices(K))
    Phi, Gam = zoh_discretize(A, B, 1.0 / rate_hz)
    Phi, Gam, Cm, _ = delayed_measurements(Phi, Gam, Cm, C, sensor_delay_samples)
    return sampled_loop_matrix(Phi, Gam, Cm, discretize_controller(K, rate_hz), delay_samples)


def controller_gains(K, rate_hz, points=4000):
    """What a controller does to encoder noise and to a load, per joint.

    Returns
    -------
    dict
        ``hf_gain_nm_rad``: per joint, the largest gain from the angle errors to its torque
        (2-norm of its row of K over the e inputs) over the Nyquist band of the Tustin-sampled
        controller, [0, π·rate] (inf with integral action); ``dc_stiffness_nm_rad``: per joint, 1/(K(0)⁻¹)ⱼⱼ, the load
        torque per radian of static deflection (inf: integral action; 0: no stiffness).
    """
    Ad, Bd, Cd, Dd = discretize_controller(K, rate_hz)
    w = np.linspace(0.0, math.pi, points)
    z = np.exp(1j * w)
    n = Ad.shape[0]
    if n and np.any(np.abs(np.linalg.eigvals(Ad) - 1.0) < 1e-9):
        hf = np.full(2, math.inf)         # a pole at z = 1 (integral action): the gain grows without bound towards DC
    else:
        if n:
            X = np.linalg.solve(z[:, None, None] * np.eye(n) - Ad, np.broadcast_to(Bd, (z.size,) + Bd.shape))
            Kf = Cd @ X + Dd
        else:
            Kf = np.broadcast_to(Dd, (z.size,) + Dd.shape)
        hf = np.sqrt((np.abs(Kf[:, :, :2]) ** 2).sum(axis=2)).max(axis=0)
    A, B, C, D = _controller_matrices(K)
    try:
        K0 = (D - C @ np.linalg.solve(A, B))[:, :2] if A.size else D[:, :2]
        dc = 1.0 / np.diag(np.linalg.inv(K0))
    except np.linalg.LinAlgError:
        dc = np.full(2, math.inf)
    return {"hf_gain_nm_rad": [float(v) for v in hf], "dc_stiffness_nm_rad": [float(v) for v in dc],
            "rate_hz": float(rate_hz)}


def analyze_loop_matrix(Acl, omega_modes, rate_hz):
    """LoopAnalysis of a closed-loop state matrix (continuous, or sampled at ``rate_hz``): stability,
    slowest pole, and the damping of the poles nearest the flexible modes ``omega_modes``."""
    ev = np.linalg.eigvals(Acl)
    if not np.all(np.isfinite(ev)):
        return LoopAnalysis(False, math.inf, math.inf if rate_hz else None, [math.nan] * len(omega_modes),
                            [math.nan] * len(omega_modes), rate_hz, ev)
    if rate_hz is None:
        s = ev
        max_abs_z = None
        max_re = float(s.real.max()) if s.size else -math.inf
        stable = max_re < 0
    else:
        T = 1.0 / rate_hz
        z = ev
        max_abs_z = float(np.abs(z).max()) if z.size else 0.0
        with np.errstate(divide="ignore", invalid="ignore"):     # z = 0 (a delay's state): no s equivalent
            s = np.log(z.astype(complex)) / T
        max_re = math.log(max_abs_z) / T if max_abs_z > 0 else -math.inf
        stable = max_abs_z < 1
    # Each flexible mode takes the nearest closed-loop pole (by frequency) not yet taken by a
    # lower mode: modes 1 and 2 of this arm are close, and must not share one pole.
    upper = list(s[s.imag > 1e-9])
    zetas, omegas = [], []
    for w in omega_modes:
        if not upper:
            zetas.append(math.nan)
            omegas.append(math.nan)
            continue
        i = int(np.argmin([abs(abs(p) - w) for p in upper]))
        p = upper.pop(i)
        zetas.append(float(-p.real / abs(p)))
        omegas.append(float(abs(p)))
    return LoopAnalysis(bool(stable), float(max_re), max_abs_z, zetas, omegas, rate_hz, ev)


def analyze_loop(spec: ArmSpec, K, rate_hz=None, theta_rad=None, fem=None, delay_samples=0) -> LoopAnalysis:
    """Analyse controller K on the FEM plant of ``spec`` at ``theta_rad`` (default: the spec's
    initial angles), in continuous time or sampled at ``rate_hz`` (with ``delay_samples`` of
    computation delay).

    The plant is the spec's own full-order FEM model (its elements, its damping), no more.

    Parameters
    ----------
    spec : ArmSpec
    K : control.StateSpace
        Continuous controller, inputs (e1, e2[, v_tip]), outputs (tau1, tau2).
    rate_hz : float, optional
        Sample the loop (exact ZOH plant, Tustin controller); None: continuous time.
    theta_rad : tuple of float, optional
    fem : FemModel, optional
        The model to use instead of building it (must be the spec's at ``theta_rad``).
    delay_samples : int
        Whole samples of computation delay (sampled loops only).

    Returns
    -------
    LoopAnalysis

    Examples
    --------
    >>> from flexsim.io.controller_files import CONTROLLERS_DIR, load_controller
    >>> from flexsim.model.spec import MOTORS_ARM_SPEC_PATH, load_arm_spec
    >>> K, _ = load_controller(CONTROLLERS_DIR / "recommended.npz")
    >>> analyze_loop(load_arm_spec(MOTORS_ARM_SPEC_PATH), K, 1000.0, delay_samples=1).stable
    True
    """
    fem = fem or arm_fem(spec, theta_rad)
    plant = fem.state_matrices(plant_outputs(controller_layout(K)))
    omega = fem.modes.omega_rad_s[:FLEX_MODES_REPORTED]
    sensor_delay = spec.sensors.delay_samples if rate_hz else 0
    return analyze_loop_matrix(loop_matrices(plant, K, rate_hz, delay_samples, sensor_delay), omega, rate_hz)


def nominal_report(spec: ArmSpec, K, rate_hz=1000.0):
    """Continuous and sampled analysis at the spec's configuration, as a JSON-ready dict."""
    fem = arm_fem(spec)
    return {"arm_spec": spec.name, "theta_rad": list(fem.theta_rad), "plant_states": 2 * fem.ndof,
            "stiffness_damping_s": spec.stiffness_damping_s, "modal_damping_ratio": spec.modal_damping_ratio,
            "continuous": analyze_loop(spec, K, fem=fem).to_dict(),
            "sampled": analyze_loop(spec, K, rate_hz, fem=fem).to_dict()}


# --- robustness grid -----------------------------------------------------------------------------

@dataclass(frozen=True)
class GridSpec:
    """θ2 × payload × E-factor grid at fixed θ1 (θ1 does not change the planar linear model).

    Attributes
    ----------
    theta2_rad : tuple of float
        Elbow angles, within ±π.
    payload_kg : tuple of float
        Payload masses replacing the spec's.
    e_factor : tuple of float
        Factors on both links' Young's modulus.
    theta1_rad : float
    """

    theta2_rad: tuple = tuple(math.radians(a) for a in range(-150, 151, 30))
    payload_kg: tuple = (0.0, 0.05, 0.1, 0.2)
    e_factor: tuple = (0.8, 1.0, 1.2)
    theta1_rad: float = math.pi / 6

    def __post_init__(self):
        for name in ("theta2_rad", "payload_kg", "e_factor"):
            values = getattr(self, name)
            if not len(values):
                raise SpecError(f"grid {name}: needs at least one value")
            if not all(math.isfinite(v) for v in values):
                raise SpecError(f"grid {name} = {values!r}: values must be finite")
        if any(abs(a) > math.pi for a in self.theta2_rad):
            raise SpecError(f"grid theta2 = {self.theta2_rad!r}: angles within ±pi rad")
        if any(m < 0 for m in self.payload_kg):
            raise SpecError(f"grid payload = {self.payload_kg!r}: masses must be >= 0 kg")
        if any(e <= 0 for e in self.e_factor):
            raise SpecError(f"grid E factor = {self.e_factor!r}: factors must be > 0")

    @property
    def size(self):
        return len(self.theta2_rad) * len(self.payload_kg) * len(self.e_factor)

    def points(self):
        for m in self.payload_kg:
            for e in self.e_factor:
                for th2 in self.theta2_rad:
                    yield float(th2), float(m), float(e)


@dataclass(frozen=True)
class RobustnessReport:
    """A controller over a grid: per point, continuous and sampled analysis."""

    grid: GridSpec
    rate_hz: float | None
    points: list            # dicts: theta2_rad, payload_kg, e_factor, continuous, sampled (LoopAnalysis)
    arm_spec: str
    delay_samples: int = 0
    margins: bool = False   # points carry "margins" (flexsim.linear.margins.LoopMargins of the sampled loop)

    def summary(self, which):
        rows = [p[which] for p in self.points if p.get(which) is not None]
        if not rows:
            return None
        zeta12 = [min(r.zeta_flex[:2]) for r in rows if r.stable]
        out = {"stable": int(sum(r.stable for r in rows)), "total": len(rows),
               "min_zeta_flex12": _finite(min(zeta12)) if zeta12 else None,
               "max_pole_real": _finite(max(r.max_pole_real for r in rows))}
        if which == "sampled":
            out["max_abs_z"] = _finite(max(r.max_abs_z for r in rows))
            out["rate_hz"] = self.rate_hz
            out["delay_samples"] = self.delay_samples
            if self.margins:
                m = [p["margins"] for p in self.points]
                out["min_disk_margin"] = _finite(min(x.disk_margin for x in m))
                out["min_disk_gain_margin_db"] = _finite(min(x.disk_gain_margin_db for x in m))
                out["min_disk_phase_margin_deg"] = _finite(min(x.disk_phase_margin_deg for x in m))
                out["min_delay_margin_s"] = _finite(min(x.delay_margin_s for x in m))
        out["points"] = [self._point(p, which) for p in self.points]
        return out

    def _point(self, p, which):
        out = {"theta2_rad": p["theta2_rad"], "payload_kg": p["payload_kg"], "e_factor": p["e_factor"],
               "stable": p[which].stable, "margin": _finite(p[which].margin),
               "max_pole_real": _finite(p[which].max_pole_real),
               "zeta_flex": [_finite(z) for z in p[which].zeta_flex]}
        if which == "sampled" and self.margins:
            out["margins"] = p["margins"].to_dict()
        return out

    def to_dict(self):
        return {"arm_spec": self.arm_spec, "theta1_rad": self.grid.theta1_rad,
                "continuous": self.summary("continuous"), "sampled": self.summary("sampled")}


def robustness_grid(spec: ArmSpec, K, grid: GridSpec = GridSpec(), rate_hz=1000.0, continuous=True,
                    progress=None, delay_samples=0, margins=False) -> RobustnessReport:
    """Analyse K at every grid point, continuous and (if ``rate_hz``) sampled (with
    ``delay_samples`` of computation delay in the sampled loop); with ``margins``, also the disk
    and delay margins of the sampled loop (:func:`flexsim.linear.margins.loop_margins`; zero where the
    loop is unstable).

    Payload and E replace the spec's payload mass and scale both links' Young's modulus; every
    other field, the damping law included, is the spec's own.

    Parameters
    ----------
    spec : ArmSpec
    K : control.StateSpace
        Continuous controller.
    grid : GridSpec
    rate_hz : float or None
        Sample rate of the sampled analysis (None: continuous only).
    continuous : bool
        Also analyse the continuous loop.
    progress : callable, optional
        Called with (points done, points).
    delay_samples : int
        Whole samples of computation delay in the sampled loop.
    margins : bool
        Also the sampled loop's disk and delay margins (about 0.1 s per point).

    Returns
    -------
    RobustnessReport

    Examples
    --------
    The recommended controller at 1 kHz with a one-sample delay, on four points of the grid:

    >>> import flexsim as fx
    >>> from flexsim.linear.loop_analysis import GridSpec
    >>> from flexsim.resources import CONTROLLERS_DIR
    >>> K, _ = fx.load_controller(CONTROLLERS_DIR / "recommended.npz")
    >>> grid = GridSpec(theta2_rad=(0.0, 1.0), payload_kg=(0.0, 0.2), e_factor=(1.0,))
    >>> report = fx.robustness_grid(fx.load_arm_spec(fx.MOTORS_ARM_SPEC_PATH), K, grid, 1000.0,
    ...                             continuous=False, delay_samples=1)
    >>> s = report.summary("sampled")
    >>> s["stable"], s["total"], s["min_zeta_flex12"] >= 0.05, s["max_pole_real"] <= -1.0
    (4, 4, True, True)
    """
    if rate_hz is not None and not (math.isfinite(rate_hz) and rate_hz > 0):
        raise SpecError(f"rate {rate_hz!r} Hz: must be a finite number > 0")
    if margins and rate_hz is None:
        raise SpecError("margins are those of the sampled loop: give a rate")
    points = []
    n = grid.size
    # The planar linear model depends on θ2 through cos θ2 only (θ1 drops out): ±θ2 share one
    # analysis.
    done = {}
    outputs = plant_outputs(controller_layout(K))
    for i, (th2, m, e) in enumerate(grid.points()):
        key = (round(math.cos(th2), 12), m, e)
        if key not in done:
            fem = arm_fem(spec.variant(m, e), (grid.theta1_rad, th2))
            plant = fem.state_matrices(outputs)
            omega = fem.modes.omega_rad_s[:FLEX_MODES_REPORTED]
            sampled = (analyze_loop_matrix(loop_matrices(plant, K, rate_hz, delay_samples, spec.sensors.delay_samples),
                                           omega, rate_hz) if rate_hz else None)
            done[key] = (analyze_loop_matrix(loop_matrices(plant, K), omega, None) if continuous else None,
                         sampled, _margins(fem, K, sampled, delay_samples) if margins else None)
        row = {"theta2_rad": th2, "payload_kg": m, "e_factor": e}
        row["continuous"], row["sampled"], row["margins"] = done[key]
        points.append(row)
        if progress:
            progress(i + 1, n)
    return RobustnessReport(grid, rate_hz, points, spec.name, delay_samples, margins)


def _margins(fem, K, sampled: LoopAnalysis, delay_samples):
    from flexsim.linear.margins import LoopMargins, loop_margins, sampled_loop

    if not sampled.stable:
        return LoopMargins(0.0, 0.0, 0.0, math.nan, 0.0, math.nan, sampled.rate_hz, delay_samples)
    with np.errstate(divide="ignore"):
        poles_s = np.log(sampled.poles.astype(complex)) * sampled.rate_hz
    # the sensors' delay is a delay in the loop like the computation's (scalar: the two commute)
    delay = delay_samples + (fem.spec.sensors.delay_samples if fem.spec is not None else 0)
    return loop_margins(sampled_loop(fem, K, sampled.rate_hz, delay), poles_s[np.isfinite(poles_s)])
