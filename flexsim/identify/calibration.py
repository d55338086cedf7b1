"""Grey-box calibration of an arm spec to a rig's log: the spec's physical parameters fitted so that
the MuJoCo arm, run through the same experiment, reads what the rig read.

The experiment is closed loop (:mod:`flexsim.identify.excitation`: an excitation torque added to a
stabilizing controller's): so is the fit. For a candidate parameter vector the spec is edited,
its MuJoCo arm built (a fixed timestep for every candidate, safe for the stiffest), and the same
controller and excitation run on it through the engine and the spec's own sensors (its filter,
offsets and delay; no noise and no quantization, which the log carries and the prediction must
not) — the *closed-loop output error*: the residual is the predicted minus the logged encoder
angles and gauge strains (accelerations where the log has them), each channel over its own
spread. Replaying the logged torques open loop instead would let the joints' rigid motion drift
with any error in an inertia, a double integrator over the whole log; in closed loop the
controller holds them as it held the rig.

The search is :func:`mujoco.sysid.optimize` (MuJoCo's own Levenberg–Marquardt with box bounds and
a finite-difference Jacobian whose columns run in one lock-step batch) on the parameters scaled to
their nominal values; the intervals are :func:`mujoco.sysid.calculate_intervals` (95 %, from the
Jacobian at the optimum and the residual's own variance). The sensor delay is a whole number of
samples: profiled (every delay up to :data:`MAX_DELAY` at the start, the neighbours at the
optimum), not differentiated.

``mujoco.sysid`` is MuJoCo's optional extra (``pip install "mujoco[sysid]"``, in flexsim's
``identify`` and ``test`` extras); nothing else in flexsim needs it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flexsim.errors import SpecError

__all__ = ["PARAMETERS", "CalibrationParameter", "Experiment", "Calibration", "calibrate", "predict",
           "write_overlay", "MAX_DELAY"]

#: The largest sensor delay (samples) the profile tries.
MAX_DELAY = 3
#: The finite-difference step on the parameters scaled to their nominal values: a step of 1e-4 met
#: the friction constraint's solver tolerance (the line search then rejected most steps).
_FD_STEP = 1e-2
#: The search ends when two iterations lowered the cost by less than this fraction of it.
_FTOL = 1e-3


@dataclass(frozen=True)
class CalibrationParameter:
    """One parameter a calibration can fit: where it lives in the spec's TOML layout.

    Attributes
    ----------
    name : str
        Its name on the command line.
    section, key : str
        The spec's ``[section] key``.
    index : int or None
        Which joint or link of a pair (None: a scalar).
    unit : str
    low, high : float
        Bounds, as factors of the nominal value (``relative``) or absolute.
    relative : bool
    floor : float
        With ``relative``: the scale where the nominal value is 0 (the bound is then absolute).
    """

    name: str
    section: str
    key: str
    index: int | None
    unit: str
    low: float
    high: float
    relative: bool = True
    floor: float = 0.0
    what: str = ""

    def nominal(self, spec_dict) -> float:
        v = spec_dict.get(self.section, {}).get(self.key, _DEFAULT.get((self.section, self.key), 0.0))
        return float(v if self.index is None else v[self.index])

    def bounds(self, nominal):
        if self.relative and nominal > 0:
            return self.low * nominal, self.high * nominal
        return (self.low * self.floor, self.high * self.floor) if self.relative else (self.low, self.high)

    def scale(self, nominal):
        lo, hi = self.bounds(nominal)
        return nominal if nominal > 0 else max(abs(lo), abs(hi))

    def set(self, spec_dict, value):
        sec = spec_dict.setdefault(self.section, {})
        if self.index is None:
            sec[self.key] = float(value)
        else:
            pair = list(sec.get(self.key, _DEFAULT.get((self.section, self.key), (0.0, 0.0))))
            pair[self.index] = float(value)
            sec[self.key] = pair


_DEFAULT = {("actuators", "viscous_nms_rad"): (0.0, 0.0), ("actuators", "coulomb_nm"): (0.0, 0.0),
            ("sensors", "strain_offset"): (0.0, 0.0), ("sensors", "strain_gain"): (1.0, 1.0)}


def _registry():
    P = CalibrationParameter
    out = [P("E1", "link1", "youngs_modulus_pa", None, "Pa", 0.7, 1.3, what="link 1's Young's modulus"),
           P("E2", "link2", "youngs_modulus_pa", None, "Pa", 0.7, 1.3, what="link 2's Young's modulus"),
           P("beta", "damping", "stiffness_damping_s", None, "s", 0.0, 5.0, floor=1e-4,
             what="stiffness-proportional damping β (D = βK)"),
           P("zeta", "damping", "modal_damping_ratio", None, "1", 0.0, 0.1, relative=False,
             what="modal damping ratio"),
           P("payload", "inertia", "payload_mass_kg", None, "kg", 0.0, 0.5, relative=False,
             what="payload mass at link 2's tip"),
           P("hub", "inertia", "hub_inertia_kg_m2", None, "kg·m²", 0.0, 5e-3, relative=False,
             what="shoulder hub inertia"),
           P("armature1", "inertia", "shoulder_armature_kg_m2", None, "kg·m²", 0.3, 3.0, floor=1e-4,
             what="shoulder rotor inertia (reflected)"),
           P("armature2", "inertia", "elbow_armature_kg_m2", None, "kg·m²", 0.3, 3.0, floor=1e-4,
             what="elbow rotor inertia (reflected)")]
    for j, joint in ((0, "shoulder"), (1, "elbow")):
        out += [P(f"viscous{j + 1}", "actuators", "viscous_nms_rad", j, "N·m·s/rad", 0.0, 5.0, floor=1e-3,
                  what=f"{joint} viscous friction"),
                P(f"coulomb{j + 1}", "actuators", "coulomb_nm", j, "N·m", 0.0, 5.0, floor=1e-2,
                  what=f"{joint} Coulomb friction"),
                P(f"strain_offset{j + 1}", "sensors", "strain_offset", j, "1", -1e-4, 1e-4, relative=False,
                  what=f"link {j + 1}'s gauge offset"),
                P(f"strain_gain{j + 1}", "sensors", "strain_gain", j, "1", 0.8, 1.2,
                  what=f"link {j + 1}'s gauge gain (gauge factor and amplifier over nominal)")]
    return {p.name: p for p in out}


#: Every parameter :func:`calibrate` can fit, by name; ``delay`` (the sensor delay, whole samples)
#: besides, profiled.
PARAMETERS = _registry()


@dataclass(frozen=True)
class Experiment:
    """What was played on the rig: the log, the excitation added to the controller's torque (the
    plan), the controller, the configuration held.

    Attributes
    ----------
    log : RigLog
    excitation_nm : ndarray (N, 2)
    controller : str
        The controller file (or reference) that ran.
    at_rad : (float, float)
    """

    log: object
    excitation_nm: np.ndarray
    controller: str
    at_rad: tuple

    @property
    def rate_hz(self) -> float:
        return 1.0 / self.log.sample_period_s

    def channels(self):
        """The log's channels a fit compares: encoder angles, gauges, accelerometers."""
        return tuple(c for c in ("theta1", "theta2", "strain_root1", "strain_root2", "accel_tip1", "accel_tip2")
                     if c in self.log.columns)


