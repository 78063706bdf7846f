"""The PCA model of a tissue's scattering profiles across wavelength.

A tissue is measured at a few wavelengths; renderers need it at many. :class:`SpectralPCA`
compresses the measured profiles into a mean plus a few principal components weighted by
per-wavelength scores (``sklearn.decomposition.PCA``), interpolates the scores across
wavelength, and maps the result back to a profile that is always a valid distribution:
non-negative bin fractions, a non-decreasing cumulative whose last value is exactly 1
(docs/method.md section 6).

Two registries name the method choices:

:data:`REPRESENTATIONS` -- what PCA sees:

``"clr"`` (default)
    The centred log-ratio of the bin fractions, ``x_i = log(F_i + eps) - mean_j log(F_j +
    eps)``. Its inverse is a softmax, so every reconstruction is a positive distribution by
    construction. ``eps`` (the ``pseudocount``, default ``5e-4``: half the data's
    resolution of 1e-3) keeps empty bins finite; the inverse subtracts it again exactly
    (``F = softmax(x) (1 + m eps) - eps``), so a profile reconstructed from all components
    is the training profile to rounding error (empty bins included). Bins that come back below zero after that
    subtraction (possible only for bins within ``eps`` of empty) are set to 0 and counted
    as repaired.
``"cumulative"``
    The raw cumulative values, for comparison. A linear model of them can produce a
    decreasing cumulative; the reconstruction is projected back onto valid profiles (bin
    fractions clipped at 0, renormalised to sum 1) and every such profile is counted as
    repaired (:meth:`SpectralPCA.inverse_transform` with ``return_repaired=True``).

:data:`SCORE_INTERPOLATIONS` -- how the scores vary between measured wavelengths:
``"linear"`` and ``"pchip"`` (monotone piecewise cubic, ``scipy.interpolate``; it never
overshoots the scores at the neighbouring wavelengths).

Out of core and distributed: :meth:`SpectralPCA.fit_batches` (``IncrementalPCA`` over
batches of rows) and :meth:`SpectralPCA.fit_dask` (exact TSQR on a dask cluster) compute
the candidate components, then share one second pass per block of rows
(:func:`block_errors`) that records every profile's reconstruction error and keeps the fewest
components within ``tol_pct``.

Error estimates (:func:`leave_one_out`): each interior measured wavelength is held out in
turn, the model is fitted to the others and its prediction at the held-out wavelength is
compared with the measurement (RMS of the bin fractions, percentage points). Holding out
an end wavelength would be extrapolation, which the model refuses; those rows are
reported separately, as the error of the ``clamp`` policy (the nearest remaining measured
profile), and never enter the interpolation error estimate.
"""

from __future__ import annotations

import functools
import math
from types import MappingProxyType
from typing import Callable, Mapping

import numpy as np

from ..foundation.errors import ParameterError, WavelengthError, unknown_name_error
from ..foundation.numerics import lookup
from ..measured.store import state_bytes
from . import smooth_scores
from .cumulative import RESOLUTION, fractions, rms, rms_bin_error_pct, valid_cumulative
from .interpolate import SCORE_AT_GAP, SCORE_INTERPOLATIONS, bracket

__all__ = [
    "SpectralPCA",
    "SpectralModel",
    "as_estimator",
    "REPRESENTATIONS",
    "SCORE_INTERPOLATIONS",
    "STATE_VERSION",
    "check_training",
    "holdout_rms_pct",
    "pca_predictor",
    "block_errors",
]


#: Version of the plain-dict layout of :meth:`SpectralPCA.to_state`: 2 adds ``storage``
#: (:meth:`SpectralPCA.storage_state`: arrays in float32 where the tolerance allows).
STATE_VERSION = 2


# -- representations -----------------------------------------------------------------
class _CLR:
    """Centred log-ratio of the bin fractions; inverse softmax."""

    name = "clr"

    @staticmethod
    def forward(cumulative: np.ndarray, pseudocount: float) -> np.ndarray:
        f = fractions(cumulative)
        if pseudocount <= 0 and np.any(f <= 0):
            raise ParameterError(
                "representation 'clr' with pseudocount=0 needs every bin fraction > 0, but "
                "some bins are empty; pass a pseudocount > 0 (default 5e-4, half the "
                "data's resolution)"
            )
        z = np.log(np.maximum(f, 0.0) + pseudocount)
        return z - z.mean(axis=-1, keepdims=True)

    @staticmethod
    def inverse(x: np.ndarray, pseudocount: float):
        x = np.asarray(x, dtype=np.float64)
        e = np.exp(x - x.max(axis=-1, keepdims=True))
        soft = e / e.sum(axis=-1, keepdims=True)
        m = x.shape[-1]
        f = soft * (1.0 + m * pseudocount) - pseudocount
        # What survives the subtraction below a few rounding units of the pseudocount is
        # cancellation noise of an empty bin: it comes back as exactly 0, and is no repair
        # (an exact reconstruction of an empty bin lands within the noise on either side).
        noise = 8.0 * m * np.finfo(np.float64).eps * pseudocount
        repaired = (f < -noise).any(axis=-1)
        f = np.where(f <= noise, 0.0, f)
        return valid_cumulative(f), repaired


class _Cumulative:
    """The raw cumulative values; inverse projected back onto valid profiles."""

    name = "cumulative"

    @staticmethod
    def forward(cumulative: np.ndarray, pseudocount: float) -> np.ndarray:
        return np.array(cumulative, dtype=np.float64, copy=True)

    @staticmethod
    def inverse(x: np.ndarray, pseudocount: float):
        x = np.asarray(x, dtype=np.float64)
        f = fractions(x)
        negative = f < 0
        # A linear reconstruction also carries rounding noise of order 1e-16 in the constant
        # last column; only a real violation (a negative fraction or an end beyond
        # resolution/1000 from 1) counts as a repair.
        repaired = negative.any(axis=-1) | (np.abs(x[..., -1] - 1.0) > 1e-6)
        f = np.where(negative, 0.0, f)
        return valid_cumulative(f), repaired


#: Registry of the representations PCA is fitted on.
REPRESENTATIONS: Mapping[str, object] = MappingProxyType({r.name: r for r in (_CLR, _Cumulative)})


# -- input validation ----------------------------------------------------------------
def check_training(wavelengths_nm, cumulative):
    w = np.asarray(wavelengths_nm, dtype=np.float64)
    c = np.asarray(cumulative, dtype=np.float64)
    if w.ndim != 1 or c.ndim != 2 or c.shape[0] != w.size:
        raise ParameterError(
            "wavelengths_nm must have shape (n,) and cumulative shape (n, m), got "
            f"{w.shape} and {c.shape}"
        )
    if w.size < 2:
        raise ParameterError(
            f"need profiles at two or more wavelengths to model a spectrum, got {w.size}"
        )
    if c.shape[1] < 2:
        raise ParameterError(f"need two or more angular bins, got {c.shape[1]}")
    if not (np.all(np.isfinite(w)) and np.all(w > 0)):
        raise ParameterError(f"wavelengths_nm must be finite and positive, got {w.tolist()}")
    if not np.all(np.isfinite(c)):
        raise ParameterError("cumulative must be finite")
    order = np.argsort(w, kind="stable")
    w, c = w[order], c[order]
    if np.any(np.diff(w) == 0):
        dup = w[1:][np.diff(w) == 0][0]
        raise ParameterError(f"wavelength {dup:g} nm appears twice in wavelengths_nm")
    bad = (c[:, 0] < 0) | np.any(np.diff(c, axis=1) < 0, axis=1) | (np.abs(c[:, -1] - 1) > 1e-9)
    if np.any(bad):
        raise ParameterError(
            f"cumulative at {w[bad][0]:g} nm is not a valid profile (non-decreasing from "
            f">= 0, ending at 1): {c[bad][0].tolist()}"
        )
    c = c.copy()
    c[:, -1] = 1.0
    return w, c


