"""MCX's inverse-CDF table (``cfg.invcdf``, ``Domain.InverseCDF``): what phasedb writes, how MCX reads it.

MCX (fangq/mcx: ``src/mcx_utils.c`` loading ``Domain.InverseCDF``, ``src/mcxlab.cpp`` and
``pmcx`` loading ``cfg['invcdf']``, the sampling in ``src/mcx_core.cu``) takes ``n``
non-decreasing ``cos theta`` values in [-1, 1], stores them in 32-bit floats as
``P = [-1, v_1, ..., v_n, 1]`` and samples ``x = u (nphase - 1)``, ``i = floor(x)``,
``cos theta = (1 - f) P[i] + f P[i + 1]`` with ``f = x - i`` (indices clamped to
``nphase - 1``): an inverse CDF, linear in ``cos theta`` on a uniform grid of probabilities.

Two rules for ``nphase`` (:data:`MCX_VERSIONS`):

``"2024.2"`` (v2024.2 and later; the default)
    ``nphase = n + 2``, whatever the parity of ``n``. Commit ca1bf2b of 9 October 2023
    ("use focal-length to select interpolation or discrete mode, #129") removed the padding;
    only the shared-memory length ``nphaselen`` is still rounded up to even, which does not
    enter the sampling.
``"2022.10"`` (v2022.10 and v2023)
    ``nphase = n + 2`` rounded up to even (``nphase += nphase & 1``): an odd ``n`` gets one
    more ``1``, a point mass of probability ``1 / (nphase - 1)`` exactly forward. phasedb
    refuses an odd size for these releases.

Model: the default is ``"linear-theta"``, the library's own model between the measured angles
(that of every default table, :data:`phasedb.phase.table.DEFAULT_METHOD`, and of the
transport's ``measured`` phase), so that MCX and phasedb scatter the same shape; MCX reads the
vector linearly in ``cos theta``, which at the default 1000 values differs from the model only
inside single intervals (an earlier default, ``"linear-mu"``, transmitted 14 % and 9 % less
than the transport's ``measured`` at 0-3 and 3-6 deg through a thin slab).

The forced mass: MCX's first interval, from ``cos theta = -1`` up to ``v_1``, always carries
probability ``1 / (n + 1)``, beyond the last measured angle where the profile has none (the
*leak*), spread uniformly in ``cos theta`` over ``[-1, v_1]``. Where it goes is fixed by
``v_1`` alone: a ``v_1`` above ``cos theta_max`` would leave the profile's own last angles to
that interval (its density there is hundreds of times too low), one below puts more of it
backward (all of it for ``v_1 <= 0``; a point mass straight back at ``v_1 = -1``). phasedb
puts ``v_1`` at ``cos theta_max`` (62.5 deg): of all vectors that keep the profile's angles,
this sends the least of the forced mass backward, ``1 / (1 + cos theta_max)`` of it (68 % for
62.5 deg), the rest between 62.5 and 90 deg. The other values are the model's quantiles
``v_k = cos ppf(1 - (k - 1) / n)``, ``k = 1..n``: the ``n`` remaining intervals share the
profile's probability equally, so every measured bin keeps the same fraction ``n / (n + 1)``
of its probability (-0.1 % at ``n = 1000``) instead of one bin losing all of the leak. Its
effect on a slab is not -0.1 %: a profile that scatters nothing backward reflects little, so
the forced backward share raises reflectance by far more, relatively. The export records the
forced mass, its backward part and the reflectance it adds to a slab by single scattering
(:func:`forced_mass`, metadata ``forced_mass``); the transport measures the whole effect on R
and T (:func:`phasedb.validation.transport_check.mcx_against_measured`, docs/exports.md). Where a bin edge
falls inside an interval, MCX's linear read-out moves a little probability across that edge;
the export measures the worst bin's bias as MCX reads the file (``bin_error_pct``) and
reports it with the leak. An empty bin (``C_i = C_(i-1)``, or ``C_0 = 0``) is a jump of the
quantile, which MCX's read-out, continuous in ``u``, cannot make: the interval holding the
jump spreads part of its ``1 / (n + 1)`` over the empty bin (measured about ``1.3 / (n + 1)``
per empty bin); the export reports it as ``empty_bin_leak``. Default size 1000 (MCX keeps the table in GPU shared memory, so a
few thousand values is the practical limit).
"""

from __future__ import annotations

import json
import math

import numpy as np

