"""Controller structures for :func:`flexsim.synthesis.hinfstruct`: parameters → controller matrices.

A structure maps a real parameter vector ``x`` to the state-space matrices (A, B, C, D) of a
controller u = K y (continuous time unless ``discrete``; a continuous structure tuned on
discrete plants is discretized by Tustin at the plants' sample time). Every structure says how
many parameters it has, where a search may start, and the bounds the parameters must respect.

- :class:`FullOrder` — every entry of A, B, C, D free (``hinfstruct(plants, 4, …)`` means this).
- :class:`Pid` — a PID with a first-order derivative filter per channel (diagonal: y_i → u_i).
- :class:`UserStructure` — any function of the parameters the user writes.

The arm's collocated multi-term structure is :class:`flexsim.design.collocated.CollocatedStructure`.
"""

from __future__ import annotations

import abc

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from flexsim.errors import SynthesisError
from flexsim.tustin import tustin

__all__ = ["Structure", "FullOrder", "Pid", "UserStructure", "as_structure", "tustin"]


class Structure(abc.ABC):
    """Base of the controller structures (subclass it, or use :class:`UserStructure`).

    Attributes
    ----------
    nmeas, ncon : int
        Measurements the controller reads and controls it sets.
    nparams : int
    discrete : bool
        True: ``matrices`` gives a discrete controller (its sample time is the plants').
    name : str
    """

    nmeas: int
    ncon: int
    nparams: int
    discrete: bool = False
    name: str = "structure"

    @abc.abstractmethod
    def matrices(self, x):
        """(A, B, C, D) of the controller at parameters ``x``."""

    @abc.abstractmethod
    def initial(self, rng=None):
        """A starting point; with ``rng`` a random one near it (for multi-start)."""

    def bounds(self):
        """(lower, upper) arrays (may hold ±inf)."""
        return np.full(self.nparams, -np.inf), np.full(self.nparams, np.inf)

    def describe(self, x):
        """A JSON-ready description of the controller at ``x`` (for records)."""
        return {"structure": self.name, "parameters": [float(v) for v in x]}

    def from_controller(self, K):
        """Parameters reproducing controller ``K`` exactly, or None if the structure cannot."""
        return None


@dataclass
class FullOrder(Structure):
    """Every entry of (A, B, C, D) of an ``order``-state controller is a parameter."""

    order: int
    nmeas: int
    ncon: int
    discrete: bool = False
    scale: float = 1.0

    def __post_init__(self):
        if not (isinstance(self.order, (int, np.integer)) and self.order >= 0):
            raise SynthesisError(f"structure order {self.order!r}: must be an integer >= 0")
        n, ny, nu = self.order, self.nmeas, self.ncon
        self.nparams = n * n + n * ny + nu * n + nu * ny
        self.name = f"full order {n}"

    def matrices(self, x):
        n, ny, nu = self.order, self.nmeas, self.ncon
        x = np.asarray(x, float)
        i = 0
        A = x[i:i + n * n].reshape(n, n); i += n * n
        B = x[i:i + n * ny].reshape(n, ny); i += n * ny
        C = x[i:i + nu * n].reshape(nu, n); i += nu * n
        D = x[i:].reshape(nu, ny)
        return A, B, C, D

    def pack(self, A, B, C, D):
        return np.concatenate([np.ravel(np.asarray(M, float)) for M in (A, B, C, D)])

    def initial(self, rng=None):
        n = self.order
        A = (0.0 if self.discrete else -1.0) * self.scale * np.eye(n)
        B = np.zeros((n, self.nmeas))
        C = np.zeros((self.ncon, n))
        D = np.zeros((self.ncon, self.nmeas))
        x = self.pack(A, B, C, D)
        # B = C = 0 is a saddle of every closed-loop norm (the gradient in B vanishes with C and
        # vice versa): even the first start is perturbed, by a fixed seed.
        rng = rng if rng is not None else np.random.default_rng(12345)
        return x + rng.normal(scale=0.3 * self.scale, size=x.size)

    def from_controller(self, K):
        if K.nstates != self.order or K.ninputs != self.nmeas or K.noutputs != self.ncon:
            return None
        return self.pack(K.A, K.B, K.C, K.D)


