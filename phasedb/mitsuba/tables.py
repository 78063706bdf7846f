"""One material of a table set as the flat float32 arrays the Mitsuba plugin reads (numpy only).

A :class:`~phasedb.scene.tableset.TableSet` samples a photon at wavelength ``w`` between
its built wavelengths ``w_k < w < w_(k+1)`` (``t = (w - w_k) / (w_(k+1) - w_k)``) by
quantile interpolation, ``theta(q) = (1 - t) Q_k(q) + t Q_(k+1)(q)``, where each ``Q`` is
a table read linearly between its nodes (in ``theta`` for the ``"linear"`` method, in
``x = 1 - cos theta`` for ``"linear-mu"`` and ``"pchip"``), clipped to its ``theta_max``.
Both tables of an adjacent pair are linear in their read-out coordinate on every interval of
the *union* of their breakpoints in ``q``. So each pair is stored once on that union grid:

``q``        the union breakpoints (float32, strictly increasing, from 0 to 1);
``a``, ``b`` the two tables' read-out coordinates at those breakpoints (float32);
``sa``, ``sb``  their slopes per interval, ``(a[j+1] - a[j]) / (q[j+1] - q[j])``;
``ta``, ``tb``  the angles of ``a`` and ``b`` (equal to them for the ``"linear"`` method);
``guide``    a guide table over ``q`` (Chen and Asau): cell ``c`` of ``G`` holds the first
             interval at or below ``c / G``, so a sample searches a few intervals at most.

On such an interval the blended ``theta`` is linear in ``q`` (``"linear"``), so sampling
and evaluating the density are a search and a division; for the ``1 - cos theta`` tables
the blend is a smooth monotone function of ``q`` there, inverted by safeguarded Newton
steps (:mod:`phasedb.mitsuba.plugin`). The arrays are the table set's own nodes: at a
built wavelength (``t = 0``) the pair's ``a`` is that table, its nodes converted to float32
only where they were float64; the float32 breakpoints and slopes put the plugin's
distribution within float32 rounding of :meth:`TableSet.ppf`'s (``tests/test_mitsuba_plugin.py``
measures it).

:func:`blended_table` gives the same distribution at one wavelength as a
:class:`~phasedb.phase.table.LookupTable` (``"linear"`` tables: the blend is itself a
linear table on the union grid), which the transport can scatter with: the spectral
render's cross-check runs the transport with exactly the plugin's distribution.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..foundation.errors import ParameterError, WavelengthError
from ..foundation.numerics import one_minus_cos, theta_from_one_minus_cos
from ..phase.table import TABLE_METHODS, LookupTable

__all__ = ["PluginTables", "plugin_tables", "bracket_wavelength", "blended_table",
           "CONTINUOUS_KINDS"]

#: Table kinds the plugin samples: read linearly in theta, or in 1 - cos theta.
CONTINUOUS_KINDS = ("theta", "mu")
#: Cell width of the guide over wavelength (nm).
WL_CELL_NM = 1.0


@dataclass(frozen=True)
class PluginTables:
    """The arrays of one material, pair by pair (see the module docstring).

    Attributes
    ----------
    kind : {"theta", "mu"}
    wavelengths_nm : ndarray, shape (W,)
        The table set's built wavelengths.
    nearest : bool
        The material's ``between`` mode resolved to ``"nearest"`` (``t`` snapped to 0 or 1).
    clamp : bool
        Wavelengths outside the built range use the end tables (else they are refused).
    start, count : ndarray of int64, shape (P,)
        First breakpoint and number of breakpoints of pair ``p`` (``P = max(W - 1, 1)``).
    guide_start, guide_cells : ndarray of int64, shape (P,)
        The pair's guide table: offset in :attr:`guide` and its number of cells ``G``.
    q, a, b, sa, sb, ta, tb : ndarray of float32
        Concatenated over the pairs (``sa``, ``sb``: one per breakpoint, the last of each
        pair 0).
    guide : ndarray of int32
        Global breakpoint indices; cell ``c`` of pair ``p`` at ``guide_start[p] + c`` (``G + 2``
        entries per pair: cells ``G`` and ``G + 1`` hold the last interval).
    guide_steps : int
        Binary-search steps that resolve any guide cell (the most intervals one cell spans).
    wl_guide : ndarray of int32
        Pair index at the lower edge of each :data:`WL_CELL_NM` cell from the first built
        wavelength (a guide over wavelength: the bracket costs a gather and ``wl_steps``
        steps instead of a search over all built wavelengths).
    wl_steps : int
    search_steps : int
        Binary-search steps over a whole pair (``ceil(log2(max count))``).
    theta_max : float
        The largest angle of any table of the material (radians).
    """

    kind: str
    wavelengths_nm: np.ndarray
    nearest: bool
    clamp: bool
    start: np.ndarray
    count: np.ndarray
    guide_start: np.ndarray
    guide_cells: np.ndarray
    q: np.ndarray
    a: np.ndarray
    b: np.ndarray
    sa: np.ndarray
    sb: np.ndarray
    ta: np.ndarray
    tb: np.ndarray
    guide: np.ndarray
    guide_steps: int
    search_steps: int
    theta_max: float
    wl_guide: np.ndarray
    wl_steps: int

    @property
    def n_pairs(self) -> int:
        return int(self.start.size)

    @property
    def nbytes(self) -> int:
        return int(sum(getattr(self, n).nbytes for n in ("q", "a", "b", "sa", "sb", "ta", "tb",
                                                          "guide")))


def _read(table: LookupTable, q: np.ndarray) -> np.ndarray:
    """The table's read-out coordinate at ``q`` (float64): its linear interpolant, clipped as
    :class:`TableSet` clips the angle."""
    x = np.interp(q, table.q_nodes, table.nodes.astype(np.float64))
    top = one_minus_cos(table.theta_max) if TABLE_METHODS[table.method].kind == "mu" else table.theta_max
    return np.minimum(x, top)


def _steps(n: int) -> int:
    """Binary-search steps that narrow ``n`` candidates to one."""
    return int(np.ceil(np.log2(max(int(n), 1)))) if n > 1 else 0


def plugin_tables(tableset, material, *, extrapolate=None) -> PluginTables:
    """The plugin's arrays for one material of ``tableset``.

    Parameters
    ----------
    tableset : TableSet
    material : int or str
        Index or name of the material.
    extrapolate : {None, "clamp"}
        As for :meth:`TableSet.ppf`.

    Raises
    ------
    ParameterError
        The table set's method is the published step table (a discrete set of angles, which
        has no density to evaluate), or ``extrapolate`` is invalid.
    """
    if extrapolate not in (None, "clamp"):
        raise ParameterError(f"extrapolate must be None or 'clamp', got {extrapolate!r}")
    i = int(tableset.material_index(material))
    kind = tableset.kind
    if kind not in CONTINUOUS_KINDS:
        raise ParameterError(
            f"the table set's method {tableset.method!r} is a discrete set of angles with no "
            "density for Mitsuba's eval_pdf; build it with method = \"linear\", \"linear-mu\" "
            "or \"pchip\""
        )
    wl = tableset.wavelengths_nm
    W = wl.size
    tables = [tableset.table(i, w) for w in wl]
    pairs = [(k, k + 1) for k in range(W - 1)] or [(0, 0)]
    qs, as_, bs, sas, sbs, guides = [], [], [], [], [], []
    start, count, gstart, gcells = [], [], [], []
    pos = gpos = 0
    guide_span = 1
    for ka, kb in pairs:
        ta_, tb_ = tables[ka], tables[kb]
        union = np.union1d(ta_.q_nodes, tb_.q_nodes)
        # Breakpoints closer than float32 resolves merge (the first is kept); the values are
        # the tables read at the float32 breakpoints, so the stored function interpolates
        # the tables exactly at its own nodes.
        q32 = np.unique(union.astype(np.float32))
        q64 = q32.astype(np.float64)
        a = _read(ta_, q64).astype(np.float32)
        b = _read(tb_, q64).astype(np.float32)
        dq = np.diff(q64)
        sa = np.append(np.diff(a.astype(np.float64)) / dq, 0.0).astype(np.float32)
        sb = np.append(np.diff(b.astype(np.float64)) / dq, 0.0).astype(np.float32)
        n = q32.size
        G = n - 1
        cells = np.arange(G + 1, dtype=np.float64) / G
        # Interval holding each cell's lower edge, as the float32 sampler will compare it.
        g = np.clip(np.searchsorted(q32, cells.astype(np.float32), side="right") - 1, 0, n - 2)
        g = np.append(g, g[-1])  # cell G + 1: a guard for q rounding to 1
        guide_span = max(guide_span, int(np.max(np.diff(g))) + 1)
        qs.append(q32), as_.append(a), bs.append(b), sas.append(sa), sbs.append(sb)
        guides.append((g + pos).astype(np.int64))
        start.append(pos), count.append(n), gstart.append(gpos), gcells.append(G)
        pos += n
        gpos += g.size
    a = np.concatenate(as_)
    b = np.concatenate(bs)
    if kind == "mu":
        ta = theta_from_one_minus_cos(a.astype(np.float64)).astype(np.float32)
        tb = theta_from_one_minus_cos(b.astype(np.float64)).astype(np.float32)
    else:
        ta, tb = a, b
    guide = np.concatenate(guides)
    wl_guide, wl_steps = _wavelength_guide(wl)
    if guide.max() >= 2**31:
        raise ParameterError("the table set is too large for the plugin's 32-bit indices")
    return PluginTables(
        kind=kind, wavelengths_nm=wl.copy(),
        nearest=tableset.material_data[i].between == "nearest",
        clamp=extrapolate == "clamp",
        start=np.asarray(start, np.int64), count=np.asarray(count, np.int64),
        guide_start=np.asarray(gstart, np.int64), guide_cells=np.asarray(gcells, np.int64),
        q=np.concatenate(qs), a=a, b=b, sa=np.concatenate(sas), sb=np.concatenate(sbs),
        ta=ta, tb=tb, guide=guide.astype(np.int32),
        guide_steps=_steps(guide_span), search_steps=_steps(max(count)),
        theta_max=float(np.max(tableset.theta_max[i])),
        wl_guide=wl_guide, wl_steps=wl_steps,
    )


def _wavelength_guide(wl: np.ndarray):
    """Pair index at each :data:`WL_CELL_NM` cell's lower edge (float32, as the plugin
    compares), and the search steps that resolve any cell."""
    if wl.size <= 2:
        return np.zeros(2, np.int32), 0
    n = int(np.ceil((wl[-1] - wl[0]) / WL_CELL_NM)) + 1
    edges = (wl[0] + WL_CELL_NM * np.arange(n + 1)).astype(np.float32)
    w32 = wl.astype(np.float32)
    g = np.clip(np.searchsorted(w32, edges, side="right") - 1, 0, wl.size - 2)
    span = int(np.max(np.diff(g))) + 1
    return g.astype(np.int32), _steps(span + 1)


def bracket_wavelength(pt: PluginTables, wavelength_nm):
    """Pair index and blend weight of each wavelength, by :class:`TableSet`'s rule.

    Returns
    -------
    pair : ndarray of int64
    t : ndarray of float64
        In [0, 1]; 0 or 1 for a material whose ``between`` is ``"nearest"``.

    Raises
    ------
    WavelengthError
        A wavelength outside the built range when ``pt.clamp`` is false, or not finite.
    """
    w = np.asarray(wavelength_nm, dtype=np.float64)
    wl = pt.wavelengths_nm
    if not np.all(np.isfinite(w)):
        raise WavelengthError("wavelengths must be finite numbers (nm)")
    lo, hi = wl[0], wl[-1]
    if not pt.clamp and w.size and (w.min() < lo - 1e-9 or w.max() > hi + 1e-9):
        bad = w.min() if w.min() < lo - 1e-9 else w.max()
        raise WavelengthError(
            f"wavelength {bad:g} nm is outside the table set's built range {lo:g}-{hi:g} nm; "
            "pass extrapolate='clamp' to use the end tables, or add the wavelength to the scene"
        )
    if wl.size == 1:
        return np.zeros(w.shape, np.int64), np.zeros(w.shape)
    k = np.clip(np.searchsorted(wl, w, side="right") - 1, 0, wl.size - 2)
    t = np.clip((w - wl[k]) / (wl[k + 1] - wl[k]), 0.0, 1.0)
    if pt.nearest:
        t = (t >= 0.5).astype(np.float64)
    return k.astype(np.int64), t


def blended_table(tableset, material, wavelength_nm, *, extrapolate=None) -> LookupTable:
    """The table set's distribution of ``material`` at one wavelength, as a ``"linear"`` table.

    Between built wavelengths the quantile blend of two ``"linear"`` tables is linear in
    ``q`` on the union of their breakpoints, so it is itself such a table (float64 nodes;
    :meth:`LookupTable.ppf` equals :meth:`TableSet.ppf` there to rounding).

    Raises
    ------
    ParameterError
        The table set's method is not ``"linear"`` (the blend of tables read in
        ``1 - cos theta`` is not a table of any registered method).
    WavelengthError
        Outside the built range without ``extrapolate="clamp"``.
    """
    if tableset.kind != "theta":
        raise ParameterError(
            f"blended_table needs a table set of method 'linear', got {tableset.method!r}"
        )
    i = int(tableset.material_index(material))
    wl = tableset.wavelengths_nm
    w = float(wavelength_nm)
    tableset.ppf(0.0, i, w, extrapolate=extrapolate)  # the table set's own range check
    if wl.size == 1:
        return tableset.table(i, wl[0])
    k = int(np.clip(np.searchsorted(wl, w, side="right") - 1, 0, wl.size - 2))
    t = float(np.clip((w - wl[k]) / (wl[k + 1] - wl[k]), 0.0, 1.0))
    if tableset.material_data[i].between == "nearest":
        t = float(t >= 0.5)
    ta, tb = tableset.table(i, wl[k]), tableset.table(i, wl[k + 1])
    if t == 0.0 or t == 1.0:
        return ta if t == 0.0 else tb
    q = np.union1d(ta.q_nodes, tb.q_nodes)
    theta = (1.0 - t) * _read(ta, q) + t * _read(tb, q)
    return LookupTable(np.maximum.accumulate(theta), method="linear",
                       theta_max=max(ta.theta_max, tb.theta_max), q_nodes=q,
                       grid_size=ta.size, source=ta.source)
