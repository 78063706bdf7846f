"""A model's scores across wavelength as a cubic B-spline, its knots added where the error demands.

A model stored alone keeps one score per wavelength and component. Where the scores vary
smoothly with wavelength, fewer numbers describe them: the coefficients of a least-squares
cubic B-spline per component on knots shared by all components (the block and its
deterministic decoder: :mod:`phasedb.measured.score_spline`). :func:`encode` chooses the
knots with error control on what matters, the stored profiles, not the scores:

1. start with one cubic piece over the whole range (knots at the first and last wavelength);
2. fit every component's scores by least squares on the current knots (components are
   orthonormal, so the sum of squared score errors is the squared error of the
   representation, summed over components), round the coefficients to the stored precision
   and decode them, exactly as a reader will;
3. reconstruct every stored profile from the decoded scores and the stored components (the
   check a model-only build makes after rounding); if each is within the tolerance, stop;
4. otherwise halve every knot span that holds a profile beyond the tolerance (knots stay on
   measured wavelengths) and go back to 2; give up when no failing span can be halved, when
   the block would no longer be smaller than the scores it replaces, or after
   :data:`MAX_PASSES` passes.

Knots on measured wavelengths are stored as indices (exact, a few bytes each) and refine only
where the scores change fast: a suspension whose profile ripples with wavelength gets dense
knots where it ripples and sparse ones elsewhere. A global basis (Chebyshev polynomials)
would spread the fast regions' degree over the whole range, and a smoothing spline's single
smoothing factor bounds the scores' error, not the profiles'.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np

from ..measured import score_spline

__all__ = ["MAX_PASSES", "SplineChoice", "encode"]

#: Passes (each one reconstruction of every stored profile) before the spline is given up.
MAX_PASSES = 40


class SplineChoice(NamedTuple):
    """What :func:`encode` found: a block and the scores it decodes to, or why none."""

    #: The block (:func:`phasedb.measured.score_spline.make_block`), or None.
    block: dict | None
    #: The decoded scores (n, k), float64, exactly as a reader decodes them; None without.
    scores: np.ndarray | None
    #: ``check``'s result on those scores; None without a block.
    checked: tuple | None
    #: Passes made (each one ``check`` of every profile).
    passes: int
    #: One line: why no spline was kept ("" with a block).
    why: str = ""


def encode(wavelengths_nm, scores, check: Callable, tol_pct: float, dtype,
           size_of: Callable, max_bytes: int):
    """The smallest-found spline block whose decoded scores keep every profile within tolerance.

    Parameters
    ----------
    wavelengths_nm : ndarray, shape (n,)
        The model's wavelengths, nm, strictly increasing.
    scores : ndarray, shape (n, k)
        The scores to represent (float64).
    check : callable
        ``check(decoded_scores) -> tuple`` whose first item is the (n,) largest absolute
        cumulative error of each stored profile, pp, of the model with those scores.
    tol_pct : float
        Every profile's error must be ``<= tol_pct``.
    dtype : numpy dtype
        Precision the coefficients are stored in (float32 or float64).
    size_of : callable
        ``size_of(block) -> int``: bytes the block costs in the file.
    max_bytes : int
        Bytes of the scores as stored today; a block of as many bytes or more is no gain.

    Returns
    -------
    SplineChoice
    """
    w = np.asarray(wavelengths_nm, dtype=np.float64)
    s = np.asarray(scores, dtype=np.float64)
    n = w.size
    knot_index = np.array([0, n - 1])
    for passes in range(1, MAX_PASSES + 1):
        if knot_index.size + score_spline.DEGREE - 1 >= n:
            if passes == 1:
                return _none(0, f"{n} wavelengths: a cubic spline has at least "
                                f"{score_spline.DEGREE + 1} coefficients per component")
            return _none(passes - 1, f"the spline needed as many coefficients per component "
                                     f"as there are wavelengths ({n}) after {passes - 1} passes")
        basis = score_spline.basis_matrix(w, knot_index)
        coefficients = np.linalg.lstsq(basis, s, rcond=None)[0].astype(dtype)
        decoded = score_spline.decode(w, knot_index, coefficients)
        block = score_spline.make_block(knot_index, coefficients, decoded)
        nbytes = size_of(block)
        if nbytes >= max_bytes:
            return _none(passes, f"a spline of {knot_index.size} knots already costs {nbytes} "
                                 f"bytes, the scores as an array {max_bytes}")
        if not np.all(np.isfinite(decoded)):
            return _none(passes, "the spline's decoded scores overflowed")
        checked = check(decoded)
        err = np.asarray(checked[0], dtype=np.float64)
        failing = ~(err <= tol_pct)  # NaN fails
        if not failing.any():
            return SplineChoice(block, decoded, checked, passes)
        knot_index = _refined(w, knot_index, np.flatnonzero(failing))
        if knot_index is None:
            return _none(passes, "profiles beyond the tolerance lie in knot spans that "
                                 f"cannot be halved (after {passes} passes)")
    return _none(MAX_PASSES, f"no spline within the tolerance after {MAX_PASSES} passes")


def _none(passes: int, why: str) -> SplineChoice:
    return SplineChoice(None, None, None, passes, why)


def _refined(w, knot_index, failing_rows):
    """``knot_index`` with every span holding a failing row halved (a row on an interior
    knot fails both spans beside it); None when none of them can be halved."""
    breaks = w[knot_index]
    spans = knot_index.size - 1
    a = np.clip(np.searchsorted(breaks, w[failing_rows], side="right") - 1, 0, spans - 1)
    on_knot = (w[failing_rows] == breaks[a]) & (a > 0)
    chosen = np.unique(np.concatenate([a, a[on_knot] - 1]))
    lo, hi = knot_index[chosen], knot_index[chosen + 1]
    split = hi - lo >= 2
    if not split.any():
        return None
    return np.union1d(knot_index, (lo[split] + hi[split]) // 2)
