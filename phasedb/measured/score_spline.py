"""A model's scores across wavelength stored as a cubic B-spline: the block and its decoder.

A model-only tissue may keep the scores of its spectral model (``n`` wavelengths x ``k``
components) as the coefficients of one cubic B-spline per component on shared knots, in
place of the ``n x k`` numbers themselves (the knots are chosen by
:func:`phasedb.spectral.smooth_scores.encode`). The block, a group ``scores_spline`` of the
model::

    scores_spline/   attrs: kind="cubic B-spline", degree=3,
                            sha256 (of the decoded scores: float64, little-endian, C order)
        knot_index   (L + 1,)     int32: the breakpoints are ``wavelength_nm[knot_index]``,
                                  strictly increasing from 0 to n - 1; the end knots are
                                  repeated four times (a clamped spline)
        coefficients (L + 3, k)   float32 or float64: one column per component

Decoding evaluates the basis at the model's own wavelengths with the Cox-de Boor recursion
and sums the four non-zero terms per wavelength in a fixed order, in numpy's element-wise
float64 arithmetic only (each operation correctly rounded by IEEE 754; no BLAS, whose
summation order and fused multiply-adds vary between machines): the same block gives the
same scores, bit for bit, wherever it is decoded. The stored digest is that of the scores the
writer's tolerance check used; a reader whose decoded scores differ from it refuses the file
rather than use other numbers.
"""

from __future__ import annotations

import hashlib

import numpy as np

__all__ = ["KIND", "DEGREE", "basis", "basis_matrix", "decode", "digest", "make_block",
           "decode_block"]

#: The ``kind`` attribute of a block; the only one this code reads.
KIND = "cubic B-spline"
#: Polynomial degree of the pieces.
DEGREE = 3


def _knots(w: np.ndarray, knot_index: np.ndarray) -> np.ndarray:
    """The clamped knot vector: the breakpoints with each end repeated ``DEGREE + 1`` times."""
    b = w[knot_index]
    return np.concatenate([np.repeat(b[0], DEGREE), b, np.repeat(b[-1], DEGREE)])


def basis(w, knot_index):
    """The non-zero cubic B-spline basis values at each wavelength, and where they start.

    Parameters
    ----------
    w : ndarray, shape (n,)
        Wavelengths, nm, strictly increasing (the model's own).
    knot_index : ndarray of int, shape (L + 1,)
        Breakpoints as indices into ``w``: strictly increasing, from 0 to n - 1.

    Returns
    -------
    values : ndarray, shape (n, 4)
        ``values[i, r]`` is basis function ``first[i] + r`` at ``w[i]``; each row sums to 1
        (to rounding).
    first : ndarray of int, shape (n,)
        Index of the first of the four coefficients each wavelength uses.
    """
    w = np.asarray(w, dtype=np.float64)
    ki = np.asarray(knot_index, dtype=np.int64)
    t = _knots(w, ki)
    spans = ki.size - 1
    # The span [b_a, b_(a+1)) holding each wavelength; the last wavelength closes the last.
    a = np.clip(np.searchsorted(w[ki], w, side="right") - 1, 0, spans - 1)
    mu = a + DEGREE  # index of the span's left knot in t
    n = w.size
    values = np.zeros((n, DEGREE + 1))
    values[:, 0] = 1.0
    left = np.empty((n, DEGREE + 1))
    right = np.empty((n, DEGREE + 1))
    # Cox-de Boor, as in Piegl and Tiller's algorithm A2.2, one wavelength per lane.
    for j in range(1, DEGREE + 1):
        left[:, j] = w - t[mu + 1 - j]
        right[:, j] = t[mu + j] - w
        saved = np.zeros(n)
        for r in range(j):
            temp = values[:, r] / (right[:, r + 1] + left[:, j - r])
            values[:, r] = saved + right[:, r + 1] * temp
            saved = left[:, j - r] * temp
        values[:, j] = saved
    return values, a


def basis_matrix(w, knot_index) -> np.ndarray:
    """The dense (n, L + 3) basis matrix of :func:`basis` (for a least-squares fit)."""
    values, first = basis(w, knot_index)
    out = np.zeros((values.shape[0], np.asarray(knot_index).size + DEGREE - 1))
    rows = np.arange(values.shape[0])
    for r in range(DEGREE + 1):
        out[rows, first + r] = values[:, r]
    return out