@dataclass
class Pid(Structure):
    """u_i = (kp + ki/s + kd s/(tf s + 1)) y_i for each channel (needs nmeas == ncon).

    Parameters per channel: kp, ki, kd and log(tf) (tf > 0 keeps the derivative proper).
    ``integral=False`` drops ki (a filtered PD).
    """

    nmeas: int
    ncon: int
    integral: bool = True
    tf_s: float = 0.01

    def __post_init__(self):
        if self.nmeas != self.ncon:
            raise SynthesisError(f"PID structure: {self.nmeas} measurements and {self.ncon} controls; a diagonal "
                                 f"PID needs as many of each (pair the channels in the plant first)")
        self.per = 4 if self.integral else 3
        self.nparams = self.per * self.ncon
        self.name = "PID" if self.integral else "PD"

    def _split(self, x):
        x = np.asarray(x, float).reshape(self.ncon, self.per)
        kp, kd, tf = x[:, 0], x[:, -2], np.exp(x[:, -1])
        ki = x[:, 1] if self.integral else np.zeros(self.ncon)
        return kp, ki, kd, tf

    def matrices(self, x):
        kp, ki, kd, tf = self._split(x)
        m = self.ncon
        ns = 2 if self.integral else 1
        A = np.zeros((ns * m, ns * m))
        B = np.zeros((ns * m, m))
        C = np.zeros((m, ns * m))
        D = np.diag(kp + kd / tf)
        for i in range(m):
            # kd s/(tf s + 1) = kd/tf − (kd/tf²)/(s + 1/tf)
            j = ns * i
            A[j, j] = -1.0 / tf[i]
            B[j, i] = 1.0
            C[i, j] = -kd[i] / tf[i] ** 2
            if self.integral:
                B[j + 1, i] = 1.0
                C[i, j + 1] = ki[i]
        return A, B, C, D

    def initial(self, rng=None):
        row = [0.0, 0.0, 0.0, math.log(self.tf_s)] if self.integral else [0.0, 0.0, math.log(self.tf_s)]
        x = np.tile(row, self.ncon).astype(float)
        # ki = 0 leaves the integrator's pole at s = 0 decoupled (no gradient moves it): every
        # start, the first included, is perturbed (a fixed seed for the first).
        rng = rng if rng is not None else np.random.default_rng(12345)
        return x + rng.normal(scale=0.3, size=x.size)

    def bounds(self):
        lo = np.full(self.nparams, -np.inf)
        hi = np.full(self.nparams, np.inf)
        lo[self.per - 1::self.per] = math.log(1e-6)
        hi[self.per - 1::self.per] = math.log(1e3)
        return lo, hi

    def describe(self, x):
        kp, ki, kd, tf = self._split(x)
        return {"structure": self.name, "kp": kp.tolist(), "ki": ki.tolist(), "kd": kd.tolist(), "tf_s": tf.tolist()}


@dataclass
class UserStructure(Structure):
    """A structure from a function ``fn(x) -> (A, B, C, D)``.

    Parameters
    ----------
    fn : callable
    x0 : array_like
        The starting point (random starts perturb it by ``spread`` times its scale).
    nmeas, ncon : int
    lower, upper : array_like, optional
        Bounds on the parameters.
    discrete : bool
    """

    fn: Callable
    x0: np.ndarray
    nmeas: int
    ncon: int
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    discrete: bool = False
    name: str = "user"
    spread: float = 0.2
    nparams: int = field(init=False)

    def __post_init__(self):
        self.x0 = np.asarray(self.x0, float).ravel()
        self.nparams = self.x0.size

    def matrices(self, x):
        return tuple(np.atleast_2d(np.asarray(M, float)) for M in self.fn(np.asarray(x, float)))

    def initial(self, rng=None):
        x = self.x0.copy()
        if rng is not None:
            x = x + rng.normal(scale=self.spread * np.maximum(np.abs(x), 1e-3))
        lo, hi = self.bounds()
        return np.clip(x, lo, hi)

    def bounds(self):
        lo = np.full(self.nparams, -np.inf) if self.lower is None else np.asarray(self.lower, float)
        hi = np.full(self.nparams, np.inf) if self.upper is None else np.asarray(self.upper, float)
        return lo, hi


def as_structure(structure, nmeas, ncon, discrete=False) -> Structure:
    """An integer means a full-order structure of that order; a Structure passes through."""
    if isinstance(structure, (int, np.integer)) and not isinstance(structure, bool):
        return FullOrder(int(structure), nmeas, ncon, discrete=discrete)
    if isinstance(structure, Structure):
        if structure.nmeas != nmeas or structure.ncon != ncon:
            raise SynthesisError(f"structure {structure.name!r} reads {structure.nmeas} measurements and sets "
                                 f"{structure.ncon} controls; the plants have nmeas = {nmeas}, ncon = {ncon}")
        return structure
    raise SynthesisError(f"structure {structure!r}: pass an integer order or a flexsim.synthesis Structure "
                         f"(FullOrder, Pid, UserStructure, flexsim.design.collocated.CollocatedStructure)")
