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
(:func:`load_csv`). :func:`load_csv_table` and :func:`parse_csv_table` give the same profiles
as one :class:`~phasedb.measured.profile.ProfileTable` of arrays (what a build reads: no
object per profile).

Speed: a file whose rows are all plain (``name,number,...``, no spaces, signs, exponents or
quotes: every generated file) is converted a block of rows at a time from its bytes, with
whole-array checks and exact integer arithmetic (:func:`_plain_rows`, :func:`_plain_block`);
any other file, and every file with a problem, is read row by row, which gives the same
profiles and is the one place that words the errors.
"""

from __future__ import annotations

import csv
import decimal
import hashlib
import math
import re
from decimal import Decimal
from pathlib import Path

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from ..foundation.errors import DataFileError
from ..foundation.numerics import parse_number
from .inputs import read_input
from .profile import Profile, ProfileTable

__all__ = ["load_csv", "load_csv_table", "parse_csv", "parse_csv_table", "parse_decimal", "NORMALISATION_TOLERANCE_PCT",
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
    return load_csv_table(path, renormalize=renormalize).profiles()


def load_csv_table(path, *, renormalize: bool = False) -> ProfileTable:
    """:func:`load_csv`'s profiles as one :class:`~phasedb.measured.profile.ProfileTable`
    (the same numbers, no object per profile): what a build reads."""
    path = Path(path)
    raw = read_input(path, "measurement file", DataFileError)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise DataFileError(
            "is not UTF-8 text; save the measurements as a UTF-8 CSV file", path=path
        ) from None
    return parse_csv_table(
        text, name=str(path), renormalize=renormalize, sha256=hashlib.sha256(raw).hexdigest()
    )


def parse_csv(
    text: str, *, name: str = "<string>", renormalize: bool = False, sha256: str | None = None
) -> list[Profile]:
    """Parse and validate the text of a measurement file; see :func:`load_csv`."""
    return parse_csv_table(text, name=name, renormalize=renormalize, sha256=sha256).profiles()


def parse_csv_table(
    text: str, *, name: str = "<string>", renormalize: bool = False, sha256: str | None = None
) -> ProfileTable:
    """:func:`parse_csv`'s profiles as one :class:`~phasedb.measured.profile.ProfileTable`."""
    if sha256 is None:
        sha256 = hashlib.sha256(text.encode("utf-8")).hexdigest()
    # Without a CR the line ends are the LFs alone (str.split is several times faster).
    lines = text.split("\n") if "\r" not in text else _LINE_END.split(text)
    comments, header, theta_deg, start = _preamble(lines, name)
    # Files of plain rows (all but hand-edited ones) are read a block of rows at a time;
    # anything else, including every error, goes row by row, which names the cell.
    plain = _plain_rows(lines[start:], len(header), renormalize) if header else None
    if plain is None:
        plain = _checked_rows(lines, start, header, name, renormalize)
    names, codes, wavelengths_nm, cumulative, decimals = plain
    # The resolution (one unit of the last decimal written) is a property of the file.
    provenance = {
        "file": Path(name).name,
        "sha256": sha256,
        "header": "\n".join(comments),
        "resolution_pct": 10.0 ** (-decimals),
    }
    return ProfileTable(names, codes, wavelengths_nm, theta_deg, cumulative, source="measured",
                        provenance=provenance)


def _checked_rows(lines, start, header, name, renormalize):
    """The data rows read and checked one by one; returns what :func:`_plain_rows` does."""
    rows = _data_rows(lines, start, header, name)
    index: dict[str, int] = {}
    codes, wavelengths, cumulative = [], [], []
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
        codes.append(index.setdefault(tissue, len(index)))
        wavelengths.append(wavelength_nm)
        cumulative.append(_normalise(cells[2:], values, renormalize, name, lineno, header[-1]))
    return (list(index), np.array(codes, dtype=np.intp), np.array(wavelengths),
            np.stack(cumulative), decimals)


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


#: Rows converted at a time by :func:`_plain_rows` (a few MB of text and its index arrays).
_BLOCK_ROWS = 16384
#: Longest number cell read from its bytes (15 characters: its digits below 2**53, exact).
_EXACT_DIGITS = 15
#: Longest tissue name read from the bytes (longer ones are read with str.split).
_NAME_BYTES = 64
#: 10**k as exact integers and exact doubles (k <= 22 is exact in float64).
_POW10_INT = 10 ** np.arange(19, dtype=np.int64)
_POW10 = 10.0 ** np.arange(23)


