"""Small numerical helpers shared by every layer: random generators, probabilities, angles.

Everything here is foundation: it imports only :mod:`phasedb.foundation.errors` and numpy, so the
measured data, the distributions, the spectral model and the experiments can all use one
copy of each piece.

Functions
---------
as_rng(rng)
    A numpy Generator from None, a seed or a Generator (``numpy.random.default_rng``).
check_probabilities(q)
    Refuse probabilities outside [0, 1] with a one-line error (NaN passes through).
one_minus_cos(theta), theta_from_one_minus_cos(v)
    ``1 - cos theta`` and its inverse without cancellation near the forward direction.
lookup(registry, name, kind)
    A registry entry by name, or the one-line error that lists the valid names.
numeric_array(x, name), real_number(x, name), check_size(size, name)
    Refuse a non-numeric argument, or a sample size that is not a count (or would need more
    memory than :data:`MAX_CALL_BYTES`), naming the parameter.
check_memory(need_bytes, what, way_out)
    Refuse a request that would need more than :data:`MAX_CALL_BYTES`, saying how much.
parse_number(text), parse_count(text)
    The one reader of numbers written as text, in files (CSV cells, phase strings) and on
    the command line alike: plain ASCII decimals only.
as_float(x, name), as_result(a, dtype)
    The scalar and dtype convention of every distribution: computed in float64, returned
    in the input's float32/float16 dtype if it had one, a numpy scalar for scalar input.

The distribution interface itself (``pdf_theta`` and ``bin_fractions`` from ``pdf`` and
``cdf``) is :class:`phasedb.foundation.distribution.DistributionMixin`.
"""

from __future__ import annotations

import functools
import re
from decimal import Decimal
from typing import Mapping

import numpy as np

from .errors import ParameterError, ParameterTypeError, unknown_name_error

__all__ = ["as_rng", "check_probabilities", "one_minus_cos", "theta_from_one_minus_cos", "lookup",
           "numeric_array", "real_number", "check_size", "check_memory", "MAX_CALL_BYTES",
           "as_float", "as_result", "as_number", "check_bin_edges", "DECIMAL_PATTERN",
           "parse_number", "parse_count", "gauss_legendre"]

#: A plain decimal number: ASCII digits, an optional point and an optional exponent. Python's
#: float() and int() also take "2_54", "inf", "nan", " 7 " and "١٢" (other scripts' digits,
#: full-width digits): refused here, in measurement files and on the command line alike.
DECIMAL_PATTERN = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?\Z")
#: Largest power of ten a count may be written with (10**1000: seeds of any practical size).
_MAX_COUNT_EXPONENT = 1000


def parse_number(text):
    """The float a plain decimal number (``254``, ``-0.5``, ``1e5``) writes, else None.

    Stricter than ``float()``: no ``_`` digit separators, no inf/nan, no surrounding spaces,
    ASCII digits only. A number beyond the doubles (``1e400``) is ``inf``: callers that need
    a finite value say so.
    """
    return float(text) if isinstance(text, str) and DECIMAL_PATTERN.match(text) else None


def parse_count(text):
    """The int a plain decimal number writes when it is a whole number >= 0, else None.

    ``100000``, ``1e5`` and ``2.5e3`` are counts (exactly: decimal arithmetic, so
    ``12345678901234567891`` is not rounded to a double); ``1.5``, ``-3``, ``1_000`` and
    ``1e1001`` are not.
    """
    if not (isinstance(text, str) and DECIMAL_PATTERN.match(text)):
        return None
    d = Decimal(text)
    if d < 0 or d.adjusted() > _MAX_COUNT_EXPONENT or d != d.to_integral_value():
        return None
    return int(d)

#: Most memory one call may plan to use, bytes (2 GiB: 268 million float64 angles). Larger
#: requests (samples, exports, tables) are refused up front with the memory they would need.
MAX_CALL_BYTES = 1 << 31


def check_memory(need_bytes: int, what: str, way_out: str) -> None:
    """Refuse a request needing more than :data:`MAX_CALL_BYTES`, stating what it needs.

    Parameters
    ----------
    need_bytes : int
        The memory the request would take.
    what : str
        The request, for the message ("--size 67108864 (csv)").
    way_out : str
        What to do instead ("choose a smaller --size").
    """
    if need_bytes > MAX_CALL_BYTES:
        raise ParameterError(
            f"{what} would need {need_bytes / 1e9:.3g} GB of memory, more than the "
            f"{MAX_CALL_BYTES / 1e9:.3g} GB one call may use (phasedb.foundation.numerics.MAX_CALL_BYTES); "
            f"{way_out}"
        )


def numeric_array(x, name: str) -> np.ndarray:
    """``np.asarray(x)`` if it holds real numbers (integers or floats), else a one-line error.

    None, bools, strings and objects would otherwise turn into NaN or 0/1 silently.
    """
    a = np.asarray(x)
    if a.dtype.kind not in "fiu":
        raise ParameterTypeError(
            f"{name} must be a number or an array of numbers, got {x!r:.60}"
        )
    return a


def real_number(x, name: str) -> float:
    """A single real number (int, float, numpy scalar or 0-d array) as a float.

    None, bools, strings and arrays are refused naming ``name`` (``float("0.5")`` would
    accept a string, ``float(True)`` read a flag as 1). NaN and infinities pass: callers
    state their range.
    """
    if x is None or isinstance(x, (bool, np.bool_)):
        raise ParameterTypeError(f"{name} must be a number, got {x!r:.60}")
    a = numeric_array(x, name)
    if a.ndim != 0:
        raise ParameterTypeError(f"{name} must be a single number, got an array of shape {a.shape}")
    return float(a)


