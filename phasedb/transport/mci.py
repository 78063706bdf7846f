"""MCML's input files (``.mci``, file version 1.0), read as MCML 1.2.2's ``ReadParm`` reads them.

The layout (mcmlio.c), one data line per item, lengths in cm and coefficients in 1/cm::

    1.0                        # file version
    2                          # number of runs
    out1.mco  A                # per run: output file name and its format (A: ASCII)
    1000000                    # photons
    0.01  0.01                 # dz dr (cm)
    40  50  1                  # nz nr na
    3                          # number of layers
    1.0                        # n of the medium above
    1.37  1  100  0.90  0.1    # one line per layer: n mua mus g d
    ...
    1.0                        # n of the medium below
    out2.mco  A                # the next run

``#`` starts a comment; lines holding nothing but blanks and comments are skipped; the lines
after the last run are not read (MCML stops there too). Where MCML's ``sscanf`` would read
garbage or a different number than the one written, this reader refuses the file with one
line naming the run, the line and the field: a missing value, a word where a number goes,
``1e6`` photons (``%ld`` reads 1), ``40.5`` bins (``%hd`` reads 40, then the rest misreads),
values beyond what the line holds, a non-ASCII byte (MCML stops with "Non-ASCII file"),
sizes beyond a C ``short``, and MCML's own checks (photons, dz, dr, nz, nr, na and the layer
count > 0; n > 0; mua, mus >= 0; duplicated output names). Departures, both wider than MCML:

- g may lie in [-1, 1] (MCML refuses g < 0), and in place of g a layer may name a phasedb
  phase (:data:`PHASE_FORMS`): ``measured:TISSUE:WAVELENGTH_NM`` (the database profile
  through its default table), ``hg-fit:TISSUE:WAVELENGTH_NM`` (HG with that profile's
  RMS-fitted g), optionally ``:EXTRAPOLATE`` after the wavelength, or any phase string of
  :func:`phasedb.transport.sample.parse_phase` (``hg:G``, ``two-term-hg:G1,G2,W``,
  ``isotropic``, ...). MCML cannot read such a file; the ``.mco`` phasedb writes for it names
  the phase in ``InParm`` and says so.
- a layer needs d > 0 (MCML takes d = 0, a layer no packet can interact in).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path, PurePath

from ..foundation.errors import DataFileError, ParameterError, PhaseDBError
from .sample import Layer, Sample, parse_phase
from .tallies import MAX_GRID_SIZE, Grid

__all__ = ["McmlInput", "MciRun", "read_mci", "parse_mci", "PHASE_FORMS", "MM_PER_CM"]

#: Millimetres per centimetre: MCML's files are in cm and 1/cm, phasedb's samples in mm.
MM_PER_CM = 10.0

#: What the g column of a layer may hold besides a number.
PHASE_FORMS = ("measured:TISSUE:WAVELENGTH_NM[:EXTRAPOLATE]",
               "hg-fit:TISSUE:WAVELENGTH_NM[:EXTRAPOLATE]", "hg:G", "two-term-hg:G1,G2,W",
               "isotropic")

_INT = re.compile(r"[+-]?\d+\Z")
_LAYER_FIELDS = ("n", "mua", "mus", "g", "d")
_DATABASE_PHASES = ("measured", "hg-fit")


@dataclass(frozen=True)
class MciLayer:
    """One layer line as read: ``n``, ``mua``, ``mus`` (1/cm), ``g`` (a number or a phase
    string as written), ``d`` (cm), and the line it came from."""

    n: float
    mua: float
    mus: float
    g: object
    d: float
    line: int


@dataclass(frozen=True)
class McmlInput:
    """The input parameters of one MCML run, in MCML's units (its ``InputStruct``); what an
    ``.mci`` run holds and what an ``.mco`` repeats in ``InParm``.

    Attributes
    ----------
    out_name : str
        The output file name as written.
    photons : int
    dz_cm, dr_cm : float
    nz, nr, na : int
    n_above, n_below : float
    layers : sequence
        Per layer ``n``, ``mua``, ``mus`` (1/cm), ``g`` (a number, or a phasedb phase string
        in its place), ``d`` (cm).
    """

    out_name: str
    photons: int
    dz_cm: float
    dr_cm: float
    nz: int
    nr: int
    na: int
    n_above: float
    n_below: float
    layers: tuple

    @property
    def grid(self) -> Grid:
        """MCML's grid in mm."""
        return Grid(dz_mm=self.dz_cm * MM_PER_CM, nz=self.nz, dr_mm=self.dr_cm * MM_PER_CM,
                    nr=self.nr, na=self.na)


