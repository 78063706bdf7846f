"""The phantom sheets rendered by Mitsuba 3: ``volpath``, ``tabphase`` from phasedb against ``hg``.

Scene (length units; :mod:`.sheets` has the coefficients): a square sheet 4 x 4 wide and
``d`` thick, its front face at ``z = 0``, filled with a ``homogeneous`` medium
(``sigma_t = mu_s + mu_a``, ``albedo = mu_s / sigma_t``) behind ``null`` faces (index
matched; ``dielectric`` faces when :data:`~.sheets.N_SHEET` differs from the ambient index);
a perspective camera at ``z = 9`` looking at the
sheet's centre (field of view 30 deg, so the sheet fills 83 % of the frame); nothing else
in the scene (black background). Two lightings (:data:`VIEWS`):

``"back"``   a 3 x 3 area light behind the sheet (0.25 behind its back face, facing it),
             emitting a 4 x 4 checkerboard (radiance 1 and 0): what shows through the
             sheet, sharp where light crosses unscattered and blurred by scattering;
``"front"``  a 16 x 16 area light of radiance 1 behind the camera (at z = 14, facing the
             sheet; outside the camera's view), lighting the sheet from directions up to
             about 40 deg off its normal: the light the sheet scatters back. A broad light
             keeps the renders of strongly forward-scattering media from being all fireflies
             (a light that subtends little is reached by next-event estimation only when it
             lies in the forward lobe of the path's direction).

Mitsuba's ``tabphase`` reads its values as a function of the cosine between the incoming
and outgoing directions with ``cos theta = 1`` forward (``src/phase/tabphase.cpp``:
``eval_pdf`` evaluates the table at ``-dot(wo, mi.wi)``, ``mi.wi`` pointing back along the
ray), which is the order of :func:`phasedb.export.mitsuba.mitsuba_values`; ``hg`` with
``g > 0`` is forward scattering in the same sense. Both are checked by the tests.

Every render is ``passes`` independent renders (seeds from :func:`~.sheets.sheet_seed`) averaged;
their spread gives each pixel's standard error, and that of any mean over pixels. The
three phase functions of one sheet share their seeds (common random numbers), which keeps
the difference images' noise small; the passes stay independent of each other.

Variant: ``llvm_ad_mono`` where Dr.Jit finds an LLVM library of version 16 or later (set
``DRJIT_LIBLLVM_PATH`` to point at one, e.g. ``libLLVM.so.19.1``), else ``scalar_rgb`` (no
LLVM needed; with LLVM 14 or 15 loaded the llvm variants would abort the process at their
first kernel, so :func:`select_variant` checks the version first and says so in one line); both
give the same image up to Monte Carlo noise, which the tests check through the passes.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ...foundation.errors import ParameterError
from ...export.formats import export_profile
from .sheets import MU_A_PER_UNIT, MU_S_PER_UNIT, N_AMBIENT, N_SHEET

__all__ = [
    "VIEWS",
    "VARIANTS",
    "DEFAULT_RESOLUTION",
    "DEFAULT_SPP",
    "DEFAULT_PASSES",
    "RenderUnavailable",
    "mitsuba_available",
    "select_variant",
    "phase_plugin",
    "sheet_scene",
    "RenderedSheet",
    "render_sheet",
    "mean_difference",
    "radiance_scene",
    "render_radiance",
    "single_scattering_radiance",
]

VIEWS = ("back", "front")
#: Variants tried in order: one colour channel on LLVM, else the scalar RGB build.
VARIANTS = ("llvm_ad_mono", "scalar_rgb")
DEFAULT_RESOLUTION = 128
DEFAULT_SPP = 32
DEFAULT_PASSES = 2

#: Sheet half-width, camera distance and field of view (length units, degrees).
SHEET_HALF_WIDTH = 2.0
CAMERA_Z = 9.0
FOV_DEG = 30.0
BACK_LIGHT_HALF_WIDTH = 1.5
BACK_LIGHT_GAP = 0.25
FRONT_LIGHT_Z = 14.0
FRONT_LIGHT_HALF_WIDTH = 8.0


class RenderUnavailable(ParameterError):
    """Mitsuba 3 is not installed (or no variant loads): the renders cannot be made."""


def mitsuba_available() -> bool:
    """Whether ``import mitsuba`` works (the optional ``phasedb[mitsuba]`` extra)."""
    try:
        import mitsuba  # noqa: F401
    except ImportError:
        return False
    return True


def select_variant(prefer=None) -> str:
    """Set and return the first Mitsuba variant of ``prefer`` (default :data:`VARIANTS`) that loads.

    Raises
    ------
    RenderUnavailable
        Without Mitsuba, or when none of the variants loads.
    """
    try:
        import mitsuba as mi
    except ImportError:
        raise RenderUnavailable(
            "the renders need Mitsuba 3: pip install 'phasedb[mitsuba]' (or mitsuba>=3.5)"
        ) from None
    from ...mitsuba.variants import llvm_ready, say_once

    tried, skipped = [], None
    for name in (VARIANTS if prefer is None else (prefer,) if isinstance(prefer, str) else prefer):
        if name not in mi.variants():
            tried.append(f"{name} (not built)")
            continue
        if name.startswith("llvm"):
            # Before setting it: with LLVM 14 or 15 the first kernel would abort the process.
            ok, why = llvm_ready()
            if not ok:
                tried.append(f"{name} ({why})")
                skipped = skipped or (name, why)
                continue
        try:
            mi.set_variant(name)
        except (ImportError, RuntimeError) as exc:
            tried.append(f"{name} ({str(exc).splitlines()[0][:80]})")
            continue
        if skipped:
            say_once(f"phasedb: rendering with Mitsuba's {name} instead of {skipped[0]}: {skipped[1]}")
        return name
    raise RenderUnavailable(
        f"no Mitsuba variant loads: {'; '.join(tried)}; install a build with scalar_rgb, or "
        "set DRJIT_LIBLLVM_PATH to an LLVM library for the llvm variants"
    )


def phase_plugin(phases, method: str) -> dict:
    """The Mitsuba phase-function dict of ``method`` for a :class:`~.sheets.SheetPhases`.

    ``"measured"`` is ``tabphase`` with the values of :func:`phasedb.export.export_profile`
    (format ``"mitsuba"``, its default 8001 values); ``"hg-fit-truncated"`` is ``tabphase``
    with the truncated HG's dual-cell averages on the same grid (:func:`truncated_values`);
    the HG methods are ``hg`` with their g.
    """
    if method == "measured":
        return {"type": "tabphase", "values": export_profile(phases.profile, "mitsuba").text}
    if method == "hg-fit-truncated":
        values = truncated_values(phases.g_fit, phases.profile.theta_max)
        return {"type": "tabphase", "values": ", ".join(f"{v:.9g}" for v in values)}
    g = phases.g(method)
    return {"type": "hg", "g": float(g)}


def truncated_values(g: float, theta_max: float, size: int = 8001) -> np.ndarray:
    """Mitsuba ``tabphase`` values (per steradian, ``cos theta`` from -1 to 1) of HG(g)
    truncated at ``theta_max`` (radians) and renormalised.

    Node ``j``'s value is the truncated HG's probability in its dual cell ``[mu_j - h/2,
    mu_j + h/2]`` over the cell's width and ``2 pi``, zero for the nodes at or beyond the
    cut (so no probability is interpolated past it), as the profile's own export starts.
    """
    from ...phase.truncated import TruncatedHG

    t = TruncatedHG(g, theta_max)
    mu = np.linspace(-1.0, 1.0, int(size))
    h = 2.0 / (size - 1)
    lo, hi = np.clip(mu - 0.5 * h, -1.0, 1.0), np.clip(mu + 0.5 * h, -1.0, 1.0)
    mass = t.cdf(np.arccos(lo)) - t.cdf(np.arccos(hi))
    values = np.maximum(mass / (hi - lo), 0.0) / (2.0 * np.pi)
    values[mu <= np.cos(theta_max)] = 0.0
    return values


def _film_and_sampler(resolution: int, spp: int, variant: str) -> dict:
    """The sensor's film (one channel on mono variants) and its independent sampler."""
    return {
        "film": {"type": "hdrfilm", "width": int(resolution), "height": int(resolution),
                 "rfilter": {"type": "box"},
                 "pixel_format": "luminance" if "mono" in variant else "rgb"},
        "sampler": {"type": "independent", "sample_count": int(spp)},
    }


