"""Compact table sets: exactly the tables a scene needs, in one file, sampled in bulk.

:func:`build_tables` turns a :class:`~phasedb.scene.Scene` into a :class:`TableSet`: one
inverse-CDF :class:`~phasedb.table.LookupTable` per (material, wavelength), each the
smallest the scene's accuracy target allows (sized by its own measured error, not a fixed
``T``), stored in the scene's precision. :meth:`TableSet.save` writes it atomically (through
:func:`phasedb.store.atomic_write`, verified by reading it back); :func:`load_tables` reads
it and returns the same object, a sampler for whole arrays of photons.

Sampling many photons at once
-----------------------------
Every photon carries its own material index and wavelength. All tables live end to end in
one packed float64 array (:mod:`phasedb.phase.packing`: ``theta = n[j] + (q - q_j) s[j]``
on the interval ``j`` of ``q`` in its table, the read-out of
:class:`~phasedb.phase.table.LookupTable` bit for bit, guide tables included), with
per-table offsets, so a batch is a handful of numpy gathers: no Python loop per photon,
whatever the mix of materials, wavelengths and table sizes. Calls of at least
:data:`~phasedb.phase.compiled.COMPILED_MIN_SAMPLES` photons run the compiled core instead
(:func:`phasedb.phase.kernels.tableset_theta`, the same bits; :meth:`TableSet.directions`
draws its uniforms inside the kernel, in one multi-threaded pass).

Between built wavelengths
-------------------------
A photon at a wavelength between two built ones, ``w_a < w < w_b`` with
``t = (w - w_a) / (w_b - w_a)``, is sampled either

``"interpolate"``: quantile interpolation.
    ``theta = (1 - t) Q_a(q) + t Q_b(q)`` with the *same* uniform ``q`` for both tables:
    the inverse CDFs are blended, not the densities (this is displacement interpolation, as
    the RISE renderer's skin model interpolates its angle tables in cumulative fraction and
    wavelength). The result is a valid distribution whose cdf lies between the two tables'
    cdfs at every angle; it is not the mixture ``(1 - t) p_a + t p_b``.
``"nearest"``: the table at the nearer built wavelength (``t >= 1/2`` picks ``w_b``).
    Cheaper by one gather. Its error against the interpolated distribution is at most the
    largest cdf distance ``D`` between adjacent built tables (the interpolated cdf lies
    between the two), which the file records per material.

The scene's ``between = "auto"`` resolves per material at build time: ``"nearest"`` when
the bound ``D`` is within the accuracy target (for ``cdf_error``: ``D <= target``; for
``bin_error_pct``: ``2 D / min_i F_i * 100 <= target``, as a bin fraction moves by at most
``2 D``), ``"interpolate"`` otherwise. Photons outside the built range are refused unless
``extrapolate="clamp"`` is passed (then the end tables are used).

The file layout is :mod:`phasedb.scene.io`'s.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..foundation.errors import DatabaseError, ParameterError, WavelengthError
from ..measured.profile import Profile
from ..measured.store import atomic_write
from ..foundation.numerics import as_rng, check_probabilities, check_size, numeric_array
from ..phase.compiled import COMPILED_MIN_SAMPLES, compiled_core, compiled_if_ready
from ..phase.packing import KIND_TABLE_THETA, split_cells, stream_key
from ..phase.table import TABLE_METHODS, LookupTable, breakpoint_grid
from ..spectral.interpolate import bracket
from .table_accuracy import table_bin_error_pct, table_model_for
from .io import read_tableset, write_tableset

__all__ = ["TableSet", "load_tables"]

# Photons are processed in chunks this long so temporaries stay in cache.
_CHUNK = 1 << 16


def _table_from_nodes(nodes, method, theta_max, dtype, profile, q_nodes=None,
                      grid_size=None) -> LookupTable:
    grid = {} if q_nodes is None else {"q_nodes": q_nodes, "grid_size": grid_size}
    return LookupTable(nodes, method=method, theta_max=theta_max, dtype=dtype,
                       model=table_model_for(profile, method), source=profile, **grid)


class TableSet:
    """The tables of one scene: records of how they were built, and a bulk sampler.

    Get one from :func:`build_tables` or :func:`load_tables`; the constructor takes the
    arrays of the file layout (see the module docstring).

    Attributes
    ----------
    materials : tuple of str
        Material names; a photon's material index is the position here.
    tissues : tuple of str
    wavelengths_nm : ndarray, shape (W,)
        The built wavelengths, increasing.
    method, precision : str
    metadata : dict
        Scene text and JSON, database path, source hash and layout version, accuracy.
    size, cdf_error, bin_error_pct, nbytes : ndarray, shape (M, W)
        Per table: size ``T``, achieved errors, bytes of its nodes.
    """

    def __init__(self, *, wavelengths_nm, nodes, size, offset, theta_max, cdf_error,
                 bin_error_pct, materials, metadata, path=None, breakpoints=None):
        self.wavelengths_nm = np.asarray(wavelengths_nm, dtype=np.float64)
        self.nodes = np.asarray(nodes)
        self.size = np.asarray(size, dtype=np.int64)
        self.offset = np.asarray(offset, dtype=np.int64)
        self.theta_max = np.asarray(theta_max, dtype=np.float64)
        self.cdf_error = np.asarray(cdf_error, dtype=np.float64)
        self.bin_error_pct = np.asarray(bin_error_pct, dtype=np.float64)
        self.material_data = list(materials)  # MaterialData per material, as stored
        self.metadata = dict(metadata)
        self.path = None if path is None else Path(path)
        self.method = self.metadata["method"]
        self.precision = self.metadata["precision"]
        self.kind = TABLE_METHODS[self.method].kind
        self.materials = tuple(m.name for m in self.material_data)
        self.tissues = tuple(m.tissue for m in self.material_data)
        # "breakpoints": each continuous table holds its profile's cumulatives off the
        # uniform grid (table_grid); files without the key hold the uniform grid alone.
        # A file read back passes the breakpoints it stores (or its layout's rule gives);
        # a set just built has them by the current rule.
        self.grid = self.metadata.get("grid", "uniform")
        self._q_grids = self._grids() if breakpoints is None else dict(breakpoints)
        self._check_shapes()
        self._prepare_kernel()

    # -- validation and kernel -------------------------------------------------------------
    def _grids(self):
        """The breakpoints in q of every continuous table (None: the uniform grid)."""
        M, W = self.size.shape if self.size.ndim == 2 else (0, 0)
        if self.kind == "step" or self.grid != "breakpoints" or M != len(self.material_data):
            return None
        out = {}
        for i, m in enumerate(self.material_data):
            if m.cumulative.shape[0] != W:
                return None  # reported by _check_shapes
            for k in range(W):
                q = breakpoint_grid(int(self.size[i, k]), m.cumulative[k])
                if q.size != int(self.size[i, k]) + 1:
                    out[i, k] = q
        return out

    def breakpoints(self) -> dict:
        """``(i, k) -> q_j``: the breakpoints (float64, from 0 to 1) of every table not on the
        uniform grid ``j / T`` (a copy; tables absent read the uniform grid)."""
        return dict(self._q_grids or {})

    def node_counts(self) -> np.ndarray:
        """Nodes per table (M, W): ``size + 1`` plus the extra breakpoints (``size`` for the
        published method)."""
        if self.kind == "step":
            return self.size
        n = self.size + 1
        if self._q_grids:
            n = n.copy()
            for (i, k), q in self._q_grids.items():
                n[i, k] = q.size
        return n

    def _check_shapes(self):
        M, W = len(self.material_data), self.wavelengths_nm.size
        where = f"table set {self.path}" if self.path else "table set"

        def bad(why):
            return DatabaseError(f"{where} is damaged: {why}; rebuild it with 'phasedb tables'")

        if M == 0 or W == 0:
            raise bad("no materials or no wavelengths")
        for name in ("size", "offset", "theta_max", "cdf_error", "bin_error_pct"):
            if getattr(self, name).shape != (M, W):
                raise bad(f"{name} has shape {getattr(self, name).shape}, expected {(M, W)}")
        if self.nodes.ndim != 1 or not np.all(np.isfinite(self.nodes)):
            raise bad("nodes are not a finite 1-d array")
        if np.any(np.diff(self.wavelengths_nm) <= 0):
            raise bad("wavelengths do not increase strictly")
        if np.any(self.size < 2) or np.any(self.offset < 0):
            raise bad("a table has size < 2 or a negative offset")
        n = self.node_counts()
        if np.any(self.offset + n > self.nodes.size):
            raise bad("a table reaches beyond the nodes array")
        for m in self.material_data:
            if m.cumulative.shape != (W, m.theta_upper_deg.size):
                raise bad(f"material {m.name!r} has profiles of shape {m.cumulative.shape}")
        node64 = self.nodes.astype(np.float64)
        for r in range(M * W):
            seg = node64[self.offset.flat[r]: self.offset.flat[r] + n.flat[r]]
            if seg[0] < 0 or np.any(np.diff(seg) < 0):
                raise bad(f"table {r} is not non-decreasing from >= 0")

    def _prepare_kernel(self):
        """Every table packed end to end for the compiled core, with per-row offsets."""
        M, W = self.size.shape
        reals, indices, ro, io = [], [], np.zeros(M * W, np.int64), np.zeros(M * W, np.int64)
        pos_r = pos_i = 0
        for r in range(M * W):
            i, k = divmod(r, W)
            pk = self._table_at(i, k).packed()
            ro[r], io[r] = pos_r, pos_i
            reals.append(pk.real)
            indices.append(pk.index)
            pos_r += pk.real.size
            pos_i += pk.index.size
        self._kind_code = pk.kind
        self._real = np.concatenate(reals)
        self._index = np.concatenate(indices)
        self._ro, self._io = ro, io
        # The compiled core's row header: offsets in real and index, and the cells the
        # theta tables are read through (phasedb.phase.packing.split_cells); the other kinds
        # are read by the per-row helper and need none.
        cells_j, cells_q = [], []
        n_cells, cell_at = np.zeros(M * W, np.int64), np.zeros(M * W, np.int64)
        self._cells_exact = True
        pos_c = 0
        for r in range(M * W if self._kind_code == KIND_TABLE_THETA else 0):
            T = int(self._index[io[r]])
            if self._index[io[r] + 1] == 0:  # the uniform grid: cell j is interval j
                cj, cq = np.arange(T + 1, dtype=np.int64), np.full(T + 1, np.inf)
            else:
                cj, cq, exact = split_cells(self._real[ro[r] + 1: ro[r] + 2 + 3 * T: 3])
                self._cells_exact &= exact
            cells_j.append(cj)
            cells_q.append(cq)
            n_cells[r], cell_at[r] = cj.size - 1, pos_c
            pos_c += cj.size
        self._cell_j = (np.concatenate(cells_j) if cells_j else np.zeros(1, np.int64)).astype(np.uint64)
        self._cell_q = np.concatenate(cells_q) if cells_q else np.zeros(1)
        # Unsigned: the core's indices then need no negative-index wrap-around.
        self._head = np.stack([ro, io, cell_at], axis=1).astype(np.uint64)
        # The same cells with each interval as its offset in real (of q_j), and each row's
        # theta_max as its own array: the core's look-up then reads no row header but the
        # cell's (phasedb.phase.kernels.tableset._tableset_cells_block).
        row_of_cell = np.repeat(np.arange(len(cells_j)), [c.size for c in cells_j])
        self._cell_k = (ro[row_of_cell] + 1 + 3 * self._cell_j[:row_of_cell.size].astype(np.int64)
                        ).astype(np.uint64) if cells_j else np.zeros(1, np.uint64)
        self._top = self._real[ro].astype(np.float64)
        self._grid = n_cells.astype(np.float64)
        self._K = self._index[io].astype(np.float64)  # intervals per row
        self._G = self._index[io + 1]
        self._any_guide = bool(np.any(self._G))
        self._tmax = self.theta_max.ravel().copy()
        self._nearest = np.array([m.between == "nearest" for m in self.material_data])
        self._any_nearest = bool(self._nearest.any())
        self._all_nearest = bool(self._nearest.all())
        wl = self.wavelengths_nm
        steps = np.diff(wl)
        self._uniform_step = bool(steps.size and np.all(np.abs(steps - steps[0]) <= 1e-9 * steps[0]))
        self._step = float(steps[0]) if steps.size else 1.0

    # -- queries ---------------------------------------------------------------------------
    @property
    def n_materials(self) -> int:
        return len(self.material_data)

    def material_index(self, material) -> np.ndarray:
        """Material indices (int array) from indices or names (str or array of str)."""
        return self._check_materials(self._material_codes(material))

    def _check_materials(self, a: np.ndarray) -> np.ndarray:
        """``a`` if every index names a material of this set, else the error naming the
        first that does not."""
        if a.size and (a.min() < 0 or a.max() >= self.n_materials):
            bad = a[(a < 0) | (a >= self.n_materials)].ravel()[0]
            raise ParameterError(
                f"material index {bad} is out of range; this table set has materials "
                f"0..{self.n_materials - 1} ({', '.join(self.materials)})"
            )
        return a

    def _material_codes(self, material) -> np.ndarray:
        """:meth:`material_index` without the range check (the compiled paths check the
        range together with the wavelengths', in one pass)."""
        a = np.asarray(material)
        if a.dtype.kind in "US":
            names = {n: i for i, n in enumerate(self.materials)}
            uniq, inv = np.unique(a, return_inverse=True)
            idx = []
            for u in uniq:
                if str(u) not in names:
                    listing = ", ".join(repr(n) for n in self.materials)
                    raise ParameterError(
                        f"unknown material {str(u)!r}; this table set has {listing}"
                    )
                idx.append(names[str(u)])
            return np.asarray(idx, dtype=np.intp)[inv].reshape(a.shape)
        if a.dtype.kind == "b" or a.dtype.kind not in "iu":
            if a.size and not (a.dtype.kind == "f" and np.all(np.isfinite(a))
                               and np.all(a == np.round(a))):
                bad = a.ravel()[0] if a.dtype.kind != "f" else float(a[~(np.isfinite(a) & (a == np.round(a)))].ravel()[0])
                raise ParameterError(
                    f"material must be integer indices 0..{self.n_materials - 1} or names "
                    f"({', '.join(self.materials)}), got {bad!r} (dtype {a.dtype})"
                )
        return a.astype(np.intp, copy=False)

    def table(self, material, wavelength_nm) -> LookupTable:
        """The built :class:`LookupTable` of one material at one built wavelength."""
        i = int(self.material_index(material))
        k = np.flatnonzero(np.abs(self.wavelengths_nm - float(wavelength_nm)) <= 1e-9)
        if k.size == 0:
            built = ", ".join(f"{w:g}" for w in self.wavelengths_nm)
            raise WavelengthError(
                f"no table built at {float(wavelength_nm):g} nm; built: {built} nm "
                "(sample between them with sample()/ppf())"
            )
        return self._table_at(i, int(k[0]))

    def _table_at(self, i, k) -> LookupTable:
        q = self._q_grids.get((i, k)) if self._q_grids else None
        return _table_from_nodes(self._nodes_of(i, k), self.method, self.theta_max[i, k],
                                 self.nodes.dtype, self.profile(i, k), q_nodes=q,
                                 grid_size=int(self.size[i, k]))

    def _nodes_of(self, i, k):
        n = self.node_counts()[i, k]
        return self.nodes[self.offset[i, k]: self.offset[i, k] + n]

    def profile(self, material, k: int) -> Profile:
        """The profile the table of ``material`` at built wavelength index ``k`` came from."""
        m = self.material_data[int(self.material_index(material))]
        W = self.wavelengths_nm.size
        if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)) or not 0 <= k < W:
            raise ParameterError(
                f"k must be a built wavelength index 0..{W - 1} (wavelengths_nm), got {k!r}"
            )
        err = m.estimated_error_pct[k]
        return Profile(m.tissue, self.wavelengths_nm[k], m.theta_upper_deg, m.cumulative[k],
                       source=m.source[k],
                       estimated_error_pct=None if not np.isfinite(err) else float(err))

    @property
    def nbytes(self) -> int:
        """Bytes of all stored table nodes (shared tables counted once)."""
        return int(self.nodes.nbytes)

    # -- sampling --------------------------------------------------------------------------
    def _check_range(self, w, extrapolate):
        """Refuse non-finite wavelengths, and those outside the built range unless clamped."""
        if w.size == 0:
            return
        wmin, wmax = float(np.min(w)), float(np.max(w))
        if not (math.isfinite(wmin) and math.isfinite(wmax)):
            raise WavelengthError("photon wavelengths must be finite numbers (nm)")
        lo, hi = self.wavelengths_nm[0], self.wavelengths_nm[-1]
        if wmin < lo - 1e-9 or wmax > hi + 1e-9:
            self._check_extrapolate(extrapolate)
            if extrapolate is None:
                bad = wmin if wmin < lo - 1e-9 else wmax
                raise WavelengthError(
                    f"photon wavelength {bad:g} nm is outside the built range {lo:g}-{hi:g} nm "
                    "of this table set; pass extrapolate='clamp' to use the end tables, or "
                    "add the wavelength to the scene"
                )

    def _bracket(self, m, w, between):
        """Lower table row, upper table row and blend weight per photon (1-d arrays)."""
        wl = self.wavelengths_nm
        W = wl.size
        if W == 1:
            row = m * W
            return row, row, np.zeros(w.shape)
        if self._uniform_step:
            # Evenly spaced wavelengths (the usual start/stop/step scene): no search.
            x = w - wl[0]
            x /= self._step  # exact at the built wavelengths: t is then exactly 0
            np.clip(x, 0.0, W - 1, out=x)
            k = x.astype(np.intp)
            np.minimum(k, W - 2, out=k)
            t = x
            t -= k
        else:
            k, t = bracket(wl, w)
            np.clip(t, 0.0, 1.0, out=t)
        if between is None:
            if self._any_nearest:
                t = np.where(self._nearest[m], (t >= 0.5).astype(np.float64), t)
        elif between not in ("interpolate", "nearest"):
            raise ParameterError(
                f"between must be None, 'interpolate' or 'nearest', got {between!r}"
            )
        row = m * W
        row += k
        return row, row + 1, t

    def _lookup(self, rows, q, out):
        """Angles of tables ``rows`` at probabilities ``q`` (1-d float64) into ``out``.

        The arithmetic of :class:`LookupTable` (``n[j] + (q - q_j) s[j]`` on the interval
        of ``q``), on the packed layout of :mod:`phasedb.phase.packing`.
        """
        real, ro = self._real, np.take(self._ro, rows)
        K = np.take(self._K, rows)
        j = np.multiply(q, K).astype(np.intp)  # floor for q >= 0; q = 1 reads the pad
        if self.kind == "step":
            j += ro
            j += 1
            return np.take(real, j, out=out)
        if self._any_guide:
            G = np.take(self._G, rows)
            guided = G > 0
            if guided.any():
                io = np.take(self._io, rows)
                cell = np.multiply(q, G).astype(np.intp) + io + 2
                j = np.where(guided, np.take(self._index, cell), j)
                while True:  # a step or two: the guide cell holds few breakpoints
                    step = guided & (q >= np.take(real, ro + 4 + 3 * j))
                    if not step.any():
                        break
                    j += step
        base = ro + 1 + 3 * j  # the interval's (q_j, n_j, s_j)
        np.take(real, base, out=out)
        np.subtract(q, out, out=out)
        out *= np.take(real, base + 2)
        out += np.take(real, base + 1)
        if self.kind == "mu":
            out *= 0.5
            np.minimum(out, 1.0, out=out)
            np.sqrt(out, out=out)
            np.arcsin(out, out=out)
            out *= 2.0
        np.minimum(out, np.take(self._tmax, rows), out=out)
        return out

    def _compiled_inputs(self, m, w, between, extrapolate):
        """Contiguous material codes and wavelengths for the compiled core, which checks
        them as it reads them (:func:`phasedb.phase.kernels.tableset._tableset_rows`)."""
        self._check_between(between)
        self._check_extrapolate(extrapolate)
        return (np.ascontiguousarray(m, dtype=np.intp).ravel(),
                np.ascontiguousarray(w, dtype=np.float64).ravel())

    def _refuse_photons(self, m, w, extrapolate):
        """The compiled core found an invalid photon: raise the numpy checks' error."""
        self._check_materials(m)
        self._check_range(w, extrapolate)
        raise RuntimeError("the compiled core refused photons that the numpy checks accept")

    @staticmethod
    def _check_extrapolate(extrapolate):
        if extrapolate is not None and extrapolate != "clamp":
            raise ParameterError(f"extrapolate must be None or 'clamp', got {extrapolate!r}")

    @staticmethod
    def _check_between(between):
        if between not in (None, "interpolate", "nearest"):
            raise ParameterError(
                f"between must be None, 'interpolate' or 'nearest', got {between!r}"
            )

    def _compiled_args(self, between, extrapolate=None):
        # 0: each material its own mode; 1: nearest for all; 2: interpolate for all.
        mode = {None: 0, "nearest": 1, "interpolate": 2}[between]
        if mode == 0 and (self._all_nearest or not self._any_nearest):
            mode = 1 if self._all_nearest else 2
        return (self._kind_code, self._real, self._head, self._grid, self._index, self._cell_j,
                self._cell_q, self._cells_exact, self._cell_k, self._top,
                self.wavelengths_nm, self._uniform_step,
                float(self.wavelengths_nm[0]), self._step, self._nearest, mode,
                extrapolate == "clamp")

    def _evaluate(self, q, m, w, extrapolate, between):
        q = np.ascontiguousarray(q, dtype=np.float64).ravel()
        m = np.ascontiguousarray(m, dtype=np.intp).ravel()
        w = np.ascontiguousarray(w, dtype=np.float64).ravel()
        self._check_range(w, extrapolate)
        self._check_between(between)
        out = np.empty(q.size)
        # Large calls went to the core in ppf() and sample(); a small one uses it only if
        # an earlier call compiled it (the same bits as the numpy path below).
        theta = compiled_if_ready("tableset_theta") if self.kind != "mu" else None
        if theta is not None:
            if not theta(*self._compiled_args(between, extrapolate), m, w, q, out):
                self._refuse_photons(m, w, extrapolate)
            return out
        tmp = np.empty(min(q.size, _CHUNK))
        for a in range(0, q.size, _CHUNK):
            sl = slice(a, a + _CHUNK)
            ra, rb, t = self._bracket(m[sl], w[sl], between)
            if between == "nearest" or (between is None and self._all_nearest):
                ra += t >= 0.5  # one gather: the nearer table
                t = t[:0]
            o = self._lookup(ra, q[sl], out[sl])
            if t.size and t.max() > 0:
                b = self._lookup(rb, q[sl], tmp[: o.size])
                # (1 - t) a + t b: exactly a at t = 0 and exactly b at t = 1.
                b *= t
                np.subtract(1.0, t, out=t)
                o *= t
                o += b
        return out

    def _broadcast(self, q, material, wavelength_nm, extrapolate=None, checked=True):
        """Broadcast shape, material codes and wavelengths; ``checked=False`` leaves the
        material range to the caller (the compiled core checks it as it reads the photons,
        the numpy paths call :meth:`_check_materials`)."""
        self._check_extrapolate(extrapolate)
        m = self.material_index(material) if checked else self._material_codes(material)
        w = numeric_array(wavelength_nm, "wavelength_nm").astype(np.float64, copy=False)
        shapes = (m.shape, w.shape) if q is None else (np.shape(q), m.shape, w.shape)
        try:
            shape = np.broadcast_shapes(*shapes)
        except ValueError:
            names = ("material", "wavelength_nm") if q is None else ("q", "material", "wavelength_nm")
            listing = ", ".join(f"{n} {s}" for n, s in zip(names, shapes))
            raise ParameterError(f"the shapes of {listing} do not broadcast together") from None
        if q is None:
            return shape, m, w
        return shape, np.broadcast_to(m, shape), np.broadcast_to(w, shape)

    def ppf(self, q, material, wavelength_nm, *, extrapolate=None, between=None):
        """Scattering angles (radians) at probabilities ``q`` for photons of given material and wavelength.

        Parameters
        ----------
        q : array_like
            Probabilities in [0, 1]; NaN gives NaN.
        material : array_like of int or str
            Material index (position in :attr:`materials`) or name per photon.
        wavelength_nm : array_like
            Wavelength per photon, nm; broadcast with ``q`` and ``material``.
        extrapolate : {None, "clamp"}
            Outside the built range: refuse (None) or use the end tables.
        between : {None, "interpolate", "nearest"}
            Override the per-material mode recorded in the file.

        Returns
        -------
        ndarray of float64, the broadcast shape
        """
        q = numeric_array(q, "q").astype(np.float64, copy=False)
        shape, m, w = self._broadcast(q, material, wavelength_nm, extrapolate, checked=False)
        n = int(np.prod(shape))
        core = compiled_core() if n >= COMPILED_MIN_SAMPLES and self.kind != "mu" else None
        if core is not None:
            # One pass: the core checks q, materials and wavelengths as it reads them.
            qf = np.ascontiguousarray(np.broadcast_to(q, shape), dtype=np.float64).ravel()
            mf, wf = self._compiled_inputs(m, w, between, extrapolate)
            out = np.empty(n)
            if not core.tableset_theta(*self._compiled_args(between, extrapolate), mf, wf, qf,
                                       out):
                check_probabilities(qf)
                self._refuse_photons(mf, wf, extrapolate)
            return out.reshape(shape)
        check_probabilities(q)
        self._check_materials(m)
        qb = np.broadcast_to(q, shape)
        nan = np.isnan(qb)
        out = self._evaluate(np.where(nan, 0.0, qb), m, w, extrapolate, between).reshape(shape)
        if nan.any():
            out[nan] = np.nan
        return out

    def sample(self, material, wavelength_nm, *, rng=None, extrapolate=None, between=None):
        """Draw one scattering angle (radians) per photon, by inversion of its table(s).

        ``material`` and ``wavelength_nm`` are broadcast to the photons' shape. Below
        :data:`~phasedb.phase.compiled.COMPILED_MIN_SAMPLES` photons (and for tables linear
        in ``1 - cos theta``) this is ``ppf(rng.random(shape), material, wavelength_nm)``
        for the same generator state. Larger calls run in one multi-threaded pass of the
        compiled core, which draws the uniforms itself from its counter-based stream keyed
        by one draw from ``rng`` (as :meth:`directions` does): the same seed gives the same
        angles whatever the number of threads, and they are
        ``ppf(stream_uniforms(stream_key(rng), n, 1)[0], ...)`` (:mod:`phasedb.phase.kernels`)
        to the last bit.
        """
        shape, m, w = self._broadcast(None, material, wavelength_nm, extrapolate, checked=False)
        check_size(shape, "the photons' shape (material, wavelength_nm broadcast)", bytes_per_item=40)
        m, w = np.broadcast_to(m, shape), np.broadcast_to(w, shape)
        n = int(np.prod(shape))
        core = compiled_core() if n >= COMPILED_MIN_SAMPLES and self.kind != "mu" else None
        if core is not None:
            mf, wf = self._compiled_inputs(m, w, between, extrapolate)
            out = np.empty(n)
            if not core.tableset_sample(*self._compiled_args(between, extrapolate), mf, wf,
                                        stream_key(as_rng(rng)), out):
                self._refuse_photons(mf, wf, extrapolate)
            return out.reshape(shape)
        self._check_materials(m)
        q = as_rng(rng).random(shape)
        return self._evaluate(q, m, w, extrapolate, between).reshape(shape)

    def directions(self, incident, material, wavelength_nm, *, rng=None, extrapolate=None,
                   between=None, dtype=None, out=None):
        """Unit scattered directions about ``incident``, one per photon.

        Calls of at least :data:`~phasedb.phase.compiled.COMPILED_MIN_SAMPLES` photons run
        in one multi-threaded pass of the compiled core, with uniforms from its own
        counter-based stream keyed by one draw from ``rng`` (the same seed gives the same
        directions whatever the number of threads).

        Parameters
        ----------
        incident : array_like, shape (3,) or (..., 3)
            Propagation directions before scattering.
        material, wavelength_nm : array_like
            Per photon, broadcast against ``incident.shape[:-1]``.
        rng : None, int or numpy.random.Generator
        extrapolate, between
            As for :meth:`ppf`.
        dtype : {None, numpy.float64, numpy.float32}, optional
            None: ``out``'s dtype, else float64. float32's precision:
            :data:`phasedb.phase.kernels.FLOAT32_DIRECTION_ERROR`.
        out : ndarray, shape (broadcast shape) + (3,), optional
            A buffer reused from call to call, written and returned
            (:func:`phasedb.foundation.geometry.direction_output` says what it must be).

        Returns
        -------
        ndarray, shape (broadcast shape) + (3,)
            Unit vectors with ``d . n = cos(theta)``; the azimuth is uniform.
        """
        from ..foundation.geometry import (direction_output, scatter_directions, store_directions,
                                unit_vectors)

        rng = as_rng(rng)
        inc = np.asarray(incident, dtype=np.float64)
        if inc.ndim == 0 or inc.shape[-1] != 3:
            raise ParameterError(f"incident must have shape (..., 3), got {inc.shape}")
        codes = self._material_codes(material)
        shape = np.broadcast_shapes(inc.shape[:-1], codes.shape, np.shape(wavelength_nm))
        check_size(shape, "the photons' shape (incident, material, wavelength_nm broadcast)",
                   bytes_per_item=96)
        out, dtype = direction_output(out, shape, dtype)
        m = np.broadcast_to(codes, shape)
        w = np.broadcast_to(np.asarray(wavelength_nm, dtype=np.float64), shape)
        n = int(np.prod(shape))
        core = compiled_core() if n >= COMPILED_MIN_SAMPLES else None
        if core is not None and between in (None, "interpolate", "nearest"):
            # One pass in the compiled core: uniforms (its own counter-based stream, keyed
            # by one draw from rng), angle and direction (phasedb.phase.kernels).
            mf, wf = self._compiled_inputs(m, w, between, extrapolate)
            nv = unit_vectors(inc)
            nv = nv.reshape(1, 3) if nv.ndim == 1 else np.ascontiguousarray(
                np.broadcast_to(nv, shape + (3,))).reshape(-1, 3)
            flat = np.empty((n, 3), dtype=dtype) if out is None else out.reshape(n, 3)
            key = stream_key(rng)
            fused = (core.tableset_directions32 if flat.dtype == np.float32
                     else core.tableset_directions)
            if not fused(*self._compiled_args(between, extrapolate), mf, wf, nv, key, flat):
                self._refuse_photons(mf, wf, extrapolate)
            return flat.reshape(shape + (3,)) if out is None else out
        theta = self.sample(m, w, rng=rng, extrapolate=extrapolate, between=between)
        phi = rng.random(shape) * (2.0 * np.pi)
        d = scatter_directions(inc if inc.ndim == 1 else np.broadcast_to(inc, shape + (3,)),
                               theta, phi)
        return store_directions(out, d, dtype)

    # -- records ---------------------------------------------------------------------------
    def records(self) -> list:
        """One dict per table: material, tissue, wavelength, source, size, bytes, errors."""
        out = []
        per = self.nodes.dtype.itemsize
        n = self.node_counts()
        for i, m in enumerate(self.material_data):
            for k, wl in enumerate(self.wavelengths_nm):
                est = m.estimated_error_pct[k]
                out.append({
                    "material": m.name,
                    "tissue": m.tissue,
                    "wavelength_nm": float(wl),
                    "source": m.source[k],
                    "profile_estimated_error_pct": None if not np.isfinite(est) else float(est),
                    "size": int(self.size[i, k]),
                    "nbytes": int(n[i, k] * per),
                    "cdf_error": float(self.cdf_error[i, k]),
                    "bin_error_pct": float(self.bin_error_pct[i, k]),
                })
        return out

    def summary(self) -> dict:
        """A JSON-ready summary: scene, database, per-material modes, every table's record."""
        offsets = {(int(o), int(s)) for o, s in zip(self.offset.ravel(), self.size.ravel())}
        mats = []
        for i, m in enumerate(self.material_data):
            mats.append({
                "name": m.name, "tissue": m.tissue, "extrapolate": m.extrapolate,
                "between": m.between, "between_bound_cdf": float(m.between_bound),
                "sources": {s: int(sum(1 for x in m.source if x == s)) for s in sorted(set(m.source))},
                "size_range": [int(self.size[i].min()), int(self.size[i].max())],
                "max_cdf_error": float(self.cdf_error[i].max()),
                "max_bin_error_pct": float(self.bin_error_pct[i].max()),
            })
        md = self.metadata
        return {
            "path": None if self.path is None else str(self.path),
            "file_bytes": self.path.stat().st_size if self.path is not None and self.path.exists() else None,
            "scene": md.get("scene_name"),
            "database": {
                "path": md.get("database_path"),
                "source_hash": md.get("database_source_hash"),
                "layout_version": md.get("database_layout_version"),
            },
            "created_by": md.get("created_by"),
            "method": self.method,
            "precision": self.precision,
            "accuracy": {md["accuracy_kind"]: md["accuracy_value"]},
            "wavelengths_nm": self.wavelengths_nm.tolist(),
            "n_tables": int(self.size.size),
            "n_distinct_tables": len(offsets),
            "nodes_nbytes": self.nbytes,
            "materials": mats,
            "tables": self.records(),
        }

    def verify(self) -> float:
        """Recompute every table's errors from its stored nodes and profile.

        Returns the largest difference to the recorded errors (0.0 for a file written by
        phasedb: the computation is deterministic).

        Raises
        ------
        DatabaseError
            A recorded error differs from the recomputed one by more than 1e-12 (cdf) or
            1e-9 percentage points (bins), or a table misses the recorded accuracy target.
        """
        worst = 0.0
        kind, target = self.metadata["accuracy_kind"], float(self.metadata["accuracy_value"])
        for i in range(self.n_materials):
            for k in range(self.wavelengths_nm.size):
                t = self.table(i, self.wavelengths_nm[k])
                p = self.profile(i, k)
                ce, be = t.cdf_error(), table_bin_error_pct(t, p)
                d = max(abs(ce - self.cdf_error[i, k]), abs(be - self.bin_error_pct[i, k]) * 1e-3)
                worst = max(worst, d)
                if abs(ce - self.cdf_error[i, k]) > 1e-12 or abs(be - self.bin_error_pct[i, k]) > 1e-9:
                    raise DatabaseError(
                        f"table set {self.path}: the table of {self.materials[i]!r} at "
                        f"{self.wavelengths_nm[k]:g} nm has errors {ce:.3g} / {be:.3g} %, the "
                        f"file records {self.cdf_error[i, k]:.3g} / {self.bin_error_pct[i, k]:.3g} %; "
                        "rebuild it with 'phasedb tables'"
                    )
                achieved = ce if kind == "cdf_error" else be
                if achieved > target:
                    raise DatabaseError(
                        f"table set {self.path}: the table of {self.materials[i]!r} at "
                        f"{self.wavelengths_nm[k]:g} nm misses its target {kind} <= {target:g} "
                        f"({achieved:.3g}); rebuild it with 'phasedb tables'"
                    )
        return worst

    # -- files -----------------------------------------------------------------------------
    def save(self, path, *, force: bool = False) -> Path:
        """Write the table set to ``path`` atomically (verified by reading it back).

        ``force`` replaces a read-only file (see :func:`phasedb.measured.store.atomic_write`).
        """

        def write(tmp):
            write_tableset(tmp, self)

        def verify(tmp):
            read_tableset(tmp)

        written = atomic_write(path, write, verify, force=force)
        self.path = written
        return written

    def __repr__(self) -> str:
        return (f"TableSet({self.metadata.get('scene_name')!r}, materials={list(self.materials)}, "
                f"{self.wavelengths_nm.size} wavelengths, {self.method}, {self.precision}, "
                f"{self.nbytes} bytes)")


# -- reading -------------------------------------------------------------------------------
def load_tables(path, *, verify: bool = False) -> TableSet:
    """Read a table set written by ``phasedb tables`` (or :meth:`TableSet.save`).

    Parameters
    ----------
    path : path-like
    verify : bool, optional
        Also recompute every table's errors from its nodes and check them against the
        recorded ones and the target (:meth:`TableSet.verify`).

    Raises
    ------
    DatabaseError
        Missing, not HDF5, not a table set, a newer layout, or damaged.
    """
    ts = TableSet(**read_tableset(path))
    if verify:
        ts.verify()
    return ts


