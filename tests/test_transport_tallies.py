"""The tally registry and MCML's grid tallies: layout, definitions, normalisations, errors.

Each MCML array is checked against a closed form or against another tally of the same run
(the totals, phasedb's own angle and radial tallies); Monte Carlo checks use fixed seeds and
tolerances in units of the run's standard errors.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from phasedb.foundation.errors import ParameterError
from phasedb.foundation.jsonable import to_jsonable
from phasedb.transport import Layer, Sample, load_result, run
from phasedb.transport.mcml import grid_layers, mcml_arrays
from phasedb.transport.tallies import MCML_PI, TALLIES, Grid, tally_layout

SAMPLE_GRID = Grid(dz_mm=0.1, nz=40, dr_mm=0.1, nr=50, na=1)


def three_layers(grid=SAMPLE_GRID, **kw):
    """MCML 1.2.2's sample.mci stack in mm and 1/mm."""
    return Sample([Layer(1.0, 1.37, 0.1, 10.0, "hg:0.9"), Layer(1.0, 1.37, 0.1, 1.0, "hg:0"),
                   Layer(2.0, 1.37, 0.2, 1.0, "hg:0.7")], grid=grid, **kw)


# -- the registry -----------------------------------------------------------------------------
def test_layout_is_contiguous_and_each_tally_has_its_shape():
    lay = tally_layout(3, 7, 5, Grid(0.1, 4, 0.2, 6, 2))
    stops = [0]
    for t in TALLIES:
        sl = lay.slice(t.name)
        assert sl.start == stops[-1]
        assert sl.stop - sl.start == math.prod(lay.shape(t.name))
        stops.append(sl.stop)
    assert lay.size == stops[-1] and lay["a_rz"] == lay.slice("a_rz")
    assert lay.shape("a_rz") == (6, 4) and lay.shape("rd_ra") == (6, 2)
    assert lay.shape("specular") == (1,) and lay.shape("absorbed_by_layer") == (3,)


def test_without_a_grid_the_row_is_the_layout_1_row():
    """Grid tallies take no room without a grid: files of layout 1 keep their row."""
    lay = tally_layout(2, 30, 10)
    assert lay.size == 8 + 2 + 2 * 30 + 2 * 10
    assert "a_rz" not in lay.names() and "r_angle" in lay.names()


def test_an_unknown_tally_name_lists_the_valid_ones():
    with pytest.raises(ParameterError, match="no tally named 'A_zz'.*a_rz"):
        tally_layout(1, 1, 0).slice("A_zz")


@pytest.mark.parametrize("kw, match", [
    (dict(dz_mm=0.0), "dz_mm"), (dict(dr_mm=float("nan")), "dr_mm"), (dict(nz=0), "nz"),
    (dict(nr=32768), "nr"), (dict(na=1.5), "na"), (dict(nz=True), "nz"),
])
def test_grid_refuses_bad_sizes(kw, match):
    args = dict(dz_mm=0.1, nz=4, dr_mm=0.1, nr=4, na=1) | kw
    with pytest.raises(ParameterError, match=match):
        Grid(**args)


def test_grid_coordinates():
    g = Grid(0.1, 3, 0.2, 3, 2)
    assert g.da_rad == 0.5 * 3.1415926 / 2  # MCML's PI
    assert g.z_mm() == pytest.approx([0.05, 0.15, 0.25])
    # the area-weighted mean radius of each ring (first ring: 2/3 of dr)
    edges = np.arange(4) * 0.2
    mean_r = (2 / 3) * np.diff(edges**3) / np.diff(edges**2)
    assert g.r_mm() == pytest.approx(mean_r, rel=1e-14)
    assert g.alpha_rad() == pytest.approx([0.25 * g.da_rad * 2, 0.75 * g.da_rad * 2])


# -- definitions --------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def sample_run():
    return run(three_layers(), photons=20_000, seed=5, threads=1)


