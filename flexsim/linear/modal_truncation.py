"""Modal truncation of a continuous state space: keep the modes below a frequency.

A design that searches over many arm variants evaluates each variant's closed loop hundreds of
times; the full-order FEM carries every element's modes up to tens of kHz, far above any
controller's bandwidth and the sampled loop's Nyquist frequency. Cutting them from the *design*
plants makes each evaluation several times cheaper; the design is still verified on the full-order
plant (every check of :func:`flexsim.design.robust_design.check_targets` is), and a grid point the cut
made it miss is caught there.

The cut is exact in the kept modes: the state space is balanced first (a diagonal similarity:
an FEM's A spans ω² of 1e10 and more, and an ordered Schur form of the unbalanced matrix moves
its eigenvalues by up to 1 rad/s), an ordered real Schur form puts the eigenvalues with
|λ| ≤ ω_max first, and a Sylvester equation decouples them from the rest, so the kept block has
exactly the full model's eigenvalues below ω_max (its rigid modes included) and the same
response of those modes. What is lost is the cut modes' own response, mostly their static part
(quasi-static flexure above ω_max). That is small for an arm whose joints carry inertia (a motor's
armature, a hub), and large for one whose joint torque reaches its link's root directly: there
the root strain *is* the torque, at every frequency, through the stiff modes a cut removes.
:func:`cut_error` measures it; a design refuses a cut that loses more than it allows.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

__all__ = ["modal_truncation", "cut_error"]


def modal_truncation(A, B, C, max_rad_s):
    """The state space (A, B, C) with only the modes whose eigenvalue has |λ| ≤ ``max_rad_s``.

    Parameters
    ----------
    A, B, C : array_like
        A continuous state space (x' = A x + B u, y = C x).
    max_rad_s : float
        The cut (rad/s): modes with |λ| above it go.

    Returns
    -------
    Ar, Br, Cr : ndarray
        The kept modes' state space (its states are not the original ones).

    Examples
    --------
    >>> import numpy as np
    >>> A = np.diag([-1.0, -1000.0]); B = np.ones((2, 1)); C = np.ones((1, 2))
    >>> Ar, Br, Cr = modal_truncation(A, B, C, 10.0)
    >>> Ar.shape, float(Ar[0, 0]), float((Cr @ Br)[0, 0])
    ((1, 1), -1.0, 1.0)
    """
    A = np.asarray(A, float)
    B = np.asarray(B, float)
    C = np.asarray(C, float)
    if not (math.isfinite(max_rad_s) and max_rad_s > 0):
        raise ValueError(f"max_rad_s = {max_rad_s!r}: the cut must be a finite frequency > 0 (rad/s)")
    Ab, (scale, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)     # Ab = S⁻¹ A S
    T, Z, k = scipy.linalg.schur(Ab, output="real", sort=lambda re, im: math.hypot(re, im) <= max_rad_s)
    if k == 0:
        raise ValueError(f"max_rad_s = {max_rad_s:g}: no mode of the model is at or below it "
                         f"(its slowest is {np.abs(np.linalg.eigvals(A)).min():.4g} rad/s)")
    if k == A.shape[0]:
        return A.copy(), B.copy(), C.copy()
    T11, T12, T22 = T[:k, :k], T[:k, k:], T[k:, k:]
    # [[I, X], [0, I]] block-diagonalizes T when T11 X − X T22 = −T12
    X = scipy.linalg.solve_sylvester(T11, -T22, -T12)
    ZB, CZ = Z.T @ (B / scale[:, None]), (C * scale[None, :]) @ Z
    return T11, ZB[:k] - X @ ZB[k:], CZ[:, :k]


def cut_error(full, cut, omegas_rad_s):
    """The largest relative error of the cut model's frequency response, per output, at the
    given frequencies: max over ω and inputs of |G_cut − G| / max |G| (each output its own
    scale).

    Parameters
    ----------
    full, cut : tuple of ndarray
        (A, B, C) of the full and the cut state space.
    omegas_rad_s : sequence of float
        The frequencies (rad/s).

    Returns
    -------
    float
    """
    out = 0.0
    for w in omegas_rad_s:
        G, Gc = (C @ np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B) for A, B, C in (full, cut))
        scale = np.abs(G).max(axis=1)
        out = max(out, float((np.abs(Gc - G).max(axis=1) / np.where(scale > 0, scale, 1.0)).max()))
    return out
