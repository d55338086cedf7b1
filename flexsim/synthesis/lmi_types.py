"""The LMI synthesis' public types: pole regions, solver options, the verified result."""

from __future__ import annotations

from dataclasses import dataclass, field

import control
import numpy as np

from flexsim.errors import SynthesisError

__all__ = ["PoleRegion", "LmiOptions", "SynthesisResult"]


@dataclass(frozen=True)
class PoleRegion:
    """Closed-loop poles confined to {Re s < −min_decay_rate} ∩ {|s| < max_frequency_rad_s} ∩
    {damping ratio > min_damping_ratio} (Chilali & Gahinet LMI regions; conservative, as they
    share the Lyapunov pair with the performance objectives)."""

    min_decay_rate: float = 0.0
    min_damping_ratio: float = 0.0
    max_frequency_rad_s: float = np.inf

    def __post_init__(self):
        if self.min_decay_rate < 0 or not 0 <= self.min_damping_ratio < 1 or not self.max_frequency_rad_s > 0:
            raise SynthesisError(f"pole region {self}: need min_decay_rate >= 0, 0 <= min_damping_ratio < 1, "
                                 f"max_frequency_rad_s > 0")

    @property
    def active(self):
        return self.min_decay_rate > 0 or self.min_damping_ratio > 0 or np.isfinite(self.max_frequency_rad_s)


@dataclass(frozen=True)
class LmiOptions:
    """Numerical settings of the LMI solve (defaults suit plants scaled by :func:`condition`).

    margin : strictness of every LMI, relative to 1 after conditioning.
    penalty : weight of the trace penalty (tr X + tr Y)/n that keeps the Lyapunov pair bounded.
    pp_margin : [[Y, I], [I, X]] ≥ pp_margin·I bounds the conditioning of the controller
        reconstruction; raised ×100 (up to ``max_pp_margin``) while the reconstructed
        controller fails verification.
    eliminate : remove Â by the projection lemma where one LMI holds it (exact; smaller cones).
    tol : Clarabel's gap and feasibility tolerances (looser ones are tried if it stalls).
    time_scaling : scale time so the plant's poles sit around 1 (H∞ norms unchanged).
    refine : when the trace penalty is more than 10 × ``penalty`` of the objective at the
        solution (small norms, singular plants), solve again with the penalty scaled to the
        objective found; the better verified controller is kept.
    balance_rounds : with ``refine``, when the solution's X or Y spreads over more than
        ``balance_spread`` (singular plants, whose optimum lies at X or Y → ∞), solve again in
        the plant state coordinates that make X and Y equal and diagonal, up to this many times
        while the verified norm improves by more than 0.01 %.
    """

    margin: float = 1e-7
    penalty: float = 1e-6
    pp_margin: float = 1e-6
    max_pp_margin: float = 1e-2
    eliminate: bool = True
    tol: float = 1e-7
    max_iter: int = 200
    time_scaling: bool = True
    refine: bool = True
    balance_rounds: int = 6
    balance_spread: float = 1e4
    verbose: bool = False


@dataclass(frozen=True)
class SynthesisResult:
    """A verified controller and how it was obtained.

    Attributes
    ----------
    controller : control.StateSpace
        u = K y, named inputs/outputs taken from the plant's measurement and control signals.
    closed_loop : control.StateSpace
        w → z of the whole plant with this controller.
    gamma, nu : float or None
        H∞ norm of w → z∞ and H2 norm of w → z2, recomputed on the closed loop.
    gamma_bound, nu_bound : float or None
        Certified bounds: never below the verified norms (gamma ≤ gamma_bound, nu ≤ nu_bound always);
        the LMI's own value, or the verified norm × (1 + 1e-6) where the LMI's sits below it within
        ``bound_tolerance``.
    lmi_gamma_bound, lmi_nu_bound : float or None
        The bounds as the LMI solution gives them (solver tolerance included).
    bound_tolerance : float
        Relative amount a verified norm may exceed the LMI's bound before the controller is refused.
    regularity : dict
        ``singular``: the rank tests of the standard problem that fail (empty for a regular plant).
    status : str
        Solver status of the final solve.
    iterations : int
        Solver iterations, summed over the solves.
    solve_time_s, time_s : float
        Time in the solver, and for the whole call (formulation, solves, reconstruction,
        verification).
    max_pole_real : float
        Largest real part of the closed-loop poles (negative: stable).
    """

    controller: control.StateSpace
    closed_loop: control.StateSpace
    gamma: float | None
    nu: float | None
    gamma_bound: float | None
    nu_bound: float | None
    status: str
    iterations: int
    solve_time_s: float
    time_s: float
    max_pole_real: float
    method: str
    solves: list = field(default_factory=list)
    lmi_gamma_bound: float | None = None
    lmi_nu_bound: float | None = None
    bound_tolerance: float = 0.0
    regularity: dict = field(default_factory=dict)


# --- the LMIs -----------------------------------------------------------------------------------