def _prediction_dict(spec_dict):
    """A candidate as the prediction runs it: its sensors without noise and quantization."""
    sensors = dict(spec_dict.get("sensors", {}))
    for key in ("strain_noise", "encoder_noise_rad", "accelerometer_noise_m_s2"):
        sensors.pop(key, None)
    sensors["encoder_counts_per_rev"] = [0, 0]
    out = dict(spec_dict)
    out["sensors"] = sensors
    return out


def predict(spec_dicts, experiment: Experiment, timestep_s, nthread=1):
    """What each spec (TOML-layout dicts) reads in the experiment: a list of dicts channel → (N,)
    array, None where the run diverged."""
    from flexsim.io.controller_files import read_controller
    from flexsim.io.logs import log_from_run
    from flexsim.model.mujoco_arm import MujocoArm
    from flexsim.sim.mujoco_loop import ClosedLoopRun, Reference, RunOptions, run_closed_loops
    from flexsim.model.spec import arm_spec_from_dict

    K, _ = read_controller(experiment.controller)
    exc = np.asarray(experiment.excitation_nm, float)
    n = len(exc)
    rate = experiment.rate_hz

    def feed(t):
        return exc[np.clip(np.round(np.asarray(t) * rate).astype(int), 0, n - 1)]

    runs = []
    for d in spec_dicts:
        spec = arm_spec_from_dict(_prediction_dict(d))
        arm = MujocoArm.from_spec(spec, timestep_s=timestep_s)
        runs.append(ClosedLoopRun(spec, arm, K, Reference(tuple(experiment.at_rad), tuple(experiment.at_rad), "step", 0.0),
                                  RunOptions(duration_s=n / rate, rate_hz=rate, seed=0), feed))
    out = []
    for r in run_closed_loops(runs, linear_twin=False, nthread=nthread):
        if not r.stable:
            out.append(None)
            continue
        cols = log_from_run(r).columns
        out.append({c: np.asarray(cols[c][:n], float) for c in experiment.channels() if c in cols})
    return out


