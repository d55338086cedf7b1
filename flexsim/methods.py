"""The registry of controller methods: what each is, where its synthesis lives, which arm its
controllers run on, and which options it takes — and :func:`synthesize`, the one way to make a
controller by any of them.

Every method's entry has one signature, ``f(spec, *, rate_hz, name, progress=None, **options)``
returning an :class:`~flexsim.design.arm_synthesis.ArmController` (the controller and its record), the
options being those its registration lists. A new method is one module with such a function
plus one :func:`register` call; ``flexsim synth --method`` and :func:`synthesize` offer it, check
the options given against it, and controller files it made run on the arm it names. Entry points
are ``"module:function"`` strings, imported only when a controller is synthesized (``flexsim
--help`` loads none of them; the built-in ones live in :mod:`flexsim.design.method_entries`, above the
synthesis modules they call, and each imports its stack inside the function for that reason).
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field

from flexsim.errors import SpecError

__all__ = ["ControllerMethod", "MethodOption", "METHODS", "OPTIONS", "register", "get_method", "synthesize"]

#: How a method option is read from the command line: a whole or real number (in ``[low, high]``,
#: ``low_open``: above low), a pair "A,B" of numbers > 0, a file path, one of ``choices``, or a flag.
OPTION_KINDS = ("int", "float", "pair", "path", "choice", "flag")


@dataclass(frozen=True)
class MethodOption:
    """One option a method takes, as :func:`synthesize` receives it and ``flexsim synth`` offers it
    (``--name`` with dashes for underscores, built from this registration).

    Attributes
    ----------
    name : str
        The keyword (and, dashed, the flag).
    kind : {"int", "float", "pair", "path", "choice", "flag"}
    help : str
        One line for ``--help``: what it is, its unit and its default.
    metavar : str, optional
    choices : tuple, optional
        ``choice``: the values allowed.
    low, high : float, optional
        ``int`` / ``float``: the bounds; ``low_open``: the value must exceed ``low``.
    low_open : bool
    unit : str
        Named in the bounds' messages (``" 1/s"``).
    """

    name: str
    kind: str
    help: str
    metavar: str | None = None
    choices: tuple = ()
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    unit: str = ""

    def __post_init__(self):
        if self.kind not in OPTION_KINDS:
            raise SpecError(f"method option {self.name}: kind = {self.kind!r}: one of {', '.join(OPTION_KINDS)}")
        if self.kind == "choice" and not self.choices:
            raise SpecError(f"method option {self.name}: a choice needs its choices")

    @property
    def flag(self):
        return "--" + self.name.replace("_", "-")


#: Every option a registered method defines, by name (one definition per name, shared by the
#: methods that take it).
OPTIONS: dict = {}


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
    options : tuple of str or MethodOption
        The keyword options its entry takes beyond the spec, ``rate_hz``, ``name`` and
        ``progress``: a :class:`MethodOption` defines one (``flexsim synth`` builds its flag from
        it), a name takes one another registration defines.
    option_specs : tuple of MethodOption
        The options this registration defines (from ``options``).
    """

    name: str
    summary: str
    entry: str
    runs_on: str = "own"
    options: tuple = ()
    #: the options this registration defines (set from ``options``)
    option_specs: tuple = field(default=(), init=False, repr=False, compare=False)

    def __post_init__(self):
        defined = tuple(o for o in self.options if isinstance(o, MethodOption))
        object.__setattr__(self, "option_specs", defined)
        object.__setattr__(self, "options", tuple(o.name if isinstance(o, MethodOption) else o for o in self.options))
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
    """Add ``method`` to the registry (a name registered twice is an error, as is an option
    defined twice differently or taken without a definition)."""
    if method.name in METHODS:
        raise SpecError(f"controller method {method.name!r} is registered twice")
    for o in method.option_specs:
        if o.name in OPTIONS and OPTIONS[o.name] != o:
            raise SpecError(f"method {method.name}: option {o.name!r} is defined differently by another method; "
                            f"take it by name")
    missing = [n for n in method.options if n not in OPTIONS and n not in {o.name for o in method.option_specs}]
    if missing:
        raise SpecError(f"method {method.name}: option {missing[0]!r} is defined by no registration; give a "
                        f"MethodOption for it")
    for o in method.option_specs:
        OPTIONS.setdefault(o.name, o)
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