def _check_n_components(n_components, k_max, n_wavelengths, n_bins):
    if isinstance(n_components, str):
        if n_components != "auto":
            raise ParameterError(
                f"n_components must be a positive integer or 'auto', got {n_components!r}"
            )
        return "auto"
    if isinstance(n_components, bool) or not isinstance(n_components, (int, np.integer)):
        raise ParameterError(
            f"n_components must be a positive integer or 'auto', got {n_components!r}"
        )
    if n_components < 1 or n_components > k_max:
        raise ParameterError(
            f"n_components={int(n_components)} is outside 1..{k_max}: {n_wavelengths} "
            f"wavelengths and {n_bins} bins support at most {k_max} components "
            "(n_wavelengths - 1, the rank of the centred data); pass a smaller number or 'auto'"
        )
    return int(n_components)


@functools.lru_cache(maxsize=None)
def _blas_threads():
    """threadpoolctl's controller of the BLAS libraries, found once per process: finding
    them walks every loaded library, which cost more than a 1000-row fit (a build fits one
    model per tissue). scipy.linalg is imported first, so that the BLAS of the fit's SVD
    (:func:`_full_pca`) is among them."""
    import scipy.linalg  # noqa: F401 (loads the BLAS of the fit's SVD)
    from threadpoolctl import ThreadpoolController

    return ThreadpoolController()


def _full_pca(x: np.ndarray, k: int):
    """scikit-learn's ``PCA(n_components=k, svd_solver="full").fit(x)`` and its
    ``transform(x)``, by the same operations in the same order (so to the same bits; tested):
    the mean, the components (k, m), the scores (n, k), the explained variance and its
    ratio (k,). Computed here because importing scikit-learn takes longer than a build's
    fits of a hundred tissues.

    The SVD of the centred rows (LAPACK's gesdd through scipy), each right singular vector's
    sign chosen so that its largest absolute entry is positive (scikit-learn's
    ``svd_flip(u_based_decision=False)``), variances ``s**2 / (n - 1)``.
    """
    from scipy import linalg

    mean = np.mean(x, axis=0)
    centred = np.array(x, copy=True)
    centred -= mean
    _, s, vt = linalg.svd(centred, full_matrices=False)
    variance = s ** 2 / (x.shape[0] - 1)
    vt *= np.sign(vt[np.arange(vt.shape[0]), np.argmax(np.abs(vt), axis=1)])[:, None]
    with np.errstate(invalid="ignore", divide="ignore"):  # identical rows: NaN, as scikit-learn
        ratio = variance / np.sum(variance)
    components = np.array(vt[:k], copy=True)
    scores = x @ components.T
    scores -= mean.reshape(1, -1) @ components.T
    return mean, components, scores, variance[:k].copy(), ratio[:k].copy()


def _float32_up(values) -> np.ndarray:
    """``values`` in float32, each rounded up (never below the float64 value; NaN stays)."""
    v = np.asarray(values, dtype=np.float64)
    out = v.astype(np.float32)
    low = out.astype(np.float64) < v
    out[low] = np.nextafter(out[low], np.float32(np.inf))
    return out


