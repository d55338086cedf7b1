"""flexsim: a testbed for robust control of flexible-link robot arms.

Data flows one way (docs/architecture.md)::

    ArmSpec ─┬─► FEM linear model ─► design plant ─► LMI synthesis ─► controller
             └─► MJCF ─► MuJoCo nonlinear arm ◄── closed-loop run ◄──┘ ─► metrics, .rrd, figures
"""

from .errors import FlexsimError, SimulationDiverged, SpecError, SynthesisError
from .spec import ArmSpec, LinkSpec, load_arm_spec

__version__ = "0.1.0"

# The FEM model pulls in python-control (and scipy.signal): loaded on first use, so that
# `flexsim --help` and the commands that do not need it start fast.
_LAZY = {"FemModel": "fem", "arm_fem": "fem", "link_fem": "fem"}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module 'flexsim' has no attribute {name!r}")

__all__ = [
    "ArmSpec", "LinkSpec", "load_arm_spec", "FemModel", "arm_fem", "link_fem",
    "FlexsimError", "SpecError", "SynthesisError", "SimulationDiverged",
]