def _sheet(phase: dict, thickness: float, half_width: float) -> dict:
    """The sheet: a box ``2 half_width`` wide, front face at z = 0, the homogeneous medium inside."""
    import mitsuba as mi

    d = float(thickness)
    sigma_t = MU_S_PER_UNIT + MU_A_PER_UNIT
    return {
        "type": "cube",
        "to_world": mi.ScalarTransform4f().translate([0, 0, -d / 2]).scale([half_width, half_width, d / 2]),
        # Index-matched faces are "null" (next-event estimation reaches the lights through
        # them); a mismatched sheet gets Fresnel faces.
        "bsdf": {"type": "null"} if N_SHEET == N_AMBIENT else
                {"type": "dielectric", "int_ior": N_SHEET, "ext_ior": N_AMBIENT},
        "interior": {"type": "homogeneous", "sigma_t": sigma_t, "albedo": MU_S_PER_UNIT / sigma_t,
                     "phase": phase},
    }


def _render_passes(scene_dict: dict, seeds, variant: str) -> RenderedSheet:
    """Load ``scene_dict`` and render it once per seed (one channel per pass)."""
    import mitsuba as mi

    from ...mitsuba import register

    register()  # the "phasedb" phase function, should the scene use it (this variant)
    scene = mi.load_dict(scene_dict)
    t0 = time.perf_counter()
    out = []
    for s in seeds:
        img = np.array(mi.render(scene, seed=int(s)), dtype=np.float64)
        out.append(img.mean(axis=2) if img.ndim == 3 else img)
    return RenderedSheet(np.stack(out), variant, [int(s) for s in seeds], time.perf_counter() - t0)


