"""Writing never replaces what it should not: special files, symlinks, read-only files, modes, signals."""

from __future__ import annotations

import os
import signal
import socket
import stat

import pytest

from phasedb import PhaseDB
from phasedb.cli import main
from phasedb.database.db import default_database_path, shipped_data_files
from phasedb.foundation.errors import OutputError
from phasedb.measured.store import atomic_write


def _write(text="new"):
    return lambda tmp: tmp.write_text(text)


def _export(out, *extra):
    return main(["export", "epidermis", "436", "--format", "csv", "--out", str(out), *extra])


def _one_line(capsys, fragment):
    err = capsys.readouterr().err
    assert fragment in err and err.count("\n") == 1, err


def test_fifo_socket_folder_and_empty_out_are_refused(tmp_path, capsys):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    sock_path = tmp_path / "sock"
    sock = socket.socket(socket.AF_UNIX)
    sock.bind(str(sock_path))
    try:
        for out, what in ((fifo, "a FIFO"), (sock_path, "a socket"), (tmp_path, "a folder"),
                          ("/dev/null", "a device")):
            assert _export(out) == 2
            _one_line(capsys, f"it is {what}, not a regular file")
        assert stat.S_ISFIFO(os.stat(fifo).st_mode) and stat.S_ISSOCK(os.stat(sock_path).st_mode)
        assert stat.S_ISCHR(os.stat("/dev/null").st_mode)
        assert _export("") == 2
        _one_line(capsys, "the output path is empty")
    finally:
        sock.close()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo", "sock"]  # no temporary left


def test_symlink_is_written_through(tmp_path):
    target = tmp_path / "real.csv"
    target.write_text("old")
    link = tmp_path / "link.csv"
    link.symlink_to(target)
    assert atomic_write(link, _write()) == target
    assert link.is_symlink() and target.read_text() == "new"
    dangling = tmp_path / "dangling.csv"
    dangling.symlink_to(tmp_path / "made.csv")
    atomic_write(dangling, _write("made"))
    assert dangling.is_symlink() and (tmp_path / "made.csv").read_text() == "made"


def test_read_only_refused_unless_forced_and_modes_kept(tmp_path, capsys):
    ro = tmp_path / "ro.csv"
    ro.write_text("keep")
    ro.chmod(0o444)
    with pytest.raises(OutputError, match="read-only .mode 0444.*--force"):
        atomic_write(ro, _write())
    assert ro.read_text() == "keep"
    assert _export(ro) == 2
    _one_line(capsys, "read-only")
    assert _export(ro, "--force") == 0 and "epidermis" in ro.read_text()
    assert stat.S_IMODE(os.stat(ro).st_mode) == 0o444
    for mode in (0o600, 0o640, 0o755):
        f = tmp_path / f"m{mode:o}"
        f.write_text("x")
        f.chmod(mode)
        atomic_write(f, _write())
        assert stat.S_IMODE(os.stat(f).st_mode) == mode


@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_new_files_follow_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        atomic_write(tmp_path / "new.csv", _write())
        PhaseDB.build(shipped_data_files(), out=tmp_path / "db.h5")
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(tmp_path / "new.csv").st_mode) == mode
    assert stat.S_IMODE(os.stat(tmp_path / "db.h5").st_mode) == mode


def test_cache_that_is_a_fifo_is_refused_not_waited_on(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PHASEDB_CACHE_DIR", str(tmp_path))
    os.mkfifo(default_database_path())
    assert main(["info"]) == 2
    _one_line(capsys, "is not a regular file")


def test_unwritable_cache_reuses_one_fallback_folder(tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("a file where the cache folder would go")
    monkeypatch.setenv("PHASEDB_CACHE_DIR", str(blocker / "cache"))
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr("tempfile.tempdir", str(scratch))
    paths = {PhaseDB.open().path for _ in range(3)}
    assert len(paths) == 1 and [p.name for p in scratch.iterdir()] == [f"phasedb-{os.getuid()}"]
    assert stat.S_IMODE(os.stat(scratch / f"phasedb-{os.getuid()}").st_mode) == 0o700


@pytest.mark.parametrize("sig, status, word", [(signal.SIGINT, 130, "interrupted"),
                                                (signal.SIGTERM, 143, "terminated")])
def test_signal_during_build_one_line_old_file_kept_no_temporary(tmp_path, monkeypatch, capsys,
                                                                 sig, status, word):
    import phasedb.measured.store as store

    out = tmp_path / "db.h5"
    PhaseDB.build(shipped_data_files(), out=out)
    before = out.read_bytes()
    real = store._write_h5

    def interrupted(tmp, contents):
        real(tmp, contents)
        os.kill(os.getpid(), sig)  # delivered here, half-way through the write

    monkeypatch.setattr(store, "_write_h5", interrupted)
    handler = signal.getsignal(signal.SIGTERM)
    assert main(["build", "--out", str(out)]) == status
    _one_line(capsys, word)
    assert out.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["db.h5"]
    assert signal.getsignal(signal.SIGTERM) is handler  # main() restored the handler
