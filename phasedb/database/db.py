"""PhaseDB: the database facade over the HDF5 store and the measured profiles.

>>> db = PhaseDB.open()                      # built from the shipped data on first use
>>> db.tissues
('epidermis', 'stratum_corneum')
>>> db.wavelengths("epidermis").tolist()
[302.0, 365.0, 436.0, 546.0]
>>> db.profile("epidermis", 436).cumulative[:3].tolist()
[0.026, 0.161, 0.308]
>>> p = db.profile("epidermis", 500)         # between measurements: the PCA model
>>> p.source, round(p.estimated_error_pct, 2)
('interpolated', 0.09)
>>> db.profile("epidermis", 700, extrapolate="clamp").source
'extrapolated'
"""

from __future__ import annotations

import hashlib
import os
from importlib import resources
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np

from .. import __version__
from ..foundation.errors import (
    DataFileError,
    DatabaseError,
    ParameterTypeError,
    UnknownTissueError,
    WavelengthError,
    unknown_name_error,
)
from ..measured.inputs import path_argument
from ..measured.loader import load_csv_table
from ..measured.profile import PROFILE_INTERPRETATION, Profile
from ..spectral import pca as _pca  # SpectralModel; SpectralPCA made on first use (scikit-learn)
from .build import SPECTRAL_MODEL, SPECTRAL_PARAMS, WAVELENGTH_MATCH_NM, build_contents, dense_records
from ..measured.store import (LAYOUT_VERSION, DatabaseContents, TissueRecord, read_database,
                              write_and_read_database)

__all__ = ["PhaseDB", "shipped_data_files", "default_database_path", "EXTRAPOLATIONS", "LOO_METHODS"]

#: The methods :meth:`PhaseDB.cross_validate` compares by default.
LOO_METHODS = ("pca", "direct", "hg", "hg-own", "nearest")


def _clamp(tissue, rec, wavelength_nm):
    """The measured profile nearest in wavelength (the lowest or the highest)."""
    k = 0 if wavelength_nm < rec.wavelength_nm[0] else rec.wavelength_nm.size - 1
    return rec.wavelength_nm[k], rec.cumulative[k]


#: Policies for wavelengths outside a tissue's measured range: name -> ``fn(tissue,
#: record, wavelength_nm) -> (wavelength_used_nm, cumulative (m,))``. The profile returned
#: carries the requested wavelength, ``source="extrapolated"`` and no error estimate.
EXTRAPOLATIONS = {"clamp": _clamp}


def shipped_data_files() -> list[Path]:
    """The measurement files shipped with phasedb (``data/*.csv``), sorted by name."""
    try:
        # An installed phasedb.data is a namespace package: files() gives a MultiplexedPath,
        # whose str() is not a path; its entries are.
        folder = resources.files("phasedb.data")
        found = sorted((Path(str(f)) for f in folder.iterdir() if f.name.endswith(".csv")),
                       key=lambda f: f.name)
    except ModuleNotFoundError:  # running from a source checkout without installing
        folder = Path(__file__).resolve().parents[2] / "data"
        found = sorted(folder.glob("*.csv"))
    if not found:
        raise DatabaseError(
            f"no shipped measurement files in {folder}; reinstall phasedb or pass --data"
        )
    return found


def default_database_path() -> Path:
    """Where the database built from the shipped data is cached.

    ``$PHASEDB_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/phasedb``, else
    ``~/.cache/phasedb``; the file is ``default.h5``.
    """
    env = os.environ.get("PHASEDB_CACHE_DIR")
    if env:
        folder = Path(env)
    else:
        xdg = os.environ.get("XDG_CACHE_HOME")
        folder = Path(xdg) / "phasedb" if xdg else Path.home() / ".cache" / "phasedb"
    return folder / "default.h5"


def _build_hash(files, exclude, dense_files, options: str) -> str:
    """:func:`_source_hash` extended by dense HDF5 inputs and the compression options."""
    base = _source_hash(files, exclude)
    if not dense_files and not options:
        return base
    from ..measured.dense import dense_file_hash

    h = hashlib.sha256(base.encode())
    for f in dense_files:  # hashed in blocks: dense files may exceed memory
        h.update(f"hdf5 {Path(f).name} {dense_file_hash(f)}\n".encode())
    h.update(f"options {options}\n".encode())
    return h.hexdigest()