def sheet_scene(phase: dict, thickness: float, view: str, *, resolution: int, spp: int,
                variant: str) -> dict:
    """The Mitsuba scene dict of one sheet (see the module docstring); ``phase`` a plugin dict."""
    import mitsuba as mi

    if view not in VIEWS:
        raise ParameterError(f"view = {view!r} is not one of {', '.join(VIEWS)}")
    T = mi.ScalarTransform4f
    d = float(thickness)
    scene = {
        "type": "scene",
        # max_depth -1: no path cut (thick sheets scatter tens of times); Russian roulette
        # from depth 5 (Mitsuba's default) keeps it unbiased.
        "integrator": {"type": "volpath", "max_depth": -1},
        "sensor": {
            "type": "perspective",
            "fov": FOV_DEG,
            "to_world": T().look_at(origin=[0, 0, CAMERA_Z], target=[0, 0, 0], up=[0, 1, 0]),
            **_film_and_sampler(resolution, spp, variant),
        },
        "sheet": _sheet(phase, d, SHEET_HALF_WIDTH),
    }
    if view == "back":
        checks = {"type": "checkerboard", "color0": 0.0, "color1": 1.0,
                  "to_uv": mi.ScalarTransform3f().scale([2.0, 2.0])}
        scene["light"] = {
            "type": "rectangle",  # normal +z: it emits towards the sheet and the camera
            "to_world": T().translate([0, 0, -d - BACK_LIGHT_GAP]).scale(BACK_LIGHT_HALF_WIDTH),
            "emitter": {"type": "area", "radiance": checks},
        }
    else:
        scene["light"] = {
            "type": "rectangle",  # turned to face -z, towards the sheet
            "to_world": T().translate([0, 0, FRONT_LIGHT_Z]).rotate([1, 0, 0], 180)
                           .scale(FRONT_LIGHT_HALF_WIDTH),
            "emitter": {"type": "area", "radiance": 1.0},
        }
    return scene


