"""API arguments: each bad one is a TypeError/ValueError naming the parameter and what it accepts."""

from __future__ import annotations

import numpy as np
import pytest

from phasedb import HenyeyGreenstein, LookupTable, TwoTermHG
from phasedb.foundation.errors import ParameterError, ParameterTypeError, WavelengthError
from phasedb.foundation.numerics import MAX_CALL_BYTES, check_size
from phasedb.scene.build import build_tables
from phasedb.scene.scene import Scene

SCENE = """
name = "args"
wavelengths = [302, 436]
accuracy = { cdf_error = 1e-3 }
[[materials]]
name = "epi"
tissue = "epidermis"
"""


@pytest.fixture(scope="module")
def ts(db):
    return build_tables(Scene.from_toml(SCENE, source="args.toml"), db)


@pytest.fixture(scope="module")
def table(db):
    return LookupTable.from_profile(db.profile("epidermis", 436))


def _raises(call, cls, fragment):
    with pytest.raises(cls) as info:
        call()
    assert fragment in str(info.value) and "\n" not in str(info.value), str(info.value)
    return info.value


@pytest.mark.parametrize("q", [None, "0.5", True, [None], object()])
def test_ppf_refuses_non_numbers(q, table, db):
    for dist in (HenyeyGreenstein(0.9), TwoTermHG(0.9, -0.3, 0.8), table, db.profile("epidermis", 436)):
        err = _raises(lambda: dist.ppf(q), TypeError, "q must be a number")
        assert isinstance(err, ValueError)  # a ParameterError too


@pytest.mark.parametrize("g", [True, False, None, "0.9"])
def test_hg_refuses_non_number_g(g):
    _raises(lambda: HenyeyGreenstein(g), ParameterTypeError, "g must be a number in [-1, 1]")
    _raises(lambda: TwoTermHG(g, 0.1, 0.5), ParameterTypeError, "g1 must be a number")


@pytest.mark.parametrize("wl", [True, np.bool_(False)])
def test_profile_refuses_bool_wavelength(db, wl):
    _raises(lambda: db.profile("epidermis", wl), WavelengthError, "wavelength_nm must be a number")


@pytest.mark.parametrize("bad", ["bogus", ["clamp"], 1, ("clamp",)])
def test_profile_refuses_unknown_policy_even_in_range(db, bad):
    _raises(lambda: db.profile("epidermis", 436, extrapolate=bad), ParameterError,
            "valid names are 'clamp'")


@pytest.mark.parametrize("theta_max", [100, 0, -1, np.nan, np.inf, np.pi + 1e-9, None, True, "1"])
def test_lookup_table_theta_max_range(theta_max):
    _raises(lambda: LookupTable([0, 1.0], method="linear", theta_max=theta_max), ValueError,
            "theta_max must")


def test_lookup_table_nodes_beyond_theta_max():
    _raises(lambda: LookupTable([0, 100], method="linear", theta_max=np.pi), ParameterError,
            "beyond theta_max")
    t = LookupTable([0, np.pi], method="linear", theta_max=np.pi)  # the edge itself is fine
    assert t.ppf(1.0) == np.pi


@pytest.mark.parametrize("size, cls, fragment", [
    (-5, ParameterError, "size must be a non-negative integer, got -5"),
    (1e5, ParameterTypeError, "pass int(100000.0)"),
    (2.5, ParameterTypeError, "size must be a non-negative integer"),
    (True, ParameterTypeError, "size must be"),
    ("10", ParameterTypeError, "size must be"),
    ((3, -1), ParameterError, "size must be a non-negative integer"),
    ((2, 1.0), ParameterTypeError, "size must be"),
    (500_000_000, ParameterError, "GB"),
])
def test_sample_size_named(table, db, size, cls, fragment):
    for dist in (HenyeyGreenstein(0.9), TwoTermHG(0.9, -0.3, 0.8), table, db.profile("epidermis", 436)):
        _raises(lambda: dist.sample(size), cls, fragment)


