"""MCML's output files (``.mco``, MCML 1.2.2's ASCII format "A1"): written and read.

:func:`write_mco` writes a run as MCML 1.2.2's ``WriteResult`` does (mcmlio.c), line for line
and with its C formats: the header, ``InParm`` (the input in cm and 1/cm), ``RAT``, ``A_l``,
``A_z``, ``Rd_r``, ``Rd_a``, ``Tt_r``, ``Tt_a`` one number a line, then ``A_rz``, ``Rd_ra``,
``Tt_ra`` five numbers a line, each with MCML's normalisation (:mod:`phasedb.transport.mcml`).
Programs that read MCML's files (its ``conv``, MATLAB and Python readers) read it as MCML's.
phasedb adds only comment lines: what ran (seed, batches, where the standard errors are),
the phasedb phases named in place of g, and a SHA-256 seal of the lines after it, which
:func:`read_mco` checks (a damaged phasedb file is refused; MCML's own files have no seal and
are read as they are).

:func:`read_mco` reads any MCML 1.x ``.mco`` (MCML's, or phasedb's) into an :class:`Mco`.
"""

from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..foundation.errors import DataFileError
from .mci import MM_PER_CM, McmlInput
from .tallies import Grid

__all__ = ["write_mco", "read_mco", "parse_mco", "Mco", "mco_text"]

_SEAL = "# phasedb seal: sha256 "
_SEAL_RE = re.compile(r"# phasedb seal: sha256 ([0-9a-f]{64}) of the lines below\Z")


def _g(x) -> str:
    """C's ``%G``."""
    return "%G" % x


def _g_column(layer: dict) -> tuple:
    """The g column of a layer and, for a phasedb phase, its name (None for plain HG)."""
    phase = layer["phase"]
    if phase.startswith("hg:"):
        return _g(float(phase[3:])), None
    if phase in ("measured", "hg-fit"):
        token = f"{phase}:{layer['tissue']}:{layer['wavelength_nm']:g}"
        if layer.get("extrapolate"):
            token += f":{layer['extrapolate']}"
        return token, token
    token = "".join(phase.split())  # a distribution's repr: one word, as the column needs
    return token, token