@dataclass
class Calibration:
    """A fit's outcome.

    Attributes
    ----------
    names : tuple of str
        The parameters fitted (:data:`PARAMETERS`), then ``delay`` if profiled.
    nominal, values, intervals : dict
        Name → value in its unit (intervals: the 95 % half-widths; the delay's is 0, profiled).
    units : dict
    spec_dict : dict
        The calibrated spec (TOML layout).
    nrmse_before, nrmse_after : dict
        Channel → ‖prediction − log‖ / ‖log − its mean‖, at the nominal and the fitted values.
    nrmse_unseen : dict
        The same at the fitted values over the part of the log the search did not see (after its
        window; empty if it saw the whole log).
    delay_costs : dict
        Delay (samples) → the fit's cost there.
    iterations : int
    time_s : float
    history : list
        Per iteration, the cost and the values.
    prediction, prediction_before, measured : dict
        Channel → array, at the fitted and the nominal values, and from the log (for the report's
        plots).
    provenance : dict
        The log's provenance, the controller, the configuration, the runs made, the timestep, the
        channels, the window.
    """

    names: tuple
    nominal: dict
    values: dict
    intervals: dict
    units: dict
    spec_dict: dict
    nrmse_before: dict
    nrmse_after: dict
    nrmse_unseen: dict = field(default_factory=dict)
    delay_costs: dict = field(default_factory=dict)
    iterations: int = 0
    time_s: float = 0.0
    history: list = field(default_factory=list)
    prediction: dict = field(default_factory=dict, repr=False)
    prediction_before: dict = field(default_factory=dict, repr=False)
    measured: dict = field(default_factory=dict, repr=False)
    provenance: dict = field(default_factory=dict)


def _check_names(names):
    if not names:
        raise SpecError(f"calibrate: name the parameters to fit, e.g. E1,E2,payload (one or more of "
                        f"{', '.join([*PARAMETERS, 'delay'])})")
    bad = [n for n in names if n not in PARAMETERS and n != "delay"]
    if bad:
        raise SpecError(f"calibrate: unknown parameter {bad[0]!r}; the parameters are "
                        f"{', '.join([*PARAMETERS, 'delay'])}")
    if len(set(names)) != len(names):
        raise SpecError(f"calibrate: a parameter is named twice in {', '.join(names)}")


