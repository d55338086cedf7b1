"""The paper's synthesis workflow on the arm: H2, H∞ and mixed H2/H∞ designs, each verified on
the design plant (inside :mod:`flexsim.synthesis`) and again on the full-order FEM plant, and
saved as ``controllers/*.npz`` with a JSON record of how it was made.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import control
import numpy as np

from flexsim.io.controller_files import COLLOCATED_METHODS, portable_source
from flexsim.io.controller_record import ControllerRecord, now_utc, versions
from flexsim.design.weighted import WeightedPlants, DesignSpec, weighted_plants
from flexsim.errors import SpecError, SynthesisError
from flexsim.model.fem import arm_fem
from flexsim.model.spec import ArmSpec
from flexsim.synthesis import h2_norm, h2hinfsyn, h2syn_lmi, hinf_norm, hinfsyn_lmi
from flexsim.synthesis.lmi import LmiOptions

__all__ = ["ArmController", "synthesize", "synthesize_collocated", "paper_workflow", "closed_loop_metrics",
           "verification_record", "LMI_METHODS", "DEFAULT_RATE_HZ"]

LMI_METHODS = ("h2", "hinf", "mixed")
#: LMI settings of the arm's designs (one solve each, see :func:`synthesize`).
ARM_LMI_OPTIONS = LmiOptions(refine=False)
#: The sample rate of the MuJoCo runs, at which every controller's sampled loop is verified.
DEFAULT_RATE_HZ = 1000.0


def verification_record(spec: ArmSpec, K, rate_hz=DEFAULT_RATE_HZ):
    """The honest check of a controller: plant × controller on the spec's own full-order FEM
    (its damping, nothing added), continuous and sampled at ``rate_hz`` (exact ZOH, Tustin)."""
    from flexsim.linear.loop_analysis import nominal_report

    out = nominal_report(spec, K, rate_hz)
    out["arm_spec"] = portable_source(spec.source) or spec.name
    states = out.pop("plant_states")       # said in words below, as the committed records do
    out["plant"] = (f"full-order FEM of the spec ({states} states), its own damping "
                    f"(beta = {spec.stiffness_damping_s:g} s, modal zeta = {spec.modal_damping_ratio:g}); "
                    f"weights excluded")
    return out


def system_name(name):
    """A python-control system name for controller ``name`` (a file's stem may hold '.', which
    python-control refuses): ``K_`` and the name with every other character made ``_``."""
    import re

    return "K_" + re.sub(r"[^0-9A-Za-z_]", "_", str(name))


def controller_record(spec: ArmSpec, K, method, name, rate_hz, t0, **fields):
    """The record every arm controller file carries, whatever made it
    (:class:`~flexsim.io.controller_record.ControllerRecord`, stored as its dict): name, method,
    signals, the rate it is verified at, its verification on the spec's own full-order FEM, the arm
    spec it was made for and the one it runs on (its method's registration, :mod:`flexsim.methods`),
    wall time since ``t0`` (a ``time.perf_counter()``), versions, date; ``fields`` are the method's own."""
    from flexsim.methods import METHODS
    from flexsim.model.spec import DAMPED_ARM_SPEC_PATH

    registered = METHODS.get(method)
    runs_on = DAMPED_ARM_SPEC_PATH if registered is not None and registered.runs_on == "damped" else spec.source
    return ControllerRecord(
        name=name, method=method, arm_spec=portable_source(spec.source), runs_on=portable_source(runs_on),
        rate_hz=float(rate_hz), controller_order=int(K.nstates), inputs=tuple(K.input_labels),
        outputs=tuple(K.output_labels), verification=verification_record(spec, K, rate_hz),
        theta_rad=tuple(spec.initial_angles_rad), time_s=time.perf_counter() - t0, versions=versions(),
        created=now_utc(), details=fields).to_dict()


@dataclass(frozen=True)
class ArmController:
    """One verified arm controller and its record (JSON-serializable)."""

    method: str
    controller: control.StateSpace
    record: dict

    @property
    def name(self):
        return self.record["name"]


def _finite(x):
    return None if x is None or not math.isfinite(x) else float(x)


def _channels(plants: WeightedPlants):
    zi = list(range(plants.nz_inf))
    z2 = list(range(plants.nz_inf, plants.nz_inf + plants.nz2))
    y = list(range(plants.nz_inf + plants.nz2, plants.nz_inf + plants.nz2 + plants.nmeas))
    return zi, z2, y


def closed_loop_metrics(plants: WeightedPlants, K, full=True):
    """Norms and stability of a controller on the full generalized plant (all channels).

    Returns
    -------
    dict
        ``stable``, ``max_pole_real``, ``gamma`` (z∞), ``nu`` (z2; None if infinite), ``nu_tip``
        (H2 norm of r → v_tip, m/rad).
    """
    P = plants.full if full else plants.reduced
    cl = P.lft(K, nu=plants.ncon, ny=plants.nmeas)
    poles = np.linalg.eigvals(cl.A)
    max_re = float(poles.real.max())
    nz_inf, nz2 = plants.nz_inf, plants.nz2
    out = {"stable": bool(max_re < 0), "max_pole_real": max_re}
    if max_re < 0:
        out["gamma"] = _finite(hinf_norm(cl[:nz_inf, :]))
        out["nu"] = _finite(h2_norm(cl[nz_inf:nz_inf + nz2, :]))
        # r → v_tip: the tip row of z2 is c_tip·v_tip.
        tip_row = nz_inf + P.output_labels[nz_inf:].index("tip")
        out["nu_tip"] = _finite(h2_norm(cl[tip_row, :]) / plants.design.tip_weight_per_m)
    else:
        out.update(gamma=None, nu=None, nu_tip=None)
    return out



def synthesize(spec: ArmSpec, design: DesignSpec, method: str, n=None, nu0=None, plants=None,
               options: LmiOptions | None = None, name=None, rate_hz=DEFAULT_RATE_HZ) -> ArmController:
    """Synthesize and verify one arm controller.

    Parameters
    ----------
    method : {'h2', 'hinf', 'mixed'}
    n : float
        Mixed only: minimize γ subject to ‖T2‖₂ ≤ n·ν0 (the paper's Eq. 24).
    nu0 : float, optional
        Mixed only: the H2-optimal value ν0 (computed by an H2 design if not given).

    Raises
    ------
    SynthesisError
        If the LMI fails, or the controller does not keep the full-order FEM plant stable.
    """
    if method not in LMI_METHODS:
        raise SpecError(f"method {method!r}: must be one of {', '.join(LMI_METHODS)}")
    t0 = time.perf_counter()
    # The paper workflow solves once per design (no refinement): the committed designs are what
    # this gives, and the refinement would lower γ by 0.2–0.5 % at about 3× the time.
    options = options or ARM_LMI_OPTIONS
    if plants is None:
        plants = weighted_plants(arm_fem(spec), design)
    P = plants.reduced
    zi, z2, y = _channels(plants)
    nmeas, ncon = plants.nmeas, plants.ncon
    if method == "hinf":
        result = hinfsyn_lmi(P[zi + y, :], nmeas, ncon, options=options)
    elif method == "h2":
        result = h2syn_lmi(P[z2 + y, :], nmeas, ncon, options=options)
    else:
        if n is None or not n > 0:
            raise SpecError(f"n = {n!r}: the mixed design needs a factor n > 0 on ν0")
        if nu0 is None:
            nu0 = _nu0(spec, design, plants, options)
        # At n = 1 the constraint ‖T2‖₂ ≤ ν0 leaves at best the H2 optimum, and with one
        # Lyapunov pair shared with Eq. 16 usually nothing: the solver then says so.
        result = h2hinfsyn(P, nmeas, ncon, plants.nz2, nu_max=n * nu0, options=options)
    K = result.controller
    design_metrics = closed_loop_metrics(plants, K, full=False)
    full = closed_loop_metrics(plants, K, full=True)
    if not full["stable"]:
        raise SynthesisError(f"{method}: the controller stabilizes the {P.nstates}-state design plant but not the "
                             f"{plants.full.nstates}-state full-order FEM plant (largest pole real part "
                             f"{full['max_pole_real']:.3e}); keep more flexible modes or add roll-off")
    if name is None:
        name = method if method != "mixed" else f"mixed_n{n:g}"
    record = controller_record(
        spec, K, method, name, rate_hz, t0, n=n, nu0=nu0, order=int(P.nstates), full_order=int(plants.full.nstates),
        gamma=_finite(result.gamma), nu=_finite(result.nu), gamma_bound=_finite(result.gamma_bound),
        nu_bound=_finite(result.nu_bound), design_plant=design_metrics, gamma_full_order=full["gamma"],
        nu_full_order=full["nu"], stable_full_order=full["stable"], full_order_plant=full,
        full_order_plant_note=(f"generalized plant on all FEM modes with the design's modal damping "
                               f"({design.modal_damping_ratio:g}) added; the spec's own loop is in 'verification'"),
        reduction_error_hinf=_finite(plants.reduction_error_hinf),
        solver={"name": "CLARABEL", "status": result.status, "iterations": result.iterations,
                "solve_time_s": result.solve_time_s, "synthesis_time_s": result.time_s},
        design_spec=design.to_dict(), design_spec_source=portable_source(design.source))
    return ArmController(method, K, record)


def synthesize_collocated(spec: ArmSpec, method: str, rate_hz=DEFAULT_RATE_HZ, kp_nm_rad=(1.0, 1.0),
                          kd_nms_rad=None, pole_rad_s=2000.0, progress=None,
                          name=None) -> ArmController:
    """The collocated baseline (``pd``) or the multi-model tuned collocated design (``tuned``).

    ``pd``: τ = kp e + kd s e/(s/pole + 1) per joint; without ``kd_nms_rad``, kd is tuned for the
    largest first-mode damping of the nominal loop sampled at ``rate_hz``.
    ``tuned``: :func:`flexsim.design.collocated_tuning.tune_over_grid` on the spec's full-order FEM over the
    θ2 × payload × E grid, sampled at ``rate_hz``; refused unless every grid point meets the
    targets.
    """
    from flexsim.design import collocated_tuning
    from flexsim.design.collocated import collocated_controller, pd_controller
    from flexsim.design.collocated_tuning import PlantSet, tune_pd

    if method not in COLLOCATED_METHODS:
        raise SpecError(f"method {method!r}: must be one of {', '.join(COLLOCATED_METHODS)}")
    t0 = time.perf_counter()
    nominal = (float(spec.initial_angles_rad[1]), spec.payload_mass_kg, 1.0)
    info = {}
    if method == "pd":
        if kd_nms_rad is None:
            kd_nms_rad = tune_pd(PlantSet(spec, [nominal], rate_hz), kp_nm_rad, pole_rad_s)
            info = {"kd_tuned_for": "largest first-mode damping of the nominal loop sampled at "
                                    f"{rate_hz:g} Hz (kp and pole held)"}
        K, gains = pd_controller(kp_nm_rad, kd_nms_rad, pole_rad_s)
    else:
        gains, info = collocated_tuning.tune_over_grid(spec, rate_hz, progress=progress)
        if not info["grid_met"]:
            misses = info["rounds"][-1]["grid_misses"]
            raise SynthesisError(f"tuned: after {len(info['rounds'])} rounds {len(misses)} grid points still miss a "
                                 f"target at {rate_hz:g} Hz (first: θ2 = {math.degrees(misses[0][0]):.0f}°, payload "
                                 f"{misses[0][1]:g} kg, E × {misses[0][2]:g}); no controller was written")
        K = collocated_controller(gains)
    name = name or method
    record = controller_record(spec, K, method, name, rate_hz, t0, gains=gains.to_dict(), tuning=info)
    return ArmController(method, control.ss(K.A, K.B, K.C, K.D, inputs=list(K.input_labels),
                                        outputs=list(K.output_labels), name=system_name(name)), record)


def _nu0(spec, design, plants, options):
    return nu0_of(synthesize(spec, design, "h2", plants=plants, options=options))


def nu0_of(h2: ArmController):
    """ν0 of Eq. 24: the H2 design's LMI bound (what a mixed design can be held to), else its ν."""
    return h2.record["nu_bound"] or h2.record["nu"]


def paper_workflow(spec, design, ns=(1, 2, 3, 5, 7, 10, 20), options=None, progress=None):
    """H2, H∞ and one mixed design per n (the paper's Fig. 5–7), sharing one design plant.

    Returns
    -------
    dict
        ``h2``, ``hinf``: ArmController; ``mixed``: list of (n, ArmController or SynthesisError);
        ``time_s``: wall time of the whole workflow.
    """
    t0 = time.perf_counter()
    plants = weighted_plants(arm_fem(spec), design)
    say = progress or (lambda msg: None)
    say("H2 design")
    h2 = synthesize(spec, design, "h2", plants=plants, options=options)
    say("H∞ design")
    hinf = synthesize(spec, design, "hinf", plants=plants, options=options)
    mixed = []
    nu0 = nu0_of(h2)
    for n in ns:
        say(f"mixed design n = {n:g}")
        try:
            mixed.append((n, synthesize(spec, design, "mixed", n=n, nu0=nu0, plants=plants, options=options)))
        except SynthesisError as exc:
            mixed.append((n, exc))
    return {"h2": h2, "hinf": hinf, "mixed": mixed, "nu0": nu0, "plants": plants,
            "time_s": time.perf_counter() - t0}