def _plain_rows(lines, n_columns: int, renormalize: bool):
    """The data rows, read a block at a time if every one is plain; else None.

    Plain: ``name,number,...`` with exactly the header's columns, a valid tissue name, cells
    of digits and at most one '.' (no sign, exponent, space or quote), wavelengths in range,
    values in [0, 100] and non-decreasing, no (tissue, wavelength) twice, and each row
    normalised (or ``renormalize``). Exactly the rows :func:`_parse_row` and
    :func:`_normalise` accept, with the same numbers to the last bit (see
    :func:`_plain_block`); the checks are the same arithmetic on whole arrays. If any row
    is not plain this returns None and the caller reads the file row by row, which accepts
    the row or names its problem.

    Returns
    -------
    (names, codes, wavelength_nm, cumulative, decimals) or None
        The distinct tissue names in order of first appearance, each row's index into them
        (n,), the wavelengths (n,), the cumulative fractions (n, m) and the most decimals
        written in a value cell.
    """
    lines = [line for line in lines if line]
    if not lines:
        return None
    max_digits = min(28, decimal.getcontext().prec)
    lo, hi = WAVELENGTH_RANGE_NM
    index: dict[str, int] = {}
    codes, wavelengths, cumulative = [], [], []
    decimals = 0
    for a in range(0, len(lines), _BLOCK_ROWS):
        block = _plain_block(lines[a:a + _BLOCK_ROWS], n_columns, max_digits)
        if block is None:
            return None
        names, inverse, values, scaled, digits = block
        new = [t for t in names if t not in index]
        if new and (not all(TISSUE_NAME_PATTERN.match(t) for t in new)
                    or max(map(len, new)) > csv.field_size_limit()):
            return None
        wl, values = values[:, 0], values[:, 1:]
        if not (np.all(wl >= lo) and np.all(wl <= hi) and np.all(values <= 100.0)
                and np.all(np.diff(values, axis=1) >= 0)):
            return None
        last = values[:, -1]
        near = np.abs(last - 100.0) <= NORMALISATION_TOLERANCE_PCT + 1e-9
        if not np.all(near | (bool(renormalize) & (last > 0))):
            return None
        out = values / last[:, None]
        hundred = last == 100.0
        out[hundred] = scaled()[hundred]
        decimals = max(decimals, digits)
        code = np.array([index.setdefault(t, len(index)) for t in names], dtype=np.intp)
        codes.append(code[inverse])
        wavelengths.append(wl)
        cumulative.append(out)
    codes, wavelengths = np.concatenate(codes), np.concatenate(wavelengths)
    order = np.lexsort((wavelengths, codes))
    if np.any((np.diff(codes[order]) == 0) & (np.diff(wavelengths[order]) == 0)):
        return None  # a (tissue, wavelength) twice: the row reader names both lines
    return list(index), codes, wavelengths, np.concatenate(cumulative), decimals


