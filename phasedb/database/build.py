"""Building a database's contents from validated profiles: grouping, checks, provenance, models.

:func:`build_contents` groups measured profiles by tissue (after any exclusions), checks that
each tissue has one measurement per wavelength and one set of angular bins, collects each
tissue's provenance from its files' headers, and fits the spectral model that the database
stores beside the raw profiles (``store="both"``) or instead of them (``store="model"``:
lossy, each profile's reconstruction error recorded in the model).
:func:`dense_records` does the same for the tissues of dense HDF5 files
(:mod:`phasedb.measured.dense`): in memory, or out of core in chunks of rows
(``IncrementalPCA``), or on a dask cluster (exact TSQR).
"""

from __future__ import annotations

import re
from typing import Sequence

import numpy as np

from .. import __version__
from ..foundation.errors import DataFileError, ParameterError
from ..measured.dense import DenseTissue, chunk_bounds
from ..measured.profile import PROFILE_INTERPRETATION, Profile
from ..measured.store import STORE_MODES, DatabaseContents, TissueRecord
from ..spectral.pca import SpectralPCA

__all__ = ["build_contents", "dense_records", "model_params", "SPECTRAL_MODEL",
           "SPECTRAL_PARAMS", "WAVELENGTH_MATCH_NM", "MAX_LOO_FOLDS", "MAX_COMPONENTS"]

#: Wavelengths closer than this (nm) are the same wavelength.
WAVELENGTH_MATCH_NM = 1e-9

#: Name of the spectral model in each tissue's ``models/`` group, and the hyperparameters
#: it is built with (see :class:`phasedb.spectral.SpectralPCA`): the fewest components that
#: reproduce every measurement within its resolution, on the centred log-ratio of the bin
#: fractions, scores interpolated by monotone cubic (PCHIP), with leave-one-out estimates.
SPECTRAL_MODEL = "spectral"
SPECTRAL_PARAMS = dict(n_components="auto", representation="clr", interpolation="pchip",
                       pseudocount=5e-4, tol_pct=0.05, cross_validate=True)

#: Dense spectra hold out at most this many interior wavelengths at build time (evenly
#: spaced): each is one more fit, and hundreds would dominate the build.
MAX_LOO_FOLDS = 32

#: Most components an out-of-core or distributed fit computes (and considers).
MAX_COMPONENTS = 50


def model_params(n_wavelengths: int, tolerance_pct=None) -> dict:
    """The spectral model's hyperparameters for a tissue of ``n_wavelengths``.

    :data:`SPECTRAL_PARAMS`, with ``tol_pct`` set to ``tolerance_pct`` when given (the
    largest cumulative error, pp, allowed of any stored profile's reconstruction) and the
    leave-one-out folds capped at :data:`MAX_LOO_FOLDS`.
    """
    params = dict(SPECTRAL_PARAMS)
    if tolerance_pct is not None:
        tol = _check_tolerance(tolerance_pct)
        params["tol_pct"] = tol
    if n_wavelengths - 2 > MAX_LOO_FOLDS:
        params["cross_validate"] = MAX_LOO_FOLDS
    return params


def _check_tolerance(tolerance_pct) -> float:
    try:
        tol = float(tolerance_pct)
    except (TypeError, ValueError):
        tol = float("nan")
    if not (np.isfinite(tol) and 0 < tol <= 100):
        raise ParameterError(
            f"--model-tolerance-pp must be a number of percentage points in (0, 100], got "
            f"{tolerance_pct!r} (e.g. 0.05, half the shipped data's resolution)"
        )
    return tol


def _check_store(store: str) -> str:
    if store not in STORE_MODES:
        raise ParameterError(f"--store must be one of {', '.join(STORE_MODES)}, got {store!r}")
    return store


def _check_met(name: str, model: SpectralPCA, tol: float, why: str) -> None:
    if model.reconstruction_error_pct_ > tol:
        raise ParameterError(
            f"--model-tolerance-pp {tol:g}: the best model of {name!r} ({model.n_components_} "
            f"components{why}) reconstructs its profiles within "
            f"{model.reconstruction_error_pct_:.3g} pp only; raise the tolerance"
        )


def _citation(header: str) -> str:
    """The first paragraph of a file's comment header, up to the first line ending in '.'."""
    lines = []
    for line in header.splitlines():
        lines.append(line.strip())
        if line.rstrip().endswith("."):
            break
    return " ".join(lines)


_DOI = re.compile(r"\b10\.\d{4,9}/[^\s,;]+")