def test_grid_tallies_sum_to_the_totals(sample_run):
    d = sample_run.to_dict()
    m = sample_run.mcml("mm")
    assert m["A"][0][0] == pytest.approx(d["absorbed"], rel=1e-12)
    assert m["Rd"][0][0] == pytest.approx(d["diffuse_reflectance"], rel=1e-12)
    assert m["Tt"][0][0] == pytest.approx(d["transmittance"], rel=1e-12)
    assert m["Rsp"][0][0] == d["specular_reflectance"]
    # the same quantity by two routes has the same batch standard error
    assert m["A"][1][0] == pytest.approx(d["absorbed_se"], rel=1e-9)
    # layer boundaries on grid lines and the grid reaching the bottom: A_l is exact
    assert d["A_l"] == pytest.approx(d["absorbed_by_layer"], rel=1e-12)


def test_normalisations_give_back_the_totals(sample_run):
    """Each density times MCML's measure of its bins sums to the total it distributes."""
    g = SAMPLE_GRID
    d = sample_run.to_dict()
    h = np.arange(g.nr) + 0.5
    ring = 2 * MCML_PI * h * g.dr_mm**2
    ac = g.alpha_rad()
    assert np.sum(np.asarray(d["A_z"]) * g.dz_mm) == pytest.approx(d["absorbed"], rel=1e-12)
    assert np.sum(np.asarray(d["A_rz"]) * ring[:, None] * g.dz_mm) == pytest.approx(d["absorbed"], rel=1e-12)
    assert np.sum(np.asarray(d["Rd_r"]) * ring) == pytest.approx(d["diffuse_reflectance"], rel=1e-12)
    omega = 2 * MCML_PI * np.sin(ac) * g.da_rad
    assert np.sum(np.asarray(d["Tt_a"]) * omega) == pytest.approx(d["transmittance"], rel=1e-12)
    cell = 4 * MCML_PI**2 * g.dr_mm**2 * math.sin(g.da_rad / 2) * h[:, None] * np.sin(2 * ac)
    assert np.sum(np.asarray(d["Tt_ra"]) * cell) == pytest.approx(d["transmittance"], rel=1e-12)
    assert d["mcml_grid"]["units"]["A_rz"] == "1/mm3"


def test_centimetres_are_millimetres_rescaled(sample_run):
    mm, cm = sample_run.mcml("mm"), sample_run.mcml("cm")
    assert cm["A_z"][0] == pytest.approx(mm["A_z"][0] * 10, rel=1e-12)
    assert cm["Rd_r"][0] == pytest.approx(mm["Rd_r"][0] * 100, rel=1e-12)
    assert cm["A_rz"][0] == pytest.approx(mm["A_rz"][0] * 1000, rel=1e-12)
    assert cm["Rd_a"][0] == pytest.approx(mm["Rd_a"][0], rel=1e-12)
    assert cm["fluence_z"][0] == pytest.approx(mm["fluence_z"][0], rel=1e-12)
    assert cm["fluence_rz"][0] == pytest.approx(mm["fluence_rz"][0] * 100, rel=1e-12)
    with pytest.raises(ParameterError, match="'inch'"):
        sample_run.mcml("inch")


def test_the_unscattered_beam_is_in_the_first_angle_bin():
    """A pure absorber transmits exp(-tau) unscattered, at 0 degrees: MCML's Tt_a[0] holds it,
    phasedb's scattered-only t_angle does not; it all exits at r = 0 (the first ring)."""
    s = Sample([Layer(1.0, 1.0, 0.5, 0.0, "hg:0")], grid=Grid(0.1, 10, 0.1, 5, 10))
    r = run(s, photons=4000, seed=1, threads=1)
    d = r.to_dict()
    tt = r.mcml("mm")["Tt_ra"][0][0] * (4 * MCML_PI**2 * 0.01 * math.sin(r.grid.da_rad / 2)
                                       * 0.5 * math.sin(2 * 0.5 * r.grid.da_rad))
    assert tt[0, 0] == pytest.approx(d["transmittance"], rel=1e-12)
    assert d["unscattered_transmittance"] == pytest.approx(d["transmittance"], rel=1e-12)
    assert np.sum(d["transmittance_by_angle"]["fraction"]) == 0.0
    assert np.count_nonzero(d["Tt_a"]) == 1 and d["Tt_a"][0] > 0