def _cached(path: Path, source_hash: str):
    """The database cached at ``path`` if it reads and was built from ``source_hash``."""
    try:
        contents = read_database(path)
    except DatabaseError:
        return None  # missing or damaged cache: rebuild it
    return PhaseDB(contents, path) if contents.source_hash == source_hash else None


def _fallback_cache_path() -> Path:
    """``<tmp>/phasedb-<uid>/default.h5``, the folder created private (0700) and checked ours.

    Used when the cache folder cannot be written; reused, so repeated calls leave one
    folder, not one each.
    """
    import tempfile

    uid = os.getuid() if hasattr(os, "getuid") else os.getpid()
    folder = Path(tempfile.gettempdir()) / f"phasedb-{uid}"
    try:
        folder.mkdir(mode=0o700, exist_ok=True)
        st = os.lstat(folder)
    except OSError as exc:
        raise DatabaseError(
            f"cannot create the fallback cache folder {folder}: {exc.strerror}; set "
            "PHASEDB_CACHE_DIR to a writable folder"
        ) from None
    import stat

    if not stat.S_ISDIR(st.st_mode) or (hasattr(os, "getuid") and st.st_uid != os.getuid()):
        raise DatabaseError(
            f"the fallback cache folder {folder} is not a folder of this user; remove it or set "
            "PHASEDB_CACHE_DIR to a writable folder"
        )
    return folder / "default.h5"


def _source_hash(files: Iterable[Path], exclude: Sequence = ()) -> str:
    """Content hash of the inputs and of the code that turns them into a database."""
    h = hashlib.sha256(f"phasedb {__version__} layout {LAYOUT_VERSION}\n".encode())
    for f in files:
        h.update(Path(f).name.encode() + b"\0" + Path(f).read_bytes() + b"\0")
    for tissue, nm in sorted(exclude):
        h.update(f"exclude {tissue}:{nm!r}\n".encode())
    from ..spectral.pca import STATE_VERSION

    h.update(f"spectral {STATE_VERSION} {sorted(SPECTRAL_PARAMS.items())}\n".encode())
    # The provenance text written at build: a changed statement rebuilds cached databases.
    h.update(PROFILE_INTERPRETATION.encode())
    return h.hexdigest()


