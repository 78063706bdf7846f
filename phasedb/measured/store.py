"""The HDF5 layout of a phasedb database: atomic writes, verified reads.

Layout (``LAYOUT_VERSION`` 4; files of versions 1-3 are read as well: see the history at
:data:`LAYOUT_VERSION`), inside the checksum user block of :mod:`phasedb.measured.sealed` (files
written before phasedb sealed its files are refused with the command that rebuilds them)::

    /                       attrs: format="phasedb", layout_version, created_by,
                                   source_hash (sha256 of the inputs it was built from)
    /tissues/<tissue>/      attrs: citation, header, files (JSON list), resolution_pct,
                                   doi (where one is known)
        wavelength_nm       (n,)    float64, attrs units="nm", strictly increasing
        theta_upper_deg     (m,)    float64, attrs units="deg", strictly increasing
        cumulative          (n, m)  float64, attrs units="1" (fraction), rows
                                    non-decreasing in [0, 1], last column exactly 1
        models/<name>/      optional fitted models: arrays as datasets, scalars and
                            strings as attributes (see :func:`write_state`)

A tissue stored as a model only (``phasedb build --store model``; layout version 2) has the
attribute ``store="model"`` and no ``cumulative`` dataset: its profiles are reconstructed
from ``models/`` (which must exist). Readers of layout 1 refuse such a file by its version.
Since layout 4, such a model may keep its scores as a cubic B-spline across wavelength
(a ``scores_spline`` group in place of the ``scores`` dataset: :mod:`.score_spline`), decoded
once when the file is read and checked against the digest of the scores the writer checked.

Writes go to a temporary file in the target's folder, are read back and verified, then
renamed over the target (``os.replace``, atomic on POSIX and Windows): a failed or
interrupted write leaves the previous database byte-for-byte intact and no temporary file
behind. Reads verify the file's SHA-256 (kept in its HDF5 user block) before h5py parses
anything, then check the format, the layout version (exactly a known integer), that every
link is a hard link, every shape against the layout before reading it, finiteness,
monotonicity and the provenance's types, and refuse anything else with one
:class:`~phasedb.foundation.errors.DatabaseError` line.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import stat
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..foundation.errors import DatabaseError, OutputError
from .inputs import path_argument
from .loader import TISSUE_NAME_PATTERN
from . import score_spline
from .sealed import (USERBLOCK_BYTES, check_hard_links, check_version, read_array, read_sealed,
                     read_whole, seal)

__all__ = [
    "LAYOUT_VERSION",
    "STORE_MODES",
    "TissueRecord",
    "DatabaseContents",
    "atomic_write",
    "write_database",
    "write_and_read_database",
    "read_database",
    "write_state",
    "read_state",
    "state_bytes",
]

#: Version of the layout this code writes and the newest it reads: 2 adds model-only
#: tissues (a reader of layout 1 would take them for damaged files); 3 stores a model-only
#: tissue's model in the precision its tolerance needs (float32 arrays, see
#: :meth:`phasedb.spectral.pca.SpectralPCA.storage_state`), compresses the grids and model
#: arrays losslessly and writes HDF5's compact (1.10) object headers; 4 lets a model-only
#: tissue's model keep its scores as a cubic B-spline across wavelength (``scores_spline``,
#: :mod:`.score_spline`), which a reader of layout 3 would not find its scores in.
LAYOUT_VERSION = 4
#: Every layout version this code reads (exactly these integers).
READ_VERSIONS = frozenset({1, 2, 3, 4})
#: The first layout version whose models may store their scores as a spline.
SPLINE_LAYOUT = 4
#: HDF5 format bounds of the files written: 1.10's compact groups and object headers (the
#: earliest format spends about 1.5 kB more per group and a compressed dataset's chunk
#: index costs more than it saves).
HDF5_LIBVER = ("v110", "v110")
#: Lossless compression of the grids and model arrays (byte shuffle, then deflate). The
#: raw profiles are stored as they are: deflate gains little on measured numbers and
#: would slow every read.
COMPRESSION = {"compression": "gzip", "compression_opts": 6, "shuffle": True}
#: Arrays of fewer elements are stored contiguous (a compressed chunk costs more than it saves).
_COMPRESS_MIN_SIZE = 32
#: How a tissue is stored: raw profiles and models, or the models only (lossy).
STORE_MODES = ("both", "model")
FORMAT_NAME = "phasedb"
_REBUILD = "phasedb build"


@dataclass
class TissueRecord:
    """Everything stored for one tissue.

    Attributes
    ----------
    wavelength_nm : ndarray, shape (n,)
    theta_upper_deg : ndarray, shape (m,)
    cumulative : ndarray, shape (n, m), or None
        Fractions; row k is the profile at ``wavelength_nm[k]``. None for a tissue stored
        as a model only. For writing, also any object with ``shape`` and
        ``read(start, stop)`` (rows streamed in chunks of ``chunk_rows``).
    provenance : dict
        ``citation``, ``header``, ``files``, ``resolution_pct`` and optionally ``doi``.
    models : dict of str to dict
        Fitted models' states (name -> state dict), as :func:`write_state` stores them.
    store : {"both", "model"}
        Raw profiles and models, or the models only.
    stored_bytes : int
        Bytes of the tissue's datasets in the file (set when read; 0 before).
    chunk_rows : int
        Rows per write when ``cumulative`` is streamed.
    """

    wavelength_nm: np.ndarray
    theta_upper_deg: np.ndarray
    cumulative: object
    provenance: dict
    models: dict = field(default_factory=dict)
    store: str = "both"
    stored_bytes: int = 0
    chunk_rows: int = 256


@dataclass
class DatabaseContents:
    """A whole database in memory: tissues by name plus root metadata."""

    tissues: dict
    source_hash: str = ""
    layout_version: int = LAYOUT_VERSION
    created_by: str = ""


def _h5py():
    import h5py

    return h5py


# -- attributes: scalars and strings as they are, lists and dicts as JSON ------------------
#: Longest text stored inline by ``inline=True``, bytes (HDF5 keeps an object's header
#: messages below 64 KiB; longer text goes to the file's heap).
_INLINE_TEXT_BYTES = 16384


def set_text_attr(obj, key: str, text: str, *, inline: bool = False) -> None:
    """``obj.attrs[key] = text``. ``inline`` stores it as a fixed-length UTF-8 string in
    the object's header (read back as bytes, which :func:`read_attrs` and the readers
    decode): the first variable-length string of a file opens a 4 kB heap, which in a
    model-only database is as large as a model's components."""
    raw = text.encode("utf-8")
    if inline and len(raw) <= _INLINE_TEXT_BYTES:
        obj.attrs.create(key, np.bytes_(raw), dtype=_h5py().string_dtype("utf-8", max(1, len(raw))))
    else:
        obj.attrs[key] = text


