"""How numbers are printed in tables, reports and command output: one rule everywhere.

>>> fmt(0.012345), fmt(None), fmt(float("nan")), fmt(float("inf"), ".2f"), fmt(3, "d")
('0.0123', '—', '—', '—', '3')
"""

from __future__ import annotations

import math

__all__ = ["fmt", "MISSING"]

#: What stands for a value that is absent or not finite (a diverged run, an unstable loop's norm).
MISSING = "—"


def fmt(x, spec=".3g"):
    """``format(x, spec)``, or :data:`MISSING` for None, NaN and ±inf.

    Parameters
    ----------
    x : float, int or None
    spec : str
        A format specification (default three significant figures).
    """
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return MISSING
    return format(x, spec)
