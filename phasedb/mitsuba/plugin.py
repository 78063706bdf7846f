"""The Mitsuba 3 phase function ``"phasedb"``: a table set's distribution at each path's wavelengths.

:func:`register` registers the plugin in the current Mitsuba variant (``mi.register_phase``;
call it again after switching variants). Properties:

``tables`` (string)
    A table-set file written by ``phasedb tables SCENE.toml --out FILE``, with ``material``
    (string) the material's name in that scene (optional when the set has one material);
``tissue`` (string), ``db`` (string, optional)
    instead of ``tables``: build the tables from the database (default: the shipped data)
    over the wavelengths the variant needs (``wavelengths_nm``, or in spectral variants the
    tissue's measured range within Mitsuba's 360-830 nm on a 10 nm grid), with the accuracy
    target ``cdf_error = 1e-3`` and the ``"linear"`` method;
``wavelengths_nm`` (float or string of 1 or 3 numbers)
    non-spectral variants only: the wavelength of the one channel (mono) or of the R, G and
    B channels (one number: all three);
``extrapolate`` (string, ``"error"`` or ``"clamp"``; default ``"error"``)
    wavelengths outside the table set's built range are refused at load time, or use the end
    tables. Spectral variants may draw any wavelength in 360-830 nm (the plugin cannot see
    the sensor's response), so a set that does not cover that range needs ``"clamp"``;
``spectral_sampling`` (string, ``"mis"`` or ``"hero"``; default ``"mis"``)
    how a direction is drawn when the channels' distributions differ (below).

Directions (``src/phase/tabphase.cpp``'s convention): ``mei.wi`` points away from the
interaction, the forward direction is ``-wi``, and the scattering angle is the angle between
``wo`` and ``-wi``; a sampled ``v = (sin t cos p, sin t sin p, cos t)`` in the shading frame
gives ``wo = -to_world(v)``, as ``tabphase`` does.

Per channel (a wavelength) the phase function is the table set's density per steradian at
that wavelength, ``p_c(theta) = f_c(theta) / (2 pi sin theta)`` with ``f_c`` the density in
theta of the blended inverse CDF (:mod:`phasedb.mitsuba.tables`). With ``"mis"`` a channel
is picked uniformly with ``sample1`` and its table sampled with ``sample2.x`` (the azimuth
from ``sample2.y``); the pdf is the one-sample balance-heuristic mixture
``p = mean_c p_c`` and the weight of channel ``c`` is ``p_c / p`` (at most the number of
channels). ``"hero"`` (hero-only) samples channel 0 and weighs channel ``c`` by
``p_c / p_0``. Both are
unbiased in every channel (the tissues' tables share their angular support); docs/method.md
gives the measured variances behind the default. Where every channel has the same
distribution (mono, RGB with one wavelength) the weight is exactly 1.

Everything per sample is Dr.Jit arithmetic on the float32 arrays (gathers and a guided
binary search of a fixed number of steps), traced into the kernel by the JIT variants and
run per sample by the scalar ones; nothing in it is specific to the LLVM backend.
"""

from __future__ import annotations

import math

import numpy as np

from ..foundation.errors import ParameterError, WavelengthError
from .tables import WL_CELL_NM, PluginTables, bracket_wavelength, plugin_tables
from .variants import import_mitsuba

__all__ = ["PLUGIN_NAME", "SPECTRAL_SAMPLING", "DEFAULT_SPECTRAL_SAMPLING", "register",
           "load_plugin_tables", "SPECTRAL_STEP_NM"]

#: The plugin's type name in scene descriptions.
PLUGIN_NAME = "phasedb"
#: Ways of drawing a direction when the channels' distributions differ.
SPECTRAL_SAMPLING = ("mis", "hero")
#: The default (docs/method.md: the measured variances).
DEFAULT_SPECTRAL_SAMPLING = "mis"
#: Wavelength step of tables built on the fly for spectral variants (nm).
SPECTRAL_STEP_NM = 10.0
#: The accuracy target of tables built on the fly (worst cdf difference; the data's 0.1 %).
ON_THE_FLY_CDF_ERROR = 1e-3