from ..foundation.errors import DataFileError, ParameterError
from ..measured.profile import Profile
from ..foundation.geometry import sample_directions
from ..foundation.distribution import DistributionMixin
from ..foundation.numerics import (as_float, as_rng, as_result, check_probabilities,
                                   gauss_legendre)
from ..phase.table import DEFAULT_METHOD, TABLE_METHODS, LookupTable
from .metadata import profile_metadata
from .mitsuba import theta_from_mu
from ..foundation.numerics import check_size as check_sample_size
from .sizes import check_size
from .target import ExportFormat, check_model_option, profile_document_metadata

__all__ = ["MCX_VERSIONS", "DEFAULT_MCX_VERSION", "DEFAULT_MCX_MODEL", "MCXInverseCDF",
           "mcx_invcdf", "write_mcx", "read_mcx", "pmcx_snippet", "mcx_input", "forced_mass", "MCX"]

#: The model between the measured angles an MCX export uses by default: the library's
#: (that of :data:`phasedb.phase.table.DEFAULT_METHOD`, the transport's ``measured``).
DEFAULT_MCX_MODEL = TABLE_METHODS[DEFAULT_METHOD].model

#: The MCX releases whose reading of ``invcdf`` phasedb models: version -> whether an odd
#: ``nphase = n + 2`` is padded with one more ``1`` (see the module docstring).
MCX_VERSIONS = {"2024.2": False, "2022.10": True}
DEFAULT_MCX_VERSION = "2024.2"


def check_mcx_version(version) -> str:
    """``version`` as a key of :data:`MCX_VERSIONS`, or the one-line error listing them."""
    from ..foundation.numerics import lookup

    lookup(MCX_VERSIONS, version, "MCX version (--mcx-version)")
    return version


