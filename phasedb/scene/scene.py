"""Scene files: the materials, wavelengths and accuracy a renderer needs tables for.

A scene file is TOML (read with the standard library's ``tomllib``; ``tomli`` on Python
3.10). It names only what one rendering or Monte Carlo run needs, so ``phasedb tables``
builds exactly those (tissue, wavelength) tables and no others::

    name = "skin slab"
    extrapolate = "error"          # default policy outside a tissue's measured range

    [wavelengths]                  # or: wavelengths = [450.0, 500.0, 550.0]
    start = 256.0                  # nm
    stop = 546.0                   # nm, included when it lies on the step
    step = 10.0                    # nm

    [accuracy]                     # exactly one of:
    cdf_error = 1e-3               #   worst-case |CDF_table - CDF_profile| over the angles
    # bin_error_pct = 0.5          #   largest relative error of a measurement bin, percent

    [tables]                       # all optional
    method = "linear"              # a key of phasedb.phase.table.TABLE_METHODS
    precision = "float32"          # storage of the table nodes: "float32" | "float64"
    between = "auto"               # between built wavelengths: "auto" | "interpolate" | "nearest"
    max_size = 65536               # refuse a target that needs larger tables

    [[materials]]                  # in order: a photon's material index is its position
    name = "stratum corneum"
    tissue = "stratum_corneum"

    [[materials]]
    name = "epidermis"
    tissue = "epidermis"
    extrapolate = "clamp"          # this material only: nearest measured profile outside

``extrapolate`` names what happens at a scene wavelength outside a tissue's measured range:
``"error"`` (refuse; the default) or a policy of :data:`phasedb.database.db.EXTRAPOLATIONS`
(``"clamp"``: the nearest measured profile, labelled ``source="extrapolated"``). It is
never applied silently: the scene must say it, at the top level or per material.

Parsing (:meth:`Scene.from_toml`) checks every key and type and names what is wrong by its
TOML key path (``materials[1].tissue``); :meth:`Scene.check` then checks the scene against
a database (tissues exist, wavelengths lie in range or have a policy). Every failure is a
:class:`~phasedb.foundation.errors.PhaseDBError` child with one line naming the key, the value and the
way out.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..database.db import EXTRAPOLATIONS
from ..foundation.errors import ParameterError, UnknownTissueError, WavelengthError
from ..phase.table import TABLE_METHODS

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on 3.10 only
    import tomli as tomllib

__all__ = [
    "Scene",
    "Material",
    "AccuracyTarget",
    "SceneError",
    "ACCURACY_KINDS",
    "PRECISIONS",
    "BETWEEN_MODES",
    "extrapolation_policies",
    "MAX_WAVELENGTHS",
    # the TOML checks, shared with phasedb.transport's sample files
    "type_name",
    "key_error",
    "read_toml_file",
    "load_toml",
    "number_at",
    "string_at",
    "table_at",
    "no_unknown_keys",
    "choice_at",
]


class SceneError(ParameterError):
    """A scene file that cannot be parsed or fails validation (a ``ValueError``)."""


#: Accuracy targets: TOML key -> (description, lower bound exclusive, upper bound inclusive).
ACCURACY_KINDS = {
    "cdf_error": ("worst-case |CDF_table - CDF_profile| over [0, theta_max], a fraction", 0.0, 0.5),
    "bin_error_pct": ("largest relative error of a measurement bin's fraction, percent", 0.0, 100.0),
}

#: Storage precisions of table nodes.
PRECISIONS = ("float32", "float64")

#: How a sampler treats a wavelength between two built ones.
BETWEEN_MODES = ("auto", "interpolate", "nearest")

#: A scene may ask for at most this many wavelengths.
MAX_WAVELENGTHS = 10_000

_TOP_KEYS = ("name", "extrapolate", "wavelengths", "accuracy", "tables", "materials")
_TABLE_KEYS = ("method", "precision", "between", "max_size")
_MATERIAL_KEYS = ("name", "tissue", "extrapolate")
_RANGE_KEYS = ("start", "stop", "step")


def extrapolation_policies() -> tuple:
    """Valid values of ``extrapolate``: ``"error"`` and the database's policies."""
    return ("error",) + tuple(sorted(EXTRAPOLATIONS))


