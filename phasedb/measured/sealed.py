"""Sealed HDF5 files: a SHA-256 of the whole file in its user block, checked before parsing.

Every HDF5 file phasedb writes (databases, table sets) starts with a 512-byte HDF5 user
block (HDF5 itself skips it and finds its superblock at byte 512)::

    phasedb-checksum 1\\n
    kind <format name>\\n
    bytes <length of the file after the user block>\\n
    sha256 <64 hex digits>\\n
    NUL bytes up to byte 512

The digest covers the first three lines and every byte after the user block, so a change
anywhere in the file (data, attributes, HDF5's own metadata, the header) is caught. A reader
checks the header and the digest before h5py sees the file, and (up to
:data:`IN_MEMORY_BYTES`) lets h5py parse *those same bytes* from memory: h5py never sees a
damaged file, which is what keeps a flipped bit from being read silently wrong or from
hanging the HDF5 library. The checksum guards against damage, not against someone who
rewrites it: a file crafted and sealed again reaches the structural checks, and the HDF5
library itself may not survive crafted metadata.

After the checksum, readers still check structure (:func:`check_hard_links`,
:func:`read_array`), as a file can be crafted and sealed again.
"""

from __future__ import annotations

import hashlib
import io
import os
import re
from pathlib import Path

import numpy as np

from ..foundation.errors import DatabaseError

__all__ = ["USERBLOCK_BYTES", "IN_MEMORY_BYTES", "MAX_OBJECTS", "MAX_ATTRIBUTES", "seal",
           "open_sealed", "check_hard_links", "check_members", "read_array", "read_whole", "text_attr",
           "int_attr", "float_attr", "json_attr", "memory_budget", "check_version", "read_sealed"]

#: Size of the HDF5 user block holding the checksum header (a power of two >= 512).
USERBLOCK_BYTES = 512
_HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"
_HEADER = re.compile(
    rb"phasedb-checksum 1\nkind ([a-z0-9-]{1,40})\nbytes ([0-9]{1,20})\nsha256 ([0-9a-f]{64})\n\0*\Z"
)


#: Files up to this size are verified and parsed from the same bytes in memory; larger ones
#: are hashed in chunks from disk, then opened from disk.
IN_MEMORY_BYTES = 1 << 28
_CHUNK = 1 << 20


def _digest(kind: str, n_body: int, chunks) -> str:
    h = hashlib.sha256(f"phasedb-checksum 1\nkind {kind}\nbytes {n_body}\n".encode())
    for chunk in chunks:
        h.update(chunk)
    return h.hexdigest()


def _body_chunks(fh):
    """The bytes after the user block of the open file ``fh``, in chunks."""
    fh.seek(USERBLOCK_BYTES)
    while True:
        chunk = fh.read(_CHUNK)
        if not chunk:
            return
        yield chunk


def seal(path, kind: str, *, require_hdf5: bool = True) -> None:
    """Write the checksum header into the user block of the HDF5 file ``path``.

    The file must have been created with ``userblock_size=USERBLOCK_BYTES``;
    ``require_hdf5=False`` seals whatever follows the user block (for crafted test files).
    """
    path = Path(path)
    with open(path, "r+b") as fh:
        n_body = os.fstat(fh.fileno()).st_size - USERBLOCK_BYTES
        fh.seek(USERBLOCK_BYTES)
        if n_body < 0 or (require_hdf5 and fh.read(8) != _HDF5_SIGNATURE):
            raise RuntimeError(f"{path} has no {USERBLOCK_BYTES}-byte user block to seal")
        text = (f"phasedb-checksum 1\nkind {kind}\nbytes {n_body}\n"
                f"sha256 {_digest(kind, n_body, _body_chunks(fh))}\n").encode()
        fh.seek(0)
        fh.write(text + b"\0" * (USERBLOCK_BYTES - len(text)))