class MCXInverseCDF(DistributionMixin):
    """MCX's interpretation of an ``invcdf`` vector, re-implemented.

    As in fangq/mcx ``src/mcx_utils.c`` (loading) and ``src/mcx_core.cu`` (sampling): the
    values are stored as 32-bit floats in ``P = [-1, v_1..v_n, 1]`` (with ``mcx_version
    "2022.10"`` plus one more 1 when ``n + 2`` is odd), and ``cos theta = (1 - f) P[i] + f
    P[i + 1]`` at ``x = u (nphase - 1)``, ``i = floor(x)``, ``f = x - i``.

    Parameters
    ----------
    invcdf : array_like, shape (n,)
        Non-decreasing values in [-1, 1] (MCX refuses anything else).
    mcx_version : {"2024.2", "2022.10"}, optional
        Which release's rule for ``nphase`` (:data:`MCX_VERSIONS`).
    """

    def __init__(self, invcdf, *, mcx_version: str = DEFAULT_MCX_VERSION):
        pad = MCX_VERSIONS[check_mcx_version(mcx_version)]
        v = np.asarray(invcdf, dtype=np.float64)
        if v.ndim != 1 or v.size < 1 or not np.all(np.isfinite(v)):
            raise ParameterError("an MCX invcdf must be a non-empty 1-d array of finite numbers")
        v32 = v.astype(np.float32)
        n = v.size
        nphase = n + 2
        if pad:
            nphase += nphase & 1
        P = np.ones(nphase, dtype=np.float32)
        P[0] = -1.0
        P[1: n + 1] = v32
        if np.any(np.diff(P[: n + 1]) < 0) or np.any(np.abs(v32) > 1):
            raise ParameterError(
                "MCX refuses this invcdf: it must be a monotonically increasing vector with "
                "all values between -1 and 1"
            )
        self.values = v32
        self.padded = P
        self.nphase = nphase
        self.mcx_version = mcx_version
        self.theta_max = float(np.pi)
        self._P64 = P.astype(np.float64)

    @property
    def mean_cosine(self) -> float:
        """``<cos theta>`` of the piecewise-linear quantile: the mean of the interval midpoints."""
        P = self._P64
        return float(np.mean(0.5 * (P[1:] + P[:-1])))

    def sample_mu(self, u):
        """``cos theta`` for uniforms ``u``, in MCX's float32 arithmetic."""
        u = np.asarray(u, dtype=np.float32)
        tmp = u * np.float32(self.nphase - 1)
        i = tmp.astype(np.int64)
        f = tmp - i.astype(np.float32)
        last = self.nphase - 1
        a = self.padded[np.minimum(i, last)]
        b = self.padded[np.minimum(i + 1, last)]
        return ((np.float32(1) - f) * a + f * b).astype(np.float64)

    def _cdf_mu(self, mu):
        """``P(cos Theta <= mu)`` of the piecewise-linear quantile (exact, float64)."""
        P = self._P64
        mu = np.asarray(mu, dtype=np.float64)
        # Right-continuous: count whole intervals below mu plus the fraction of the one holding it.
        k = np.clip(np.searchsorted(P, mu, side="right") - 1, 0, P.size - 2)
        width = P[k + 1] - P[k]
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.where(width > 0, (mu - P[k]) / width, 1.0)
        out = (k + np.clip(frac, 0.0, 1.0)) / (P.size - 1)
        return np.where(mu >= 1.0, 1.0, np.where(mu < -1.0, 0.0, out))

    def cdf(self, theta):
        """Fraction scattered within ``theta`` (radians) of forward: ``P(mu >= cos theta)``."""
        theta, dtype = as_float(theta, "theta")
        mu = np.cos(np.clip(theta, 0.0, np.pi))
        P = self._P64
        # P(mu' >= m) = 1 - P(mu' < m): left limit of the cdf in mu.
        k = np.clip(np.searchsorted(P, mu, side="left") - 1, 0, P.size - 2)
        width = P[k + 1] - P[k]
        with np.errstate(divide="ignore", invalid="ignore"):
            frac = np.where(width > 0, (mu - P[k]) / width, 0.0)
        below = (k + np.clip(frac, 0.0, 1.0)) / (P.size - 1)
        out = np.where(mu <= -1.0, 1.0, 1.0 - below)
        out = np.where(theta < 0, 0.0, np.where(theta >= np.pi, 1.0, out))
        return as_result(np.where(np.isnan(theta), np.nan, out), dtype)

    def ppf(self, q):
        """Angle (radians) within which fraction ``q`` is scattered (float64 quantile)."""
        q, dtype = as_float(q, "q")
        check_probabilities(q)
        u = 1.0 - np.where(np.isnan(q), 0.0, q)
        x = u * (self.nphase - 1)
        i = np.minimum(x.astype(np.int64), self.nphase - 2)
        f = x - i
        mu = (1 - f) * self._P64[i] + f * self._P64[i + 1]
        return as_result(np.where(np.isnan(q), np.nan, theta_from_mu(mu)), dtype)

    def pdf(self, theta):
        """Density per steradian: ``1 / ((nphase - 1) dP_i 2 pi)`` in interval ``i``."""
        theta, dtype = as_float(theta, "theta")
        mu = np.cos(np.clip(theta, 0.0, np.pi))
        P = self._P64
        k = np.clip(np.searchsorted(P, mu, side="right") - 1, 0, P.size - 2)
        width = P[k + 1] - P[k]
        with np.errstate(divide="ignore"):
            out = np.where(width > 0, 1.0 / ((P.size - 1) * width * 2.0 * np.pi), np.inf)
        inside = (theta >= 0) & (theta <= np.pi)
        return as_result(np.where(np.isnan(theta), np.nan, np.where(inside, out, 0.0)), dtype)

    def sample(self, size=None, *, rng=None):
        """Angles (radians) as MCX draws them: ``acos`` of :meth:`sample_mu`."""
        out = theta_from_mu(self.sample_mu(as_rng(rng).random(check_sample_size(size, bytes_per_item=24))))
        return out if out.ndim else out[()]

    def sample_directions(self, incident, size=None, *, rng=None):
        """Unit directions about ``incident`` (see :func:`phasedb.foundation.geometry.sample_directions`)."""
        return sample_directions(self, incident, size, rng=rng)

    def table(self) -> LookupTable:
        """MCX's reading as a :class:`~phasedb.phase.table.LookupTable` (``"linear-mu"``: the
        ``nphase - 1`` equal intervals of probability, read linearly in ``1 - cos theta``),
        in float64 on MCX's float32 values: what the transport (or any sampler of phasedb)
        takes to scatter exactly as MCX does, up to MCX's float32 arithmetic."""
        x = np.maximum.accumulate(1.0 - self._P64[::-1])  # from forward: 1 - cos, rising
        x[0], x[-1] = 0.0, 2.0
        return LookupTable(x, method="linear-mu", theta_max=np.pi)