# -- the estimator -------------------------------------------------------------------
class SpectralModel:
    """PCA of a tissue's profiles across wavelength, with interpolated scores.

    Users meet it as :class:`SpectralPCA`, this class on scikit-learn's ``BaseEstimator``
    (``get_params``, ``set_params``, ``clone`` and its ``repr`` read the hyperparameters of
    ``__init__``), made on first use (:func:`__getattr__`) so that ``import phasedb`` does
    not import scikit-learn, which takes longer than phasedb itself. The database builds,
    reads and queries its models with this class alone (the same numbers: the estimator adds
    methods only), because importing scikit-learn costs a build or a query more than its
    arithmetic; :func:`as_estimator` gives such a model scikit-learn's protocol.

    Parameters
    ----------
    n_components : int or "auto", default "auto"
        Number of principal components kept. ``"auto"`` keeps the fewest that reconstruct
        every training profile within ``tol_pct`` percentage points of cumulative (the
        data's resolution: 0.05 pp is half the 0.1 pp rounding step). At most
        ``n_wavelengths - 1``.
    representation : str, default "clr"
        A key of :data:`REPRESENTATIONS`.
    interpolation : str, default "pchip"
        A key of :data:`SCORE_INTERPOLATIONS`.
    pseudocount : float, default 5e-4
        Added to every bin fraction before the log of the ``"clr"`` representation (and
        removed exactly on the way back); half the data's resolution. Ignored by
        ``"cumulative"``. 0 is allowed when no bin is empty.
    tol_pct : float, default 0.05
        Tolerance of ``n_components="auto"``, percentage points of cumulative.
    cross_validate : bool or int, default True
        Also run leave-one-wavelength-out cross-validation during :meth:`fit` and keep the
        per-wavelength errors for :meth:`estimated_error_pct` (one extra fit per held-out
        wavelength). ``True`` holds out every interior wavelength; a positive integer ``N``
        at most ``N`` of them, evenly spaced (for dense spectra: hundreds of wavelengths
        would cost hundreds of fits); ``False`` none.

    Attributes
    ----------
    wavelengths_nm_ : ndarray, shape (n,)
        Training wavelengths, increasing.
    mean_ : ndarray, shape (m,)
        Mean of the representation over the training wavelengths.
    components_ : ndarray, shape (k, m)
        Principal axes (rows orthonormal).
    scores_ : ndarray, shape (n, k)
        Scores of the training profiles.
    explained_variance_, explained_variance_ratio_ : ndarray, shape (k,)
        From PCA (ratio relative to the total variance of the representation).
    n_components_ : int
        Components kept.
    reconstruction_error_pct_ : float
        Largest absolute cumulative error over the training profiles with
        ``n_components_`` components, percentage points.
    training_rms_pct_ : ndarray, shape (n,)
        RMS bin-fraction error of the reconstruction at each training wavelength, pp.
    profile_error_pct_ : ndarray, shape (n,)
        Largest absolute cumulative error of the reconstruction of each training profile,
        pp: the error recorded for each profile a model-only database replaces (its maximum
        is ``reconstruction_error_pct_``).
    n_repaired_ : int
        Training reconstructions that needed a repair to be valid (see
        :data:`REPRESENTATIONS`).
    loo_wavelengths_nm_, loo_rms_pct_ : ndarray, shape (j,)
        Interior held-out wavelengths and this model's RMS bin-fraction error there,
        percentage points (empty when ``cross_validate=False`` or with fewer than three
        wavelengths).
    loo_summary_pct_ : float
        RMS of ``loo_rms_pct_`` (NaN when empty).

    Examples
    --------
    >>> import numpy as np
    >>> from phasedb.spectral.pca import SpectralPCA
    >>> w = np.array([400.0, 500.0, 600.0])
    >>> c = np.array([[0.5, 0.8, 1.0], [0.4, 0.7, 1.0], [0.3, 0.6, 1.0]])
    >>> model = SpectralPCA().fit(w, c)
    >>> model.n_components_
    2
    >>> cum = model.predict([450.0, 500.0])
    >>> cum.shape, float(cum[0, -1]), bool(np.all(np.diff(cum, axis=1) >= 0))
    ((2, 3), 1.0, True)
    >>> np.round(cum[1], 4).tolist()
    [0.4, 0.7, 1.0]
    """

    def __init__(
        self,
        n_components="auto",
        *,
        representation: str = "clr",
        interpolation: str = "pchip",
        pseudocount: float = RESOLUTION / 2,
        tol_pct: float = 0.05,
        cross_validate: bool = True,
    ):
        self.n_components = n_components
        self.representation = representation
        self.interpolation = interpolation
        self.pseudocount = pseudocount
        self.tol_pct = tol_pct
        self.cross_validate = cross_validate

    def _check_params(self):
        rep = lookup(REPRESENTATIONS, self.representation, "representation")
        lookup(SCORE_INTERPOLATIONS, self.interpolation, "score interpolation")
        try:
            eps = float(self.pseudocount)
        except (TypeError, ValueError):
            eps = math.nan
        if not (math.isfinite(eps) and 0 <= eps < 1):
            raise ParameterError(
                f"pseudocount must be a number in [0, 1), got {self.pseudocount!r} "
                "(default 5e-4, half the data's resolution)"
            )
        try:
            tol = float(self.tol_pct)
        except (TypeError, ValueError):
            tol = math.nan
        if not (math.isfinite(tol) and tol > 0):
            raise ParameterError(f"tol_pct must be a positive number, got {self.tol_pct!r}")
        cv = self.cross_validate
        if not isinstance(cv, (bool, np.bool_)) and not (
            isinstance(cv, (int, np.integer)) and cv >= 1
        ):
            raise ParameterError(
                f"cross_validate must be True, False or a positive number of held-out "
                f"wavelengths, got {cv!r}"
            )
        return rep, eps, tol

    def _held_out(self, n: int) -> np.ndarray:
        """The interior rows that leave-one-out holds out (the ends would be extrapolation)."""
        inner = np.arange(1, n - 1)
        cv = self.cross_validate
        if isinstance(cv, (bool, np.bool_)):
            return inner if cv else inner[:0]
        if int(cv) >= inner.size:
            return inner
        pick = np.round(np.linspace(0, inner.size - 1, int(cv))).astype(int)
        return inner[np.unique(pick)]

    def fit(self, wavelengths_nm, cumulative) -> "SpectralPCA":
        """Fit the model to profiles at several wavelengths.

        Parameters
        ----------
        wavelengths_nm : array_like, shape (n,)
            Distinct wavelengths in nanometres, n >= 2, any order.
        cumulative : array_like, shape (n, m)
            Valid cumulative profiles (non-decreasing from >= 0, last 1), one row per
            wavelength, on a common angular grid.

        Returns
        -------
        self
        """
        rep, eps, _ = self._check_params()
        w, c = check_training(wavelengths_nm, cumulative)
        # One BLAS thread: the matrices are tall and narrow (n x m, m a few tens), where more
        # threads gain little and, on a machine whose cores are busy, cost several times the
        # run time (bench "build"); and the fitted numbers then do not depend on the number
        # of cores (LAPACK's results change in the last bits with its thread count).
        with _blas_threads().limit(limits=1, user_api="blas"):
            x = rep.forward(c, eps)
            self._fit_checked(w, c, x)
            rec, repaired = self.inverse_transform(self.scores_, return_repaired=True)
            self.profile_error_pct_ = 100.0 * np.max(np.abs(rec - c), axis=1)
            self.reconstruction_error_pct_ = float(np.max(self.profile_error_pct_))
            self.n_repaired_ = int(np.count_nonzero(repaired))
            self.training_rms_pct_ = rms_bin_error_pct(rec, c)
            self.loo_wavelengths_nm_ = np.empty(0)
            self.loo_rms_pct_ = np.empty(0)
            inner = self._held_out(w.size)
            if inner.size:
                self.loo_wavelengths_nm_ = w[inner]
                self.loo_rms_pct_ = self._loo_rms_pct(w, c, x, inner)
        self.loo_summary_pct_ = rms(self.loo_rms_pct_)
        return self

    def _fit_checked(self, w: np.ndarray, c: np.ndarray, x: np.ndarray) -> None:
        """Components, scores and the number kept, from checked training data.

        ``w`` (n,) increasing, ``c`` (n, m) as :func:`check_training` returns them, ``x``
        their representation (n, m). Sets the fitted state only (no training errors).
        """
        _, _, tol = self._check_params()
        n, m = c.shape
        k_max = min(n - 1, m)
        request = _check_n_components(self.n_components, k_max, n, m)
        mean, components, scores, variance, ratio = _full_pca(x, k_max)
        self._set_state(
            wavelengths_nm=w,
            mean=mean,
            components=components,
            scores=scores,
            explained_variance=variance,
            explained_variance_ratio=ratio,
        )
        k = request
        if request == "auto":
            for k in range(1, k_max + 1):
                if self._within_tol(c, k, tol):
                    break
        self._truncate(k)

    def _loo_rms_pct(self, w, c, x, held_out) -> np.ndarray:
        """Leave-one-out RMS bin errors (pp) at the rows ``held_out`` of checked data.

        Each fold is the model of the other rows with this fit's number of components
        (``n_components_``, capped at the fold's ``n - 2`` and ``m``): what
        :func:`holdout_rms_pct` of :func:`pca_predictor` gives with ``n_components`` set to
        it, to rounding (tests/test_build_speed.py). Fixing the count, rather than letting
        each fold search its own, scores the model that is stored, and no fold reconstructs
        every row.

        No fold is refitted. A fold's principal axes are the leading eigenvectors of the
        centred scatter matrix of the other rows, which is this fit's scatter matrix less
        the held-out row's rank-one term (``n / (n - 1) d d^T``, ``d`` the row's deviation
        from the mean): one ``m x m`` eigenproblem per fold, all folds in one call. Only the
        scores the interpolant reads around the held-out wavelength are computed, and read
        there for all folds at once (:data:`~phasedb.spectral.interpolate.SCORE_AT_GAP`).
        The scatter matrix squares
        the data's condition number, which costs accuracy only in directions whose
        variance is below ``1e-16`` of the largest, far below any component a tolerance of
        the data's resolution keeps.
        """
        n, m = c.shape
        held = np.asarray(held_out, dtype=np.intp)
        k = min(self.n_components_, n - 2, m)
        mean = x.mean(axis=0)
        dev = x - mean
        scatter = dev.T @ dev
        d = dev[held]
        fold_scatter = scatter - (n / (n - 1.0)) * (d[:, :, None] * d[:, None, :])
        fold_mean = mean - d / (n - 1.0)
        _, vectors = np.linalg.eigh(fold_scatter)  # ascending eigenvalues
        axes = vectors[:, :, ::-1][:, :, :k]  # (folds, m, k), the leading k
        inverse = REPRESENTATIONS[self.representation].inverse
        eps = float(self.pseudocount)
        # A fold that keeps every component is a rotation of its centred rows: as
        # predict() does for such a model, it interpolates the rows themselves.
        keeps_all = k >= min(n - 2, m)
        at_gap = SCORE_AT_GAP.get(self.interpolation)
        if at_gap is not None and n >= 4:
            # Each fold's scores at rows i - 2, i - 1, i + 1, i + 2 (clipped at the ends,
            # where the interpolant takes its end rule), read at w[i] for all folds at once.
            near = np.clip(held[:, None] + np.array([-2, -1, 1, 2]), 0, n - 1)
            if keeps_all:
                rec, _ = inverse(at_gap(w[near], x[near], w[held], held >= 2, held <= n - 3), eps)
                return rms_bin_error_pct(rec, c[held])
            scores = np.einsum("jrm,jmk->jrk", x[near] - fold_mean[:, None, :], axes)
            s = at_gap(w[near], scores, w[held], held >= 2, held <= n - 3)
            rec, _ = inverse(fold_mean + np.einsum("jk,jmk->jm", s, axes), eps)
            return rms_bin_error_pct(rec, c[held])
        build = lookup(SCORE_INTERPOLATIONS, self.interpolation, "score interpolation")
        out = np.empty(held.size)
        for j, i in enumerate(held):
            rows = np.delete(np.arange(n), i)
            if keeps_all:
                rec, _ = inverse(build(w[rows], x[rows])(w[i:i + 1]), eps)
            else:
                scores = (x[rows] - fold_mean[j]) @ axes[j]
                rec, _ = inverse(fold_mean[j] + build(w[rows], scores)(w[i:i + 1]) @ axes[j].T,
                                 eps)
            out[j] = float(rms_bin_error_pct(rec[0], c[i]))
        return out

    def _set_state(self, *, wavelengths_nm, mean, components, scores, explained_variance,
                   explained_variance_ratio):
        self.wavelengths_nm_ = np.asarray(wavelengths_nm, dtype=np.float64)
        self.mean_ = np.asarray(mean, dtype=np.float64)
        self.components_ = np.asarray(components, dtype=np.float64)
        self.scores_ = np.asarray(scores, dtype=np.float64)
        self.explained_variance_ = np.asarray(explained_variance, dtype=np.float64)
        self.explained_variance_ratio_ = np.asarray(explained_variance_ratio, dtype=np.float64)
        self.n_components_ = int(self.components_.shape[0])
        self._interpolant = None
        self._x_interpolant = None

    def _truncate(self, k: int) -> None:
        self.components_ = self.components_[:k]
        self.scores_ = self.scores_[:, :k]
        self.explained_variance_ = self.explained_variance_[:k]
        self.explained_variance_ratio_ = self.explained_variance_ratio_[:k]
        self.n_components_ = int(k)
        self._interpolant = None
        self._x_interpolant = None

    #: Rows reconstructed at a time by :meth:`_within_tol` (a few hundred kB of temporaries).
    _CHUNK_ROWS = 4096

    def _within_tol(self, c: np.ndarray, k: int, tol: float) -> bool:
        """Whether ``k`` components reconstruct every row of ``c`` within ``tol`` pp.

        Row block by row block (the reconstruction is row by row, so the blocks' maximum is
        the whole array's), stopping at the first block beyond the tolerance.
        """
        x = self.mean_ + self.scores_[:, :k] @ self.components_[:k]
        inverse = REPRESENTATIONS[self.representation].inverse
        eps = float(self.pseudocount)
        for a in range(0, x.shape[0], self._CHUNK_ROWS):
            rec, _ = inverse(x[a:a + self._CHUNK_ROWS], eps)
            err = np.abs(np.subtract(rec, c[a:a + self._CHUNK_ROWS], out=rec), out=rec)
            if not float(100.0 * np.max(err)) <= tol:
                return False
        return True

    def _check_fitted(self):
        if not hasattr(self, "components_"):
            raise ParameterError(
                "this SpectralPCA is not fitted yet; call fit(wavelengths_nm, cumulative) "
                "or build it with SpectralPCA.from_state(state)"
            )

    # -- transforms -------------------------------------------------------------------
    def transform(self, cumulative) -> np.ndarray:
        """Scores (n, k) of profiles (n, m) on the fitted components."""
        self._check_fitted()
        c = np.atleast_2d(np.asarray(cumulative, dtype=np.float64))
        if c.shape[-1] != self.mean_.size:
            raise ParameterError(
                f"cumulative must have {self.mean_.size} bins per row, got shape {c.shape}"
            )
        x = REPRESENTATIONS[self.representation].forward(c, float(self.pseudocount))
        return (x - self.mean_) @ self.components_.T

    def inverse_transform(self, scores, *, return_repaired: bool = False):
        """Valid cumulative profiles (n, m) from scores (n, k).

        Parameters
        ----------
        scores : array_like, shape (n, k)
        return_repaired : bool, optional
            Also return a boolean array (n,) marking the profiles whose linear
            reconstruction had to be repaired (see :data:`REPRESENTATIONS`).
        """
        self._check_fitted()
        s = np.atleast_2d(np.asarray(scores, dtype=np.float64))
        if s.shape[-1] != self.n_components_:
            raise ParameterError(
                f"scores must have {self.n_components_} columns, got shape {s.shape}"
            )
        x = self.mean_ + s @ self.components_
        cum, repaired = REPRESENTATIONS[self.representation].inverse(x, float(self.pseudocount))
        return (cum, repaired) if return_repaired else cum

    # -- prediction -------------------------------------------------------------------
    @property
    def wavelength_range_nm(self) -> tuple[float, float]:
        """The (smallest, largest) training wavelength, nm."""
        self._check_fitted()
        return float(self.wavelengths_nm_[0]), float(self.wavelengths_nm_[-1])

    def _check_query(self, wavelengths_nm) -> np.ndarray:
        q = np.asarray(wavelengths_nm, dtype=np.float64)
        if q.ndim > 1:
            raise ParameterError(f"wavelengths_nm must be a scalar or 1-d, got shape {q.shape}")
        q = np.atleast_1d(q)
        lo, hi = self.wavelength_range_nm
        bad = ~((q >= lo) & (q <= hi))  # also catches NaN
        if np.any(bad):
            v = q[bad][0]
            raise WavelengthError(
                f"wavelength {v:g} nm is outside the model's range {lo:g}-{hi:g} nm; "
                "the model interpolates only between measured wavelengths (for profiles "
                "beyond, use PhaseDB.profile(..., extrapolate='clamp'))"
            )
        return q

    def predict_scores(self, wavelengths_nm) -> np.ndarray:
        """Interpolated scores (q, k) at wavelengths (q,) inside the training range."""
        self._check_fitted()
        q = self._check_query(wavelengths_nm)
        if self._interpolant is None:
            build = lookup(SCORE_INTERPOLATIONS, self.interpolation, "score interpolation")
            self._interpolant = build(self.wavelengths_nm_, self.scores_)
        if q.size == 0:
            return np.empty((0, self.n_components_))
        return self._interpolant(q)

    @property
    def keeps_every_component(self) -> bool:
        """Whether no component was dropped (``n_components_`` is the rank bound
        ``min(n - 1, m)``): the model is then a rotation of the centred representation, and
        :meth:`predict` interpolates the representation itself, not the scores."""
        self._check_fitted()
        return self.n_components_ >= min(self.scores_.shape[0] - 1, self.mean_.size)

    def _interpolate(self, w, s, q) -> np.ndarray:
        """The representation (q, m) at wavelengths ``q`` from training nodes ``w`` and their
        scores ``s``: the scores interpolated and mapped back, or -- when no component was
        dropped -- the representation's rows interpolated directly. A nonlinear interpolant
        (pchip) of rotated coordinates depends on the rotation; of the rows themselves it
        does not (for ``"linear"`` the two agree to rounding)."""
        build = lookup(SCORE_INTERPOLATIONS, self.interpolation, "score interpolation")
        if self.keeps_every_component:
            return build(w, self.mean_ + s @ self.components_)(q)
        return self.mean_ + build(w, s)(q) @ self.components_

    def predict(self, wavelengths_nm, *, return_repaired: bool = False):
        """Cumulative profiles (q, m) at wavelengths (q,) inside the training range.

        The scores are interpolated across wavelength (:attr:`interpolation`) and mapped
        back; when no component was dropped (:attr:`keeps_every_component`) the
        representation's rows are interpolated directly instead, so the prediction does not
        depend on the rotation PCA chose. Vectorised: one call handles any number of
        wavelengths without a Python loop.

        Parameters
        ----------
        wavelengths_nm : float or array_like, shape (q,)
        return_repaired : bool, optional
            Also return the (q,) boolean array of :meth:`inverse_transform`.

        Returns
        -------
        ndarray, shape (q, m)
            Valid profiles: non-negative fractions, non-decreasing, last exactly 1.0.

        Raises
        ------
        WavelengthError
            If a wavelength is NaN or outside the training range.
        """
        self._check_fitted()
        if not self.keeps_every_component:
            return self.inverse_transform(self.predict_scores(wavelengths_nm),
                                          return_repaired=return_repaired)
        q = self._check_query(wavelengths_nm)
        if q.size == 0:
            x = np.empty((0, self.mean_.size))
        else:
            if getattr(self, "_x_interpolant", None) is None:
                build = lookup(SCORE_INTERPOLATIONS, self.interpolation, "score interpolation")
                self._x_interpolant = build(self.wavelengths_nm_,
                                            self.mean_ + self.scores_ @ self.components_)
            x = self._x_interpolant(q)
        cum, repaired = REPRESENTATIONS[self.representation].inverse(x, float(self.pseudocount))
        return (cum, repaired) if return_repaired else cum

    def estimated_error_pct(self, wavelengths_nm) -> np.ndarray:
        """Estimated RMS bin-fraction error (pp) of :meth:`predict` at wavelengths (q,).

        At a training wavelength the estimate is the model's own reconstruction error there
        (within the data's resolution). Inside a gap ``[w_i, w_(i+1)]`` of width ``h``, at
        the fraction ``t`` across it, it is that reconstruction error interpolated across
        the gap plus the interpolation error scaled from the leave-one-out error ``L_e`` of
        the gap's interior ends ``e`` (the larger of the two)::

            L_e * t (1 - t) h^2 / (h1_e h2_e)

        with ``h1_e``, ``h2_e`` the gaps on either side of ``e``. Held out, ``e`` was
        predicted across ``h1_e + h2_e``, at the fraction ``h1_e / (h1_e + h2_e)``; an
        interpolation error that grows as the square of the gap (linear interpolation of a
        smooth curve errs by ``f'' t (1 - t) h^2 / 2``) scales that error to this gap and
        this ``t``. The unscaled leave-one-out error, used before, is 4 to 10 times the
        error actually made (dense Mie spectra subsampled every 50-150 nm); scaled, the
        estimate covers the actual error at 86 % of the wavelengths with a median of 1.5
        times it (``scripts/calibrate_error_estimate.py``; ``tests/test_spectral.py``
        checks the coverage on spectra of another family).

        A gap with no interior end (a tissue with two wavelengths), or a model fitted with
        ``cross_validate=False``, gives NaN: no estimate. When only some interior wavelengths
        were held out (``cross_validate=N``), every other interior wavelength takes the value
        of the nearest held-out one.
        """
        self._check_fitted()
        q = self._check_query(wavelengths_nm)
        w = self.wavelengths_nm_
        loo = np.full(w.size, np.nan)
        if self.loo_wavelengths_nm_.size:
            idx = np.searchsorted(w, self.loo_wavelengths_nm_)
            loo[idx] = self.loo_rms_pct_
            if idx.size < w.size - 2:  # subsampled: nearest held-out value inside
                inner = np.arange(1, w.size - 1)
                near = np.abs(w[inner][:, None] - w[idx][None, :]).argmin(axis=1)
                loo[inner] = self.loo_rms_pct_[near]
        i, t = bracket(w, q)
        h = w[i + 1] - w[i]
        # Each node's leave-one-out error per unit of h1 h2 (NaN at the ends: no estimate).
        gaps = np.diff(w)
        per = np.full(w.size, np.nan)
        if w.size > 2:
            per[1:-1] = loo[1:-1] / (gaps[:-1] * gaps[1:])
        scale = np.fmax(per[i], per[i + 1])  # NaN only if neither end has one
        floor = (1.0 - t) * self.training_rms_pct_[i] + t * self.training_rms_pct_[i + 1]
        out = floor + scale * t * (1.0 - t) * h * h
        at = np.clip(np.searchsorted(w, q), 0, w.size - 1)
        return np.where(w[at] == q, self.training_rms_pct_[at], out)

    # -- storage ----------------------------------------------------------------------
    def to_state(self) -> dict:
        """The fitted model as a plain dict of numpy arrays and scalars (for HDF5).

        Keys: ``state_version``, ``representation``, ``interpolation``, ``n_components``
        (the hyperparameter: int or "auto"), ``n_components_``, ``pseudocount``,
        ``tol_pct``, ``wavelengths_nm`` (n,), ``mean`` (m,), ``components`` (k, m),
        ``scores`` (n, k), ``explained_variance`` (k,), ``explained_variance_ratio`` (k,),
        ``reconstruction_error_pct``, ``n_repaired``, ``training_rms_pct`` (n,),
        ``profile_error_pct`` (n,), ``loo_wavelengths_nm`` (j,), ``loo_rms_pct`` (j,),
        ``loo_summary_pct``.
        """
        self._check_fitted()
        return {
            "state_version": STATE_VERSION,
            "representation": str(self.representation),
            "interpolation": str(self.interpolation),
            "n_components": self.n_components if self.n_components == "auto" else int(self.n_components),
            "n_components_": int(self.n_components_),
            "pseudocount": float(self.pseudocount),
            "tol_pct": float(self.tol_pct),
            "wavelengths_nm": self.wavelengths_nm_.copy(),
            "mean": self.mean_.copy(),
            "components": self.components_.copy(),
            "scores": self.scores_.copy(),
            "explained_variance": self.explained_variance_.copy(),
            "explained_variance_ratio": self.explained_variance_ratio_.copy(),
            "reconstruction_error_pct": float(self.reconstruction_error_pct_),
            "n_repaired": int(self.n_repaired_),
            "training_rms_pct": self.training_rms_pct_.copy(),
            "profile_error_pct": self.profile_error_pct_.copy(),
            "loo_wavelengths_nm": self.loo_wavelengths_nm_.copy(),
            "loo_rms_pct": self.loo_rms_pct_.copy(),
            "loo_summary_pct": float(self.loo_summary_pct_),
        }

    #: Rows reconstructed at a time by :meth:`storage_state`'s check.
    _STORAGE_ROWS = 4096

    def storage_state(self, read_rows: Callable) -> dict:
        """:meth:`to_state` in the precision the tolerance needs, for a model stored alone.

        The components, mean and scores are stored in float32 when the model made of those
        rounded numbers still reconstructs every training profile within ``tol_pct``
        (checked on the rounded numbers, every row, as the fit checks its own); otherwise
        in float64. Then the scores are tried as a cubic B-spline across wavelength
        (:func:`phasedb.spectral.smooth_scores.encode`: knots added where a profile is
        beyond the tolerance, coefficients in the same precision, checked on the decoded
        scores with the stored components and mean); the spline is kept only if every
        profile is within ``tol_pct`` and its block is smaller in the file than the scores
        it replaces, and the model's ``scores`` are then exactly the decoded ones. The
        per-profile errors are those of the model stored (recomputed after the rounding
        and the spline), and they and the leave-one-out errors are recorded in float32
        rounded up, so that a recorded error never understates the float64 one.
        ``state["storage"]`` says what was chosen: ``precision`` ("float32" or "float64"),
        ``arrays`` (those stored in it), ``errors`` ("float32, rounded up"),
        ``max_error_pct`` (of the stored model, over the training profiles), ``tol_pct``
        and ``scores``: ``kind`` ("cubic B-spline" or "array"), ``bytes`` (of the scores
        as stored), ``array_bytes`` (of the scores as an array in that precision), and for
        a spline ``knots``, ``coefficients`` (per component) and ``passes``, else
        ``spline`` (one line: why no spline was kept).

        Parameters
        ----------
        read_rows : callable
            ``read_rows(start, stop) -> (stop - start, m)``: the training profiles'
            cumulatives, rows in wavelength order (read a block of
            :attr:`_STORAGE_ROWS` at a time; the spline's search reads them once a pass).

        Returns
        -------
        dict
            With the spline: also ``scores_spline`` (the block of
            :func:`phasedb.measured.score_spline.make_block`), which the database writes in
            place of ``scores``.
        """
        state = self.to_state()
        tol = float(self.tol_pct)
        rounded = {k: state[k].astype(np.float32) for k in ("components", "mean", "scores")}
        err, rms_pct, repaired = self._stored_errors(
            read_rows, *(rounded[k].astype(np.float64) for k in ("mean", "components", "scores")))
        single = bool(np.max(err, initial=0.0) <= tol)
        if single:
            state.update(rounded)
            state["profile_error_pct"], state["training_rms_pct"] = err, rms_pct
            state["n_repaired"] = repaired
        dtype = np.float32 if single else np.float64
        mean, components = (state[k].astype(np.float64) for k in ("mean", "components"))
        array_bytes = state_bytes({"scores": state["scores"]})
        spline = smooth_scores.encode(
            state["wavelengths_nm"], self.scores_,
            lambda s: self._stored_errors(read_rows, mean, components, s), tol, dtype,
            lambda b: state_bytes({"scores_spline": b}), array_bytes)
        arrays = ["components", "mean", "scores"]
        if spline.block is not None:
            block = spline.block
            state["scores"], state["scores_spline"] = spline.scores, block
            (state["profile_error_pct"], state["training_rms_pct"],
             state["n_repaired"]) = spline.checked
            arrays[-1] = "scores_spline"
            scores = {"kind": "cubic B-spline", "bytes": state_bytes({"scores_spline": block}),
                      "array_bytes": array_bytes, "knots": int(block["knot_index"].size),
                      "coefficients": int(block["coefficients"].shape[0]),
                      "passes": int(spline.passes)}
        else:
            scores = {"kind": "array", "bytes": array_bytes, "array_bytes": array_bytes,
                      "spline": spline.why}
        for key in ("profile_error_pct", "training_rms_pct", "loo_rms_pct"):
            state[key] = _float32_up(state[key])
        state["reconstruction_error_pct"] = float(np.max(state["profile_error_pct"], initial=0.0))
        state["storage"] = {
            "precision": "float32" if single else "float64",
            "arrays": arrays,
            "errors": "float32, rounded up",
            "max_error_pct": state["reconstruction_error_pct"],
            "tol_pct": tol,
            "scores": scores,
        }
        return state

    def _stored_errors(self, read_rows, mean, components, scores):
        """Per-profile largest cumulative error and RMS bin error (pp) of the model with
        these arrays, and the count of repaired reconstructions, block by block."""
        n = scores.shape[0]
        inverse = REPRESENTATIONS[self.representation].inverse
        eps = float(self.pseudocount)
        err, rms_pct, repaired = np.empty(n), np.empty(n), 0
        for a in range(0, n, self._STORAGE_ROWS):
            b = min(n, a + self._STORAGE_ROWS)
            c = np.asarray(read_rows(a, b), dtype=np.float64)
            rec, rep = inverse(mean + scores[a:b] @ components, eps)
            err[a:b] = 100.0 * np.max(np.abs(rec - c), axis=1)
            rms_pct[a:b] = rms_bin_error_pct(rec, c)
            repaired += int(np.count_nonzero(rep))
        return err, rms_pct, repaired

    @classmethod
    def from_state(cls, state: Mapping) -> "SpectralPCA":
        """Rebuild a fitted model from :meth:`to_state`'s dict (as read back from HDF5).

        Raises
        ------
        ParameterError
            If a key is missing, a name is not in its registry, or shapes disagree.
        """
        required = ("representation", "interpolation", "n_components", "pseudocount",
                    "tol_pct", "wavelengths_nm", "mean", "components", "scores",
                    "explained_variance")
        missing = [k for k in required if k not in state]
        if missing:
            raise ParameterError(f"spectral model state lacks {', '.join(missing)}")
        version = int(state.get("state_version", STATE_VERSION))
        if version > STATE_VERSION:
            raise ParameterError(
                f"spectral model state version {version} is newer than this phasedb "
                f"understands ({STATE_VERSION}); upgrade phasedb"
            )

        def text(v):
            if isinstance(v, bytes):
                return v.decode()
            if isinstance(v, np.ndarray) and v.shape == ():
                return text(v.item())
            return v

        n_comp = text(state["n_components"])
        if not isinstance(n_comp, str):
            n_comp = int(n_comp)
        model = cls(
            n_components=n_comp,
            representation=str(text(state["representation"])),
            interpolation=str(text(state["interpolation"])),
            pseudocount=float(state["pseudocount"]),
            tol_pct=float(state["tol_pct"]),
            cross_validate=bool(np.size(state.get("loo_wavelengths_nm", ())) > 0),
        )
        model._check_params()
        w = np.asarray(state["wavelengths_nm"], dtype=np.float64)
        mean = np.asarray(state["mean"], dtype=np.float64)
        comps = np.asarray(state["components"], dtype=np.float64)
        scores = np.asarray(state["scores"], dtype=np.float64)
        ev = np.asarray(state["explained_variance"], dtype=np.float64)
        evr = np.asarray(state.get("explained_variance_ratio", np.full(ev.shape, np.nan)), float)
        n, m = w.size, mean.size
        k = comps.shape[0] if comps.ndim == 2 else -1
        ok = (w.ndim == 1 and n >= 2 and np.all(np.diff(w) > 0) and mean.ndim == 1
              and comps.shape == (k, m) and k >= 1 and scores.shape == (n, k)
              and ev.shape == (k,) and evr.shape == (k,))
        if not ok:
            raise ParameterError(
                "spectral model state has inconsistent shapes: wavelengths "
                f"{w.shape}, mean {mean.shape}, components {comps.shape}, scores "
                f"{scores.shape}, explained_variance {ev.shape}"
            )
        if not all(np.all(np.isfinite(a)) for a in (w, mean, comps, scores, ev)):
            raise ParameterError("spectral model state holds non-finite numbers")
        model._set_state(wavelengths_nm=w, mean=mean, components=comps, scores=scores,
                         explained_variance=ev, explained_variance_ratio=evr)
        def errors(key, shape):
            # Every error the fit records is a finite percentage >= 0; a file written before
            # an error was recorded lacks its key (unknown: NaN). A stored NaN, infinity or
            # negative value would be reported as "no estimate" or as a negative error.
            if key not in state:
                return np.full(shape, np.nan)
            a = np.asarray(state[key], dtype=np.float64)
            if a.size != int(np.prod(shape)) or not np.all(np.isfinite(a)) or np.any(a < 0):
                raise ParameterError(
                    f"spectral model state: {key} is not {int(np.prod(shape))} finite "
                    "percentages >= 0"
                )
            return a.reshape(shape)

        model.reconstruction_error_pct_ = float(errors("reconstruction_error_pct", ()))
        n_repaired = state.get("n_repaired", 0)
        if isinstance(n_repaired, (bool, np.bool_)) or not isinstance(n_repaired, (int, np.integer)) \
                or not 0 <= n_repaired <= n:
            raise ParameterError(f"spectral model state: n_repaired = {n_repaired!r} is not a "
                                 f"count of at most {n} profiles")
        model.n_repaired_ = int(n_repaired)
        model.training_rms_pct_ = errors("training_rms_pct", (n,))
        model.profile_error_pct_ = errors("profile_error_pct", (n,))
        model.loo_wavelengths_nm_ = np.asarray(state.get("loo_wavelengths_nm", ()), float).ravel()
        if model.loo_wavelengths_nm_.size and "loo_rms_pct" not in state:
            raise ParameterError("spectral model state: loo_wavelengths_nm without loo_rms_pct")
        model.loo_rms_pct_ = errors("loo_rms_pct", (model.loo_wavelengths_nm_.size,))
        if not np.all(np.isin(model.loo_wavelengths_nm_, w)):
            raise ParameterError(
                "spectral model state: loo_wavelengths_nm and loo_rms_pct disagree with "
                "each other or with the training wavelengths"
            )
        model.loo_summary_pct_ = rms(model.loo_rms_pct_)
        storage = state.get("storage")
        model.storage_ = dict(storage) if isinstance(storage, Mapping) else {
            "precision": "float64", "arrays": ["components", "mean", "scores"],
            "errors": "float64"}
        return model

    # -- out of core ------------------------------------------------------------------
    def fit_batches(self, wavelengths_nm, batches: Callable, *, max_components: int = 50):
        """Fit out of core with ``sklearn.decomposition.IncrementalPCA``.

        For spectra too large to hold in memory (for example read chunk by chunk from
        HDF5). Two passes over the data, one batch in memory at a time: ``partial_fit`` on
        each batch, then the scores and the reconstruction error of every candidate number
        of components (for ``n_components="auto"``). No cross-validation is run
        (``loo_*`` stay empty).

        Parameters
        ----------
        wavelengths_nm : array_like, shape (n,)
            Strictly increasing; the order of the rows the batches deliver.
        batches : callable
            ``batches()`` returns a fresh iterable of cumulative arrays (b_i, m) whose rows
            follow ``wavelengths_nm``; it is called twice. Every batch needs at least as
            many rows as components computed (an IncrementalPCA requirement).
        max_components : int, optional
            Largest number of components considered (and computed), default 50.

        Returns
        -------
        self
        """
        from sklearn.decomposition import IncrementalPCA

        w, k_cap, request = self._check_batch_fit(wavelengths_nm, max_components)
        rep, eps, _ = self._check_params()
        n = w.size
        ipca = IncrementalPCA(n_components=k_cap)
        rows = 0
        for b in batches():
            b = np.asarray(b, dtype=np.float64)
            ipca.partial_fit(rep.forward(b, eps))
            rows += b.shape[0]
        if rows != n:
            raise ParameterError(f"batches delivered {rows} rows for {n} wavelengths")
        self._set_state(wavelengths_nm=w, mean=ipca.mean_, components=ipca.components_,
                        scores=np.empty((n, k_cap)), explained_variance=ipca.explained_variance_,
                        explained_variance_ratio=ipca.explained_variance_ratio_)
        parts = [block_errors(b, ipca.mean_, ipca.components_, self.representation,
                              float(self.pseudocount)) for b in batches()]
        return self.finish_batch_fit(parts, request)

    def fit_dask(self, wavelengths_nm, read_rows, bounds, n_bins: int, *, client=None,
                 max_components: int = 50) -> "SpectralPCA":
        """Fit on dask: exact SVD of the row blocks by TSQR, then the errors per block.

        For databases too large for one machine. Each block of rows is read where it is
        computed (``read_rows`` runs on the workers), forward-transformed, centred and
        decomposed by ``dask.array.linalg.svd`` (tall-and-skinny QR: exact, not
        randomised, so the components equal the in-memory fit's to rounding, up to sign).
        A second pass computes every block's scores and reconstruction errors
        (:func:`block_errors`) and the fewest components within ``tol_pct`` are kept, as in
        :meth:`fit_batches`. No cross-validation is run.

        Parameters
        ----------
        wavelengths_nm : array_like, shape (n,)
            Strictly increasing; the order of the rows.
        read_rows : callable
            ``read_rows(start, stop) -> (stop - start, m)`` valid cumulative rows; picklable
            (for example :class:`phasedb.measured.dense.DenseTissue`).
        bounds : sequence of (int, int)
            Consecutive row ranges covering ``0..n`` (the blocks).
        n_bins : int
            ``m``.
        client : distributed.Client, optional
            Where to compute; default: dask's current scheduler.
        max_components : int, optional
            Largest number of components considered, default 50.

        Returns
        -------
        self
        """
        import dask
        import dask.array as da

        w, k_cap, request = self._check_batch_fit(wavelengths_nm, max_components)
        rep, eps, _ = self._check_params()
        bounds = [(int(a), int(b)) for a, b in bounds]
        if not bounds or bounds[0][0] != 0 or bounds[-1][1] != w.size or any(
                b0[1] != b1[0] for b0, b1 in zip(bounds, bounds[1:])):
            raise ParameterError(f"bounds must cover rows 0..{w.size} consecutively, got {bounds}")
        k_cap = min(k_cap, int(n_bins))
        forward = dask.delayed(_forward_rows, pure=True)
        x = da.concatenate([
            da.from_delayed(forward(read_rows, a, b, rep.name, eps), shape=(b - a, int(n_bins)),
                            dtype=np.float64)
            for a, b in bounds
        ])
        mean = x.mean(axis=0)
        _, sv, vt = da.linalg.svd(x - mean)
        compute = client.compute if client is not None else None
        if compute is not None:
            mean, sv, vt = client.gather(client.compute([mean, sv, vt]))
        else:
            mean, sv, vt = dask.compute(mean, sv, vt)
        var = sv**2 / (w.size - 1)
        total = var.sum()
        self._set_state(wavelengths_nm=w, mean=mean, components=vt[:k_cap],
                        scores=np.empty((w.size, k_cap)), explained_variance=var[:k_cap],
                        explained_variance_ratio=var[:k_cap] / total if total > 0 else var[:k_cap])
        errors = dask.delayed(_read_block_errors, pure=True)
        tasks = [errors(read_rows, a, b, self.mean_, self.components_, rep.name, eps)
                 for a, b in bounds]
        if client is not None:
            parts = client.gather(client.compute(tasks))
        else:
            parts = list(dask.compute(*tasks))
        return self.finish_batch_fit(parts, request)

    def _check_batch_fit(self, wavelengths_nm, max_components):
        """Wavelengths (n,), the number of components to compute and the request."""
        self._check_params()
        w = np.asarray(wavelengths_nm, dtype=np.float64)
        if w.ndim != 1 or w.size < 2 or not np.all(np.diff(w) > 0):
            raise ParameterError("wavelengths_nm must be 1-d, strictly increasing, n >= 2")
        n = w.size
        if isinstance(max_components, bool) or not isinstance(max_components, (int, np.integer)) \
                or max_components < 1:
            raise ParameterError(
                f"max_components must be a positive integer, got {max_components!r}")
        k_cap = int(min(max_components, n - 1))
        request = self.n_components
        if request != "auto":
            request = _check_n_components(request, n - 1, n, -1)
            k_cap = request
        return w, k_cap, request

    def finish_batch_fit(self, parts, request) -> "SpectralPCA":
        """Choose the components and record the errors from :func:`block_errors` per batch.

        ``parts`` are the results of :func:`block_errors` for consecutive row blocks, in
        wavelength order, on the state set before (mean, all candidate components).
        """
        _, _, tol = self._check_params()
        scores = np.concatenate([p["scores"] for p in parts])
        worst = np.max(np.stack([p["worst"] for p in parts]), axis=0)  # (k_cap,)
        rms_rows = np.concatenate([p["rms_pct"] for p in parts])
        max_rows = np.concatenate([p["max_pct"] for p in parts])
        repaired = np.concatenate([p["repaired"] for p in parts])
        if scores.shape[0] != self.wavelengths_nm_.size:
            raise ParameterError(
                f"batches delivered {scores.shape[0]} rows for {self.wavelengths_nm_.size} "
                "wavelengths")
        self.scores_ = scores
        self._interpolant = None
        self._x_interpolant = None
        if request == "auto":
            within = np.nonzero(100.0 * worst <= tol)[0]
            k = int(within[0]) + 1 if within.size else worst.size
        else:
            k = request
        self._truncate(k)
        self.reconstruction_error_pct_ = float(100.0 * worst[k - 1])
        self.training_rms_pct_ = rms_rows[:, k - 1].copy()
        self.profile_error_pct_ = max_rows[:, k - 1].copy()
        # Counted per block: reconstructing every row at once would cost the whole data's memory.
        self.n_repaired_ = int(np.count_nonzero(repaired[:, k - 1]))
        self.loo_wavelengths_nm_ = np.empty(0)
        self.loo_rms_pct_ = np.empty(0)
        self.loo_summary_pct_ = math.nan
        return self