def write_attrs(obj, mapping: dict, *, inline: bool = False) -> None:
    """Attributes: scalars as they are, lists and dicts as JSON; text through
    :func:`set_text_attr` (``inline``)."""
    for key, value in mapping.items():
        if isinstance(value, (list, tuple, dict)):
            set_text_attr(obj, key, json.dumps(value), inline=inline)
            obj.attrs[f"{key}.__json__"] = True
        elif isinstance(value, str):
            set_text_attr(obj, key, value, inline=inline)
        elif value is not None:
            obj.attrs[key] = value


def read_attrs(obj) -> dict:
    attrs = dict(obj.attrs)
    out = {}
    for key, value in attrs.items():
        if key == "__none__" or key.endswith(".__json__"):
            continue
        if attrs.get(f"{key}.__json__"):
            value = json.loads(value)
        elif isinstance(value, bytes):
            value = value.decode()
        elif isinstance(value, np.generic):
            value = value.item()
        out[key] = value
    return out


# -- generic state dicts --------------------------------------------------------------------
#: Units of a state array, from the suffix of its name (the project's naming convention).
_UNIT_SUFFIXES = (("_nm", "nm"), ("_deg", "deg"), ("_pct", "percent or percentage points"))


def _units_from_name(key: str) -> str:
    for suffix, unit in _UNIT_SUFFIXES:
        if key.endswith(suffix):
            return unit
    return "1"  # dimensionless: fractions, scores, components
def _array_dataset(group, key, data):
    """``group[key] = data``, losslessly compressed (:data:`COMPRESSION`, one chunk) unless
    small."""
    data = np.asarray(data)
    if data.size < _COMPRESS_MIN_SIZE:
        return group.create_dataset(key, data=data)
    return group.create_dataset(key, data=data, chunks=data.shape, **COMPRESSION)


