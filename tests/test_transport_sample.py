"""Sample files: a two-layer TOML parses; every bad value is one line naming its key path."""

from __future__ import annotations

import pytest

from phasedb.foundation.errors import ParameterError, PhaseDBError
from phasedb.scene.scene import SceneError
from phasedb.transport import Layer, Sample
from phasedb.transport.sample import parse_phase

TWO_LAYER_TOML = """
photons = 1000000
seed = 1
[ambient]
n_above = 1.0
n_below = 1.0
[[layers]]
thickness_mm = 0.02
n = 1.5
mu_a_per_mm = 0.5
mu_s_per_mm = 100.0
phase = "measured"          # or "hg:0.9", "hg-fit", "isotropic", "two-term-hg:0.9,-0.3,0.95"
tissue = "stratum_corneum"  # for measured and hg-fit
wavelength_nm = 436         # a number, or a list for a sweep
[[layers]]
thickness_mm = 0.1
n = 1.34
mu_a_per_mm = 0.3
mu_s_per_mm = 30.0
phase = "hg:0.75"
[tally]
angle_bins = 30             # or angle_edges_deg = [0, 2.5, 7.5, ...]
"""


def test_the_issue_example_parses():
    s = Sample.from_toml(TWO_LAYER_TOML)
    assert s.photons == 1_000_000 and s.seed == 1
    assert [lay.phase for lay in s.layers] == ["measured", "hg:0.75"]
    assert s.layers[0].tissue == "stratum_corneum" and s.layers[0].wavelength_nm == 436.0
    assert s.edges_deg.size == 31 and s.edges_deg[-1] == 90.0
    assert s.wavelengths_nm is None


def test_a_sweep_and_explicit_edges():
    text = TWO_LAYER_TOML.replace("wavelength_nm = 436 ", "wavelength_nm = [365, 436, 546]")
    text = text.replace("angle_bins = 30 ", "angle_edges_deg = [0, 2.5, 7.5, 90]")
    s = Sample.from_toml(text)
    assert s.wavelengths_nm == (365.0, 436.0, 546.0)
    assert s.at_wavelength(2).layers[0].wavelength_nm == 546.0
    assert s.edges_deg.tolist() == [0, 2.5, 7.5, 90]


def _layer_edit(key, value):
    return TWO_LAYER_TOML.replace("mu_s_per_mm = 30.0", f"mu_s_per_mm = 30.0\n{key} = {value}")


BAD = [
    (TWO_LAYER_TOML.replace("photons = 1000000", 'photons = "many"'), "photons must be an integer"),
    (TWO_LAYER_TOML.replace("seed = 1", "seed = -1"), "seed = -1 must be >= 0"),
    (TWO_LAYER_TOML.replace("n_below = 1.0", "n_below = 0"), "ambient.n_below = 0"),
    (TWO_LAYER_TOML.replace("n_below = 1.0", "n_bellow = 1.0"), "unknown key ambient.'n_bellow'"),
    (TWO_LAYER_TOML.replace("thickness_mm = 0.1", "thickness_mm = -0.1"), "layers[1].thickness_mm"),
    (TWO_LAYER_TOML.replace("mu_s_per_mm = 30.0", 'mu_s_per_mm = "x"'), "layers[1].mu_s_per_mm must be a number"),
    (TWO_LAYER_TOML.replace("mu_a_per_mm = 0.3", "mu_a_per_mm = -0.3"), "layers[1].mu_a_per_mm = -0.3"),
    (TWO_LAYER_TOML.replace('phase = "hg:0.75"', 'phase = "hg:1.5"'), "layers[1].phase = 'hg:1.5': g must lie in [-1, 1]"),
    (TWO_LAYER_TOML.replace('phase = "hg:0.75"', 'phase = "rayleigh"'), "layers[1].phase = 'rayleigh' is not a phase function"),
    (TWO_LAYER_TOML.replace('phase = "hg:0.75"', 'phase = "two-term-hg:0.9,0.1"'), "needs 3 number(s)"),
    (TWO_LAYER_TOML.replace('phase = "hg:0.75"', 'phase = "hg-fit"'), "layers[1].tissue is missing"),
    (TWO_LAYER_TOML.replace("wavelength_nm = 436", "wavelength_nm = []"), "layers[0].wavelength_nm is an empty list"),
    (TWO_LAYER_TOML.replace("wavelength_nm = 436", "wavelength_nm = -4"), "layers[0].wavelength_nm = -4"),
    (_layer_edit("tissue", '"epidermis"').replace('phase = "hg:0.75"', 'phase = "measured"')
     .replace("wavelength_nm = 436", "wavelength_nm = [436, 546]") + "",
     "layers[1].wavelength_nm is missing"),
    (_layer_edit("colour", '"red"'), "unknown key layers[1].'colour'"),
    (TWO_LAYER_TOML.replace("angle_bins = 30", "angle_bins = 0"), "tally.angle_bins = 0"),
    (TWO_LAYER_TOML.replace("angle_bins = 30", "angle_edges_deg = [0, 10, 5]"), "tally.angle_edges_deg[2] = 5"),
    (TWO_LAYER_TOML.replace("angle_bins = 30", "angle_edges_deg = [0, 100]"), "tally.angle_edges_deg[1] = 100"),
    (TWO_LAYER_TOML.replace("angle_bins = 30", "angle_bins = 3\nangle_edges_deg = [0, 90]"), "both given"),
    (TWO_LAYER_TOML.replace("[[layers]]", "[layers]", 1).split("[[layers]]")[0], "layers must be an array of tables"),
    (TWO_LAYER_TOML + "\n[beam]\nincidence_deg = 90\n", "beam.incidence_deg = 90"),
    ("photons = 3\n", "layers is missing"),
    ("photons = \n", "not valid TOML"),
    ("x = " + "[" * 100_000 + "]" * 100_000 + "\n", "nested too deep"),
]