def _forward_rows(read_rows, start, stop, representation, pseudocount):
    """The representation of rows ``start:stop`` (a dask task)."""
    return REPRESENTATIONS[representation].forward(read_rows(start, stop), pseudocount)


def _read_block_errors(read_rows, start, stop, mean, components, representation, pseudocount):
    """:func:`block_errors` of rows ``start:stop`` (a dask task)."""
    return block_errors(read_rows(start, stop), mean, components, representation, pseudocount)


def block_errors(cumulative, mean, components, representation: str, pseudocount: float) -> dict:
    """Scores and reconstruction errors of one block of rows, for every candidate k.

    The second pass of an out-of-core or distributed fit: one block in memory at a time.

    Parameters
    ----------
    cumulative : array_like, shape (b, m)
        Valid cumulative profiles.
    mean : ndarray, shape (m,)
    components : ndarray, shape (k, m)
        Candidate components, orthonormal rows, most important first.
    representation, pseudocount
        As :class:`SpectralPCA`.

    Returns
    -------
    dict
        ``scores`` (b, k); ``worst`` (k,): largest absolute cumulative error over the block
        with the first 1..k components (fraction); ``rms_pct`` and ``max_pct`` (b, k): each
        row's RMS bin-fraction error and largest absolute cumulative error, pp; ``repaired``
        (b, k): whether the reconstruction needed a repair (see :data:`REPRESENTATIONS`).
    """
    rep = REPRESENTATIONS[representation]
    c = np.asarray(cumulative, dtype=np.float64)
    s = (rep.forward(c, pseudocount) - mean) @ components.T
    k_cap = components.shape[0]
    worst = np.zeros(k_cap)
    rms_rows = np.empty((c.shape[0], k_cap))
    max_rows = np.empty((c.shape[0], k_cap))
    repaired = np.empty((c.shape[0], k_cap), dtype=bool)
    x = np.broadcast_to(mean, c.shape).copy()
    for k in range(k_cap):
        x += s[:, k:k + 1] * components[k]
        rec, repaired[:, k] = rep.inverse(x, pseudocount)
        err = np.max(np.abs(rec - c), axis=1)
        worst[k] = float(err.max()) if err.size else 0.0
        max_rows[:, k] = 100.0 * err
        rms_rows[:, k] = rms_bin_error_pct(rec, c)
    return {"scores": s, "worst": worst, "rms_pct": rms_rows, "max_pct": max_rows,
            "repaired": repaired}


