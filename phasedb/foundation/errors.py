"""The exceptions phasedb raises.

Every error phasedb raises for bad input is a :class:`PhaseDBError`; each child also
subclasses the builtin exception a caller would naturally catch (``ValueError`` for bad
values, ``KeyError`` for unknown names, ``OSError`` for unreadable files), so code that
knows nothing of phasedb still handles them. Messages name the parameter, the bad value
and the way out.
"""

from __future__ import annotations

__all__ = [
    "PhaseDBError",
    "ParameterError",
    "ParameterTypeError",
    "DataFileError",
    "UnknownTissueError",
    "WavelengthError",
    "DatabaseError",
    "OutputError",
    "MissingDependencyError",
    "InfeasibleMeasurementError",
    "unknown_name_error",
]


class PhaseDBError(Exception):
    """Base class of every error phasedb raises on purpose."""

    def __str__(self) -> str:  # KeyError would otherwise quote the message
        return str(self.args[0]) if self.args else ""


class ParameterError(PhaseDBError, ValueError):
    """A function argument outside its valid domain (g outside [-1, 1], size < 0, ...)."""


class ParameterTypeError(ParameterError, TypeError):
    """A function argument of the wrong type (None, a bool or a string where a number goes).

    Both a :class:`ParameterError` (``ValueError``) and a ``TypeError``.
    """


class DataFileError(PhaseDBError, ValueError):
    """A measurement file that cannot be read or fails validation.

    Attributes
    ----------
    path : str or None
        The file.
    line : int or None
        1-based line number in the file.
    column : str or None
        The column header (or 1-based column number) of the offending cell.
    """

    def __init__(self, message: str, *, path=None, line=None, column=None):
        where = []
        if path is not None:
            where.append(str(path))
        if line is not None:
            where.append(f"line {line}")
        if column is not None:
            where.append(f"column {column}")
        prefix = ", ".join(where)
        super().__init__(f"{prefix}: {message}" if prefix else message)
        self.path, self.line, self.column = path, line, column


class UnknownTissueError(PhaseDBError, KeyError):
    """A tissue name the database does not hold."""


class WavelengthError(PhaseDBError, ValueError):
    """A wavelength that is not measured, or outside a tissue's measured range."""


class DatabaseError(PhaseDBError, OSError):
    """A database file that is missing, damaged, of another program or of a newer layout."""


class OutputError(DatabaseError):
    """An output path phasedb will not write: not a regular file, read-only, no folder.

    A :class:`DatabaseError` (and so an ``OSError``) for callers that caught write
    failures as such before this class existed.
    """


class MissingDependencyError(PhaseDBError, ImportError):
    """An optional package a feature needs is not installed (the message names the extra)."""


class InfeasibleMeasurementError(ParameterError):
    """A measurement that no single-scattering phase function produces under the stated
    sample (optical thickness, albedo, indices): the message says why and what to change."""


def unknown_name_error(kind: str, name, valid, cls=ParameterError) -> PhaseDBError:
    """Build the error for a name missing from a registry, listing the valid names.

    Parameters
    ----------
    kind : str
        What the name names ("metric", "interpolation method", ...).
    name : object
        The name the caller gave.
    valid : iterable of str
        The names that exist.
    cls : type, optional
        The exception class to build.
    """
    names = ", ".join(repr(v) for v in sorted(valid))
    return cls(f"unknown {kind} {name!r}; valid names are {names}")