def write_state(group, state: dict, *, compact: bool = False) -> None:
    """Store a model's state: arrays as datasets, scalars/strings as attributes.

    Nested dicts become subgroups. ``None`` values are stored as the attribute ``"__none__"``
    list so that :func:`read_state` returns them as None. ``compact`` stores the arrays
    losslessly compressed (:data:`COMPRESSION`) and the text inline
    (:func:`set_text_attr`): the values read back are the same.
    """
    nones, attrs = [], {}
    for key, value in state.items():
        if isinstance(value, dict):
            write_state(group.create_group(key), value, compact=compact)
        elif value is None:
            nones.append(key)
        elif isinstance(value, np.ndarray) or (
            isinstance(value, (list, tuple)) and not all(isinstance(v, str) for v in value)
        ):
            ds = (_array_dataset(group, key, value) if compact
                  else group.create_dataset(key, data=np.asarray(value)))
            set_text_attr(ds, "units", _units_from_name(key), inline=compact)
        else:
            attrs[key] = value
    write_attrs(group, attrs, inline=compact)
    if nones:
        set_text_attr(group, "__none__", json.dumps(nones), inline=compact)


def read_state(group, max_bytes: int | None = None) -> dict:
    """Inverse of :func:`write_state`.

    ``max_bytes`` (optional) bounds each dataset's size in memory, checked before reading.

    Raises
    ------
    ValueError
        A stored entry is neither a group nor a dataset, or the ``__none__`` list is not a
        JSON list of names (readers turn it into their one-line damage error).
    """
    h5py = _h5py()
    state = {}
    for key in group:
        obj = group.get(key)
        if isinstance(obj, h5py.Group):
            state[key] = read_state(obj, max_bytes)
        elif isinstance(obj, h5py.Dataset):
            if max_bytes is not None and obj.size * obj.dtype.itemsize > max_bytes:
                raise ValueError(f"dataset {obj.name} claims shape {obj.shape}, beyond the file's size")
            state[key] = read_whole(obj)
        else:
            raise ValueError(f"{group.name}/{key} is neither a group nor a dataset")
    state.update(read_attrs(group))
    nones = json.loads(group.attrs.get("__none__", "[]"))
    if not isinstance(nones, list) or not all(isinstance(k, str) for k in nones):
        raise ValueError(f"{group.name} has a malformed __none__ attribute")
    for key in nones:
        state[key] = None
    return state


# -- a model's scores stored as a spline ----------------------------------------------------
#: The entry of a model's state holding its scores as a spline (:mod:`.score_spline`).
SPLINE_KEY = "scores_spline"


def _write_model(group, state: dict) -> None:
    """A model's state (:func:`write_state`, compact). A spline block of its scores is one
    dataset, the coefficients, with the knots, kind, degree and digest as its attributes
    (a group and a dataset more would cost as much as the coefficients); the scores it
    decodes to are not stored again."""
    if SPLINE_KEY not in state:
        write_state(group, state, compact=True)
        return
    write_state(group, {k: v for k, v in state.items() if k not in ("scores", SPLINE_KEY)},
                compact=True)
    block = state[SPLINE_KEY]
    ds = _array_dataset(group, SPLINE_KEY, np.asarray(block["coefficients"]))
    set_text_attr(ds, "kind", str(block["kind"]), inline=True)
    ds.attrs["degree"] = int(block["degree"])
    ds.attrs["knot_index"] = np.asarray(block["knot_index"], dtype=np.int32)
    set_text_attr(ds, "sha256", str(block["sha256"]), inline=True)


#: The attributes of a stored spline block, exactly.
_SPLINE_ATTRS = frozenset({"kind", "degree", "knot_index", "sha256"})