class PhaseDB:
    """A database of measured scattering profiles, read whole into memory.

    Use :meth:`open` (an existing file, or the one built from the shipped data) or
    :meth:`build` (from measurement files), not the constructor.

    Attributes
    ----------
    path : pathlib.Path
        The file it was read from.
    layout_version : int
    source_hash : str
        Hash of the measurement files (and code version) it was built from.
    """

    def __init__(self, contents: DatabaseContents, path: Path):
        self._contents = contents
        self.path = Path(path)
        self.layout_version = contents.layout_version
        self.source_hash = contents.source_hash
        self._models = {}
        self._reconstructed = {}  # model-only tissues: their stored profiles, rebuilt once

    # -- opening and building -------------------------------------------------------------
    @classmethod
    def open(cls, path=None) -> "PhaseDB":
        """Open a database file, or with ``path=None`` the one built from the shipped data.

        The default database is cached (:func:`default_database_path`), built on first use
        and rebuilt whenever the shipped data or phasedb's version change (content hash), or
        when the cached file is unreadable.

        Raises
        ------
        DatabaseError
            The file is missing, not a phasedb database, of a newer layout, or damaged.
        """
        if path is not None:
            return cls(read_database(path), path_argument(path, "path"))
        files = shipped_data_files()
        want = _source_hash(files)
        cached = default_database_path()
        if os.path.lexists(cached) and not cached.is_file():
            raise DatabaseError(
                f"the cache file {cached} is not a regular file (a folder, FIFO, device or "
                "socket, or a broken link); remove it, or set PHASEDB_CACHE_DIR to another folder"
            )
        found = _cached(cached, want)
        if found is not None:
            return found
        try:
            cached.parent.mkdir(parents=True, exist_ok=True)
            return cls.build(files, out=cached)
        except (OSError, DatabaseError):
            # Unwritable cache folder: one private fallback folder, reused by later calls.
            fallback = _fallback_cache_path()
            found = _cached(fallback, want)
            return found if found is not None else cls.build(files, out=fallback)

    @classmethod
    def build(
        cls,
        data_files: Sequence,
        *,
        out,
        exclude: Sequence = (),
        renormalize: bool = False,
        hdf5_files: Sequence = (),
        tolerance_pct: float | None = None,
        store: str = "both",
        chunk_rows: int | None = None,
        client=None,
        force: bool = False,
    ) -> "PhaseDB":
        """Build a database from measurement files and write it atomically to ``out``.

        Parameters
        ----------
        data_files : sequence of path-like
            CSV measurement files (see :mod:`phasedb.measured.loader`), any number of angles.
        out : path-like
            The database file; replaced atomically, so a failure leaves it unchanged.
        exclude : sequence of (str, float)
            (tissue, wavelength_nm) measurements to leave out (for cross-validation).
        renormalize : bool
            Divide profiles not ending at 100 % by their last value instead of refusing them.
        hdf5_files : sequence of path-like
            Dense HDF5 files (:mod:`phasedb.measured.dense`), for data too large for CSV.
        tolerance_pct : float, optional
            Each tissue's model keeps the fewest components that reconstruct every stored
            profile's cumulative within this many percentage points (default 0.05).
        store : {"both", "model"}
            Keep the raw profiles beside the model (default), or only the model: lossy,
            queries answered from the model (``source="model"``) with each profile's
            recorded reconstruction error.
        chunk_rows : int, optional
            Fit the HDF5 tissues out of core, this many rows at a time
            (:func:`phasedb.database.build.dense_records`).
        client : distributed.Client, optional
            Fit the HDF5 tissues on this dask cluster.
        force : bool
            Replace ``out`` even if it is read-only (see :func:`phasedb.measured.store.atomic_write`).
        """
        for name, value in (("data_files", data_files), ("hdf5_files", hdf5_files)):
            if isinstance(value, (str, bytes, os.PathLike)):  # would be iterated by character
                raise ParameterTypeError(
                    f"{name} must be a sequence of paths, got the single path {value!r}; "
                    f"pass [{value!r}]"
                )
        files = [path_argument(f, "data_files[]") for f in data_files]
        dense_files = [path_argument(f, "hdf5_files[]") for f in hdf5_files]
        if not files and not dense_files:
            raise DataFileError("no measurement files given; pass --data CSV, --hdf5 FILE or "
                                "use the shipped data")
        from ..measured.dense import open_dense

        profiles = [load_csv_table(f, renormalize=renormalize) for f in files]
        dense = []
        for f in dense_files:
            dense.extend(open_dense(f))
        records = dense_records(dense, tolerance_pct=tolerance_pct, store=store,
                                chunk_rows=chunk_rows, client=client)
        options = "" if tolerance_pct is None and store == "both" else f"tolerance {tolerance_pct!r} store {store}"
        source = _build_hash(files, exclude, dense_files, options)
        contents = build_contents(profiles, exclude=exclude, source_hash=source,
                                  tolerance_pct=tolerance_pct, store=store, dense=records)
        written, verified = write_and_read_database(out, contents, force=force)
        return cls(verified, written)

    # -- queries ---------------------------------------------------------------------------
    @property
    def tissues(self) -> tuple:
        """Names of the tissues held, sorted."""
        return tuple(sorted(self._contents.tissues))

    def _record(self, tissue: str) -> TissueRecord:
        try:
            return self._contents.tissues[tissue]
        except (KeyError, TypeError):
            known = ", ".join(self.tissues)
            raise UnknownTissueError(
                f"unknown tissue {tissue!r}; this database holds {known} "
                "(see 'phasedb info')"
            ) from None

    def wavelengths(self, tissue: str) -> np.ndarray:
        """Measured wavelengths of ``tissue`` in nm, increasing, shape (n,)."""
        return self._record(tissue).wavelength_nm.copy()

    def provenance(self, tissue: str) -> dict:
        """Citation, files, hashes and resolution of ``tissue``'s measurements."""
        return dict(self._record(tissue).provenance)

    def measured(self, tissue: str) -> list[Profile]:
        """Every stored profile of ``tissue``, by increasing wavelength.

        The measurements themselves (``source="measured"``), or, for a tissue stored as a
        model only, their reconstructions (``source="model"``, each with its recorded
        ``reconstruction_error_pct``).
        """
        rec = self._record(tissue)
        return [self._measured_profile(tissue, rec, k) for k in range(rec.wavelength_nm.size)]

    def stored(self, tissue: str) -> str:
        """How ``tissue`` is stored: ``"both"`` (raw profiles and model) or ``"model"``."""
        return self._record(tissue).store

    def _rows(self, tissue, rec) -> np.ndarray:
        """The stored profiles (n, m): raw, or reconstructed by the model (cached)."""
        if rec.cumulative is not None:
            return rec.cumulative
        if tissue not in self._reconstructed:
            model = self._model(tissue)
            self._reconstructed[tissue] = model.inverse_transform(model.scores_)
        return self._reconstructed[tissue]

    def _measured_profile(self, tissue, rec, k) -> Profile:
        if rec.cumulative is None:
            model = self._model(tissue)
            recorded = float(model.profile_error_pct_[k])
            rms_pct = float(model.training_rms_pct_[k])
            return Profile(
                tissue, rec.wavelength_nm[k], rec.theta_upper_deg, self._rows(tissue, rec)[k],
                source="model",
                estimated_error_pct=rms_pct if np.isfinite(rms_pct) else None,
                reconstruction_error_pct=recorded if np.isfinite(recorded) else None,
                provenance=rec.provenance,
            )
        return Profile(
            tissue,
            rec.wavelength_nm[k],
            rec.theta_upper_deg,
            rec.cumulative[k],
            source="measured",
            provenance=self._provenance(rec),
        )

    def _provenance(self, rec) -> dict:
        """A tissue's provenance plus the database's ``source_hash`` (exports record both)."""
        return dict(rec.provenance) | {"source_hash": self.source_hash}

    def spectral_model(self, tissue: str) -> SpectralPCA:
        """The fitted PCA model of ``tissue`` across wavelength, as stored in the database: a
        scikit-learn estimator (:class:`~phasedb.spectral.SpectralPCA`; its first use imports
        scikit-learn).

        Raises
        ------
        WavelengthError
            ``tissue`` is measured at one wavelength only (no model).
        DatabaseError
            The stored model is damaged.
        """
        # kept in the same cache, so that the estimator is made once and is what the
        # database's own queries use from then on (a subclass: the same numbers)
        model = self._models[tissue] = _pca.as_estimator(self._model(tissue))
        return model

    def _model(self, tissue: str) -> "_pca.SpectralModel":
        """:meth:`spectral_model` without scikit-learn's protocol (the same numbers; the
        estimator itself once :meth:`spectral_model` made it): what queries,
        reconstructions and ``info`` use, so that they import no scikit-learn."""
        if tissue in self._models:
            return self._models[tissue]
        rec = self._record(tissue)
        state = rec.models.get(SPECTRAL_MODEL)
        if state is None:
            raise WavelengthError(
                f"{tissue} is measured at {rec.wavelength_nm[0]:g} nm only, so it has no "
                "model across wavelength; query that wavelength or pass extrapolate='clamp'"
            )
        try:
            with np.errstate(over="raise", invalid="raise", divide="raise"):
                model = _pca.SpectralModel.from_state(state)
        except (ValueError, TypeError, KeyError, IndexError, ArithmeticError) as exc:  # crafted
            raise DatabaseError(
                f"{self.path} is damaged: the spectral model of {tissue!r} is unreadable "
                f"({exc}); rebuild it with 'phasedb build'"
            ) from None
        if not np.array_equal(model.wavelengths_nm_, rec.wavelength_nm):
            raise DatabaseError(
                f"{self.path} is damaged: the spectral model of {tissue!r} was fitted to "
                "other wavelengths than those stored; rebuild it with 'phasedb build'"
            )
        self._check_reconstruction(tissue, rec, model)
        self._models[tissue] = model
        return model

    def _check_reconstruction(self, tissue, rec, model) -> None:
        """The stored model must give back the stored profiles within its recorded error.

        A crafted (or damaged and sealed again) model with other numbers would otherwise
        interpolate silently wrong, or overflow inside the interpolant.
        """
        why = None
        try:
            with np.errstate(over="raise", invalid="raise", divide="raise"):
                back = model.predict(rec.wavelength_nm)
        except (ValueError, ArithmeticError) as exc:
            why = f"{type(exc).__name__}: {exc}"
        else:
            if rec.cumulative is not None:
                err = 100.0 * float(np.max(np.abs(back - rec.cumulative)))
                recorded = float(model.reconstruction_error_pct_)
                if not err <= recorded * (1 + 1e-9) + 1e-9:
                    why = (f"it reconstructs the stored profiles to {err:.3g} pp, it records "
                           f"{recorded:.3g} pp")
        if why is not None:
            raise DatabaseError(
                f"{self.path} is damaged: the spectral model of {tissue!r} is inconsistent "
                f"({why}); rebuild it with 'phasedb build'"
            )

        return model

    def cross_validate(self, tissue: str, methods=LOO_METHODS) -> dict | None:
        """Leave-one-wavelength-out cross-validation of ``tissue`` (None below 3 wavelengths).

        Each measured wavelength is held out, predicted from the others by each method of
        ``methods`` (see :data:`phasedb.spectral.LOO_DESCRIPTIONS`) and compared with the
        measurement: RMS error of the bin fractions in percentage points. The PCA model is
        refitted with the database's own :data:`SPECTRAL_PARAMS`.

        Returns
        -------
        dict or None
            :meth:`phasedb.spectral.LOOResult.to_dict`: ``rows`` per held-out wavelength and
            ``interior_rms_pct`` per method.
        """
        from ..spectral.crossval import leave_one_out

        measured = self.measured(tissue)
        if len(measured) < 3:
            return None
        res = leave_one_out(
            np.array([m.wavelength_nm for m in measured]),
            np.stack([m.cumulative for m in measured]),
            theta_upper_deg=measured[0].theta_upper_deg,
            methods=methods,
            pca_params=SPECTRAL_PARAMS,
        )
        return res.to_dict()

    def profile(self, tissue: str, wavelength_nm: float, *, extrapolate: str | None = None) -> Profile:
        """The profile of ``tissue`` at ``wavelength_nm``; its ``source`` says how it was made.

        - At a measured wavelength: the measurement itself (``source="measured"``); in a
          tissue stored as a model only, its reconstruction by the model
          (``source="model"``, ``reconstruction_error_pct`` the largest cumulative error
          against the raw profile recorded at build time).
        - Between measured wavelengths: reconstructed by the tissue's PCA model from
          interpolated scores (``source="interpolated"``), with ``estimated_error_pct``, the
          estimated RMS error of its bin fractions in percentage points, from
          leave-one-wavelength-out cross-validation at build time (see
          :meth:`phasedb.spectral.SpectralPCA.estimated_error_pct`).
        - Outside the measured range: refused unless ``extrapolate`` names a policy of
          :data:`EXTRAPOLATIONS`; ``"clamp"`` returns the nearest measured profile,
          labelled ``source="extrapolated"`` at the requested wavelength, with no error
          estimate (nothing was measured there to estimate it from).

        Parameters
        ----------
        tissue : str
        wavelength_nm : float
        extrapolate : {None, "clamp"}, optional

        Raises
        ------
        UnknownTissueError
            ``tissue`` is not in the database (the message lists those that are).
        WavelengthError
            ``wavelength_nm`` is not a finite positive number, or lies outside the measured
            range without an ``extrapolate`` policy (the message states the range).
        ParameterError
            ``extrapolate`` is not a known policy (the message lists them).
        """
        rec = self._record(tissue)
        if extrapolate is not None and (not isinstance(extrapolate, str)
                                        or extrapolate not in EXTRAPOLATIONS):
            raise unknown_name_error("extrapolation policy", extrapolate, EXTRAPOLATIONS)
        wl = _as_wavelength(wavelength_nm)
        k = int(np.argmin(np.abs(rec.wavelength_nm - wl)))
        if abs(rec.wavelength_nm[k] - wl) <= WAVELENGTH_MATCH_NM:
            return self._measured_profile(tissue, rec, k)
        lo, hi = float(rec.wavelength_nm[0]), float(rec.wavelength_nm[-1])
        if lo < wl < hi:
            model = self._model(tissue)
            cum = model.predict([wl])[0]
            err = float(model.estimated_error_pct([wl])[0])
            return Profile(
                tissue, wl, rec.theta_upper_deg, cum, source="interpolated",
                estimated_error_pct=err if np.isfinite(err) else None,
                provenance=self._provenance(rec),
            )
        if extrapolate is None:
            names = ", ".join(repr(n) for n in sorted(EXTRAPOLATIONS))
            raise WavelengthError(
                f"wavelength {wl:g} nm is outside the measured range {lo:g}-{hi:g} nm for "
                f"{tissue}; pass extrapolate='clamp' (CLI: --extrapolate clamp) to use the "
                f"nearest measured profile (policies: {names}), or choose a wavelength "
                "in the range"
            )
        if rec.cumulative is None:  # a model-only tissue clamps to its stored reconstructions
            import dataclasses

            rec = dataclasses.replace(rec, cumulative=self._rows(tissue, rec))
        used_nm, cum = EXTRAPOLATIONS[extrapolate](tissue, rec, wl)
        prov = self._provenance(rec)
        what = "model reconstruction" if self.stored(tissue) == "model" else "measured profile"
        prov["extrapolation"] = f"{extrapolate}: {what} at {used_nm:g} nm"
        return Profile(tissue, wl, rec.theta_upper_deg, cum, source="extrapolated",
                       provenance=prov)

    def compression(self, tissue: str) -> dict:
        """How ``tissue`` is stored and what the model costs in accuracy.

        Returns
        -------
        dict
            ``store``; ``profiles`` (n); ``bins`` (m); ``components`` (of the spectral
            model, 0 without one); ``bytes_raw`` (the raw float64 profiles, ``8 n m``);
            ``bytes_stored`` (the tissue's datasets in the file: raw profiles if kept,
            grids and models); ``compression_ratio`` (raw / stored);
            ``max_reconstruction_error_pct`` and ``mean_reconstruction_error_pct`` (over
            the stored profiles, of the largest absolute cumulative error of each
            profile's reconstruction, pp; None without a model or a record of them);
            ``loo_rms_pct`` (RMS of the leave-one-wavelength-out errors, pp, or None);
            ``model_storage`` (how the model's arrays are stored: ``precision`` "float32"
            where the tolerance allowed it in a model-only tissue, else "float64", the
            ``arrays`` concerned, the ``errors``' precision, and since layout 4 ``scores``:
            their ``kind``, "cubic B-spline" or "array", and bytes; see
            :meth:`~phasedb.spectral.pca.SpectralPCA.storage_state`; None without a model).
        """
        rec = self._record(tissue)
        n, m = rec.wavelength_nm.size, rec.theta_upper_deg.size
        raw = 8 * n * m
        out = {"store": rec.store, "profiles": n, "bins": m, "components": 0,
               "bytes_raw": raw, "bytes_stored": int(rec.stored_bytes),
               "compression_ratio": raw / rec.stored_bytes if rec.stored_bytes else None,
               "max_reconstruction_error_pct": None, "mean_reconstruction_error_pct": None,
               "loo_rms_pct": None, "model_storage": None}
        if SPECTRAL_MODEL in rec.models:
            model = self._model(tissue)
            err = model.profile_error_pct_
            out["components"] = int(model.n_components_)
            out["model_storage"] = dict(model.storage_)
            if np.all(np.isfinite(err)):
                out["max_reconstruction_error_pct"] = float(err.max())
                out["mean_reconstruction_error_pct"] = float(err.mean())
            if np.isfinite(model.loo_summary_pct_):
                out["loo_rms_pct"] = float(model.loo_summary_pct_)
        return out

    def info(self) -> dict:
        """A JSON-ready summary: path, size, layout version, tissues with wavelengths and
        their storage (:meth:`compression`)."""
        tissues = {}
        for name in self.tissues:
            rec = self._record(name)
            prov = rec.provenance
            tissues[name] = {
                "wavelengths_nm": rec.wavelength_nm.tolist(),
                "theta_upper_deg": rec.theta_upper_deg.tolist(),
                "resolution_pct": prov.get("resolution_pct"),
                "citation": prov.get("citation"),
                "interpretation": prov.get("interpretation"),
                "files": prov.get("files"),
                "models": sorted(rec.models),
                **self.compression(name),
            }
        return {
            "path": str(self.path),
            "size_bytes": self.path.stat().st_size if self.path.exists() else None,
            "layout_version": self.layout_version,
            "source_hash": self.source_hash,
            "created_by": self._contents.created_by,
            "tissues": tissues,
        }

    def __repr__(self) -> str:
        return f"PhaseDB({str(self.path)!r}, tissues={list(self.tissues)})"


def _as_wavelength(wavelength_nm) -> float:
    if isinstance(wavelength_nm, (bool, np.bool_, str, bytes)):  # float(True) would be 1 nm
        raise WavelengthError(f"wavelength_nm must be a number, got {wavelength_nm!r}")
    try:
        wl = float(wavelength_nm)
    except (TypeError, ValueError):
        raise WavelengthError(f"wavelength_nm must be a number, got {wavelength_nm!r}") from None
    if not np.isfinite(wl) or wl <= 0:
        raise WavelengthError(f"wavelength_nm must be finite and positive, got {wavelength_nm!r}")
    return wl
