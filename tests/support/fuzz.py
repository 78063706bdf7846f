"""Bit-flip fuzzing of the files phasedb writes: every damaged read refused, none silent.

:func:`flip_bits` flips one random bit of a file at a time, reads the damaged copy back with
phasedb's own reader and sorts the outcome: ``refused`` (a one-line
:class:`~phasedb.foundation.errors.PhaseDBError`), ``identical`` (read, and equal to the original in
every array, attribute and model), ``changed`` (read, but different: the silent failure this
exists to catch) or ``crashed`` (any other exception, or a multi-line message).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from phasedb.foundation.errors import PhaseDBError
from phasedb.measured.sealed import USERBLOCK_BYTES, seal
from phasedb.measured.store import read_database
from phasedb.foundation.numerics import as_rng
from phasedb.scene.tableset import load_tables
from phasedb.transport.result import load_result

__all__ = ["FlipCounts", "flip_bits", "same_value", "read_database_file", "read_tableset_file",
           "use_database_file", "use_tableset_file", "read_result_file", "use_result_file",
           "numeric_data_ranges"]


@dataclass
class FlipCounts:
    """Outcomes of a bit-flip run; ``examples`` holds (offset, bit, note) of bad outcomes."""

    refused: int = 0
    identical: int = 0
    changed: int = 0
    crashed: int = 0
    examples: list = field(default_factory=list)

    def to_dict(self) -> dict:
        crashes = [e for e in self.examples if e[2] != "read with changed content"]
        others = [e for e in self.examples if e[2] == "read with changed content"]
        return {"refused": self.refused, "identical": self.identical, "changed": self.changed,
                "crashed": self.crashed, "examples": (crashes + others)[:10]}


def same_value(a, b) -> bool:
    """Exact equality of nested dicts, lists, dataclass-like objects and arrays (NaN == NaN)."""
    if isinstance(a, dict) or isinstance(b, dict):
        return (isinstance(a, dict) and isinstance(b, dict) and a.keys() == b.keys()
                and all(same_value(a[k], b[k]) for k in a))
    if isinstance(a, (list, tuple)) or isinstance(b, (list, tuple)):
        return (isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)) and len(a) == len(b)
                and all(same_value(x, y) for x, y in zip(a, b)))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        if a.dtype != b.dtype or a.shape != b.shape:
            return False
        if a.dtype.kind in "fc":
            return bool(np.array_equal(a, b, equal_nan=True))
        return bool(np.array_equal(a, b))
    if hasattr(a, "__dict__") and not isinstance(a, (str, bytes, Path)):
        return type(a) is type(b) and same_value(vars(a), vars(b))
    if isinstance(a, float) and isinstance(b, float) and np.isnan(a) and np.isnan(b):
        return True
    return type(a) is type(b) and a == b


def read_database_file(path):
    """Everything a database read returns (its :class:`DatabaseContents`)."""
    return read_database(path)


def read_tableset_file(path):
    """Everything a table-set read returns: arrays, materials and metadata (not the path)."""
    ts = load_tables(path)
    return {"wavelengths_nm": ts.wavelengths_nm, "nodes": ts.nodes, "size": ts.size,
            "offset": ts.offset, "theta_max": ts.theta_max, "cdf_error": ts.cdf_error,
            "bin_error_pct": ts.bin_error_pct, "materials": ts.material_data,
            "metadata": ts.metadata}


def use_database_file(path):
    """Read a database and use it as a caller would: info, every measured profile, a profile
    between measurements, its error estimate and HG fit input. Returns what it read."""
    from phasedb.database.db import PhaseDB

    db = PhaseDB.open(path)
    db.info()
    for tissue in db.tissues:
        wl = db.wavelengths(tissue)
        for p in db.measured(tissue):
            p.bin_fractions
        if wl.size > 1:
            mid = db.profile(tissue, 0.5 * (wl[0] + wl[1]))
            mid.ppf([0.0, 0.5, 1.0])
        db.profile(tissue, wl[-1] + 100.0, extrapolate="clamp")
    return read_database(path)


def use_tableset_file(path):
    """Read a table set and use it: summary, every table, sampling, ppf between wavelengths."""
    ts = load_tables(path)
    ts.summary()
    for i in range(ts.n_materials):
        for k, wl in enumerate(ts.wavelengths_nm):
            ts.table(i, wl).ppf([0.0, 0.5, 1.0])
            ts.profile(i, k)
    w = np.linspace(ts.wavelengths_nm[0], ts.wavelengths_nm[-1], 7)
    ts.ppf(np.linspace(0, 1, 7), np.arange(7) % ts.n_materials, w)
    ts.sample(np.zeros(7, dtype=int), w, rng=1)
    return read_tableset_file(path)


def read_result_file(path):
    """Everything a transport-result read returns (its fields)."""
    return vars(load_result(path))


def use_result_file(path):
    """Read a transport result and use it: every estimate, the JSON object, the balance."""
    res = load_result(path)
    d = res.to_dict()
    res.energy_residual()
    d.pop("photons_per_second")  # the stored wall time may be NaN: NaN != NaN
    return {**vars(res), "dict": d}


def numeric_data_ranges(path) -> list:
    """``(start, stop)`` byte ranges of the raw data of every numeric dataset in ``path``.

    Flips there change numbers only (not HDF5's own metadata, whose crafted damage the
    HDF5 library itself may not survive): the damage phasedb's value checks must catch.
    """
    import h5py

    out = []
    with h5py.File(path, "r") as f:
        def visit(name, obj):
            if isinstance(obj, h5py.Dataset) and obj.dtype.kind in "fiu" and obj.chunks is None:
                start = obj.id.get_offset()
                if start is not None:
                    out.append((int(start), int(start) + int(obj.id.get_storage_size())))
        f.visititems(visit)
    return sorted(out)


def flip_bits(path, read, n_flips: int, *, rng=None, work=None, reseal: str | None = None,
              where=None) -> FlipCounts:
    """Flip one random bit of ``path`` at a time and classify how ``read`` takes it.

    Parameters
    ----------
    path : path-like
        A file phasedb wrote; left unchanged.
    read : callable(path) -> object
        The reader; its result is compared with :func:`same_value`.
    n_flips : int
        Number of single-bit flips (each of a fresh copy).
    rng : seed or numpy Generator, optional
    work : path-like, optional
        Where to write the damaged copy (default: beside ``path``).
    reseal : str, optional
        The file kind ("phasedb", "phasedb-tableset"): seal each damaged copy again, as a
        crafted file would be, so the flip reaches the structural checks behind the
        checksum. Then ``changed`` may be non-zero (a flipped bit can leave a valid file
        with other numbers); ``crashed`` must stay 0.
    where : list of (int, int), optional
        Byte ranges to flip in (default the whole file), e.g. :func:`numeric_data_ranges`.

    Returns
    -------
    FlipCounts
    """
    rng = as_rng(rng)
    path = Path(path)
    original = path.read_bytes()
    reference = read(path)
    work = Path(work) if work is not None else path.with_name(f".{path.name}.flipped{path.suffix}")
    counts = FlipCounts()
    try:
        for _ in range(int(n_flips)):
            if where:
                a, b = where[int(rng.integers(len(where)))]
                offset = int(rng.integers(a, b))
            else:
                offset = int(rng.integers(len(original)))
            bit = int(rng.integers(8))
            data = bytearray(original)
            if reseal is not None and offset < USERBLOCK_BYTES:
                offset += USERBLOCK_BYTES  # the header is rewritten anyway: flip the body
            data[offset] ^= 1 << bit
            work.write_bytes(bytes(data))
            if reseal is not None:
                seal(work, reseal, require_hdf5=False)
            try:
                got = read(work)
            except PhaseDBError as exc:
                if "\n" in str(exc):
                    counts.crashed += 1
                    counts.examples.append((offset, bit, f"multi-line: {str(exc)[:80]}"))
                else:
                    counts.refused += 1
                continue
            except Exception as exc:  # the outcome under test: anything else is a crash
                counts.crashed += 1
                counts.examples.append((offset, bit, f"{type(exc).__name__}: {str(exc)[:80]}"))
                continue
            if same_value(_without_path(got), _without_path(reference)):
                counts.identical += 1
            else:
                counts.changed += 1
                counts.examples.append((offset, bit, "read with changed content"))
    finally:
        work.unlink(missing_ok=True)
    return counts


def _without_path(value):
    return {k: v for k, v in value.items() if k != "path"} if isinstance(value, dict) else value
