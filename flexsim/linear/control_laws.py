"""Controllers as objects: a :class:`ControlLaw` makes one update per sample, from named
measurements to the two joint torques.

The closed-loop engine (:mod:`flexsim.sim.lockstep`), ``flexsim run`` / ``evaluate`` and the Gymnasium
environment (:mod:`flexsim.envs`) all drive a controller through this protocol:

- ``reset(sample_period_s)`` once before a run (discretize, zero the state);
- ``update(measured)`` once per sample, ``measured`` a dict of :data:`MEASUREMENTS`, returning the
  torques (N·m, shoulder and elbow) computed at that sample;
- ``signals()`` after the run: any internal signals worth recording (name → (unit, array per
  sample)), e.g. a scheduled controller's scheduling variable.

Implementations: :class:`LinearLaw` (a state space, continuous — discretized at the run's rate,
Tustin by default — or discrete at its own rate: flexsim's ``.npz`` controllers take this path,
and the engine batches it over the arms of a lock-step group with one ``einsum``),
:class:`CallableLaw` (any ``f(t_s, measured) -> torques``) and :class:`GainScheduledLaw` (LTI
controllers on a grid of a measured scheduling signal, outputs blended, every state running).
Subclass :class:`ControlLaw` for a law with state of its own (an observer, a nonlinear law): the
engine gives every run its own copy (``copy.deepcopy``) and resets it.
"""

from __future__ import annotations

import copy
import hashlib
import inspect
from abc import ABC, abstractmethod

import numpy as np

from flexsim.errors import SpecError

__all__ = ["MEASUREMENTS", "ControlLaw", "BatchedControlLaw", "LinearLaw", "CallableLaw", "GainScheduledLaw", "as_law",
           "fresh_law"]

#: What a law's ``update`` receives at every sample: name → unit and meaning.
MEASUREMENTS = {
    "t_s": "s: the sample's time",
    "theta_rad": "rad (shoulder, elbow): the joint angles as the encoders read them (with their noise)",
    "reference_rad": "rad (shoulder, elbow): the reference at this sample",
    "error_rad": "rad (shoulder, elbow): reference − measured angles, what flexsim's linear controllers read",
    "v_tip_m": "m: link 2's tip deflection as its strain sensor reads it (one physics substep old)",
    "strain": "1 (link 1, link 2): the root strain gauges as they read (an arm with rig sensors only)",
    "accel_m_s2": "m/s² (link 1, link 2): the tip accelerometers as they read (an arm that has them only)",
}


class ControlLaw(ABC):
    """One sampled controller: ``reset`` before a run, ``update`` once per sample.

    Attributes
    ----------
    name : str
        What names it in rows, reports and recordings.
    reads_v_tip : bool
        Whether it reads ``v_tip_m`` (the engine's measurement is there either way).
    rate_hz : float or None
        The only rate it runs at (a discrete design), or None for any.
    """

    name = "controller"
    reads_v_tip = False
    rate_hz = None

    @property
    def channels(self) -> tuple:
        """What it reads after the errors, by :data:`flexsim.linear.linear_loop.CHANNELS` name."""
        return ("v_tip",) if self.reads_v_tip else ()

    @abstractmethod
    def reset(self, sample_period_s):
        """Prepare a run sampled every ``sample_period_s`` seconds: zero the state."""

    @abstractmethod
    def update(self, measured) -> np.ndarray:
        """The torques (N·m, shoulder and elbow) at this sample from ``measured``
        (:data:`MEASUREMENTS`)."""

    def signals(self) -> dict:
        """Internal signals of the last run worth recording: name → (unit, array per sample)."""
        return {}

    @property
    def record(self) -> dict:
        """What travels into rows and reports."""
        return {"name": self.name, "method": "law", "law": type(self).__name__, "reads_v_tip": bool(self.reads_v_tip),
                **({"rate_hz": float(self.rate_hz)} if self.rate_hz else {})}

    def digest(self) -> str:
        """A fingerprint of what the law computes (its class's source and its record): a resumed
        evaluation reuses rows of an unchanged law only."""
        try:
            source = inspect.getsource(type(self))
        except (OSError, TypeError):
            source = type(self).__qualname__
        return hashlib.sha256((source + repr(sorted(self.record.items()))).encode()).hexdigest()[:16]


class BatchedControlLaw(ControlLaw):
    """A law that serves many arms at once: the lock-step engine gives all the arms of a batch that
    run the same law object *one* copy, reset with their number, and calls :meth:`update_batch`
    once per sample with every measurement stacked (leading axis: the arms) — one vectorized call
    (a neural network's forward pass, say) instead of one per arm. Alone, an arm runs it as a batch
    of one. Rows must not mix: row i of the torques may depend only on row i of the measurements
    and of the law's own state, so that an arm's run does not depend on its batch (the engine's
    promise, tested).
    """

    batched = True

    @abstractmethod
    def reset_batch(self, sample_period_s, n_arms):
        """Prepare ``n_arms`` runs sampled every ``sample_period_s`` seconds."""

    @abstractmethod
    def update_batch(self, measured) -> np.ndarray:
        """Torques (n_arms, 2) from :data:`MEASUREMENTS` stacked: ``t_s`` (n,), ``theta_rad`` (n, 2), …"""

    def reset(self, sample_period_s):
        self.reset_batch(sample_period_s, 1)

    def update(self, measured):
        stacked = {k: np.asarray(v, float)[None] for k, v in measured.items()}
        return np.asarray(self.update_batch(stacked), float).reshape(-1, 2)[0]