_KNOWN = ("tables", "material", "tissue", "db", "wavelengths_nm", "extrapolate",
          "spectral_sampling")
_CLASSES: dict = {}


# -- reading the properties (no Mitsuba types needed) ----------------------------------------
def _wavelength_list(value) -> list:
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        out = [float(value)]
    elif isinstance(value, str):
        try:
            out = [float(s) for s in value.replace(",", " ").split()]
        except ValueError:
            raise ParameterError(
                f"wavelengths_nm = {value!r} is not a list of numbers (nm); give one "
                "wavelength or three (R, G, B), e.g. \"436\" or \"436, 500, 546\"") from None
    else:
        raise ParameterError(f"wavelengths_nm must be a number or a string of numbers, got {value!r}")
    if len(out) not in (1, 3) or not all(math.isfinite(w) and w > 0 for w in out):
        raise ParameterError(
            f"wavelengths_nm = {value!r}: give one wavelength (mono) or three (R, G, B), "
            "positive numbers in nm")
    return out


def _extrapolate(value):
    if value in (None, "error", "refuse"):
        return None
    if value == "clamp":
        return "clamp"
    raise ParameterError(f"extrapolate = {value!r} is not 'error' or 'clamp'")


def _built_on_the_fly(tissue: str, db, wavelengths_nm, extrapolate):
    """A one-material table set of ``tissue`` at ``wavelengths_nm`` (see the module docstring)."""
    from ..database.db import PhaseDB
    from ..scene.build import build_tables
    from ..scene.scene import Scene

    database = PhaseDB.open(db)
    wl = np.unique(np.asarray(wavelengths_nm, dtype=np.float64))
    policy = "clamp" if extrapolate == "clamp" else "error"
    listing = ", ".join(repr(float(w)) for w in wl)
    text = (f'name = "mitsuba {tissue}"\nextrapolate = "{policy}"\n'
            f"wavelengths = [{listing}]\n"
            f"accuracy = {{ cdf_error = {ON_THE_FLY_CDF_ERROR!r} }}\n"
            f'[[materials]]\nname = "{tissue}"\ntissue = "{tissue}"\n')
    return build_tables(Scene.from_toml(text, source=f"phasedb plugin (tissue {tissue!r})"), database)


def _spectral_grid(tissue: str, db, lo_nm: float, hi_nm: float) -> np.ndarray:
    """The tissue's measured range within ``[lo_nm, hi_nm]``, every :data:`SPECTRAL_STEP_NM`."""
    from ..database.db import PhaseDB

    wl = PhaseDB.open(db).wavelengths(tissue)
    a, b = max(float(wl[0]), lo_nm), min(float(wl[-1]), hi_nm)
    if a > b:
        raise WavelengthError(
            f"tissue {tissue!r} was measured at {wl[0]:g}-{wl[-1]:g} nm, outside the spectral "
            f"variant's {lo_nm:g}-{hi_nm:g} nm")
    grid = np.arange(a, b, SPECTRAL_STEP_NM)
    return np.unique(np.append(grid, b))


