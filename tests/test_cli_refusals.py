"""Inputs that raised tracebacks from deep inside are one line, exit 2, fast."""

from __future__ import annotations

import socket
import struct
import threading
from pathlib import Path

import pytest

from phasedb.cli import main

SLAB = """
[[layers]]
thickness_mm = 0.1
n = 1.4
mu_a_per_mm = 1.0
mu_s_per_mm = 10.0
phase = "hg:0.9"
"""


def _one_line(capsys, fragment):
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and fragment in err, err


@pytest.mark.parametrize("bin_deg, fragment", [
    ("0", "--mie-bin-deg must divide 180 into two or more bins, got 0.0"),  # ZeroDivisionError
    ("1e-9", "--mie-bin-deg 1e-09 (180000000000 bins) would need"),  # 1.31 TiB requested
    ("-0.5", "must divide 180"),
])
def test_mie_bin_widths_that_crashed_are_refused(tmp_path, capsys, bin_deg, fragment):
    argv = ["build", "--mie", "intralipid", "--mie-bin-deg", bin_deg, "--out", str(tmp_path / "m.h5")]
    assert main(argv) == 2
    _one_line(capsys, fragment)


class _NotDask:
    """A TCP service on 127.0.0.1 that is not a dask scheduler: it sends ``greeting``."""

    def __init__(self, greeting: bytes):
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(4)
        self.greeting = greeting
        self.conns = []
        threading.Thread(target=self._serve, daemon=True).start()

    @property
    def address(self):
        return f"tcp://127.0.0.1:{self.sock.getsockname()[1]}"

    def _serve(self):
        while True:
            try:
                c, _ = self.sock.accept()
            except OSError:
                return
            self.conns.append(c)
            try:
                c.sendall(self.greeting)
            except OSError:
                pass

    def close(self):
        for c in self.conns:
            c.close()
        self.sock.close()


@pytest.mark.parametrize("greeting", [
    b"SSH-2.0-OpenSSH_9.6 not a scheduler\r\n" * 20,  # read as a frame of exabytes
    struct.pack("<Q", 10**8),  # a plausible frame length, then silence: dask waited for ever
])
def test_a_scheduler_address_of_another_service_is_one_line(tmp_path, capsys, monkeypatch, greeting):
    monkeypatch.setattr("phasedb.foundation.cluster.CONNECT_TIMEOUT_S", 1)
    sample = tmp_path / "s.toml"
    sample.write_text(SLAB)
    server = _NotDask(greeting)
    try:
        assert main(["transport", str(sample), "--photons", "100", "--scheduler",
                     server.address]) == 2
    finally:
        server.close()
    _one_line(capsys, "cannot reach a dask scheduler there")


@pytest.mark.parametrize("flag", ["--photons", "--threads", "--seed"])
@pytest.mark.parametrize("text", ["1_000", "１０００", "١٠٠٠", " 100", "1e3.5", "inf", "1.5"])
def test_count_flags_read_plain_ascii_decimals_only(tmp_path, capsys, flag, text):
    sample = tmp_path / "s.toml"
    sample.write_text(SLAB)
    argv = ["transport", str(sample), flag, text] + (["--photons", "100"] if flag != "--photons" else [])
    assert main(argv) == 2
    _one_line(capsys, f"{flag} must be a ")


@pytest.mark.parametrize("argv", [
    ["transport", "SAMPLE", "--photons", "2e2", "--threads", "1e0", "--seed", "1e1"],
    ["goniometer", "epidermis", "436", "--samples", "1e3", "--seed", "5e0"],
])
def test_every_count_flag_takes_powers_of_ten(tmp_path, capsys, argv):
    """--photons 2e5 was refused while --samples 1e5 worked: one count parser for all."""
    sample = tmp_path / "s.toml"
    sample.write_text(SLAB)
    assert main([str(sample) if a == "SAMPLE" else a for a in argv] + ["--json"]) == 0
    out = capsys.readouterr().out
    if argv[0] == "transport":
        import json

        d = json.loads(out)
        assert d["photons"] == 200 and d["seed"] == 10 and d["runner"]["threads"] == 1


@pytest.mark.parametrize("phase", ["hg:0.9_5", "hg:٠.٩", "hg:０.９", "two-term-hg:0.9,-0.3,0.9_5",
                                   "hg: 0.9e"])
def test_phase_strings_read_plain_ascii_decimals_only(phase):
    from phasedb.foundation.errors import ParameterError
    from phasedb.transport.sample import parse_phase

    with pytest.raises(ParameterError, match="is not a number"):
        parse_phase(phase)


def test_wavelength_arguments_read_plain_decimals(capsys):
    assert main(["query", "epidermis", "4_36"]) == 2
    _one_line(capsys, "WAVELENGTH_NM must be a finite number, got '4_36'")
