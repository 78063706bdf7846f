"""PhaseDB: the default database appears by itself, is rebuilt when data change, queries are exact."""

from __future__ import annotations

import os

import pytest

from phasedb import PhaseDB
from phasedb.database.db import default_database_path, shipped_data_files
from phasedb.foundation.errors import DataFileError, UnknownTissueError, WavelengthError


def test_default_database_lists_the_measurements(db):
    assert db.tissues == ("epidermis", "stratum_corneum")
    assert db.wavelengths("stratum_corneum").tolist() == [254, 302, 365, 436, 546]
    assert db.wavelengths("epidermis").tolist() == [302, 365, 436, 546]


def test_measured_profiles_are_returned_exactly(db, shipped_profiles):
    for (tissue, wl), p in shipped_profiles.items():
        q = db.profile(tissue, wl)
        assert q.source == "measured"
        assert q.cumulative.tolist() == p.cumulative.tolist()
        assert q.theta_upper_deg.tolist() == p.theta_upper_deg.tolist()


def test_unknown_tissue_lists_the_known_ones(db):
    with pytest.raises(UnknownTissueError, match="epidermis, stratum_corneum") as info:
        db.profile("dermis", 436)
    assert isinstance(info.value, KeyError)
    assert str(info.value).startswith("unknown tissue 'dermis'")


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -1.0, 0.0, "abc", None])
def test_bad_wavelengths(db, bad):
    with pytest.raises(WavelengthError, match="wavelength_nm must be"):
        db.profile("epidermis", bad)


def test_default_database_is_rebuilt_when_the_cache_is_damaged_or_stale(tmp_path, monkeypatch):
    monkeypatch.setenv("PHASEDB_CACHE_DIR", str(tmp_path))
    first = PhaseDB.open()
    path = default_database_path()
    assert first.path == path and path.exists()
    mtime = path.stat().st_mtime_ns
    assert PhaseDB.open().path == path and path.stat().st_mtime_ns == mtime  # reused
    path.write_bytes(b"garbage")
    assert PhaseDB.open().tissues == first.tissues  # damaged cache: rebuilt silently
    import phasedb.database.db as dbmod

    monkeypatch.setattr(dbmod, "_source_hash", lambda files, exclude=(): "changed-data")
    rebuilt = PhaseDB.open()
    assert rebuilt.source_hash == "changed-data"


def test_default_database_works_when_the_cache_folder_is_unwritable(tmp_path, monkeypatch):
    blocker = tmp_path / "file-not-folder"
    blocker.write_text("x")
    monkeypatch.setenv("PHASEDB_CACHE_DIR", str(blocker / "sub"))
    assert PhaseDB.open().tissues == ("epidermis", "stratum_corneum")


def test_build_with_exclusion_and_extra_files(tmp_path):
    extra = tmp_path / "mine.csv"
    extra.write_text("# Me (2026). Made up.\ntissue,wavelength_nm,2.5,7.5\nphantom,500,40,100\n")
    out = tmp_path / "db.h5"
    db = PhaseDB.build([*shipped_data_files(), extra], out=out, exclude=[("epidermis", 436)])
    assert db.wavelengths("epidermis").tolist() == [302, 365, 546]
    assert db.tissues == ("epidermis", "phantom", "stratum_corneum")
    assert db.profile("phantom", 500).cumulative.tolist() == [0.4, 1.0]
    assert db.provenance("phantom")["citation"] == "Me (2026). Made up."
    assert db.info()["tissues"]["phantom"]["theta_upper_deg"] == [2.5, 7.5]
    with pytest.raises(DataFileError, match="matches no measurement"):
        PhaseDB.build(shipped_data_files(), out=out, exclude=[("epidermis", 437)])


def test_tissue_with_mismatched_bins_is_refused(tmp_path):
    extra = tmp_path / "mine.csv"
    extra.write_text("tissue,wavelength_nm,2.5,7.5\nepidermis,500,40,100\n")
    with pytest.raises(DataFileError, match="one tissue needs one set of bins"):
        PhaseDB.build([*shipped_data_files(), extra], out=tmp_path / "db.h5")


def test_info_is_json_ready(db):
    import json

    info = db.info()
    json.dumps(info)
    assert info["tissues"]["epidermis"]["wavelengths_nm"] == [302, 365, 436, 546]
    assert info["size_bytes"] == os.path.getsize(db.path)


def test_shipped_data_found_in_an_installed_namespace_package(monkeypatch, tmp_path):
    """An installed (non-editable) phasedb.data is a namespace package: files() returns a
    MultiplexedPath, whose str() is no path. The CSVs must still be found through it."""
    from importlib.resources.readers import MultiplexedPath

    import phasedb.database.db as dbmod

    shipped = shipped_data_files()
    (tmp_path / shipped[0].name).write_bytes(shipped[0].read_bytes())
    (tmp_path / "README.md").write_text("not a measurement")
    monkeypatch.setattr(dbmod.resources, "files", lambda name: MultiplexedPath(tmp_path))
    assert shipped_data_files() == [tmp_path / shipped[0].name]