def mco_text(result, out_name: str) -> str:
    """The ``.mco`` text of ``result`` (a TransportResult with MCML's grid, no sweep)."""
    from .. import __version__

    if result.grid is None:
        raise ValueError("an .mco needs MCML's grid: run a sample with [tally] dz_mm, nz, "
                         "dr_mm, nr, na, or an .mci file")
    if result.wavelengths_nm is not None:
        raise ValueError("an .mco holds one run: write each wavelength of a sweep on its own")
    m = result.mcml("cm")
    g: Grid = result.grid
    s = result.sample
    layers = s["layers"]
    out = []
    w = out.append
    # WriteVersion
    w("A1 \t# Version number of the file format.\n\n")
    w("####\n# Data categories include: \n# InParm, RAT, \n")
    w("# A_l, A_z, Rd_r, Rd_a, Tt_r, Tt_a, \n# A_rz, Rd_ra, Tt_ra \n####\n\n")
    # MCML's PunchTime report: "User time: %8.0lf sec = %8.2lf hr.  %s\n"
    t = result.elapsed_s if math.isfinite(result.elapsed_s) else 0.0
    w(f"# User time: {t:8.0f} sec = {t / 3600:8.2f} hr.   Simulation time of this run.\n")
    head = [
        f"# phasedb {__version__}: seed {result.seed}, {result.photons} photons in "
        f"{result.counts.size} independent batches; standard errors of every array: "
        "phasedb transport --json",
    ]
    cols = [_g_column(lay) for lay in layers]
    meta = result.layers[0] if result.layers else [{}] * len(layers)
    for i, ((_, p), info) in enumerate(zip(cols, meta), start=1):
        if p is None:
            continue
        what = ""
        if "g" in info:
            what = f" (HG, RMS-fitted g = {info['g']:.6g})"
        elif info.get("source"):
            what = f" ({info['source']} profile"
            err = info.get("estimated_error_pct")
            what += f", estimated error {err:.2g} pct points)" if err else ")"
        head.append(f"# phasedb: layer {i} scatters with the phasedb phase {p}{what}, named in "
                    "place of g in InParm; MCML cannot read this file's InParm")
    body = []
    b = body.append
    b("\n")
    # WriteInParm
    b("InParm \t\t\t# Input parameters. cm is used.\n")
    b(f"{out_name} \tA\t\t# output file name, ASCII.\n")
    b(f"{result.photons} \t\t\t# No. of photons\n")
    b(f"{_g(g.dz_mm / MM_PER_CM)}\t{_g(g.dr_mm / MM_PER_CM)}\t\t# dz, dr [cm]\n")
    b(f"{g.nz}\t{g.nr}\t{g.na}\t# No. of dz, dr, da.\n\n")
    b(f"{len(layers)}\t\t\t\t\t# Number of layers\n")
    b("#n\tmua\tmus\tg\td\t# One line for each layer\n")
    b(f"{_g(s['ambient']['n_above'])}\t\t\t\t\t# n for medium above\n")
    for i, (lay, (gcol, phase)) in enumerate(zip(layers, cols), start=1):
        note = f"; phasedb phase {phase}, not an MCML g" if phase is not None else ""
        b(f"{_g(lay['n'])}\t{_g(lay['mu_a_per_mm'] * MM_PER_CM)}\t"
          f"{_g(lay['mu_s_per_mm'] * MM_PER_CM)}\t{gcol}\t"
          f"{_g(lay['thickness_mm'] / MM_PER_CM)}\t# layer {i}{note}\n")
    b(f"{_g(s['ambient']['n_below'])}\t\t\t\t\t# n for medium below\n\n")
    # WriteRAT
    b("RAT #Reflectance, absorption, transmission. \n")
    for key, label in (("Rsp", "Specular reflectance"), ("Rd", "Diffuse reflectance"),
                       ("A", "Absorbed fraction"), ("Tt", "Transmittance")):
        b("%-14.6G \t#%s [-]\n" % (m[key][0][0], label))
    b("\n")
    b("A_l #Absorption as a function of layer. [-]\n")
    b("".join("%12.4G\n" % v for v in m["A_l"][0][0]) + "\n")
    for key, head_line in (("A_z", "A_z #A[0], [1],..A[nz-1]. [1/cm]"),
                           ("Rd_r", "Rd_r #Rd[0], [1],..Rd[nr-1]. [1/cm2]"),
                           ("Rd_a", "Rd_a #Rd[0], [1],..Rd[na-1]. [sr-1]"),
                           ("Tt_r", "Tt_r #Tt[0], [1],..Tt[nr-1]. [1/cm2]"),
                           ("Tt_a", "Tt_a #Tt[0], [1],..Tt[na-1]. [sr-1]")):
        b(head_line + "\n" + "".join("%12.4E\n" % v for v in m[key][0][0]) + "\n")
    for key, sym, second, unit in (("A_rz", "A", "z", "[1/cm3]"),
                                   ("Rd_ra", "Rd", "angle", "[1/(cm2sr)]."),
                                   ("Tt_ra", "Tt", "angle", "[1/(cm2sr)].")):
        n2 = "nz" if second == "z" else "na"
        b(f"# {sym}[r][{second}]. {unit}\n# {sym}[0][0], [0][1],..[0][{n2}-1]\n"
          f"# {sym}[1][0], [1][1],..[1][{n2}-1]\n# ...\n"
          f"# {sym}[nr-1][0], [nr-1][1],..[nr-1][{n2}-1]\n{key}\n")
        flat = m[key][0][0].ravel()
        b("".join("%12.4E " % v + ("\n" if (k + 1) % 5 == 0 else "")
                  for k, v in enumerate(flat)) + "\n")
    text_body = "".join(body)
    digest = hashlib.sha256(text_body.encode("ascii")).hexdigest()
    head.append(f"{_SEAL}{digest} of the lines below")
    return "".join(out) + "\n".join(head) + "\n" + text_body


