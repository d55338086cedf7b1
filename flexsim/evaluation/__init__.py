"""Evaluation of controllers over a scenario suite on the nonlinear MuJoCo arm (``flexsim
evaluate``): :mod:`.suite` expands a suite file into cases, :mod:`.runner` runs a case into a
result row, stores rows as they finish and writes the report."""

from .runner import evaluate, report_markdown, run_case
from .suite import Case, Suite, load_suite

__all__ = ["Case", "Suite", "load_suite", "run_case", "evaluate", "report_markdown"]
