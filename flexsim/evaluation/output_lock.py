"""One evaluation at a time per output directory.

Two evaluations into one directory one after the other share the rows that are truly the same
(rows are stored under the key of everything that made them). Two at the same time would also
write the same report, table and recordings: the second is refused while the first holds the
directory. The hold is an advisory ``flock`` on the directory itself: it ends with the process
(even a killed one, and its forked workers), leaves no file behind, and is re-entrant within a
process (the command line holds it around the evaluation and its report).

>>> import tempfile
>>> with tempfile.TemporaryDirectory() as d, output_lock(d), output_lock(d):
...     pass
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from flexsim.errors import SpecError

__all__ = ["output_lock"]

_HELD: dict = {}


@contextlib.contextmanager
def output_lock(out):
    """Hold the output directory ``out`` (created if missing) for one evaluation.

    Raises
    ------
    SpecError
        When another process holds it: the directory is in use by another evaluation.
    """
    import fcntl

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    key = os.path.realpath(out)
    if key in _HELD:                          # this process holds it already
        yield out
        return
    fd = os.open(key, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SpecError(f"output directory {str(out)!r} is in use by another evaluation running now; wait for "
                            f"it to finish or choose another output directory") from None
        _HELD[key] = fd
        try:
            yield out
        finally:
            del _HELD[key]
    finally:
        os.close(fd)
