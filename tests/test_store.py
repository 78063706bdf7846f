"""The HDF5 store: self-describing, atomic writes, every damaged file refused in one line."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from phasedb import PhaseDB
from phasedb.database.db import shipped_data_files
from phasedb.foundation.errors import DatabaseError, DataFileError
from phasedb.measured.sealed import seal
from phasedb.measured.store import LAYOUT_VERSION, read_database, read_state, write_state


@pytest.fixture
def built(tmp_path):
    path = tmp_path / "db.h5"
    PhaseDB.build(shipped_data_files(), out=path)
    return path


def _text(value):
    """An attribute's text: layout 3 stores it as fixed-length UTF-8 (read as bytes)."""
    return value.decode("utf-8") if isinstance(value, bytes) else value


def test_layout_is_self_describing(built):
    with h5py.File(built, "r") as f:
        assert _text(f.attrs["format"]) == "phasedb"
        assert f.attrs["layout_version"] == LAYOUT_VERSION
        g = f["tissues/epidermis"]
        assert _text(g["wavelength_nm"].attrs["units"]) == "nm"
        assert _text(g["theta_upper_deg"].attrs["units"]) == "deg"
        assert _text(g["cumulative"].attrs["units"]) == "1"
        assert "Bruls" in _text(g.attrs["citation"])
        assert g.attrs["resolution_pct"] == pytest.approx(0.1)
        assert g["cumulative"].shape == (4, 13)


def test_round_trip_is_exact(built, shipped_profiles):
    contents = read_database(built)
    for (tissue, wl), p in shipped_profiles.items():
        rec = contents.tissues[tissue]
        k = list(rec.wavelength_nm).index(wl)
        assert rec.cumulative[k].tolist() == p.cumulative.tolist()


@pytest.mark.parametrize("compact", [False, True])
def test_state_dicts_round_trip(tmp_path, compact):
    state = {
        "mean": np.arange(3.0),
        "n_components": 2,
        "representation": "clr",
        "explained": [0.9, 0.1],
        "names": ["a", "b"],
        "none": None,
        "nested": {"x": np.ones((2, 2)), "flag": True},
    }
    with h5py.File(tmp_path / "s.h5", "w") as f:
        write_state(f.create_group("m"), dict(state, long=np.linspace(0, 1, 100)),
                    compact=compact)
    with h5py.File(tmp_path / "s.h5", "r") as f:
        back = read_state(f["m"])
        # compact: arrays of 32 or more elements deflated, text in fixed-length strings
        assert (f["m/long"].compression == "gzip") is compact
    assert back["n_components"] == 2 and back["representation"] == "clr"
    assert back["names"] == ["a", "b"] and back["none"] is None
    assert back["nested"]["flag"] is True or back["nested"]["flag"] == True  # noqa: E712
    np.testing.assert_array_equal(back["mean"], state["mean"])
    np.testing.assert_array_equal(back["long"], np.linspace(0, 1, 100))
    np.testing.assert_array_equal(back["explained"], [0.9, 0.1])
    assert back["nested"]["flag"] == True  # noqa: E712 (numpy bool)


def _damage_dataset(path, key, value):
    with h5py.File(path, "r+") as f:
        f[f"tissues/epidermis/{key}"][0, 0] = value
    seal(path, "phasedb")  # crafted damage that passes the checksum reaches the deeper checks


