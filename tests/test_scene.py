"""Scene files: every bad input is refused with a message naming its TOML key and the way out."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from phasedb.cli import main
from phasedb.foundation.errors import PhaseDBError, UnknownTissueError, WavelengthError
from phasedb.scene.scene import Scene, SceneError

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "skin_slab.toml"

GOOD = """
name = "test"
wavelengths = [436.0, 546.0]
[accuracy]
cdf_error = 1e-3
[[materials]]
name = "top"
tissue = "stratum_corneum"
"""


def scene(text):
    return Scene.from_toml(text, source="test.toml")


def refused(text, *fragments, cls=SceneError):
    with pytest.raises(cls) as info:
        scene(text)
    msg = str(info.value)
    for f in fragments:
        assert f in msg, f"{f!r} not in {msg!r}"
    assert "\n" not in msg
    return msg


def test_example_scene_parses():
    s = Scene.from_file(EXAMPLE)
    assert [m.name for m in s.materials] == ["stratum corneum", "epidermis"]
    assert [m.extrapolate for m in s.materials] == ["error", "clamp"]
    np.testing.assert_array_equal(s.wavelengths_nm, np.arange(256.0, 547.0, 10.0))
    assert s.accuracy.kind == "cdf_error" and s.accuracy.value == 1e-3
    assert (s.method, s.precision, s.between) == ("linear", "float32", "auto")
    assert s.text == EXAMPLE.read_text()


def test_defaults_and_sorting():
    s = scene(GOOD.replace("[436.0, 546.0]", "[546, 436.0, 500]"))
    assert s.wavelengths_nm.tolist() == [436.0, 500.0, 546.0]
    assert (s.precision, s.method, s.between, s.extrapolate) == ("float32", "linear", "auto", "error")
    assert s.to_dict()["materials"] == [{"name": "top", "tissue": "stratum_corneum", "extrapolate": "error"}]


def test_range_includes_stop_on_the_step_only():
    base = GOOD.replace("wavelengths = [436.0, 546.0]", "wavelengths = {{ start = 300, stop = {stop}, step = 50 }}")
    assert scene(base.format(stop=500)).wavelengths_nm.tolist() == [300, 350, 400, 450, 500]
    assert scene(base.format(stop=520)).wavelengths_nm.tolist() == [300, 350, 400, 450, 500]


# -- against the database --------------------------------------------------------------------
def test_unknown_tissue_lists_known(db):
    s = scene(GOOD.replace('"stratum_corneum"', '"dermis"'))
    with pytest.raises(UnknownTissueError) as info:
        s.check(db)
    msg = str(info.value)
    assert "materials[0].tissue" in msg and "'dermis'" in msg
    assert "known tissues are epidermis, stratum_corneum" in msg


def test_out_of_range_wavelength_names_range_and_policy(db):
    s = scene(GOOD.replace('"stratum_corneum"', '"epidermis"').replace("[436.0, 546.0]", "[256, 266, 436]"))
    with pytest.raises(WavelengthError) as info:
        s.check(db)
    msg = str(info.value)
    assert "materials[0]" in msg and "256, 266 nm" in msg
    assert "measured range 302-546 nm" in msg
    assert 'extrapolate = "clamp"' in msg


def test_policy_makes_out_of_range_explicit(db):
    text = GOOD.replace('"stratum_corneum"', '"epidermis"').replace("[436.0, 546.0]", "[256, 436]")
    scene(text + 'extrapolate = "clamp"\n').check(db)  # per material
    scene('extrapolate = "clamp"\n' + text).check(db)  # top level


def test_example_scene_checks(db):
    Scene.from_file(EXAMPLE).check(db)
    text = EXAMPLE.read_text().replace('extrapolate = "clamp"', "")
    with pytest.raises(WavelengthError, match="302-546 nm"):
        scene(text).check(db)


# -- parse errors, one per kind ----------------------------------------------------------------
def test_duplicate_material_names():
    refused(GOOD + '[[materials]]\nname = "top"\ntissue = "epidermis"\n',
            "materials[1].name = 'top' duplicates materials[0].name")


def test_duplicate_wavelengths():
    refused(GOOD.replace("[436.0, 546.0]", "[436, 546, 436.0]"),
            "wavelengths[2] = 436 nm duplicates wavelengths[0]")


def test_key_defined_twice_is_invalid_toml():
    refused(GOOD.replace("cdf_error = 1e-3", "cdf_error = 1e-3\ncdf_error = 2e-3"),
            "test.toml", "not valid TOML", "line")


@pytest.mark.parametrize(
    "old, new, fragments",
    [
        ('tissue = "stratum_corneum"', "tissue = 3", ["materials[0].tissue must be a string, got integer 3"]),
        ('name = "top"', "name = true", ["materials[0].name must be a string, got boolean"]),
        ("[436.0, 546.0]", '[436.0, "546"]', ["wavelengths[1] must be a number, got string '546'"]),
        ("[436.0, 546.0]", '"436"', ["wavelengths must be an array of numbers", "string"]),
        ("cdf_error = 1e-3", "cdf_error = true", ["accuracy.cdf_error must be a number, got boolean"]),
        ("cdf_error = 1e-3", 'cdf_error = "1e-3"', ["accuracy.cdf_error must be a number, got string"]),
        ('name = "test"', "name = 5", ["name must be a string, got integer 5"]),
    ],
)
def test_wrong_types_named_by_key(old, new, fragments):
    refused(GOOD.replace(old, new), *fragments)


def test_wrong_type_tables_and_materials():
    refused(GOOD + "[tables]\nprecision = 32\n", "tables.precision must be a string, got integer 32")
    refused(GOOD + "[tables]\nmax_size = 1.5\n", "tables.max_size must be an integer, got float")
    text = GOOD.replace('[[materials]]\nname = "top"\ntissue = "stratum_corneum"\n',
                        '[materials]\nname = "top"\ntissue = "stratum_corneum"\n')
    refused(text, "materials must be an array of tables", "[[materials]]")
    refused(GOOD.replace("[accuracy]\ncdf_error = 1e-3", "accuracy = 3"), "accuracy must be a table")


@pytest.mark.parametrize(
    "rng, fragments",
    [
        ("start = 300, stop = 500, step = 0", ["wavelengths.step = 0 nm must be positive"]),
        ("start = 300, stop = 500, step = -10", ["wavelengths.step = -10 nm must be positive"]),
        ("start = 500, stop = 300, step = 10", ["wavelengths.stop = 300 nm lies below wavelengths.start = 500 nm"]),
        ("start = 300, stop = 500, step = 1e-5", ["gives 20000001 wavelengths", "use a larger step"]),
        ("start = 300, stop = 500", ["wavelengths.step is missing"]),
        ('start = 300, stop = 500, step = "10"', ["wavelengths.step must be a number, got string"]),
        ("start = 300, stop = 500, step = 10, stride = 2", ["unknown key wavelengths.'stride'"]),
        ("start = -300, stop = 500, step = 10", ["wavelengths.start = -300 nm must be positive"]),
    ],
)
def test_bad_wavelength_range(rng, fragments):
    refused(GOOD.replace("[436.0, 546.0]", "{ " + rng + " }"), *fragments)


def test_bad_wavelength_list():
    refused(GOOD.replace("[436.0, 546.0]", "[]"), "wavelengths is an empty array")
    refused(GOOD.replace("[436.0, 546.0]", "[436, -5]"), "wavelengths[1] = -5 nm must be positive")
    refused(GOOD.replace("[436.0, 546.0]", "[436, nan]"), "wavelengths[1] must be finite")


@pytest.mark.parametrize(
    "acc, fragments",
    [
        ("cdf_error = 0", ["accuracy.cdf_error = 0 must lie in (0, 0.5]"]),
        ("cdf_error = 2.0", ["accuracy.cdf_error = 2.0 must lie in (0, 0.5]"]),
        ("bin_error_pct = -1", ["accuracy.bin_error_pct = -1 must lie in (0, 100]"]),
        ("cdf_error = 1e-3\nbin_error_pct = 1", ["exactly one of cdf_error", "cdf_error, bin_error_pct"]),
        ("", ["exactly one of cdf_error", "neither"]),
        ("rms = 1", ["unknown key accuracy.'rms'", "cdf_error, bin_error_pct"]),
    ],
)
def test_bad_target(acc, fragments):
    refused(GOOD.replace("cdf_error = 1e-3", acc), *fragments)


def test_bad_precision_lists_valid():
    refused(GOOD + '[tables]\nprecision = "float16"\n',
            "tables.precision = 'float16' is not valid", "'float32', 'float64'")


def test_bad_method_and_between():
    refused(GOOD + '[tables]\nmethod = "cubic"\n', "tables.method = 'cubic' is not valid", "'linear'")
    refused(GOOD + '[tables]\nbetween = "blend"\n', "tables.between = 'blend'", "'interpolate'")
    refused(GOOD + "[tables]\nmax_size = 1\n", "tables.max_size = 1 must lie in [2,")


def test_bad_policy_lists_valid():
    refused('extrapolate = "mirror"\n' + GOOD, "extrapolate = 'mirror' is not valid", "'error', 'clamp'")
    refused(GOOD + 'extrapolate = "mirror"\n', "materials[0].extrapolate = 'mirror' is not valid")
    refused(GOOD + "extrapolate = 1\n", "materials[0].extrapolate must be a string, got integer")


def test_unknown_and_missing_keys():
    refused(GOOD.replace("wavelengths =", "wavelength ="), "unknown key 'wavelength'", "valid keys")
    refused(GOOD + 'colour = "red"\n', "unknown key materials[0].'colour'")
    refused(GOOD.replace('tissue = "stratum_corneum"', ""), "materials[0].tissue is missing")
    refused("wavelengths = [436]\naccuracy = { cdf_error = 1e-3 }\n", "materials is missing")


def test_missing_file(tmp_path):
    with pytest.raises(SceneError, match="no scene file at"):
        Scene.from_file(tmp_path / "none.toml")


def test_errors_are_value_errors():
    assert issubclass(SceneError, ValueError) and issubclass(SceneError, PhaseDBError)


def test_cli_bad_scene_one_line_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(GOOD.replace('"stratum_corneum"', '"dermis"'))
    assert main(["tables", str(bad), "--out", str(tmp_path / "t.h5")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "known tissues are" in err
    assert not (tmp_path / "t.h5").exists()


@pytest.mark.parametrize("depth", [33, 3000, 5000])
@pytest.mark.parametrize("open_, close", [("[", "]"), ("{a = ", "}")])
def test_deep_nesting_refused_at_parse_time(depth, open_, close):
    from phasedb.scene.scene import MAX_NESTING, Scene, SceneError

    text = "x = " + open_ * depth + "1" + close * depth + "\n"
    with pytest.raises(SceneError) as info:
        Scene.from_toml(text, source="deep.toml")
    msg = str(info.value)
    assert f"nested {depth} deep" in msg and f"at most {MAX_NESTING}" in msg and "\n" not in msg


def test_brackets_inside_strings_and_comments_are_not_nesting():
    from phasedb.scene.scene import Scene, _nesting_depth

    text = 'name = "' + "[" * 100 + '"  # ' + "{" * 100 + "\nnote = '''" + "[" * 50 + "'''\n"
    assert _nesting_depth(text)[0] == 0
    s = Scene.from_toml(GOOD.replace('name = "test"', 'name = "' + "[" * 40 + '"  # ' + "{" * 40),
                        source="s.toml")
    assert s.name == "[" * 40


@pytest.mark.parametrize("bad", ["\\u0000", "a\\u0000b", "a\\tb", "x\\u007f"])
@pytest.mark.parametrize("key", ["name", "material"])
def test_control_characters_in_names_refused_at_parse_time(bad, key):
    from phasedb.scene.scene import Scene, SceneError

    text = GOOD.replace(f'name = "{"top" if key == "material" else "test"}"', f'name = "{bad}"')
    assert text != GOOD
    with pytest.raises(SceneError, match="control character"):
        Scene.from_toml(text, source="nul.toml")


def test_example_scene_comment_states_its_own_bin_error(db):
    """The example's comment on per-bin accuracy gives what its tables actually do."""
    import re

    from phasedb.scene.build import build_tables

    text = EXAMPLE.read_text()
    stated = float(re.search(r"worst bin of these tables is\s*#?\s*([0-9.]+) % off", text).group(1))
    ts = build_tables(Scene.from_file(EXAMPLE), db)
    assert round(float(ts.bin_error_pct.max()), 1) == stated
    kb = [int(x) for x in re.findall(r"from (\d+) kB to (\d+) kB", text)[0]]
    per_bin = Scene.from_toml(text.replace("cdf_error = 1e-3 ", "bin_error_pct = 1.0"), source="x")
    assert per_bin.accuracy.kind == "bin_error_pct"
    ts2 = build_tables(per_bin, db)
    assert float(ts2.bin_error_pct.max()) <= 1.0
    assert [round(ts.nbytes / 1000), round(ts2.nbytes / 1000)] == kb
