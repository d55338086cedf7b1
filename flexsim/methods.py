"""The registry of controller methods: what each is, where its synthesis lives, which arm its
controllers run on, and which options it takes — and :func:`synthesize`, the one way to make a
controller by any of them.

Every method's entry has one signature, ``f(spec, *, rate_hz, name, progress=None, **options)``
returning an :class:`~flexsim.arm_synthesis.ArmController` (the controller and its record), the
options being those its registration lists. A new method is one module with such a function
plus one :func:`register` call; ``flexsim synth --method`` and :func:`synthesize` offer it, check
the options given against it, and controller files it made run on the arm it names. Entry points
are ``"module:function"`` strings, imported only when a controller is synthesized (``flexsim
--help`` loads none of them; the built-in ones live in :mod:`flexsim.method_entries`, above the
synthesis modules they call, and each imports its stack inside the function for that reason).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from .errors import SpecError

__all__ = ["ControllerMethod", "METHODS", "register", "get_method", "synthesize"]


@dataclass(frozen=True)
class ControllerMethod:
    """One way to make an arm controller.

    Attributes
    ----------
    name : str
        What ``--method`` and a controller record's ``method`` say.
    summary : str
        One line for ``--help``.
    entry : str
        ``"module:function"`` of the synthesis function (imported lazily).
    runs_on : {"own", "damped"}
        ``"own"``: the arm spec the controller's record names (it was made for that arm);
        ``"damped"``: the paper's damped preset (the LMI designs are made on the undamped paper
        arm with design damping, and run where the damping is real).
    options : tuple of str
        The keyword options its entry takes beyond the spec, ``rate_hz``, ``name`` and
        ``progress`` (``flexsim synth`` flags of the same names, dashes for underscores).
    """

    name: str
    summary: str
    entry: str
    runs_on: str = "own"
    options: tuple = ()

    def __post_init__(self):
        if self.runs_on not in ("own", "damped"):
            raise SpecError(f"method {self.name}: runs_on = {self.runs_on!r}: 'own' or 'damped'")
        if ":" not in self.entry:
            raise SpecError(f"method {self.name}: entry = {self.entry!r}: 'module:function'")

    def load(self):
        """The synthesis function, ``f(spec, *, rate_hz, name, progress=None, **options)``."""
        module, _, func = self.entry.partition(":")
        return getattr(importlib.import_module(module), func)


METHODS: dict = {}


def register(method: ControllerMethod) -> ControllerMethod:
    """Add ``method`` to the registry (a name registered twice is an error)."""
    if method.name in METHODS:
        raise SpecError(f"controller method {method.name!r} is registered twice")
    METHODS[method.name] = method
    return method


def get_method(name) -> ControllerMethod:
    try:
        return METHODS[name]
    except KeyError:
        raise SpecError(f"controller method {name!r}: unknown; registered: {', '.join(METHODS)}") from None


def synthesize(spec, method, *, rate_hz=1000.0, name=None, progress=None, **options):
    """A controller for ``spec`` by a registered method, verified on the spec's own full-order FEM.

    Parameters
    ----------
    spec : ArmSpec
        The arm (:func:`flexsim.load_arm_spec`).
    method : str
        A registered method: ``h2``, ``hinf``, ``mixed``, ``pd``, ``tuned``, ``robust``, ``lqg``
        or one added with :func:`register`.
    rate_hz : float
        The sample rate the controller is verified (and, where the method designs sampled, made) at.
    name : str, optional
        The controller's name in its record (default: the method's).
    progress : callable, optional
        Called with one line of text as the synthesis goes (the long methods report rounds).
    **options : keyword arguments
        The method's own options (its registration's ``options``; others are refused by name).

    Returns
    -------
    ArmController
        ``.controller`` (a continuous python-control StateSpace) and ``.record`` (what it is,
        how it was made, its verification); :func:`flexsim.save_controller` writes both.

    Examples
    --------
    >>> import flexsim as fx
    >>> spec = fx.load_arm_spec(fx.MOTORS_ARM_SPEC_PATH)
    >>> pd = fx.synthesize(spec, "pd", kp=(1.0, 1.0), kd=(0.05, 0.02))
    >>> pd.record["verification"]["sampled"]["stable"]
    True
    """
    entry = get_method(method)
    unknown = sorted(set(options) - set(entry.options))
    if unknown:
        takes = ", ".join(entry.options) or "none"
        raise SpecError(f"method {method!r}: option {unknown[0]!r} is not one it takes (its options: {takes})")
    given = {k: v for k, v in options.items() if v is not None}
    return entry.load()(spec, rate_hz=rate_hz, name=name or method, progress=progress, **given)


_LMI = ("n", "order", "design")
register(ControllerMethod("h2", "H2 by LMI on the paper's weighted plant", "flexsim.method_entries:h2", "damped", _LMI))
register(ControllerMethod("hinf", "H∞ mixed sensitivity by LMI (the paper's Eq. 19)", "flexsim.method_entries:hinf",
                          "damped", _LMI))
register(ControllerMethod("mixed", "mixed H2/H∞ by LMI, the paper's trade-off n", "flexsim.method_entries:mixed",
                          "damped", _LMI))
register(ControllerMethod("pd", "collocated PD baseline (kd tuned for first-mode damping)", "flexsim.method_entries:pd",
                          "own", ("kp", "kd", "derivative_pole")))
register(ControllerMethod("tuned", "collocated multi-term controller tuned on pole targets over θ2 × payload × E",
                          "flexsim.method_entries:tuned", "own"))
register(ControllerMethod("robust", "structured H∞ over the model set, sampled, with the computation delay",
                          "flexsim.method_entries:robust", "own",
                          ("reads", "terms", "delay_samples", "spread", "nominal_decay", "start")))
register(ControllerMethod("lqg", "LQR on a Kalman filter, discrete at the run's rate (the field's yardstick)",
                          "flexsim.method_entries:lqg", "own", ("reads", "delay_samples")))
