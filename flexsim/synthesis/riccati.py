"""H∞-optimal full-order controller by γ-iteration on the two Riccati equations (SLICOT's sb10fd,
Glover–Doyle), each candidate verified on its own closed loop.

For a regular continuous plant (D12 full column rank, D21 full row rank, no imaginary-axis zeros
of P12 and P21) the suboptimal controller at a given γ is an explicit formula; whether γ is
achievable is whether the formula succeeds. Bisecting on γ reaches the optimum in a few dozen
solves — seconds on 40 states, where the LMI (cvxpy, Clarabel) takes minutes. Nothing of SLICOT's
is trusted: a γ counts as reached only when the controller it returns makes the closed loop
(assembled here) stable with a norm below γ by the Hamiltonian test of the bounded-real lemma
(an exact test at one level, where a norm routine's peak search can err: ``ab13dd`` reports
COMPleib's DIS5 loop 8e-5 above its largest singular value); the result is the best verified
controller, and its γ the level it verified at. Near the optimum the
formula grows ill-conditioned and a candidate can fail the check though γ is achievable: the
bisection then takes it as not reached, which only stops it a little above the optimum.
"""

from __future__ import annotations

import math
import time

import control
import numpy as np
import scipy.linalg

from flexsim.errors import SynthesisError
from flexsim.synthesis._structured_plant import _Plant

__all__ = ["hinfsyn_riccati", "RiccatiResult", "norm_below"]


class RiccatiResult:
    """A verified H∞ controller from :func:`hinfsyn_riccati`.

    Attributes
    ----------
    controller : control.StateSpace
        u = K y.
    gamma : float
        A certified bound on the closed loop's H∞ norm (w → z): the loop, assembled here, is
        stable and its norm is below γ by the Hamiltonian test (:func:`norm_below`).
    gamma_lower : float
        The largest γ not reached: the formula reported no solution there, or its controller
        failed the check. Above the optimum the formula's controller always verifies in exact
        arithmetic, so this is a lower bound on the optimum up to the formula's conditioning,
        and the optimum lies in [gamma_lower, gamma] (0 if every γ tried was reached).
    solves : int
        γ values tried.
    time_s : float
    """

    def __init__(self, controller, gamma, gamma_lower, solves, time_s):
        self.controller, self.gamma, self.gamma_lower = controller, gamma, gamma_lower
        self.solves, self.time_s = solves, time_s

    def __repr__(self):
        return (f"RiccatiResult(gamma={self.gamma:.6g}, gamma_lower={self.gamma_lower:.6g}, solves={self.solves}, "
                f"time_s={self.time_s:.3g})")


def norm_below(A, B, C, D, g):
    """Whether the stable system (A, B, C, D) has H∞ norm below g: σ̄(D) < g and the Hamiltonian
    of the bounded-real lemma has no eigenvalue on the imaginary axis (Boyd–Balakrishnan,
    Bruinsma–Steinbuch). An exact test of one level, where a norm routine's peak search can
    miss (SLICOT's ab13dd reports COMPleib's DIS5 loop 8e-5 above its σ̄ at the peak).

    Parameters
    ----------
    A, B, C, D : ndarray
        A stable continuous state space.
    g : float
        The level.

    Returns
    -------
    bool
        True if the H∞ norm is below g.
    """
    if np.linalg.norm(D, 2) >= g:
        return False
    R = g * g * np.eye(D.shape[1]) - D.T @ D
    Ri = np.linalg.inv(R)
    Ah = A + B @ Ri @ D.T @ C
    H = np.block([[Ah, B @ Ri @ B.T], [-C.T @ (np.eye(D.shape[0]) + D @ Ri @ D.T) @ C, -Ah.T]])
    ev = np.linalg.eigvals(H)
    scale = max(1.0, float(np.abs(ev).max()))
    return bool(np.all(np.abs(ev.real) > 1e-9 * scale))