@dataclass
class RenderedSheet:
    """The passes of one render.

    Attributes
    ----------
    passes : ndarray, shape (P, H, W)
        Radiance per pass (one channel; RGB variants average their equal channels).
    variant : str
    seeds : list of int
    seconds : float
        Wall time of the renders.
    """

    passes: np.ndarray
    variant: str
    seeds: list = field(default_factory=list)
    seconds: float = float("nan")

    @property
    def image(self) -> np.ndarray:
        """The render: the mean of the passes, shape (H, W)."""
        return self.passes.mean(axis=0)

    @property
    def pixel_se(self) -> np.ndarray:
        """Standard error of each pixel of :attr:`image`, from the spread of the passes."""
        return _pixel_se(self.passes)

    def mean(self):
        """``(mean radiance over the frame, its standard error)``."""
        return _frame_mean(self.passes)


def _pixel_se(passes):
    P = passes.shape[0]
    if P < 2:
        return np.full(passes.shape[1:], np.nan)
    return np.sqrt(passes.var(axis=0, ddof=1) / P)


def _frame_mean(passes):
    # Pixels are independent (each has its own samples), so the frame mean's variance is
    # the sum of the pixels' variances over the pixel count squared.
    se = _pixel_se(passes)
    return float(passes.mean()), float(np.sqrt(np.sum(se * se)) / se.size)


def mean_difference(a: RenderedSheet, b: RenderedSheet):
    """``(mean over the frame of a - b, its standard error)`` from the pass-wise differences.

    The passes of ``a`` and ``b`` share seeds, so each pass's difference is one independent
    estimate; their spread is the standard error whatever the correlation between methods.
    """
    if a.passes.shape != b.passes.shape:
        raise ParameterError(f"renders differ in shape: {a.passes.shape} and {b.passes.shape}")
    return _frame_mean(a.passes - b.passes)


def render_sheet(phase: dict, thickness: float, view: str, *, resolution: int = DEFAULT_RESOLUTION,
                 spp: int = DEFAULT_SPP, seeds=(1, 2), variant: str | None = None) -> RenderedSheet:
    """Render one sheet once per seed (a pass each, ``spp`` samples per pixel).

    Parameters
    ----------
    phase : dict
        Mitsuba phase-function plugin (:func:`phase_plugin`, or ``{"type": "phasedb", ...}``).
    thickness : float
        Surface separation ``d`` (length units), > 0.
    view : {"back", "front"}
    resolution : int
        Image width and height in pixels.
    spp : int
        Samples per pixel per pass.
    seeds : sequence of int
        One 32-bit seed per pass.
    variant : str, optional
        Mitsuba variant (default :func:`select_variant`).

    Returns
    -------
    RenderedSheet
    """
    variant = select_variant(variant)
    _check_render_args(thickness, resolution, spp)
    return _render_passes(sheet_scene(phase, thickness, view, resolution=resolution, spp=spp,
                                      variant=variant), seeds, variant)


