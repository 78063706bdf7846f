"""Reading and validating measurement files (CSV of cumulative profiles in percent).

The format is the one of ``data/bruls_vanderleun_1984.csv``::

    # provenance: free text, one or more comment lines (citation, quantity, units, ...)
    tissue,wavelength_nm,2.5,7.5,...,62.5
    stratum_corneum,254,9.3,40.2,...,100.0

Column headers after the first two are the bins' upper edges in degrees (strictly
increasing in (0, 180]); cells are the cumulative percentage of transmitted radiation within
each edge, normalised to 100 at the last one. Every value is checked; the first problem found
raises a :class:`~phasedb.foundation.errors.DataFileError` naming the file, the line, the column and
the way out. Parsing is pure: the caller gives the text (:func:`parse_csv`) or the path
(:func:`load_csv`).

Speed: a file whose rows are all plain (``name,number,...``, no spaces, signs, exponents or
quotes: every generated file) is converted a block of rows at a time with whole-array checks
(:func:`_plain_rows`); any other file, and every file with a problem, is read row by row,
which gives the same profiles and is the one place that words the errors.
"""

from __future__ import annotations

import csv
import decimal
import hashlib
import itertools
import math
import re
from decimal import Decimal
from pathlib import Path

import numpy as np

from ..foundation.errors import DataFileError
from ..foundation.numerics import parse_number
from .inputs import read_input
from .profile import Profile

__all__ = ["load_csv", "parse_csv", "parse_decimal", "NORMALISATION_TOLERANCE_PCT",
           "TISSUE_NAME_PATTERN", "WAVELENGTH_RANGE_NM"]

#: A last value within this many percentage points of 100 is accepted as normalised
#: (half the 0.1 % resolution of the published values).
NORMALISATION_TOLERANCE_PCT = 0.05

#: Tissue names become HDF5 group names and CLI arguments: keep them plain.
TISSUE_NAME_PATTERN = re.compile(r"^[A-Za-z][A-Za-z0-9_\-]*$")

#: Wavelengths a measurement may have, nm: extreme ultraviolet (10 nm) to far infrared (1 mm).
WAVELENGTH_RANGE_NM = (10.0, 1.0e6)

_HEADER_START = ("tissue", "wavelength_nm")
#: Line ends: LF, CRLF and CR alone (old Mac files), nothing else.
_LINE_END = re.compile(r"\r\n|\r|\n")


def load_csv(path, *, renormalize: bool = False) -> list[Profile]:
    """Read and validate one measurement file.

    Parameters
    ----------
    path : str or path-like
        The CSV file.
    renormalize : bool, optional
        If True, a profile whose last value is not 100 (within
        :data:`NORMALISATION_TOLERANCE_PCT`) is divided by its last value instead of being
        rejected.

    Returns
    -------
    list of Profile
        In file order, ``source="measured"``, each with provenance ``file``, ``sha256``,
        ``header`` (the comment lines) and ``resolution_pct``.

    Raises
    ------
    DataFileError
        If the file is missing, unreadable, not a regular file, larger than
        :func:`phasedb.measured.inputs.max_input_bytes`, empty, or any value fails
        validation.
    """
    path = Path(path)
    raw = read_input(path, "measurement file", DataFileError)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise DataFileError(
            "is not UTF-8 text; save the measurements as a UTF-8 CSV file", path=path
        ) from None
    return parse_csv(
        text, name=str(path), renormalize=renormalize, sha256=hashlib.sha256(raw).hexdigest()
    )