def _fold_params(pca_params, n_train: int, n_bins: int) -> dict:
    """A fold's hyperparameters: no nested cross-validation, ``n_components`` capped."""
    params = dict(pca_params or {})
    params["cross_validate"] = False
    k = params.get("n_components", "auto")
    if k != "auto":
        params["n_components"] = int(min(k, n_train - 1, n_bins))
    return params


def pca_predictor(train_w, train_c, query_w, *, pca_params, **_):
    """A :class:`SpectralPCA` fitted to the training wavelengths, predicting ``query_w``.

    ``n_components`` is capped per fold (a fold has one wavelength fewer).
    """
    params = _fold_params(pca_params, train_w.size, train_c.shape[1])
    return _estimator()(**params).fit(train_w, train_c).predict(query_w)


def holdout_rms_pct(wavelengths_nm, cumulative, predict, held_out, **context) -> np.ndarray:
    """RMS bin error (pp) of ``predict`` at each held-out wavelength, fitted to the others.

    Parameters
    ----------
    wavelengths_nm : ndarray, shape (n,)
    cumulative : ndarray, shape (n, m)
    predict : callable
        ``predict(train_w (n-1,), train_c (n-1, m), query_w (1,), **context) -> (1, m)``.
    held_out : sequence of int
        The rows to hold out, one fold each.

    Returns
    -------
    ndarray, shape (len(held_out),)
    """
    n = wavelengths_nm.size
    out = np.empty(len(held_out))
    for k, i in enumerate(held_out):
        keep = np.arange(n) != i
        pred = predict(wavelengths_nm[keep], cumulative[keep], wavelengths_nm[i:i + 1], **context)
        out[k] = float(rms_bin_error_pct(pred[0], cumulative[i]))
    return out