def test_pure_absorber_depth_profile_is_the_exponential():
    """mu_s = 0, matched: each packet is absorbed whole at an exponential depth, so
    A_z[iz] dz = exp(-mu_a z_iz) - exp(-mu_a z_iz+1) (per photon), the rest beyond the grid
    collected in the last bin."""
    mua, dz, nz = 2.0, 0.1, 8
    s = Sample([Layer(5.0, 1.0, mua, 0.0, "hg:0")], grid=Grid(dz, nz, 0.1, 3, 1))
    r = run(s, photons=20_000, seed=2, threads=1)
    value, se = r.mcml("mm")["A_z"]
    value, se = value[0] * dz, se[0] * dz
    z = np.arange(nz + 1) * dz
    expect = np.exp(-mua * z[:-1]) - np.exp(-mua * z[1:])
    expect[-1] = np.exp(-mua * z[-2]) - np.exp(-mua * 5.0)  # overflow: the rest of the slab
    chi2 = float(np.sum(((value - expect) / se) ** 2))
    assert chi2 < 26.1  # chi-square, 8 degrees of freedom, p = 0.001
    # all absorption happens on the beam's axis: the first ring
    a_rz = r.mcml("mm")["A_rz"][0][0]
    assert np.all(a_rz[1:] == 0) and np.all(a_rz[0] > 0)


def test_radial_overflow_is_collected_in_the_last_ring():
    """MCML's Rd_r keeps what lands beyond nr dr in its last ring; phasedb's radial tally,
    with the same rings, drops it."""
    s = Sample([Layer(2.0, 1.0, 0.1, 10.0, "hg:0.5")], grid=Grid(0.1, 4, 0.05, 4, 1),
               radial_bins=4, radial_max_mm=0.2)
    r = run(s, photons=5000, seed=3, threads=1)
    d = r.to_dict()
    m = r.mcml("mm")
    ring = 2 * MCML_PI * (np.arange(4) + 0.5) * 0.05**2
    rd = m["Rd_r"][0][0] * ring
    inside = np.asarray(d["reflectance_by_radius"]["fraction"])
    assert rd[:3] == pytest.approx(inside[:3], rel=1e-12)
    assert rd[3] == pytest.approx(d["diffuse_reflectance"] - inside[:3].sum(), rel=1e-12)
    assert rd[3] > inside[3]


def test_a_l_credits_a_bin_to_the_layer_of_its_centre():
    g = Grid(0.25, 5, 0.1, 1, 1)  # centres 0.125, 0.375, 0.625, 0.875, 1.125
    assert grid_layers(g, [0.5, 0.5]).tolist() == [0, 0, 1, 1, 1]
    assert grid_layers(g, [0.375, 10]).tolist() == [0, 1, 1, 1, 1]  # centre on a boundary: below
    assert grid_layers(g, [0.1]).tolist() == [0, 0, 0, 0, 0]


def test_fluence_is_absorption_over_mu_a_and_nan_without_absorption():
    s = Sample([Layer(0.2, 1.0, 0.0, 5.0, "hg:0.5"), Layer(0.2, 1.0, 0.5, 5.0, "hg:0.5")],
               grid=Grid(0.1, 4, 0.1, 3, 1))
    r = run(s, photons=3000, seed=4, threads=1)
    d = r.to_dict()
    f, a = np.asarray(d["fluence_z"], dtype=float), np.asarray(d["A_z"])
    assert np.all(np.isnan(f[:2])) and np.all(a[:2] == 0)
    assert f[2:] == pytest.approx(a[2:] / 0.5, rel=1e-14)
    js = json.loads(json.dumps(to_jsonable(d)))
    assert js["fluence_z"][0] is None and js["fluence_rz"][0][0] is None


def test_standard_errors_of_the_arrays_are_honest():
    """Over 16 seeds the spread of A_z (near the surface) matches its reported error."""
    s = three_layers(grid=Grid(0.5, 4, 0.5, 2, 1))
    runs = [run(s, photons=2000, seed=40 + k, threads=1).mcml("mm") for k in range(16)]
    x = np.array([m["A_z"][0][0] for m in runs])       # (16, nz)
    se = np.sqrt(np.mean([m["A_z"][1][0] ** 2 for m in runs], axis=0))
    chi2 = np.sum((x - x.mean(axis=0)) ** 2, axis=0) / se**2
    assert np.all((3.5 < chi2) & (chi2 < 32.8))  # 15 degrees of freedom, two-sided p = 0.002