def _plain_block(block, n_columns: int, max_digits: int):
    """One block of lines read from its bytes with whole-array arithmetic, if every line is
    ``name,number,...`` with ``n_columns`` cells, each number cell of digits and at most
    one '.' and at most ``max_digits`` long; else None. The names are not checked here.

    A cell of digits ``N`` (the integer its digits write) with ``d`` of them after the point
    is ``N / 10**d``; while ``N < 2**53`` and ``d <= 22`` both are exact doubles and one
    IEEE division gives the double nearest the decimal, which is what ``float(cell)`` gives.
    Likewise ``N / 10**(d + 2)`` is the double nearest ``cell / 100``, which is
    ``float(Decimal(cell) / 100)`` when the cell has no more digits than the decimal
    context's precision (``max_digits``). A block with a number cell longer than
    :data:`_EXACT_DIGITS` characters is converted by ``float()`` cell by cell instead, to
    the same numbers.

    Returns
    -------
    (names, inverse, values, scaled, decimals) or None
        The block's distinct names in order of first appearance and each line's index into
        them (r,); ``values`` (r, n_columns - 1) the number cells; ``scaled()`` the value
        cells (all but the wavelength) divided by 100 as above, (r, n_columns - 2);
        ``decimals`` the most digits after a point in those value cells.
    """
    text = "\n".join(block) + "\n"
    if not text.isascii() or "\0" in text:  # NUL: numpy's bytes strings drop trailing ones
        return None
    r, c = len(block), n_columns
    b = np.frombuffer(text.encode("ascii"), dtype=np.uint8)
    ends = np.flatnonzero((b == 44) | (b == 10))  # ',' and LF: each cell's end
    # r LFs among r * c ends, each the last of its line's: exactly c - 1 commas per line.
    if ends.size != r * c or not np.all(b[ends[c - 1::c]] == 10):
        return None
    starts = np.empty_like(ends)
    starts[0] = 0
    starts[1:] = ends[:-1] + 1
    starts, ends = starts.reshape(r, c), ends.reshape(r, c)
    names, inverse = _block_names(b, block, starts[:, 0], ends[:, 0])
    starts, ends = starts[:, 1:].ravel(), ends[:, 1:].ravel()
    lengths = ends - starts
    width = int(lengths.max())
    if int(lengths.min()) == 0 or width > max_digits:
        return None  # an empty cell, or one too long for the decimal context
    shape = (r, c - 1)
    if width > _EXACT_DIGITS:
        floats = _float_cells(text, starts, ends, shape)
        return None if floats is None else (names, inverse) + floats
    # The number cells right-aligned in a (cells, width) table of bytes, '0' before a cell
    # (a row of a sliding window over the bytes: no index array per byte).
    padded = np.concatenate([np.full(width, 48, dtype=np.uint8), b])
    cells = sliding_window_view(padded, width)[ends]  # bytes ends - width .. ends - 1
    cells -= np.uint8(48)  # digits 0..9, '.' 254, anything else another value
    cells *= np.arange(width) >= (width - lengths)[:, None]  # 0 before each cell
    point = cells == 254
    if not np.all((cells < 10) | point):
        return None  # a sign, an exponent, a space, a quote, a letter...
    n_points = point.view(np.uint8) @ np.ones(width, dtype=np.uint8)
    if np.any(n_points > 1) or np.any(n_points == lengths):
        return None  # two points, or "." alone
    # Q: the digits read as one integer with the point as a digit 0. A cell with d digits
    # after its point has Q = I * 10**(d + 1) + F, and the integer of its digits is
    # N = I * 10**d + F (I, F: the digits before and after the point). Exact in float64:
    # at most 15 digits, below 2**53.
    cells *= ~point
    q = (cells.astype(np.float64) @ _POW10[width - 1::-1]).astype(np.int64)
    has_point = n_points == 1
    d = np.where(has_point, width - 1 - np.argmax(point, axis=1), 0)
    scale = _POW10_INT[d]
    integers = np.where(has_point, q // (10 * scale) * scale + q % scale, q)
    integers = integers.astype(np.float64).reshape(shape)
    d = d.reshape(shape)
    values = integers / _POW10[d]
    return (names, inverse, values, lambda: integers[:, 1:] / _POW10[d[:, 1:] + 2],
            int(d[:, 1:].max(initial=0)))


def _float_cells(text, starts, ends, shape):
    """:func:`_plain_block`'s numbers of a block whose cells are too long to be read from
    their bytes: by ``float()``, cell by cell (the cells are known to be plain: digits and
    at most one point). Returns (values, scaled, decimals) as it does, or None."""
    cells = [text[i:j] for i, j in zip(starts.tolist(), ends.tolist())]
    if _NOT_NUMBER.search(",".join(cells)) or any(cell.count(".") > 1 or cell == "."
                                                  for cell in cells):
        return None
    values = np.fromiter(map(float, cells), dtype=np.float64, count=len(cells))
    del cells[0::shape[1]]  # the value cells only (wavelengths are not divided)
    text = ",".join(cells)
    decimals = 0
    while re.search(rf"\.[0-9]{{{decimals + 1}}}", text):
        decimals += 1

    def scaled():
        shifted = (text.replace(",", "e-2,") + "e-2").split(",")
        return np.fromiter(map(float, shifted), dtype=np.float64,
                           count=len(shifted)).reshape(shape[0], shape[1] - 1)

    return values.reshape(shape), scaled, decimals


#: A character no number cell of a plain row holds.
_NOT_NUMBER = re.compile(r"[^0-9.,]")


def _block_names(b, block, name_start, name_end):
    """The distinct names of a block (in order of first appearance) and each line's index
    into them. Rows of one tissue usually follow each other: only the first row of each
    run of equal names is looked at."""
    lengths = name_end - name_start
    width = int(lengths.max())
    if not 0 < width <= _NAME_BYTES:  # very long names: by str.split, line by line
        lines = [line.split(",", 1)[0] for line in block]
        first = dict.fromkeys(lines)
        code = {t: i for i, t in enumerate(first)}
        return list(first), np.array([code[t] for t in lines], dtype=np.intp)
    at = name_start[:, None] + np.arange(width)
    fixed = np.where(np.arange(width) < lengths[:, None], b[np.minimum(at, b.size - 1)],
                     np.uint8(0))
    head = np.ones(len(block), dtype=bool)
    head[1:] = np.any(fixed[1:] != fixed[:-1], axis=1)
    heads = np.ascontiguousarray(fixed[head]).view(f"S{width}").ravel()
    distinct, first, inverse = np.unique(heads, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return ([distinct[k].decode("ascii") for k in order],
            rank[inverse.ravel()][np.cumsum(head) - 1])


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
