"""The value types of the structured synthesis (:mod:`.structured`): its pole constraints, its
options and its result — apart, so that the search (:mod:`._structured_search`) and the driver
import them from one place below both."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from flexsim.errors import SynthesisError
from flexsim.synthesis._structured_plant import _finite
from flexsim.synthesis.lmi import PoleRegion

__all__ = ["DampingBand", "StructuredOptions", "StructuredResult"]


@dataclass(frozen=True)
class DampingBand:
    """Hard pole constraints of :func:`hinfstruct` (continuous-equivalent poles s, 1/s, rad/s).

    min_decay_rate : every pole has Re s ≤ −min_decay_rate.
    min_damping_ratio : every complex pole with |s| in ``band_rad_s`` has ζ ≥ min_damping_ratio.
    band_rad_s : (low, high) frequencies where the damping floor applies (default: all).
    max_frequency_rad_s : every pole has |s| ≤ this.
    """

    min_decay_rate: float = 0.0
    min_damping_ratio: float = 0.0
    band_rad_s: tuple = (0.0, math.inf)
    max_frequency_rad_s: float = math.inf

    def __post_init__(self):
        lo, hi = self.band_rad_s
        if not (self.min_decay_rate >= 0 and 0 <= self.min_damping_ratio < 1 and self.max_frequency_rad_s > 0
                and 0 <= lo < hi):
            raise SynthesisError(f"pole constraints {self}: need min_decay_rate >= 0, 0 <= min_damping_ratio < 1, "
                                 f"max_frequency_rad_s > 0 and a band (low, high) with 0 <= low < high")

    @classmethod
    def from_region(cls, region):
        if region is None:
            return cls()
        if isinstance(region, cls):
            return region
        if isinstance(region, PoleRegion):
            return cls(region.min_decay_rate, region.min_damping_ratio, (0.0, math.inf), region.max_frequency_rad_s)
        raise SynthesisError(f"region {region!r}: pass a DampingBand or a PoleRegion")


@dataclass(frozen=True)
class StructuredOptions:
    """Settings of :func:`hinfstruct`.

    Attributes
    ----------
    starts : int
        Starts of the local search (the first from the structure's own starting point, the
        others seeded random perturbations of it).
    seed : int
        Seed of the random starts.
    progress : callable or None
        Called with one line of text per round.
    max_iterations : int
        SLSQP iterations per round.
    rounds : int
        Frequency-refinement rounds per start.
    grid_points : int
        Frequencies of the dense grid on which active frequencies are found.
    peaks_per_plant : int
        Local maxima of σ̄ kept per plant and round.
    tol : float
        Relative agreement of the exact and the sampled worst-case norm that ends the rounds.
    stability_margin : float
        Poles kept at Re s ≤ −margin (continuous-equivalent, 1/s) at least.
    pole_bundle : int
        Worst poles per pole constraint handed to the SQP model, each with its gradient.
    stabilize_iterations : int
        SLSQP iterations of the first phase (reaching the pole region).
    time_limit_s : float or None
        Wall time (s) after which the search stops and the best controller so far is verified and
        returned (None: no cap).
    max_evaluations : int or None
        Evaluations of the closed loops (values with their gradients) after which the search
        stops likewise (None: no cap). With ``workers`` > 1 each start counts its own.
    start_scale : float, "plant" or None
        The scale of a full-order structure given as an integer order (its random starts are
        N(0, (0.3·scale)²) about its start, its pole at −scale): None, 1; ``"plant"``, 0.1 ×
        ‖A‖ / (‖B2‖·‖C2‖) of the first plant — the size of a gain that moves the loop as much as
        the plant moves itself (COMPleib's DLR2 at order 0: 4,244 from 6 starts, where unit-scale
        starts stop at 5,916–30,653).
    polish_max_params : int
        After its SQP rounds, each start of a structure with at most this many parameters is
        polished by Nelder–Mead on the exact worst case (SLICOT's norm of every closed loop, the
        pole constraints held): the SQP on sampled frequencies stalls where several peaks tie, a
        derivative-free search on the exact norm does not (COMPleib's DLR2 at order 0, 4
        parameters: the SQP ends at 8,178 from the default start, polished 4,008, against MATLAB's
        and HIFOO's published 4,010). Only where no pole region and no controller gain bound is given
        (the plain H∞/H2 problem); 0 never.
    workers : int
        Starts run in this many processes at once (forked: nothing is pickled on the way in; each
        start's outcome comes back). 1: one after the other in this process. The result is the
        same either way, start for start (the time cap aside: a capped search stops each
        parallel start at the deadline, where one after the other leaves the later ones not run).
    """

    starts: int = 3
    seed: int = 0
    progress: Callable[[str], None] | None = None
    max_iterations: int = 150
    rounds: int = 6
    grid_points: int = 240
    peaks_per_plant: int = 6
    tol: float = 2e-3
    stability_margin: float = 1e-7
    pole_bundle: int = 3
    stabilize_iterations: int = 400
    time_limit_s: float | None = None
    max_evaluations: int | None = None
    start_scale: object = None
    workers: int = 1
    polish_max_params: int = 12

    def __post_init__(self):
        if self.time_limit_s is not None and not (math.isfinite(self.time_limit_s) and self.time_limit_s > 0):
            raise SynthesisError(f"StructuredOptions.time_limit_s = {self.time_limit_s!r}: a finite time > 0 s, or "
                                 f"None for no cap")
        if self.max_evaluations is not None and (isinstance(self.max_evaluations, bool) or
                                                 not isinstance(self.max_evaluations, int) or
                                                 self.max_evaluations < 1):
            raise SynthesisError(f"StructuredOptions.max_evaluations = {self.max_evaluations!r}: a whole number "
                                 f">= 1, or None for no cap")
        if (isinstance(self.polish_max_params, bool) or not isinstance(self.polish_max_params, int)
                or self.polish_max_params < 0):
            raise SynthesisError(f"StructuredOptions.polish_max_params = {self.polish_max_params!r}: a whole number "
                                 f">= 0 (0: no polish)")
        if isinstance(self.starts, bool) or not isinstance(self.starts, int) or self.starts < 1:
            raise SynthesisError(f"StructuredOptions.starts = {self.starts!r}: a whole number >= 1")
        if self.start_scale is not None and self.start_scale != "plant" and not (
                isinstance(self.start_scale, (int, float)) and not isinstance(self.start_scale, bool)
                and math.isfinite(self.start_scale) and self.start_scale > 0):
            raise SynthesisError(f"StructuredOptions.start_scale = {self.start_scale!r}: a scale > 0, 'plant', or None")
        if isinstance(self.workers, bool) or not isinstance(self.workers, int) or not 1 <= self.workers <= 256:
            raise SynthesisError(f"StructuredOptions.workers = {self.workers!r}: a whole number of processes, 1 … 256")


@dataclass(frozen=True)
class StructuredResult:
    """A verified fixed-structure controller over a plant set.

    Attributes
    ----------
    controller : control.StateSpace
        u = K y (discrete with the first plant's sample time when the plants are discrete; a
        continuous structure is discretized by Tustin then, at each plant's own sample time in
        the design and the checks, and ``controller_continuous`` keeps it).
    controller_continuous : control.StateSpace or None
    parameters : ndarray
    structure : Structure
    gamma, nu : float or None
        Certified worst case over the set: the largest per-plant H∞ norm (w → z∞) recomputed by
        SLICOT, the largest H2 norm (w → z2) recomputed from the Gramian.
    gammas, nus : list of float
        Per-plant norms (the same order as the plants).
    max_pole_real : list of float
        Per plant, the largest continuous-equivalent real part of the closed-loop poles (1/s).
    min_damping : list of float
        Per plant, the least damping ratio of the poles in the constraint band (nan: none there).
    peak_frequencies_rad_s : list of float
    objective : str
    iterations, rounds : int
    starts : list of dict
        Per start: its outcome, worst-case objective, γ and ν (or why it failed).
    start_parameters : list of ndarray or None
        Per start: the parameters it ended at (None where it found no controller meeting the
        pole constraints); ``structure.matrices(p)`` gives the controller.
    time_s : float
    evaluations : int
        Closed-loop evaluations (values with gradients) of the whole search.
    """

    controller: control.StateSpace
    controller_continuous: control.StateSpace | None
    parameters: np.ndarray
    structure: Structure
    gamma: float | None
    nu: float | None
    gammas: list
    nus: list
    max_pole_real: list
    min_damping: list
    peak_frequencies_rad_s: list
    objective: str
    iterations: int
    rounds: int
    starts: list = field(default_factory=list)
    time_s: float = 0.0
    start_parameters: list = field(default_factory=list)
    evaluations: int = 0

    def to_dict(self):
        f = _finite
        return {"structure": self.structure.describe(self.parameters), "gamma": f(self.gamma), "nu": f(self.nu),
                "gammas": [f(g) for g in self.gammas], "nus": [f(v) for v in self.nus],
                "max_pole_real": [f(v) for v in self.max_pole_real],
                "min_damping": [f(v) for v in self.min_damping], "objective": self.objective,
                "iterations": self.iterations, "rounds": self.rounds, "starts": self.starts,
                "time_s": self.time_s}