def test_grid_tallies_have_the_same_bits_whatever_the_threads():
    s = three_layers(grid=Grid(0.2, 10, 0.1, 10, 3))
    one = run(s, photons=6000, seed=7, threads=1)
    two = run(s, photons=6000, seed=7, threads=2)
    assert np.array_equal(one.rows, two.rows)


def test_the_grid_does_not_change_the_other_tallies():
    """Scoring the grid draws no random numbers: every other tally keeps its bits."""
    plain = run(three_layers(grid=None), photons=3000, seed=8, threads=1)
    full = run(three_layers(), photons=3000, seed=8, threads=1)
    lay = plain.layout()
    assert np.array_equal(full.rows[..., : lay.size], plain.rows)


def test_hdf5_round_trip_keeps_the_grid(tmp_path):
    r = run(three_layers(grid=Grid(0.2, 5, 0.2, 5, 2)), photons=1000, seed=1, threads=1)
    back = load_result(r.save(tmp_path / "g.h5"))
    assert back.grid == r.grid
    assert np.array_equal(back.to_dict()["Rd_ra"], r.to_dict()["Rd_ra"])


def test_a_result_without_grid_has_no_mcml_arrays(tmp_path):
    r = run(three_layers(grid=None), photons=500, seed=1, threads=1)
    assert "A_z" not in r.to_dict()
    with pytest.raises(ParameterError, match="no MCML grid"):
        mcml_arrays(r)
    assert load_result(r.save(tmp_path / "n.h5")).grid is None


# -- the sample file's [tally] grid ------------------------------------------------------------
BASE = """
[[layers]]
thickness_mm = 1.0
n = 1.0
mu_a_per_mm = 0.1
mu_s_per_mm = 1.0
phase = "hg:0.5"
[tally]
"""


def test_toml_grid():
    s = Sample.from_toml(BASE + "dz_mm = 0.1\nnz = 4\ndr_mm = 0.2\nnr = 3\nna = 2\n")
    assert s.grid == Grid(0.1, 4, 0.2, 3, 2)
    assert s.to_dict()["tally"]["grid"] == {"dz_mm": 0.1, "nz": 4, "dr_mm": 0.2, "nr": 3, "na": 2}


@pytest.mark.parametrize("body, match", [
    ("dz_mm = 0.1\nnz = 4\n", "tally.dr_mm is missing"),
    ("dz_mm = 0.1\nnz = 4.0\ndr_mm = 0.2\nnr = 3\nna = 2\n", "tally.nz must be an integer"),
    ("dz_mm = -0.1\nnz = 4\ndr_mm = 0.2\nnr = 3\nna = 2\n", "tally.dz_mm"),
    ("dz_mm = 0.1\nnz = 4\ndr_mm = 0.2\nnr = 40000\nna = 2\n", "tally.nr"),
])
def test_toml_grid_errors_name_the_key(body, match):
    from phasedb.scene.scene import SceneError

    with pytest.raises(SceneError, match=match):
        Sample.from_toml(BASE + body)


def test_splitting_a_slab_into_matched_layers_changes_no_tally():
    """One medium as one layer or as two matched layers of it: the same physics, so A_z,
    Rd_r and Tt_r agree within their errors (independent seeds; MCML's ran3 fails this at
    10^6 photons, docs/method.md 10.4)."""
    grid = Grid(0.1, 20, 0.1, 10, 1)
    one = run(Sample([Layer(2.0, 1.37, 0.1, 10.0, "hg:0.9")], grid=grid),
              photons=20_000, seed=21, threads=1, batch_photons=200).mcml("mm")
    two = run(Sample([Layer(1.0, 1.37, 0.1, 10.0, "hg:0.9")] * 2, grid=grid),
              photons=20_000, seed=22, threads=1, batch_photons=200).mcml("mm")
    for name, dof_bound in (("A_z", 45.3), ("Rd_r", 29.6), ("Tt_r", 29.6)):  # p = 0.001
        (a, sa), (b, sb) = one[name], two[name]
        chi2 = float(np.sum((a - b) ** 2 / (sa**2 + sb**2)))
        assert chi2 < dof_bound, (name, chi2)
