"""A spectral render of a two-layer skin sheet with the ``"phasedb"`` plugin, band by band against the transport.

The sheet: stratum corneum (:data:`SKIN_LAYERS`, first) over epidermis, each layer a
homogeneous medium with the coefficients of the phantom sheets (:mod:`.sheets`:
``mu_s = 5``, ``mu_a = 0.05`` per length unit, index matched) and its own phase function,
the table set of :data:`SKIN_SCENE` (both tissues at 360-546 nm, the visible and near-UV
part of the data within Mitsuba's 360-830 nm) sampled per path wavelength by the plugin.
In Mitsuba the layers are bounded by ``null`` rectangles carrying their media
(``interior`` below, ``exterior`` above each face), wide enough (:data:`HALF_WIDTH`) that
no light spreading sideways reaches an edge.

The check (the phantom cross-check's method, :mod:`.crosscheck`): a collimated beam of
irradiance 1 enters the stratum corneum at normal incidence and an orthographic camera looks
at the epidermis's face at exit angle ``alpha``; by translation invariance the frame's mean
radiance is ``L(alpha) = T(alpha) / cos(alpha)``, with ``T(alpha)`` the transport's
transmitted fraction per steradian (scattered light; one exit-angle bin,
:data:`CHECK_EDGES_DEG`). Mitsuba renders the spectral bands :data:`BANDS_NM` at once into
a ``specfilm`` (one box-shaped response per band; a channel holds the integral of the
radiance over its band, divided here by the band's width). The transport traces the same two
layers at :data:`STRATA` wavelengths per band, one drawn uniformly in each equal part of the
band (stratified: the mean is an unbiased estimate of the band's mean radiance; its standard
error here is that of the runs at the drawn wavelengths), each layer scattering with exactly
the plugin's distribution at that wavelength
(:func:`phasedb.mitsuba.tables.blended_table`).

:func:`spectral_image` renders the same sheet back-lit by a checkerboard into an sRGB
image (``hdrfilm``: Mitsuba integrates the spectrum against the CIE matching functions;
above 546 nm, beyond the data, the plugin uses the 546 nm tables: ``extrapolate =
"clamp"``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ...foundation.errors import ParameterError
from ...transport import Layer, Sample, run
from .sheets import MU_A_PER_UNIT, MU_S_PER_UNIT, N_AMBIENT, N_SHEET

__all__ = ["SKIN_SCENE", "SKIN_LAYERS", "BANDS_NM", "STRATA", "CHECK_EDGES_DEG", "HALF_WIDTH",
           "skin_tables", "skin_media_scene", "BandComparison", "render_bands",
           "transport_bands", "compare_bands", "spectral_image", "band_table"]

#: The table set of the skin sheet: both tissues, 360-546 nm every 10 nm (and 546).
SKIN_SCENE = """
name = "spectral skin sheet"
wavelengths = [{wavelengths}]
accuracy = {{ cdf_error = 1e-3 }}
[tables]
method = "linear"
precision = "float32"
between = "auto"
[[materials]]
name = "stratum corneum"
tissue = "stratum_corneum"
[[materials]]
name = "epidermis"
tissue = "epidermis"
""".format(wavelengths=", ".join(f"{w:g}" for w in list(range(360, 546, 10)) + [546]))
#: The layers from the lit face: (material, thickness in length units).
SKIN_LAYERS = (("stratum corneum", 0.2), ("epidermis", 0.9))
#: The spectral bands compared (nm): the data's range within Mitsuba's.
BANDS_NM = ((360.0, 400.0), (400.0, 440.0), (440.0, 480.0), (480.0, 520.0), (520.0, 546.0))
#: Transport wavelengths per band (one per equal part).
STRATA = 4
#: The transport's exit-angle bin (deg), centred on the camera's angle.
CHECK_EDGES_DEG = (28.0, 32.0)
#: Half-width of the layers' faces (length units).
HALF_WIDTH = 40.0


def skin_tables(db=None):
    """The :class:`~phasedb.scene.tableset.TableSet` of :data:`SKIN_SCENE`."""
    from ...scene.build import build_tables
    from ...scene.scene import Scene

    return build_tables(Scene.from_toml(SKIN_SCENE, source="spectral skin sheet"), db)


def _media(tables_path) -> dict:
    sigma_t = MU_S_PER_UNIT + MU_A_PER_UNIT
    out = {}
    for i, (material, _) in enumerate(SKIN_LAYERS):
        out[f"layer{i}"] = {
            "type": "homogeneous", "sigma_t": sigma_t, "albedo": MU_S_PER_UNIT / sigma_t,
            "phase": {"type": "phasedb", "tables": str(tables_path), "material": material,
                      "extrapolate": "clamp"},
        }
    return out


def _faces(mi) -> dict:
    """The layers' faces, from the top (z = 0, the exit face) down; the beam enters the last."""
    if N_SHEET != N_AMBIENT:
        raise ParameterError("the spectral skin sheet is index matched (null faces); "
                             f"N_SHEET = {N_SHEET} differs from N_AMBIENT = {N_AMBIENT}")
    T = mi.ScalarTransform4f
    # Top to bottom: epidermis (the last layer) then stratum corneum (the first, lit).
    order = list(range(len(SKIN_LAYERS)))[::-1]
    z, faces = 0.0, {}
    above = None
    for k, i in enumerate(order + [None]):
        face = {"type": "rectangle", "bsdf": {"type": "null"},
                "to_world": T().translate([0, 0, z]).scale(HALF_WIDTH)}
        if i is not None:
            face["interior"] = {"type": "ref", "id": f"layer{i}"}
        if above is not None:
            face["exterior"] = {"type": "ref", "id": f"layer{above}"}
        faces[f"face{k}"] = face
        if i is not None:
            z -= SKIN_LAYERS[i][1]
            above = i
    return faces