def mcx_invcdf(profile: Profile, size: int = 1000, *, model: str = DEFAULT_MCX_MODEL,
               mcx_version: str = DEFAULT_MCX_VERSION) -> np.ndarray:
    """The MCX ``invcdf`` vector for ``profile``; see the module docstring.

    Parameters
    ----------
    profile : Profile
    size : int, optional
        Number of values ``n`` (at least 2); must be even for ``mcx_version="2022.10"``.
    model : {"linear-theta", "linear-mu"}, optional
        The profile's interpolation between measured angles; default the library's model
        (:data:`DEFAULT_MCX_MODEL`).
    mcx_version : {"2024.2", "2022.10"}, optional
        The MCX release that will read the vector (:data:`MCX_VERSIONS`).

    Returns
    -------
    ndarray, shape (n,)
        Non-decreasing ``cos theta`` values: ``v_1 = cos theta_max``, then the model's
        quantiles at cumulative fractions ``1 - (k - 1) / n`` from the forward direction.
    """
    n = check_size(size, "mcx", 2)
    if MCX_VERSIONS[check_mcx_version(mcx_version)] and n % 2:
        raise ParameterError(
            f"MCX invcdf size must be even for MCX {mcx_version} (v2022.10-v2023), got {n}: "
            "those releases round n + 2 up to an even length with an extra +1, a point mass "
            f"of probability 1/(n + 2) exactly forward; pass --size {n + 1} or {n - 1}, or "
            "--mcx-version 2024.2 for MCX v2024.2 and later"
        )
    p = profile.with_interpolation(model)
    q_back = np.arange(n) / n  # cumulative from the backward end of the measured range
    v = np.maximum.accumulate(np.clip(np.cos(p.ppf(1.0 - q_back)), -1.0, 1.0))
    return _edges_exact(v, np.cos(p.theta_upper[:-1]), p.cumulative[:-1])


def _edges_exact(v, mu_edges, cumulative):
    """Move one node of each interval that holds a bin edge so MCX's read-out meets the edge.

    MCX's cumulative is linear in ``cos theta`` between nodes; the model's has a kink at every
    bin edge, so an interval straddling an edge would move probability across it. The node
    on one side is moved so that the interval's line passes through the edge at the model's
    cumulative there (``x = 1 + n (1 - C_b)`` in units of ``1 / (n + 1)``): every bin then gets
    exactly ``n / (n + 1)`` of its probability. The side moved is the one that keeps the
    nodes monotone and does not touch an interval already fixed (nor ``v_1``, which ends the
    leak at ``theta_max``); an edge where neither can be moved (two edges within one
    interval, a bin narrower than ``1 / (n + 1)``) is left, and shows in the measured bin
    error.
    """
    n = v.size
    P = np.concatenate([[-1.0], v, [1.0]])
    fixed = np.zeros(P.size, dtype=bool)  # endpoints of intervals already made exact
    fixed[:2] = fixed[-1] = True  # -1, v_1 = cos theta_max (the leak's end) and +1 stay
    for e, c in sorted(zip(mu_edges, cumulative)):
        x = 1.0 + n * (1.0 - c)
        k = int(np.floor(x))
        f = x - k
        if not (1 <= k < n) or f <= 1e-9 or f >= 1.0 - 1e-9 or not (P[k] < e < P[k + 1]):
            continue
        new_lo = (e - f * P[k + 1]) / (1.0 - f)  # the interval takes the upper bin's slope
        new_hi = P[k] + (e - P[k]) / f  # ... or the lower bin's
        ok_lo = not fixed[k] and P[k - 1] <= new_lo <= e
        ok_hi = not fixed[k + 1] and e <= new_hi <= P[k + 2]
        if ok_lo and (not ok_hi or P[k] - new_lo <= new_hi - P[k + 1]):
            P[k] = new_lo
        elif ok_hi:
            P[k + 1] = new_hi
        else:
            continue
        fixed[k] = fixed[k + 1] = True
    return P[1:-1]