class LinearLaw(ControlLaw):
    """A linear controller x[k+1] = Ad x + Bd y, u = Cd x + Dd y on y = (e1, e2[, v_tip]).

    Parameters
    ----------
    controller : control.StateSpace or ControllerMatrices
        Continuous (discretized at the run's rate by ``method``) or, with ``dt > 0``, discrete at
        that sample period (a run at another rate is refused).
    method : str
        ``"tustin"`` (default, computed with numpy alone) or any ``control.c2d`` method.
    name : str, optional
    """

    def __init__(self, controller, method="tustin", name=None):
        from flexsim.linear.linear_loop import controller_layout

        self.controller = controller
        self.method = method
        self._channels = controller_layout(controller)
        self.reads_v_tip = "v_tip" in self._channels
        self.name = name or getattr(controller, "name", None) or "linear"
        dt = getattr(controller, "dt", 0)
        self.discrete = dt not in (0, None, False)
        if self.discrete and (dt is True or not dt > 0):
            raise SpecError(f"controller {self.name!r}: a discrete state space needs its sample time (dt = {dt!r})")
        self.rate_hz = 1.0 / float(dt) if self.discrete else None
        self.matrices = None

    @property
    def channels(self) -> tuple:
        return self._channels

    def reset(self, sample_period_s):
        from flexsim.linear.linear_loop import discretize_controller

        if self.discrete:
            if abs(float(self.controller.dt) - sample_period_s) > 1e-9 * sample_period_s:
                raise SpecError(f"controller {self.name!r} is discrete at {self.rate_hz:g} Hz; the run samples at "
                                f"{1 / sample_period_s:g} Hz: give a continuous controller, or run at its rate")
            self.matrices = tuple(np.atleast_2d(np.asarray(M, float)) for M in
                                  (self.controller.A, self.controller.B, self.controller.C, self.controller.D))
        else:
            self.matrices = discretize_controller(self.controller, 1.0 / sample_period_s, self.method)
        Ad, Bd, Cd, Dd = self.matrices
        self._nk = Ad.shape[0]
        self._step = np.block([[Ad, Bd], [Cd, Dd]])
        self._z = np.zeros((1, self._step.shape[1]))

    def update(self, measured):
        """The engine's own arithmetic (:func:`flexsim.sim.lockstep.run_lockstep`): the same bits."""
        z, nk = self._z, self._nk
        z[0, nk:nk + 2] = measured["error_rad"]
        for i, c in enumerate(self._channels):
            z[0, nk + 2 + i] = (measured["v_tip_m"] if c == "v_tip" else
                                measured["accel_m_s2" if c.startswith("accel") else "strain"][int(c[-1]) - 1])
        out = np.einsum("kj,ij->ki", z, self._step)
        z[0, :nk] = out[0, :nk]
        return out[0, nk:].copy()

    def digest(self):
        A, B, C, D = (np.ascontiguousarray(np.atleast_2d(np.asarray(M, float))) for M in
                      (self.controller.A, self.controller.B, self.controller.C, self.controller.D))
        data = b"".join(M.tobytes() for M in (A, B, C, D)) + repr((self.method, self.rate_hz)).encode()
        return hashlib.sha256(data).hexdigest()[:16]


class CallableLaw(ControlLaw):
    """Any Python function ``f(t_s, measured) -> torques`` as a law.

    ``f`` is called once per sample of each arm, in time order for each arm. Every run gets its
    own deep copy of the law, so a callable *object* (a class with ``__call__``) may keep state;
    if it has a ``reset(sample_period_s)`` method, that is called before each run. A plain
    function is shared by the arms of a lock-step batch (they interleave): keep it stateless.

    Parameters
    ----------
    f : callable
    name : str, optional
    reads_v_tip : bool
    """

    def __init__(self, f, name=None, reads_v_tip=True):
        if not callable(f):
            raise SpecError(f"CallableLaw: {f!r} is not callable; give f(t_s, measured) -> (tau1, tau2)")
        self.f = f
        self.name = name or getattr(f, "__name__", "callable")
        self.reads_v_tip = bool(reads_v_tip)

    def reset(self, sample_period_s):
        self.sample_period_s = sample_period_s
        if callable(getattr(self.f, "reset", None)):
            self.f.reset(sample_period_s)

    def update(self, measured):
        t = measured["t_s"]
        try:
            out = self.f(t, measured)
        except Exception as exc:               # the user's code: its failure in one line, with when
            raise SpecError(f"control law {self.name!r} raised {type(exc).__name__} at t = {t:g} s: {exc}") from exc
        try:
            u = np.asarray(out, float).reshape(-1)
        except (TypeError, ValueError):
            raise SpecError(f"control law {self.name!r} returned {out!r} at t = {t:g} s: it must return (tau1, tau2) "
                            f"in N·m") from None
        if u.shape != (2,):
            raise SpecError(f"control law {self.name!r} returned {u.shape[0]} torques at t = {measured['t_s']:g} s: "
                            f"it must return (tau1, tau2) in N·m")
        return u

    def digest(self):
        code = getattr(self.f, "__code__", None)
        if code is not None:
            body = code.co_code + repr(code.co_consts).encode()
        else:                                            # a callable object: its class's source
            try:
                body = inspect.getsource(type(self.f)).encode()
            except (OSError, TypeError):
                body = type(self.f).__qualname__.encode()
        return hashlib.sha256(body + repr(sorted(self.record.items())).encode()).hexdigest()[:16]


