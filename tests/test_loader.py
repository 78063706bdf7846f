"""Loading measurement files: the shipped data read exactly, every bad input refused clearly."""

from __future__ import annotations

from decimal import Decimal

import numpy as np
import pytest

from phasedb.foundation.errors import DataFileError
from phasedb.measured.loader import load_csv, parse_csv

HEADER = "tissue,wavelength_nm,2.5,7.5,12.5"
GOOD = HEADER + "\nskin,500,10.0,60.0,100.0\n"


def test_shipped_file_has_the_published_measurements(shipped_profiles):
    assert sorted({t for t, _ in shipped_profiles}) == ["epidermis", "stratum_corneum"]
    assert sorted(w for t, w in shipped_profiles if t == "stratum_corneum") == [254, 302, 365, 436, 546]
    assert sorted(w for t, w in shipped_profiles if t == "epidermis") == [302, 365, 436, 546]
    p = shipped_profiles[("epidermis", 436.0)]
    # Exactly the written values divided by 100, correctly rounded (not float('2.6') / 100).
    written = "2.6,16.1,30.8,43.6,54.5,63.9,71.9,79.0,85.0,90.1,94.3,97.8,100.0".split(",")
    assert p.cumulative.tolist() == [float(Decimal(w) / 100) for w in written]
    assert p.cumulative[0] == 0.026 and p.cumulative[-1] == 1.0
    np.testing.assert_array_equal(p.theta_upper_deg, 2.5 + 5 * np.arange(13))
    assert p.provenance["resolution_pct"] == pytest.approx(0.1)
    assert "Bruls" in p.provenance["header"]


@pytest.mark.parametrize(
    "text, fragments",
    [
        ("", ["empty", "header"]),
        ("# only a comment\n", ["empty"]),
        (HEADER + "\n", ["no measurements"]),
        ("name,nm,2.5\nskin,500,100\n", ["line 1", "tissue,wavelength_nm"]),
        ("tissue,wavelength_nm,7.5,2.5\nskin,500,50,100\n", ["line 1", "column 4", "do not increase"]),
        ("tissue,wavelength_nm,2.5,200\nskin,500,50,100\n", ["column 4", "outside (0, 180]"]),
        (HEADER + "\nskin,500,10.0,60.0\n", ["line 2", "4 columns", "header has 5"]),
        (HEADER + "\nskin,500,10.0,60.0,100.0,3\n", ["line 2", "6 columns"]),
        (HEADER + "\nskin,500,10.0,nan,100.0\n", ["line 2", "column 7.5", "not a finite number"]),
        (HEADER + "\nskin,500,10.0,abc,100.0\n", ["column 7.5", "'abc'"]),
        (HEADER + "\nskin,500,10.0,inf,100.0\n", ["column 7.5", "finite"]),
        (HEADER + "\nskin,500,10.0,,100.0\n", ["column 7.5", "not a finite number"]),
        (HEADER + "\nskin,500,60.0,10.0,100.0\n", ["line 2", "column 7.5", "decreases"]),
        (HEADER + "\nskin,500,-1.0,10.0,100.0\n", ["column 2.5", "outside [0, 100]"]),
        (HEADER + "\nskin,500,10.0,60.0,100.2\n", ["column 12.5", "outside [0, 100]"]),
        (HEADER + "\nskin,500,10.0,60.0,99.9\n", ["column 12.5", "not 100", "renormalize"]),
        (HEADER + "\nskin,500,10,60,100\nskin,500.0,10,60,100\n", ["line 3", "duplicate", "line 2"]),
        (HEADER + "\nskin,-5,10,60,100\n", ["column wavelength_nm", "not positive"]),
        (HEADER + "\nskin,abc,10,60,100\n", ["column wavelength_nm", "'abc'"]),
        (HEADER + "\nbad/name,500,10,60,100\n", ["column tissue", "plain name"]),
    ],
)
def test_bad_input_is_refused_with_file_line_and_column(text, fragments):
    with pytest.raises(DataFileError) as info:
        parse_csv(text, name="m.csv")
    msg = str(info.value)
    assert msg.startswith("m.csv")
    for frag in fragments:
        assert frag in msg, (frag, msg)
    assert isinstance(info.value, ValueError)


def test_normalisation_within_resolution_is_accepted_and_exact():
    (p,) = parse_csv(HEADER + "\nskin,500,10.0,60.0,99.96\n")
    assert p.cumulative[-1] == 1.0
    assert p.cumulative[0] == pytest.approx(10.0 / 99.96, rel=1e-15)


