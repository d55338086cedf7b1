"""The exceptions flexsim raises, by kind, under one base.

- :class:`SpecError`: bad input — an arm, design or suite spec, a flag, an option, a log file;
  :class:`ControllerFileError` (a kind of it): a controller file or reference that cannot be read
  or does not fit;
- :class:`SynthesisError`: a synthesis that failed or did not verify (with the best found);
- :class:`SimulationDiverged`: a simulation that ran away (with what was computed);
- :class:`EvaluationError`: an evaluation's stored rows not the ones it expected.

Every message names the field or stage, the offending value and what would fix it, so the CLI can
print it as one line. Catch :class:`FlexsimError` to handle all of them.
"""


class FlexsimError(Exception):
    """Base class of every error flexsim raises on purpose."""


class SpecError(FlexsimError, ValueError):
    """An arm or design specification is missing, malformed or physically impossible."""


class ControllerFileError(SpecError):
    """A controller file (or ``package.module:object`` reference) is missing, malformed, or does
    not fit the run asked of it (its inputs, its rate, its record)."""


class SynthesisError(FlexsimError, RuntimeError):
    """A controller synthesis was infeasible, failed in the solver, or did not verify.

    Attributes
    ----------
    best : object or None
        What the synthesis found before it failed, where it found anything worth keeping (for
        :func:`flexsim.synthesis.hinfstruct`: a dict with the best stabilizing controller found,
        its parameters and its worst-case norm as the search computed it; None if no start
        stabilized every plant).
    """

    def __init__(self, message, best=None):
        super().__init__(message)
        self.best = best


class SimulationDiverged(FlexsimError, RuntimeError):
    """A simulation produced NaN or runaway motion.

    Attributes
    ----------
    time_s : numpy.ndarray or None
        Time stamps of the samples computed before the divergence was detected.
    trace : dict or None
        Whatever was computed up to that point, keyed by signal name (time-first arrays).
    """

    def __init__(self, message, time_s=None, trace=None):
        super().__init__(message)
        self.time_s = time_s
        self.trace = trace


class EvaluationError(FlexsimError, RuntimeError):
    """An evaluation whose stored rows are not the rows it expected (lost, replaced)."""


class EvaluationInterrupted(KeyboardInterrupt):
    """Ctrl-C or SIGTERM during an evaluation: how many rows were finished (and kept)."""

    def __init__(self, finished, total, out):
        super().__init__(f"{finished} of {total} rows finished and kept in {str(out)!r}; the same command resumes")
        self.finished, self.total, self.out = finished, total, out