def check_size(size, name: str = "size", *, bytes_per_item: int = 8):
    """A sample size: None, a non-negative integer or a tuple of them; returns it as ints.

    Parameters
    ----------
    size : None, int or tuple of int
    name : str
        The parameter's name, for messages.
    bytes_per_item : int
        Bytes the call needs per sample (its result and temporaries), for the memory check.

    Raises
    ------
    ParameterTypeError
        ``size`` is a float, bool, string or holds one.
    ParameterError
        A negative count, or a request needing more than :data:`MAX_CALL_BYTES`.
    """
    if size is None:
        return None
    dims = size if isinstance(size, tuple) else (size,)
    for d in dims:
        if isinstance(d, (bool, np.bool_)) or not isinstance(d, (int, np.integer)):
            hint = f"; pass int({d!r})" if isinstance(d, float) and float(d).is_integer() else ""
            raise ParameterTypeError(
                f"{name} must be a non-negative integer or a tuple of them, got {size!r}{hint}"
            )
        if d < 0:
            raise ParameterError(f"{name} must be a non-negative integer, got {size!r}")
    count = int(np.prod([int(d) for d in dims], dtype=object))
    check_memory(count * int(bytes_per_item), f"{name} = {size!r} ({bytes_per_item} bytes per sample)",
                 "ask for fewer, or draw them in batches")
    return tuple(int(d) for d in dims) if isinstance(size, tuple) else int(size)


def as_rng(rng) -> np.random.Generator:
    """Return a numpy Generator from None, a seed, or a Generator (``numpy.random.default_rng``)."""
    return np.random.default_rng(rng)


def check_probabilities(q: np.ndarray) -> None:
    """Raise a clear error if any non-NaN probability lies outside [0, 1]."""
    bad = (q < 0) | (q > 1)
    if np.any(bad):
        raise ParameterError(
            f"probabilities q must lie in [0, 1], got {float(q[bad].ravel()[0])!r}; "
            "draw them with rng.random() (which returns values in [0, 1))"
        )


def one_minus_cos(theta):
    """``1 - cos(theta)`` without cancellation near 0: ``2 sin^2(theta / 2)``."""
    s = np.sin(0.5 * np.asarray(theta, dtype=np.float64))
    return 2.0 * s * s


def theta_from_one_minus_cos(v):
    """Inverse of :func:`one_minus_cos` on [0, 2]: ``2 asin(sqrt(v / 2))``."""
    return 2.0 * np.arcsin(np.sqrt(np.clip(0.5 * np.asarray(v, dtype=np.float64), 0.0, 1.0)))


def lookup(registry: Mapping, name, kind: str, cls=ParameterError):
    """The entry of ``registry`` named ``name``, or the error listing the valid names.

    Parameters
    ----------
    registry : Mapping
        Name -> implementation.
    name : object
        The name the caller gave (an unhashable one is reported like any unknown name).
    kind : str
        What the name names, for the message ("table method", "metric", ...).
    cls : type, optional
        The exception class to raise (a :class:`~phasedb.foundation.errors.PhaseDBError` child).
    """
    try:
        return registry[name]
    except (KeyError, TypeError):
        raise unknown_name_error(kind, name, registry, cls) from None


def as_number(value, name: str, requirement: str) -> float:
    """``float(value)`` for a real number, or the one-line error naming ``name`` and what it
    must be (``requirement``, e.g. "in (-1, 1)"); None, bools and strings are refused."""
    if value is None or isinstance(value, (bool, np.bool_, str, bytes)):
        raise ParameterTypeError(f"{name} must be a number {requirement}, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number {requirement}, got {value!r}") from None


def as_float(x, name: str = "x"):
    """``x`` as a float64 array, and the dtype to return (float32/float16 kept, else float64).

    None, bools and strings are refused naming the parameter ``name`` (they would read as NaN
    or 0/1 silently).
    """
    a = numeric_array(x, name)
    out = a.dtype if a.dtype.kind == "f" and a.dtype.itemsize < 8 else np.dtype(np.float64)
    return a.astype(np.float64, copy=False), out


def as_result(a, dtype):
    """``a`` in ``dtype``; a 0-d result becomes a numpy scalar (scalar in, scalar out)."""
    a = np.asarray(a).astype(dtype, copy=False)
    return a if a.ndim else a[()]


def check_bin_edges(edges) -> np.ndarray:
    """Bin edges in radians as a float64 array, or the one-line error."""
    e = np.asarray(edges, dtype=np.float64)
    if e.ndim != 1 or e.size < 2 or not np.all(np.diff(e) > 0):
        raise ParameterError(
            f"bin edges must be a strictly increasing 1-d array of >= 2 angles in radians, "
            f"got shape {e.shape}"
        )
    return e


@functools.lru_cache(maxsize=None)
def gauss_legendre(nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [-1, 1], ``nodes`` of each, computed once per
    count (an eigenproblem each time otherwise: the deconvolution integrates a tail per
    iteration). The arrays are shared, so they are read-only."""
    x, w = np.polynomial.legendre.leggauss(int(nodes))
    x.setflags(write=False)
    w.setflags(write=False)
    return x, w