def calibrate(experiment: Experiment, base_spec, names, max_iter=15, final_iter=0, window_s=5.0, nthread=1,
              progress=None) -> Calibration:
    """Fit the spec's parameters ``names`` to the experiment's log (module notes).

    On MuJoCo in closed loop: Levenberg–Marquardt over the first ``window_s`` of the log — with the
    delay profiled, at the delay the nominal values prefer and then, from that fit, at every other
    delay whose loop holds the nominal arm, the best fit kept (at the nominal values a wrong delay
    can look better than the right one, and a fit at a wrong delay ends in a false minimum: seen, E
    12 % off on a 2 s log) —; then the whole log's Jacobian at that estimate gives the intervals
    (with ``final_iter`` > 0, that many iterations over the whole log first). The rest of the log,
    which the search did not see, validates the estimate: ``nrmse_unseen``.

    Parameters
    ----------
    experiment : Experiment
    base_spec : ArmSpec
        The spec the fit starts from (its values are the nominal ones) and edits.
    names : sequence of str
        :data:`PARAMETERS` names, and ``"delay"`` for the sensor delay.
    max_iter, final_iter : int
        Levenberg–Marquardt iterations at most over the window, and then over the whole log (0:
        none, the estimate is the window's).
    window_s : float
        The first stages' part of the log (s); the whole log if it is shorter.
    nthread : int
        Threads of the lock-step batch (the Jacobian's columns in parallel).
    progress : callable, optional
        Called with one line of text per stage and per iteration.

    Returns
    -------
    Calibration
        The intervals are the 95 % intervals of :func:`mujoco.sysid.calculate_intervals` widened by
        the residual's correlation: its variance counts one independent sample per integrated
        autocorrelation time of each channel, not one per sample.
    """
    import io

    from mujoco import sysid

    from flexsim.model.spec import arm_spec_as_dict

    names = tuple(names)
    _check_names(names)
    t0 = time.perf_counter()
    say = progress or (lambda m: None)
    base = arm_spec_as_dict(base_spec)
    chans = experiment.channels()
    n_log = len(experiment.log)
    if len(experiment.excitation_nm) != n_log:
        raise SpecError(f"calibrate: the plan has {len(experiment.excitation_nm)} samples and the log {n_log}: "
                        f"give the plan the log was made with")
    meas_all = {c: np.asarray(experiment.log.columns[c], float) for c in chans}
    spread = {c: float(np.std(v)) or 1.0 for c, v in meas_all.items()}
    free = [PARAMETERS[n] for n in names if n != "delay"]
    nominal = {p.name: p.nominal(base) for p in free}
    scale = np.array([p.scale(nominal[p.name]) for p in free])
    lo = np.array([p.bounds(nominal[p.name])[0] for p in free]) / scale
    hi = np.array([p.bounds(nominal[p.name])[1] for p in free]) / scale
    x0 = np.clip(np.array([nominal[p.name] for p in free]) / scale, lo + 0.01 * (hi - lo), hi - 0.01 * (hi - lo))
    timestep = _safe_timestep(base, free, nominal)
    delay0 = int(base.get("sensors", {}).get("delay_samples", 0))
    evaluations = [0]
    history = []

    def spec_of(x, delay):
        d = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
        for p, v in zip(free, x * scale):
            p.set(d, v)
        d.setdefault("sensors", {})["delay_samples"] = int(delay)
        return d

    def part(n):
        return Experiment(_head(experiment.log, n), experiment.excitation_nm[:n], experiment.controller,
                          experiment.at_rad)

    def residual_columns(points, exp):
        """Residual columns (one per (x, delay) point) over ``exp``'s samples, in one batch."""
        n = len(exp.log)
        preds = predict([spec_of(xp, d) for xp, d in points], exp, timestep, nthread)
        evaluations[0] += len(points)
        cols = []
        for pr in preds:
            if pr is None:                      # a diverged candidate: a large, finite residual
                cols.append(np.full(len(chans) * n, 1e3))
            else:
                cols.append(np.concatenate([(pr[c] - meas_all[c][:n]) / spread[c] for c in chans]))
        return np.array(cols).T

    def cost(points, exp):
        r = residual_columns(points, exp)
        return 0.5 * np.sum(r ** 2, axis=0)

    def fit(x, delay, exp, iters, label):
        if not free:
            return x, None
        say(f"calibrate: {label}: {', '.join(p.name for p in free)}, the delay at {delay} samples ...")
        params = sysid.ParameterDict()
        x = np.clip(x, lo + 1e-3 * (hi - lo), hi - 1e-3 * (hi - lo))     # a start off the bounds
        for p, v, a, b in zip(free, x, lo, hi):
            params.add(sysid.Parameter(p.name, float(v), float(a), float(b)))

        def fn(xv, _params):
            xv = np.asarray(xv, float)
            cols = xv[:, None] if xv.ndim == 1 else xv
            r = residual_columns([(cols[:, k], delay) for k in range(cols.shape[1])], exp)
            return [r[:, 0] if xv.ndim == 1 else r], None, None

        best = []

        def on_iter(trace):
            it = trace[-1]
            if not best or it.objective < best[0].objective:
                best[:] = [it]
            vals = np.asarray(it.candidate).ravel() * scale
            history.append({"stage": label, "delay": delay, "cost": float(it.objective),
                            "values": {p.name: float(v) for p, v in zip(free, vals)}})
            say(f"  iteration {len(trace)}: cost {float(it.objective):.5g}; " +
                ", ".join(f"{p.name} {v:.5g}" for p, v in zip(free, vals)))
            if len(trace) >= 3 and trace[-3].objective - it.objective <= _FTOL * it.objective:
                raise _Converged(best[0])       # MuJoCo's LM has no cost tolerance: two idle iterations end it

        try:
            fitted, result = sysid.optimize(params, fn, optimizer="mujoco", verbose=False, max_iters=iters,
                                            eps=_FD_STEP, mu_factor=10.0, xtol=1e-6, iter_callback=on_iter,
                                            output=io.StringIO())
        except _Converged as done:
            return (np.clip(np.asarray(done.iteration.candidate, float).ravel(), lo, hi),
                    np.asarray(done.iteration.jacobian, float))
        return np.asarray(fitted.as_vector(), float), np.asarray(result.jac, float)

    n_win = min(n_log, max(2, int(round(window_s * experiment.rate_hz))))
    win = part(n_win) if n_win < n_log else experiment
    full = experiment
    delays = list(range(MAX_DELAY + 1)) if "delay" in names else [delay0]
    delay = delay0
    x = x0
    if len(delays) > 1:
        c = cost([(x0, d) for d in delays], win)
        say("calibrate: the sensor delay at the nominal values, cost per delay " +
            ", ".join(f"{d}: {v:.4g}" for d, v in zip(delays, c)))
        delay = delays[int(np.argmin(c))]
        # the delays whose loop holds the nominal arm (a diverging one costs far more)
        delays = [d for d, v in zip(delays, c) if v <= 10 * min(c)]
    # the window's fit at the delay the nominal values prefer, then from there at every other delay
    # whose loop holds the nominal arm (at the nominal values the right delay need not look best —
    # seen: 0 preferred for 1 with the payload and the moduli far off — and a fit at a wrong delay
    # ends in a false minimum: E 12 % off on a 2 s log); the best fit is kept
    label = f"the first {n_win / experiment.rate_hz:g} s"
    x, J = fit(x, delay, win, max_iter, label)
    costs = {}
    if len(delays) > 1:
        fits = {delay: (float(cost([(x, delay)], win)[0]), x, J)}
        for d in delays:
            if d not in fits:
                # from the first fit, unless that point's loop does not hold at this delay (then from
                # the nominal values): whichever costs less
                warm, cold = cost([(fits[delay][1], d), (x0, d)], win)
                start, where = (fits[delay][1], f"the fit at {delay} samples") if warm <= cold else (x0, "nominal")
                xd, Jd = fit(start, d, win, max_iter, label + f", from {where}")
                fits[d] = (float(cost([(xd, d)], win)[0]), xd, Jd)
        costs = {d: v[0] for d, v in sorted(fits.items())}
        delay = min(costs, key=costs.get)
        _, x, J = fits[delay]
        say("calibrate: cost per delay at each one's fit, " + ", ".join(f"{d}: {v:.4g}" for d, v in costs.items())
            + f": {delay} samples")
    if win is not full and final_iter > 0:
        x, J = fit(x, delay, full, final_iter, "the whole log")
    if free and (win is not full) and final_iter == 0:
        say(f"calibrate: the whole log's Jacobian at the estimate ({len(free) + 1} runs) ...")
        J, r_star = _jacobian(x, delay, full, residual_columns, lo, hi)
    else:
        r_star = residual_columns([(x, delay)], full)[:, 0]
    if free and J is not None and J.shape[0] == r_star.size:
        _, half = sysid.calculate_intervals([r_star], J)
        half = np.asarray(half, float) * scale * math.sqrt(_correlation_time(r_star, len(chans)))
    else:
        half = np.full(len(free), math.nan)
    before, after = predict([spec_of(x0, delay0), spec_of(x, delay)], full, timestep, nthread)
    values = {p.name: float(v) for p, v in zip(free, x * scale)}
    intervals = {p.name: float(h) for p, h in zip(free, half)}
    units = {p.name: p.unit for p in free}
    nom = dict(nominal)
    if "delay" in names:
        values["delay"], intervals["delay"], units["delay"], nom["delay"] = delay, 0.0, "samples", delay0
    return Calibration(names=names, nominal=nom, values=values, intervals=intervals, units=units,
                       spec_dict=spec_of(x, delay), nrmse_before=_nrmse(before, meas_all),
                       nrmse_after=_nrmse(after, meas_all),
                       nrmse_unseen=(_nrmse({c: v[n_win:] for c, v in after.items()},
                                            {c: v[n_win:] for c, v in meas_all.items()})
                                     if after is not None and n_win < n_log else {}),
                       delay_costs=costs, iterations=len(history),
                       time_s=time.perf_counter() - t0, history=history, prediction=after or {},
                       prediction_before=before or {}, measured=meas_all,
                       provenance={"log": experiment.log.provenance, "controller": experiment.controller,
                                   "at_rad": list(experiment.at_rad), "evaluations": evaluations[0],
                                   "timestep_s": timestep, "channels": list(chans), "window_s": n_win /
                                   experiment.rate_hz})