def _read_model(group, max_bytes) -> dict:
    """A model's state as read back (:func:`read_state`), a spline block decoded into
    ``scores`` once, strictly (:func:`.score_spline.decode_block`); the block is kept
    under ``scores_spline`` as :func:`.score_spline.make_block` made it.

    Raises
    ------
    ValueError
        A damaged or inconsistent block: scores stored both ways, a block that is not a
        dataset with exactly its attributes, a model without the wavelengths or components
        to decode it against, a storage record that disagrees with what is stored, or any
        refusal of :func:`.score_spline.decode_block`.
    """
    state = read_state(group, max_bytes)
    storage = state.get("storage")
    said = storage.get("scores") if isinstance(storage, dict) else None
    said_kind = said.get("kind") if isinstance(said, dict) else None
    if SPLINE_KEY not in state:
        if said_kind == score_spline.KIND:
            raise ValueError("its storage record names a spline of the scores, but the file "
                             "holds none")
        return state
    if "scores" in state:
        raise ValueError("it stores its scores both as an array and as a spline")
    if said_kind != score_spline.KIND:
        raise ValueError("it holds a spline of its scores its storage record does not name")
    ds = group[SPLINE_KEY]
    if not isinstance(ds, _h5py().Dataset) or set(ds.attrs.keys()) != _SPLINE_ATTRS:
        raise ValueError(f"its spline of the scores is not a dataset with the attributes "
                         f"{sorted(_SPLINE_ATTRS)}")
    text = {k: ds.attrs[k] for k in ("kind", "sha256")}
    for k, v in text.items():
        if not isinstance(v, bytes):
            raise ValueError(f"its spline's {k} is not text")
    block = {"kind": text["kind"].decode("utf-8", "replace"), "degree": ds.attrs["degree"],
             "knot_index": ds.attrs["knot_index"], "coefficients": state[SPLINE_KEY],
             "sha256": text["sha256"].decode("utf-8", "replace")}
    w, comps = state.get("wavelengths_nm"), state.get("components")
    if not (isinstance(w, np.ndarray) and w.ndim == 1 and w.dtype.kind == "f"
            and w.size >= 2 and np.all(np.isfinite(w)) and np.all(np.diff(w) > 0)
            and isinstance(comps, np.ndarray) and comps.ndim == 2):
        raise ValueError("its spline of the scores lacks increasing wavelengths or a 2-d "
                         "components array to decode against")
    state["scores"] = score_spline.decode_block(block, w, comps.shape[0])
    state[SPLINE_KEY] = block
    return state


def _check_model_layout(tissues: dict, version: int, damaged) -> None:
    """Refuse a spline block in a file whose layout predates it."""
    if version >= SPLINE_LAYOUT:
        return
    for name, rec in tissues.items():
        for mname, state in rec.models.items():
            if SPLINE_KEY in state:
                raise damaged(f"tissue {name!r} model {mname!r} holds a spline of its scores, "
                              f"which layout {version} does not have (layout {SPLINE_LAYOUT})")


def state_bytes(state: dict) -> int:
    """Bytes ``state`` adds to a database file when stored as a model's entries are
    (compact, a spline block as one dataset, HDF5 1.10 headers): data and metadata,
    measured by writing it to an in-memory HDF5 file."""
    h5py = _h5py()
    import io

    def size(fill) -> int:
        buf = io.BytesIO()
        with h5py.File(buf, "w", libver=HDF5_LIBVER) as f:
            fill(f.create_group("m"))
        return buf.getbuffer().nbytes

    return size(lambda g: _write_model(g, state)) - size(lambda g: None)


# -- writing --------------------------------------------------------------------------------
@contextlib.contextmanager
def _signals_held():
    """Hold SIGINT, SIGTERM and SIGALRM (POSIX; the CLI re-raises a swallowed signal from a
    timer) so that they arrive after the block, not inside it."""
    hold = getattr(signal, "pthread_sigmask", None)
    if hold is None or threading.current_thread() is not threading.main_thread():
        yield
        return
    old = hold(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM, signal.SIGALRM})
    try:
        yield
    finally:
        hold(signal.SIG_SETMASK, old)