def load_plugin_tables(props: dict, *, spectral_range_nm=None):
    """The :class:`PluginTables` and channel wavelengths the properties ``props`` describe.

    ``props`` maps the plugin's property names to values (what Mitsuba passes, as a dict).
    ``spectral_range_nm``: ``(lo, hi)`` in spectral variants (channel wavelengths come from
    the paths), None in the others (``wavelengths_nm`` is then required).

    Returns
    -------
    (PluginTables, list of float or None, dict)
        The arrays, the fixed channel wavelengths (None in spectral variants) and a
        description for ``to_string``.

    Raises
    ------
    ParameterError, WavelengthError, DatabaseError
        One line naming the property and the way out.
    """
    from ..scene.tableset import load_tables

    unknown = [k for k in props if k not in _KNOWN]
    if unknown:
        raise ParameterError(f"unknown property {unknown[0]!r} of the phasedb phase function; "
                             f"it takes {', '.join(_KNOWN)}")
    extrapolate = _extrapolate(props.get("extrapolate"))
    spectral = spectral_range_nm is not None
    if spectral and "wavelengths_nm" in props:
        raise ParameterError("wavelengths_nm is for non-spectral variants; a spectral variant "
                             "takes each path's wavelengths")
    if not spectral and "wavelengths_nm" not in props:
        raise ParameterError("wavelengths_nm is required in a non-spectral variant: one "
                             "wavelength (mono) or three (R, G, B), in nm")
    channels = None if spectral else _wavelength_list(props["wavelengths_nm"])
    has_tables, has_tissue = "tables" in props, "tissue" in props
    if has_tables == has_tissue:
        raise ParameterError("give either tables (a file from 'phasedb tables') with material, "
                             "or tissue (with db), not both nor neither")
    if has_tables:
        if "db" in props:
            raise ParameterError("db goes with tissue; a table set already holds its tables")
        ts = load_tables(str(props["tables"]))
        if "material" in props:
            material = str(props["material"])
        elif ts.n_materials == 1:
            material = ts.materials[0]
        else:
            raise ParameterError(
                f"material is required: the table set {props['tables']} has "
                f"{', '.join(repr(m) for m in ts.materials)}")
        described = {"tables": str(props["tables"]), "material": material}
    else:
        if "material" in props:
            raise ParameterError("material goes with tables; with tissue the material is the tissue")
        tissue = str(props["tissue"])
        db = props.get("db")
        wl = (_spectral_grid(tissue, db, *spectral_range_nm) if spectral else channels)
        ts = _built_on_the_fly(tissue, db, wl, extrapolate)
        material = ts.materials[0]
        described = {"tissue": tissue, "db": db}
    pt = plugin_tables(ts, material, extrapolate=extrapolate)
    # The load-time range check: every wavelength this variant can ask for.
    if spectral:
        lo, hi = spectral_range_nm
        built = pt.wavelengths_nm
        if not pt.clamp and (lo < built[0] - 1e-9 or hi > built[-1] + 1e-9):
            raise WavelengthError(
                f"Mitsuba's spectral variants draw wavelengths in {lo:g}-{hi:g} nm, beyond the "
                f"table set's {built[0]:g}-{built[-1]:g} nm (material {material!r}); pass "
                "extrapolate = \"clamp\" to use the end tables there (and restrict the "
                "sensor's response to the built range where that matters)")
    else:
        bracket_wavelength(pt, channels)
    sampling = props.get("spectral_sampling", DEFAULT_SPECTRAL_SAMPLING)
    if sampling not in SPECTRAL_SAMPLING:
        raise ParameterError(f"spectral_sampling = {sampling!r} is not one of "
                             f"{', '.join(SPECTRAL_SAMPLING)}")
    described.update(kind=pt.kind, wavelengths_nm=channels, extrapolate=extrapolate or "error",
                     spectral_sampling=sampling, built_nm=(float(pt.wavelengths_nm[0]),
                                                           float(pt.wavelengths_nm[-1])))
    return pt, channels, described


