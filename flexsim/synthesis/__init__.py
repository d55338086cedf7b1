"""Generic controller synthesis for any generalized plant, verified: full-order LMIs (cvxpy +
Clarabel, :mod:`.lmi`), the full-order H∞ controller by γ-iteration on the Riccati equations
(:mod:`.riccati`), and fixed-structure designs over plant sets (:mod:`.structured`).

See :mod:`.verify` for the independent checks.
"""

from flexsim.synthesis.lmi import LmiOptions, PoleRegion, SynthesisResult, h2hinfsyn, h2syn_lmi, hinfsyn_lmi
from flexsim.synthesis.riccati import RiccatiResult, hinfsyn_riccati
from flexsim.synthesis.structured import DampingBand, StructuredOptions, StructuredResult, hinfstruct
from flexsim.synthesis.structures import FullOrder, Pid, Structure, UserStructure, tustin
from flexsim.synthesis.verify import closed_loop, h2_norm, hinf_norm, verify

__all__ = ["hinfsyn_lmi", "h2syn_lmi", "h2hinfsyn", "PoleRegion", "LmiOptions", "SynthesisResult",
           "hinfsyn_riccati", "RiccatiResult", "verify", "closed_loop", "hinf_norm", "h2_norm", "hinfstruct", "StructuredOptions",
           "StructuredResult", "DampingBand", "Structure", "FullOrder", "Pid", "UserStructure", "tustin"]
