"""Phase functions flattened into arrays for the compiled core (no numba here).

:func:`pack_phase` turns a distribution into a :class:`PackedPhase` -- an integer ``kind`` and
two flat arrays -- that the jitted loops of :mod:`phasedb.phase.kernels` take. The classes
register how they pack (:func:`register_packer`) when their module is imported, so this
module imports none of them (and building or packing a distribution never imports numba).
"""

from __future__ import annotations

import math
from types import MappingProxyType
from typing import Mapping, NamedTuple

import numpy as np

from ..foundation.errors import ParameterError
from ..foundation.numerics import lookup

__all__ = [
    "PackedPhase",
    "pack_phase",
    "register_packer",
    "pack_hg",
    "pack_two_term_hg",
    "pack_table",
    "guide_table",
    "stream_key",

    "KIND_ISOTROPIC",
    "KIND_HG",
    "KIND_TWO_TERM_HG",
    "KIND_TABLE_STEP",
    "KIND_TABLE_THETA",
    "KIND_TABLE_MU",
    "KIND_MHG",
    "KIND_IHG",
    "KIND_GK",
    "KIND_FF",
    "LOBE_KINDS",
    "KIND_FLAGS",
    "FIRST_FAMILY_KIND",
    "COMPILED_KINDS",
    "CompiledKind",
    "TABLE_KINDS",
    "TableKind",
]

_PACKERS: dict = {}


class CompiledKind(NamedTuple):
    """One kind of :class:`PackedPhase`: the one declaration the compiled core reads.

    The core dispatches on :attr:`code` (a constant numba compiles in), and a kind that
    :attr:`draws_lobe` draws a third uniform per sample, the lobe's; :data:`KIND_FLAGS`,
    :data:`LOBE_KINDS` and the core's ``draws_lobe`` all come from here.
    """

    name: str
    code: int
    draws_lobe: bool
    packs: str  # what ``real`` holds


#: Every packed kind, by name. Codes below :data:`FIRST_FAMILY_KIND` are the core's own
#: (its polar step handles them); from it on, the analytic families, whose compiled steps
#: and dispatch live in :mod:`phasedb.phase.family_kernels`. A compiled family adds its row
#: here, its step and dispatch line there, its class and packer in its own module and its
#: entry in :data:`phasedb.phase.families.FAMILIES`.
COMPILED_KINDS: Mapping[str, CompiledKind] = MappingProxyType({k.name: k for k in (
    CompiledKind("isotropic", 0, False, "nothing (cos theta uniform in [-1, 1])"),
    CompiledKind("hg", 1, False, "[g]"),
    CompiledKind("two-term-hg", 2, True, "[g1, g2, u]: u HG(g1) + (1 - u) HG(g2)"),
    CompiledKind("table-step", 3, False, "the published step table: theta = entry[floor(q T)]"),
    CompiledKind("table-theta", 4, False, "a table read linearly in theta between nodes"),
    CompiledKind("table-mu", 5, False, "a table read linearly in 1 - cos theta between nodes"),
    CompiledKind("mhg", 6, True, "[beta, g]: (1 - beta) HG(g) + beta (3 / 4 pi) cos^2"),
    CompiledKind("ihg", 7, True, "[beta, g]: (1 - beta) HG(g) + beta / (4 pi)"),
    CompiledKind("gk", 8, False, "Gegenbauer's precomputed constants (phase.gegenbauer)"),
    CompiledKind("ff", 9, False, "Fournier-Forand's constants and guide (phase.fournier_forand)"),
)})

