"""Large requests refused up front in one line stating the memory they would need; counts alike."""

from __future__ import annotations

import re

import pytest

from phasedb.cli import main
from phasedb.foundation.errors import ParameterError
from phasedb.scene.build import build_tables
from phasedb.scene.scene import Scene
from phasedb.validation.experiments import MIN_SAMPLES, check_samples


def _err(capsys):
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("size, fmt", [(67108864, "csv"), (10**7, "json"), (2**22, "mitsuba")])
def test_huge_export_refused_with_its_memory(tmp_path, capsys, size, fmt):
    assert main(["export", "epidermis", "436", "--format", fmt, "--size", str(size),
                 "--out", str(tmp_path / "x")]) == 2
    err = _err(capsys)
    assert f"--size {size}" in err and "GB of memory" in err and "smaller --size" in err
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("cmd", [["goniometer", "epidermis", "436"], ["report", "--out", "r"]])
def test_samples_same_rules_everywhere(cmd, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for bad, fragment in (("1", f"integer >= {MIN_SAMPLES}"), ("2.5", "integer"), ("1_000", "integer"),
                          ("abc", "integer"), ("1e11", "GB of memory"), ("0", "integer")):
        assert main([*cmd, "--samples", bad]) == 2, bad
        err = _err(capsys)
        assert "--samples" in err and fragment in err, err
    assert not (tmp_path / "r").exists()


def test_samples_written_as_powers_of_ten(capsys):
    assert main(["goniometer", "epidermis", "436", "--samples", "1e3", "--json"]) == 0
    assert '"n": 1000' in capsys.readouterr().out
    assert check_samples(1e5) == 100000 and check_samples(100) == 100
    with pytest.raises(ParameterError, match="n must be an integer >= 100"):
        check_samples(99)


def test_goniometer_takes_several_g(capsys):
    assert main(["goniometer", "epidermis", "436", "--samples", "1000", "--g", "0.76", "0.748",
                 "--g", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "hg:0.76 " in out and "hg:0.748" in out and "hg:0.5 " in out


def test_g_minus_one_names_g(capsys):
    assert main(["goniometer", "epidermis", "436", "--samples", "1000", "--g", "-1"]) == 2
    assert "--g -1" in _err(capsys)


def test_scene_sizing_bounded_by_memory(db, monkeypatch):
    import phasedb.scene.build as build

    monkeypatch.setattr(build, "MAX_CALL_BYTES", 40_000_000)  # as if 2 GB were 40 MB: fast
    scene = Scene.from_toml("""
name = "big"
wavelengths = [500]
accuracy = { cdf_error = 1e-9 }
tables = { max_size = 16777216 }
[[materials]]
name = "epi"
tissue = "epidermis"
""", source="big.toml")
    with pytest.raises(ParameterError) as info:
        build_tables(scene, db)
    msg = str(info.value)
    assert "tables.max_size = 16777216 would need 18.5 GB of memory" in msg and "\n" not in msg
    # float32 nodes hold this exact profile table to 2.4e-8 at best: the search ends as soon
    # as its error stops falling, instead of trying every size the memory bound allows
    assert re.search(r"the error stays at rounding level \(2\.4\de-08 at T = 16\)", msg)


def test_export_size_written_as_a_power_of_ten(capsys):
    assert main(["export", "epidermis", "436", "--format", "csv", "--size", "1e3", "--json"]) == 0
    assert '"size": 1000' in capsys.readouterr().out
    for bad in ("2.5", "1_000", "-1", "x"):
        assert main(["export", "epidermis", "436", "--format", "csv", f"--size={bad}"]) == 2
        assert "--size must be a non-negative integer" in _err(capsys)
