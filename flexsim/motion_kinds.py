"""The registries of reference shapers and feedforwards: what each is, and where its design lives.

A two-degree-of-freedom controller (:class:`flexsim.motion.two_dof.TwoDof`) names one of each;
``flexsim shape`` and ``flexsim run`` offer every registered kind (``--shaper``,
``--feedforward``), and :meth:`~flexsim.motion.two_dof.TwoDof.apply` designs them per move. A new kind is
one function and one registration:

- a shaper's design is ``f(omega_rad_s, zeta) -> flexsim.motion.shaping.Shaper``: the impulses that
  cancel one closed-loop mode (ω in rad/s, ζ); several modes are convolved;
- a feedforward's build is ``f(spec, reference) -> feedforward or None``: ``feedforward(t_s)``
  gives the torques (len(t), 2) in N·m to add to the feedback's along ``reference`` (shaped or
  not), None where it has nothing to feed (a step).

Entry points are ``"module:function"`` strings, imported only when a move is planned (the command
line's ``--help`` loads none of them). ``"none"`` is always a choice of both and is not registered.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass

from flexsim.errors import SpecError

__all__ = ["ShaperKind", "FeedforwardKind", "SHAPERS", "FEEDFORWARDS", "register_shaper", "register_feedforward",
           "shaper_choices", "feedforward_choices"]


def _load(entry, what):
    module, _, name = entry.partition(":")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise SpecError(f"{what}: its entry {entry!r} cannot be loaded ({exc})") from None


@dataclass(frozen=True)
class ShaperKind:
    """A registered reference shaper.

    Attributes
    ----------
    name : str
        What ``--shaper`` and a record's ``two_dof.shaper`` say.
    summary : str
        One line for the docs and ``--help``.
    design : str
        ``"module:function"``: ``f(omega_rad_s, zeta) -> Shaper`` for one mode.
    """

    name: str
    summary: str
    design: str

    def load(self):
        """The design function."""
        return _load(self.design, f"shaper {self.name!r}")


@dataclass(frozen=True)
class FeedforwardKind:
    """A registered feedforward.

    Attributes
    ----------
    name : str
        What ``--feedforward`` and a record's ``two_dof.feedforward`` say.
    summary : str
    build : str
        ``"module:function"``: ``f(spec, reference) -> feedforward or None``.
    """

    name: str
    summary: str
    build: str

    def load(self):
        """The build function."""
        return _load(self.build, f"feedforward {self.name!r}")


#: Registered shapers and feedforwards, by name, in registration order.
SHAPERS: dict = {}
FEEDFORWARDS: dict = {}


def _register(table, kind, what, replace):
    if not isinstance(kind.name, str) or not kind.name.isidentifier() or kind.name == "none":
        raise SpecError(f"{what} name {kind.name!r}: a word (letters, digits, underscores), not 'none'")
    if kind.name in table and not replace:
        raise SpecError(f"{what} {kind.name!r} is registered already; pass replace=True to replace it")
    table[kind.name] = kind
    return kind


def register_shaper(kind: ShaperKind, replace=False) -> ShaperKind:
    """Add a shaper to :data:`SHAPERS` (refused if its name is taken, unless ``replace``)."""
    return _register(SHAPERS, kind, "shaper", replace)


def register_feedforward(kind: FeedforwardKind, replace=False) -> FeedforwardKind:
    """Add a feedforward to :data:`FEEDFORWARDS` (refused if its name is taken, unless ``replace``)."""
    return _register(FEEDFORWARDS, kind, "feedforward", replace)


def shaper_choices() -> tuple:
    """``"none"`` and every registered shaper."""
    return ("none", *SHAPERS)


def feedforward_choices() -> tuple:
    """``"none"`` and every registered feedforward."""
    return ("none", *FEEDFORWARDS)


register_shaper(ShaperKind("zv", "zero vibration: two impulses half a damped period apart (the shortest)",
                           "flexsim.motion.shaping:zv"))
register_shaper(ShaperKind("zvd", "zero vibration and derivative: three impulses over a damped period (robust "
                                  "to the mode's frequency)", "flexsim.motion.shaping:zvd"))
register_shaper(ShaperKind("zvdd", "ZVD with the second derivative: four impulses over 1.5 damped periods",
                           "flexsim.motion.shaping:zvdd"))
register_shaper(ShaperKind("ei", "extra-insensitive: 5 % vibration at the mode, a flat maximum there (the widest "
                                 "band for its length)", "flexsim.motion.shaping:ei"))
register_feedforward(FeedforwardKind("rigid", "the rigid arm's inverse dynamics of the (shaped) reference, with "
                                              "the spec's friction", "flexsim.motion.feedforward:rigid_feedforward"))
