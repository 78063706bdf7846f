"""The two-material scene the table-set tests build (stratum corneum and epidermis, the
latter clamped at its wavelength ends), with every table setting a parameter."""

from __future__ import annotations

from phasedb.scene.scene import Scene

SCENE = """
name = "small"
wavelengths = [{wl}]
accuracy = {{ {acc} }}
tables = {{ method = "{method}", precision = "{precision}", between = "{between}" }}
[[materials]]
name = "sc"
tissue = "stratum_corneum"
[[materials]]
name = "epi"
tissue = "epidermis"
extrapolate = "clamp"
"""


def small_scene(wl="280, 302, 400, 436", acc="cdf_error = 1e-3", method="linear",
                precision="float32", between="auto") -> Scene:
    """The scene at built wavelengths ``wl`` (nm, comma-separated) and the given settings."""
    return Scene.from_toml(SCENE.format(wl=wl, acc=acc, method=method, precision=precision,
                                        between=between), source="small.toml")