@dataclass(frozen=True)
class MciRun(McmlInput):
    """One run of an ``.mci`` file (:class:`McmlInput`, layers as :class:`MciLayer`).

    Attributes
    ----------
    index : int
        1-based run number in the file.
    line : int
        The line of the output file name (the run's first line).
    source : str
        The file, for messages.
    """

    index: int = 0
    line: int = 0
    source: str = field(default="", compare=False)

    def to_sample(self, seed: int | None = None) -> Sample:
        """The run as a :class:`~phasedb.transport.Sample` in mm and 1/mm, with MCML's grid.

        Raises
        ------
        DataFileError
            A value phasedb's sample refuses, naming the run, line and field.
        """
        layers = []
        for i, lay in enumerate(self.layers, start=1):
            phase, tissue, wl, pol = _phase_of(lay.g)
            try:
                layers.append(Layer(lay.d * MM_PER_CM, lay.n, lay.mua / MM_PER_CM,
                                    lay.mus / MM_PER_CM, phase, tissue=tissue,
                                    wavelength_nm=wl, extrapolate=pol))
            except ParameterError as exc:
                raise self.error(lay.line, f"layer {i}: {exc}") from None
        return Sample(tuple(layers), n_above=self.n_above, n_below=self.n_below,
                      grid=self.grid, photons=self.photons, seed=seed)

    def error(self, line: int, message: str) -> DataFileError:
        """A one-line error at ``line`` of this run."""
        return DataFileError(f"run {self.index}: {message}", path=self.source or None, line=line)


def _phase_of(g):
    """``(phase, tissue, wavelength_nm, extrapolate)`` of a layer's g column."""
    if isinstance(g, float):
        return f"hg:{g!r}", None, None, None
    kind, _, rest = g.partition(":")
    if kind in _DATABASE_PHASES:
        parts = rest.split(":")
        pol = parts[2] if len(parts) > 2 else None
        return kind, parts[0], float(parts[1]), pol
    return g, None, None, None


class _Lines:
    """The data lines of a file, as MCML's ``FindDataLine`` finds them."""

    def __init__(self, text: str, source: str):
        self.source = source
        self.items = []
        for k, raw in enumerate(text.splitlines(), start=1):
            data = raw.split("#", 1)[0]
            # MCML's CheckChar drops non-printing characters (a form feed, a stray NUL)
            data = "".join(c for c in data if c.isprintable() or c.isspace())
            if data.strip():
                self.items.append((k, data.split()))
        self.pos = 0
        self.run = 0

    def next(self, what: str):
        """``(line, tokens)`` of the next data line; ``what`` names it if the file ends."""
        if self.pos >= len(self.items):
            where = f"run {self.run}: " if self.run else ""
            raise DataFileError(f"{where}the file ends where {what} should follow "
                                "(MCML: \"Incomplete data\")", path=self.source)
        self.pos += 1
        return self.items[self.pos - 1]

    def fail(self, line, message):
        where = f"run {self.run}: " if self.run else ""
        return DataFileError(where + message, path=self.source, line=line)

    def fields(self, names, kinds, what):
        """The next data line's values, one per name, each parsed by its kind."""
        line, toks = self.next(what)
        if len(toks) < len(names):
            missing = names[len(toks)]
            raise self.fail(line, f"{missing} is missing: the line holds {len(toks)} of the "
                                  f"{len(names)} values {' '.join(names)}")
        if len(toks) > len(names):
            raise self.fail(line, f"{len(toks)} values where MCML reads {len(names)} "
                                  f"({' '.join(names)}): remove {toks[len(names)]!r} or put a # "
                                  "before a comment")
        return line, [kind(self, line, name, tok) for name, kind, tok in zip(names, kinds, toks)]