def hinfsyn_riccati(P, nmeas, ncon, *, rtol=1e-5, max_solves=200) -> RiccatiResult:
    """H∞-optimal full-order controller of a regular continuous plant by γ-iteration (module
    notes), python-control's ``hinfsyn`` signature.

    Parameters
    ----------
    P : control.StateSpace
        Continuous generalized plant, inputs [w; u], outputs [z; y], D22 = 0.
    nmeas, ncon : int
        Measurements (the last outputs) and controls (the last inputs).
    rtol : float
        The bisection ends when the verified γ is within this relative distance of the largest γ
        found not reachable.
    max_solves : int
        At most this many γ values are tried.

    Returns
    -------
    RiccatiResult

    Raises
    ------
    SynthesisError
        If the plant is discrete or has D22 ≠ 0, or no γ up to 1e12 gives a controller that
        verifies (an irregular plant: use :func:`~flexsim.synthesis.hinfsyn_lmi`).

    Examples
    --------
    >>> import control
    >>> from flexsim.synthesis.riccati import hinfsyn_riccati
    >>> # 1/(s + 1) with a weighted error and control: z = (y, 0.1 u), y = P(w + u) + 0.1 n
    >>> P = control.ss([[-1.0]], [[1.0, 0.0, 1.0]], [[1.0], [0.0], [1.0]],
    ...                [[0.0, 0.0, 0.0], [0.0, 0.0, 0.1], [0.0, 0.1, 0.0]])
    >>> r = hinfsyn_riccati(P, 1, 1)
    >>> 0 < r.gamma_lower <= r.gamma <= r.gamma_lower * (1 + 1e-4)
    True
    """
    from slycot import sb10fd

    t0 = time.perf_counter()
    if not P.isctime():
        raise SynthesisError("hinfsyn_riccati: the plant is discrete; give a continuous plant (or use hinfsyn_lmi)")
    A, B, C, D = (np.asarray(M, float) for M in (P.A, P.B, P.C, P.D))
    # a power-of-2 diagonal state scaling (the same transfer function, exactly): SLICOT's formula
    # and its norm are both better conditioned there (DIS5: ab13dd on the unscaled loop is 8e-5 high)
    _, (scale, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    A, B, C = A / scale[:, None] * scale[None, :], B / scale[:, None], C * scale[None, :]
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    plant = _Plant(control.ss(A, B, C, D), nmeas, ncon, p - nmeas, 0, 2)     # its closed-loop assembly
    if np.any(D[p - nmeas:, m - ncon:]):
        raise SynthesisError("hinfsyn_riccati: D22 ≠ 0; the γ-iteration here assumes D22 = 0")
    solves = 0

    def attempt(g):
        """(controller, g) where the formula's controller at g makes a stable loop of norm < g
        (the Hamiltonian test at g), else (None, inf)."""
        nonlocal solves
        solves += 1
        try:
            K = sb10fd(n, m, p, ncon, nmeas, g, A, B, C, D)[:4]
        except Exception:                          # noqa: BLE001 - slycot signals "γ too small" by raising
            return None, math.inf
        K = tuple(np.atleast_2d(np.asarray(M, float)) for M in K)
        if not all(np.all(np.isfinite(M)) for M in K):
            return None, math.inf
        try:
            cl = plant.loop(K)
            if np.linalg.eigvals(cl[0]).real.max() >= 0 or not norm_below(*cl, g * (1 + 1e-7)):
                return None, math.inf
        except (ValueError, np.linalg.LinAlgError, ArithmeticError):
            return None, math.inf
        return K, g * (1 + 1e-7)

    # an achievable γ: from the plant's own scale up, by factors of 10
    lo, best, g = 0.0, None, 1.0
    while best is None and g <= 1e12 and solves < max_solves:
        K, norm = attempt(g)
        if K is not None:
            best = (K, norm)
        else:
            lo, g = g, g * 10.0
    if best is None:
        raise SynthesisError(f"hinfsyn_riccati: no γ up to {g / 10:g} gives a controller that verifies in "
                             f"{solves} solves (an irregular plant? use hinfsyn_lmi)")
    if lo == 0.0:                                   # γ = 1 reached already: look below it too
        g = 0.1
        while solves < max_solves:
            K, norm = attempt(g)
            if K is None:
                lo = g
                break
            best = (K, norm) if norm < best[1] else best
            if g < 1e-12:
                break
            g /= 10.0
    hi = best[1]
    while hi > lo * (1 + rtol) and solves < max_solves:
        g = math.sqrt(lo * hi) if lo > 0 else hi / 2
        K, norm = attempt(g)
        if K is not None:
            if norm < best[1]:
                best = (K, norm)
            hi = min(hi, norm)
        else:
            lo = g
    Ak, Bk, Ck, Dk = best[0]
    ctrl = control.ss(Ak, Bk, Ck, Dk, inputs=P.output_labels[p - nmeas:], outputs=P.input_labels[m - ncon:],
                      name="hinf_riccati")
    return RiccatiResult(ctrl, best[1], lo, solves, time.perf_counter() - t0)
