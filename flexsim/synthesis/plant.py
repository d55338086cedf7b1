"""The standard partition of a generalized plant, and the conditioning applied before an LMI solve.

A generalized plant ``P`` is a ``control.StateSpace`` with inputs ``[w; u]`` and outputs
``[z; y]`` (``[z∞; z2; y]`` for mixed problems, as MATLAB's h2hinfsyn orders them); ``ncon`` is
the number of control inputs u (last inputs), ``nmeas`` the number of measurements y (last
outputs).

Conditioning never changes the problem: a diagonal state similarity (balancing) and a time
scaling s → αs leave every H∞ norm unchanged and scale H2 norms by a known factor, and are
undone on the controller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from flexsim.errors import SynthesisError

__all__ = ["Partition", "partition", "condition"]


@dataclass(frozen=True)
class Partition:
    """Matrices of ẋ = A x + B1 w + B2 u, z = C1 x + D11 w + D12 u, y = C2 x + D21 w + D22 u."""

    A: np.ndarray
    B1: np.ndarray
    B2: np.ndarray
    C1: np.ndarray
    C2: np.ndarray
    D11: np.ndarray
    D12: np.ndarray
    D21: np.ndarray
    D22: np.ndarray

    @property
    def nx(self):
        return self.A.shape[0]

    def rows(self, sl):
        """The same plant keeping only performance outputs ``sl`` of z."""
        return Partition(self.A, self.B1, self.B2, self.C1[sl], self.C2, self.D11[sl], self.D12[sl],
                         self.D21, self.D22)


def partition(P, nmeas, ncon) -> Partition:
    """Split ``P`` into the standard partition, checking the sizes.

    Raises
    ------
    SynthesisError
        If ``nmeas``/``ncon`` do not fit P, or P is discrete-time.
    """
    if not P.isctime():
        raise SynthesisError("the generalized plant must be continuous-time (dt = 0)")
    nu, ny = int(ncon), int(nmeas)
    if not (0 < nu < P.ninputs and 0 < ny < P.noutputs):
        raise SynthesisError(f"ncon = {ncon}, nmeas = {nmeas} do not fit a plant with {P.ninputs} inputs and "
                             f"{P.noutputs} outputs: need 0 < ncon < inputs and 0 < nmeas < outputs")
    A, B, C, D = (np.asarray(M, dtype=float) for M in (P.A, P.B, P.C, P.D))
    nw, nz = B.shape[1] - nu, C.shape[0] - ny
    return Partition(A, B[:, :nw], B[:, nw:], C[:nz], C[nz:], D[:nz, :nw], D[:nz, nw:], D[nz:, :nw], D[nz:, nw:])


@dataclass(frozen=True)
class Conditioning:
    """x = T x̃ and s = α s̃ applied to the plant; see :func:`condition`."""

    T: np.ndarray          # diagonal state scaling, as a vector
    alpha: float           # time scaling

    def controller_back(self, Ak, Bk, Ck, Dk):
        """Controller of the original plant from the one designed for the conditioned plant.

        Only time scaling affects it: the controller's state coordinates are free.
        """
        a = self.alpha
        return a * Ak, np.sqrt(a) * Bk, np.sqrt(a) * Ck, Dk


def condition(p: Partition, time_scaling=True):
    """Balance the state (diagonal similarity) and scale time so the plant's poles sit near 1.

    Returns
    -------
    Partition, Conditioning
        The conditioned plant (Ã = T⁻¹AT/α, B̃ = T⁻¹B/√α, C̃ = CT/√α) and what was applied.
        H∞ norms are unchanged; H2 norms of the conditioned plant are ‖·‖₂/√α.
    """
    n = p.nx
    B = np.hstack([p.B1, p.B2])
    C = np.vstack([p.C1, p.C2])
    k = n + max(B.shape[1], C.shape[0])
    big = np.zeros((k, k))
    big[:n, :n] = p.A
    big[:n, n:n + B.shape[1]] = B
    big[n:n + C.shape[0], :n] = C
    _, (scale, _) = scipy.linalg.matrix_balance(big, permute=False, separate=True)
    t = scale[:n]
    alpha = 1.0
    if time_scaling:
        mags = np.abs(np.linalg.eigvals(p.A))
        mags = mags[mags > 1e-9 * max(mags.max(), 1.0)]
        if mags.size:
            alpha = float(np.sqrt(mags.min() * mags.max()))
    s = np.sqrt(alpha)
    out = Partition(
        A=(p.A * t[None, :] / t[:, None]) / alpha,
        B1=p.B1 / t[:, None] / s, B2=p.B2 / t[:, None] / s,
        C1=p.C1 * t[None, :] / s, C2=p.C2 * t[None, :] / s,
        D11=p.D11, D12=p.D12, D21=p.D21, D22=p.D22)
    return out, Conditioning(t, alpha)