def skin_media_scene(tables_path, *, alpha_deg: float, resolution: int, spp: int) -> dict:
    """The band check's Mitsuba scene (spectral variant set): beam, sheet, orthographic camera."""
    import mitsuba as mi

    T = mi.ScalarTransform4f
    a = np.radians(alpha_deg)
    film = {"type": "specfilm", "width": int(resolution), "height": int(resolution),
            "rfilter": {"type": "box"}, "component_format": "float32"}
    for j, (lo, hi) in enumerate(BANDS_NM):
        film[f"band{j}"] = {"type": "spectrum", "value": [(lo, 1.0), (hi, 1.0)]}
    return {
        "type": "scene",
        "integrator": {"type": "volpath", "max_depth": -1},
        "sensor": {"type": "orthographic",
                   "to_world": T().look_at(origin=[10 * np.sin(a), 0, 10 * np.cos(a)],
                                           target=[0, 0, 0], up=[0, 1, 0]) @ T().scale([0.5, 0.5, 1.0]),
                   "film": film, "sampler": {"type": "independent", "sample_count": int(spp)}},
        **_media(tables_path),
        **_faces(mi),
        "beam": {"type": "directional", "direction": [0.0, 0.0, 1.0],
                 "irradiance": {"type": "spectrum", "value": 1.0}},
    }


def _spectral_variant(variant):
    from ...mitsuba import choose_variant, register

    name = variant or choose_variant("llvm_ad_spectral", "scalar_spectral")
    if variant:
        import mitsuba as mi

        mi.set_variant(variant)
    import mitsuba as mi

    if not mi.is_spectral:
        raise ParameterError(f"the spectral skin sheet needs a spectral variant, got {name}")
    register()
    return name


def render_bands(tables_path, *, alpha_deg: float = 30.0, resolution: int = 8, spp: int = 256,
                 seeds=(1, 2, 3, 4, 5, 6, 7, 8), variant=None):
    """Mitsuba's band radiances of the sheet: ``(mean, se)`` per band, the variant, seconds.

    Each seed is an independent render; the spread of their frame means gives the standard
    error (the pixels of one render are independent too).
    """
    import mitsuba as mi

    name = _spectral_variant(variant)
    scene = mi.load_dict(skin_media_scene(tables_path, alpha_deg=alpha_deg,
                                          resolution=resolution, spp=spp))
    width = np.array([hi - lo for lo, hi in BANDS_NM])
    t0 = time.perf_counter()
    means = []
    for s in seeds:
        img = np.array(mi.render(scene, seed=int(s)), dtype=np.float64)
        means.append(img[..., : len(BANDS_NM)].reshape(-1, len(BANDS_NM)).mean(axis=0) / width)
    means = np.array(means)
    se = means.std(axis=0, ddof=1) / np.sqrt(len(seeds))
    return means.mean(axis=0), se, name, time.perf_counter() - t0