def _check_render_args(thickness, resolution, spp):
    for name, v in (("resolution", resolution), ("spp", spp)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ParameterError(f"{name} must be a positive integer, got {v!r}")
    if not (np.isfinite(thickness) and thickness > 0):
        raise ParameterError(f"thickness must be a positive length, got {thickness!r}")


# -- a quantitative tie to the transport --------------------------------------------------------
#: Half-width of the sheet of the radiance check (length units): wide enough that light
#: spreading sideways never reaches an edge of the few-unit-thick sheets.
RADIANCE_HALF_WIDTH = 40.0


def radiance_scene(phase: dict, thickness: float, side: str, alpha_deg: float, *, resolution: int,
                   spp: int, variant: str, max_depth: int = -1) -> dict:
    """A wide sheet under a collimated beam, seen by an orthographic camera at ``alpha_deg``.

    The beam (``directional``, irradiance 1) meets the sheet at normal incidence as the
    transport's pencil beam does; by translation invariance the radiance leaving the sheet at
    exit angle ``alpha`` is ``L = T(alpha) / cos(alpha)`` (``T(alpha)``: the transport's
    fraction of the incident power per steradian, scattered light only; the camera never sees
    the unscattered beam, a delta in direction). ``side = "transmitted"`` looks at the face
    the beam leaves through, ``"reflected"`` at the face it enters.
    """
    import mitsuba as mi

    if side not in ("transmitted", "reflected"):
        raise ParameterError(f"side = {side!r} is not 'transmitted' or 'reflected'")
    T = mi.ScalarTransform4f
    a = np.radians(alpha_deg)
    # Transmitted: the beam travels +z through the sheet towards the camera above it;
    # reflected: it travels -z into the front face, the camera on the same side.
    beam = [0.0, 0.0, 1.0] if side == "transmitted" else [0.0, 0.0, -1.0]
    return {
        "type": "scene",
        "integrator": {"type": "volpath", "max_depth": int(max_depth)},
        "sensor": {
            "type": "orthographic",
            "to_world": T().look_at(origin=[10 * np.sin(a), 0, 10 * np.cos(a)], target=[0, 0, 0],
                                    up=[0, 1, 0]) @ T().scale([0.5, 0.5, 1.0]),
            **_film_and_sampler(resolution, spp, variant),
        },
        "sheet": _sheet(phase, thickness, RADIANCE_HALF_WIDTH),
        "beam": {"type": "directional", "direction": beam, "irradiance": 1.0},
    }


def render_radiance(phase: dict, thickness: float, side: str, alpha_deg: float, *,
                    resolution: int = 8, spp: int = 256, seeds=(1, 2),
                    variant: str | None = None, max_depth: int = -1) -> RenderedSheet:
    """Render :func:`radiance_scene` once per seed; its frame mean is ``L(alpha)``."""
    variant = select_variant(variant)
    _check_render_args(thickness, resolution, spp)
    if not (np.isfinite(alpha_deg) and 0 <= alpha_deg < 90):
        raise ParameterError(f"alpha_deg must lie in [0, 90), got {alpha_deg!r}")
    return _render_passes(radiance_scene(phase, thickness, side, alpha_deg, resolution=resolution,
                                         spp=spp, variant=variant, max_depth=max_depth),
                          seeds, variant)


def single_scattering_radiance(pdf_per_sr: float, thickness: float, alpha_deg: float) -> float:
    """The singly scattered radiance :func:`radiance_scene` shows on its transmitted side.

    A beam of unit irradiance at normal incidence on the slab ``[0, d]`` (extinction
    ``sigma_t``, scattering ``sigma_s``: :mod:`.sheets`' coefficients, index-matched faces)
    is scattered once at depth ``z`` into the exit direction at ``alpha`` from the normal
    (``mu = cos alpha``, scattering angle ``alpha``) and attenuated over ``(d - z) / mu``::

        L = (sigma_s p / mu) int_0^d exp(-sigma_t z) exp(-sigma_t (d - z) / mu) dz
          = sigma_s p (exp(-tau) - exp(-tau / mu)) / (sigma_t (1 - mu)),   tau = sigma_t d

    with ``p`` the phase function per steradian at ``alpha`` (``pdf_per_sr``).
    ``volpath`` with ``max_depth = 2`` renders exactly this (``1 - mu`` from the half-angle
    sine and expm1 keep it accurate where ``tau (1 / mu - 1)`` is small).
    """
    a = np.radians(float(alpha_deg))
    if not (0.0 < a < np.pi / 2):
        raise ParameterError(f"alpha_deg must lie in (0, 90), got {alpha_deg!r}")
    mu = float(np.cos(a))
    one_minus_mu = 2.0 * float(np.sin(0.5 * a)) ** 2  # no cancellation near the normal
    sigma_t = MU_S_PER_UNIT + MU_A_PER_UNIT
    tau = sigma_t * float(thickness)
    # exp(-tau) - exp(-tau/mu) = -exp(-tau) expm1(-tau (1 - mu) / mu)
    diff = -np.exp(-tau) * np.expm1(-tau * one_minus_mu / mu)
    return float(MU_S_PER_UNIT * pdf_per_sr * diff / (sigma_t * one_minus_mu))