def test_huge_sample_refused_up_front_with_the_memory_it_needs():
    err = _raises(lambda: HenyeyGreenstein(0.5).sample(500_000_000), ParameterError, "would need 8 GB of memory")
    assert "draw them in batches" in str(err)
    assert check_size(MAX_CALL_BYTES // 8) == MAX_CALL_BYTES // 8
    assert check_size((np.int64(3), 2)) == (3, 2) and check_size(0) == 0 and check_size(None) is None


def test_tableset_arguments(ts):
    _raises(lambda: ts.profile(0, -1), ParameterError, "k must be a built wavelength index 0..1")
    _raises(lambda: ts.profile(0, 99), ParameterError, "k must be a built wavelength index 0..1")
    _raises(lambda: ts.profile(0, 1.0), ParameterError, "k must be")
    assert ts.profile(0, 1).wavelength_nm == 436
    _raises(lambda: ts.sample(np.inf, 400), ParameterError, "got inf")
    _raises(lambda: ts.sample(np.nan, 400), ParameterError, "material must be integer indices 0..0 or names (epi)")
    _raises(lambda: ts.sample(-1, 400), ParameterError, "material index -1 is out of range")
    _raises(lambda: ts.sample(1e3, 400), ParameterError, "material index 1000 is out of range")
    _raises(lambda: ts.sample(np.zeros(3, int), np.full(2, 400.0)), ParameterError,
            "material (3,), wavelength_nm (2,) do not broadcast")
    _raises(lambda: ts.ppf(np.zeros(4), 0, np.full(3, 400.0)), ParameterError,
            "q (4,), material (), wavelength_nm (3,)")
    _raises(lambda: ts.ppf(0.5, 0, 400, extrapolate="bogus"), ParameterError,
            "extrapolate must be None or 'clamp'")
    _raises(lambda: ts.sample(0, 400, extrapolate=["clamp"]), ParameterError, "extrapolate must be")
    _raises(lambda: ts.ppf(None, 0, 400), ParameterTypeError, "q must be a number")
    _raises(lambda: ts.sample(0, None), ParameterTypeError, "wavelength_nm must be a number")


@pytest.mark.parametrize("fmt", ["mitsuba", "mcx"])
def test_export_readers_check_sample_sizes_like_every_distribution(db, fmt):
    """The Mitsuba and MCX readers sample with the same size check as the other samplers."""
    from phasedb.export.formats import export_profile, read_export

    dist, _ = read_export(export_profile(db.profile("epidermis", 436), fmt).text, fmt)
    with pytest.raises(ParameterError, match="non-negative integer, got -5"):
        dist.sample(-5)
    with pytest.raises(ParameterTypeError, match=r"pass int\(1000.0\)"):
        dist.sample(1e3)
    assert dist.sample(4, rng=1).shape == (4,)


def _api_refusals(db, tmp_path):
    """The inventory of bad API calls that were accepted or raised from deep inside: each
    (call, exception class, fragment naming the parameter)."""
    from phasedb import PhaseDB, Profile, fit_hg, load_tables
    from phasedb.foundation.geometry import scatter_directions, scatter_directions_one_minus_cos
    from phasedb.transport import load_result
    from phasedb.validation.goniometer import noise_floor

    p = db.profile("epidermis", 436)
    return {
        "Profile wavelength as text": (lambda: Profile("e", "436", [2.5, 7.5], [0.5, 1.0]),
                                       ParameterTypeError, "wavelength_nm must be a number"),
        "Profile cumulative as text": (lambda: Profile("e", 436, [2.5, 7.5], ["0.5", "1"]),
                                       ParameterTypeError, "cumulative must be"),
        "Profile angles as text": (lambda: Profile("e", 436, ["2.5", "7.5"], [0.5, 1.0]),
                                   ParameterTypeError, "theta_upper_deg must be"),
        "Profile error as text": (lambda: Profile("e", 436, [2.5, 7.5], [0.5, 1.0],
                                                  estimated_error_pct="3"),
                                  ParameterTypeError, "estimated_error_pct must be"),
        "Profile negative error": (lambda: Profile("e", 436, [2.5, 7.5], [0.5, 1.0],
                                                   estimated_error_pct=-3.0),
                                   ParameterError, "estimated_error_pct must be a finite number >= 0"),
        "TwoTermHG weight as text": (lambda: TwoTermHG(0.5, 0.2, "0.5"), ParameterTypeError,
                                     "weight must be a number"),
        "PhaseDB.profile wavelength as text": (lambda: db.profile("epidermis", "436"),
                                               WavelengthError, "wavelength_nm must be a number"),
        "noise_floor p above 1": (lambda: noise_floor(1.5, 10), ParameterError,
                                  "p must be bin probabilities in [0, 1]"),
        "noise_floor n as text": (lambda: noise_floor([0.5], "10"), ParameterError, "n >= 1"),
        "scatter_directions NaN theta": (lambda: scatter_directions([0, 0, 1], np.nan, 0.0),
                                         ParameterError, "theta must hold finite angles"),
        "scatter_directions NaN phi": (lambda: scatter_directions([0, 0, 1], 0.1, [0.0, np.nan]),
                                       ParameterError, "phi must hold finite angles"),
        "scatter_directions text": (lambda: scatter_directions([0, 0, 1], "0.1", 0.0),
                                    ParameterTypeError, "theta must be"),
        "one_minus_cos NaN": (lambda: scatter_directions_one_minus_cos([0, 0, 1], np.nan, 0.0),
                              ParameterError, "one_minus_cos must hold finite"),
        "PhaseDB.open(5)": (lambda: PhaseDB.open(5), ParameterTypeError, "path must be a file path"),
        "load_tables(5)": (lambda: load_tables(5), ParameterTypeError, "path must be a file path"),
        "load_result(5)": (lambda: load_result(5), ParameterTypeError, "path must be a file path"),
        "fit_hg('x')": (lambda: fit_hg("x"), ParameterTypeError, "profile must be a Profile"),
        "PhaseDB.build('data.csv')": (lambda: PhaseDB.build("data.csv", out=tmp_path / "x.h5"),
                                      ParameterTypeError, "pass ['data.csv']"),
        "PhaseDB.build(hdf5_files=path)": (lambda: PhaseDB.build([], hdf5_files=tmp_path / "d.h5",
                                                                 out=tmp_path / "x.h5"),
                                           ParameterTypeError, "hdf5_files must be a sequence"),
        "LookupTable.sized(p, 1e-30)": (lambda: LookupTable.sized(p, 1e-30), ParameterError,
                                        "below 1.4e-14"),
    }


def test_inventory_of_bad_api_calls_each_one_line_naming_the_parameter(db, tmp_path):
    import time

    for label, (call, cls, fragment) in _api_refusals(db, tmp_path).items():
        t0 = time.monotonic()
        err = _raises(call, cls, fragment)
        assert isinstance(err, (ParameterError, WavelengthError)), label
        assert time.monotonic() - t0 < 5.0, label  # refused, not searched for minutes


def test_rounding_floor_ends_a_table_search_at_once(db):
    """An exact profile table sits at rounding level from T = 2: a target just above the
    floor still passes, a search whose error stops falling ends within a few doublings."""
    from phasedb.phase.table import smallest_table

    p = db.profile("epidermis", 436)
    assert LookupTable.sized(p, 2e-14).n_intervals < 64
    calls = []

    def error(T):
        calls.append(T)
        return 1e-15

    with pytest.raises(ParameterError, match="stays at rounding level"):
        smallest_table(lambda T: T, error, 1e-16, max_size=2**22, what="t", target="x",
                       floor=1e-12)
    assert max(calls) <= 32