def build_contents(profiles: Sequence[Profile], *, exclude: Sequence = (), source_hash: str = "",
                   tolerance_pct=None, store: str = "both", dense: Sequence = ()) -> DatabaseContents:
    """Group measured profiles by tissue into the contents of a database.

    Parameters
    ----------
    profiles : sequence of Profile
        Measured profiles, from one or more files.
    exclude : sequence of (str, float)
        (tissue, wavelength_nm) pairs to leave out; each must match a profile.
    source_hash : str
        Recorded in the database (see :meth:`PhaseDB.build`).
    tolerance_pct : float, optional
        The spectral model keeps the fewest components that reconstruct every profile's
        cumulative within this many percentage points (default 0.05).
    store : {"both", "model"}
        Keep the raw profiles beside the model, or the model only (tissues measured at one
        wavelength have no model and keep their profile).
    dense : sequence of TissueRecord
        Records already built by :func:`dense_records`, added to those of ``profiles``.

    Raises
    ------
    DataFileError
        Two files measure the same (tissue, wavelength), a tissue's files use different
        angular bins, or an exclusion matches nothing.
    ParameterError
        ``tolerance_pct`` or ``store`` is invalid, or no model meets the tolerance.
    """
    _check_store(store)
    dense = dict(dense)
    for tissue, nm in exclude:
        if tissue in dense:
            raise ParameterError(
                f"--exclude {tissue}:{nm:g} names a tissue of an HDF5 file; exclusions apply to "
                "CSV measurements only (leave the row out of the HDF5 file instead)"
            )
    tissues = {}
    if profiles or not dense or exclude:
        by_tissue = _group_by_tissue(profiles, exclude)
        tissues = {name: _tissue_record(name, group, tolerance_pct, store)
                   for name, group in by_tissue.items()}
    for name, rec in dense.items():
        if name in tissues:
            raise DataFileError(
                f"tissue {name!r} is in a CSV file and in an HDF5 file; keep one, or rename it"
            )
        tissues[name] = rec
    return DatabaseContents(
        tissues=tissues, source_hash=source_hash, created_by=f"phasedb {__version__}"
    )


def _group_by_tissue(profiles: Sequence[Profile], exclude: Sequence) -> dict:
    """The profiles left after ``exclude``, by tissue, sorted by wavelength and checked."""
    excluded = set()
    for tissue, nm in exclude:
        hit = [p for p in profiles if p.tissue == tissue and abs(p.wavelength_nm - nm) <= WAVELENGTH_MATCH_NM]
        if not hit:
            have = sorted({(p.tissue, p.wavelength_nm) for p in profiles})
            listing = ", ".join(f"{t}:{w:g}" for t, w in have)
            raise DataFileError(
                f"--exclude {tissue}:{nm:g} matches no measurement; measured are {listing}"
            )
        excluded.update(id(p) for p in hit)
    by_tissue: dict[str, list[Profile]] = {}
    for p in profiles:
        if id(p) not in excluded:
            by_tissue.setdefault(p.tissue, []).append(p)
    if not by_tissue:
        raise DataFileError("nothing left to build: every measurement was excluded")
    for name, group in by_tissue.items():
        group.sort(key=lambda p: p.wavelength_nm)
        _check_group(name, group)
    return by_tissue


def _check_group(name: str, group: list) -> None:
    """One measurement per wavelength, and one set of angular bins, per tissue."""
    for a, b in zip(group, group[1:]):
        if b.wavelength_nm - a.wavelength_nm <= WAVELENGTH_MATCH_NM:
            raise DataFileError(
                f"{name} at {a.wavelength_nm:g} nm is measured twice (in "
                f"{a.provenance.get('file')} and {b.provenance.get('file')}); keep one, "
                "or leave one out with --exclude"
            )
    ref = group[0]
    for p in group[1:]:
        # Profiles read from one file share one read-only array of angles.
        if p.theta_upper_deg is not ref.theta_upper_deg and not np.array_equal(
                p.theta_upper_deg, ref.theta_upper_deg):
            raise DataFileError(
                f"{name} at {p.wavelength_nm:g} nm ({p.provenance.get('file')}) uses angular "
                f"bins {p.theta_upper_deg.tolist()} deg, but {ref.wavelength_nm:g} nm "
                f"({ref.provenance.get('file')}) uses {ref.theta_upper_deg.tolist()}; "
                "one tissue needs one set of bins (resample, or name the tissue differently)"
            )


def _provenance(group: list) -> dict:
    """A tissue's provenance from its profiles' files: citation, header, hashes, resolution."""
    headers = []
    for p in group:
        h = p.provenance.get("header", "")
        if h not in headers:
            headers.append(h)
    header = "\n\n".join(headers)
    provenance = {
        "citation": " | ".join(_citation(h) for h in headers),
        "header": header,
        "files": sorted({p.provenance.get("file", "") for p in group}),
        "sha256": sorted({p.provenance.get("sha256", "") for p in group}),
        "resolution_pct": max(p.provenance.get("resolution_pct", 0.0) for p in group),
        "quantity": "cumulative fraction of transmitted radiation within theta, over solid angle",
        "interpretation": PROFILE_INTERPRETATION,
    }
    dois = sorted(set(_DOI.findall(header)))
    if dois:
        provenance["doi"] = dois
    return provenance