def _umask() -> int:
    """The process's umask: read from /proc on Linux, else set and restored at once."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError):
        pass
    mask = os.umask(0o022)  # elsewhere the only way to read it is to set it
    os.umask(mask)
    return mask


def _output_target(path: Path, force: bool):
    """The file to replace (symlinks followed) and the mode to give it; refuses bad targets."""
    if not str(path) or str(path) == ".":
        raise OutputError("the output path is empty; pass a file name (--out FILE)")
    target = Path(os.path.realpath(path))  # write through symlinks to the file they name
    try:
        st = os.stat(target)
    except FileNotFoundError:
        return target, 0o666 & ~_umask()  # a new file: the mode open() would give it
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror}; choose another --out") from None
    if not stat.S_ISREG(st.st_mode):
        what = ("a folder" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode)
                else "a socket" if stat.S_ISSOCK(st.st_mode) else "a device")
        raise OutputError(
            f"will not write {path}: it is {what}, not a regular file; choose a file name (--out FILE)"
        )
    if not st.st_mode & 0o222 and not force:
        raise OutputError(
            f"will not replace {path}: it is read-only (mode {stat.S_IMODE(st.st_mode):04o}); "
            "pass --force (force=True) to replace it, or choose another --out"
        )
    return target, stat.S_IMODE(st.st_mode)  # keep an existing file's mode


def atomic_write(path, write, verify=None, *, force: bool = False) -> Path:
    """Create or replace the file ``path`` atomically; returns the resolved path.

    ``write(tmp)`` writes the whole file to a temporary path in the target's folder,
    ``verify(tmp)`` (optional) reads it back and raises if it is wrong; only then is the
    temporary file flushed to disk and renamed over ``path`` (``os.replace``, atomic on
    POSIX and Windows). On any failure (or SIGINT/SIGTERM, which the CLI turns into
    exceptions) the temporary file is removed and the previous file at ``path``, if any, is
    untouched. Every phasedb file writer goes through here.

    A symlink is written through (its target is replaced, the link stays); an existing
    file keeps its mode; a new file gets the mode ``open()`` would give it (0666 less the
    umask: 0644 under umask 022).

    Parameters
    ----------
    path : path-like
        The target file.
    write : callable(pathlib.Path) -> None
        Writes the complete file.
    verify : callable(pathlib.Path) -> object, optional
        Reads the written file back and raises on any defect.
    force : bool, optional
        Replace a read-only (no write permission bit) file too.

    Raises
    ------
    OutputError
        The path is empty, names a folder, FIFO, device or socket, is read-only without
        ``force``, or its folder does not exist or is not writable.
    """
    text = os.fspath(path) if isinstance(path, (str, os.PathLike)) else str(path)
    if text.endswith(("/", os.sep)) and text.strip("/" + os.sep):
        # pathlib drops a trailing slash: "x.out/" would be written as the file x.out
        raise OutputError(f"will not write {text}: it ends with a slash, the name of a "
                          "folder; pass a file name (--out FILE)")
    path = Path(text) if text else Path("")
    target, mode = _output_target(path, force)
    folder = target.parent
    if not folder.is_dir():
        raise OutputError(
            f"cannot write {path}: folder {folder} does not exist; create it or choose "
            "another --out"
        )
    with _signals_held():  # a SIGINT/SIGTERM lands inside the try below, which cleans up
        try:
            fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=folder)
        except OSError as exc:
            raise OutputError(f"cannot write in {folder}: {exc.strerror}; choose another --out") from None
        tmp = Path(tmp_name)
    try:
        os.close(fd)
        write(tmp)
        if verify is not None:
            verify(tmp)  # check what was written before it replaces anything
        os.chmod(tmp, mode)
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return target


def write_database(path, contents: DatabaseContents, *, force: bool = False) -> Path:
    """Write ``contents`` to ``path`` atomically (:func:`atomic_write`); returns the resolved path.

    ``force`` replaces a read-only file (see :func:`atomic_write`).

    Raises
    ------
    DatabaseError
        If the target cannot be written (:class:`~phasedb.foundation.errors.OutputError`) or the
        written file fails verification; the previous file at ``path``, if any, is then
        unchanged.
    """

    return write_and_read_database(path, contents, force=force)[0]


def write_and_read_database(path, contents: DatabaseContents, *,
                            force: bool = False) -> tuple[Path, DatabaseContents]:
    """:func:`write_database`, also returning the contents its verification read back
    from the written file (a caller that opens the file next needs no second read)."""
    verified = []

    def write(tmp):
        _write_h5(tmp, contents)
        seal(tmp, FORMAT_NAME)

    written = atomic_write(path, write, lambda tmp: verified.append(read_database(tmp)),
                           force=force)
    return written, verified[0]


def _write_h5(tmp: Path, contents: DatabaseContents) -> None:
    h5py = _h5py()
    for name, rec in contents.tissues.items():
        if rec.store not in STORE_MODES:
            raise DatabaseError(f"tissue {name!r}: store must be one of {STORE_MODES}, got {rec.store!r}")
        if rec.store == "model" and not rec.models:
            raise DatabaseError(f"tissue {name!r} is stored as a model but has no model")
    with h5py.File(tmp, "w", userblock_size=USERBLOCK_BYTES, libver=HDF5_LIBVER) as f:
        # Every text inline (set_text_attr): no heap of variable-length strings.
        set_text_attr(f, "format", FORMAT_NAME, inline=True)
        f.attrs["layout_version"] = LAYOUT_VERSION
        set_text_attr(f, "created_by", contents.created_by, inline=True)
        set_text_attr(f, "source_hash", contents.source_hash, inline=True)
        tissues = f.create_group("tissues")
        for name in sorted(contents.tissues):
            rec = contents.tissues[name]
            g = tissues.create_group(name)
            for key, unit, data in (
                ("wavelength_nm", "nm", rec.wavelength_nm),
                ("theta_upper_deg", "deg", rec.theta_upper_deg),
            ):
                ds = _array_dataset(g, key, np.asarray(data, dtype=np.float64))
                set_text_attr(ds, "units", unit, inline=True)
            if rec.store == "both":
                _write_cumulative(g, rec)
            else:
                set_text_attr(g, "store", "model", inline=True)
            write_attrs(g, rec.provenance, inline=True)
            if rec.models:
                models = g.create_group("models")
                for mname, state in rec.models.items():
                    _write_model(models.create_group(mname), state)


def _write_cumulative(g, rec: TissueRecord) -> None:
    """The raw profiles: an array at once, or a row source streamed chunk by chunk."""
    if hasattr(rec.cumulative, "read"):
        n, m = rec.cumulative.shape
        ds = g.create_dataset("cumulative", shape=(n, m), dtype=np.float64,
                              chunks=(max(1, min(n, int(rec.chunk_rows))), m))
        for a in range(0, n, int(rec.chunk_rows)):
            b = min(n, a + int(rec.chunk_rows))
            ds[a:b] = rec.cumulative.read(a, b)
    else:
        ds = g.create_dataset("cumulative", data=np.asarray(rec.cumulative, dtype=np.float64))
    set_text_attr(ds, "units", "1", inline=True)
    set_text_attr(ds, "description", (
        "cumulative fraction of scattered radiation within each upper bin edge, "
        "integrated over solid angle, normalised at the last edge; row k at "
        "wavelength_nm[k]"
    ), inline=True)


# -- reading --------------------------------------------------------------------------------
#: Provenance attributes every tissue carries, with the types they must have.
_PROVENANCE_TYPES = {"citation": str, "header": str, "files": list, "resolution_pct": float}


def read_database(path) -> DatabaseContents:
    """Read and verify a whole database.

    Raises
    ------
    DatabaseError
        One line naming the file and the problem: missing, not a regular file, not HDF5
        (random bytes, truncated), a checksum that does not match, HDF5 of another program
        or of an older phasedb, a newer layout, or damaged contents.
    """
    path = path_argument(path, "path")
    if not path.exists():
        raise DatabaseError(
            f"no database at {path}; build one with 'phasedb build --out {path}' or omit "
            "--db to use the shipped data"
        )
    return read_sealed(path, _read_verified, what="phasedb database", rebuild=_REBUILD,
                       fix="rebuild it with 'phasedb build'")


def _text_attr(f, key, default=""):
    v = f.attrs.get(key, default)
    if isinstance(v, bytes):
        v = v.decode()
    if not isinstance(v, str):
        raise DatabaseError(f"attribute {key!r} is {v!r}, not text")
    return v


def _read_verified(f, path, max_bytes) -> DatabaseContents:
    h5py = _h5py()

    def damaged(why):
        return DatabaseError(f"{path} is damaged: {why}; rebuild it with 'phasedb build'")

    def newer(version):
        return DatabaseError(
            f"{path} has layout version {version}, this phasedb reads {LAYOUT_VERSION}; "
            "upgrade phasedb or rebuild the database with this version"
        )

    fmt = f.attrs.get("format")
    if isinstance(fmt, bytes):
        fmt = fmt.decode()
    if fmt != FORMAT_NAME:
        raise DatabaseError(
            f"{path} is an HDF5 file but not a phasedb database (no format='phasedb' "
            "attribute); pass a file written by 'phasedb build'"
        )
    version = check_version(f.attrs.get("layout_version"), READ_VERSIONS, damaged, newer)
    sizes: dict[str, int] = {}
    check_hard_links(f, damaged, storage=sizes)
    stored: dict[str, int] = {}  # each tissue's dataset bytes
    for key, size in sizes.items():
        top, _, rest = key.partition("/")
        if top == "tissues" and "/" in rest:
            tissue = rest.partition("/")[0]
            stored[tissue] = stored.get(tissue, 0) + size
    if "tissues" not in f or not isinstance(f["tissues"], h5py.Group):
        raise DatabaseError(f"{path} is damaged: no /tissues group; rebuild it with 'phasedb build'")
    tissues = {}
    for name, g in f["tissues"].items():
        if not isinstance(g, h5py.Group):
            raise damaged(f"/tissues/{name[:40]!r} is not a group")
        if not TISSUE_NAME_PATTERN.match(name):
            raise damaged(f"/tissues/{name[:40]!r} is not a tissue name")
        tissues[name] = _read_tissue(g, name, path, max_bytes, stored.get(name, 0))
    if not tissues:
        raise DatabaseError(f"{path} holds no tissues; rebuild it with 'phasedb build'")
    _check_model_layout(tissues, version, damaged)
    try:
        source_hash, created_by = _text_attr(f, "source_hash"), _text_attr(f, "created_by")
    except DatabaseError as exc:
        raise damaged(str(exc)) from None
    return DatabaseContents(
        tissues=tissues, source_hash=source_hash, layout_version=version, created_by=created_by,
    )


def _read_tissue(g, name, path, max_bytes, stored_bytes: int) -> TissueRecord:
    def damaged(why):
        return DatabaseError(
            f"{path} is damaged: tissue {name!r} {why}; rebuild it with 'phasedb build'"
        )

    store = g.attrs.get("store", "both")
    store = store.decode() if isinstance(store, bytes) else str(store)
    if store not in STORE_MODES:
        raise damaged(f"has store={store!r}, expected one of {STORE_MODES}")
    arrays = {}
    for key, ndim in (("wavelength_nm", 1), ("theta_upper_deg", 1), ("cumulative", 2)):
        if key == "cumulative" and store == "model":
            continue  # a model-only tissue keeps no raw profiles
        shape = (arrays["wavelength_nm"].size, arrays["theta_upper_deg"].size) if ndim == 2 else None
        a = read_array(g, key, damaged, ndim=ndim, shape=shape, kind="f", max_bytes=max_bytes)
        a = np.asarray(a, dtype=np.float64)
        if not np.all(np.isfinite(a)):
            raise damaged(f"dataset {key!r} holds non-finite values")
        arrays[key] = a
    wl, th, cum = arrays["wavelength_nm"], arrays["theta_upper_deg"], arrays.get("cumulative")
    if wl.size == 0 or th.size == 0:
        raise damaged("has empty or non-1-d wavelength/angle datasets")
    if np.any(np.diff(wl) <= 0) or np.any(np.diff(th) <= 0):
        raise damaged("wavelengths or angles do not increase strictly")
    if wl[0] <= 0 or th[0] <= 0 or th[-1] > 180:
        raise damaged("has a wavelength <= 0 nm or a bin edge outside (0, 180] deg")
    if cum is not None and (np.any(cum < 0) or np.any(np.diff(cum, axis=1) < 0)
                            or np.any(cum[:, -1] != 1.0)):
        raise damaged("has a cumulative that is negative, decreasing or does not end at 1")
    prov = read_attrs(g)
    prov.pop("store", None)
    for key, typ in _PROVENANCE_TYPES.items():
        value = prov.get(key)
        if typ is float and isinstance(value, int) and not isinstance(value, bool):
            value = prov[key] = float(value)
        if not isinstance(value, typ) or (typ is float and not (np.isfinite(value) and value >= 0)):
            raise damaged(f"provenance {key!r} is {value!r}, expected a {typ.__name__}")
    if not all(isinstance(x, str) for x in prov["files"]):
        raise damaged("provenance 'files' is not a list of names")
    models = {}
    if "models" in g:
        mg = g["models"]
        if not isinstance(mg, _h5py().Group):
            raise damaged("'models' is not a group")
        for mname in mg:
            sub = mg[mname]
            if not isinstance(sub, _h5py().Group):
                raise damaged(f"model {mname!r} is not a group")
            try:
                models[mname] = _read_model(sub, max_bytes)
            except ValueError as exc:
                raise damaged(f"model {mname!r}: {exc}") from None
    if store == "model" and not models:
        raise damaged("is stored as a model but has no models group")
    return TissueRecord(wl, th, cum, prov, models, store=store, stored_bytes=stored_bytes)