# -- the class, made on first use ----------------------------------------------------------
@functools.lru_cache(maxsize=None)
def _estimator() -> type:
    """``SpectralPCA``: :class:`SpectralModel` on scikit-learn's ``BaseEstimator``, made once
    (and kept in this module's namespace, where pickle and later lookups find it)."""
    from sklearn.base import BaseEstimator

    def set_params(self, **params) -> "SpectralPCA":
        """Set hyperparameters (scikit-learn's ``set_params``); an unknown name is refused
        in one line that lists the valid ones."""
        names = self._get_param_names()
        for k in params:
            if k not in names:
                raise unknown_name_error("SpectralPCA parameter", k, names)
        return BaseEstimator.set_params(self, **params)

    # get_params, clone and repr come from BaseEstimator
    cls = type("SpectralPCA", (SpectralModel, BaseEstimator),
               {"__module__": __name__, "__qualname__": "SpectralPCA",
                "__doc__": SpectralModel.__doc__, "set_params": set_params})
    globals()["SpectralPCA"] = cls
    return cls


def as_estimator(model: SpectralModel) -> "SpectralPCA":
    """The same fitted model with scikit-learn's protocol: a :class:`SpectralPCA` holding
    ``model``'s hyperparameters and fitted arrays (shared, not copied; nothing is refitted)."""
    cls = _estimator()
    if isinstance(model, cls):
        return model
    if type(model) is not SpectralModel:
        raise TypeError(f"as_estimator takes a SpectralModel, got {type(model).__name__}")
    est = object.__new__(cls)
    est.__dict__.update(model.__dict__)
    return est


def __getattr__(name: str):
    # PEP 562: only a missing module attribute comes here; SpectralPCA, once made, is found
    # in the namespace directly.
    if name == "SpectralPCA":
        return _estimator()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