def open_sealed(path, *, what: str, rebuild: str):
    """Verify the checksum of ``path``, then open it with h5py.

    The header is read and checked first (a file of another kind costs 512 bytes of
    reading); files up to :data:`IN_MEMORY_BYTES` are then read whole, verified and parsed
    from those same bytes in memory, larger ones hashed in chunks and opened from disk.

    Parameters
    ----------
    path : path-like
        A regular file (FIFOs, devices and folders are refused before any read).
    what : str
        What the file should be, for messages ("phasedb database").
    rebuild : str
        The command that rebuilds it, for messages ("phasedb build").

    Returns
    -------
    (h5py.File, str, int)
        The open file (read-only), the kind named in its header and the file's size in
        bytes.

    Raises
    ------
    DatabaseError
        One line: not a regular file, unreadable, no phasedb checksum, or a checksum that
        does not match the content.
    """
    import h5py

    path = Path(path)
    if not path.is_file():
        raise DatabaseError(
            f"{path} is not a regular file (a folder, FIFO, device or socket); pass a "
            f"{what} file"
        )
    bad = f"{path} is not a readable HDF5 file (truncated, damaged or of another kind)"
    try:
        with open(path, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            head = fh.read(USERBLOCK_BYTES)
            if head[:8] == _HDF5_SIGNATURE:
                raise DatabaseError(
                    f"{path} is an HDF5 file but not a {what} of this version (no phasedb "
                    "checksum: the file of another program, or one written by an earlier "
                    f"phasedb, before its files carried checksums); rebuild it with '{rebuild}'"
                )
            m = _HEADER.match(head) if size > USERBLOCK_BYTES else None
            if m is None:
                raise DatabaseError(f"{bad}: no valid phasedb checksum header; rebuild it with '{rebuild}'")
            kind, n_body = m.group(1).decode(), size - USERBLOCK_BYTES
            data = fh.read() if size <= IN_MEMORY_BYTES else None
            chunks = [data] if data is not None else _body_chunks(fh)
            if int(m.group(2)) != n_body or m.group(3).decode() != _digest(kind, n_body, chunks):
                raise DatabaseError(
                    f"{bad}: its SHA-256 checksum does not match its content (the file changed "
                    f"after phasedb wrote it); rebuild it with '{rebuild}'"
                )
    except DatabaseError:
        raise
    except OSError as exc:  # DatabaseError is an OSError too: re-raised above
        raise DatabaseError(f"cannot read {path}: {exc.strerror}") from None
    try:
        source = io.BytesIO(head + data) if data is not None else path
        return h5py.File(source, "r"), kind, size
    except OSError:
        raise DatabaseError(f"{bad}; rebuild it with '{rebuild}'") from None


#: Most objects (groups and datasets, each link counted) a phasedb file may hold; a crafted
#: file of many hard links to the same group would otherwise take minutes to walk.
MAX_OBJECTS = 100_000
#: Most attributes one object of a phasedb file may carry (its layouts use a few dozen).
MAX_ATTRIBUTES = 1_000


def check_hard_links(group, damaged, *, max_objects: int = MAX_OBJECTS,
                     storage: dict | None = None) -> None:
    """Refuse soft and external links, externally stored datasets, a group reached twice (a
    hard-link cycle or a shared group), more than ``max_objects`` objects or more than
    :data:`MAX_ATTRIBUTES` attributes on one object, anywhere under ``group``.

    ``damaged(why)`` builds the exception to raise. The walk is iterative (a deep crafted
    tree cannot exhaust the stack) and counts links before opening them. ``storage``, if
    given, receives each dataset's bytes in the file by its path below ``group``
    (``"a/b"``), from the objects the walk opens anyway (opening an HDF5 object costs more
    than reading a small one).
    """
    import h5py

    seen = set()
    todo = [(group, "")]
    n = 0
    while todo:
        g, path = todo.pop()
        key = _address(g)
        if key in seen:
            raise damaged(f"{g.name} is reached by more than one link (phasedb files hold no "
                          "shared or cyclic groups)")
        seen.add(key)
        _check_attribute_count(g, damaged)
        n += len(g)
        if n > max_objects:
            raise damaged(f"holds more than {max_objects} objects")
        for name in g:
            link = g.get(name, getlink=True)
            if not isinstance(link, h5py.HardLink):
                raise damaged(f"{g.name}/{name} is a {type(link).__name__}, phasedb files hold none")
            obj = g[name]
            if isinstance(obj, h5py.Group):
                todo.append((obj, f"{path}{name}/"))
            elif isinstance(obj, h5py.Dataset):
                if obj.external:
                    raise damaged(f"{obj.name} is stored in an external file")
                _check_attribute_count(obj, damaged)
                if storage is not None:
                    storage[path + name] = int(obj.id.get_storage_size())


def _address(obj):
    """A key naming the HDF5 object ``obj`` itself (not the link that reached it)."""
    import h5py

    info = h5py.h5o.get_info(obj.id)
    return getattr(info, "token", None) or info.addr


def _check_attribute_count(obj, damaged) -> None:
    if len(obj.attrs) > MAX_ATTRIBUTES:
        raise damaged(f"{obj.name} carries {len(obj.attrs)} attributes, more than the "
                      f"{MAX_ATTRIBUTES} a phasedb file has")


def check_members(group, required, optional, damaged) -> None:
    """Refuse a group whose members are not the ``required`` names plus any of ``optional``."""
    names = set(group)
    missing = sorted(set(required) - names)
    extra = sorted(names - set(required) - set(optional))
    if missing:
        raise damaged(f"{group.name} has no {missing[0]!r}")
    if extra:
        raise damaged(f"{group.name} holds {extra[0]!r}, which its layout has not")


def text_attr(obj, key, damaged, *, max_chars: int = 1 << 24) -> str:
    """Attribute ``key`` of ``obj`` as text (str or UTF-8 bytes, no NUL), else ``damaged``."""
    value = obj.attrs.get(key)
    if isinstance(value, bytes):
        try:
            value = value.decode("utf-8")
        except UnicodeDecodeError:
            raise damaged(f"attribute {key!r} is not UTF-8 text") from None
    if not isinstance(value, str) or "\0" in value or len(value) > max_chars:
        raise damaged(f"attribute {key!r} is {_short(value)}, not text")
    return value


def int_attr(obj, key, damaged, *, lo: int, hi: int) -> int:
    """Attribute ``key`` as an int in [lo, hi] (an HDF5 integer, not a bool or float)."""
    value = obj.attrs.get(key)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or not lo <= int(value) <= hi:
        raise damaged(f"attribute {key!r} is {_short(value)}, not an integer in [{lo}, {hi}]")
    return int(value)


def float_attr(obj, key, damaged, *, lo: float, hi: float = float("inf"), nan: bool = False) -> float:
    """Attribute ``key`` as a float in [lo, hi] (finite; NaN too when ``nan``)."""
    value = obj.attrs.get(key)
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise damaged(f"attribute {key!r} is {_short(value)}, not a number")
    v = float(value)
    if not ((nan and v != v) or (np.isfinite(v) and lo <= v <= hi)):
        raise damaged(f"attribute {key!r} is {v!r}, not a finite number in [{lo:g}, {hi:g}]")
    return v


def json_attr(obj, key, damaged, *, max_chars: int = 1 << 24):
    """Attribute ``key``: a JSON text of plain values (no NaN or Infinity), parsed."""
    import json

    def constant(name):
        raise ValueError(f"{name} is not a JSON number")

    text = text_attr(obj, key, damaged, max_chars=max_chars)
    try:
        return json.loads(text, parse_constant=constant)
    except (ValueError, RecursionError) as exc:
        raise damaged(f"attribute {key!r} is not plain JSON ({str(exc)[:60]})") from None


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def read_array(group, key, damaged, *, ndim: int, shape=None, kind="f", max_bytes: int):
    """Read dataset ``group[key]`` after checking its type and shape against the layout.

    Parameters
    ----------
    group : h5py.Group
    key : str
    damaged : callable(str) -> Exception
    ndim : int
        Required number of dimensions.
    shape : tuple of int or None, optional
        Required shape (``None`` entries: any length).
    kind : str
        Accepted numpy dtype kinds ("f" float, "i" integer, "O"/"S" strings).
    max_bytes : int
        Most bytes the dataset may take in memory (see :func:`memory_budget`); more is
        refused before any read.

    Returns
    -------
    ndarray
    """
    import h5py

    if key not in group:
        raise damaged(f"has no dataset {key!r}")
    ds = group[key]
    if not isinstance(ds, h5py.Dataset):
        raise damaged(f"{key!r} is not a dataset")
    if len(ds.shape or ()) != ndim:
        raise damaged(f"dataset {key!r} has shape {ds.shape}, expected {ndim} dimension(s)")
    if shape is not None and any(want is not None and got != want for got, want in zip(ds.shape, shape)):
        raise damaged(f"dataset {key!r} has shape {ds.shape}, expected {tuple(shape)}")
    need = int(np.prod(ds.shape, dtype=object)) * ds.dtype.itemsize
    if need > max_bytes:
        raise damaged(
            f"dataset {key!r} claims shape {ds.shape} ({need / 1e9:.3g} GB in memory), more "
            f"than a file of this size can hold ({max_bytes / 1e9:.3g} GB)"
        )
    if ds.dtype.kind not in kind and not (kind == "O" and h5py.check_string_dtype(ds.dtype)):
        raise damaged(f"dataset {key!r} has type {ds.dtype}")
    return read_whole(ds)


def read_whole(ds):
    """``ds[()]``, the same value and type, for a numeric dataset through h5py's low-level
    read (a third of the time of ``ds[()]``, which asks the file for its shape, type and
    layout again on each read; a database holds a dozen small datasets per tissue).
    Other datasets (strings, compounds) are read by ``ds[()]``."""
    import h5py

    dsid = ds.id
    dtype = dsid.dtype
    if dtype.kind not in "fiub" or dtype.subdtype is not None or dtype.fields is not None:
        return ds[()]
    out = np.empty(dsid.shape, dtype=dtype)
    if out.size:
        dsid.read(h5py.h5s.ALL, h5py.h5s.ALL, out)
    return out[()] if out.ndim == 0 else out


def memory_budget(file_bytes: int) -> int:
    """Most bytes one dataset of a file of ``file_bytes`` may expand to when read.

    phasedb's layouts store arrays at most 64-fold compressed, so a dataset claiming more
    (for example a chunked dataset with no chunks written, read as fill values) is crafted.
    """
    return 64 * int(file_bytes) + (1 << 20)


#: What h5py and numpy raise at damaged contents that a reader's own checks did not name.
READ_ERRORS = (OSError, KeyError, ValueError, TypeError, RuntimeError)


def read_sealed(path, read, *, what: str, rebuild: str, fix: str, more_errors=(),
                detail_chars=None):
    """``read(f, path, max_bytes)`` on the sealed file ``path``, opened by :func:`open_sealed`.

    The one skeleton of phasedb's strict readers: ``read``'s own DatabaseError passes
    through; any other error of reading (:data:`READ_ERRORS` and ``more_errors``) becomes
    one line, ``"{path} is damaged ({error}: {detail}); {fix}"``, the detail cut to
    ``detail_chars`` characters if given. ``max_bytes`` is :func:`memory_budget` of the
    file's size; ``what`` and ``rebuild`` are :func:`open_sealed`'s.
    """
    f, _kind, nbytes = open_sealed(path, what=what, rebuild=rebuild)
    try:
        with f:
            return read(f, path, memory_budget(nbytes))
    except DatabaseError:
        raise
    except READ_ERRORS + tuple(more_errors) as exc:
        detail = str(exc) if detail_chars is None else str(exc)[:detail_chars]
        raise DatabaseError(
            f"{path} is damaged ({type(exc).__name__}: {detail}); {fix}"
        ) from None


def check_version(value, known, damaged, newer):
    """The layout version ``value`` as an int if it is exactly an integer in ``known``.

    ``damaged(why)`` and ``newer(version)`` build the exceptions: a bool, float, string
    or array is damage; an integer above every known version asks for a newer phasedb.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise damaged(f"layout_version is {value!r}, not an integer")
    version = int(value)
    if version in known:
        return version
    if version > max(known):
        raise newer(version)
    raise damaged(f"layout version {version} is not one this phasedb reads ({sorted(known)})")
