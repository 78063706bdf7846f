"""Importing Mitsuba 3 and choosing a variant: the ``[mitsuba]`` extra and the LLVM guard.

Mitsuba's ``llvm_*`` variants compile their kernels with the LLVM library Dr.Jit loads at
start-up (``DRJIT_LIBLLVM_PATH`` names one; else it searches the system). With LLVM 14 or
15, kernel compilation aborts the whole process (``LLVM ERROR: Cannot select ... fmaximum``,
exit status 134), long after the variant was set. So every place phasedb picks an llvm
variant asks :func:`llvm_ready` first, which reads the version Dr.Jit loaded
(``drjit.detail.llvm_version()``, before any kernel is compiled) and falls back to the
scalar variant with one line saying why and how to get LLVM >= 16.
"""

from __future__ import annotations

import sys

from ..foundation.errors import MissingDependencyError

__all__ = ["MIN_LLVM", "import_mitsuba", "llvm_version", "llvm_ready", "choose_variant",
           "LLVM_HINT", "say_once"]

#: The oldest LLVM whose kernels Dr.Jit compiles without aborting.
MIN_LLVM = (16,)

#: How to get a usable LLVM (the fallback line ends with it).
LLVM_HINT = ("install LLVM >= 16 (e.g. Debian's libllvm19) and point DRJIT_LIBLLVM_PATH at "
             "it, e.g. /usr/lib/x86_64-linux-gnu/libLLVM-19.so")


_SAID: set = set()


def say_once(line: str, stream=None) -> None:
    """Print ``line`` to ``stream`` (default stderr) the first time this process says it."""
    if line not in _SAID:
        _SAID.add(line)
        print(line, file=stream or sys.stderr)


def import_mitsuba():
    """``(mitsuba, drjit)``, or the one-line error naming the ``[mitsuba]`` extra."""
    try:
        import drjit as dr
        import mitsuba as mi
    except ImportError:
        raise MissingDependencyError(
            "this needs Mitsuba 3: pip install 'phasedb[mitsuba]' (or mitsuba>=3.5)"
        ) from None
    return mi, dr


def llvm_version():
    """The LLVM version Dr.Jit loaded, as a tuple, or None when it has no LLVM backend."""
    _, dr = import_mitsuba()
    if not dr.has_backend(dr.JitBackend.LLVM):
        return None
    return tuple(int(v) for v in dr.detail.llvm_version())


def llvm_ready():
    """``(True, "")`` when the llvm variants can compile kernels, else ``(False, why)``."""
    v = llvm_version()
    if v is None:
        return False, f"Dr.Jit found no LLVM library; {LLVM_HINT}"
    if v < MIN_LLVM:
        shown = ".".join(str(x) for x in v)
        return False, (f"Dr.Jit loaded LLVM {shown}, whose kernel compilation aborts the "
                       f"process (it needs LLVM >= {MIN_LLVM[0]}); {LLVM_HINT}")
    return True, ""


def choose_variant(preferred, fallback, *, quiet: bool = False, stream=None) -> str:
    """Set and return ``preferred`` unless it is an llvm variant that cannot run, else ``fallback``.

    Parameters
    ----------
    preferred, fallback : str
        Mitsuba variant names (``fallback`` a scalar one).
    quiet : bool
        Print nothing on the fallback (the caller reports it); else one line, once per
        process.
    stream : file, optional
        Where the one line goes (default ``sys.stderr``).

    Returns
    -------
    str
        The variant set.
    """
    mi, _ = import_mitsuba()
    name = preferred
    if preferred.startswith("llvm"):
        ok, why = llvm_ready()
        if not ok:
            name = fallback
            if not quiet:
                say_once(f"phasedb: using Mitsuba's {fallback} instead of {preferred}: {why}",
                         stream)
    if name not in mi.variants():
        from ..foundation.errors import ParameterError

        raise ParameterError(f"Mitsuba variant {name!r} is not in this build; it has "
                             f"{', '.join(mi.variants())}")
    mi.set_variant(name)
    return name