_READS = MethodOption("reads", "choice", "what the controller measures (default theta+tip: joint angles and v_tip; "
                      "theta+strain: the encoders and each link's root strain gauge, what a lab rig measures)",
                      choices=("theta", "theta+tip", "theta+strain"))
_DELAY = MethodOption("delay_samples", "choice", "robust: design for one loop (the rate, this delay) instead of the "
                      "default three (1 kHz with a one-sample delay, 500 Hz, 1 kHz); lqg: the delay of the loop it is "
                      "designed for (default 1)", metavar="0|1", choices=(0, 1))
_LMI = (MethodOption("n", "float", "the mixed design's trade-off ‖T2‖₂ ≤ n·ν0 (default 5)", metavar="N", low=0,
                     high=1e4, low_open=True),
        MethodOption("order", "int", "design order (even, 12-60; default from the design spec: 24)", metavar="R",
                     low=12, high=60, unit=" (the LMI cost grows like order^4: 40 takes ~30 s)"),
        MethodOption("design", "path", "design spec TOML (default models/design.toml)", metavar="F"))
register(ControllerMethod("h2", "H2 by LMI on the paper's weighted plant", "flexsim.design.method_entries:h2", "damped", _LMI))
register(ControllerMethod("hinf", "H∞ mixed sensitivity by LMI (the paper's Eq. 19)", "flexsim.design.method_entries:hinf",
                          "damped", ("n", "order", "design")))
register(ControllerMethod("mixed", "mixed H2/H∞ by LMI, the paper's trade-off n", "flexsim.design.method_entries:mixed",
                          "damped", ("n", "order", "design")))
register(ControllerMethod("pd", "collocated PD baseline (kd tuned for first-mode damping)", "flexsim.design.method_entries:pd",
                          "own", (MethodOption("kp", "pair", "proportional gains, N·m/rad (default 1,1)", "K1,K2"),
                                  MethodOption("kd", "pair", "derivative gains, N·m·s/rad (default: tuned for the "
                                               "largest first-mode damping)", "D1,D2"),
                                  MethodOption("derivative_pole", "float", "derivative filter pole, rad/s (default "
                                               "2000)", "RAD_S", low=0, high=1e7, low_open=True, unit=" rad/s"))))
register(ControllerMethod("tuned", "collocated multi-term controller tuned on pole targets over θ2 × payload × E",
                          "flexsim.design.method_entries:tuned", "own"))
register(ControllerMethod("robust", "structured H∞ over the model set, sampled, with the computation delay",
                          "flexsim.design.method_entries:robust", "own",
                          (_READS, MethodOption("terms", "int", "derivative/lead terms per joint (default 4)", "N",
                                                low=1, high=6), _DELAY,
                           MethodOption("spread", "flag", "also hold the suite's parameter spread (hub inertia to "
                                        "2e-3 kg·m², rotors × 0.7–1.3) stable at 1 kHz, as constraints; what it still "
                                        "misses is recorded"),
                           MethodOption("nominal_decay", "float", "slowest-pole decay asked at the spec's "
                                        "configuration, 1/s (default 3.2; with the spread held 2.8 is the most reached)",
                                        "RATE", low=0, high=100, low_open=True, unit=" 1/s"),
                           MethodOption("start", "path", "warm-start from this robust controller file (same reads and "
                                        "terms)", "F.npz"))))
register(ControllerMethod("lqg", "LQR on a Kalman filter, discrete at the run's rate (the field's yardstick)",
                          "flexsim.design.method_entries:lqg", "own", ("reads", "delay_samples")))
