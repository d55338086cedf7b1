"""Tuning collocated controllers on pole targets over a model set: the PD baseline's derivative
gain, and the multi-term tuned design (:func:`tune_collocated`, :func:`tune_over_grid`) — full-order
FEM plants sampled at the run's rate (exact ZOH, Tustin controller), the worst over the set of the
slowest pole's decay rate and the damping of the poles nearest flexible modes 1–2, each against
its target. The structure itself (gains, matrices, the parameterization) is :mod:`flexsim.design.collocated`."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.optimize

from flexsim.design.collocated import (DEFAULT_START, CollocatedGains, _gains_from_x, _terms, _x_from_gains, collocated_controller,
                         pd_controller)
from flexsim.errors import SpecError, SynthesisError
from flexsim.model.fem import arm_fem
from flexsim.linear.linear_sim import zoh_discretize
from flexsim.linear.loop_analysis import FLEX_MODES_REPORTED, analyze_loop_matrix, sampled_loop_matrix
from flexsim.model.spec import ArmSpec

__all__ = ["PlantSet", "TuningTargets", "tune_collocated", "tune_over_grid", "tune_pd"]

#: The plant set of the tuning: θ2 (the linear arm depends on cos θ2 only, so 0…150° covers the
#: ±150° grid) × the lightest and heaviest payload × the softest and stiffest E, and the nominal
#: configuration last.
TUNING_THETA2_DEG = (0.0, 60.0, 90.0, 150.0)

class PlantSet:
    """Full-order FEM plants of a spec at (θ2, payload, E) points, sampled at ``rate_hz`` once.

    The exact ZOH of each plant is computed here; evaluating a controller on the set is then one
    Tustin discretization and one eigenvalue problem per plant.
    """

    def __init__(self, spec: ArmSpec, points, rate_hz, theta1_rad=math.pi / 6, delay_samples=0):
        if not (math.isfinite(rate_hz) and rate_hz > 0):
            raise SpecError(f"rate {rate_hz!r} Hz: must be a finite number > 0")
        self.rate_hz = float(rate_hz)
        self.delay_samples = int(delay_samples)
        self.points = [tuple(p) for p in points]
        self.plants = []
        for th2, m, e in self.points:
            fem = arm_fem(spec.variant(m, e), (theta1_rad, th2))
            ss = fem.state_space()
            A, B, C = (np.asarray(x, float) for x in (ss.A, ss.B, ss.C))
            Phi, Gam = zoh_discretize(A, B, 1.0 / rate_hz)
            self.plants.append((Phi, Gam, -C[:2], fem.modes.omega_rad_s[:FLEX_MODES_REPORTED]))

    def subset(self, indices):
        """A plant set of some of these plants, sharing their discretizations."""
        out = PlantSet.__new__(PlantSet)
        out.rate_hz = self.rate_hz
        out.delay_samples = self.delay_samples
        out.points = [self.points[i] for i in indices]
        out.plants = [self.plants[i] for i in indices]
        return out

    def analyze(self, K):
        """LoopAnalysis of K (continuous, inputs e) on every plant, sampled."""
        Kd = _tustin_balanced(*(np.asarray(M, float) for M in (K.A, K.B, K.C, K.D)), 1.0 / self.rate_hz)
        return [self._one(Kd, p) for p in self.plants]

    def _one(self, Kd, plant):
        Phi, Gam, Cm, omega = plant
        return analyze_loop_matrix(sampled_loop_matrix(Phi, Gam, Cm, Kd, self.delay_samples), omega, self.rate_hz)


@dataclass(frozen=True)
class TuningTargets:
    """What the tuned design is held to (each score is value/target; the design maximizes the
    worst score over the plant set)."""

    decay_rate_1_s: float = 1.0            # −max Re s over the whole set
    zeta_flex12: float = 0.05              # damping of the poles nearest flexible modes 1, 2
    nominal_decay_rate_1_s: float = 3.0    # at the nominal plant (the set's last point)
    nominal_zeta_flex12: float = 0.10

    def to_dict(self):
        return dict(self.__dict__)


def _tustin_balanced(A, B, C, D, T):
    """Tustin (the map of :func:`flexsim.linear.linear_loop.discretize_controller`) in the coordinates
    x̃ = x/√T. The same poles to rounding; kept because the tuning's SLSQP path, and with it the
    committed ``controllers/tuned.npz`` that a test rebuilds, follows the rounding."""
    n = A.shape[0]
    if n == 0:
        return A, B, C, D
    I = np.eye(n)
    M = np.linalg.inv(I - 0.5 * T * A)
    return M @ (I + 0.5 * T * A), np.sqrt(T) * M @ B, np.sqrt(T) * C @ M, D + 0.5 * T * C @ M @ B


def _scores(analyses, targets: TuningTargets):
    out = []
    last = len(analyses) - 1
    for i, a in enumerate(analyses):
        if not a.stable or not np.all(np.isfinite(a.zeta_flex[:2])):
            margin = 1.0 - a.max_abs_z if math.isfinite(a.max_abs_z) else -1.0
            out.append(-1.0 + 100.0 * margin)
            continue
        decay = targets.nominal_decay_rate_1_s if i == last else targets.decay_rate_1_s
        zeta = targets.nominal_zeta_flex12 if i == last else targets.zeta_flex12
        out.append(min(-a.max_pole_real / decay, min(a.zeta_flex[:2]) / zeta))
    return np.array(out)



TUNING_PAYLOAD_KG = (0.0, 0.2)
TUNING_E_FACTOR = (0.8, 1.2)


def _all_scores(plants, gains, targets):
    return _scores(plants.analyze(collocated_controller(gains)), targets)


def tune_collocated(plants: PlantSet, targets: TuningTargets = TuningTargets(), start: CollocatedGains = None,
                    max_iterations=300, progress=None):
    """Tune a collocated multi-term controller on ``plants`` (its last point is the nominal one).

    Maximizes t subject to every score ≥ t (the epigraph of the worst score: decay rate and
    flexible-mode damping at every plant, each over its target), by SLSQP on the logarithms of the gains and poles — so every term stays
    positive real and the continuous loop stays stable on any collocated arm.

    Returns
    -------
    CollocatedGains, dict
        The gains, and how the tuning went (iterations, worst score, time).
    """
    start = start or DEFAULT_START
    terms = _terms(start)
    t0 = time.perf_counter()

    def scores(x):
        try:
            return _all_scores(plants, _gains_from_x(x, terms), targets)
        except SpecError:
            return np.full(len(plants.plants), -10.0)

    x0 = _x_from_gains(start)
    z0 = np.concatenate([x0, [scores(x0).min()]])
    state = {"iterations": 0}

    def callback(z):
        state["iterations"] += 1
        if progress:
            progress(f"  iteration {state['iterations']}: worst score {float(z[-1]):.3f} (1 = on target)")

    res = scipy.optimize.minimize(lambda z: -z[-1], z0, method="SLSQP",
                                  constraints=[{"type": "ineq", "fun": lambda z: scores(z[:-1]) - z[-1]}],
                                  bounds=[(-12.0, 12.0)] * len(x0) + [(-5.0, 5.0)], callback=callback,
                                  options={"maxiter": max_iterations, "ftol": 1e-5})
    gains = _gains_from_x(res.x[:-1], terms)
    final = scores(res.x[:-1])
    if final.min() <= 0:
        raise SynthesisError(f"collocated tuning: no controller met every target on the {len(final)}-item set at "
                             f"{plants.rate_hz:g} Hz (worst score {final.min():.3g}, 1 = on target); a faster rate or "
                             f"rotor inertia (armature) is needed")
    return gains, {"iterations": state["iterations"], "worst_score": float(final.min()),
                   "scores": [float(v) for v in final], "time_s": time.perf_counter() - t0,
                   "message": str(res.message), "targets": targets.to_dict(),
                   "points": [list(p) for p in plants.points], "rate_hz": plants.rate_hz}


def tune_pd(plants: PlantSet, kp_nm_rad=(1.0, 1.0), pole_rad_s=2000.0):
    """kd per joint maximizing the first-mode damping at the nominal plant (the set's last point),
    kp and the derivative pole held: the baseline's one-knob tuning.

    Returns
    -------
    (kd1, kd2) in N·m·s/rad.
    """
    nominal = plants.subset([-1])

    def cost(x):
        kd = np.exp(x)
        K, _ = pd_controller(kp_nm_rad, kd, pole_rad_s)
        a = nominal.analyze(K)[0]
        if not a.stable:
            return 10.0 + a.max_abs_z
        return -min(a.zeta_flex[0], a.zeta_flex[1])

    best = None
    for kd1 in (0.005, 0.02, 0.08):
        for kd2 in (0.002, 0.01, 0.04):
            res = scipy.optimize.minimize(cost, np.log([kd1, kd2]), method="Nelder-Mead",
                                          options={"maxfev": 200, "xatol": 1e-3})
            if best is None or res.fun < best.fun:
                best = res
    if best.fun >= 0:
        raise SynthesisError(f"PD tuning: no kd keeps the nominal plant stable at {plants.rate_hz:g} Hz with kp = "
                             f"{kp_nm_rad} N·m/rad and derivative pole {pole_rad_s:g} rad/s")
    return tuple(float(v) for v in np.exp(best.x))



def tune_over_grid(spec: ArmSpec, rate_hz, grid=None, targets: TuningTargets = TuningTargets(),
                   start: CollocatedGains = None, rounds=5, add_per_round=4, progress=None):
    """Tune on a small plant set, check the whole grid, add the points that miss a target, tune
    again from there (an active-set, or cutting-plane, multi-model design), until every grid
    point meets its targets or ``rounds`` run out.

    The set starts from θ2 ∈ :data:`TUNING_THETA2_DEG` × the lightest and heaviest payload × the
    softest and stiffest E of the grid, with the spec's own configuration last (the nominal point).

    Returns
    -------
    CollocatedGains, dict
        ``rounds``: per round the set size, worst score on the set and the grid points that
        missed a target (θ2, payload, E).
    """
    from flexsim.linear.loop_analysis import GridSpec, robustness_grid

    grid = grid or GridSpec()
    nominal = (float(spec.initial_angles_rad[1]), spec.payload_mass_kg, 1.0)
    pay = (min(grid.payload_kg), max(grid.payload_kg))
    ef = (min(grid.e_factor), max(grid.e_factor))
    points = [(math.radians(a), m, e) for m in sorted(set(pay)) for e in sorted(set(ef)) for a in TUNING_THETA2_DEG]
    gains = start
    history = []
    t0 = time.perf_counter()
    iterations = 0
    for r in range(rounds):
        gains, info = tune_collocated(PlantSet(spec, points + [nominal], rate_hz, grid.theta1_rad), targets,
                                      start=gains, progress=progress)
        iterations += info["iterations"]
        rep = robustness_grid(spec, collocated_controller(gains), grid, rate_hz=rate_hz, continuous=False)
        misses = []
        for p in rep.points:
            s = _scores([p["sampled"]], TuningTargets(targets.decay_rate_1_s, targets.zeta_flex12,
                                                      targets.decay_rate_1_s, targets.zeta_flex12))[0]
            if s < 1.0:
                misses.append((s, (p["theta2_rad"], p["payload_kg"], p["e_factor"])))
        history.append({"set_size": len(points) + 1, "worst_score_on_set": info["worst_score"],
                        "grid_misses": [list(m[1]) for m in misses]})
        if progress:
            progress(f"round {r + 1}: {len(points) + 1} plants, worst score {info['worst_score']:.3f}, "
                     f"{len(misses)} of {grid.size} grid points miss a target")
        if not misses:
            break
        # The worst misses join the set (±θ2 are one plant: the linear arm depends on cos θ2).
        seen = {(round(math.cos(p[0]), 9), p[1], p[2]) for p in points}
        added = 0
        for _, p in sorted(misses):
            key = (round(math.cos(p[0]), 9), p[1], p[2])
            if key not in seen and added < add_per_round:
                points.append(p)
                seen.add(key)
                added += 1
    return gains, {"iterations": iterations, "rounds": history, "time_s": time.perf_counter() - t0,
                   "targets": targets.to_dict(), "rate_hz": float(rate_hz),
                   "final_set": [list(p) for p in points + [nominal]], "grid_met": not history[-1]["grid_misses"]}


# --- the collocated structure for flexsim.synthesis.hinfstruct -----------------------------------

