"""The size check every export format shares."""

from __future__ import annotations

import numpy as np

from ..foundation.errors import ParameterError

__all__ = ["check_size"]


def check_size(size, fmt: str, minimum: int) -> int:
    """``size`` as an int in ``[minimum, 2**22]``, or the one-line error naming ``fmt``."""
    if isinstance(size, bool) or not isinstance(size, (int, np.integer)):
        raise ParameterError(f"--size for {fmt} must be an integer, got {size!r}")
    if not (minimum <= size <= 2**22):
        raise ParameterError(f"--size for {fmt} must lie in [{minimum}, {2**22}], got {size}")
    return int(size)
