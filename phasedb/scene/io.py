"""The table-set file: its HDF5 layout, written and read (and checked) here only.

File layout (``format = "phasedb-tableset"``, ``layout_version`` 3), inside the checksum
user block of :mod:`phasedb.measured.sealed`, verified before anything is parsed::

    /                   attrs: format, layout_version, created_by, scene_name, scene_toml
                               (the scene file's text), scene_json, database_path,
                               database_source_hash, database_layout_version, method,
                               kind, model, precision, grid, accuracy_kind, accuracy_value
    wavelength_nm       (W,)     float64, units "nm"
    nodes               (N,)     float32|float64, units "rad" (theta) or "1" (1 - cos theta,
                                 methods reading linearly in cos theta); all tables end to end
    size                (M, W)   int64, T of each table (its uniform grid j / T; with
                                 grid = "breakpoints" a continuous table also has a node at
                                 each of its profile's cumulatives off that grid, in order,
                                 twice at an empty bin's: phasedb.phase.table.table_grid)
    offset              (M, W)   int64, first node of each table in ``nodes`` (materials of
                                 the same tissue and policy share their tables)
    count               (M, W)   int64, nodes of each table (``size`` for the published
                                 method, ``size + 1`` on the uniform grid alone, more with
                                 breakpoints)
    q_nodes             (Q,)     float64, units "1": the breakpoints q_j of every table not on
                                 the uniform grid, end to end (shared tables once)
    q_offset            (M, W)   int64, first breakpoint of each table in ``q_nodes``; -1: the
                                 table reads the uniform grid j / T
    theta_max           (M, W)   float64, units "rad"
    cdf_error           (M, W)   float64, achieved worst-case cdf error (fraction)
    bin_error_pct       (M, W)   float64, achieved largest relative bin error (percent)
    nbytes              (M, W)   int64, bytes of each table's nodes
    materials/<i>/      attrs: name, tissue, extrapolate, between (resolved), between_bound
        theta_upper_deg     (m,)     the profile's bin edges, units "deg"
        cumulative          (W, m)   the profile each table was built from, units "1"
        source              (W,)     "measured" | "interpolated" | "extrapolated" | "model"
        estimated_error_pct (W,)     the profile's own estimated error (NaN: none)
        adjacent_cdf_distance (W-1,) D between neighbouring tables
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..foundation.errors import DatabaseError, ParameterError
from ..measured.sealed import (USERBLOCK_BYTES, check_hard_links, check_version, read_array,
                               read_sealed, seal)
from ..measured.profile import SOURCES as PROFILE_SOURCES
from ..measured.store import read_attrs, write_attrs
from ..phase.packing import TABLE_KINDS
from ..phase.table import TABLE_METHODS, breakpoint_grid
from ..measured.inputs import path_argument
from ..measured.loader import TISSUE_NAME_PATTERN
from .scene import ACCURACY_KINDS, extrapolation_policies

__all__ = ["FORMAT_NAME", "LAYOUT_VERSION", "MaterialData", "write_tableset", "read_tableset"]

#: The table-set layout this code writes and the newest it reads. 3: every table's
#: breakpoints q_j are stored (``count``, ``q_nodes``, ``q_offset``), so a change of the rule
#: that places them cannot decode an old file differently. 2: continuous tables hold their
#: profile's cumulatives off the uniform grid as extra nodes (root attribute
#: ``grid = "breakpoints"``), rebuilt at load by the rule of that version (one node per
#: distinct q: :func:`~phasedb.phase.table.breakpoint_grid` with ``empty_bins=False``).
#: 1: the uniform grid alone. Versions 1 and 2 still read, as written.
LAYOUT_VERSION = 3
#: Every table-set layout version this code reads (exactly these integers).
READ_VERSIONS = frozenset({1, 2, 3})
FORMAT_NAME = "phasedb-tableset"
_REBUILD = "phasedb tables"
#: What each built table's profile may say about its origin (those a Profile may say,
#: "model" included: tables cut from a model-only database).
SOURCES = PROFILE_SOURCES


@dataclass
class MaterialData:
    """What a table set stores per material besides its tables."""

    name: str
    tissue: str
    extrapolate: str
    between: str
    between_bound: float
    theta_upper_deg: np.ndarray
    cumulative: np.ndarray  # (W, m)
    source: list
    estimated_error_pct: np.ndarray  # (W,), NaN for none
    adjacent_cdf_distance: np.ndarray  # (W-1,)



def write_tableset(tmp, ts) -> None:
    """Write table set ``ts`` (a :class:`~phasedb.scene.tableset.TableSet`) to the HDF5 file ``tmp``."""
    import h5py

    md = ts.metadata
    with h5py.File(tmp, "w", userblock_size=USERBLOCK_BYTES) as f:
        f.attrs["format"] = FORMAT_NAME
        f.attrs["layout_version"] = LAYOUT_VERSION
        write_attrs(f, {k: v for k, v in md.items() if k not in ("format", "layout_version")})
        ds = f.create_dataset("wavelength_nm", data=ts.wavelengths_nm)
        ds.attrs["units"] = "nm"
        ds = f.create_dataset("nodes", data=ts.nodes)
        ds.attrs["units"] = TABLE_KINDS[ts.kind].units
        ds.attrs["description"] = (
            "every table's nodes end to end; table (i, k) is "
            "nodes[offset[i,k] : offset[i,k] + count[i,k]]; " + TABLE_KINDS[ts.kind].values
        )
        for name, unit in (("size", "1"), ("offset", "1"), ("theta_max", "rad"),
                           ("cdf_error", "1"), ("bin_error_pct", "%")):
            ds = f.create_dataset(name, data=getattr(ts, name))
            ds.attrs["units"] = unit
        per = ts.nodes.dtype.itemsize
        count = np.asarray(ts.node_counts(), dtype=np.int64)
        ds = f.create_dataset("nbytes", data=(count * per).astype(np.int64))
        ds.attrs["units"] = "byte"
        ds = f.create_dataset("count", data=count)
        ds.attrs["units"] = "1"
        q_nodes, q_offset = _breakpoint_arrays(ts)
        ds = f.create_dataset("q_nodes", data=q_nodes)
        ds.attrs["units"] = "1"
        ds.attrs["description"] = (
            "the breakpoints q_j (cumulative fractions) of every table not on the uniform grid "
            "j / T, end to end; table (i, k) reads q_nodes[q_offset[i,k] : q_offset[i,k] + "
            "count[i,k]] (q_offset -1: the uniform grid); a repeated q is a jump (an empty bin)")
        ds = f.create_dataset("q_offset", data=q_offset)
        ds.attrs["units"] = "1"
        g = f.create_group("materials")
        for i, m in enumerate(ts.material_data):
            mg = g.create_group(f"{i:04d}")
            mg.attrs["name"] = m.name
            mg.attrs["tissue"] = m.tissue
            mg.attrs["extrapolate"] = m.extrapolate
            mg.attrs["between"] = m.between
            mg.attrs["between_bound"] = float(m.between_bound)
            d = mg.create_dataset("theta_upper_deg", data=m.theta_upper_deg)
            d.attrs["units"] = "deg"
            d = mg.create_dataset("cumulative", data=m.cumulative)
            d.attrs["units"] = "1"
            mg.create_dataset("source", data=np.array(m.source, dtype=h5py.string_dtype()))
            d = mg.create_dataset("estimated_error_pct", data=m.estimated_error_pct)
            d.attrs["units"] = "%"
            d = mg.create_dataset("adjacent_cdf_distance", data=m.adjacent_cdf_distance)
            d.attrs["units"] = "1"
    seal(tmp, FORMAT_NAME)


def _breakpoint_arrays(ts):
    """``(q_nodes, q_offset)`` of table set ``ts``: the breakpoints of its tables off the
    uniform grid end to end (tables sharing nodes share them), -1 for the others."""
    M, W = ts.size.shape
    q_offset = np.full((M, W), -1, dtype=np.int64)
    chunks, seen, pos = [], {}, 0
    for (i, k), q in sorted((ts.breakpoints() or {}).items()):
        key = int(ts.offset[i, k])
        if key not in seen:
            seen[key] = pos
            chunks.append(np.asarray(q, dtype=np.float64))
            pos += q.size
        q_offset[i, k] = seen[key]
    q_nodes = np.concatenate(chunks) if chunks else np.zeros(0, dtype=np.float64)
    return q_nodes, q_offset


def read_tableset(path) -> dict:
    """Read and check a table-set file: the keyword arguments of ``TableSet(...)``.

    The checksum is verified before h5py parses the file; then every link must be a hard
    link, every shape and type match the layout (checked before reading), every coordinate
    be finite, every table lie inside the nodes array and within its ``theta_max``.

    Raises
    ------
    DatabaseError
        One line naming the file and the problem.
    """
    path = path_argument(path, "path")
    if not path.exists():
        raise DatabaseError(
            f"no table set at {path}; build one with 'phasedb tables SCENE.toml --out {path}'"
        )
    return read_sealed(path, _read_open, what="phasedb table set", rebuild=_REBUILD,
                       fix="rebuild it with 'phasedb tables'", more_errors=(ParameterError,))


def _text(attrs, key, damaged):
    value = attrs.get(key)
    if not isinstance(value, str) or "\0" in value:
        raise damaged(f"attribute {key!r} is {value!r}, not text")
    return value


def _number(attrs, key, damaged, lo=0.0):
    value = attrs.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
            np.isfinite(value) and value >= lo):
        raise damaged(f"attribute {key!r} is {value!r}, not a finite number >= {lo:g}")
    return float(value)


def _read_open(f, path, max_bytes) -> dict:
    import h5py

    def damaged(why):
        return DatabaseError(f"{path} is damaged: {why}; rebuild it with 'phasedb tables'")

    def newer(version):
        return DatabaseError(
            f"{path} has table-set layout version {version}, this phasedb reads "
            f"{LAYOUT_VERSION}; upgrade phasedb or rebuild it with 'phasedb tables'"
        )

    attrs = read_attrs(f)
    if attrs.get("format") != FORMAT_NAME:
        raise DatabaseError(
            f"{path} is an HDF5 file but not a phasedb table set (no format="
            f"'{FORMAT_NAME}'); pass a file written by 'phasedb tables'"
        )
    check_version(f.attrs.get("layout_version"), READ_VERSIONS, damaged, newer)
    check_hard_links(f, damaged)
    if attrs.get("method") not in TABLE_METHODS or attrs.get("precision") not in ("float32", "float64"):
        raise DatabaseError(f"{path} is damaged: unknown method or precision; rebuild it")
    if attrs.get("accuracy_kind") not in ACCURACY_KINDS:
        raise damaged(f"accuracy_kind is {attrs.get('accuracy_kind')!r}")
    _number(attrs, "accuracy_value", damaged)
    for key in ("scene_name", "created_by"):
        _text(attrs, key, damaged)
    kind = TABLE_METHODS[attrs["method"]].kind

    def array(group, key, ndim, shape=None, kind="f"):
        return read_array(group, key, damaged, ndim=ndim, shape=shape, kind=kind, max_bytes=max_bytes)

    wl = array(f, "wavelength_nm", 1)
    W = wl.size
    if "materials" not in f or not isinstance(f["materials"], h5py.Group):
        raise damaged("no materials group")
    keys = sorted(f["materials"])
    M = len(keys)
    if M == 0 or W == 0 or keys != [f"{i:04d}" for i in range(M)]:
        raise damaged(f"materials {keys[:5]} and {W} wavelengths do not form a table set")
    if not (np.all(np.isfinite(wl)) and wl[0] > 0 and np.all(np.diff(wl) > 0)):
        raise damaged("wavelength_nm is not finite, positive and strictly increasing")
    nodes = array(f, "nodes", 1)
    if nodes.dtype != np.dtype(attrs["precision"]):
        raise DatabaseError(
            f"{path} is damaged: nodes are {nodes.dtype}, the file says "
            f"{attrs['precision']}; rebuild it"
        )
    if not np.all(np.isfinite(nodes)):
        raise damaged("nodes hold non-finite values")
    grid = {k: array(f, k, 2, (M, W), "iu" if k in ("size", "offset") else "f")
            for k in ("size", "offset", "theta_max", "cdf_error", "bin_error_pct")}
    size, offset, theta_max = grid["size"], grid["offset"], grid["theta_max"]
    # Compare before adding: a size near 2**63 must not wrap past the bounds check.
    if np.any(size < 2) or np.any(size > nodes.size) or np.any(offset < 0) or np.any(offset > nodes.size):
        raise damaged("a table has a size < 2, a size or offset beyond the nodes array")
    version = int(f.attrs["layout_version"])
    if version >= 3:
        count = array(f, "count", 2, (M, W), "iu")
        q_offset = array(f, "q_offset", 2, (M, W), "iu")
        q_nodes = np.asarray(array(f, "q_nodes", 1), dtype=np.float64)
        if np.any(count < size) or np.any(count > nodes.size):
            raise damaged("a table's node count is below its size or beyond the nodes array")
    else:
        count = size if kind == "step" else size + 1
    if np.any(offset + count > nodes.size):
        raise damaged("a table reaches beyond the nodes array")
    if not (np.all(np.isfinite(theta_max)) and np.all(theta_max > 0) and np.all(theta_max <= np.pi)):
        raise damaged("theta_max is not in (0, pi] rad everywhere")
    if not np.all(np.isfinite(grid["cdf_error"])) or np.any(grid["cdf_error"] < 0):
        raise damaged("cdf_error holds values that are not finite and >= 0")
    # +inf is a bin error the builder states: a bin the profile leaves empty that the table
    # gives weight (scene.table_accuracy.table_bin_error_pct); NaN or a negative error is not.
    if np.any(np.isnan(grid["bin_error_pct"])) or np.any(grid["bin_error_pct"] < 0):
        raise damaged("bin_error_pct holds values that are NaN or negative")
    # Every table's last node within its theta_max (kind "mu": 1 - cos theta_max).
    top = np.take(nodes.astype(np.float64), (offset + count - 1).ravel()).reshape(M, W)
    limit = 1.0 - np.cos(theta_max) if kind == "mu" else theta_max
    if np.any(top > limit * (1 + 1e-6) + 1e-12):
        raise damaged("a table's nodes go beyond its theta_max")
    materials = []
    for key in keys:
        mg = f["materials"][key]
        if not isinstance(mg, h5py.Group):
            raise damaged(f"materials/{key} is not a group")
        ma = read_attrs(mg)
        edges = np.asarray(array(mg, "theta_upper_deg", 1), dtype=np.float64)
        cum = np.asarray(array(mg, "cumulative", 2, (W, edges.size)), dtype=np.float64)
        source = array(mg, "source", 1, (W,), "O")
        err = np.asarray(array(mg, "estimated_error_pct", 1, (W,)), dtype=np.float64)
        dist = np.asarray(array(mg, "adjacent_cdf_distance", 1, (W - 1,)), dtype=np.float64)
        source = [s.decode() if isinstance(s, bytes) else str(s) for s in source]
        if not (edges.size and np.all(np.isfinite(edges)) and edges[0] > 0 and edges[-1] <= 180
                and np.all(np.diff(edges) > 0)):
            raise damaged(f"material {key} has bin edges outside (0, 180] deg or not increasing")
        if not (np.all(np.isfinite(cum)) and np.all(cum >= 0) and np.all(np.diff(cum, axis=1) >= 0)
                and np.all(np.abs(cum[:, -1] - 1.0) <= 1e-9)):
            raise damaged(f"material {key} has a profile that is not a cumulative ending at 1")
        if any(s not in SOURCES for s in source):
            raise damaged(f"material {key} has a source outside {SOURCES}")
        if np.any(err < 0) or np.any(np.isinf(err)) or not (np.all(np.isfinite(dist))
                                                            and np.all(dist >= 0)):
            raise damaged(f"material {key} has negative or infinite errors or distances")
        m = MaterialData(
            name=_text(ma, "name", damaged), tissue=_text(ma, "tissue", damaged),
            extrapolate=_text(ma, "extrapolate", damaged), between=_text(ma, "between", damaged),
            between_bound=_number(ma, "between_bound", damaged),
            theta_upper_deg=edges, cumulative=cum, source=source,
            estimated_error_pct=err, adjacent_cdf_distance=dist,
        )
        if m.between not in ("interpolate", "nearest"):
            raise DatabaseError(f"{path} is damaged: material {key} has between={m.between!r}")
        if m.extrapolate not in extrapolation_policies():
            raise damaged(f"material {key} has extrapolate={m.extrapolate[:40]!r}, not one of "
                          f"{extrapolation_policies()}")
        if not TISSUE_NAME_PATTERN.match(m.tissue):
            raise damaged(f"material {key} names the tissue {m.tissue[:40]!r}, not a tissue name")
        if not m.name.strip() or any(ord(c) < 32 or ord(c) == 127 for c in m.name):
            raise damaged(f"material {key} has the name {m.name[:40]!r}, empty or with a "
                          "control character")
        materials.append(m)
    grid_kind = attrs.get("grid", "uniform")
    if grid_kind not in ("uniform", "breakpoints"):
        raise damaged(f"attribute 'grid' is {grid_kind!r}, not 'uniform' or 'breakpoints'")
    if version >= 3:
        breakpoints = _stored_breakpoints(q_nodes, q_offset, count, size, kind, damaged)
    else:
        breakpoints = _rebuilt_breakpoints(grid_kind, kind, size, materials)
        count = np.asarray(count if np.ndim(count) else np.full((M, W), count), np.int64).copy()
        for (i, k), q in breakpoints.items():
            count[i, k] = q.size
        if np.any(offset + count > nodes.size):
            raise damaged("a table reaches beyond the nodes array")
        top = np.take(nodes.astype(np.float64), (offset + count - 1).ravel()).reshape(M, W)
        if np.any(top > limit * (1 + 1e-6) + 1e-12):
            raise damaged("a table's nodes go beyond its theta_max")
    metadata = {k: v for k, v in attrs.items() if k not in ("format", "layout_version")}
    return dict(materials=materials, metadata=metadata, path=path.resolve(), wavelengths_nm=wl,
                nodes=nodes, size=size, offset=offset, theta_max=theta_max,
                cdf_error=grid["cdf_error"], bin_error_pct=grid["bin_error_pct"],
                breakpoints=breakpoints)


def _stored_breakpoints(q_nodes, q_offset, count, size, kind, damaged) -> dict:
    """Layout 3: ``(i, k) -> q`` of every table off the uniform grid, each checked: from 0 to
    1, non-decreasing, no value more than twice (a jump has two limits), one per node."""
    M, W = size.shape
    if kind == "step":
        if np.any(q_offset != -1) or q_nodes.size or np.any(count != size):
            raise damaged("a published (step) table has breakpoints or a count other than its size")
        return {}
    if not np.all(np.isfinite(q_nodes)):
        raise damaged("q_nodes hold non-finite values")
    out = {}
    for i in range(M):
        for k in range(W):
            a, n, T = int(q_offset[i, k]), int(count[i, k]), int(size[i, k])
            if a == -1:
                if n != T + 1:
                    raise damaged(f"table ({i}, {k}) on the uniform grid has {n} nodes, not {T + 1}")
                continue
            if a < 0 or a > q_nodes.size or n > q_nodes.size - a or n < T + 1:
                raise damaged(f"table ({i}, {k}) has breakpoints beyond q_nodes or too few")
            q = q_nodes[a: a + n]
            dq = np.diff(q)
            if (q[0] != 0.0 or q[-1] != 1.0 or np.any(dq < 0)
                    or np.any((dq[:-1] == 0) & (dq[1:] == 0))):
                raise damaged(f"table ({i}, {k}) has breakpoints that do not rise from 0 to 1")
            out[i, k] = q
    return out


def _rebuilt_breakpoints(grid_kind, kind, size, materials) -> dict:
    """Layouts 1 and 2: the breakpoints by the rule their writers used (layout 2: the
    profile's cumulatives off the grid, one node per distinct q; layout 1: none)."""
    if grid_kind != "breakpoints" or kind == "step":
        return {}
    M, W = size.shape
    out = {}
    for i in range(M):
        for k in range(W):
            q = breakpoint_grid(int(size[i, k]), materials[i].cumulative[k], empty_bins=False)
            if q.size != int(size[i, k]) + 1:
                out[i, k] = q
    return out