@dataclass(frozen=True)
class Material:
    """One material of a scene.

    Attributes
    ----------
    name : str
        The scene's name for it (unique within the scene).
    tissue : str
        The database tissue whose profiles it scatters with.
    extrapolate : str
        ``"error"`` or a policy of :data:`phasedb.database.db.EXTRAPOLATIONS`.
    """

    name: str
    tissue: str
    extrapolate: str = "error"


@dataclass(frozen=True)
class AccuracyTarget:
    """What every table must achieve.

    Attributes
    ----------
    kind : {"cdf_error", "bin_error_pct"}
        ``"cdf_error"``: worst-case absolute difference of the cumulative (a fraction);
        ``"bin_error_pct"``: largest relative error of a measurement bin, in percent.
    value : float
    """

    kind: str
    value: float

    def describe(self) -> str:
        if self.kind == "cdf_error":
            return f"worst-case cdf error <= {self.value:g}"
        return f"per-bin relative error <= {self.value:g} %"


def type_name(value) -> str:
    """The TOML name of ``value``'s type (integer, float, string, array, table, ...)."""
    if isinstance(value, bool):
        return "boolean"
    if isinstance(value, int):
        return "integer"
    if isinstance(value, float):
        return "float"
    if isinstance(value, str):
        return "string"
    if isinstance(value, list):
        return "array"
    if isinstance(value, dict):
        return "table"
    return type(value).__name__


def key_error(where: str, message: str) -> SceneError:
    """The one-line error ``"<where>: <message>"``; ``where`` names the file."""
    return SceneError(f"{where}: {message}")