def mcx_metadata(profile, size, model, mcx_version) -> dict:
    """What the ``phasedb`` key of an MCX export records besides the profile's metadata."""
    return {
        "encoding": (
            "MCX Domain.InverseCDF (cfg['invcdf'] in pmcx/mcxlab): n non-decreasing cos theta "
            "values; MCX prepends -1 and appends +1 and samples cos theta linearly at "
            "u * (nphase - 1)"),
        "mcx_version": mcx_version,
        "mcx_rule": ("nphase = n + 2 (v2024.2 and later)" if not MCX_VERSIONS[mcx_version]
                     else "nphase = n + 2 rounded up to even (v2022.10-v2023)"),
        "model": model,
        "size": int(size),
        "leak_beyond_max": 1.0 / (int(size) + 1),
        "leak_note": ("MCX's first interval (-1 .. v_1 = cos theta_max) carries 1/(n + 1) "
                      "beyond the last measured angle, uniformly in cos theta, "
                      "1/(1 + cos theta_max) of it backward (the least any vector keeping the "
                      "profile's angles can send back); the other bins each keep n/(n + 1) of "
                      "their probability; forced_mass_effect gives its effect on R and T of a "
                      "thin slab"),
        "how_to_use": ("merge Domain.InverseCDF into your MCX JSON input (mcx -f; mcxcl -f runs it "
                       "on a CPU through an OpenCL CPU runtime), or pass the list as "
                       "cfg['invcdf'] to pmcx.run or pmcxcl.run (pmcx.json2mcx reads "
                       "Domain.InverseCDF from 0.8.1 on, not in 0.7.1)"),
        "one_table_per_run": ("MCX applies this one table to every medium of a run: one run per "
                              "wavelength and per stack whose scattering media all have this "
                              "profile; a stack of different tissues needs phasedb transport"),
    }


def write_mcx(profile, size, *, model=DEFAULT_MCX_MODEL, mcx_version=DEFAULT_MCX_VERSION):
    v = [float(f"{x:.9g}") for x in mcx_invcdf(profile, size, model=model,
                                                 mcx_version=mcx_version)]
    forced = forced_mass(MCXInverseCDF(v, mcx_version=mcx_version), profile.theta_max)
    doc = {
        "Domain": {"InverseCDF": v},
        "phasedb": profile_metadata(profile) | mcx_metadata(profile, size, model, mcx_version)
        | {"forced_mass": forced | {"note": (
            "probability per scattering event MCX puts beyond the last measured angle "
            "(uniform in cos theta from -1 to cos theta_max), the part of it with cos theta "
            "< 0, and the diffuse reflectance it adds by single scattering to a matched slab "
            "of optical thickness tau and albedo 1 (the profile itself reflects nothing in one "
            "event); the transport's measurement of the whole effect (multiple scattering "
            "included) is in docs/exports.md")}},
    }
    return json.dumps(doc, indent=1)


def forced_mass(dist: "MCXInverseCDF", theta_max: float, *, tau: float = 1.0) -> dict:
    """The probability MCX's first interval forces beyond ``theta_max`` and what it does
    to a slab by single scattering (no transport needed; quadrature in ``cos theta``).

    For a matched slab of optical thickness ``tau`` and albedo 1 lit at normal incidence,
    light scattered once into ``mu' < 0`` at depth ``t`` leaves through the top with
    probability ``exp(-t / |mu'|)``, so the forced mass adds to the reflectance

        dR_1 = int_{-1}^{0} f(mu') (1 - exp(-tau (1 + 1/|mu'|))) / (1 + 1/|mu'|) dmu'

    with ``f`` its density in ``mu'`` (uniform over ``[-1, v_1]``, total ``1 / (nphase - 1)``).
    The profile itself sends nothing backward in one event, so this is the whole
    single-scattering reflectance of the export; multiple scattering adds more (measured by
    :func:`phasedb.validation.transport_check.mcx_against_measured`).

    Returns
    -------
    dict
        ``mass`` (probability per scattering event beyond ``theta_max``), ``backward``
        (of which ``cos theta < 0``), ``single_scattering_dR`` at ``tau`` and ``tau``.
    """
    P = dist._P64
    mass = 1.0 / (P.size - 1)
    v1 = float(P[1])
    density = mass / (v1 + 1.0) if v1 > -1.0 else 0.0
    x, w = gauss_legendre(64)
    hi = min(v1, 0.0)  # the backward part: [-1, min(v_1, 0)]
    mu = 0.5 * (hi + 1.0) * x + 0.5 * (hi - 1.0)
    k = 1.0 + 1.0 / np.abs(mu)
    dR = float(density * 0.5 * (hi + 1.0) * np.sum(w * (1.0 - np.exp(-tau * k)) / k))
    if v1 <= -1.0:  # a point mass straight back
        dR = mass * (1.0 - math.exp(-2.0 * tau)) / 2.0
    back = mass if v1 <= 0.0 else density * 1.0
    return {"mass": mass, "backward": float(back), "single_scattering_dR": dR, "tau": float(tau),
            "beyond_deg": math.degrees(theta_max)}