# -- the Dr.Jit side ---------------------------------------------------------------------------
class _Arrays:
    """The tables as Dr.Jit arrays (JIT variants) or Python lists (scalar variants), with the
    gathers that read them.

    Values read together are interleaved (``ta``/``tb``, ``sa``/``sb``, ``a``/``b``, each
    pair's wavelength and inverse width, the wavelength cells), so that one gather of a
    2-vector fetches both: Dr.Jit reads the two neighbours in one packet.
    """

    def __init__(self, mi, dr, pt: PluginTables):
        self.jit = dr.is_jit_v(mi.Float)
        self.mi, self.dr = mi, dr

        def floats(v):
            v = np.asarray(v, dtype=np.float32)
            return mi.Float(v) if self.jit else [float(x) for x in v]

        def pairs(x, y):
            return floats(np.stack([x, y], axis=1).ravel())

        self.q = floats(pt.q)
        self.ab = pairs(pt.a, pt.b)
        self.s = pairs(pt.sa, pt.sb)
        self.t = pairs(pt.ta, pt.tb)
        for name in ("guide", "start", "count", "guide_start", "guide_cells", "wl_guide"):
            v = np.asarray(getattr(pt, name), dtype=np.uint32)
            setattr(self, name, mi.UInt32(v) if self.jit else [int(x) for x in v])
        wl = pt.wavelengths_nm
        self.wl = floats(wl)
        # Per pair: its lower wavelength and the inverse of its width (nm, 1/nm).
        if wl.size > 1:
            self.wl_pair = pairs(wl[:-1], 1.0 / np.diff(wl))
        else:
            self.wl_pair = pairs([wl[0]], [0.0])
        # Per 1-nm cell (when no cell holds two built wavelengths): the pair at its lower
        # edge and the built wavelength inside it where the next pair starts (+inf: none).
        self.wl_cells = None
        if wl.size > 2 and pt.wl_steps <= 1:
            g = pt.wl_guide.astype(np.int64)
            lo_edge = (wl[0] + WL_CELL_NM * np.arange(g.size)).astype(np.float32)
            nxt = np.minimum(g + 1, wl.size - 1)
            b = wl[nxt].astype(np.float32)
            b = np.where((g + 1 <= wl.size - 2) & (b < lo_edge + np.float32(WL_CELL_NM)), b, np.inf)
            self.wl_cells = pairs(g.astype(np.float32), b)

    def f(self, arr, i):
        return self.dr.gather(self.mi.Float, arr, i) if self.jit else arr[i]

    def f2(self, arr, i):
        """Elements ``2 i`` and ``2 i + 1`` of ``arr``."""
        if self.jit:
            v = self.dr.gather(self.mi.Point2f, arr, i)
            return v.x, v.y
        return arr[2 * i], arr[2 * i + 1]

    def u(self, arr, i):
        return self.dr.gather(self.mi.UInt32, arr, i) if self.jit else arr[i]


