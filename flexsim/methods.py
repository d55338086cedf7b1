"""The registry of controller methods: what each is, where its synthesis lives, which arm its
controllers run on, and which options it takes.

A new method is one module with its synthesis function plus one :func:`register` call here;
``flexsim synth --method`` offers it, checks the options given against it, and controller files
it made run on the arm it names. Entry points are ``"module:function"`` strings, imported only
when a controller is synthesized (``flexsim --help`` loads none of them).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from .errors import SpecError

__all__ = ["ControllerMethod", "METHODS", "register", "get_method"]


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
        ``flexsim synth`` options (argparse destinations) the method takes beyond ``--out``,
        ``--json``, ``--rate`` and ``--config``.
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
        """The synthesis function."""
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


_LMI = ("n", "order", "design")
register(ControllerMethod("h2", "H2 by LMI on the paper's weighted plant", "flexsim.arm_synthesis:synthesize",
                          "damped", _LMI))
register(ControllerMethod("hinf", "H∞ mixed sensitivity by LMI (the paper's Eq. 19)", "flexsim.arm_synthesis:synthesize",
                          "damped", _LMI))
register(ControllerMethod("mixed", "mixed H2/H∞ by LMI, the paper's trade-off n", "flexsim.arm_synthesis:synthesize",
                          "damped", _LMI))
register(ControllerMethod("pd", "collocated PD baseline (kd tuned for first-mode damping)",
                          "flexsim.arm_synthesis:synthesize_collocated", "own", ("kp", "kd", "derivative_pole")))
register(ControllerMethod("tuned", "collocated multi-term controller tuned on pole targets over θ2 × payload × E",
                          "flexsim.arm_synthesis:synthesize_collocated", "own"))
register(ControllerMethod("robust", "structured H∞ over the model set, sampled, with the computation delay",
                          "flexsim.robust_design:synthesize_robust", "own",
                          ("reads", "terms", "delay_samples", "spread", "nominal_decay", "start")))
register(ControllerMethod("lqg", "LQR on a Kalman filter, discrete at the run's rate (the field's yardstick)",
                          "flexsim.lqg:synthesize_lqg", "own", ("reads", "delay_samples")))
