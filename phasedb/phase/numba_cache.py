"""Keeping numba's on-disk cache true to the sources a compiled module compiles in.

numba's ``cache=True`` keys a compiled function on its own source file only, so a module
whose functions compile in steps from other files (the core's polar step, the families'
steps; the batches, the polar step; the photon loop, the core) would keep the old steps after
a change there alone. :func:`compiled_in_sources` finds those files from the module's own
imports (every phasedb module it imports, and theirs in turn: jitted callees and the
constants numba freezes into the compiled code alike), :func:`drop_stale_numba_cache` keeps a
fingerprint of them beside the cache and deletes the module's cached functions when it
changes, and :func:`drop_stale_module_cache` does both for an imported module (each compiled
module calls it at import, before numba loads anything from its cache). No numba is imported
here.
"""

from __future__ import annotations

import ast
import hashlib
from pathlib import Path

__all__ = ["compiled_in_sources", "drop_stale_module_cache", "drop_stale_numba_cache",
           "module_cache_folder"]

#: The package whose modules count as compiled-in sources (imports of anything else, numpy
#: or numba, are the installed libraries' business).
_PACKAGE = "phasedb"
_ROOT = Path(__file__).resolve().parents[1]  # the phasedb package folder


def _module_file(dotted: str) -> Path | None:
    """The file of the phasedb module ``dotted`` (a module or a package), or None."""
    parts = dotted.split(".")
    if parts[0] != _PACKAGE:
        return None
    base = _ROOT.joinpath(*parts[1:])
    for f in (base.with_suffix(".py"), base / "__init__.py"):
        if f.is_file():
            return f
    return None


def _imported_files(module_file: Path) -> set[Path]:
    """The phasedb files a module's top-level imports name (relative or absolute)."""
    module_file = Path(module_file).resolve()
    rel = module_file.relative_to(_ROOT.parent).with_suffix("")
    package = list(rel.parts[:-1])  # the package a relative import starts from
    found: set[Path] = set()
    for node in ast.parse(module_file.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[:len(package) - node.level + 1]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            # ``from . import x`` imports modules x; ``from .m import f`` imports from m
            names = [stem] + [f"{stem}.{alias.name}" for alias in node.names]
        else:
            continue
        for name in names:
            f = _module_file(name)
            if f is not None and f != module_file:
                found.add(f)
    return found


def compiled_in_sources(module_file) -> list[Path]:
    """The phasedb files whose change must drop ``module_file``'s numba cache.

    Every phasedb module the module imports at its top level, and theirs in turn: numba
    compiles a jitted callee into its caller and freezes the global constants it reads
    (a packed kind, a table's layout), so a change in any of them changes the compiled code
    while the module's own file stays the same. Sorted; the module itself left out.

    Parameters
    ----------
    module_file : path-like
        A module of the phasedb package.
    """
    start = Path(module_file).resolve()
    seen: set[Path] = set()
    todo = [start]
    while todo:
        for f in _imported_files(todo.pop()):
            if f not in seen and f != start:
                seen.add(f)
                todo.append(f)
    return sorted(seen)


def drop_stale_numba_cache(module_file, cache_path, sources, stamp_name: str) -> bool:
    """Delete a module's numba cache when source files it compiles in have changed.

    numba's ``cache=True`` keys a compiled function on its own source file only, so a module
    whose functions compile in steps from other files keeps the old steps after a change
    there alone. The SHA-256 of ``sources`` is kept beside the cache as ``stamp_name``; when
    it differs, the module's cached functions (``<stem>.*.nbi``, ``.nbc``) are deleted and
    numba compiles them afresh. Returns True if they were dropped; a cache folder that cannot
    be written is left to numba.

    Parameters
    ----------
    module_file : path-like
        The module whose cache it is (its stem names the cache files).
    cache_path : path-like or None
        The module's numba cache folder (``fn._cache._cache_path`` of one of its functions).
    sources : sequence of path-like
        The files whose change must drop the cache.
    stamp_name : str
        File name of the fingerprint, in the cache folder.
    """
    try:
        digest = hashlib.sha256(b"".join(Path(f).read_bytes() for f in sources)).hexdigest()
        folder = Path(cache_path)
        stamp = folder / stamp_name
        if stamp.is_file() and stamp.read_text() == digest:
            return False
        stem = Path(module_file).stem
        for f in list(folder.glob(f"{stem}.*.nbi")) + list(folder.glob(f"{stem}.*.nbc")):
            f.unlink()
        folder.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
        return True
    except (OSError, TypeError):  # read-only install, or no cache folder: numba decides
        return False


def drop_stale_module_cache(module, folder=None) -> bool:
    """Drop an imported compiled module's numba cache if a file it compiles in has changed.

    The files are :func:`compiled_in_sources` of the module; their fingerprint is kept in the
    module's cache folder as ``<stem>.compiled-in.sha256``. Call it at the end of the module
    (``drop_stale_module_cache(sys.modules[__name__])``), before any of its functions runs.
    Returns True if the cache was dropped.

    Parameters
    ----------
    module : module
        A module holding numba functions compiled with ``cache=True``.
    folder : path-like, optional
        The cache folder (default: where numba caches the module's functions); for tests.
    """
    if folder is None:
        folder = module_cache_folder(module)
        if folder is None:  # no cached function, or another numba: numba decides
            return False
    sources = compiled_in_sources(module.__file__)
    if not sources:
        return False
    stem = Path(module.__file__).stem
    return drop_stale_numba_cache(module.__file__, folder, sources,
                                  f"{stem}.compiled-in.sha256")


def module_cache_folder(module):
    """Where numba caches ``module``'s functions (None if it has no cached function)."""
    for value in vars(module).values():
        py_func = getattr(value, "py_func", None)
        if py_func is not None and py_func.__module__ == module.__name__:
            try:
                return value._cache._cache_path
            except AttributeError:  # another numba's dispatcher
                return None
    return None