def parse_csv(
    text: str, *, name: str = "<string>", renormalize: bool = False, sha256: str | None = None
) -> list[Profile]:
    """Parse and validate the text of a measurement file; see :func:`load_csv`."""
    if sha256 is None:
        sha256 = hashlib.sha256(text.encode("utf-8")).hexdigest()
    lines = _LINE_END.split(text)
    comments, header, theta_deg, start = _preamble(lines, name)
    # Files of plain rows (all but hand-edited ones) are read a block of rows at a time;
    # anything else, including every error, goes row by row, which names the cell.
    plain = _plain_rows(lines[start:], len(header), renormalize) if header else None
    if plain is None:
        plain = _checked_rows(lines, start, header, name, renormalize)
    tissues, wavelengths_nm, cumulative, decimals = plain
    # The resolution (one unit of the last decimal written) is a property of the file.
    provenance = {
        "file": Path(name).name,
        "sha256": sha256,
        "header": "\n".join(comments),
        "resolution_pct": 10.0 ** (-decimals),
    }
    return Profile._rows(tissues, wavelengths_nm, theta_deg, cumulative, source="measured",
                         provenance=provenance)


def _checked_rows(lines, start, header, name, renormalize):
    """The data rows read and checked one by one: tissues, wavelengths, cumulative, decimals."""
    rows = _data_rows(lines, start, header, name)
    tissues, wavelengths, cumulative = [], [], []
    seen: dict[tuple[str, float], int] = {}
    decimals = 0
    for lineno, cells in rows:
        tissue, wavelength_nm, values, digits = _parse_row(cells, header, name, lineno)
        key = (tissue, wavelength_nm)
        if key in seen:
            raise DataFileError(
                f"duplicate measurement of {tissue} at {wavelength_nm:g} nm (first on line "
                f"{seen[key]}); keep one row per (tissue, wavelength)",
                path=name,
                line=lineno,
            )
        seen[key] = lineno
        decimals = max(decimals, digits)
        tissues.append(tissue)
        wavelengths.append(wavelength_nm)
        cumulative.append(_normalise(cells[2:], values, renormalize, name, lineno, header[-1]))
    return tissues, np.array(wavelengths), np.stack(cumulative), decimals


def _preamble(lines, name):
    """The comment lines before the header, the header's cells, its angles, and the index
    of the line after it (header None and index len(lines) when there is no header)."""
    comments: list[str] = []
    for index, line in enumerate(lines):
        stripped = line.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            comments.append(stripped[1:].strip())
            continue
        header = _cells(stripped, name, index + 1)
        return comments, header, _parse_header(header, name, index + 1), index + 1
    return comments, None, None, len(lines)