#: Uniform on the sphere (``cos theta`` uniform in [-1, 1]).
KIND_ISOTROPIC = COMPILED_KINDS["isotropic"].code
#: Henyey-Greenstein; ``real = [g]``.
KIND_HG = COMPILED_KINDS["hg"].code
#: Two-term HG ``u p_g1 + (1 - u) p_g2``; ``real = [g1, g2, u]``.
KIND_TWO_TERM_HG = COMPILED_KINDS["two-term-hg"].code
#: The published step table: ``theta = entry[floor(q T)]``.
KIND_TABLE_STEP = COMPILED_KINDS["table-step"].code
#: A table read linearly in theta between nodes.
KIND_TABLE_THETA = COMPILED_KINDS["table-theta"].code
#: A table read linearly in ``1 - cos theta`` between nodes.
KIND_TABLE_MU = COMPILED_KINDS["table-mu"].code
#: Modified HG ``(1 - beta) p_g + beta (3 / 4 pi) cos^2``; ``real = [beta, g]``.
KIND_MHG = COMPILED_KINDS["mhg"].code
#: Isotropic fraction plus HG ``(1 - beta) p_g + beta / (4 pi)``; ``real = [beta, g]``.
KIND_IHG = COMPILED_KINDS["ihg"].code
#: Gegenbauer kernel; ``real`` = its precomputed constants (:mod:`phasedb.phase.gegenbauer`).
KIND_GK = COMPILED_KINDS["gk"].code
#: Fournier-Forand; ``real`` = constants and a guide of quantiles
#: (:mod:`phasedb.phase.fournier_forand`).
KIND_FF = COMPILED_KINDS["ff"].code
#: The first analytic family's code: every kind from here on is dispatched by
#: :func:`phasedb.phase.family_kernels.family_scatter`.
FIRST_FAMILY_KIND = KIND_MHG
#: The kinds whose samples draw a third uniform, the lobe's (mixtures of two shapes).
LOBE_KINDS = frozenset(k.code for k in COMPILED_KINDS.values() if k.draws_lobe)
#: ``KIND_FLAGS[code]`` is 1 for a kind that draws the lobe's uniform (the core reads it,
#: compiled in as a constant).
_LOBES = {k.code: k.draws_lobe for k in COMPILED_KINDS.values()}
KIND_FLAGS = np.array([int(_LOBES.get(c, False)) for c in range(max(_LOBES) + 1)], dtype=np.int64)


class TableKind(NamedTuple):
    """How a look-up table's stored values are read: the one vocabulary of table kinds.

    A table method (:data:`phasedb.phase.table.TABLE_METHODS`), a table set and its file,
    the text and Mitsuba exports all name a table's kind by :attr:`name`; :attr:`code` is
    the same kind packed for the compiled core.
    """

    name: str  # "step", "theta" or "mu"
    code: int  # its KIND_TABLE_* in a PackedPhase
    units: str  # of the stored values
    values: str  # what the stored values are


#: The table kinds by name: the published step table, tables read linearly in theta and
#: tables read linearly in ``1 - cos theta`` between their breakpoints.
TABLE_KINDS: Mapping[str, TableKind] = MappingProxyType({k.name: k for k in (
    TableKind("step", KIND_TABLE_STEP, "rad", "entry k is the angle at q = k/T"),
    TableKind("theta", KIND_TABLE_THETA, "rad", "values are theta at its breakpoints q_j"),
    TableKind("mu", KIND_TABLE_MU, "1", "values are 1 - cos(theta) at its breakpoints q_j"),
)})

class PackedPhase(NamedTuple):
    """A phase function flattened into arrays a jitted loop can take.

    Attributes
    ----------
    kind : int
        One of the ``KIND_*`` constants.
    real : ndarray of float64
        Parameters or table nodes (layout private to this module and the kernels).
    index : ndarray of int64
        Table header and guide table (empty for the analytic kinds).
    """

    kind: int
    real: np.ndarray
    index: np.ndarray


# -- packing ------------------------------------------------------------------------------
#
# Table layout (all table kinds):
#   index = [T, G, guide_0 .. guide_G]   T intervals (entries for the step table); G = 0: the
#                                        grid is uniform, q_j = j / T, j = floor(q T); else
#                                        guide_i is an interval at or below i / G (Chen-Asau).
#   step:        real = [theta_max, entry_0 .. entry_(T-1), entry_(T-1)]      (T + 2)
#   theta / mu:  real = [theta_max, (q_j, n_j, s_j) for j = 0 .. T, +inf]     (3 T + 5)
#                interleaved, so one look-up reads one cache line; s_j = (n_(j+1) - n_j) /
#                (q_(j+1) - q_j), s_T = 0 (q = 1 reads n_T); the final +inf stops the
#                guide's search (q_(T+1)).


#: Guide cells per interval: with four, a cell rarely holds a breakpoint, so the search
#: after the guide is almost always zero steps (a short, predictable loop).
GUIDE_CELLS_PER_INTERVAL = 4


