"""JSON-ready conversion of results: numpy arrays and scalars to Python, NaN to None.

NaN and infinities are not valid JSON; every number phasedb prints (``--json``) or writes
(``results.json``) goes through :func:`to_jsonable` so both stay strict JSON.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["to_jsonable"]


def to_jsonable(obj):
    """``obj`` with arrays as lists, numpy scalars as Python ones, non-finite floats as None.

    Dict keys become strings; tuples become lists. Anything else is returned unchanged (and
    ``json`` refuses what it cannot encode).
    """
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