class _Converged(Exception):
    """Raised from the optimizer's iteration callback once the cost stops falling."""

    def __init__(self, iteration):
        super().__init__("converged")
        self.iteration = iteration


def _jacobian(x, delay, exp, residual_columns, lo, hi):
    """The residual's finite-difference Jacobian at x over ``exp`` (one batch of len(x) + 1 runs),
    and the residual there; each step :data:`_FD_STEP` · max(1, |x|), away from the nearer bound."""
    h = _FD_STEP * np.maximum(1.0, np.abs(x))
    h = np.where(x + h > hi, -h, h)
    pts = [(x, delay)] + [(x + h[i] * np.eye(len(x))[i], delay) for i in range(len(x))]
    R = residual_columns(pts, exp)
    return (R[:, 1:] - R[:, :1]) / h[None, :], R[:, 0]


def _head(log, n):
    """The log's first n samples."""
    return type(log)({k: v[:n] for k, v in log.columns.items()}, log.provenance)


def _correlation_time(r, nchannels):
    """The residual's integrated autocorrelation time (samples), the largest over its channels:
    1 + 2 Σ ρ(k), summed up to the first lag where ρ falls below zero."""
    worst = 1.0
    for c in np.split(np.asarray(r, float), nchannels):
        c = c - c.mean()
        v = float(np.dot(c, c))
        if v == 0:
            continue
        f = np.fft.rfft(c, 2 * len(c))
        rho = np.fft.irfft(f * np.conj(f))[:len(c)] / v
        neg = np.nonzero(rho < 0)[0]
        m = int(neg[0]) if neg.size else len(rho)
        worst = max(worst, 1.0 + 2.0 * float(rho[1:m].sum()))
    return worst