def _phase_class(mi, dr):
    """The plugin's class for the current variant (built once per variant)."""
    variant = mi.variant()
    if variant in _CLASSES:
        return _CLASSES[variant]
    Float, UInt32 = mi.Float, mi.UInt32
    two_pi = 2.0 * math.pi

    def floor_index(x):
        return UInt32(x)  # x >= 0: truncation is the floor

    class PhasedbPhaseFunction(mi.PhaseFunction):
        """phasedb's table sets per wavelength (see :mod:`phasedb.mitsuba.plugin`)."""

        def __init__(self, props):
            mi.PhaseFunction.__init__(self, props)
            values = {k: props.get(k) for k in props.keys()}
            spectral = mi.is_spectral
            rng = (float(mi.MI_CIE_MIN), float(mi.MI_CIE_MAX)) if spectral else None
            pt, channels, self._described = load_plugin_tables(values, spectral_range_nm=rng)
            self._pt = pt
            self._arr = _Arrays(mi, dr, pt)
            self._n = dr.size_v(mi.Spectrum)
            self._mis = self._described["spectral_sampling"] == "mis"
            self._fixed = None
            if channels is not None:
                w = channels * self._n if len(channels) == 1 else channels
                if len(w) != self._n:
                    raise ParameterError(
                        f"wavelengths_nm has {len(channels)} values; variant {variant} has "
                        f"{self._n} channel(s): give 1 or {self._n}")
                pair, t = bracket_wavelength(pt, w)
                self._fixed = [(int(p), float(x)) for p, x in zip(pair, t)]
            self._same = self._fixed is not None and len(set(self._fixed)) == 1
            self.m_flags = mi.PhaseFunctionFlags.Anisotropic

        # -- per channel: the pair and blend weight of a wavelength ------------------------
        def _bracket(self, w):
            """Pair index (UInt32) and blend weight (Float) of wavelengths ``w`` (Float)."""
            pt, A = self._pt, self._arr
            W = pt.wavelengths_nm.size
            if W == 1:
                return UInt32(0), Float(0.0)
            x = dr.maximum((w - float(pt.wavelengths_nm[0])) * (1.0 / WL_CELL_NM), 0.0)
            if W == 2:
                lo = UInt32(0)
            elif A.wl_cells is not None:
                # The cell's pair, and the next one from the built wavelength inside the cell.
                c = dr.minimum(floor_index(x), pt.wl_guide.size - 1)
                p0, b = A.f2(A.wl_cells, c)
                lo = UInt32(p0) + dr.select(w >= b, UInt32(1), UInt32(0))
            else:
                # The guide over wavelength gives the pair at the cell's lower edge; the cell
                # one lower and one higher bound the pair of w (float32 rounding of the cell).
                c = dr.minimum(floor_index(x), pt.wl_guide.size - 2)
                lo = A.u(A.wl_guide, dr.select(c > 0, c - 1, c))
                hi = A.u(A.wl_guide, c + 1)
                for _ in range(pt.wl_steps):
                    mid = (lo + hi + 1) >> 1
                    go = A.f(A.wl, mid) <= w
                    lo = dr.select(go, mid, lo)
                    hi = dr.select(go, hi, mid - 1)
            w0, inv = A.f2(A.wl_pair, lo)
            t = dr.clip((w - w0) * inv, 0.0, 1.0)
            if pt.nearest:
                t = dr.select(t >= 0.5, Float(1.0), Float(0.0))
            return lo, t

        def _channels(self, mei):
            if self._fixed is not None:
                return [(UInt32(p), Float(t)) for p, t in self._fixed]
            return [self._bracket(mei.wavelengths[c]) for c in range(self._n)]

        # -- sampling: q -> theta for one channel ------------------------------------------
        def _theta_at(self, p, t, q):
            """``(theta, K)`` of the blended inverse CDF of pair ``p`` at ``q``: the density
            per steradian there is ``_factor(theta) / K`` (:meth:`_density_at` gives ``K`` at
            an angle)."""
            A, pt = self._arr, self._pt
            G = A.u(A.guide_cells, p)
            gs = A.u(A.guide_start, p)
            c = dr.minimum(floor_index(q * Float(G)), G)
            # The float32 product can round up onto the next cell: start one cell lower.
            lo = A.u(A.guide, gs + dr.select(c > 0, c - 1, c))
            hi = A.u(A.guide, gs + c + 1)
            for _ in range(pt.guide_steps + 1):
                mid = (lo + hi + 1) >> 1
                go = A.f(A.q, mid) <= q
                lo = dr.select(go, mid, lo)
                hi = dr.select(go, hi, mid - 1)
            j = lo
            dq = q - A.f(A.q, j)
            sa, sb = A.f2(A.s, j)
            a, b = A.f2(A.ab, j)
            xa = a + dq * sa
            xb = b + dq * sb
            if pt.kind == "theta":
                theta = (1.0 - t) * xa + t * xb
                return theta, (1.0 - t) * sa + t * sb
            return self._theta_mu(xa, xb, sa, sb, t)

        def _theta_mu(self, xa, xb, sa, sb, t):
            """Blend of two tables read in ``x = 1 - cos theta``: angle and ``sin(theta) dtheta/dq``."""
            xa = dr.clip(xa, 0.0, 2.0)
            xb = dr.clip(xb, 0.0, 2.0)
            tha = 2.0 * dr.asin(dr.sqrt(0.5 * xa))
            thb = 2.0 * dr.asin(dr.sqrt(0.5 * xb))
            theta = (1.0 - t) * tha + t * thb
            s = dr.sin(theta)
            sin_a = dr.sqrt(dr.maximum(xa * (2.0 - xa), 0.0))
            sin_b = dr.sqrt(dr.maximum(xb * (2.0 - xb), 0.0))
            # sin(theta) dtheta/dq = (1 - t) sa s / sin_a + t sb s / sin_b; s / sin_a -> 1
            # wherever both vanish (theta_a -> 0 with theta).
            ra = dr.select(sin_a > 0, s / dr.maximum(sin_a, 1e-30), 1.0)
            rb = dr.select(sin_b > 0, s / dr.maximum(sin_b, 1e-30), 1.0)
            return theta, (1.0 - t) * sa * ra + t * sb * rb

        # -- evaluation: theta -> density for one channel ----------------------------------
        def _density_at(self, p, t, theta):
            """``K`` at angle ``theta`` of channel (``p``, ``t``), 0 outside the support."""
            A, pt = self._arr, self._pt
            start = A.u(A.start, p)
            # The last breakpoint is in the search: beyond the support it is found, and its
            # slope (stored as 0) gives density 0 there.
            last = start + A.u(A.count, p) - 1
            lo, hi = start, last
            for _ in range(pt.search_steps):
                mid = (lo + hi + 1) >> 1
                ta, tb = A.f2(A.t, mid)
                c = (1.0 - t) * ta + t * tb
                # the support's end belongs to the last interval; only beyond it is density 0
                go = (c < theta) | ((c == theta) & (mid != last))
                lo = dr.select(go, mid, lo)
                hi = dr.select(go, hi, mid - 1)
            j = lo
            sa, sb = A.f2(A.s, j)
            if pt.kind == "theta":
                k = (1.0 - t) * sa + t * sb
            else:
                k = self._mu_slope(j, dr.minimum(j + 1, last), sa, sb, t, theta)
            return dr.select(k > 0, k, 0.0)

        def _mu_slope(self, j, jn, sa, sb, t, theta):
            """``sin(theta) dtheta/dq`` on interval ``j`` at ``theta`` (1 - cos theta tables).

            At ``t`` = 0 or 1 it is the one table's slope in ``x``; between, the ``q`` of
            ``theta`` on the interval is found by Newton steps kept inside the interval
            (the blend is increasing and concave in ``q`` there).
            """
            A = self._arr
            dq = A.f(A.q, jn) - A.f(A.q, j)
            xa0, xb0 = A.f2(A.ab, j)
            ta0, tb0 = A.f2(A.t, j)
            ta1, tb1 = A.f2(A.t, jn)
            th0 = (1.0 - t) * ta0 + t * tb0
            th1 = (1.0 - t) * ta1 + t * tb1
            u = dr.select(th1 > th0, (theta - th0) / dr.maximum(th1 - th0, 1e-30), 0.0) * dq
            for _ in range(5):
                th, k = self._theta_mu(xa0 + u * sa, xb0 + u * sb, sa, sb, t)
                s = dr.maximum(dr.sin(th), 1e-30)
                u = dr.clip(u - (th - theta) * s / dr.maximum(k, 1e-30), 0.0, dq)
            _, k = self._theta_mu(xa0 + u * sa, xb0 + u * sb, sa, sb, t)
            end = (t == 0.0) | (t == 1.0)
            return dr.select(end, (1.0 - t) * sa + t * sb, k)

        def _factor(self, theta):
            """The common factor turning ``K`` into a density per steradian."""
            if self._pt.kind == "theta":
                # K = dtheta/dq; p = 1 / (K 2 pi sin theta); at theta = 0 (q = 0) exactly the
                # density is unbounded: the smallest normal float32 keeps it finite.
                return 1.0 / (two_pi * dr.maximum(dr.sin(theta), 1.1754944e-38))
            return Float(1.0 / two_pi)  # K = sin(theta) dtheta/dq; p = 1 / (2 pi K)

        # -- Mitsuba's interface -----------------------------------------------------------
        def sample(self, ctx, mei, sample1, sample2, active=True):
            chans = self._channels(mei)
            n = len(chans)
            if self._same or n == 1:
                p, t = chans[0]
            elif self._mis:
                c = dr.minimum(floor_index(sample1 * float(n)), n - 1)
                p, t = chans[n - 1]
                for i in range(n - 2, -1, -1):
                    p = dr.select(c == i, chans[i][0], p)
                    t = dr.select(c == i, chans[i][1], t)
            else:
                p, t = chans[0]
            theta, k = self._theta_at(p, t, sample2.x)
            sin_t, cos_t = dr.sincos(theta)
            sin_p, cos_p = dr.sincos(two_pi * sample2.y)
            wo = -mei.to_world(mi.Vector3f(sin_t * cos_p, sin_t * sin_p, cos_t))
            factor = self._factor(theta)
            if self._same or n == 1:
                pdf = dr.select(k > 0, factor / dr.maximum(k, 1e-30), 0.0)
                return wo, mi.Spectrum(1.0), dr.select(active, pdf, 0.0)
            inv = [self._inverse(self._density_at(pc, tc, theta)) for pc, tc in chans]
            ref = sum(inv) / float(n) if self._mis else inv[0]
            weight = mi.Spectrum(*[dr.select(ref > 0, x / dr.maximum(ref, 1e-30), 0.0) for x in inv])
            return wo, dr.select(active, weight, 0.0), dr.select(active, ref * factor, 0.0)

        def _inverse(self, k):
            """``1 / K`` (0 where ``K`` is 0): channel c's density is ``factor / K_c``."""
            return dr.select(k > 0, 1.0 / dr.maximum(k, 1e-30), 0.0)

        def eval_pdf(self, ctx, mei, wo, active=True):
            # theta between wo and the forward direction -wi, without cancellation near 0
            theta = 2.0 * dr.atan2(dr.norm(wo + mei.wi), dr.norm(wo - mei.wi))
            factor = self._factor(theta)
            chans = self._channels(mei)
            n = len(chans)
            if self._same or n == 1:
                k = self._density_at(*chans[0], theta)
                pdf = self._inverse(k) * factor
                pdf = dr.select(active, pdf, 0.0)
                return mi.Spectrum(pdf), pdf
            inv = [self._inverse(self._density_at(pc, tc, theta)) for pc, tc in chans]
            ref = sum(inv) / float(n) if self._mis else inv[0]
            value = mi.Spectrum(*[x * factor for x in inv])
            pdf = dr.select(active, ref * factor, 0.0)
            return dr.select(active, value, 0.0), pdf

        def to_string(self):
            d = self._described
            src = (f"tables={d['tables']!r}, material={d['material']!r}" if "tables" in d
                   else f"tissue={d['tissue']!r}")
            return (f"PhasedbPhaseFunction[{src}, kind={d['kind']}, built "
                    f"{d['built_nm'][0]:g}-{d['built_nm'][1]:g} nm, wavelengths_nm="
                    f"{d['wavelengths_nm']}, extrapolate={d['extrapolate']}, "
                    f"spectral_sampling={d['spectral_sampling']}]")

    _CLASSES[variant] = PhasedbPhaseFunction
    return PhasedbPhaseFunction