def _tissue_record(name: str, group: list, tolerance_pct=None, store="both") -> TissueRecord:
    """The stored record of one tissue: its profiles, provenance and spectral model."""
    wavelengths = np.array([p.wavelength_nm for p in group])
    cumulative = np.stack([p.cumulative for p in group])
    return _record(name, wavelengths, group[0].theta_upper_deg.copy(), cumulative,
                   _provenance(group), tolerance_pct, store)


def _record(name, wavelengths, theta_upper_deg, cumulative, provenance, tolerance_pct, store):
    """A tissue's record with its model fitted in memory."""
    models = {}
    if wavelengths.size >= 2:  # one wavelength has no spectrum to model
        params = model_params(wavelengths.size, tolerance_pct)
        model = SpectralPCA(**params).fit(wavelengths, cumulative)
        if tolerance_pct is not None:
            _check_met(name, model, params["tol_pct"], ", every one kept")
        models[SPECTRAL_MODEL] = (model.storage_state(lambda a, b: cumulative[a:b])
                                  if store == "model" else model.to_state())
    else:
        store = "both"  # nothing to model: the one profile stays raw
    return TissueRecord(
        wavelength_nm=wavelengths,
        theta_upper_deg=theta_upper_deg,
        cumulative=cumulative if store == "both" else None,
        provenance=provenance,
        models=models,
        store=store,
    )


def dense_records(tissues: Sequence[DenseTissue], *, tolerance_pct=None, store: str = "both",
                  chunk_rows: int | None = None, client=None) -> dict:
    """Records of the tissues of dense HDF5 files, fitted in memory, in chunks or on dask.

    Parameters
    ----------
    tissues : sequence of DenseTissue
        From :func:`phasedb.measured.dense.open_dense`.
    tolerance_pct, store
        As :func:`build_contents`.
    chunk_rows : int, optional
        Out of core: read and fit at most this many rows (wavelengths) at a time
        (``IncrementalPCA``, two passes), so the build's memory grows with
        ``chunk_rows x bins`` (a small multiple of one chunk's bytes, plus the model and
        ``n x 50`` candidate scores and errors) instead of the tissue's size; with
        ``store="both"`` the raw rows are copied in the same chunks. Such models have no
        leave-one-out estimate. At most ``min(50, chunk_rows)`` components.
    client : distributed.Client, optional
        Fit on this dask cluster (exact TSQR over blocks of ``chunk_rows`` rows, default
        256), each worker reading its blocks from the file.

    Returns
    -------
    dict of str to TissueRecord
    """
    _check_store(store)
    out = {}
    for t in tissues:
        if t.name in out:
            raise DataFileError(f"tissue {t.name!r} is in two HDF5 files; keep one, or rename it")
        n, m = t.shape
        if n < 2 or (chunk_rows is None and client is None):
            out[t.name] = _record(t.name, t.wavelength_nm, t.theta_upper_deg, t.read(0, n),
                                  dict(t.provenance), tolerance_pct, store)
            continue
        rows = int(chunk_rows or 256)
        if rows < 2:
            raise ParameterError(f"--chunk-rows must be an integer >= 2, got {chunk_rows!r}")
        bounds = chunk_bounds(n, rows)
        params = model_params(n, tolerance_pct)
        params["cross_validate"] = False
        model = SpectralPCA(**params)
        if client is not None:
            k_cap = min(MAX_COMPONENTS, m)
            model.fit_dask(t.wavelength_nm, t, bounds, m, client=client, max_components=k_cap)
            why = f", at most {k_cap} computed"
        else:
            k_cap = min(MAX_COMPONENTS, m, min(b - a for a, b in bounds))
            model.fit_batches(t.wavelength_nm, lambda: (t.read(a, b) for a, b in bounds),
                              max_components=k_cap)
            why = f", at most {k_cap} with chunks of {rows} rows"
        if tolerance_pct is not None:
            _check_met(t.name, model, params["tol_pct"], why)
        out[t.name] = TissueRecord(
            wavelength_nm=t.wavelength_nm, theta_upper_deg=t.theta_upper_deg,
            cumulative=t if store == "both" else None, provenance=dict(t.provenance),
            models={SPECTRAL_MODEL: model.storage_state(t.read) if store == "model"
                    else model.to_state()}, store=store, chunk_rows=rows,
        )
    return out