def _data_rows(lines, start, header, name):
    """The data rows after the header: (line number, stripped cells)."""
    rows = []
    for lineno, line in enumerate(lines[start:], start=start + 1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        rows.append((lineno, _cells(stripped, name, lineno)))
    if header is None or not rows:
        what = "no header line" if header is None else "a header but no measurements"
        raise DataFileError(
            f"the file is empty ({what}); a measurement file needs a header "
            f"'tissue,wavelength_nm,<upper edges in degrees>' and one row per profile",
            path=name,
        )
    return rows


def _cells(stripped: str, name, lineno) -> list[str]:
    """The stripped cells of one line of CSV."""
    try:
        return [c.strip() for c in next(csv.reader([stripped]))]
    except csv.Error as exc:  # e.g. a cell longer than csv.field_size_limit()
        raise DataFileError(
            f"is not readable as CSV ({exc}); write one row per line, cells separated by ','",
            path=name,
            line=lineno,
        ) from None


#: Rows converted at a time by :func:`_plain_rows` (a few MB of cell strings).
_BLOCK_ROWS = 8192
#: A character that no plain number cell holds (a sign, an exponent, a space, a quote...).
_NOT_PLAIN = re.compile(r"[^0-9.,]")


def _plain_rows(lines, n_columns: int, renormalize: bool):
    """The data rows, read a block at a time if every one is plain; else None.

    Plain: ``name,number,...`` with exactly the header's columns, a valid tissue name, cells
    of digits and at most one '.' (no sign, exponent, space or quote), wavelengths in range,
    values in [0, 100] and non-decreasing, no (tissue, wavelength) twice, and each row
    normalised (or ``renormalize``). Exactly the rows :func:`_parse_row` and
    :func:`_normalise` accept, with the same numbers to the last bit: a cell of digits and
    one point is what :data:`phasedb.foundation.numerics.DECIMAL_PATTERN` accepts; ``float(cell + "e-2")`` is the double
    nearest cell / 100, as ``float(Decimal(cell) / 100)`` is when the cell has no more
    digits than the decimal context's precision (checked); the rest is the same arithmetic
    on whole arrays. If any row is not plain this returns None and the caller reads the
    file row by row, which accepts the row or names its problem.
    """
    lines = [line for line in lines if line]
    if not lines:
        return None
    n_values = n_columns - 2
    max_digits = min(28, decimal.getcontext().prec)
    lo, hi = WAVELENGTH_RANGE_NM
    tissues, wavelengths, cumulative = [], [], []
    decimals = 0
    for a in range(0, len(lines), _BLOCK_ROWS):
        block = lines[a:a + _BLOCK_ROWS]
        if set(map(str.count, block, itertools.repeat(",", len(block)))) != {n_columns - 1}:
            return None
        cells = ",".join(block).split(",")
        names = cells[0::n_columns]
        distinct = set(names)
        if not all(TISSUE_NAME_PATTERN.match(t) for t in distinct) or max(
                map(len, distinct)) > csv.field_size_limit():
            return None
        del cells[0::n_columns]
        if _NOT_PLAIN.search(",".join(cells)) or max(map(len, cells)) > max_digits:
            return None
        try:
            numbers = np.fromiter(map(float, cells), dtype=np.float64, count=len(cells))
        except ValueError:  # an empty cell, "." or two points
            return None
        numbers = numbers.reshape(len(block), n_values + 1)
        wl, values = numbers[:, 0], numbers[:, 1:]
        if not (np.all(wl >= lo) and np.all(wl <= hi) and np.all(values <= 100.0)
                and np.all(np.diff(values, axis=1) >= 0)):
            return None
        last = values[:, -1]
        near = np.abs(last - 100.0) <= NORMALISATION_TOLERANCE_PCT + 1e-9
        if not np.all(near | (bool(renormalize) & (last > 0))):
            return None
        out = values / last[:, None]
        del cells[0::n_values + 1]  # the value cells only (wavelengths are not divided)
        text = ",".join(cells)
        hundred = last == 100.0
        if np.any(hundred):
            scaled = (text.replace(",", "e-2,") + "e-2").split(",")
            out[hundred] = np.fromiter(map(float, scaled), dtype=np.float64,
                                       count=len(scaled)).reshape(values.shape)[hundred]
        # Digits after the point of the value cells: the longest run of digits after a '.'.
        while decimals < max_digits and re.search(rf"\.[0-9]{{{decimals + 1}}}", text):
            decimals += 1
        tissues.extend(names)
        wavelengths.append(wl)
        cumulative.append(out)
    wavelengths = np.concatenate(wavelengths)
    if len(set(zip(tissues, wavelengths.tolist()))) != len(tissues):
        return None
    return tissues, wavelengths, np.concatenate(cumulative), decimals


def _parse_row(cells, header, name, lineno):
    """One data row: tissue, wavelength (nm), cumulative values (%) and decimals written."""
    if len(cells) != len(header):
        raise DataFileError(
            f"has {len(cells)} columns, the header has {len(header)}; "
            "give the tissue, the wavelength and one value per angle",
            path=name,
            line=lineno,
        )
    tissue = cells[0]
    if not TISSUE_NAME_PATTERN.match(tissue):
        raise DataFileError(
            f"tissue name {tissue!r} is not a plain name; use letters, digits, '_' "
            "or '-', starting with a letter (e.g. stratum_corneum)",
            path=name,
            line=lineno,
            column="tissue",
        )
    wavelength_nm = _number(cells[1], name, lineno, "wavelength_nm")
    lo, hi = WAVELENGTH_RANGE_NM
    if not lo <= wavelength_nm <= hi:
        raise DataFileError(
            f"wavelength {cells[1]} nm is {'not positive' if wavelength_nm <= 0 else 'outside'} "
            f"the physical range {lo:g}-{hi:g} nm (extreme ultraviolet to far infrared); give "
            "the wavelength in nm",
            path=name,
            line=lineno,
            column="wavelength_nm",
        )
    values = np.empty(len(cells) - 2)
    decimals = 0
    for j, cell in enumerate(cells[2:]):
        col = header[j + 2]
        v = _number(cell, name, lineno, col)
        if not 0.0 <= v <= 100.0:
            raise DataFileError(
                f"value {cell} is outside [0, 100]; cumulative values are percentages",
                path=name,
                line=lineno,
                column=col,
            )
        if j and v < values[j - 1]:
            raise DataFileError(
                f"cumulative decreases from {values[j - 1]:g} to {cell}; a cumulative "
                "fraction never decreases with angle (check for a transposed or "
                "mistyped value)",
                path=name,
                line=lineno,
                column=col,
            )
        values[j] = v
        decimals = max(decimals, _decimal_digits(cell))
    return tissue, wavelength_nm, values, decimals


def _parse_header(cells, name, lineno) -> np.ndarray:
    if len(cells) < 3 or tuple(c.lower() for c in cells[:2]) != _HEADER_START:
        raise DataFileError(
            f"header {','.join(cells)!r} does not start with 'tissue,wavelength_nm' followed "
            "by the upper bin edges in degrees",
            path=name,
            line=lineno,
        )
    theta = np.empty(len(cells) - 2)
    for j, cell in enumerate(cells[2:]):
        col = j + 3
        theta[j] = _number(cell, name, lineno, f"{col} (header)")
        if not 0.0 < theta[j] <= 180.0:
            raise DataFileError(
                f"angle {cell} deg is outside (0, 180]; headers are upper bin edges in degrees",
                path=name,
                line=lineno,
                column=col,
            )
        if j and theta[j] <= theta[j - 1]:
            raise DataFileError(
                f"angles do not increase ({theta[j - 1]:g} then {cell} deg); list the upper "
                "bin edges in increasing order",
                path=name,
                line=lineno,
                column=col,
            )
    return theta


#: The one number reader of phasedb (files and command line): a plain decimal, else None.
parse_decimal = parse_number


def _number(cell: str, name, lineno, column) -> float:
    v = parse_decimal(cell)
    if v is None or not math.isfinite(v):
        raise DataFileError(
            f"cell {cell!r} is not a finite number; write a plain decimal number (no NaN, "
            "no units, no '_' digit separators, '.' as decimal separator)",
            path=name,
            line=lineno,
            column=column,
        )
    return v


def _decimal_digits(cell: str) -> int:
    mantissa = cell.lower().split("e")[0]
    return len(mantissa.split(".")[1]) if "." in mantissa else 0


def _normalise(cells, values, renormalize, name, lineno, last_col) -> np.ndarray:
    """Percent -> fractions in [0, 1] ending at exactly 1.

    A profile normalised to exactly 100 is divided by 100 in decimal arithmetic, so each
    fraction is the double nearest the written value / 100 (``float("2.6") / 100`` is not).
    Otherwise each value is divided by the last (``x / x == 1`` exactly in IEEE arithmetic).
    """
    last = values[-1]
    if last == 100.0:
        return np.array([float(Decimal(c) / 100) for c in cells])
    if abs(last - 100.0) <= NORMALISATION_TOLERANCE_PCT + 1e-9:
        return values / last
    if renormalize and last > 0:
        return values / last
    raise DataFileError(
        f"last value {last:g} is not 100 (within {NORMALISATION_TOLERANCE_PCT} percentage "
        "points); profiles are normalised at the last measured angle. Pass "
        "renormalize=True (phasedb build --renormalize) to divide by the last value",
        path=name,
        line=lineno,
        column=last_col,
    )