class GainScheduledLaw(ControlLaw):
    """LTI controllers designed at points of a measured scheduling signal (θ2 by default), blended.

    Every controller runs at every sample on the same measurements, so each keeps a continuous
    state whatever the scheduling signal does; the torque is their outputs interpolated linearly
    in the signal between the two nearest design points (held at the nearest outside the grid).
    This is output blending: no state is ever switched or reset, and between design points the
    law is a convex combination of controllers that each hold their own point.

    Parameters
    ----------
    controllers : sequence of control.StateSpace or ControllerMatrices
        Continuous or discrete controllers of one input layout (e1, e2[, v_tip]).
    points : sequence of float
        The scheduling signal's value each was designed at, strictly increasing.
    signal : {"theta2", "theta1"}
        The measured joint angle (rad) that schedules them.
    name : str, optional
    """

    def __init__(self, controllers, points, signal="theta2", name=None):
        points = np.asarray(points, float)
        if len(controllers) < 2 or len(controllers) != len(points):
            raise SpecError(f"GainScheduledLaw: {len(controllers)} controllers for {len(points)} points; give two or "
                            f"more controllers and one design point for each")
        if not np.all(np.diff(points) > 0):
            raise SpecError(f"GainScheduledLaw points {points.tolist()!r}: must increase strictly")
        if signal not in ("theta1", "theta2"):
            raise SpecError(f"GainScheduledLaw signal {signal!r}: 'theta1' or 'theta2'")
        self.laws = [LinearLaw(K) for K in controllers]
        if len({law.reads_v_tip for law in self.laws}) != 1:
            raise SpecError("GainScheduledLaw: the controllers read different signals; give one input layout")
        self.points, self.signal = points, signal
        self.reads_v_tip = self.laws[0].reads_v_tip
        rates = {law.rate_hz for law in self.laws}
        self.rate_hz = rates.pop() if len(rates) == 1 else None
        self.name = name or "scheduled"
        self._schedule, self._weights = [], []

    def weights(self, value):
        """The blending weight of each controller at a scheduling value (they sum to one)."""
        p = self.points
        w = np.zeros(len(p))
        if value <= p[0]:
            w[0] = 1.0
        elif value >= p[-1]:
            w[-1] = 1.0
        else:
            i = int(np.searchsorted(p, value)) - 1
            s = (value - p[i]) / (p[i + 1] - p[i])
            w[i], w[i + 1] = 1.0 - s, s
        return w

    def reset(self, sample_period_s):
        for law in self.laws:
            law.reset(sample_period_s)
        self._schedule, self._weights = [], []

    def update(self, measured):
        value = float(measured["theta_rad"][1 if self.signal == "theta2" else 0])
        w = self.weights(value)
        u = sum(wi * law.update(measured) for wi, law in zip(w, self.laws))
        self._schedule.append(value)
        self._weights.append(w)
        return u

    def signals(self):
        out = {f"schedule/{self.signal}": ("rad", np.array(self._schedule))}
        W = np.array(self._weights).reshape(-1, len(self.points))
        for i, p in enumerate(self.points):
            out[f"schedule/weight_{i}"] = (f"1 (controller designed at {self.signal} = {p:.4g} rad)", W[:, i])
        return out

    @property
    def record(self):
        return {**super().record, "points": self.points.tolist(), "signal": self.signal}

    def digest(self):
        parts = "".join(law.digest() for law in self.laws) + repr((self.points.tolist(), self.signal))
        return hashlib.sha256(parts.encode()).hexdigest()[:16]


def as_law(obj, name=None):
    """``obj`` as a :class:`ControlLaw`: a law as it is, anything with A, B, C, D as a
    :class:`LinearLaw`, a plain callable as a :class:`CallableLaw`."""
    if isinstance(obj, ControlLaw):
        return obj
    if all(hasattr(obj, k) for k in "ABCD"):
        return LinearLaw(obj, name=name)
    if callable(obj):
        return CallableLaw(obj, name=name)
    raise SpecError(f"controller {name or obj!r}: a {type(obj).__name__}, neither a state space nor a control law; give "
                    f"a python-control StateSpace, a flexsim ControlLaw or a function f(t_s, measured) -> torques")


def fresh_law(law, sample_period_s):
    """A run's own copy of ``law``, reset for its sample period."""
    own = copy.deepcopy(law)
    own.reset(sample_period_s)
    return own