def read_mcx(text, *, mcx_version=None):
    """``(MCXInverseCDF, metadata)`` from an MCX JSON input or fragment, or a bare list.

    The rule is ``mcx_version`` if given, else the one the file's ``phasedb`` metadata names,
    else the current one.
    """
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DataFileError(f"MCX input: not valid JSON ({exc})") from None
    v = doc.get("Domain", {}).get("InverseCDF") if isinstance(doc, dict) else None
    if v is None and isinstance(doc, list):
        v = doc
    if v is None:
        raise DataFileError("MCX input has no Domain.InverseCDF array")
    meta = doc.get("phasedb", {}) if isinstance(doc, dict) else {}
    version = mcx_version or meta.get("mcx_version", DEFAULT_MCX_VERSION)
    return MCXInverseCDF(v, mcx_version=version), meta


def pmcx_snippet(invcdf_path: str = "epi436.json") -> str:
    """Python lines that load a phasedb MCX export into a pmcx ``cfg`` (README recipe)."""
    return (
        "import json\n"
        "from pathlib import Path\n"
        f"doc = json.loads(Path({invcdf_path!r}).read_text())\n"
        "cfg['invcdf'] = doc['Domain']['InverseCDF']  # pmcx reads cfg['invcdf'], not Domain\n"
    )


def mcx_input(invcdf, *, photons: int = 100000, dim: int = 60, mua_per_mm: float = 0.005,
              mus_per_mm: float = 1.0, n: float = 1.37, seed: int = 29012392) -> dict:
    """A complete MCX JSON input (``mcx -f``) that uses ``invcdf`` as the phase function.

    A ``dim``-voxel cube (1 mm voxels) of one medium, the source at the centre of its top
    face pointing in +z: the structure of MCX's own ``example/shapetest/jsonshape_allinone.json``
    (``Domain.Dim/OriginType/Step/Media``, ``Shapes`` with a ``Grid``, ``Session``,
    ``Forward``, ``Optode.Source``), with ``Domain.InverseCDF`` added, which
    ``mcx_loadjson`` (src/mcx_utils.c) reads as ``cfg->invcdf``. Medium 0 is the background;
    MCX ignores the ``g`` of medium 1 once an inverse CDF is given (``nphase > 2``). MCX's
    own loader and validation accept it (``tests/test_mcx_parser.py``).

    Returns
    -------
    dict
        JSON-ready; write it with ``json.dump``.
    """
    v = [float(f"{x:.9g}") for x in np.asarray(invcdf, dtype=np.float64)]
    return {
        "Domain": {
            "Dim": [dim, dim, dim], "OriginType": 1, "Step": [1.0, 1.0, 1.0],
            "Media": [{"mua": 0.0, "mus": 0.0, "g": 1.0, "n": 1.0},
                      {"mua": mua_per_mm, "mus": mus_per_mm, "g": 0.0, "n": n}],
            "InverseCDF": v,
        },
        "Shapes": [{"Grid": {"Tag": 1, "Size": [dim, dim, dim]}}],
        "Session": {"Photons": int(photons), "RNGSeed": int(seed), "ID": "phasedb"},
        "Forward": {"T0": 0.0, "T1": 5e-09, "Dt": 5e-09},
        "Optode": {"Source": {"Pos": [dim / 2, dim / 2, 0.0], "Dir": [0.0, 0.0, 1.0]}},
    }


def _check_options(options) -> None:
    check_model_option(options)
    if "mcx_version" in options:
        check_mcx_version(options["mcx_version"])


def _metadata(profile, read_meta, model, options) -> dict:
    return profile_document_metadata(profile, read_meta, model, options) | {
        "mcx_version": options.get("mcx_version", read_meta.get("mcx_version"))}


#: The registry entry (:data:`phasedb.export.formats.EXPORT_FORMATS`); peak memory measured
#: with /usr/bin/time at --size 262144.
MCX = ExportFormat(
    "mcx", ".json", 1000, write_mcx, read_mcx, ("model", "mcx_version"),
    "MCX Domain.InverseCDF vector (increasing cos theta)", default_model=DEFAULT_MCX_MODEL,
    peak_bytes_per_value=160, check_options=_check_options, metadata_of=_metadata)
