"""Strict JSON for everything flexsim writes or prints: no NaN or Infinity (not JSON), arrays as
lists, numpy scalars as numbers."""

from __future__ import annotations

import json
import math

import numpy as np

__all__ = ["strict", "dumps"]


def strict(o):
    """A JSON-ready copy of ``o``: arrays to lists, NaN and ±inf to null."""
    if isinstance(o, dict):
        return {str(k): strict(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [strict(v) for v in o]
    if isinstance(o, np.ndarray):
        return strict(o.tolist())
    if isinstance(o, (bool, np.bool_)):
        return bool(o)
    if isinstance(o, (int, np.integer)):
        return int(o)
    if isinstance(o, (float, np.floating)):
        return float(o) if math.isfinite(o) else None
    if o is None or isinstance(o, str):
        return o
    return str(o)


def dumps(o, **kwargs):
    """``json.dumps`` of :func:`strict` (o), refusing anything non-finite that slipped through."""
    return json.dumps(strict(o), allow_nan=False, **kwargs)