def transport_bands(tableset, *, alpha_deg: float = 30.0, photons: int = 400_000, seed: int = 0,
                    threads=None):
    """The transport's band radiances ``(mean, se)`` with the plugin's distributions.

    ``photons`` per transport run (:data:`STRATA` runs per band).
    """
    from ...mitsuba.tables import blended_table

    rng = np.random.default_rng(seed)
    lo_e, hi_e = np.radians(CHECK_EDGES_DEG)
    per_l = 1.0 / (2.0 * np.pi * (np.cos(lo_e) - np.cos(hi_e)) * np.cos(np.radians(alpha_deg)))
    means, ses = [], []
    for b, (lo, hi) in enumerate(BANDS_NM):
        edges = np.linspace(lo, hi, STRATA + 1)
        wl = edges[:-1] + rng.random(STRATA) * np.diff(edges)
        v, var = [], []
        for k, w in enumerate(wl):
            layers = [Layer(d, N_SHEET, MU_A_PER_UNIT, MU_S_PER_UNIT, blended_table(tableset, m, w))
                      for m, d in SKIN_LAYERS]
            res = run(Sample(layers, n_above=N_AMBIENT, n_below=N_AMBIENT,
                             angle_edges_deg=CHECK_EDGES_DEG),
                      photons=photons, seed=seed * 1000 + b * 10 + k, threads=threads)
            est, se = res.estimate("t_angle")
            v.append(float(est[0, 0]) * per_l)
            var.append((float(se[0, 0]) * per_l) ** 2)
        means.append(np.mean(v))
        ses.append(np.sqrt(np.sum(var)) / STRATA)
    return np.array(means), np.array(ses)


@dataclass
class BandComparison:
    """Mitsuba's and the transport's radiance per band, with standard errors."""

    bands_nm: tuple
    alpha_deg: float
    mitsuba: np.ndarray
    mitsuba_se: np.ndarray
    transport: np.ndarray
    transport_se: np.ndarray
    variant: str
    seconds: float

    @property
    def z(self) -> np.ndarray:
        return (self.mitsuba - self.transport) / np.hypot(self.mitsuba_se, self.transport_se)

    def to_dict(self) -> dict:
        return {"bands_nm": [list(b) for b in self.bands_nm], "alpha_deg": self.alpha_deg,
                "mitsuba": self.mitsuba.tolist(), "mitsuba_se": self.mitsuba_se.tolist(),
                "transport": self.transport.tolist(), "transport_se": self.transport_se.tolist(),
                "z": self.z.tolist(), "variant": self.variant, "render_seconds": self.seconds}


def compare_bands(tables_path, tableset, *, alpha_deg: float = 30.0, resolution: int = 8,
                  spp: int = 256, passes: int = 8, photons: int = 400_000, seed: int = 0,
                  variant=None, threads=None) -> BandComparison:
    """Render the bands and trace them; see the module docstring."""
    seeds = [int(seed) * 1000 + p + 1 for p in range(int(passes))]
    m, mse, name, sec = render_bands(tables_path, alpha_deg=alpha_deg, resolution=resolution,
                                     spp=spp, seeds=seeds, variant=variant)
    t, tse = transport_bands(tableset, alpha_deg=alpha_deg, photons=photons, seed=seed,
                             threads=threads)
    return BandComparison(BANDS_NM, float(alpha_deg), m, mse, t, tse, name, sec)


def band_table(c: BandComparison) -> str:
    """The comparison as a plain-text table (one row per band)."""
    rows = [f"radiance L({c.alpha_deg:g} deg) per unit irradiance, band mean ({c.variant})",
            f"{'band nm':<12}{'Mitsuba':>20}{'transport':>20}{'z':>7}"]
    for (lo, hi), a, ase, b, bse, z in zip(c.bands_nm, c.mitsuba, c.mitsuba_se, c.transport,
                                           c.transport_se, c.z):
        rows.append(f"{f'{lo:g}-{hi:g}':<12}{f'{a:.5f} +- {ase:.5f}':>20}"
                    f"{f'{b:.5f} +- {bse:.5f}':>20}{z:>7.2f}")
    return "\n".join(rows)


