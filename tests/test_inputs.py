"""Input files are regular files of bounded size, checked before any read: a FIFO, a device
or a folder given as a measurement CSV, a scene or a sample TOML is one line, exit 2, at once."""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path

import pytest

from phasedb.cli import main
from phasedb.foundation.errors import DataFileError
from phasedb.measured.inputs import LIMIT_VARIABLE, read_input
from phasedb.measured.loader import load_csv

SHIPPED = Path(__file__).resolve().parent.parent / "data"
EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _feed_fifo(path, seconds=3.0):
    """Write junk into the FIFO ``path`` should anyone open it for reading within
    ``seconds``: a reader that waited on it then reads junk instead of hanging the test."""
    def feed():
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            try:
                fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)
            except OSError:  # no reader yet
                time.sleep(0.01)
                continue
            try:
                os.write(fd, b"junk\n")
            finally:
                os.close(fd)
            return
    t = threading.Thread(target=feed, daemon=True)
    t.start()
    return t


def _argv(command, path, tmp_path):
    return {"build": ["build", "--data", str(path), "--out", str(tmp_path / "db.h5")],
            "tables": ["tables", str(path), "--out", str(tmp_path / "t.h5")],
            "transport": ["transport", str(path)]}[command]


@pytest.mark.parametrize("command, what", [("build", "measurement file"), ("tables", "scene file"),
                                           ("transport", "sample file")])
@pytest.mark.parametrize("special", ["fifo", "/dev/zero", "folder"])
def test_special_files_as_inputs_are_one_line_exit_2_at_once(tmp_path, capsys, command, what,
                                                             special):
    if special == "fifo":
        path = tmp_path / "in.fifo"
        os.mkfifo(path)
        feeder = _feed_fifo(path)
    elif special == "folder":
        path = tmp_path / "folder"
        path.mkdir()
    else:
        path = Path(special)
    t0 = time.monotonic()
    assert main(_argv(command, path, tmp_path)) == 2
    elapsed = time.monotonic() - t0
    out, err = capsys.readouterr()
    kind = {"fifo": "a FIFO", "/dev/zero": "a device", "folder": "a folder"}[special]
    assert out == "" and err.count("\n") == 1, err
    assert f"{path} is {kind}, not a regular file; pass a {what}" in err
    assert elapsed < 2.0
    if special == "fifo":
        feeder.join()


def test_the_size_limit_is_checked_before_reading_and_can_be_raised(tmp_path, monkeypatch):
    csv = next(SHIPPED.glob("*.csv"))
    size = csv.stat().st_size
    monkeypatch.setenv(LIMIT_VARIABLE, str(size - 1))
    with pytest.raises(DataFileError, match=f"set {LIMIT_VARIABLE} to a larger number") as info:
        load_csv(csv)
    assert "\n" not in str(info.value)
    monkeypatch.setenv(LIMIT_VARIABLE, str(size))
    assert load_csv(csv)
    for bad in ("1e9", "-5", "0", "1_000", "١٢"):
        monkeypatch.setenv(LIMIT_VARIABLE, bad)
        with pytest.raises(DataFileError, match=f"{LIMIT_VARIABLE}=.* is not a positive whole"):
            read_input(csv, "measurement file", DataFileError)


def test_a_missing_input_is_named(tmp_path, capsys):
    assert main(["transport", str(tmp_path / "none.toml")]) == 2
    assert "no sample file at" in capsys.readouterr().err
