"""Transport result files: sealed, read strictly, their energy balance checked at load.

Bit flips of a saved result are refused or read identical; crafted files sealed again (so
that they pass the checksum) are refused in one line naming the defect.
"""

from __future__ import annotations

import warnings

import h5py
import numpy as np
import pytest

from phasedb.foundation.errors import DatabaseError
from phasedb.measured.sealed import seal
from phasedb.transport import Layer, Sample, load_result, run
from phasedb.transport.result import FORMAT_NAME, LAYOUT_VERSION
from support.fuzz import (flip_bits, numeric_data_ranges, read_result_file,
                                     use_result_file)


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """A saved two-layer sweep-free result with a radial tally, and its bytes."""
    folder = tmp_path_factory.mktemp("result")
    s = Sample([Layer(0.1, 1.4, 1.0, 9.0, "hg:0.5"), Layer(0.5, 1.3, 0.2, 5.0, "isotropic")],
               radial_bins=4, radial_max_mm=0.5)
    res = run(s, photons=400, seed=3, threads=1)
    path = res.save(folder / "r.h5")
    return path, path.read_bytes()


def test_a_saved_result_carries_its_checksum(saved):
    path, data = saved
    assert data.startswith(b"phasedb-checksum 1\nkind phasedb-transport\n")
    back = load_result(path)
    assert back.rows.shape[1] == back.counts.size and back.seed == 3


def test_single_bit_flips_never_read_silently_wrong(saved):
    counts = flip_bits(saved[0], read_result_file, 300, rng=14)
    assert counts.changed == 0 and counts.crashed == 0, counts.to_dict()
    assert counts.refused == 300  # the checksum covers every byte


def test_numbers_flipped_and_sealed_again_never_raise_a_bug(saved):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        counts = flip_bits(saved[0], use_result_file, 150, rng=22, reseal=FORMAT_NAME,
                           where=numeric_data_ranges(saved[0]))
    assert counts.crashed == 0, counts.to_dict()
    assert counts.refused > 0


def _craft(tmp_path, data, edit):
    path = tmp_path / "crafted.h5"
    path.write_bytes(data)
    with h5py.File(path, "r+") as f:
        edit(f, tmp_path)
    seal(path, FORMAT_NAME)
    return path


def _set(key, fn):
    def edit(f, tmp_path):
        a = f[f"result/{key}"][()]
        del f[f"result/{key}"]
        f[f"result/{key}"] = fn(a)
    return edit


def _attr(key, value):
    def edit(f, tmp_path):
        f["result"].attrs[key] = value
    return edit


def _external(f, tmp_path):
    with h5py.File(tmp_path / "other.h5", "w") as g:
        g["x"] = f["result/rows"][()]
    del f["result/rows"]
    f["result/rows"] = h5py.ExternalLink(str(tmp_path / "other.h5"), "x")


def _cycle(f, tmp_path):
    f["result/loop"] = f["result"]  # a hard link back to its own group


def _huge(f, tmp_path):
    # 7 TiB of fill values if read: refused from its shape before any read.
    shape = f["result/rows"].shape
    del f["result/rows"]
    f["result"].create_dataset("rows", shape=(2**22,) + shape[1:], dtype="f8", chunks=(1,) + shape[1:])


def _many_attrs(f, tmp_path):
    for i in range(1500):
        f["result/counts"].attrs[f"a{i}"] = i


def _bump_one_batch(f, tmp_path):
    rows = f["result/rows"][()]
    rows[0, 3, 1] *= 1.0 + 1e-6  # one batch's diffuse reflectance, a millionth up
    f["result/rows"][...] = rows


@pytest.mark.parametrize("edit, fragment", [
    (_set("rows", lambda a: 2 * a), "does not balance its energy"),
    (_bump_one_batch, "batch 3 (wavelength 0) does not balance its energy"),
    (_set("rows", lambda a: np.where(a == a.max(), -a, a)), "negative weight"),
    (_set("edges_deg", lambda a: np.where(np.arange(a.size) == 2, np.nan, a)), "non-finite"),
    (_set("edges_deg", lambda a: a[::-1].copy()), "edges_deg are not"),
    (_set("counts", lambda a: np.full_like(a, 2**62)), "more than 2**62 photons"),
    (_set("counts", lambda a: np.zeros_like(a)), "below 1"),
    (_set("counts", lambda a: a.astype(float)), "has type float64"),
    (_set("radial_edges_mm", lambda a: a[::-1].copy()), "radial_edges_mm"),
    (_external, "ExternalLink"),
    (_cycle, "more than one link"),
    (_huge, "more than a file of this size can hold"),
    (_many_attrs, "attributes"),
    (_attr("n_layers", 1.0), "'n_layers'"),
    (_attr("n_layers", 3), "shape"),
    (_attr("seed", "1_000"), "'seed'"),
    (_attr("seed", 7), "'seed'"),
    (_attr("elapsed_s", -1.0), "'elapsed_s'"),
    (_attr("sample_json", '{"layers": NaN}'), "not plain JSON"),
    (_attr("sample_json", "[" * 100_000), "not plain JSON"),
    (_attr("layers_json", "[]"), "layers_json"),
    (_attr("extra", 1), "attribute 'extra'"),
    (lambda f, t: f.attrs.__setitem__("layout_version", np.float64(LAYOUT_VERSION)), "not an integer"),
    (lambda f, t: f.attrs.__setitem__("layout_version", LAYOUT_VERSION + 1), "upgrade phasedb"),
    (lambda f, t: f["result"].create_group("more"), "'more'"),
])
def test_crafted_results_refused_in_one_line(saved, tmp_path, edit, fragment):
    path = _craft(tmp_path, saved[1], edit)
    with pytest.raises(DatabaseError) as info:
        load_result(path)
    msg = str(info.value)
    assert fragment in msg and "\n" not in msg and str(path) in msg, msg


def test_a_result_of_the_unsealed_layout_says_how_to_write_it_again(tmp_path):
    old = tmp_path / "old.h5"
    with h5py.File(old, "w") as f:
        f.attrs["format"] = FORMAT_NAME
        f.attrs["layout_version"] = 1
    with pytest.raises(DatabaseError, match="before its files carried checksums.*phasedb transport"):
        load_result(old)


def test_seeds_of_any_size_round_trip(tmp_path):
    res = run(Sample([Layer(0.1, 1.0, 1.0, 1.0)]), photons=50, seed=2**100, threads=1)
    assert load_result(res.save(tmp_path / "s.h5")).seed == 2**100