def _integer(lo, hi, mcml_type):
    def parse(lines, line, name, tok):
        if not _INT.match(tok):
            try:
                float(tok)
                read = re.match(r"[+-]?\d*", tok).group() or "nothing"
                hint = f" (MCML's {mcml_type} reads {read})"
            except ValueError:
                hint = ""
            raise lines.fail(line, f"{name} = {tok!r} is not an integer{hint}; write digits only")
        v = int(tok)
        if not lo <= v <= hi:
            raise lines.fail(line, f"{name} = {v} must lie in [{lo}, {hi}]")
        return v
    return parse


def _real(lo=None, lo_open=False, hi=None):
    def parse(lines, line, name, tok):
        try:
            v = float(tok)
        except ValueError:
            raise lines.fail(line, f"{name} = {tok!r} is not a number") from None
        if not math.isfinite(v):
            raise lines.fail(line, f"{name} = {tok!r} is not finite")
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise lines.fail(line, f"{name} = {tok} must be {'>' if lo_open else '>='} {lo:g}")
        if hi is not None and v > hi:
            raise lines.fail(line, f"{name} = {tok} must be <= {hi:g}")
        return v
    return parse


def _g_or_phase(lines, line, name, tok):
    """A layer's g: a number in [-1, 1] or a phasedb phase string (:data:`PHASE_FORMS`)."""
    try:
        g = float(tok)
    except ValueError:
        g = None
    if g is not None:
        if not -1.0 <= g <= 1.0:  # NaN fails too
            raise lines.fail(line, f"{name} = {tok} must lie in [-1, 1] (MCML itself takes "
                                   "[0, 1]), or name a phase: " + ", ".join(PHASE_FORMS))
        return g
    kind = tok.partition(":")[0]
    if kind in _DATABASE_PHASES:
        parts = tok.split(":")
        if len(parts) not in (3, 4) or not parts[1]:
            raise lines.fail(line, f"{name} = {tok!r}: write {kind}:TISSUE:WAVELENGTH_NM "
                                   "(optionally :EXTRAPOLATE), e.g. measured:epidermis:436")
        try:
            wl = float(parts[2])
        except ValueError:
            wl = math.nan
        if not (math.isfinite(wl) and wl > 0):
            raise lines.fail(line, f"{name} = {tok!r}: the wavelength {parts[2]!r} is not a "
                                   "positive number of nm")
        if len(parts) == 4:
            from ..scene.scene import extrapolation_policies

            valid = [p for p in extrapolation_policies() if p != "error"]
            if parts[3] not in valid:
                raise lines.fail(line, f"{name} = {tok!r}: extrapolation {parts[3]!r} is not "
                                       f"one of {', '.join(valid)}")
        return tok
    try:
        parse_phase(tok, name)
    except PhaseDBError as exc:
        raise lines.fail(line, f"{exc} (or write a number, or one of "
                               f"{', '.join(PHASE_FORMS[:2])})") from None
    return tok


