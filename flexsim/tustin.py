"""The bilinear (Tustin) discretization, numpy only: one definition for the run path, the loop
analysis and the structured synthesis (importing this loads neither scipy nor python-control)."""

from __future__ import annotations

import numpy as np

from flexsim.errors import SynthesisError

__all__ = ["tustin", "inverse_tustin"]


def tustin(A, B, C, D, dt_s):
    """x⁺ = Ad x + Bd y, u = Cd x + Dd y: the bilinear transform (α = 1/2) as
    ``scipy.signal.cont2discrete(..., 'bilinear')`` computes it.

    Every stable continuous pole maps inside the unit circle, at any sample time.
    """
    A, B, C, D = (np.atleast_2d(np.asarray(M, float)) for M in (A, B, C, D))
    if A.size == 0:
        return np.zeros((0, 0)), np.zeros((0, D.shape[1])), np.zeros((D.shape[0], 0)), D.copy()
    n = A.shape[0]
    ima = np.eye(n) - 0.5 * dt_s * A
    Ad = np.linalg.solve(ima, np.eye(n) + 0.5 * dt_s * A)
    Bd = np.linalg.solve(ima, dt_s * B)
    Cd = np.linalg.solve(ima.T, C.T).T
    Dd = D + 0.5 * (C @ Bd)
    return Ad, Bd, Cd, Dd


def inverse_tustin(Ad, Bd, Cd, Dd, dt_s):
    """The continuous (A, B, C, D) whose Tustin discretization (:func:`tustin`) at
    ``dt_s`` is (Ad, Bd, Cd, Dd). Needs no eigenvalue of Ad at −1."""
    n = Ad.shape[0]
    if not n:
        return Ad, Bd, Cd, Dd
    I = np.eye(n)
    try:
        P = np.linalg.inv(Ad + I)
    except np.linalg.LinAlgError:
        raise SynthesisError("the discrete controller has a pole at z = -1: no continuous equivalent") from None
    A = (2.0 / dt_s) * (Ad - I) @ P
    B = (2.0 / dt_s) * P @ Bd
    C = 2.0 * Cd @ P
    return A, B, C, Dd - 0.5 * C @ Bd