def number_at(value, key: str, where: str) -> float:
    """``value`` as a finite float, or the error naming key path ``key`` in ``where``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise key_error(where, f"{key} must be a number, got {type_name(value)} {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise key_error(where, f"{key} must be finite, got {value!r}")
    return v


def string_at(value, key: str, where: str) -> str:
    """``value`` as a non-empty string, or the error naming ``key``."""
    if not isinstance(value, str):
        raise key_error(where, f"{key} must be a string, got {type_name(value)} {value!r}")
    if not value.strip():
        raise key_error(where, f"{key} must not be empty")
    control = [c for c in value if ord(c) < 32 or ord(c) == 127]
    if control:  # NUL cannot be stored in HDF5 strings; the others are invisible
        raise key_error(where, f"{key} {value!r} holds the control character {control[0]!r}; "
                           "use printable characters")
    return value


#: Deepest nesting of arrays and inline tables a scene may have (its own format needs 3).
MAX_NESTING = 32


def _nesting_depth(text: str):
    """Deepest nesting of ``[`` and ``{`` outside strings and comments, and its line.

    A linear scan before the TOML parser, whose recursion would otherwise overflow the
    stack on a crafted file thousands of levels deep.
    """
    depth = deepest = 0
    line = at = 1
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if c == "\n":
            line += 1
        elif c == "#":
            j = text.find("\n", i)
            i = n if j < 0 else j
            continue
        elif c in "\"'":
            quote = text[i:i + 3] if text[i:i + 3] in ('"""', "'''") else c
            j = i + len(quote)
            while j < n and text[j:j + len(quote)] != quote:
                if text[j] == "\\" and c == '"':
                    j += 1
                elif text[j] == "\n":
                    line += 1
                    if len(quote) == 1:
                        break  # an unterminated one-line string: the parser reports it
                j += 1
            i = j + len(quote)
            continue
        elif c in "[{":
            depth += 1
            if depth > deepest:
                deepest, at = depth, line
        elif c in "]}":
            depth = max(depth - 1, 0)
        i += 1
    return deepest, at


def read_toml_file(path, what: str) -> str:
    """The text of the ``what`` file (scene, sample) at ``path``, or the one-line error."""
    from ..measured.inputs import read_input

    path = Path(path)
    raw = read_input(path, f"{what} file", SceneError)
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        raise SceneError(f"{what} file {path} is not UTF-8 text; save it as UTF-8") from None


def load_toml(text: str, where: str, what: str) -> dict:
    """Parse TOML ``text`` of a ``what`` file (scene, sample), its nesting bounded first.

    The depth scan refuses a crafted file nested thousands deep in one line before the
    parser recurses into it; a key defined twice is a TOML error, refused as well.
    """
    depth, line = _nesting_depth(text)
    if depth > MAX_NESTING:
        raise key_error(where, f"line {line}: values nested too deep to parse (nested {depth} "
                               f"deep); a {what} nests arrays and tables at most {MAX_NESTING} deep")
    try:
        return tomllib.loads(text)
    except RecursionError:  # a nesting the scan above could not see (defence in depth)
        raise key_error(where, "values nested too deep to parse") from None
    except tomllib.TOMLDecodeError as exc:
        raise key_error(
            where, f"not valid TOML ({exc}); a key defined twice is refused here too"
        ) from None


def table_at(value, key: str, where: str) -> dict:
    """``value`` if it is a TOML table, or the error naming ``key``."""
    if not isinstance(value, dict):
        raise key_error(where, f"{key} must be a table ([{key}]), got {type_name(value)} {value!r}")
    return value


def no_unknown_keys(mapping: dict, valid, prefix: str, where: str) -> None:
    """Refuse the first key of ``mapping`` not in ``valid``, named as ``prefix + key``."""
    for k in mapping:
        if k not in valid:
            names = ", ".join(valid)
            raise key_error(where, f"unknown key {prefix}{k!r}; valid keys there are {names}")


def choice_at(value, key: str, valid, where: str) -> str:
    """``value`` if it is one of ``valid``, or the error listing them."""
    value = string_at(value, key, where)
    if value not in valid:
        names = ", ".join(repr(v) for v in valid)
        raise key_error(where, f"{key} = {value!r} is not valid; choose one of {names}")
    return value


def _wavelengths(value, where: str) -> np.ndarray:
    if isinstance(value, list):
        if not value:
            raise key_error(where, "wavelengths is an empty array; list at least one wavelength in nm")
        out = []
        for i, v in enumerate(value):
            nm = number_at(v, f"wavelengths[{i}]", where)
            if nm <= 0:
                raise key_error(where, f"wavelengths[{i}] = {v!r} nm must be positive")
            out.append(nm)
        seen = {}
        for i, nm in enumerate(out):
            if nm in seen:
                raise key_error(
                    where,
                    f"wavelengths[{i}] = {nm:g} nm duplicates wavelengths[{seen[nm]}]; "
                    "list each wavelength once",
                )
            seen[nm] = i
        if len(out) > MAX_WAVELENGTHS:
            raise key_error(where, f"wavelengths lists {len(out)} values, at most {MAX_WAVELENGTHS}")
        return np.array(sorted(out))
    if isinstance(value, dict):
        no_unknown_keys(value, _RANGE_KEYS, "wavelengths.", where)
        for k in _RANGE_KEYS:
            if k not in value:
                raise key_error(
                    where,
                    f"wavelengths.{k} is missing; a range needs start, stop and step (nm), "
                    "or give wavelengths = [ ... ]",
                )
        start = number_at(value["start"], "wavelengths.start", where)
        stop = number_at(value["stop"], "wavelengths.stop", where)
        step = number_at(value["step"], "wavelengths.step", where)
        if start <= 0:
            raise key_error(where, f"wavelengths.start = {value['start']!r} nm must be positive")
        if step <= 0:
            raise key_error(
                where, f"wavelengths.step = {value['step']!r} nm must be positive (start <= stop)"
            )
        if stop < start:
            raise key_error(
                where,
                f"wavelengths.stop = {stop:g} nm lies below wavelengths.start = {start:g} nm; "
                "swap them",
            )
        count = math.floor((stop - start) / step + 1e-9) + 1
        if count > MAX_WAVELENGTHS:
            raise key_error(
                where,
                f"wavelengths.step = {step:g} nm gives {count} wavelengths from {start:g} to "
                f"{stop:g} nm, more than {MAX_WAVELENGTHS}; use a larger step",
            )
        grid = start + step * np.arange(count)
        # start + k step lands on stop up to rounding: use stop itself there.
        if abs(grid[-1] - stop) <= 1e-9 * max(1.0, stop):
            grid[-1] = stop
        return grid
    raise key_error(
        where,
        f"wavelengths must be an array of numbers (nm) or a table with start, stop, step; "
        f"got {type_name(value)} {value!r}",
    )


def _accuracy(value, where: str) -> AccuracyTarget:
    value = table_at(value, "accuracy", where)
    no_unknown_keys(value, tuple(ACCURACY_KINDS), "accuracy.", where)
    given = [k for k in ACCURACY_KINDS if k in value]
    if len(given) != 1:
        raise key_error(
            where,
            "[accuracy] needs exactly one of cdf_error (e.g. 1e-3) or bin_error_pct "
            f"(e.g. 0.5), got {', '.join(given) if given else 'neither'}",
        )
    kind = given[0]
    v = number_at(value[kind], f"accuracy.{kind}", where)
    _, lo, hi = ACCURACY_KINDS[kind]
    if not (lo < v <= hi):
        raise key_error(
            where,
            f"accuracy.{kind} = {value[kind]!r} must lie in ({lo:g}, {hi:g}]"
            + ("; e.g. 1e-3 (the data's resolution)" if kind == "cdf_error" else "; e.g. 0.5"),
        )
    return AccuracyTarget(kind, v)


def _table_options(value, where: str):
    """``[tables]``: method, precision, between mode and the largest table size."""
    tables = table_at(value, "tables", where)
    no_unknown_keys(tables, _TABLE_KEYS, "tables.", where)
    method = choice_at(tables.get("method", "linear"), "tables.method", tuple(TABLE_METHODS), where)
    precision = choice_at(tables.get("precision", "float32"), "tables.precision", PRECISIONS, where)
    between = choice_at(tables.get("between", "auto"), "tables.between", BETWEEN_MODES, where)
    max_size = tables.get("max_size", 65536)
    if isinstance(max_size, bool) or not isinstance(max_size, int):
        raise key_error(
            where, f"tables.max_size must be an integer, got {type_name(max_size)} {max_size!r}"
        )
    if not (2 <= max_size <= 2**24):
        raise key_error(where, f"tables.max_size = {max_size} must lie in [2, {2**24}]")
    return method, precision, between, int(max_size)


def _materials(mats, policies, top_policy: str, where: str) -> list:
    """``[[materials]]``: each with its own name, a tissue, and its extrapolation policy."""
    if isinstance(mats, dict):
        raise key_error(
            where,
            "materials must be an array of tables: write [[materials]] (double brackets) "
            "before each material, with name = ... and tissue = ...",
        )
    if not isinstance(mats, list) or not mats:
        raise key_error(
            where,
            f"materials must be a non-empty array of tables ([[materials]]), got "
            f"{type_name(mats)} {mats!r}",
        )
    materials, seen = [], {}
    for i, m in enumerate(mats):
        key = f"materials[{i}]"
        if not isinstance(m, dict):
            raise key_error(where, f"{key} must be a table, got {type_name(m)} {m!r}")
        no_unknown_keys(m, _MATERIAL_KEYS, f"{key}.", where)
        for k in ("name", "tissue"):
            if k not in m:
                raise key_error(where, f"{key}.{k} is missing")
        mname = string_at(m["name"], f"{key}.name", where)
        tissue = string_at(m["tissue"], f"{key}.tissue", where)
        policy = (
            choice_at(m["extrapolate"], f"{key}.extrapolate", policies, where)
            if "extrapolate" in m
            else top_policy
        )
        if mname in seen:
            raise key_error(
                where,
                f"{key}.name = {mname!r} duplicates materials[{seen[mname]}].name; "
                "give every material its own name",
            )
        seen[mname] = i
        materials.append(Material(mname, tissue, policy))
    return materials


@dataclass(frozen=True)
class Scene:
    """A validated scene: materials, wavelengths, accuracy target, storage choices.

    Build one with :meth:`from_toml` or :meth:`from_file`.

    Attributes
    ----------
    name : str
    materials : tuple of Material
        In file order; a photon's material index is the position here.
    wavelengths_nm : ndarray, shape (W,)
        Increasing, unique.
    accuracy : AccuracyTarget
    method : str
        Table method (:data:`phasedb.phase.table.TABLE_METHODS`).
    precision : {"float32", "float64"}
    between : {"auto", "interpolate", "nearest"}
    max_size : int
        Largest table size the builder may use.
    extrapolate : str
        The top-level default policy.
    text : str
        The TOML text the scene was read from (recorded in table files).

    Examples
    --------
    >>> s = Scene.from_toml('''
    ... wavelengths = [436, 546]
    ... accuracy = { cdf_error = 1e-3 }
    ... [[materials]]
    ... name = "top"
    ... tissue = "stratum_corneum"
    ... ''')
    >>> [m.name for m in s.materials], s.wavelengths_nm.tolist(), s.precision
    (['top'], [436.0, 546.0], 'float32')
    """

    name: str
    materials: tuple
    wavelengths_nm: np.ndarray = field(compare=False)
    accuracy: AccuracyTarget
    method: str = "linear"
    precision: str = "float32"
    between: str = "auto"
    max_size: int = 65536
    extrapolate: str = "error"
    text: str = field(default="", compare=False, repr=False)

    # -- parsing ---------------------------------------------------------------------------
    @classmethod
    def from_file(cls, path) -> "Scene":
        """Read and validate the scene file at ``path`` (errors name the file)."""
        return cls.from_toml(read_toml_file(path, "scene"), source=str(path))

    @classmethod
    def from_toml(cls, text: str, *, source: str = "scene") -> "Scene":
        """Parse and validate scene TOML ``text``; ``source`` names it in messages.

        Raises
        ------
        SceneError
            Invalid TOML (with its line and column; TOML itself refuses a key defined
            twice), an unknown key, a wrong type, a duplicate material or wavelength, a bad
            wavelength range, accuracy target, precision, method or policy.
        """
        where = source
        doc = load_toml(text, where, "scene")
        no_unknown_keys(doc, _TOP_KEYS, "", where)
        for key in ("wavelengths", "accuracy", "materials"):
            if key not in doc:
                raise key_error(where, f"{key} is missing; see the scene format in phasedb.scene.scene")
        name = string_at(doc["name"], "name", where) if "name" in doc else Path(source).stem
        policies = extrapolation_policies()
        top_policy = (
            choice_at(doc["extrapolate"], "extrapolate", policies, where)
            if "extrapolate" in doc
            else "error"
        )
        wavelengths = _wavelengths(doc["wavelengths"], where)
        accuracy = _accuracy(doc["accuracy"], where)

        method, precision, between, max_size = _table_options(doc.get("tables", {}), where)
        materials = _materials(doc["materials"], policies, top_policy, where)
        return cls(
            name=name,
            materials=tuple(materials),
            wavelengths_nm=wavelengths,
            accuracy=accuracy,
            method=method,
            precision=precision,
            between=between,
            max_size=max_size,
            extrapolate=top_policy,
            text=text,
        )

    # -- against a database ----------------------------------------------------------------
    def check(self, db) -> None:
        """Check the scene against database ``db``: tissues exist, wavelengths are covered.

        Raises
        ------
        UnknownTissueError
            A material names a tissue the database lacks (the message lists the known ones).
        WavelengthError
            A scene wavelength lies outside a tissue's measured range and the material's
            policy is ``"error"``; the message names the range and the ``extrapolate`` key.
        """
        for i, m in enumerate(self.materials):
            if m.tissue not in db.tissues:
                known = ", ".join(db.tissues)
                raise UnknownTissueError(
                    f"materials[{i}].tissue: unknown tissue {m.tissue!r} (material "
                    f"{m.name!r}); known tissues are {known}"
                )
            wl = db.wavelengths(m.tissue)
            lo, hi = float(wl[0]), float(wl[-1])
            outside = self.wavelengths_nm[(self.wavelengths_nm < lo) | (self.wavelengths_nm > hi)]
            if outside.size and m.extrapolate == "error":
                shown = ", ".join(f"{w:g}" for w in outside[:6])
                more = f" and {outside.size - 6} more" if outside.size > 6 else ""
                others = [p for p in extrapolation_policies() if p != "error"]
                raise WavelengthError(
                    f"materials[{i}] ({m.name!r}, tissue {m.tissue!r}): wavelengths {shown}"
                    f"{more} nm lie outside the measured range {lo:g}-{hi:g} nm; set "
                    f"extrapolate = \"{others[0] if others else 'clamp'}\" in this material "
                    "(or at the top level) to use the nearest measured profile, or choose "
                    "wavelengths in the range"
                )

    # -- presentation ----------------------------------------------------------------------
    def material_index(self, name: str) -> int:
        """Position of the material called ``name``."""
        for i, m in enumerate(self.materials):
            if m.name == name:
                return i
        names = ", ".join(repr(m.name) for m in self.materials)
        raise SceneError(f"unknown material {name!r}; this scene has {names}")

    def to_dict(self) -> dict:
        """A JSON-ready description (what table files record as ``scene_json``)."""
        return {
            "name": self.name,
            "materials": [
                {"name": m.name, "tissue": m.tissue, "extrapolate": m.extrapolate}
                for m in self.materials
            ],
            "wavelengths_nm": self.wavelengths_nm.tolist(),
            "accuracy": {self.accuracy.kind: self.accuracy.value},
            "tables": {
                "method": self.method,
                "precision": self.precision,
                "between": self.between,
                "max_size": self.max_size,
            },
            "extrapolate": self.extrapolate,
        }