def decode(w, knot_index, coefficients) -> np.ndarray:
    """The scores (n, k) at the wavelengths ``w`` of the spline with these coefficients.

    Deterministic: element-wise float64 products summed in the order r = 0, 1, 2, 3.
    """
    values, first = basis(w, knot_index)
    c = np.asarray(coefficients).astype(np.float64)
    out = values[:, 0:1] * c[first]
    for r in range(1, DEGREE + 1):
        out = out + values[:, r:r + 1] * c[first + r]
    return out


def digest(scores) -> str:
    """SHA-256 (hex) of scores as float64, little-endian, C order."""
    a = np.ascontiguousarray(np.asarray(scores, dtype="<f8"))
    return hashlib.sha256(a.tobytes()).hexdigest()


def make_block(knot_index, coefficients, decoded) -> dict:
    """The state dict of a block (as :func:`phasedb.measured.store.write_state` stores it)."""
    return {"kind": KIND, "degree": DEGREE,
            "knot_index": np.asarray(knot_index, dtype=np.int32),
            "coefficients": np.asarray(coefficients),
            "sha256": digest(decoded)}


def decode_block(block, w, n_components: int) -> np.ndarray:
    """The scores (n, k) a block stores, checked strictly.

    Parameters
    ----------
    block : mapping
        As read back: ``kind``, ``degree``, ``knot_index``, ``coefficients``, ``sha256``.
    w : ndarray, shape (n,)
        The model's wavelengths, nm.
    n_components : int
        ``k``, the model's component count.

    Raises
    ------
    ValueError
        One line naming what is wrong: a missing or extra entry, another kind or degree,
        knots that are not indices of ``w`` increasing from the first to the last, a
        coefficient array of another shape or type, non-finite numbers, or decoded scores
        whose digest differs from the one stored.
    """
    want = {"kind", "degree", "knot_index", "coefficients", "sha256"}
    if not hasattr(block, "keys") or set(block.keys()) != want:
        got = sorted(block.keys()) if hasattr(block, "keys") else type(block).__name__
        raise ValueError(f"the scores' spline block holds {got}, expected {sorted(want)}")
    kind = block["kind"]
    if not isinstance(kind, str) or kind != KIND:
        raise ValueError(f"the scores' spline block is of kind {kind!r}, expected {KIND!r}")
    degree = block["degree"]
    if isinstance(degree, (bool, np.bool_)) or not isinstance(degree, (int, np.integer)) \
            or degree != DEGREE:
        raise ValueError(f"the scores' spline has degree {degree!r}, expected {DEGREE}")
    w = np.asarray(w, dtype=np.float64)
    n = w.size
    ki = block["knot_index"]
    if not (isinstance(ki, np.ndarray) and ki.dtype.kind in "iu" and ki.ndim == 1
            and ki.size >= 2):
        raise ValueError("the scores' spline knot_index is not a 1-d integer array of two "
                         "or more knots")
    ki = ki.astype(np.int64)
    if ki[0] != 0 or ki[-1] != n - 1 or np.any(np.diff(ki) <= 0):
        raise ValueError(f"the scores' spline knot_index does not increase strictly from 0 "
                         f"to {n - 1} (the model's last wavelength)")
    c = block["coefficients"]
    shape = (ki.size + DEGREE - 1, int(n_components))
    if not (isinstance(c, np.ndarray) and c.dtype in (np.float32, np.float64)
            and c.shape == shape):
        got = (getattr(c, "shape", None), str(getattr(c, "dtype", type(c).__name__)))
        raise ValueError(f"the scores' spline coefficients are {got}, expected shape {shape} "
                         "of float32 or float64")
    if not np.all(np.isfinite(c)):
        raise ValueError("the scores' spline coefficients hold non-finite numbers")
    sha = block["sha256"]
    if not (isinstance(sha, str) and len(sha) == 64
            and all(ch in "0123456789abcdef" for ch in sha)):
        raise ValueError("the scores' spline sha256 is not 64 hex digits")
    scores = decode(w, ki, c)
    if not np.all(np.isfinite(scores)) or digest(scores) != sha:
        raise ValueError("the scores decoded from the spline differ from those the file was "
                         "checked with (sha256)")
    return scores