def _nrmse(pred, meas):
    if pred is None:
        return {c: math.inf for c in meas}
    return {c: float(np.linalg.norm(pred[c] - meas[c]) / (np.linalg.norm(meas[c] - meas[c].mean()) or 1.0))
            for c in meas if c in pred}


def _safe_timestep(base, free, nominal):
    """One physics timestep for every candidate: the automatic one of the stiffest (every Young's
    modulus at its upper bound)."""
    from flexsim.model.mjcf import build_mjcf
    from flexsim.model.spec import arm_spec_from_dict

    d = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for p in free:
        if p.key == "youngs_modulus_pa":
            p.set(d, p.bounds(nominal[p.name])[1])
    xml = build_mjcf(arm_spec_from_dict(d))
    import re

    return float(re.search(r'<option timestep="([^"]+)"', xml).group(1))


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "inf" if v == math.inf else "-inf" if v == -math.inf else repr(v)
    if isinstance(v, str):
        import json

        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"no TOML form for {v!r}")


def write_overlay(calibration: Calibration, path, base_path):
    """The calibrated spec as an overlay of ``base_path``: what the fit changed, and where it came
    from (comment lines: the log, the intervals, the fit's figures), written atomically.

    Parameters
    ----------
    calibration : Calibration
    path : str or Path
        The overlay (.toml) to write.
    base_path : str or Path
        The spec the fit started from; the overlay names it relative to its own folder.

    Returns
    -------
    Path
    """
    import json

    from flexsim.atomic import atomic_path

    path = Path(path)
    base_path = Path(base_path)
    lines = ["# flexsim identify: the spec's parameters fitted to a rig log (closed-loop output error on MuJoCo,",
             "# mujoco.sysid's Levenberg–Marquardt; 95 % intervals). Load it as any spec: it starts from `base`.",
             "# provenance: " + json.dumps({"log": calibration.provenance.get("log"),
                                            "controller": calibration.provenance.get("controller")},
                                           sort_keys=True, default=str, ensure_ascii=False)]
    for n in calibration.names:
        lines.append(f"# {n}: {calibration.values[n]:.6g} ± {calibration.intervals[n]:.3g} {calibration.units[n]} "
                     f"(nominal {calibration.nominal[n]:.6g})")
    lines.append("# NRMSE per channel, nominal → fitted: " + ", ".join(
        f"{c} {calibration.nrmse_before[c]:.4f} → {calibration.nrmse_after[c]:.4f}" for c in calibration.nrmse_after))
    import os

    base_text = os.path.relpath(base_path.resolve(), path.resolve().parent)     # the pair moves together
    lines.append(f"base = {_toml_value(base_text)}")
    sections = {}
    for n in calibration.names:
        if n == "delay":
            sections.setdefault("sensors", {})["delay_samples"] = int(calibration.values["delay"])
            continue
        p = PARAMETERS[n]
        sections.setdefault(p.section, {})[p.key] = calibration.spec_dict[p.section][p.key]
    for sec, keys in sections.items():
        lines.append(f"\n[{sec}]")
        for k, v in keys.items():
            lines.append(f"{k} = {_toml_value(v)}")
    with atomic_path(path) as tmp:
        Path(tmp).write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