def register() -> str:
    """Register the ``"phasedb"`` phase function in the current Mitsuba variant.

    Returns
    -------
    str
        The variant it was registered in.

    Raises
    ------
    MissingDependencyError
        Mitsuba 3 is not installed (the message names the ``[mitsuba]`` extra).
    ParameterError
        No variant is set, or it is a polarized one (the plugin has no Mueller matrices), or
        an llvm variant while Dr.Jit has loaded an LLVM older than 16 (its first kernel would
        abort the process).
    """
    mi, dr = import_mitsuba()
    variant = mi.variant()
    if not variant:
        raise ParameterError("set a Mitsuba variant first (mi.set_variant), then register()")
    if "polarized" in variant:
        raise ParameterError(f"the phasedb phase function has no polarized form; variant "
                             f"{variant} needs a non-polarized one (e.g. {variant.replace('_polarized', '')})")
    if variant.startswith("llvm"):
        from .variants import llvm_ready

        ok, why = llvm_ready()
        if not ok:  # the first kernel of this variant would abort the process
            raise ParameterError(
                f"Mitsuba variant {variant} cannot compile kernels here: {why}; or pick the "
                "variant with phasedb.mitsuba.choose_variant, which falls back to scalar")
    cls = _phase_class(mi, dr)
    reg = getattr(mi, "register_phase", None) or getattr(mi, "register_phasefunction")
    reg(PLUGIN_NAME, lambda props: cls(props))
    return variant
