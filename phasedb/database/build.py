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
from ..measured.profile import PROFILE_INTERPRETATION, ProfileTable
from ..measured.store import STORE_MODES, DatabaseContents, TissueRecord
from ..spectral.pca import SpectralModel  # SpectralPCA's numbers, without scikit-learn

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


def _check_met(name: str, model: SpectralModel, tol: float, why: str) -> None:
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


def build_contents(profiles: Sequence, *, exclude: Sequence = (), source_hash: str = "",
                   tolerance_pct=None, store: str = "both", dense: Sequence = ()) -> DatabaseContents:
    """Group measured profiles by tissue into the contents of a database.

    Parameters
    ----------
    profiles : sequence of ProfileTable or Profile
        Measured profiles, from one or more files: tables
        (:func:`phasedb.measured.loader.load_csv_table`, one per file; no object per
        profile) or single profiles, in any mix.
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
        rows = _Rows(_tables(profiles))
        tissues = {name: _tissue_record(name, rows, group, tolerance_pct, store)
                   for name, group in _group_by_tissue(rows, exclude).items()}
    for name, rec in dense.items():
        if name in tissues:
            raise DataFileError(
                f"tissue {name!r} is in a CSV file and in an HDF5 file; keep one, or rename it"
            )
        tissues[name] = rec
    return DatabaseContents(
        tissues=tissues, source_hash=source_hash, created_by=f"phasedb {__version__}"
    )


def _tables(profiles: Sequence) -> list:
    """``profiles`` as tables, in order: runs of single profiles become tables."""
    out, run = [], []
    for item in profiles:
        if isinstance(item, ProfileTable):
            out.extend(ProfileTable.of_profiles(run))
            run = []
            out.append(item)
        else:
            run.append(item)
    out.extend(ProfileTable.of_profiles(run))
    return out


class _Rows:
    """Every row of several tables as flat arrays: its tissue, wavelength and table."""

    def __init__(self, tables: list):
        self.tables = tables
        names: dict[str, int] = {}
        codes = []
        for t in tables:
            lut = np.array([names.setdefault(nm, len(names)) for nm in t.names], dtype=np.intp)
            codes.append(lut[t.codes] if len(t) else np.empty(0, dtype=np.intp))
        self.names = list(names)
        self.code = np.concatenate(codes) if codes else np.empty(0, dtype=np.intp)
        self.wavelength_nm = (np.concatenate([t.wavelength_nm for t in tables]) if tables
                              else np.empty(0))
        self.table = np.repeat(np.arange(len(tables)), [len(t) for t in tables])
        self.offset = np.cumsum([0] + [len(t) for t in tables])

    def file(self, i) -> str:
        return self.tables[self.table[i]].provenance.get("file")

    def theta(self, i) -> np.ndarray:
        return self.tables[self.table[i]].theta_upper_deg

    def cumulative(self, rows) -> np.ndarray:
        """The cumulative profiles of ``rows`` (indices into the flat arrays), stacked."""
        out = np.empty((rows.size, self.theta(rows[0]).size))
        for k in np.unique(self.table[rows]):
            here = self.table[rows] == k
            out[here] = self.tables[k].cumulative[rows[here] - self.offset[k]]
        return out


def _group_by_tissue(rows: _Rows, exclude: Sequence) -> dict:
    """The rows left after ``exclude``, by tissue (in order of first appearance), each
    sorted by wavelength (stably) and checked."""
    code, wl = rows.code, rows.wavelength_nm
    excluded = np.zeros(code.size, dtype=bool)
    for tissue, nm in exclude:
        hit = np.abs(wl - nm) <= WAVELENGTH_MATCH_NM
        hit &= code == (rows.names.index(tissue) if tissue in rows.names else -1)
        if not np.any(hit):
            have = sorted(set(zip((rows.names[c] for c in code.tolist()), wl.tolist())))
            listing = ", ".join(f"{t}:{w:g}" for t, w in have)
            raise DataFileError(
                f"--exclude {tissue}:{nm:g} matches no measurement; measured are {listing}"
            )
        excluded |= hit
    kept = np.flatnonzero(~excluded)
    if not kept.size:
        raise DataFileError("nothing left to build: every measurement was excluded")
    kept = kept[np.lexsort((wl[kept], code[kept]))]  # by tissue, then wavelength; stable
    bounds = np.flatnonzero(np.diff(code[kept])) + 1
    groups = {rows.names[code[g[0]]]: g for g in np.split(kept, bounds)}
    by_tissue = {}
    for c in dict.fromkeys(code[~excluded].tolist()):  # first appearance
        name = rows.names[c]
        _check_group(name, rows, groups[name])
        by_tissue[name] = groups[name]
    return by_tissue


def _check_group(name: str, rows: _Rows, group: np.ndarray) -> None:
    """One measurement per wavelength, and one set of angular bins, per tissue."""
    wl = rows.wavelength_nm[group]
    close = np.flatnonzero(np.diff(wl) <= WAVELENGTH_MATCH_NM)
    if close.size:
        a, b = group[close[0]], group[close[0] + 1]
        raise DataFileError(
            f"{name} at {wl[close[0]]:g} nm is measured twice (in "
            f"{rows.file(a)} and {rows.file(b)}); keep one, "
            "or leave one out with --exclude"
        )
    tables = rows.table[group]
    ref = group[0]
    # Profiles read from one file share one array of angles: compare the files' arrays.
    other = [k for k in np.unique(tables).tolist() if k != rows.table[ref]
             and not np.array_equal(rows.tables[k].theta_upper_deg, rows.theta(ref))]
    if other:
        p = group[np.argmax(np.isin(tables, other))]
        raise DataFileError(
            f"{name} at {rows.wavelength_nm[p]:g} nm ({rows.file(p)}) uses angular "
            f"bins {rows.theta(p).tolist()} deg, but {rows.wavelength_nm[ref]:g} nm "
            f"({rows.file(ref)}) uses {rows.theta(ref).tolist()}; "
            "one tissue needs one set of bins (resample, or name the tissue differently)"
        )


def _provenance(rows: _Rows, group: np.ndarray) -> dict:
    """A tissue's provenance from its rows' files: citation, header, hashes, resolution."""
    tables = [rows.tables[k] for k in dict.fromkeys(rows.table[group].tolist())]
    headers = []
    for t in tables:  # in order of each file's first row by wavelength
        h = t.provenance.get("header", "")
        if h not in headers:
            headers.append(h)
    header = "\n\n".join(headers)
    provenance = {
        "citation": " | ".join(_citation(h) for h in headers),
        "header": header,
        "files": sorted({t.provenance.get("file", "") for t in tables}),
        "sha256": sorted({t.provenance.get("sha256", "") for t in tables}),
        "resolution_pct": max(t.provenance.get("resolution_pct", 0.0) for t in tables),
        "quantity": "cumulative fraction of transmitted radiation within theta, over solid angle",
        "interpretation": PROFILE_INTERPRETATION,
    }
    dois = sorted(set(_DOI.findall(header)))
    if dois:
        provenance["doi"] = dois
    return provenance


def _tissue_record(name: str, rows: _Rows, group: np.ndarray, tolerance_pct=None,
                   store="both") -> TissueRecord:
    """The stored record of one tissue: its profiles, provenance and spectral model."""
    return _record(name, rows.wavelength_nm[group], rows.theta(group[0]).copy(),
                   rows.cumulative(group), _provenance(rows, group), tolerance_pct, store)


def _record(name, wavelengths, theta_upper_deg, cumulative, provenance, tolerance_pct, store):
    """A tissue's record with its model fitted in memory."""
    models = {}
    if wavelengths.size >= 2:  # one wavelength has no spectrum to model
        params = model_params(wavelengths.size, tolerance_pct)
        model = SpectralModel(**params).fit(wavelengths, cumulative)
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
        model = SpectralModel(**params)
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
