"""The package's architecture, enforced: subpackages in layers, no import up a layer, no
import of another module's private name, no import cycles.

A module may import the foundation, any lower layer, and its own subpackage; never a higher
layer or a peer of its own layer. ``phasedb/__init__.py`` (the public API, which re-exports)
and ``from phasedb import __version__`` are the only exceptions.
"""

from __future__ import annotations

import ast
import pkgutil
from pathlib import Path

import pytest

import phasedb

ROOT = Path(phasedb.__file__).resolve().parent

#: Layer of each top-level part of the package (lower numbers lie below).
LAYERS = {
    "foundation": 0,
    "measured": 1,
    "phase": 2,
    "spectral": 3,
    "database": 4,
    "scene": 5,
    "export": 6, "transport": 6, "mitsuba": 6,
    "deconvolve": 6.5,  # inverts the transport: above it, below the validation that uses it
    "validation": 7,
    "bench": 7.5,  # times every layer side by side; only the CLI imports it
    "cli": 8,
}
FOUNDATION = {"foundation"}


def _modules():
    """(dotted name, path) of every module below phasedb, the package's __init__ excepted."""
    out = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        parts = rel.parts
        if parts == ("__init__",):
            continue
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out.append(("phasedb." + ".".join(parts), path))
    return out


def _imports(name: str, path: Path):
    """(imported module, imported names, line) for every phasedb import in the file."""
    is_pkg = path.name == "__init__.py"
    package = name if is_pkg else name.rpartition(".")[0]
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod == "phasedb" or mod.startswith("phasedb."):
                yield mod, [a.name for a in node.names], node.lineno
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("phasedb."):
                    yield a.name, [], node.lineno


def _part(mod: str) -> str:
    return mod.split(".")[1]


MODULES = _modules()


def test_the_top_level_holds_subpackages_the_benchmarks_and_the_cli():
    top = {m.name for m in pkgutil.iter_modules(phasedb.__path__)}
    assert top <= set(LAYERS), f"top-level parts without a layer: {sorted(top - set(LAYERS))}"
    assert {"measured", "phase", "spectral", "database", "scene", "export", "validation"} <= top
    for m in pkgutil.iter_modules(phasedb.__path__):
        if not m.ispkg:
            assert m.name in {"bench", "cli"}, m.name


def test_every_subpackage_says_what_lives_there():
    for m in pkgutil.iter_modules(phasedb.__path__):
        if m.ispkg:
            doc = ast.get_docstring(ast.parse((ROOT / m.name / "__init__.py").read_text()))
            assert doc and len(doc) > 100, f"phasedb.{m.name} has no docstring of its own"


@pytest.mark.parametrize("name,path", MODULES, ids=[m for m, _ in MODULES])
def test_no_import_runs_up_a_layer_or_sideways(name, path):
    mine = _part(name)
    for mod, names, line in _imports(name, path):
        if mod == "phasedb":
            assert names == ["__version__"], f"{path}:{line} imports {names} from phasedb"
            continue
        theirs = _part(mod)
        if theirs == mine or (theirs in FOUNDATION and mine in FOUNDATION):
            continue  # within a subpackage, or the foundation among itself
        assert LAYERS[theirs] < LAYERS[mine], (
            f"{path}:{line}: {name} (layer {LAYERS[mine]}, {mine}) imports {mod} "
            f"(layer {LAYERS[theirs]}, {theirs})"
        )


@pytest.mark.parametrize("name,path", MODULES, ids=[m for m, _ in MODULES])
def test_no_module_imports_another_modules_private_name(name, path):
    for mod, names, line in _imports(name, path):
        private = [n for n in names if n.startswith("_") and n != "__version__"]
        assert not private, f"{path}:{line} imports private {private} from {mod}"


def test_no_import_cycles():
    known = {m for m, _ in MODULES}
    graph = {}
    for name, path in MODULES:
        deps = set()
        for mod, names, _ in _imports(name, path):
            for target in [mod] + [f"{mod}.{n}" for n in names]:
                if target in known and target != name:
                    deps.add(target)
        graph[name] = deps
    state = {}

    def visit(node, stack):
        state[node] = "open"
        for dep in sorted(graph[node]):
            if state.get(dep) == "open":
                cycle = stack[stack.index(dep):] + [dep]
                pytest.fail("import cycle: " + " -> ".join(cycle))
            if dep not in state:
                visit(dep, stack + [dep])
        state[node] = "done"

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])


def test_the_layer_check_would_catch_an_import_up(tmp_path):
    """The checker itself: a measured module importing the scene layer is found."""
    bad = tmp_path / "bad.py"
    bad.write_text("from ..scene.scene import Scene\n")
    found = list(_imports("phasedb.measured.bad", bad))
    assert found == [("phasedb.scene.scene", ["Scene"], 1)]
    assert LAYERS[_part(found[0][0])] > LAYERS["measured"]


def test_numba_is_required_and_described_as_required():
    """pyproject lists numba as a dependency (not an extra) and its comment says so."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        import tomli as tomllib

    text = (ROOT.parent / "pyproject.toml").read_text()
    proj = tomllib.loads(text)["project"]
    assert any(d.startswith("numba") for d in proj["dependencies"])
    assert not any(d.startswith("numba") for e in proj["optional-dependencies"].values() for d in e)
    assert "A required dependency" in text
    assert "falls back to numpy" not in text


def test_the_installed_package_imports_no_test_only_library():
    """mpmath and hypothesis serve the tests (tests/support/); no module of the package imports
    them, not even inside a function."""
    for name, path in MODULES + [("phasedb", ROOT / "__init__.py")]:
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            mods = ([a.name for a in node.names] if isinstance(node, ast.Import)
                    else [node.module or ""] if isinstance(node, ast.ImportFrom) and not node.level
                    else [])
            for mod in mods:
                assert mod.split(".")[0] not in ("mpmath", "hypothesis"), (
                    f"{path}:{node.lineno} imports {mod}")