def test_renormalize_only_when_asked():
    text = HEADER + "\nskin,500,10.0,60.0,80.0\n"
    with pytest.raises(DataFileError):
        parse_csv(text)
    (p,) = parse_csv(text, renormalize=True)
    np.testing.assert_allclose(p.cumulative, [0.125, 0.75, 1.0], rtol=0, atol=1e-16)
    assert p.cumulative[-1] == 1.0


def test_comments_blank_lines_and_bom_are_fine(tmp_path):
    f = tmp_path / "m.csv"
    f.write_bytes(("\ufeff# Me (2026). A measurement.\n\n" + GOOD + "\n").encode("utf-8"))
    (p,) = load_csv(f)
    assert p.provenance["header"] == "Me (2026). A measurement."
    assert p.provenance["file"] == "m.csv"
    assert len(p.provenance["sha256"]) == 64


def test_missing_and_binary_files(tmp_path):
    with pytest.raises(DataFileError, match="no measurement file at .*nope.csv; check the path"):
        load_csv(tmp_path / "nope.csv")
    f = tmp_path / "bin.csv"
    f.write_bytes(b"\xff\xfe\x00\x81garbage")
    with pytest.raises(DataFileError, match="not UTF-8"):
        load_csv(f)


@pytest.mark.parametrize("cell", ["2_54", "4_0.2", "inf", "-inf", "nan", "1e400", "0x10", "٣", "1,5", "+"])
def test_only_plain_decimal_numbers(cell):
    from phasedb.measured.loader import parse_csv

    for text in (f"tissue,wavelength_nm,2.5,7.5\nskin,{cell},60,100\n",
                 f"tissue,wavelength_nm,2.5,7.5\nskin,500,{cell},100\n"):
        with pytest.raises(DataFileError, match="not a finite number|columns"):
            parse_csv(text)


@pytest.mark.parametrize("cell, value", [("500", 500.0), ("5e2", 500.0), ("+500.", 500.0), (".5e3", 500.0)])
def test_plain_decimals_and_exponents_read(cell, value):
    from phasedb.measured.loader import parse_csv

    assert parse_csv(f"tissue,wavelength_nm,2.5,7.5\nskin,{cell},60,100\n")[0].wavelength_nm == value


@pytest.mark.parametrize("newline", ["\n", "\r\n", "\r"])
def test_every_line_ending_reads_the_same(newline):
    from phasedb.measured.loader import parse_csv

    text = newline.join(["# note", "tissue,wavelength_nm,2.5,7.5", "skin,500,60,100", "skin,600,50,100", ""])
    profiles = parse_csv(text)
    assert [p.wavelength_nm for p in profiles] == [500.0, 600.0]
    assert profiles[0].provenance["header"] == "note"


@pytest.mark.parametrize("wl", ["1e308", "1e9", "1e-300", "5", "2e6"])
def test_wavelengths_outside_the_physical_range_refused(wl):
    from phasedb.measured.loader import WAVELENGTH_RANGE_NM, parse_csv

    with pytest.raises(DataFileError, match=f"physical range {WAVELENGTH_RANGE_NM[0]:g}"):
        parse_csv(f"tissue,wavelength_nm,2.5,7.5\nskin,{wl},60,100\n")


def test_bench_build_section_runs():
    from phasedb import bench

    text, res = bench.run(["build"], quick=True)
    rows = res["build"]["profiles"]
    assert sorted(rows) == [50, 100, 200]
    assert all(r["seconds"] > 0 and r["peak_bytes"] > 0 and r["file_bytes"] > 0 for r in rows.values())
    assert "us/profile" in text and "peak MB" in text


def test_synthetic_spectrum_is_a_valid_measurement_file(tmp_path):
    from phasedb.measured.loader import load_csv
    from phasedb.bench import synthetic_csv

    synthetic_csv(tmp_path / "s.csv", 40)
    profiles = load_csv(tmp_path / "s.csv")
    assert len(profiles) == 40 and profiles[0].provenance["resolution_pct"] == 1e-3


from hypothesis import given, settings, strategies as st  # noqa: E402


@settings(max_examples=300, deadline=None)
@given(st.decimals(allow_nan=False, allow_infinity=False, places=None).map(str))
def test_parse_decimal_reads_every_plain_decimal_as_float_does(text):
    from phasedb.measured.loader import parse_decimal

    assert parse_decimal(text) == float(text)


@settings(max_examples=300, deadline=None)
@given(st.text(alphabet="0123456789_.eE+- xinfa", min_size=1, max_size=8))
def test_parse_decimal_never_accepts_what_is_not_a_plain_decimal(text):
    import re

    from phasedb.measured.loader import parse_decimal

    plain = re.fullmatch(r"[+-]?(\d+(\.\d*)?|\.\d+)([eE][+-]?\d+)?", text) is not None
    value = parse_decimal(text)
    assert (value is not None) == plain
    if value is not None:
        assert value == float(text)
