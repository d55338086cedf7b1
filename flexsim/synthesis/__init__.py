"""Generic LMI controller synthesis for any generalized plant (cvxpy + Clarabel), verified.

See :mod:`.lmi` for the formulation and :mod:`.verify` for the independent checks.
"""

from .lmi import LmiOptions, PoleRegion, SynthesisResult, h2hinfsyn, h2syn_lmi, hinfsyn_lmi
from .verify import closed_loop, h2_norm, hinf_norm, verify

__all__ = ["hinfsyn_lmi", "h2syn_lmi", "h2hinfsyn", "PoleRegion", "LmiOptions", "SynthesisResult",
           "verify", "closed_loop", "hinf_norm", "h2_norm"]
