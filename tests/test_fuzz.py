"""Bit flips of built files: every read refuses in one line or returns the original content."""

from __future__ import annotations

import pytest

from phasedb import PhaseDB
from phasedb.database.db import shipped_data_files
from phasedb.scene.build import build_tables
from phasedb.scene.scene import Scene
from support.fuzz import flip_bits, read_database_file, read_tableset_file, same_value

SCENE = """
name = "fuzz"
wavelengths = [302, 400, 436]
accuracy = { cdf_error = 1e-3 }
[[materials]]
name = "epi"
tissue = "epidermis"
"""


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fuzz")
    db = PhaseDB.build(shipped_data_files(), out=folder / "db.h5")
    ts = build_tables(Scene.from_toml(SCENE, source="fuzz.toml"), db)
    ts.save(folder / "tables.h5")
    return folder / "db.h5", folder / "tables.h5"


@pytest.mark.parametrize("kind", ["database", "tableset"])
def test_single_bit_flips_never_read_silently_wrong(files, kind):
    path = files[0] if kind == "database" else files[1]
    read = read_database_file if kind == "database" else read_tableset_file
    counts = flip_bits(path, read, 300, rng=12 if kind == "database" else 13)
    assert counts.changed == 0 and counts.crashed == 0, counts.to_dict()
    assert counts.refused + counts.identical == 300
    assert counts.refused > 0


def test_same_value_sees_one_changed_number(files):
    a, b = read_database_file(files[0]), read_database_file(files[0])
    assert same_value(a, b)
    b.tissues["epidermis"].cumulative[0, 0] += 1e-15
    assert not same_value(a, b)


@pytest.mark.parametrize("kind", ["database", "tableset"])
def test_damage_that_passes_the_checksum_never_raises_a_bug(files, kind):
    """Numbers flipped and the file sealed again (a crafted file): every read and use either
    refuses in one line or works; never AttributeError/TypeError/IndexError/KeyError/warning."""
    import warnings

    from support.fuzz import numeric_data_ranges, use_database_file, use_tableset_file

    path = files[0] if kind == "database" else files[1]
    use = use_database_file if kind == "database" else use_tableset_file
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # an overflow inside numpy/scipy counts as a crash
        counts = flip_bits(path, use, 120, rng=21, reseal="phasedb" if kind == "database"
                           else "phasedb-tableset", where=numeric_data_ranges(path))
    assert counts.crashed == 0, counts.to_dict()
    assert counts.refused > 0 and counts.refused + counts.identical + counts.changed == 120
