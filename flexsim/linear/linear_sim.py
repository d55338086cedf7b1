"""Exact sampled-data simulation of linear state-space models (zero-order hold on the inputs).

The FEM arm is stiff (ω_max ≈ 1.2e5 rad/s at 10 elements per link): an ODE solver would crawl,
while the matrix exponential of [[A, B], [0, 0]]·dt gives the exact ZOH discretization once.
"""

from __future__ import annotations

import numpy as np

__all__ = ["zoh_discretize", "delay_chain", "simulate_zoh"]


def zoh_discretize(A, B, dt_s):
    """Φ = e^{A dt}, Γ = ∫₀^dt e^{A s} ds B."""
    n, m = B.shape
    E = np.zeros((n + m, n + m))
    E[:n, :n] = A
    E[:n, n:] = B
    import scipy.linalg      # here, not at import: a run's parent process never needs it

    F = scipy.linalg.expm(E * dt_s)
    return F[:n, :n], F[:n, n:]


def delay_chain(Phi, Gam, delay_samples):
    """The sampled plant (Φ, Γ) with ``delay_samples`` of computation delay: d held inputs after the
    plant state, the new input entering the chain and the oldest applied; (Φ, Γ) for d = 0."""
    d, (n, nu) = delay_samples, Gam.shape
    if not d:
        return Phi, Gam
    N = n + d * nu
    A = np.zeros((N, N))
    A[:n, :n], A[:n, N - nu:] = Phi, Gam
    for i in range(1, d):
        A[n + i * nu:n + (i + 1) * nu, n + (i - 1) * nu:n + i * nu] = np.eye(nu)
    B = np.zeros((N, nu))
    B[n:n + nu] = np.eye(nu)
    return A, B


def simulate_zoh(sys, u, dt_s, x0=None):
    """States and outputs of ``sys`` (continuous) under inputs held over each sample.

    Parameters
    ----------
    sys : control.StateSpace
    u : array_like, shape (K, ninputs)
        Input over [t_k, t_k+1).
    dt_s : float
    x0 : array_like, optional

    Returns
    -------
    x : ndarray (K, nstates)
        State at t_k = k·dt (x[0] = x0).
    y : ndarray (K, noutputs)
        Output at t_k (C x_k + D u_k).
    """
    A, B, C, D = (np.asarray(M, float) for M in (sys.A, sys.B, sys.C, sys.D))
    Phi, Gam = zoh_discretize(A, B, dt_s)
    u = np.asarray(u, float)
    x = np.empty((len(u), A.shape[0]))
    x[0] = 0.0 if x0 is None else x0
    for k in range(len(u) - 1):
        x[k + 1] = Phi @ x[k] + Gam @ u[k]
    return x, x @ C.T + u @ D.T
