"""Crafted files that pass the checksum (sealed again after the edit) are still refused in one line."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from phasedb import PhaseDB, load_tables
from phasedb.database.db import default_database_path, shipped_data_files
from phasedb.foundation.errors import DatabaseError
from phasedb.measured.sealed import seal
from phasedb.measured.store import LAYOUT_VERSION
from phasedb.scene.build import build_tables
from phasedb.scene.scene import Scene

SCENE = """
name = "crafted"
wavelengths = [302, 400, 436]
accuracy = { cdf_error = 1e-3 }
[[materials]]
name = "epi"
tissue = "epidermis"
"""


@pytest.fixture(scope="module")
def originals(tmp_path_factory):
    folder = tmp_path_factory.mktemp("orig")
    db = PhaseDB.build(shipped_data_files(), out=folder / "db.h5")
    build_tables(Scene.from_toml(SCENE, source="c.toml"), db).save(folder / "ts.h5")
    return (folder / "db.h5").read_bytes(), (folder / "ts.h5").read_bytes()


def _craft(tmp_path, data, kind, edit):
    path = tmp_path / f"{kind}.h5"
    path.write_bytes(data)
    with h5py.File(path, "r+") as f:
        edit(f, tmp_path)
    seal(path, "phasedb" if kind == "db" else "phasedb-tableset")
    return path


def _refused(read, path, fragment):
    with pytest.raises(DatabaseError) as info:
        read(path)
    msg = str(info.value)
    assert fragment in msg and "\n" not in msg and str(path) in msg, msg


def _replace(f, key, value):
    del f[key]
    f[key] = value


def _external(f, tmp_path):
    with h5py.File(tmp_path / "other.h5", "w") as g:
        g["x"] = np.array([302.0, 365.0, 436.0, 546.0])
    del f["tissues/epidermis/wavelength_nm"]
    f["tissues/epidermis/wavelength_nm"] = h5py.ExternalLink(str(tmp_path / "other.h5"), "x")


def _soft(f, tmp_path):
    del f["tissues/epidermis/wavelength_nm"]
    f["tissues/epidermis/wavelength_nm"] = h5py.SoftLink("/tissues/stratum_corneum/wavelength_nm")


def _huge_chunked(f, tmp_path):
    # 16 GB of fill values if read: refused from its shape, before any read.
    del f["tissues/epidermis/wavelength_nm"]
    f["tissues/epidermis"].create_dataset("wavelength_nm", shape=(2_000_000_000,), dtype="f8",
                                         chunks=(1024,))


def _rename_attr(f, tmp_path):
    g = f["tissues/epidermis"]
    g.attrs["resolution_pcu"] = g.attrs["resolution_pct"]
    del g.attrs["resolution_pct"]


def _attr(key, value):
    def edit(f, tmp_path):
        f.attrs[key] = value
    return edit


@pytest.mark.parametrize("edit, fragment", [
    (_external, "ExternalLink"),
    (_soft, "SoftLink"),
    (_huge_chunked, "more than a file of this size can hold"),
    (_rename_attr, "provenance 'resolution_pct'"),
    (_attr("layout_version", float(LAYOUT_VERSION)), "not an integer"),
    (_attr("layout_version", True), "not an integer"),
    (_attr("layout_version", "2"), "not an integer"),
    (_attr("layout_version", 0), "layout version 0 is not one this phasedb reads"),
    (_attr("layout_version", LAYOUT_VERSION + 1), "upgrade phasedb"),
    (lambda f, t: _replace(f, "tissues/epidermis/wavelength_nm", [302.0, np.nan, 436.0, 546.0]),
     "non-finite"),
    (lambda f, t: _replace(f, "tissues/epidermis/wavelength_nm", [-1.0, 365.0, 436.0, 546.0]),
     "wavelength <= 0"),
    (lambda f, t: f["tissues/epidermis"].attrs.__setitem__("files", 3), "is damaged"),
])
def test_crafted_databases_refused(originals, tmp_path, edit, fragment):
    _refused(PhaseDB.open, _craft(tmp_path, originals[0], "db", edit), fragment)


def _scale_nodes(f, tmp_path):
    nodes = f["nodes"][()]
    f["nodes"][...] = nodes * 2  # doubled angles


def _huge_nodes(f, tmp_path):
    # 8 TB of fill values if read: refused from its shape before any read.
    dtype = f["nodes"].dtype
    del f["nodes"]
    f.create_dataset("nodes", shape=(10**12,), dtype=dtype, chunks=(4096,))


def _external_nodes(f, tmp_path):
    with h5py.File(tmp_path / "other.h5", "w") as g:
        g["x"] = f["nodes"][()]
    del f["nodes"]
    f["nodes"] = h5py.ExternalLink(str(tmp_path / "other.h5"), "x")


@pytest.mark.parametrize("edit, fragment", [
    (_huge_nodes, "more than a file of this size can hold"),
    (_external_nodes, "ExternalLink"),
    (lambda f, t: f["wavelength_nm"].__setitem__(1, np.nan), "wavelength_nm is not finite"),
    (_scale_nodes, "beyond its theta_max"),
    (lambda f, t: f["size"].__setitem__((0, 0), 2**63 - 1), "size or offset beyond"),
    (lambda f, t: f["offset"].__setitem__((0, 1), 2**62), "size or offset beyond"),
    (lambda f, t: f["theta_max"].__setitem__((0, 0), np.nan), "theta_max is not in (0, pi]"),
    (lambda f, t: f["theta_max"].__setitem__((0, 0), -1.0), "theta_max is not in (0, pi]"),
    (lambda f, t: f.attrs.__delitem__("accuracy_value"), "accuracy_value"),
    (lambda f, t: f.attrs.__setitem__("accuracy_kind", "bogus"), "accuracy_kind"),
    (lambda f, t: f.attrs.__setitem__("layout_version", np.float64(1)), "not an integer"),
    (lambda f, t: _replace(f, "materials/0000/source", np.array([b"measured"] * 2, dtype=object)),
     "shape"),
    (lambda f, t: f["materials/0000"].attrs.__setitem__("name", 5), "attribute 'name'"),
    (lambda f, t: f.__setitem__("materials/0000/link", h5py.SoftLink("/nodes")), "SoftLink"),
    (lambda f, t: _replace(f, "materials/0000/cumulative", f["materials/0000/cumulative"][()] * 2),
     "not a cumulative ending at 1"),
])
def test_crafted_table_sets_refused(originals, tmp_path, edit, fragment):
    _refused(load_tables, _craft(tmp_path, originals[1], "ts", edit), fragment)


def test_summary_of_crafted_file_never_raises_key_error(originals, tmp_path):
    # A file that passes every check reads back whole: summary() has all it needs.
    path = tmp_path / "ok.h5"
    path.write_bytes(originals[1])
    load_tables(path).summary()


def test_file_without_checksum_says_rebuild(originals, tmp_path):
    # A file of an earlier phasedb (no user block) is named as such, with the way out.
    old = tmp_path / "old.h5"
    with h5py.File(old, "w") as f:
        f.attrs["format"] = "phasedb"
        f.attrs["layout_version"] = 1
    _refused(PhaseDB.open, old, "before its files carried checksums")
    with pytest.raises(DatabaseError, match="rebuild it with 'phasedb tables'"):
        load_tables(old)


def test_default_cache_of_an_earlier_phasedb_rebuilds_itself(tmp_path, monkeypatch):
    monkeypatch.setenv("PHASEDB_CACHE_DIR", str(tmp_path))
    with h5py.File(default_database_path(), "w") as f:
        f.attrs["format"] = "phasedb"
        f.attrs["layout_version"] = 1
    db = PhaseDB.open()
    assert db.path == default_database_path() and db.layout_version == LAYOUT_VERSION
    assert PhaseDB.open(default_database_path()).tissues == db.tissues


@pytest.mark.parametrize("flip", [0, 100, 511, 512, 600, -1])
def test_any_flip_in_header_or_body_is_refused(originals, tmp_path, flip):
    data = bytearray(originals[0])
    data[flip] ^= 1
    path = tmp_path / "f.h5"
    path.write_bytes(bytes(data))
    with pytest.raises(DatabaseError, match="not a readable HDF5 file|not a phasedb database"):
        PhaseDB.open(path)


@pytest.mark.parametrize("edit", [
    lambda g: g.attrs.__setitem__("pseudocount", "many"),
    lambda g: _replace(g, "components", np.ones(3)),
    lambda g: g.attrs.__setitem__("n_components", np.ones(3)),
    lambda g: g.__delitem__("scores"),
])
def test_crafted_spectral_models_refused_at_first_use(originals, tmp_path, edit):
    path = _craft(tmp_path, originals[0], "db",
                  lambda f, t: edit(f["tissues/epidermis/models/spectral"]))
    db = PhaseDB.open(path)
    with pytest.raises(DatabaseError, match="spectral model of 'epidermis' is unreadable"):
        db.profile("epidermis", 500)


def test_large_files_are_hashed_from_disk(originals, tmp_path, monkeypatch):
    import phasedb.measured.sealed as sealed

    path = tmp_path / "db.h5"
    path.write_bytes(originals[0])
    monkeypatch.setattr(sealed, "IN_MEMORY_BYTES", 1000)  # as if the file were large
    monkeypatch.setattr(sealed, "_CHUNK", 4096)
    assert PhaseDB.open(path).tissues == ("epidermis", "stratum_corneum")
    data = bytearray(originals[0])
    data[-100] ^= 8
    path.write_bytes(bytes(data))
    _refused(PhaseDB.open, path, "checksum does not match")


def test_a_large_file_of_another_kind_costs_only_its_header(tmp_path, monkeypatch):
    big = tmp_path / "big.bin"
    with open(big, "wb") as fh:
        fh.truncate(50 * 10**9)  # sparse: 50 GB that is never read
    _refused(PhaseDB.open, big, "no valid phasedb checksum header")


def _many_links(f, tmp_path):
    for i in range(50):  # the same tissue group under 50 more names
        f[f"tissues/epi{i}"] = f["tissues/epidermis"]


def _many_attributes(f, tmp_path):
    g = f["tissues/epidermis"]
    for i in range(1500):
        g.attrs[f"a{i}"] = i


def _rename_tissue(name):
    def edit(f, tmp_path):
        f.move("tissues/epidermis", f"tissues/{name}")
    return edit


@pytest.mark.parametrize("edit, fragment", [
    (_many_links, "more than one link"),
    (_many_attributes, "1511 attributes, more than the 1000"),
    (_rename_tissue("epi\ndermis"), "is not a tissue name"),
])
def test_crafted_database_structure_is_bounded(originals, tmp_path, edit, fragment):
    _refused(PhaseDB.open, _craft(tmp_path, originals[0], "db", edit), fragment)


def _model_value(key, fn):
    def edit(g):
        target = g if key in g else None
        if target is not None:
            a = g[key][()]
            del g[key]
            g[key] = fn(np.asarray(a, dtype=float))
        else:
            g.attrs[key] = fn(np.asarray(g.attrs[key], dtype=float))
    return edit


@pytest.mark.parametrize("key, fn", [
    ("loo_rms_pct", lambda a: -a),  # reported as a negative estimated error
    ("loo_rms_pct", lambda a: np.full_like(a, np.nan)),  # reported as "no estimate"
    ("profile_error_pct", lambda a: np.full_like(a, np.inf)),
    ("training_rms_pct", lambda a: -a),
    ("reconstruction_error_pct", lambda a: np.float64(np.inf)),
])
def test_crafted_model_errors_refused_at_first_use(originals, tmp_path, key, fn):
    path = _craft(tmp_path, originals[0], "db",
                  lambda f, t: _model_value(key, fn)(f["tissues/epidermis/models/spectral"]))
    db = PhaseDB.open(path)
    with pytest.raises(DatabaseError, match="spectral model of 'epidermis' is unreadable"):
        db.profile("epidermis", 500)


def _material_attr(key, value):
    def edit(f, tmp_path):
        f["materials/0000"].attrs[key] = value
    return edit


@pytest.mark.parametrize("edit, fragment", [
    (lambda f, t: f["cdf_error"].__setitem__((0, 0), np.inf), "cdf_error holds values that are not finite"),
    (lambda f, t: f["bin_error_pct"].__setitem__((0, 0), np.nan), "bin_error_pct holds values"),
    (lambda f, t: f["bin_error_pct"].__setitem__((0, 0), -1.0), "bin_error_pct holds values"),
    (_material_attr("extrapolate", "bogus"), "extrapolate='bogus'"),
    (_material_attr("tissue", "epi\ndermis"), "not a tissue name"),
    (_material_attr("name", "epi\nline"), "control character"),
    (lambda f, t: f["materials/0000/estimated_error_pct"].__setitem__(0, np.inf), "infinite errors"),
])
def test_crafted_table_set_values_refused(originals, tmp_path, edit, fragment):
    _refused(load_tables, _craft(tmp_path, originals[1], "ts", edit), fragment)