def guide_table(q_nodes: np.ndarray) -> np.ndarray:
    """Chen-Asau guide of breakpoints ``q_nodes`` (K + 1 values): ``G + 1`` entries,
    ``G = max(4 K, 64)`` (:data:`GUIDE_CELLS_PER_INTERVAL`).

    Entry ``i`` is an interval ``j`` with ``q_j <= q`` for every ``q`` whose cell
    ``floor(q G)`` is ``i`` (the interval of ``i / G``, stepped back past any breakpoint
    within rounding of ``i / G``); the search then walks forward while ``q >= q_(j+1)``
    (past any interval of zero width, too).
    """
    K = q_nodes.size - 1
    G = max(GUIDE_CELLS_PER_INTERVAL * K, 64)
    cells = np.arange(G + 1, dtype=np.float64) / G
    start = np.searchsorted(q_nodes, cells * (1.0 - 4 * np.finfo(np.float64).eps),
                            side="right") - 1
    return np.clip(start, 0, K).astype(np.int64)


def _table_arrays(q_nodes, values, theta_max, guide=None):
    """Pack a continuous table: breakpoints ``q_nodes`` (T + 1), node values, guide or None.

    A repeated breakpoint ``q_j = q_(j+1)`` (an empty bin: the angle jumps there, node ``j``
    its left limit, node ``j + 1`` its right limit) is an interval of zero probability. Its
    left limit lives on in the slope of the interval before it, so the packed table drops
    it: packed breakpoints rise strictly (one interval per cell search, see
    :func:`split_cells`), and the guide is rebuilt for them.
    """
    q = np.asarray(q_nodes, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.diff(v) / np.diff(q)
    s = np.append(np.where(np.isfinite(s), s, 0.0), 0.0)
    keep = np.append(np.diff(q) > 0, True)
    if not keep.all():
        q, v, s = q[keep], v[keep], s[keep]
        guide = guide_table(q)
    T = q.size - 1
    real = np.concatenate([[theta_max], np.stack([q, v, s], axis=1).ravel(), [np.inf]])
    g = np.zeros(0, dtype=np.int64) if guide is None else np.asarray(guide, dtype=np.int64)
    index = np.concatenate([np.array([T, g.size - 1 if g.size else 0], dtype=np.int64), g])
    return real, index


def pack_phase(dist) -> PackedPhase:
    """Flatten a phase function for the compiled core.

    Parameters
    ----------
    dist : HenyeyGreenstein, TwoTermHG, LookupTable, Profile or "isotropic"
        A Profile is packed as its default table (``LookupTable.from_profile(dist)``).

    Returns
    -------
    PackedPhase

    Raises
    ------
    ParameterError
        For anything else.
    """
    if isinstance(dist, str) and dist == "isotropic":
        return PackedPhase(KIND_ISOTROPIC, np.zeros(0), np.zeros(0, dtype=np.int64))
    for cls in type(dist).__mro__:
        packer = _PACKERS.get(cls)
        if packer is not None:
            return packer(dist)
    raise ParameterError(
        f"pack_phase needs a phasedb distribution (HenyeyGreenstein, TwoTermHG, an analytic "
        f"family of phasedb.phase.families, LookupTable, Profile) or 'isotropic', got "
        f"{type(dist).__name__}"
    )


def register_packer(cls, packer) -> None:
    """Let :func:`pack_phase` accept instances of ``cls`` (and its subclasses).

    Parameters
    ----------
    cls : type
    packer : callable
        ``packer(instance) -> PackedPhase``, e.g. through :func:`pack_hg` or
        :func:`pack_table`.
    """
    _PACKERS[cls] = packer


def pack_hg(g: float) -> PackedPhase:
    """Henyey-Greenstein with mean cosine ``g`` (validated by the caller)."""
    return PackedPhase(KIND_HG, np.array([float(g)]), np.zeros(0, dtype=np.int64))


def pack_two_term_hg(g1: float, g2: float, weight: float) -> PackedPhase:
    """Two-term HG ``weight p_g1 + (1 - weight) p_g2`` (validated by the caller)."""
    return PackedPhase(KIND_TWO_TERM_HG, np.array([float(g1), float(g2), float(weight)]),
                       np.zeros(0, dtype=np.int64))


def pack_table(kind_name: str, q_nodes, values, theta_max: float, guide=None) -> PackedPhase:
    """A look-up table of the kind ``kind_name`` (a key of :data:`TABLE_KINDS`).

    Parameters
    ----------
    kind_name : {"step", "theta", "mu"}
        The published step table (``values`` its T entries, ``q_nodes`` ignored), a table
        read linearly in theta or in ``1 - cos theta`` between nodes.
    q_nodes : array_like, shape (T + 1,)
        Breakpoints in q, from 0 to 1, non-decreasing.
    values : array_like, shape (T + 1,)
        Angles (radians) or ``1 - cos theta`` at the breakpoints.
    theta_max : float
        Largest angle, radians.
    guide : array_like of int, optional
        ``guide[i]`` the interval holding ``i / G`` (G + 1 entries); None: the breakpoints
        are ``j / T`` and the interval is ``floor(q T)``.
    """
    theta_max = float(theta_max)
    code = lookup(TABLE_KINDS, kind_name, "table kind").code
    if code == KIND_TABLE_STEP:
        e = np.asarray(values, dtype=np.float64)
        real = np.concatenate([[theta_max], e, e[-1:]])
        index = np.array([e.size, 0], dtype=np.int64)
        return PackedPhase(KIND_TABLE_STEP, real, index)
    real, index = _table_arrays(q_nodes, values, theta_max, guide)
    if code == KIND_TABLE_MU:
        # The top node caps the read-out: no larger than 1 - cos(theta_max) (a float32
        # node may have rounded above it).
        top = 3 * int(index[0]) + 2  # n_T
        h = math.sin(0.5 * theta_max)
        real[top] = min(real[top], 2.0 * h * h)
        return PackedPhase(KIND_TABLE_MU, real, index)
    return PackedPhase(KIND_TABLE_THETA, real, index)


#: The finest split grid :func:`split_cells` tries (cells per table; 64 KiB of cells).
MAX_SPLIT_CELLS = 1 << 12


def split_cells(q_nodes) -> tuple:
    """A power-of-two grid over q whose every cell needs at most one comparison.

    For breakpoints ``q_0 = 0 <= q_1 <= ... <= q_K = 1``, cell ``c`` of ``G`` holds the
    ``q`` with ``floor(q G) = c`` (exactly ``[c / G, (c + 1) / G)``: with ``G`` a power of
    two, ``q G`` is exact). ``G`` is doubled from ``max(64, 4 K)`` until no cell holds more
    than one breakpoint, so the interval of ``q`` (the largest ``j`` with ``q_j <= q``) is
    ``cell_j[c] + (q >= cell_q[c])``: two loads that do not wait for each other, and no
    search.

    Parameters
    ----------
    q_nodes : array_like, shape (K + 1,)
        Non-decreasing breakpoints from 0 to 1.

    Returns
    -------
    cell_j : ndarray of int64, shape (G + 1,)
        The interval holding each cell's left end (cell ``G`` is ``q = 1`` alone).
    cell_q : ndarray of float64, shape (G + 1,)
        The next breakpoint after it (+inf past the last).
    exact : bool
        False when even :data:`MAX_SPLIT_CELLS` cells leave one with two breakpoints (the
        caller then walks on from ``cell_j + (q >= cell_q)``).
    """
    q = np.asarray(q_nodes, dtype=np.float64)
    K = q.size - 1
    nxt = np.append(q, np.inf)
    G = 64
    while G < 4 * K:
        G *= 2
    while True:
        left = np.arange(G + 1, dtype=np.float64) / G
        lo = np.searchsorted(q, left, side="right") - 1
        # The interval of each cell's last double (just below the next cell's left end).
        hi = np.searchsorted(q, np.nextafter(left[1:], 0.0), side="right") - 1
        exact = bool(np.all(hi - lo[:-1] <= 1))
        if exact or G >= MAX_SPLIT_CELLS:
            lo = np.clip(lo, 0, K)
            return lo.astype(np.int64), nxt[lo + 1].astype(np.float64), exact
        G *= 2


def stream_key(rng) -> np.uint64:
    """The 64-bit key of the compiled samplers' counter-based stream, drawn from ``rng``.

    One draw from the caller's numpy Generator (so ``rng=`` seeds reproduce the samples and
    the generator advances); see :mod:`phasedb.phase.kernels` for the stream itself.
    """
    return np.uint64(rng.integers(0, 2**64, dtype=np.uint64))
