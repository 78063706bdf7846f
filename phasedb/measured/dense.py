"""Dense profile arrays from HDF5: the import for data too large for CSV files.

A dense file holds, per tissue, a grid of wavelengths, one set of angular bins and the
cumulative profile at every wavelength::

    /tissues/<tissue>/       attrs (optional): citation, doi, header, resolution_pct (the
                             data's rounding step, %; 0 if none), ... (kept as provenance)
        wavelength_nm        (n,)    strictly increasing, nm
        theta_upper_deg      (m,)    upper bin edges, strictly increasing in (0, 180], deg
                                     (or theta_edges_deg (m+1,) from 0)
        cumulative           (n, m)  row k at wavelength_nm[k]: non-decreasing from >= 0,
                                     last value 1 (within 1e-9; set to exactly 1)

This is the layout of a phasedb database's own tissues, so a database built with
``--store both`` is itself a valid dense input. :func:`open_dense` reads only the small
arrays; :meth:`DenseTissue.read` reads and checks rows ``a:b`` on demand, so a build can
work through a tissue in chunks of rows without ever holding all of it (out of core).
A :class:`DenseTissue` is picklable and reopens the file per read, so dask workers can read
their own chunks from a shared file system.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..foundation.errors import DataFileError

__all__ = ["DenseTissue", "open_dense", "chunk_bounds", "dense_file_hash"]


@dataclass(frozen=True)
class DenseTissue:
    """One tissue of a dense HDF5 file: its grids in memory, its rows on demand.

    Attributes
    ----------
    path : pathlib.Path
    name : str
    wavelength_nm : ndarray, shape (n,)
    theta_upper_deg : ndarray, shape (m,)
    provenance : dict
    """

    path: Path
    name: str
    wavelength_nm: np.ndarray
    theta_upper_deg: np.ndarray
    provenance: dict = field(default_factory=dict)

    @property
    def shape(self) -> tuple:
        """(n wavelengths, m bins)."""
        return (self.wavelength_nm.size, self.theta_upper_deg.size)

    def read(self, start: int, stop: int) -> np.ndarray:
        """Rows ``start:stop`` of the cumulative array, checked; shape (stop - start, m).

        Raises
        ------
        DataFileError
            A row is not a valid cumulative profile (the message names the tissue and
            wavelength).
        """
        import h5py

        with h5py.File(self.path, "r") as f:
            ds = f[f"tissues/{self.name}/cumulative"]
            stored = ds.dtype
            c = np.asarray(ds[start:stop], dtype=np.float64)
        return check_rows(c, self.wavelength_nm[start:stop], self.name, self.path,
                          end_tolerance=end_tolerance(stored))

    def __call__(self, start: int, stop: int) -> np.ndarray:
        return self.read(start, stop)


def end_tolerance(dtype) -> float:
    """How far from 1 a stored cumulative may end: 1e-9, or 8 rounding units of a coarser
    floating type (float32 data end within about 5e-7 of 1)."""
    dtype = np.dtype(dtype)
    if dtype.kind != "f":
        return 1e-9
    return max(1e-9, 8.0 * float(np.finfo(dtype).eps))


def check_rows(c: np.ndarray, wavelength_nm: np.ndarray, name: str, path, *,
               end_tolerance: float = 1e-9) -> np.ndarray:
    """Valid cumulative rows (copy with the last column exactly 1), or one DataFileError."""
    if c.ndim != 2:
        raise DataFileError(f"{path}: tissue {name!r} cumulative is not 2-d")
    finite = np.all(np.isfinite(c), axis=1)
    with np.errstate(invalid="ignore"):  # NaN rows are refused by ``finite``
        bad = ~finite | (c[:, 0] < 0) | np.any(np.diff(c, axis=1) < 0, axis=1) | \
            (np.abs(c[:, -1] - 1.0) > end_tolerance)
    if np.any(bad):
        k = int(np.argmax(bad))
        raise DataFileError(
            f"{path}: tissue {name!r} at {wavelength_nm[k]:g} nm is not a valid cumulative "
            f"profile (finite, non-decreasing from >= 0, ending at 1 within {end_tolerance:.1g}); "
            "fix that row or leave the wavelength out"
        )
    c = c.copy()
    c[:, -1] = 1.0
    return c


def open_dense(path) -> list[DenseTissue]:
    """The tissues of a dense HDF5 file (grids read and checked, rows left on disk).

    Raises
    ------
    DataFileError
        The file is missing, not HDF5, has no ``/tissues`` group, or a tissue's arrays are
        missing, of inconsistent shapes or not strictly increasing.
    """
    import h5py

    path = Path(path)
    if not path.is_file():
        raise DataFileError(f"--hdf5 {path}: no such file; pass a dense HDF5 file "
                            "(see phasedb.measured.dense for its layout)")
    try:
        f = h5py.File(path, "r")
    except OSError:
        raise DataFileError(f"--hdf5 {path} is not a readable HDF5 file") from None
    out = []
    with f:
        if "tissues" not in f or not isinstance(f["tissues"], h5py.Group) or not len(f["tissues"]):
            raise DataFileError(
                f"--hdf5 {path} has no /tissues/<name>/ groups; see phasedb.measured.dense "
                "for the layout (wavelength_nm, theta_upper_deg, cumulative per tissue)"
            )
        for name, g in f["tissues"].items():
            out.append(_tissue(path, name, g))
    return out


def _tissue(path, name, g) -> DenseTissue:
    def bad(why):
        return DataFileError(f"--hdf5 {path}: tissue {name!r} {why}")

    for key in ("wavelength_nm", "cumulative"):
        if key not in g:
            raise bad(f"has no dataset {key!r}")
    w = np.asarray(g["wavelength_nm"][()], dtype=np.float64)
    if "theta_upper_deg" in g:
        th = np.asarray(g["theta_upper_deg"][()], dtype=np.float64)
    elif "theta_edges_deg" in g:
        edges = np.asarray(g["theta_edges_deg"][()], dtype=np.float64)
        if edges.ndim != 1 or edges.size < 2 or edges[0] != 0:
            raise bad("theta_edges_deg must be 1-d, start at 0 and have two or more edges")
        th = edges[1:]
    else:
        raise bad("has neither theta_upper_deg nor theta_edges_deg")
    shape = g["cumulative"].shape
    if w.ndim != 1 or th.ndim != 1 or shape != (w.size, th.size):
        raise bad(f"has cumulative of shape {shape}, expected ({w.size}, {th.size}) from "
                  "wavelength_nm and the bins")
    if w.size == 0 or not np.all(np.isfinite(w)) or np.any(w <= 0) or np.any(np.diff(w) <= 0):
        raise bad("wavelength_nm must be finite, positive and strictly increasing (sort the rows)")
    if not np.all(np.isfinite(th)) or th[0] <= 0 or th[-1] > 180 or np.any(np.diff(th) <= 0):
        raise bad("bin edges must increase strictly within (0, 180] deg")
    prov = {}
    for key, value in g.attrs.items():
        if isinstance(value, bytes):
            value = value.decode()
        if isinstance(value, np.generic):
            value = value.item()
        if isinstance(value, (str, int, float)):
            prov[key] = value
    prov.setdefault("citation", f"dense import {path.name}")
    prov.setdefault("header", str(prov["citation"]))
    # Arrays of floats carry no rounding step: no resolution is stated (0).
    try:
        prov["resolution_pct"] = float(prov.get("resolution_pct", 0.0))
    except (TypeError, ValueError):
        raise bad(f"attribute resolution_pct is {prov.get('resolution_pct')!r}, not a number") from None
    prov["files"] = [path.name]
    return DenseTissue(path=path, name=str(name), wavelength_nm=w, theta_upper_deg=th,
                       provenance=prov)


def chunk_bounds(n_rows: int, chunk_rows: int) -> list[tuple[int, int]]:
    """Consecutive (start, stop) row ranges of at most ``chunk_rows`` rows, near-equal."""
    n_chunks = max(1, -(-int(n_rows) // int(chunk_rows)))
    edges = np.linspace(0, n_rows, n_chunks + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


def dense_file_hash(path, block_bytes: int = 1 << 18) -> str:
    """sha256 of a file, read in blocks (the file may not fit in memory)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(block_bytes), b""):
            h.update(block)
    return h.hexdigest()
