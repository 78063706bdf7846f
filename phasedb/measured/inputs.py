"""Input files are checked before they are read: a regular file, of bounded size.

A FIFO given as a measurement or scene file would block the read for ever, ``/dev/zero``
would fill the memory, ``/dev/urandom`` would be decoded for minutes. :func:`read_input`
opens without blocking (``O_NONBLOCK``: a FIFO opens at once), checks the opened file itself
(no race between a check and the open), refuses anything but a regular file and reads at
most :func:`max_input_bytes` bytes (the environment variable ``PHASEDB_MAX_INPUT_BYTES``
raises or lowers the limit).
"""

from __future__ import annotations

import os
import stat
from pathlib import Path

__all__ = ["DEFAULT_MAX_INPUT_BYTES", "LIMIT_VARIABLE", "max_input_bytes", "read_input",
           "path_argument"]

#: Largest input file read by default: 256 MiB (the shipped measurements are 4 kB; 10**5
#: profiles of 13 angles as CSV are about 10 MB).
DEFAULT_MAX_INPUT_BYTES = 256 << 20
#: The environment variable that sets another limit (bytes, a plain integer).
LIMIT_VARIABLE = "PHASEDB_MAX_INPUT_BYTES"


def max_input_bytes(error) -> int:
    """The input size limit in bytes: ``$PHASEDB_MAX_INPUT_BYTES``, else the default.

    ``error(message)`` builds the exception for a malformed variable.
    """
    text = os.environ.get(LIMIT_VARIABLE)
    if text is None or not text.strip():
        return DEFAULT_MAX_INPUT_BYTES
    text = text.strip()
    if not (text.isascii() and text.isdigit()) or int(text) < 1:
        raise error(f"{LIMIT_VARIABLE}={text[:40]!r} is not a positive whole number of bytes; "
                    f"set it like {LIMIT_VARIABLE}={DEFAULT_MAX_INPUT_BYTES}")
    return int(text)


def path_argument(path, name: str) -> Path:
    """``path`` as a Path if it is a path (str or os.PathLike, not empty), else a one-line
    ParameterTypeError naming the parameter ``name`` (``Path(5)`` raises deep inside)."""
    from ..foundation.errors import ParameterTypeError

    if not isinstance(path, (str, os.PathLike)) or not str(os.fspath(path)):
        raise ParameterTypeError(f"{name} must be a file path (str or os.PathLike), got {path!r:.60}")
    return Path(path)


def _kind(mode: int) -> str:
    return ("a folder" if stat.S_ISDIR(mode) else "a FIFO" if stat.S_ISFIFO(mode)
            else "a socket" if stat.S_ISSOCK(mode) else "a device")


def read_input(path, what: str, error) -> bytes:
    """The bytes of the input file ``path``, checked to be a regular file within the limit.

    Parameters
    ----------
    path : path-like
    what : str
        What the file should be, for messages ("measurement file", "scene file").
    error : callable(str) -> Exception
        Builds the one-line exception (the caller's error class, naming the file).

    Raises
    ------
    The ``error`` exception: missing, unreadable, not a regular file (a folder, FIFO, device
    or socket) or larger than the limit (the message names the variable that raises it).
    """
    path = path_argument(path, "path")
    limit = max_input_bytes(error)
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        raise error(f"no {what} at {path}; check the path") from None
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise error(f"{path} is {_kind(st.st_mode)}, not a regular file; pass a {what}")
        if st.st_size > limit:
            raise error(_too_big(path, what, st.st_size, limit))
        with os.fdopen(fd, "rb", closefd=False) as fh:
            data = fh.read(limit + 1)
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror or exc}") from None
    finally:
        os.close(fd)
    if len(data) > limit:  # it grew while read
        raise error(_too_big(path, what, len(data), limit))
    return data


def _too_big(path, what, size, limit) -> str:
    return (f"{path} holds more than {limit} bytes ({size} or more), more than a {what} "
            f"may; set {LIMIT_VARIABLE} to a larger number of bytes to read it")
