"""Evaluation of controllers over a scenario suite on the nonlinear MuJoCo arm (``flexsim
evaluate``): :mod:`.suite` expands a suite file into cases, :mod:`.runner` runs cases in lock-step
batches into result rows and stores them as they finish, :mod:`.report` writes the report, the
plots and the worst cases' recordings."""

from flexsim.evaluation.report import report_markdown
from flexsim.evaluation.fast_path import check_fast_path, fast_path_error
from flexsim.evaluation.runner import evaluate, case_row, case_rows
from flexsim.evaluation.suite import Case, Suite, load_suite

__all__ = ["Case", "Suite", "load_suite", "case_row", "case_rows", "evaluate", "fast_path_error", "check_fast_path",
           "report_markdown"]
