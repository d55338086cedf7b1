"""flexsim: a testbed for robust control of flexible-link robot arms.

Data flows one way (see DESIGN.md)::

    ArmSpec ─┬─► FEM linear model ─► design plant ─► LMI synthesis ─► controller
             └─► MJCF ─► MuJoCo nonlinear arm ◄── closed-loop run ◄──┘ ─► metrics, .rrd, figures
"""

from .errors import FlexsimError, SimulationDiverged, SpecError, SynthesisError
from .fem import FemModel, arm_fem, link_fem
from .spec import ArmSpec, LinkSpec, load_arm_spec

__version__ = "0.1.0"

__all__ = [
    "ArmSpec", "LinkSpec", "load_arm_spec", "FemModel", "arm_fem", "link_fem",
    "FlexsimError", "SpecError", "SynthesisError", "SimulationDiverged",
]
