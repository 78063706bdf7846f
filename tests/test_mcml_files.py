"""MCML's files: the .mci reader (MCML 1.2.2's ReadParm, one-line errors), the .mco writer
(MCML's WriteResult, read back by an independent parser and by read_mco), and
``phasedb transport FILE.mci``."""

from __future__ import annotations

import os
import json
import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from phasedb.cli import main
from phasedb.foundation.errors import DataFileError
from phasedb.transport import run
from phasedb.transport.mci import parse_mci, read_mci
from phasedb.transport.mco import mco_text, parse_mco, read_mco, write_mco

# MCML 1.2.2's template.mci (two runs), in its layout: comments, blank lines, tabs, E notation.
TEMPLATE = """\
####
# Template of input files for Monte Carlo simulation (mcml).
# Anything in a line after "#" is ignored as comments.
# Space lines are also ignored.
# Lengths are in cm, mua and mus are in 1/cm.
####

1.0\t\t\t\t\t\t# file version
2\t\t\t\t\t\t# number of runs

### Specify data for run 1
temp1.mco\tA\t\t\t\t# output filename, ASCII/Binary
10\t\t\t\t\t\t# No. of photons
20E-4\t20E-4\t\t\t\t\t# dz, dr
10\t20\t30\t\t\t\t# No. of dz, dr & da.

2\t\t\t\t\t\t# No. of layers
# n\tmua\tmus\tg\td\t\t# One line for each layer
1.0\t\t\t\t\t\t# n for medium above.
1.3\t20\t200\t0.70\t0.01\t\t# layer 1
1.4\t10\t200\t0.90\t1.0E+8\t\t# layer 2
1.0\t\t\t\t\t\t# n for medium below.

### Specify data for run 2
temp2.mco\tA\t\t\t\t# output filename, ASCII/Binary
20\t\t\t\t\t\t# No. of photons
20E-4\t20E-4\t\t\t\t\t# dz, dr
80\t80\t30\t\t\t\t# No. of dz, dr & da.

1\t\t\t\t\t\t# No. of layers
# n\tmua\tmus\tg\td\t\t# One line for each layer
1.0\t\t\t\t\t\t# n for medium above.
1.4\t10\t200\t0.70\t1.0E+8\t\t# layer 1
1.0\t\t\t\t\t\t# n for medium below.
"""

SMALL = """\
1.0
1
small.mco A
400
0.01 0.02
5 4 3
2
1.0
1.37 1 100 0.9 0.05
1.4 0.5 20 0.0 0.1
1.33
"""


def test_reads_mcml_template_as_mcml_does():
    runs = parse_mci(TEMPLATE, "template.mci")
    assert [r.out_name for r in runs] == ["temp1.mco", "temp2.mco"]
    a, b = runs
    assert (a.photons, a.dz_cm, a.dr_cm, a.nz, a.nr, a.na) == (10, 20e-4, 20e-4, 10, 20, 30)
    assert [(x.n, x.mua, x.mus, x.g, x.d) for x in a.layers] == [
        (1.3, 20.0, 200.0, 0.7, 0.01), (1.4, 10.0, 200.0, 0.9, 1e8)]
    assert (a.n_above, a.n_below, b.photons, b.nz, len(b.layers)) == (1.0, 1.0, 20, 80, 1)
    s = a.to_sample()  # mm and 1/mm
    assert s.layers[0].thickness_mm == pytest.approx(0.1)
    assert s.layers[0].mu_s_per_mm == pytest.approx(20.0) and s.layers[1].phase == "hg:0.9"
    assert s.grid.dz_mm == pytest.approx(0.02) and s.grid.na == 30 and s.photons == 10


def test_lines_after_the_last_run_are_not_read():
    """MCML reads the number of runs it was told; a user who lowers it keeps the rest."""
    one = TEMPLATE.replace("2\t\t\t\t\t\t# number of runs", "1")
    assert [r.out_name for r in parse_mci(one)] == ["temp1.mco"]