def write_mco(result, path, out_name: str | None = None) -> Path:
    """Write ``result`` as MCML 1.2.2's ``.mco`` at ``path`` (atomically); returns the path.

    Parameters
    ----------
    result : TransportResult
        A run with MCML's grid (an ``.mci`` run, or a sample with the ``[tally]`` grid).
    path : path-like
    out_name : str, optional
        The name written in ``InParm`` (default: the file's name).
    """
    from ..measured.store import atomic_write

    path = Path(path)
    text = mco_text(result, out_name or path.name)

    def write(tmp):
        Path(tmp).write_text(text, encoding="ascii")

    return atomic_write(path, write, verify=read_mco)


@dataclass(frozen=True)
class Mco(McmlInput):
    """An ``.mco`` file's contents, in MCML's units (cm, 1/cm, sr): its ``InParm``
    (:class:`~phasedb.transport.mci.McmlInput`, layers as dicts of ``n``, ``mua``, ``mus``,
    ``g``, ``d``, g a float or the phasedb phase string written in its place) and:

    Attributes
    ----------
    version : str
        ``"A1"``.
    rat : dict
        ``Rsp``, ``Rd``, ``A``, ``Tt``.
    arrays : dict
        ``A_l`` (L,), ``A_z`` (nz,), ``Rd_r`` (nr,), ``Rd_a`` (na,), ``Tt_r`` (nr,),
        ``Tt_a`` (na,), ``A_rz`` (nr, nz), ``Rd_ra`` (nr, na), ``Tt_ra`` (nr, na).
    sealed : bool
        True for a phasedb file whose seal was checked.
    """

    version: str = "A1"
    rat: dict = field(default_factory=dict)
    arrays: dict = field(default_factory=dict)
    sealed: bool = False

    def z_cm(self) -> np.ndarray:
        """Depth bin centres (cm)."""
        return self.grid.z_mm() / MM_PER_CM

    def r_cm(self) -> np.ndarray:
        """Ring centres, the area-weighted mean radius of each ring (cm)."""
        return self.grid.r_mm() / MM_PER_CM

    def a_rad(self) -> np.ndarray:
        """Exit-angle bin centres ``(ia + 0.5) da`` with MCML's da (rad)."""
        return self.grid.alpha_rad()

    def __getitem__(self, name):
        return self.rat[name] if name in self.rat else self.arrays[name]


class _Tokens:
    """The values of an ``.mco`` file in order, with their lines (comments dropped)."""

    def __init__(self, text, source):
        self.items = []
        for k, raw in enumerate(text.splitlines(), start=1):
            for tok in raw.split("#", 1)[0].split():
                self.items.append((k, tok))
        self.pos = 0
        self.source = source

    def fail(self, line, message):
        return DataFileError(f"not an MCML 1.x output file: {message}", path=self.source or None,
                             line=line)

    def take(self, what):
        if self.pos >= len(self.items):
            raise self.fail(None, f"it ends where {what} should follow")
        self.pos += 1
        return self.items[self.pos - 1]

    def keyword(self, word):
        line, tok = self.take(word)
        if tok != word:
            raise self.fail(line, f"{tok!r} where the block {word} should start")

    def number(self, what, kind=float):
        line, tok = self.take(what)
        try:
            v = kind(tok)
        except ValueError:
            raise self.fail(line, f"{what} = {tok!r} is not a number") from None
        if kind is float and not math.isfinite(v):
            raise self.fail(line, f"{what} = {tok!r} is not finite")
        return v

    def numbers(self, n, what):
        return np.array([self.number(f"{what}[{i}]") for i in range(n)])


