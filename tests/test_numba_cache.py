"""numba's disk cache kept true to every file a compiled module compiles in.

numba keys a cached function on its own file only; a caller compiled with a callee from
another file (or a constant imported from one) keeps the old code after a change there
alone. Each compiled module of phasedb drops its cache at import when such a file changed
(phasedb.phase.numba_cache); these tests check that the files it watches are all the files
its jitted functions reach, and that a changed callee file does recompile its caller.
"""

from __future__ import annotations

import hashlib
import importlib
import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("numba")

import phasedb  # noqa: E402
from phasedb.phase.numba_cache import compiled_in_sources, module_cache_folder  # noqa: E402

ROOT = Path(phasedb.__file__).resolve().parent


def _compiled_modules():
    """Dotted names of the phasedb modules that cache numba functions."""
    names = []
    for f in sorted(ROOT.rglob("*.py")):
        if re.search(r"@njit\([^)]*cache=True", f.read_text(encoding="utf-8")):
            rel = f.relative_to(ROOT.parent).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            names.append(".".join(parts))
    return names


def _callee_files(module):
    """Files of the jitted functions that ``module``'s jitted functions reach, transitively
    (read from their bytecode: the names they load, resolved in their module)."""
    seen_fns, files = set(), set()
    todo = [v for v in vars(module).values()
            if getattr(v, "py_func", None) is not None and v.py_func.__module__ == module.__name__]
    while todo:
        fn = todo.pop()
        if id(fn) in seen_fns:
            continue
        seen_fns.add(id(fn))
        files.add(Path(sys.modules[fn.py_func.__module__].__file__).resolve())
        codes = [fn.py_func.__code__]
        while codes:
            code = codes.pop()
            codes.extend(c for c in code.co_consts if hasattr(c, "co_names"))
            for name in code.co_names:
                value = fn.py_func.__globals__.get(name)
                if getattr(value, "py_func", None) is not None:
                    todo.append(value)
    files.discard(Path(module.__file__).resolve())
    return files


def test_the_compiled_modules_are_found():
    found = _compiled_modules()
    for name in ("phasedb.phase.kernels.polar", "phasedb.phase.kernels.batch",
                 "phasedb.phase.kernels.tableset", "phasedb.phase.family_kernels"):
        assert name in found


@pytest.mark.parametrize("name", _compiled_modules())
def test_every_jitted_callee_is_watched(name):
    """The watched files hold every jitted callee's file (read from the bytecode,
    independently of the import scan that chooses the files)."""
    module = importlib.import_module(name)
    callees = _callee_files(module)
    sources = set(compiled_in_sources(module.__file__))
    assert callees <= sources, f"{name}: callees in {callees - sources} not watched"


def test_every_compiled_module_fingerprints_its_sources_at_import(tmp_path):
    """Imported with an empty numba cache, each compiled module that compiles in other files
    leaves their fingerprint in its cache folder: it runs the drop before any use."""
    names = [n for n in _compiled_modules()
             if compiled_in_sources(importlib.import_module(n).__file__)]
    assert "phasedb.transport.photon_loop" in names and "phasedb.phase.kernels.batch" in names
    code = textwrap.dedent("""
        import hashlib, importlib, json, sys
        from pathlib import Path
        from phasedb.phase.numba_cache import compiled_in_sources, module_cache_folder
        report = {}
        for name in sys.argv[1:]:
            module = importlib.import_module(name)
            sources = compiled_in_sources(module.__file__)
            stamp = (Path(module_cache_folder(module))
                     / (Path(module.__file__).stem + ".compiled-in.sha256"))
            digest = hashlib.sha256(b"".join(Path(f).read_bytes() for f in sources)).hexdigest()
            report[name] = stamp.is_file() and stamp.read_text() == digest
        print(json.dumps(report))
        """)
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path))
    out = subprocess.run([sys.executable, "-c", code, *names], env=env, capture_output=True,
                         text=True, check=True)
    report = json.loads(out.stdout)
    assert report == {n: True for n in names}


def test_a_changed_callee_file_recompiles_its_caller(tmp_path):
    """A toy package: ``caller`` (which drops its stale cache) and ``bare`` (which does not)
    both compile in ``callee.step``. After the callee's file alone changes, numba's own cache
    keeps the old step for ``bare``, and ``caller`` compiles the new one."""
    pkg = tmp_path / "phasedb"
    (pkg / "phase").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "phase" / "__init__.py").write_text("")
    (pkg / "phase" / "numba_cache.py").write_text(
        (ROOT / "phase" / "numba_cache.py").read_text(encoding="utf-8"))
    callee = pkg / "callee.py"
    callee.write_text("from numba import njit\n\n@njit(cache=True)\ndef step():\n    return 1\n")
    body = textwrap.dedent("""
        from numba import njit

        from .callee import step


        @njit(cache=True)
        def run():
            return step() * 10
        """)
    (pkg / "bare.py").write_text(body)
    (pkg / "caller.py").write_text(body + textwrap.dedent("""

        import sys

        from .phase.numba_cache import drop_stale_module_cache

        drop_stale_module_cache(sys.modules[__name__])
        """))
    env = dict(os.environ, PYTHONPATH=str(tmp_path), NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    code = "from phasedb import bare, caller; print(bare.run(), caller.run())"

    def outputs():
        out = subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path,
                             capture_output=True, text=True, check=True)
        return out.stdout.split()

    assert outputs() == ["10", "10"]  # compiled and cached
    callee.write_text(callee.read_text().replace("return 1", "return 2"))
    assert outputs() == ["10", "20"]  # bare kept the stale step; caller recompiled