def test_crlf_form_feeds_and_comment_only_lines():
    text = SMALL.replace("\n", "\r\n").replace("400", "400 # photons\f")
    assert parse_mci(text)[0].photons == 400


def _mutate(old, new, text=SMALL):
    assert old in text
    return text.replace(old, new, 1)


#: (malformed .mci text, what its one-line message must say); every message names the file.
MALFORMED = [
    ("", "the file ends where the file version"),
    ("# only comments\n\n", "the file ends where the file version"),
    (_mutate("1.0\n1\n", "2.0\n1\n"), "line 1: file version '2.0'"),
    (_mutate("1.0\n1\n", "1.0\ntwo\n"), "line 2: number of runs = 'two' is not an integer"),
    (_mutate("1.0\n1\n", "1.0\n0\n"), "line 2: number of runs = 0 must lie in [1, 32767]"),
    (_mutate("1.0\n1\n", "1.0\n2\n"), "run 2: the file ends where the output file name"),
    (_mutate("small.mco A", "small.mco"), "line 3: run 1: the output file name 'small.mco' is not followed by its format"),
    (_mutate("small.mco A", "small.mco B"), "line 3: run 1: format B"),
    (_mutate("small.mco A", "small.mco X"), "line 3: run 1: format 'X'"),
    (_mutate("small.mco A", "/tmp/small.mco A"), "must be a relative path"),
    (_mutate("\n400\n", "\n1e6\n"), "line 4: run 1: photons = '1e6' is not an integer (MCML's %ld reads 1)"),
    (_mutate("\n400\n", "\n0\n"), "line 4: run 1: photons = 0 must lie in"),
    (_mutate("0.01 0.02", "-0.01 0.02"), "line 5: run 1: dz = -0.01 must be > 0"),
    (_mutate("0.01 0.02", "0.01"), "line 5: run 1: dr is missing"),
    (_mutate("5 4 3", "5.5 4 3"), "line 6: run 1: nz = '5.5' is not an integer (MCML's %hd reads 5)"),
    (_mutate("5 4 3", "5 4 0"), "line 6: run 1: na = 0 must lie in [1, 32767]"),
    (_mutate("5 4 3", "5 40000 3"), "line 6: run 1: nr = 40000 must lie in [1, 32767]"),
    (_mutate("\n2\n1.0\n", "\n0\n1.0\n"), "line 7: run 1: number of layers = 0"),
    (_mutate("\n2\n1.0\n", "\n2\nair\n"), "line 8: run 1: n of the medium above = 'air' is not a number"),
    (_mutate("1.37 1 100 0.9 0.05", "1.37 1 100 0.9"), "line 9: run 1: layer 1 d is missing"),
    (_mutate("1.37 1 100 0.9 0.05", "1.37 1 100 1.5 0.05"), "line 9: run 1: layer 1 g = 1.5 must lie in [-1, 1]"),
    (_mutate("1.37 1 100 0.9 0.05", "1.37 -1 100 0.9 0.05"), "line 9: run 1: layer 1 mua = -1 must be >= 0"),
    (_mutate("1.37 1 100 0.9 0.05", "1.37 1 nan 0.9 0.05"), "line 9: run 1: layer 1 mus = 'nan' is not finite"),
    (_mutate("1.37 1 100 0.9 0.05", "1.37 1 100 0.9 0.05 7"), "line 9: run 1: 6 values where MCML reads 5"),
    (_mutate("1.37 1 100 0.9 0.05", "1.37 1 100 0.9 0"), "line 9: run 1: layer 1 d = 0 must be > 0"),
    (_mutate("1.37 1 100 0.9 0.05", "1.37 1 100 measured:epidermis 0.05"), "line 9: run 1: layer 1 g = 'measured:epidermis': write measured:TISSUE:WAVELENGTH_NM"),
    (_mutate("1.37 1 100 0.9 0.05", "1.37 1 100 measured:epidermis:blue 0.05"), "the wavelength 'blue' is not a positive number"),
    (_mutate("1.37 1 100 0.9 0.05", "1.37 1 100 hg:2 0.05"), "line 9: run 1: layer 1 g = 'hg:2'"),
    (_mutate("1.4 0.5 20 0.0 0.1\n1.33\n", "1.4 0.5 20 0.0 0.1\n"), "run 1: the file ends where n of the medium below"),
    (_mutate("1.0\n1\n", "1.0\n2\n") + SMALL[SMALL.index("small.mco"):],
     "line 12: run 2: output file name 'small.mco' is already run 1's"),
]


