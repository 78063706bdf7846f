"""``phasedb transport``: the JSON keys, identical tallies with any --threads or
--workers, one-line errors with exit status 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from phasedb.cli import main

EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "two_layer_skin.toml"

#: Keys that describe how a run went, not what it found.
RUN_KEYS = ("photons_per_second", "elapsed_s", "runner")


def transport(capsys, *argv):
    code = main(["transport", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def tallies(out: str) -> dict:
    d = json.loads(out)
    return {k: v for k, v in d.items() if k not in RUN_KEYS}


def test_json_has_every_tally_and_its_standard_error(capsys):
    code, out, err = transport(capsys, EXAMPLE, "--photons", 4000, "--json", "--no-progress")
    assert code == 0, err
    d = json.loads(out)
    for key in ("specular_reflectance", "diffuse_reflectance", "absorbed", "transmittance",
                "unscattered_transmittance"):
        assert isinstance(d[key], float) and isinstance(d[f"{key}_se"], float)
    assert len(d["absorbed_by_layer"]) == 2 and len(d["absorbed_by_layer_se"]) == 2
    for key in ("reflectance_by_angle", "transmittance_by_angle"):
        assert set(d[key]) >= {"edges_deg", "fraction", "fraction_se", "per_sr"}
        assert len(d[key]["edges_deg"]) == 31 and len(d[key]["fraction"]) == 30
    assert d["photons"] == 4000 and d["seed"] == 1 and d["photons_per_second"] > 0
    assert d["layers"][0]["source"] == "measured"


def test_same_tallies_with_one_or_two_threads_two_workers_or_a_scheduler(capsys):
    from phasedb.transport import local_client

    runs = []
    with local_client(1) as client:  # an existing cluster, joined by its address
        address = client.scheduler.address
        for extra in (["--threads", 1], ["--threads", 2], ["--workers", 2],
                      ["--scheduler", address]):
            code, out, err = transport(capsys, EXAMPLE, "--photons", 6000, "--seed", 7,
                                       "--json", "--no-progress", *extra)
            assert code == 0, err
            runs.append(tallies(out))
            if extra[0] == "--scheduler":
                assert json.loads(out)["runner"]["scheduler"] == address
    assert runs[0] == runs[1] == runs[2] == runs[3]


def test_out_and_plot(capsys, tmp_path):
    code, out, err = transport(capsys, EXAMPLE, "--photons", 2000, "--out", tmp_path / "r.h5",
                               "--plot", tmp_path / "fig", "--no-progress")
    assert code == 0, err
    assert (tmp_path / "r.h5").is_file() and (tmp_path / "fig" / "transport_by_angle.png").is_file()
    assert "diffuse_reflectance" in out and "+-" in out


def test_a_sweep_prints_one_column_per_wavelength(capsys, tmp_path):
    text = EXAMPLE.read_text().replace("wavelength_nm = 436", "wavelength_nm = [436, 546]")
    path = tmp_path / "sweep.toml"
    path.write_text(text)
    code, out, err = transport(capsys, path, "--photons", 1000, "--json", "--no-progress")
    assert code == 0, err
    d = json.loads(out)
    assert d["wavelengths_nm"] == [436.0, 546.0] and len(d["transmittance"]) == 2


@pytest.mark.parametrize("edit,argv,fragment", [
    (("mu_s_per_mm = 30.0", "mu_s_per_mm = -30.0"), (), "layers[1].mu_s_per_mm = -30.0"),
    (("tissue = \"epidermis\"", "tissue = \"liver\""), (), "liver"),
    (None, ("--seed", "-3"), "--seed must be a non-negative integer"),
    (None, ("--photons", "0"), "--photons must be a positive integer"),
    (None, ("--workers", "2", "--scheduler", "tcp://x:1"), "not allowed with argument"),
    (None, ("--scheduler", "tcp://127.0.0.1:9"), "--scheduler 'tcp://127.0.0.1:9'"),
])
def test_user_errors_are_one_line_and_exit_2(capsys, tmp_path, monkeypatch, edit, argv, fragment):
    monkeypatch.setattr("phasedb.foundation.cluster.CONNECT_TIMEOUT_S", 1)  # nothing listens on port 9
    path = tmp_path / "s.toml"
    text = EXAMPLE.read_text()
    path.write_text(text.replace(*edit) if edit else text)
    code, out, err = transport(capsys, path, "--photons", 100, *argv) if "--photons" not in argv \
        else transport(capsys, path, *argv)
    assert code == 2
    assert out == ""
    assert err.count("\n") == 1 and fragment in err


def test_bench_section_runs_without_mcml(monkeypatch):
    from phasedb import bench

    monkeypatch.delenv("PHASEDB_MCML", raising=False)
    text, res = bench.run(["transport"], quick=True)
    rows = res["transport"]["stacks"]
    assert len(rows) == 5 and all(r["phasedb_1_thread_per_s"] > 0 for r in rows.values())
    assert "not run" in text


def test_mcml_input_is_in_cm():
    from phasedb.bench import mcml_input

    text = mcml_input([(0.2, 1.0, 1.0, 9.0, "hg:0.75", None)], (0.75,), 1000)
    lines = text.splitlines()
    assert lines[3] == "1000" and lines[6] == "1"
    n, mua, mus, g, d = map(float, lines[8].split())
    assert (n, mua, mus, g) == (1.0, 10.0, 90.0, 0.75) and d == pytest.approx(0.02)
    assert lines[4:6] == ["0.01 0.01", "40 50 1"]  # MCML's sample grid, as phasedb scores it
    from phasedb.transport.mci import parse_mci
    from phasedb.bench import _bench_grid

    run = parse_mci(text)[0]  # phasedb's reader takes what the benchmark hands MCML
    assert run.grid == _bench_grid() and run.to_sample().layers[0].mu_s_per_mm == pytest.approx(9.0)
