"""Signals end every run: 130 on SIGINT, 143 on SIGTERM, within about a second, nothing
written; a signal whose first exception some code swallows still ends the run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from phasedb.cli import main

#: One HG layer: no database to open, so the process reaches the photon loop quickly.
SLAB = """
[[layers]]
thickness_mm = 1.0
n = 1.4
mu_a_per_mm = 0.1
mu_s_per_mm = 10.0
phase = "hg:0.9"
"""


class _Finalized:
    def __init__(self, sig):
        self.sig = sig

    def __del__(self):
        os.kill(os.getpid(), self.sig)
        for _ in range(1000):  # the handler runs at the next bytecode, inside __del__
            pass


@pytest.mark.parametrize("sig, status, word", [(signal.SIGINT, 130, "interrupted"),
                                                (signal.SIGTERM, 143, "terminated")])
@pytest.mark.parametrize("then_work", [True, False])
@pytest.mark.parametrize("where", ["except", "__del__"])
def test_a_swallowed_signal_still_ends_the_run(monkeypatch, capsys, sig, status, word, then_work,
                                               where):
    """As when it lands in a __del__ during numba's compilation ("Exception ignored"): the
    run still ends, and with one line, not the finalizer's report."""
    import phasedb.database.db as dbmod

    real = dbmod.PhaseDB.open
    worked = []

    def swallowing(*args, **kwargs):
        if where == "__del__":
            _Finalized(sig)  # dropped at once: Python reports its exception as unraisable
        else:
            try:
                os.kill(os.getpid(), sig)
                for _ in range(1000):  # the handler runs at the next bytecode
                    pass
            except BaseException:
                pass  # swallowed, as a finalizer's exception is
        if then_work:
            t0 = time.monotonic()
            while time.monotonic() - t0 < 1.0:  # the run goes on: the timer must stop it
                pass
            worked.append(time.monotonic() - t0)
        return real(*args, **kwargs)

    monkeypatch.setattr(dbmod.PhaseDB, "open", staticmethod(swallowing))
    assert main(["info"]) == status
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and word in err
    assert not worked  # stopped inside the second of work, not after it
    assert signal.getsignal(signal.SIGALRM) in (signal.SIG_DFL, signal.SIG_IGN, None) or \
        signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)


@pytest.mark.parametrize("sig, status, word", [(signal.SIGINT, 130, "interrupted"),
                                                (signal.SIGTERM, 143, "terminated")])
def test_an_error_left_by_a_signal_ends_the_run_as_the_stop(monkeypatch, capsys, sig, status,
                                                            word):
    """A signal inside numba's compiler can leave it half-built, so that the next use raises
    RuntimeError ("no compiled object yet"): that is the stop, in one line, not a bug."""
    import phasedb.database.db as dbmod

    def interrupted_then_broken(*args, **kwargs):
        try:
            os.kill(os.getpid(), sig)
            for _ in range(1000):  # the handler runs at the next bytecode
                pass
        except BaseException:
            pass  # swallowed where it landed
        raise RuntimeError("no compiled object yet for <Library '_grid_bin'>")

    monkeypatch.setattr(dbmod.PhaseDB, "open", staticmethod(interrupted_then_broken))
    assert main(["info"]) == status
    out, err = capsys.readouterr()
    assert out == "" and err.count("\n") == 1 and word in err and "Traceback" not in err


#: The executable, with PhaseDB.open replaced: the signal lands and is swallowed, then objects
#: it left half-built fail in their finalizers (as llvmlite's ObjectRef.__del__ does when
#: numba's compiler is cut short: "AttributeError: 'PipelineTuningOptions' object has no
#: attribute '_as_parameter_'"), one at once and one at exit.
_HALF_BUILT = """
import atexit, os, signal, sys
import phasedb.database.db as dbmod
sig = int(sys.argv.pop(1))
class HalfBuilt:
    def __del__(self):
        raise AttributeError("'PipelineTuningOptions' object has no attribute '_as_parameter_'")
def interrupted(*args, **kwargs):
    try:
        os.kill(os.getpid(), sig)
        for _ in range(1000):
            pass
    except BaseException:
        pass
    HalfBuilt()
    kept = [HalfBuilt()]
    atexit.register(kept.clear)
    raise RuntimeError("no compiled object yet")
dbmod.PhaseDB.open = staticmethod(interrupted)
from phasedb.cli import entry
entry()
"""


@pytest.mark.parametrize("sig, status, word", [(signal.SIGINT, 130, "interrupted"),
                                                (signal.SIGTERM, 143, "terminated")])
def test_finalizers_failing_after_a_signal_leave_the_one_line(sig, status, word):
    proc = subprocess.run([sys.executable, "-c", _HALF_BUILT, str(int(sig)), "info"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == status, proc.stderr
    assert proc.stderr.count("\n") == 1 and word in proc.stderr, proc.stderr


def test_an_error_without_a_signal_still_shows_its_traceback(monkeypatch):
    import phasedb.database.db as dbmod

    def broken(*args, **kwargs):
        raise RuntimeError("a bug")

    monkeypatch.setattr(dbmod.PhaseDB, "open", staticmethod(broken))
    with pytest.raises(RuntimeError, match="a bug"):
        main(["info"])


#: Runs the CLI with a line on stderr when the given runner step starts (test instrumentation).
_DRIVER = """
import sys
import phasedb.transport.runner as runner
step = sys.argv.pop(1)
real = getattr(runner, step)
def announced(*args, **kwargs):
    print(step, file=sys.stderr, flush=True)
    return real(*args, **kwargs)
setattr(runner, step, announced)
from phasedb.cli import entry
entry()
"""


def _signal_during(step, sig, tmp_path, env=None, after_s=0.5):
    """Start a 10**9-photon transport, signal it ``after_s`` after runner's ``step`` began;
    returns (exit status, seconds from the signal to the exit, stderr after the step)."""
    out = tmp_path / "r.h5"
    sample = tmp_path.parent / "slab.toml"
    sample.write_text(SLAB)
    proc = subprocess.Popen(
        [sys.executable, "-c", _DRIVER, step, "transport", str(sample), "--photons",
         "1000000000", "--threads", "2", "--no-progress", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        env={**os.environ, **(env or {})})
    try:
        line = proc.stderr.readline()  # blocks until the step starts (or the process ends)
        assert line.strip() == step, line + proc.communicate()[1]
        time.sleep(after_s)
        assert proc.poll() is None
        t0 = time.monotonic()
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=5)
        elapsed = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert not out.exists() and list(tmp_path.iterdir()) == []
    return proc.returncode, elapsed, err


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_billion_photon_transport_stops_within_two_seconds(tmp_path, sig, status):
    (tmp_path / "out").mkdir()
    code, elapsed, err = _signal_during("_run_threads", sig, tmp_path / "out")
    assert code == status and elapsed < 2.0 and err.count("\n") == 1, (code, elapsed, err)


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_during_numba_compilation_ends_the_run(tmp_path, sig, status):
    # an empty numba cache: the photon loop is compiled afresh when the signal lands
    (tmp_path / "out").mkdir()
    code, elapsed, err = _signal_during("_warm", sig, tmp_path / "out",
                                        env={"NUMBA_CACHE_DIR": str(tmp_path / "numba")},
                                        after_s=1.0)
    assert code == status and err.count("\n") == 1, (code, elapsed, err)