@pytest.mark.parametrize(
    "damage, fragment",
    [
        (lambda p: p.write_bytes(p.read_bytes()[: len(p.read_bytes()) // 2]), "not a readable HDF5"),
        (lambda p: p.write_bytes(np.random.default_rng(0).bytes(4096)), "not a readable HDF5"),
        (lambda p: p.write_bytes(b""), "not a readable HDF5"),
        (lambda p: _other_program(p), "not a phasedb database"),
        (lambda p: _set_root_attr(p, "layout_version", LAYOUT_VERSION + 1), "upgrade phasedb"),
        (lambda p: _damage_dataset(p, "cumulative", np.nan), "non-finite"),
        (lambda p: _damage_dataset(p, "cumulative", 2.0), "decreasing"),
        (lambda p: _delete(p, "tissues/epidermis/wavelength_nm"), "no dataset 'wavelength_nm'"),
        (lambda p: _reshape(p), "shape"),
        (lambda p: _delete(p, "tissues"), "no /tissues"),
    ],
)
def test_damaged_files_get_one_line_errors(built, damage, fragment):
    damage(built)
    with pytest.raises(DatabaseError) as info:
        PhaseDB.open(built)
    msg = str(info.value)
    assert fragment in msg and "\n" not in msg and str(built) in msg


def _other_program(p):
    with h5py.File(p, "w") as f:
        f["data"] = np.arange(3)


def _set_root_attr(p, key, value):
    with h5py.File(p, "r+") as f:
        f.attrs[key] = value
    seal(p, "phasedb")


def _delete(p, key):
    with h5py.File(p, "r+") as f:
        del f[key]
    seal(p, "phasedb")


def _reshape(p):
    with h5py.File(p, "r+") as f:
        g = f["tissues/epidermis"]
        data = g["cumulative"][()]
        del g["cumulative"]
        g["cumulative"] = data[:3]
    seal(p, "phasedb")


def test_missing_database_names_the_way_out(tmp_path):
    with pytest.raises(DatabaseError, match="phasedb build --out"):
        PhaseDB.open(tmp_path / "none.h5")


def _bytes_and_folder(path):
    return path.read_bytes(), sorted(x.name for x in path.parent.iterdir())


@pytest.mark.parametrize(
    "bad_csv",
    [
        "",
        "tissue,wavelength_nm,2.5,7.5\nskin,500,60,50\n",
        "tissue,wavelength_nm,2.5,7.5\nskin,500,60,99\n",
        "tissue,wavelength_nm,2.5,7.5\nskin,500,nan,100\n",
        "tissue,wavelength_nm,2.5,7.5\nskin,500,60\n",
        "tissue,wavelength_nm,2.5,7.5\nskin,500,60,100\nskin,500,60,100\n",
        "tissue,wavelength_nm,7.5,2.5\nskin,500,60,100\n",
        "tissue,wavelength_nm,2.5,7.5\nskin,500,160,100\n",
        # duplicates a shipped measurement: refused across files
        "tissue,wavelength_nm,2.5,7.5\nepidermis,436,60,100\n",
    ],
)
def test_failed_build_leaves_previous_database_byte_for_byte(built, tmp_path_factory, bad_csv):
    before = _bytes_and_folder(built)
    bad = tmp_path_factory.mktemp("input") / "bad.csv"
    bad.write_text(bad_csv)
    with pytest.raises(DataFileError):
        PhaseDB.build([*shipped_data_files(), bad], out=built)
    assert _bytes_and_folder(built) == before


def test_interrupted_write_leaves_previous_database_and_no_temporary(built, monkeypatch):
    import phasedb.measured.store as store

    before = _bytes_and_folder(built)

    def crash(tmp, contents):
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = "phasedb"
        raise KeyboardInterrupt  # as if the user pressed Ctrl-C half-way

    monkeypatch.setattr(store, "_write_h5", crash)
    with pytest.raises(KeyboardInterrupt):
        PhaseDB.build(shipped_data_files(), out=built)
    assert _bytes_and_folder(built) == before


def test_write_that_fails_verification_replaces_nothing(built, monkeypatch):
    import phasedb.measured.store as store

    before = _bytes_and_folder(built)
    real = store._write_h5

    def writes_garbage(tmp, contents):
        real(tmp, contents)
        with h5py.File(tmp, "r+") as f:
            f["tissues/epidermis/cumulative"][0, 0] = np.inf
        seal(tmp, "phasedb")

    monkeypatch.setattr(store, "_write_h5", writes_garbage)
    with pytest.raises(DatabaseError, match="non-finite"):
        PhaseDB.build(shipped_data_files(), out=built)
    assert _bytes_and_folder(built) == before


def test_unwritable_folder(tmp_path):
    with pytest.raises(DatabaseError, match="does not exist"):
        PhaseDB.build(shipped_data_files(), out=tmp_path / "no" / "db.h5")


def test_model_arrays_carry_units(built):
    with h5py.File(built, "r") as f:
        g = f["tissues/epidermis/models/spectral"]
        assert _text(g["wavelengths_nm"].attrs["units"]) == "nm"
        assert _text(g["components"].attrs["units"]) == "1"
        assert _text(g["loo_rms_pct"].attrs["units"]).startswith("percent")