def spectral_image(tables_path, *, resolution: int = 128, spp: int = 64, seed: int = 1,
                   variant=None):
    """The sheet over a back-lit checkerboard, spectral, as an sRGB image.

    Returns
    -------
    (ndarray of uint8, shape (H, W, 3), str)
        The 8-bit sRGB pixels and the variant.
    """
    import mitsuba as mi

    name = _spectral_variant(variant)
    T = mi.ScalarTransform4f
    depth = sum(d for _, d in SKIN_LAYERS)
    checks = {"type": "checkerboard", "color0": {"type": "spectrum", "value": 0.0},
              "color1": {"type": "spectrum", "value": 1.0},
              "to_uv": mi.ScalarTransform3f().scale([2.0, 2.0])}
    scene = mi.load_dict({
        "type": "scene",
        "integrator": {"type": "volpath", "max_depth": -1},
        "sensor": {"type": "perspective", "fov": 30.0,
                   "to_world": T().look_at(origin=[0, 0, 9], target=[0, 0, 0], up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": int(resolution), "height": int(resolution),
                            "rfilter": {"type": "box"}, "pixel_format": "rgb"},
                   "sampler": {"type": "independent", "sample_count": int(spp)}},
        **_media(tables_path),
        **_faces(mi),
        "light": {"type": "rectangle",
                  "to_world": T().translate([0, 0, -depth - 0.25]).scale(1.5),
                  "emitter": {"type": "area", "radiance": checks}},
    })
    img = mi.render(scene, seed=int(seed))
    bmp = mi.Bitmap(img).convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.UInt8, srgb_gamma=True)
    return np.array(bmp), name


def report_subsection(db, figure, *, seed: int = 0):
    """The report's spectral sheet: the sRGB image and the band table, in Markdown.

    ``figure(fig, name, caption)`` saves a matplotlib figure and returns its Markdown (the
    report's). Returns ``(markdown, results dict)``. In a scalar variant (no LLVM >= 16) the
    image and the samples are smaller: the phase function runs in Python there.
    """
    import tempfile
    from pathlib import Path

    import matplotlib.pyplot as plt

    from ...mitsuba import choose_variant

    variant = choose_variant("llvm_ad_spectral", "scalar_spectral")
    jit = not variant.startswith("scalar")
    ts = skin_tables(db)
    with tempfile.TemporaryDirectory() as tmp:
        path = ts.save(Path(tmp) / "skin_sheet.h5")
        img, _ = spectral_image(path, resolution=96 if jit else 32, spp=64 if jit else 8,
                                seed=seed + 1, variant=variant)
        c = compare_bands(path, ts, resolution=8 if jit else 4, spp=256 if jit else 32,
                          passes=8, photons=100_000, seed=seed, variant=variant)
    fig, ax = plt.subplots(figsize=(3.2, 3.2))
    ax.imshow(img)
    ax.set_axis_off()
    (m0, d0), (m1, d1) = SKIN_LAYERS
    caption = (f"Spectral render ({variant}) of {m0} ({d0:g}) over {m1} ({d1:g} length units), "
               "back-lit by a checkerboard, each layer's measured profile per wavelength "
               "(the phasedb phase function)")
    rows = "".join(f"| {lo:g}-{hi:g} | {a:.4f} +- {ase:.4f} | {b:.4f} +- {bse:.4f} | {z:.2f} |\n"
                   for (lo, hi), a, ase, b, bse, z in zip(c.bands_nm, c.mitsuba, c.mitsuba_se,
                                                          c.transport, c.transport_se, c.z))
    text = (
        "\n### A spectral sheet with the phasedb phase function\n\n"
        f"Two layers, {m0} ({d0:g} length units) over {m1} ({d1:g}), the coefficients above, "
        "each scattering with its measured profile at every path's own wavelengths: Mitsuba's "
        "spectral variant with phasedb's `phasedb` phase function over the table set of both "
        "tissues at 360-546 nm (docs/method.md, section 8.1). Below the image, the radiance the "
        f"sheet transmits at {c.alpha_deg:g} degrees under a collimated beam, per spectral band, "
        "rendered and traced by the transport with the same distributions (z: difference over "
        f"its standard error; largest |z| {np.max(np.abs(c.z)):.2f}).\n\n"
        + figure(fig, "phantom_spectral_skin", caption) + "\n"
        "| band (nm) | Mitsuba | transport | z |\n|---|---|---|---|\n" + rows
    )
    return text, c.to_dict()