def parse_mci(text: str, source: str = "") -> list:
    """The runs of ``.mci`` text (see the module docstring); ``source`` names it in errors.

    Returns
    -------
    list of MciRun

    Raises
    ------
    DataFileError
        One line naming the file, the line, the run and the field.
    """
    lines = _Lines(text, source)
    line, toks = lines.next("the file version (1.0)")
    try:
        version = float(toks[0])
    except ValueError:
        version = math.nan
    if not 1.0 <= version < 2.0:
        raise lines.fail(line, f"file version {toks[0]!r}: this reader takes MCML 1.x input "
                               "files (version 1.0); MCML 2 files have another layout")
    _, (n_runs,) = lines.fields(("number of runs",), (_integer(1, MAX_GRID_SIZE, "%hd"),),
                                "the number of runs")
    runs, names = [], {}
    for k in range(1, n_runs + 1):
        lines.run = k
        line0, toks = lines.next("the output file name and format (e.g. out.mco A)")
        if len(toks) < 2:
            raise lines.fail(line0, f"the output file name {toks[0]!r} is not followed by its "
                                    "format: write A (ASCII)")
        if len(toks) > 2:
            raise lines.fail(line0, f"3 values where MCML reads 2 (file name, format): remove "
                                    f"{toks[2]!r} or put a # before a comment")
        name, fmt = toks
        if fmt.upper() == "B":
            raise lines.fail(line0, "format B: MCML 1.2.2 writes ASCII either way; write A")
        if fmt.upper() != "A":
            raise lines.fail(line0, f"format {fmt!r} after the file name is not A (ASCII)")
        if PurePath(name).is_absolute() or ".." in PurePath(name).parts:
            raise lines.fail(line0, f"output file name {name!r} must be a relative path inside "
                                    "the output folder (next to the input, or --out DIR)")
        if name in names:
            raise lines.fail(line0, f"output file name {name!r} is already run {names[name]}'s "
                                    "(MCML: file name duplicated); give each run its own")
        names[name] = k
        _, (photons,) = lines.fields(("photons",), (_integer(1, 2**62, "%ld"),), "the photons")
        pos = _real(0.0, lo_open=True)
        _, (dz, dr) = lines.fields(("dz", "dr"), (pos, pos), "dz dr (cm)")
        size = _integer(1, MAX_GRID_SIZE, "%hd")
        _, (nz, nr, na) = lines.fields(("nz", "nr", "na"), (size, size, size), "nz nr na")
        _, (n_layers,) = lines.fields(("number of layers",), (size,), "the number of layers")
        _, (n_above,) = lines.fields(("n of the medium above",), (pos,), "n of the medium above")
        layers = []
        for i in range(1, n_layers + 1):
            names_i = tuple(f"layer {i} {f}" for f in _LAYER_FIELDS)
            line, (n, mua, mus, g, d) = lines.fields(
                names_i, (pos, _real(0.0), _real(0.0), _g_or_phase, pos),
                f"layer {i} of {n_layers} (n mua mus g d)")
            layers.append(MciLayer(n, mua, mus, g, d, line))
        _, (n_below,) = lines.fields(("n of the medium below",), (pos,), "n of the medium below")
        runs.append(MciRun(index=k, out_name=name, photons=photons, dz_cm=dz, dr_cm=dr, nz=nz,
                           nr=nr, na=na, n_above=n_above, n_below=n_below, layers=tuple(layers),
                           line=line0, source=source))
    return runs


def read_mci(path) -> list:
    """The runs of the ``.mci`` file at ``path`` (:func:`parse_mci`).

    Raises
    ------
    DataFileError
        An unreadable, non-ASCII or malformed file (one line naming run, line and field).
    """
    from ..measured.inputs import read_input

    path = Path(path)
    # a regular file of bounded size, checked before any read (a FIFO or /dev/zero is refused)
    raw = read_input(path, "MCML input file", DataFileError)
    bad = next((i for i, b in enumerate(raw) if b > 127), None)
    if bad is not None:
        line = raw[:bad].count(b"\n") + 1
        raise DataFileError(f"byte 0x{raw[bad]:02x} is not ASCII (MCML: \"Non-ASCII file\"); "
                            "MCML input files are plain ASCII", path=path, line=line)
    return parse_mci(raw.decode("ascii"), str(path))