@pytest.mark.parametrize("text,fragment", BAD, ids=range(len(BAD)))
def test_bad_values_name_their_key_path(text, fragment):
    with pytest.raises(PhaseDBError) as info:
        Sample.from_toml(text, source="s.toml")
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith("s.toml: ")
    assert fragment in msg


def test_sweeps_must_agree():
    lay = dict(thickness_mm=0.1, n=1.4, mu_a_per_mm=0.1, mu_s_per_mm=10.0, phase="measured",
               tissue="epidermis")
    with pytest.raises(ParameterError, match=r"layers\[1\].wavelength_nm differs"):
        Sample([Layer(wavelength_nm=(436, 546), **lay), Layer(wavelength_nm=(436, 500), **lay)])
    s = Sample([Layer(wavelength_nm=(436, 546), **lay), Layer(wavelength_nm=436, **lay)])
    assert s.at_wavelength(1).layers[1].wavelength_nm == 436.0


@pytest.mark.parametrize("value", [float("nan"), float("inf"), True, "1"])
def test_layer_numbers_must_be_finite_numbers(value):
    with pytest.raises(ParameterError, match=r"layers\[0\].n "):
        Sample([Layer(0.1, value, 0.0, 1.0)])


def test_phase_objects_and_strings():
    assert parse_phase("hg:0.9") == ("hg", (0.9,))
    assert parse_phase("isotropic") == ("isotropic", ())
    with pytest.raises(ParameterError, match="takes no parameters"):
        parse_phase("isotropic:3")
    with pytest.raises(ParameterError, match=r"weight .*must lie in \[0, 1\], got 1.5"):
        parse_phase("two-term-hg:0.9,-0.3,1.5")
    with pytest.raises(ParameterError, match="neither a phase string"):
        Sample([Layer(0.1, 1.4, 0.1, 1.0, phase=3.0)])
    with pytest.raises(ParameterError, match="layers is empty"):
        Sample([])


def test_from_file_names_the_file(tmp_path):
    p = tmp_path / "stack.toml"
    p.write_text(TWO_LAYER_TOML.replace("n = 1.34", "n = 0"))
    with pytest.raises(PhaseDBError, match=r"stack.toml: layers\[1\].n = 0"):
        Sample.from_file(p)
    with pytest.raises(PhaseDBError, match="no sample file"):
        Sample.from_file(tmp_path / "missing.toml")


@pytest.mark.parametrize("bad", [0, -1, 2**63, True, 1.5, "10", None])
def test_photon_counts_are_positive_integers(bad):
    from phasedb.transport.sample import check_photons

    with pytest.raises(ParameterError, match="photons"):
        check_photons(bad)


def test_seeds_are_non_negative_integers_of_any_size():
    from phasedb.transport.runner import batch_states
    from phasedb.transport.sample import check_seed

    assert check_seed(2**200) == 2**200
    assert batch_states(2**200, 2).shape == (2, 4)
    for bad in (-1, 0.5, "1", True):
        with pytest.raises(ParameterError, match="seed"):
            check_seed(bad)


@pytest.mark.parametrize("layers, fragment", [
    ([Layer(1.0, 1.4, 1.7e308, 1.7e308)], "has no finite mean free path"),
    ([Layer(1.0, 1.4, 1e-309, 0.0)], "has no finite mean free path"),
    ([Layer(1.0, 1.4, 0.0, 1e300)], "packets would stall"),
    ([Layer(1.0, 1.4, 0.0, 1e7)], "steps in this stack"),
    ([Layer(1e308, 1.4, 0.0, 0.0), Layer(1e308, 1.4, 0.0, 0.0)], "beyond the largest double"),
    ([Layer(1e6, 1.4, 1.0, 1.0), Layer(1e-12, 1.4, 1.0, 1.0)], "cannot tell it from its top"),
    ([Layer(1.0, 1e200, 1.0, 1.0)], "squared ratios overflow"),
])
def test_derived_quantities_the_photon_loop_cannot_represent_are_refused(layers, fragment):
    """Each number is finite, what the loop derives from them is not (mu_a + mu_s = inf made
    the compiled loop spin for ever)."""
    with pytest.raises(ParameterError, match=fragment) as info:
        Sample(layers)
    assert "\n" not in str(info.value)


def test_the_overflow_sample_is_refused_from_toml_naming_the_layer():
    text = TWO_LAYER_TOML.replace("mu_a_per_mm = 0.5", "mu_a_per_mm = 1.7e308").replace(
        "mu_s_per_mm = 100.0", "mu_s_per_mm = 1.7e308")
    with pytest.raises(SceneError, match=r"layers\[0\]: mu_a_per_mm \+ mu_s_per_mm = inf"):
        Sample.from_toml(text, source="s.toml")


def test_thick_absorbing_and_thin_clear_stacks_still_pass():
    Sample([Layer(1e6, 1.4, 0.01, 100.0)])  # semi-infinite and absorbing: 10**8 free paths
    Sample([Layer(10.0, 1.4, 0.0, 100.0)])  # clear, 1000 free paths: ~10**6 steps at worst