@pytest.mark.parametrize("text, message", MALFORMED)
def test_malformed_mci_is_one_line_and_exit_2(tmp_path, capsys, text, message):
    path = tmp_path / "bad.mci"
    path.write_text(text)
    code = main(["transport", str(path), "--no-progress"])
    out, err = capsys.readouterr()
    assert code == 2 and out == ""
    assert err.count("\n") == 1 and str(path) in err, err
    assert message in err, err


def test_non_ascii_mci_is_refused(tmp_path, capsys):
    path = tmp_path / "accent.mci"
    path.write_bytes(SMALL.replace("# photons", "").encode().replace(b"small", "sm\u00e4ll".encode()))
    assert main(["transport", str(path)]) == 2
    err = capsys.readouterr().err
    assert "line 3: byte 0xc3 is not ASCII" in err and err.count("\n") == 1


def test_unknown_tissue_names_the_run_and_line_before_anything_runs(tmp_path, capsys):
    text = _mutate("1.4 0.5 20 0.0 0.1", "1.4 0.5 20 measured:liver:436 0.1")
    path = tmp_path / "liver.mci"
    path.write_text(text)
    assert main(["transport", str(path), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "line 10: run 1: layer 2 g = measured:liver:436" in err and "liver" in err
    assert not (tmp_path / "small.mco").exists()


# -- the .mco ---------------------------------------------------------------------------------
def independent_mco(text: str) -> dict:
    """A reader of MCML 1.2.2's .mco written from its format alone (not phasedb's reader):
    every block keyword starts a line; the numbers after it up to the next keyword are its
    values."""
    keys = ("InParm", "RAT", "A_l", "A_z", "Rd_r", "Rd_a", "Tt_r", "Tt_a", "A_rz", "Rd_ra", "Tt_ra")
    blocks, current = {}, None
    for line in text.splitlines():
        data = line.split("#")[0].split()
        if data and data[0] in keys:
            current = data[0]
            blocks[current] = []
            data = data[1:]
        if current:
            blocks[current].extend(data)
    nums = {k: [float(x) for x in v] for k, v in blocks.items() if k != "InParm"}
    return {"inparm": blocks["InParm"], **nums}


@pytest.fixture(scope="module")
def small_run():
    r = parse_mci(SMALL)[0]
    return r, run(r.to_sample(), seed=3, threads=1)


def test_mco_is_mcml_s_format_line_for_line(small_run, tmp_path):
    r, res = small_run
    path = write_mco(res, tmp_path / "small.mco", r.out_name)
    lines = path.read_text().splitlines()
    assert lines[0] == "A1 \t# Version number of the file format."
    assert re.fullmatch(r"# User time: +\d+ sec = +\d+\.\d\d hr\.   Simulation time of this run\.", lines[9])
    start = lines.index("InParm \t\t\t# Input parameters. cm is used.")
    assert lines[start + 1:start + 5] == [
        "small.mco \tA\t\t# output file name, ASCII.", "400 \t\t\t# No. of photons",
        "0.01\t0.02\t\t# dz, dr [cm]", "5\t4\t3\t# No. of dz, dr, da."]
    assert lines[start + 6:start + 12] == [
        "2\t\t\t\t\t# Number of layers", "#n\tmua\tmus\tg\td\t# One line for each layer",
        "1\t\t\t\t\t# n for medium above", "1.37\t1\t100\t0.9\t0.05\t# layer 1",
        "1.4\t0.5\t20\t0\t0.1\t# layer 2", "1.33\t\t\t\t\t# n for medium below"]
    rat = lines.index("RAT #Reflectance, absorption, transmission. ")
    assert re.fullmatch(r"[0-9.E+-]{1,14} +\t#Specular reflectance \[-\]", lines[rat + 1])
    arz = lines.index("A_rz")
    assert lines[arz - 5] == "# A[r][z]. [1/cm3]"
    assert all(len(x.split()) == 5 for x in lines[arz + 1:arz + 4])  # five a line, "%12.4E "
    assert re.fullmatch(r"( [ -]\d\.\d{4}E[+-]\d\d ){5}", lines[arz + 1])


def test_an_independent_parser_reads_what_phasedb_writes(small_run, tmp_path):
    r, res = small_run
    text = write_mco(res, tmp_path / "small.mco", r.out_name).read_text()
    ind = independent_mco(text)
    m = res.mcml("cm")
    assert ind["inparm"][:2] == ["small.mco", "A"]
    assert ind["RAT"] == pytest.approx([m[k][0][0] for k in ("Rsp", "Rd", "A", "Tt")], rel=1e-5)
    for key in ("A_l", "A_z", "Rd_r", "Rd_a", "Tt_r", "Tt_a", "A_rz", "Rd_ra", "Tt_ra"):
        want = m[key][0][0].ravel()
        assert len(ind[key]) == want.size, key
        rel = 5e-4 if key == "A_l" else 5e-5  # %12.4G and %12.4E
        assert np.asarray(ind[key]) == pytest.approx(want, rel=rel, abs=1e-300), key
    mine = read_mco(tmp_path / "small.mco")
    assert mine.sealed and mine.photons == 400 and mine.nz == 5 and mine.arrays["A_rz"].shape == (4, 5)
    assert mine.rat["Rd"] == ind["RAT"][1]
    for key in ("A_z", "Tt_ra"):
        assert np.array_equal(mine.arrays[key].ravel(), ind[key])
    assert mine.layers[1] == dict(n=1.4, mua=0.5, mus=20.0, g=0.0, d=0.1)


def test_a_changed_phasedb_mco_is_refused(small_run, tmp_path):
    r, res = small_run
    path = write_mco(res, tmp_path / "small.mco", r.out_name)
    text = path.read_text()
    i = text.index("A_z #")
    path.write_text(text[:i] + text[i:].replace("E-", "E+", 1))
    with pytest.raises(DataFileError, match="do not match its seal"):
        read_mco(path)


# An .mco in MCML 1.2.2's own layout (with the exponent style of MCML builds whose C library
# prints three digits), as MCML writes it: no phasedb seal.
MCML_STYLE = """\
A1 \t# Version number of the file format.

####
# Data categories include: 
# InParm, RAT, 
# A_l, A_z, Rd_r, Rd_a, Tt_r, Tt_a, 
# A_rz, Rd_ra, Tt_ra 
####

# User time:        9 sec =     0.00 hr.   Simulation time of this run.

InParm \t\t\t# Input parameters. cm is used.
mine.mco \tA\t\t# output file name, ASCII.
1000 \t\t\t# No. of photons
0.1\t0.1\t\t# dz, dr [cm]
2\t2\t2\t# No. of dz, dr, da.

1\t\t\t\t\t# Number of layers
#n\tmua\tmus\tg\td\t# One line for each layer
1\t\t\t\t\t# n for medium above
1.4\t1\t10\t0.9\t0.2\t# layer 1
1\t\t\t\t\t# n for medium below

RAT #Reflectance, absorption, transmission. 
0.0277778      \t#Specular reflectance [-]
0.1            \t#Diffuse reflectance [-]
0.5            \t#Absorbed fraction [-]
0.372222       \t#Transmittance [-]

A_l #Absorption as a function of layer. [-]
         0.5

A_z #A[0], [1],..A[nz-1]. [1/cm]
 3.0000E+000
 2.0000E+000

Rd_r #Rd[0], [1],..Rd[nr-1]. [1/cm2]
 1.0000E+000
 2.0000E-001

Rd_a #Rd[0], [1],..Rd[na-1]. [sr-1]
 1.0000E-002
 2.0000E-002

Tt_r #Tt[0], [1],..Tt[nr-1]. [1/cm2]
 3.0000E+000
 4.0000E-001

Tt_a #Tt[0], [1],..Tt[na-1]. [sr-1]
 5.0000E-001
 6.0000E-002

# A[r][z]. [1/cm3]
# A[0][0], [0][1],..[0][nz-1]
# A[1][0], [1][1],..[1][nz-1]
# ...
# A[nr-1][0], [nr-1][1],..[nr-1][nz-1]
A_rz
 1.0000E+001  2.0000E+001  3.0000E+001  4.0000E+001 
# Rd[r][angle]. [1/(cm2sr)].
# Rd[0][0], [0][1],..[0][na-1]
# Rd[1][0], [1][1],..[1][na-1]
# ...
# Rd[nr-1][0], [nr-1][1],..[nr-1][na-1]
Rd_ra
 1.0000E+000  2.0000E+000  3.0000E+000  4.0000E+000 
# Tt[r][angle]. [1/(cm2sr)].
# Tt[0][0], [0][1],..[0][na-1]
# Tt[1][0], [1][1],..[1][na-1]
# ...
# Tt[nr-1][0], [nr-1][1],..[nr-1][na-1]
Tt_ra
 5.0000E+000  6.0000E+000  7.0000E+000  8.0000E+000 
"""


def test_read_mco_reads_mcml_s_own_layout():
    m = parse_mco(MCML_STYLE, "mine.mco")
    assert not m.sealed and m.version == "A1" and m.out_name == "mine.mco"
    assert m.rat == {"Rsp": 0.0277778, "Rd": 0.1, "A": 0.5, "Tt": 0.372222}
    assert m["A_rz"].tolist() == [[10.0, 20.0], [30.0, 40.0]]  # [ir][iz], iz fastest
    assert m["Tt_ra"][1, 0] == 7.0 and m["A_z"].tolist() == [3.0, 2.0]
    assert m.layers == [dict(n=1.4, mua=1.0, mus=10.0, g=0.9, d=0.2)]
    assert m.r_cm() == pytest.approx([0.1 * (0.5 + 1 / 6), 0.1 * (1.5 + 1 / 18)])
    assert m.a_rad() == pytest.approx([0.25 * 3.1415926 / 2, 0.75 * 3.1415926 / 2])


@pytest.mark.parametrize("old, new, message", [
    ("A1 \t#", "A2 \t#", "version 'A2'"),
    ("Rd_r #Rd[0]", "Rd_x #Rd[0]", "'Rd_x' where the block Rd_r should start"),
    (" 2.0000E+000\n\nRd_r", " 2.0000E+0x0\n\nRd_r", "A_z[1] = '2.0000E+0x0' is not a number"),
    ("Tt_ra\n 5.0000E+000  6.0000E+000  7.0000E+000  8.0000E+000 \n", "Tt_ra\n 5.0000E+000 \n",
     "it ends where Tt_ra[1] should follow"),
    ("0.5            \t#Abs", "nan            \t#Abs", "A = 'nan' is not finite"),
    ("8.0000E+000 \n", "8.0000E+000 9\n", "'9' after the last block"),
])
def test_read_mco_refuses_damaged_files(old, new, message):
    assert old in MCML_STYLE
    with pytest.raises(DataFileError, match=re.escape(message)):
        parse_mco(MCML_STYLE.replace(old, new, 1), "mine.mco")


# -- the command ------------------------------------------------------------------------------
def test_transport_mci_writes_every_run_next_to_the_input(tmp_path, capsys):
    path = tmp_path / "template.mci"
    path.write_text(TEMPLATE)
    code = main(["transport", str(path), "--json", "--no-progress", "--threads", "1"])
    out, err = capsys.readouterr()
    assert code == 0, err
    d = json.loads(out)
    assert [r["run"] for r in d["runs"]] == [1, 2] and [r["photons"] for r in d["runs"]] == [10, 20]
    for name, nz in (("temp1.mco", 10), ("temp2.mco", 80)):
        m = read_mco(tmp_path / name)
        assert m.sealed and m.nz == nz and m.na == 30
    run1 = d["runs"][0]
    m = read_mco(tmp_path / "temp1.mco")
    assert m.rat["Rd"] == pytest.approx(run1["diffuse_reflectance"], rel=1e-5)
    assert len(run1["A_z"]) == 10 and len(run1["Rd_ra"]) == 20  # JSON: the same arrays in mm


def test_transport_mci_out_dir(tmp_path, capsys):
    (tmp_path / "in").mkdir()
    (tmp_path / "res").mkdir()
    path = tmp_path / "in" / "small.mci"
    path.write_text(SMALL.replace("\n400\n", "\n100\n"))
    assert main(["transport", str(path), "--out", str(tmp_path / "res"), "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert (tmp_path / "res" / "small.mco").is_file() and not (tmp_path / "in" / "small.mco").exists()
    assert "wrote" in out and "Rd " in out
    assert main(["transport", str(path), "--out", str(tmp_path / "new" / "dir"), "--no-progress"]) == 0
    assert (tmp_path / "new" / "dir" / "small.mco").is_file()  # --out DIR is made
    capsys.readouterr()
    (tmp_path / "file").write_text("")
    assert main(["transport", str(path), "--out", str(tmp_path / "file")]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and err.count("\n") == 1


def test_read_mci_reads_a_file(tmp_path):
    p = tmp_path / "s.mci"
    p.write_text(SMALL)
    assert read_mci(p)[0].source == str(p)


# -- measured phases in MCML's format ---------------------------------------------------------
def test_measured_phases_run_and_the_mco_names_them(tmp_path, capsys):
    text = _mutate("1.37 1 100 0.9 0.05", "1.37 1 100 measured:epidermis:436 0.05")
    text = _mutate("1.4 0.5 20 0.0 0.1", "1.4 0.5 20 hg-fit:stratum_corneum:546 0.1", text)
    path = tmp_path / "skin.mci"
    path.write_text(text)
    code = main(["transport", str(path), "--json", "--no-progress", "--threads", "1"])
    out, err = capsys.readouterr()
    assert code == 0, err
    layers = json.loads(out)["runs"][0]["layers"]
    assert layers[0]["source"] == "measured" and layers[0]["tissue"] == "epidermis"
    g_fit = layers[1]["g"]
    assert 0.5 < g_fit < 1
    mco = (tmp_path / "small.mco").read_text()
    assert "# phasedb: layer 1 scatters with the phasedb phase measured:epidermis:436 " \
           "(measured profile)" in mco
    assert f"phase hg-fit:stratum_corneum:546 (HG, RMS-fitted g = {g_fit:.6g})" in mco
    assert "1.37\t1\t100\tmeasured:epidermis:436\t0.05\t# layer 1; phasedb phase" in mco
    m = read_mco(tmp_path / "small.mco")
    assert m.sealed and m.layers[0]["g"] == "measured:epidermis:436"
    assert m.layers[1]["g"] == "hg-fit:stratum_corneum:546" and m.layers[1]["d"] == 0.1
    assert independent_mco(mco)["RAT"][1] == m.rat["Rd"]


def test_an_interpolated_profile_carries_its_error_into_the_mco(tmp_path, capsys):
    text = _mutate("1.37 1 100 0.9 0.05", "1.37 1 100 measured:epidermis:500 0.05")
    path = tmp_path / "interp.mci"
    path.write_text(text)
    assert main(["transport", str(path), "--no-progress", "--photons", "200"]) == 0
    mco = (tmp_path / "small.mco").read_text()
    assert re.search(r"measured:epidermis:500 \(interpolated profile, estimated error [0-9.]+ "
                     r"pct points\)", mco)


def test_other_phase_strings_in_place_of_g():
    text = _mutate("1.37 1 100 0.9 0.05", "1.37 1 100 two-term-hg:0.9,-0.3,0.95 0.05")
    text = _mutate("1.4 0.5 20 0.0 0.1", "1.4 0.5 20 isotropic 0.1", text)
    s = parse_mci(text)[0].to_sample()
    assert s.layers[0].phase == "two-term-hg:0.9,-0.3,0.95" and s.layers[1].phase == "isotropic"
    res = run(s, photons=300, seed=1, threads=1)
    m = parse_mco(mco_text(res, "x.mco"))
    assert [x["g"] for x in m.layers] == ["two-term-hg:0.9,-0.3,0.95", "isotropic"]


def test_negative_g_is_read_as_hg():
    """MCML refuses g < 0; phasedb reads it as the HG it names."""
    s = parse_mci(_mutate("1.37 1 100 0.9 0.05", "1.37 1 100 -0.5 0.05"))[0].to_sample()
    assert s.layers[0].phase == "hg:-0.5"


# -- any valid file reads back as written ------------------------------------------------------
_pos = st.floats(1e-6, 1e6, allow_nan=False)
_nonneg = st.one_of(st.just(0.0), _pos)
_size = st.integers(1, 32767)
_layer = st.tuples(st.floats(0.1, 4.0), _nonneg, _nonneg, st.floats(-1.0, 1.0), _pos)
_run = st.tuples(st.integers(1, 10**12), _pos, _pos, _size, _size, _size, _pos, _pos,
                 st.lists(_layer, min_size=1, max_size=4))


@settings(max_examples=60, deadline=None)
@given(runs=st.lists(_run, min_size=1, max_size=3), sep=st.sampled_from([" ", "\t", "  \t "]),
       comment=st.booleans())
def test_any_valid_mci_reads_back_as_written(runs, sep, comment):
    def line(*values):
        text = sep.join(repr(v) if isinstance(v, float) else str(v) for v in values)
        return text + (f"{sep}# a comment" if comment else "")

    out = ["# header", "", line("1.0"), line(len(runs))]
    for k, (photons, dz, dr, nz, nr, na, n0, n1, layers) in enumerate(runs):
        out += ["", f"### run {k}", line(f"out{k}.mco", "A"), line(photons), line(dz, dr),
                line(nz, nr, na), line(len(layers)), line(n0)]
        out += [line(*lay) for lay in layers] + [line(n1)]
    got = parse_mci("\n".join(out) + "\n")
    assert len(got) == len(runs)
    for r, (photons, dz, dr, nz, nr, na, n0, n1, layers) in zip(got, runs):
        assert (r.photons, r.dz_cm, r.dr_cm, r.nz, r.nr, r.na, r.n_above, r.n_below) == \
            (photons, dz, dr, nz, nr, na, n0, n1)
        assert [(x.n, x.mua, x.mus, x.g, x.d) for x in r.layers] == [tuple(x) for x in layers]



@pytest.mark.parametrize("reader", [read_mci, read_mco])
def test_fifo_and_device_refused_at_once(tmp_path, reader):
    fifo = tmp_path / "x.mci"
    os.mkfifo(fifo)
    for p in (fifo, "/dev/zero", tmp_path):
        with pytest.raises(DataFileError, match="not a regular file"):
            reader(p)
