"""Independent verification of a controller on a generalized plant.

Nothing from the LMI solve is trusted: the closed loop is formed again with python-control's
``lft``, its poles are computed, and its norms come from SLICOT (H∞, ab13dd through
``control.norm``) and from the controllability Gramian (H2, Bartels–Stewart: SLICOT's sb03md refuses the
near-origin poles these plants keep by design).
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np
import scipy.linalg

from flexsim.errors import SynthesisError

__all__ = ["Verification", "verify", "closed_loop", "hinf_norm", "h2_norm"]

#: A recomputed norm may exceed the LMI's certified bound by this relative amount (solver
#: tolerance and norm-computation tolerance) before the controller is rejected.
BOUND_TOLERANCE = 2e-3


@dataclass(frozen=True)
class Verification:
    closed_loop: control.StateSpace
    max_pole_real: float
    gamma: float | None
    nu: float | None


def closed_loop(P, K, nmeas, ncon):
    """w → z of the plant P closed by u = K y (lower LFT)."""
    return P.lft(K, nu=ncon, ny=nmeas)


def hinf_norm(sys):
    """H∞ norm (SLICOT ab13dd); inf for a system with poles on or right of the imaginary axis."""
    if sys.nstates and np.max(np.linalg.eigvals(sys.A).real) >= 0:
        return float("inf")
    return float(control.norm(sys, "inf", tol=1e-7, print_warning=False))


def h2_norm(sys):
    """H2 norm from the controllability Gramian; inf if unstable or with a feedthrough."""
    D = np.asarray(sys.D)
    if np.abs(D).max(initial=0) > 1e-12 * max(1.0, np.abs(sys.C).max(initial=0)):
        return float("inf")
    if sys.nstates == 0:
        return 0.0
    if np.max(np.linalg.eigvals(sys.A).real) >= 0:
        return float("inf")
    A, B = np.asarray(sys.A), np.asarray(sys.B)
    W = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    return float(np.sqrt(max(np.trace(sys.C @ W @ sys.C.T), 0.0)))


def verify(P, K, nmeas, ncon, nz_inf, nz2, gamma_bound=None, nu_bound=None, what="controller",
           reconstruction_condition=None) -> Verification:
    """Close the loop and check internal stability and the claimed bounds.

    Raises
    ------
    SynthesisError
        If the closed loop is not internally stable, or a recomputed norm exceeds its bound by more
        than :data:`BOUND_TOLERANCE`.
    """
    cl = closed_loop(P, K, nmeas, ncon)
    poles = np.linalg.eigvals(cl.A) if cl.nstates else np.zeros(0)
    max_re = float(poles.real.max()) if poles.size else -np.inf
    hint = (f" (reconstruction condition number {reconstruction_condition:.1e})"
            if reconstruction_condition else "")
    if not np.all(np.isfinite(poles)) or max_re >= 0:
        raise SynthesisError(f"{what}: the closed loop is not internally stable (largest pole real part "
                             f"{max_re:.3e}){hint}; the controller was not returned")
    gamma = nu = None
    if nz_inf:
        gamma = hinf_norm(cl[:nz_inf, :])
        if gamma_bound is not None and gamma > gamma_bound * (1 + BOUND_TOLERANCE) + 1e-9:
            raise SynthesisError(f"{what}: recomputed H∞ norm {gamma:.6g} exceeds the LMI bound "
                                 f"{gamma_bound:.6g}{hint}; the controller was not returned")
    if nz2:
        nu = h2_norm(cl[nz_inf:nz_inf + nz2, :])
        if nu_bound is not None and nu > nu_bound * (1 + BOUND_TOLERANCE) + 1e-9:
            raise SynthesisError(f"{what}: recomputed H2 norm {nu:.6g} exceeds the LMI bound "
                                 f"{nu_bound:.6g}{hint}; the controller was not returned")
    return Verification(cl, max_re, gamma, nu)