def parse_mco(text: str, source: str = "") -> Mco:
    """Read ``.mco`` text (MCML 1.x, "A1"); ``source`` names it in errors.

    Raises
    ------
    DataFileError
        Not an MCML output, a block out of order, a missing or non-numeric value, or a phasedb
        file whose seal does not match its contents.
    """
    lines = text.splitlines(keepends=True)
    sealed = False
    for k, line in enumerate(lines):
        match = _SEAL_RE.match(line.rstrip("\r\n"))
        if match:
            body = "".join(lines[k + 1:])
            if hashlib.sha256(body.encode("ascii", "replace")).hexdigest() != match.group(1):
                raise DataFileError("a phasedb .mco whose contents do not match its seal: the "
                                    "file was changed or damaged after phasedb wrote it; "
                                    "write it again", path=source or None, line=k + 1)
            sealed = True
            break
    t = _Tokens(text, source)
    line, version = t.take("the version A1")
    if version not in ("A1", "B1"):
        raise t.fail(line, f"version {version!r} (MCML 1.x writes A1)")
    t.keyword("InParm")
    _, name = t.take("the output file name")
    t.take("the output format")
    photons = t.number("photons", int)
    dz, dr = t.number("dz"), t.number("dr")
    nz, nr, na = (t.number(w, int) for w in ("nz", "nr", "na"))
    n_layers = t.number("number of layers", int)
    for v, w in ((nz, "nz"), (nr, "nr"), (na, "na"), (n_layers, "number of layers"),
                 (photons, "photons")):
        if v < 1:
            raise t.fail(None, f"{w} = {v} must be >= 1")
    n_above = t.number("n above")
    layers = []
    for i in range(1, n_layers + 1):
        n, mua, mus = (t.number(f"layer {i} {w}") for w in ("n", "mua", "mus"))
        _, gtok = t.take(f"layer {i} g")
        try:
            g = float(gtok)
        except ValueError:
            g = gtok  # a phasedb phase named in place of g
        layers.append(dict(n=n, mua=mua, mus=mus, g=g, d=t.number(f"layer {i} d")))
    n_below = t.number("n below")
    t.keyword("RAT")
    rat = {k: t.number(k) for k in ("Rsp", "Rd", "A", "Tt")}
    arrays = {}
    for key, size in (("A_l", n_layers), ("A_z", nz), ("Rd_r", nr), ("Rd_a", na), ("Tt_r", nr),
                      ("Tt_a", na)):
        t.keyword(key)
        arrays[key] = t.numbers(size, key)
    for key, shape in (("A_rz", (nr, nz)), ("Rd_ra", (nr, na)), ("Tt_ra", (nr, na))):
        t.keyword(key)
        arrays[key] = t.numbers(shape[0] * shape[1], key).reshape(shape)
    if t.pos < len(t.items):
        line, tok = t.items[t.pos]
        raise t.fail(line, f"{tok!r} after the last block Tt_ra")
    return Mco(version=version, out_name=name, photons=photons, dz_cm=dz, dr_cm=dr, nz=nz,
               nr=nr, na=na, n_above=n_above, n_below=n_below, layers=layers, rat=rat,
               arrays=arrays, sealed=sealed)


def read_mco(path) -> Mco:
    """Read the ``.mco`` file at ``path`` (MCML's or phasedb's): :func:`parse_mco`."""
    from ..measured.inputs import read_input

    path = Path(path)
    # a regular file of bounded size, checked before any read (a FIFO or /dev/zero is refused)
    raw = read_input(path, "MCML output file", DataFileError)
    try:
        text = raw.decode("ascii")
    except UnicodeDecodeError as exc:
        line = raw[:exc.start].count(b"\n") + 1
        raise DataFileError("not an MCML output file: a byte that is not ASCII", path=path,
                            line=line) from None
    return parse_mco(text, str(path))
