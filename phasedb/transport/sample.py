"""The layered sample a transport run traces: layers, ambient media, beam, tallies.

A :class:`Sample` is a stack of plane-parallel layers (MCML's geometry: Wang, Jacques and
Zheng 1995), the top at z = 0 and z growing downwards, between an ambient medium above
(``n_above``) and one below (``n_below``). Each :class:`Layer` has a thickness, a refractive
index, absorption and scattering coefficients and a phase function. A layer with
``mu_a_per_mm = mu_s_per_mm = 0`` is glass (MCML's convention): light crosses it from
boundary to boundary.

A layer's ``phase`` is a string or any phasedb distribution object:

``"hg:G"``                   Henyey-Greenstein with mean cosine G
``"isotropic"``              uniform over the sphere
``"two-term-hg:G1,G2,W"``    W p_G1 + (1 - W) p_G2
``"mhg:BETA,G"``             modified HG, (1 - BETA) p_G + BETA 3 cos^2 / (4 pi)
``"ihg:BETA,G"``             isotropic fraction BETA plus HG
``"gk:ALPHA,G"``             Gegenbauer kernel
``"ff:N,MU"``                Fournier-Forand (relative index N, Junge slope MU)
``"mie:MEDIAN_DIAMETER_UM,SPREAD,M_REL"``   log-normal suspension of spheres (Mie theory) at
                             the layer's ``wavelength_nm``, in a host of the layer's index
                             ``n`` (needs miepython)
``"measured"``               the database's profile of ``tissue`` at ``wavelength_nm``,
                             through the default look-up table (interpolated wavelengths carry
                             their estimated error into the result's metadata)
``"hg-fit"``                 HG with the RMS-fitted g of that same profile
``"hg-fit-truncated"``       that fitted HG truncated at the profile's last measured angle and
                             renormalised (the fit's own model,
                             :class:`phasedb.phase.truncated.TruncatedHG`): the control that
                             separates the profile's shape from its missing tail

Samples come from Python (:class:`Sample`, :class:`Layer`) or from TOML
(:meth:`Sample.from_toml`; examples/two_layer_skin.toml documents every key)::

    photons = 1000000
    seed = 1
    [ambient]
    n_above = 1.0
    n_below = 1.0
    [beam]                       # optional
    incidence_deg = 0.0          # polar angle of the pencil beam in the medium above
    [[layers]]
    thickness_mm = 0.02
    n = 1.5
    mu_a_per_mm = 0.5
    mu_s_per_mm = 100.0
    phase = "measured"
    tissue = "stratum_corneum"
    wavelength_nm = 436          # a number, or a list for a sweep
    [tally]
    angle_bins = 30              # or angle_edges_deg = [0, 2.5, 7.5, ...]
    radial_bins = 0              # > 0: R(r) and T(r) in radial_bins rings up to radial_max_mm
    radial_max_mm = 1.0
    dz_mm = 0.1                  # MCML's grid (all five or none): A(z), A(r, z), fluence,
    nz = 40                      # Rd(r, alpha), Tt(r, alpha) and their sums, as MCML
    dr_mm = 0.1                  # defines them (phasedb.transport.tallies.Grid)
    nr = 50
    na = 1

Every bad value is a :class:`~phasedb.scene.SceneError` naming its TOML key path
(``layers[1].mu_s_per_mm``), the value and the way out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from ..foundation.errors import ParameterError
from ..foundation.numerics import parse_number
from ..phase.families import FAMILIES, phase_syntax
from ..spectral import mie_suspension as _mie  # noqa: F401 (registers the family "mie")
from .tallies import Grid
from ..scene.scene import (
    SceneError,
    choice_at,
    extrapolation_policies,
    key_error,
    load_toml,
    no_unknown_keys,
    read_toml_file,
    number_at,
    string_at,
    table_at,
    type_name,
)

__all__ = ["Layer", "Sample", "PHASE_KINDS", "parse_phase", "DEFAULT_ANGLE_BINS", "check_number"]

#: The phase names that take no parameters (the sphere and the database's profiles).
_PLAIN_PHASES = ("isotropic", "measured", "hg-fit", "hg-fit-truncated")

#: The phase-function names a layer's ``phase`` string may start with: the plain names and
#: every analytic family of :data:`phasedb.phase.families.FAMILIES` (``"NAME:P1,P2"``).
PHASE_KINDS = _PLAIN_PHASES + tuple(FAMILIES)

#: Exit-angle bins over [0, 90] degrees when the file names none (MCML reads the number,
#: ``na``, from its input; phasedb's default is 30, 3 degrees each).
DEFAULT_ANGLE_BINS = 30

#: Largest ratio of two refractive indices of a stack: its square stays finite.
MAX_INDEX_RATIO = 1e150
#: Deepest a layer may reach, in its own mean free paths: a step of one free path then moves
#: a packet by at least 2**12 units in the last place of its depth.
MAX_DEPTH_IN_FREE_PATHS = 2.0**40
#: Most steps a packet may be expected to take at worst (the collisions its weight lasts, or
#: the square of the stack's optical thickness a random walk needs to leave it).
MAX_STEPS = 1e12

_TOP_KEYS = ("photons", "seed", "ambient", "beam", "layers", "tally")
_AMBIENT_KEYS = ("n_above", "n_below")
_BEAM_KEYS = ("incidence_deg",)
_LAYER_KEYS = (
    "thickness_mm", "n", "mu_a_per_mm", "mu_s_per_mm", "phase", "tissue", "wavelength_nm",
    "extrapolate",
)
_GRID_KEYS = ("dz_mm", "nz", "dr_mm", "nr", "na")
_TALLY_KEYS = ("angle_bins", "angle_edges_deg", "radial_bins", "radial_max_mm") + _GRID_KEYS
_NEEDS_TISSUE = ("measured", "hg-fit", "hg-fit-truncated")


def _phase_forms() -> str:
    forms = ['"isotropic"', '"measured"', '"hg-fit"', '"hg-fit-truncated"']
    forms += [f'"{phase_syntax(f)}"' for f in FAMILIES.values()]
    return ", ".join(forms)


def _phase_numbers(parts, key: str, text: str) -> list:
    """The parameters of a phase string as finite floats (one call, so that one shared number
    parser can replace it)."""
    values = []
    for p in parts:
        v = parse_number(p)  # plain ASCII decimals, as measurement files write them
        if v is None:
            raise ParameterError(f"{key} = {text!r}: {p!r} is not a number") from None
        if not math.isfinite(v):
            raise ParameterError(f"{key} = {text!r}: {p!r} is not finite")
        values.append(v)
    return values


def parse_phase(text: str, key: str = "phase"):
    """Split a phase string into ``(kind, parameters)``; ``key`` names it in errors.

    ``kind`` is a plain name (``"isotropic"``, ``"measured"``, ``"hg-fit"``) or a family of
    :data:`phasedb.phase.families.FAMILIES`, whose parameters follow the colon in the
    family's order and are checked by the family itself (``"mie"``'s at the layer's
    wavelength, later).

    >>> parse_phase("two-term-hg:0.9,-0.3,0.95")
    ('two-term-hg', (0.9, -0.3, 0.95))
    >>> parse_phase("gk:0.8,0.9")
    ('gk', (0.8, 0.9))
    """
    if not isinstance(text, str):
        raise ParameterError(f"{key} must be a string or a distribution, got {text!r}")
    kind, _, args = text.strip().partition(":")
    kind = kind.strip()
    if kind not in PHASE_KINDS:
        raise ParameterError(
            f"{key} = {text!r} is not a phase function; choose one of {_phase_forms()}")
    if kind in _PLAIN_PHASES:
        if args.strip():
            raise ParameterError(f"{key} = {text!r}: {kind!r} takes no parameters; write {kind!r}")
        return kind, ()
    entry = FAMILIES[kind]
    want = len(entry.parameters)
    parts = [p.strip() for p in args.split(",")] if args.strip() else []
    if len(parts) != want:
        raise ParameterError(
            f"{key} = {text!r} needs {want} number(s): write {phase_syntax(entry)!r}")
    values = _phase_numbers(parts, key, text)
    try:
        (entry.check or entry.build)(*values)
    except ParameterError as err:
        raise ParameterError(f"{key} = {text!r}: {err}") from None
    return kind, tuple(values)


def check_number(value, key, *, lo=None, lo_open=False, hi=None, way="") -> float:
    """``float(value)`` for a finite real number within ``[lo, hi]`` (``lo`` excluded with
    ``lo_open``), else a one-line ParameterError naming ``key`` and ending in ``way``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ParameterError(f"{key} must be a number, got {type_name(value)} {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ParameterError(f"{key} must be finite, got {value!r}{way}")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        rel = ">" if lo_open else ">="
        raise ParameterError(f"{key} = {value!r} must be {rel} {lo:g}{way}")
    if hi is not None and v > hi:
        raise ParameterError(f"{key} = {value!r} must be <= {hi:g}{way}")
    return v


@dataclass(frozen=True)
class Layer:
    """One plane-parallel layer.

    Parameters
    ----------
    thickness_mm : float
        > 0 and finite (a semi-infinite medium is a thick layer, as in MCML).
    n : float
        Refractive index, > 0.
    mu_a_per_mm, mu_s_per_mm : float
        Absorption and scattering coefficients in 1/mm, >= 0; both 0 make a glass layer.
    phase : str or distribution
        See the module docstring; a distribution object is any phasedb phase function
        (HenyeyGreenstein, TwoTermHG, an analytic family of
        :data:`phasedb.phase.families.FAMILIES`, LookupTable, Profile).
    tissue : str, optional
        The database tissue of ``"measured"``, ``"hg-fit"`` and ``"hg-fit-truncated"``.
    wavelength_nm : float or sequence of float, optional
        Its wavelength; a sequence makes the run a sweep (one run per wavelength).
    extrapolate : str, optional
        Policy outside the tissue's measured range (:data:`phasedb.db.EXTRAPOLATIONS`);
        ``None`` refuses.
    """

    thickness_mm: float
    n: float
    mu_a_per_mm: float
    mu_s_per_mm: float
    phase: object = "isotropic"
    tissue: str | None = None
    wavelength_nm: object = None
    extrapolate: str | None = None

    def checked(self, where: str = "layer") -> "Layer":
        """This layer with numbers as floats, or a ParameterError naming ``where.key``."""
        t = check_number(self.thickness_mm, f"{where}.thickness_mm", lo=0.0, lo_open=True,
                          way="; give the thickness in mm (a thick layer for semi-infinite)")
        n = check_number(self.n, f"{where}.n", lo=0.0, lo_open=True)
        mua = check_number(self.mu_a_per_mm, f"{where}.mu_a_per_mm", lo=0.0)
        mus = check_number(self.mu_s_per_mm, f"{where}.mu_s_per_mm", lo=0.0)
        wl = self.wavelength_nm
        if isinstance(self.phase, str):
            kind, _ = parse_phase(self.phase, f"{where}.phase")
            if kind in FAMILIES and FAMILIES[kind].needs_wavelength and wl is None:
                raise ParameterError(
                    f"{where}.wavelength_nm is missing: phase {kind!r} is computed at the "
                    "layer's wavelength (nm, a number or a list)"
                )
            if kind in _NEEDS_TISSUE:
                if not isinstance(self.tissue, str) or not self.tissue.strip():
                    raise ParameterError(
                        f"{where}.tissue is missing: phase {kind!r} takes the profile of a "
                        "database tissue (e.g. tissue = \"epidermis\")"
                    )
                if wl is None:
                    raise ParameterError(
                        f"{where}.wavelength_nm is missing: phase {kind!r} needs the "
                        "wavelength of the profile (nm, a number or a list)"
                    )
        elif not (hasattr(self.phase, "ppf") or hasattr(self.phase, "mean_cosine")):
            raise ParameterError(
                f"{where}.phase = {self.phase!r} is neither a phase string nor a phasedb "
                "distribution (HenyeyGreenstein, TwoTermHG, LookupTable, Profile)"
            )
        if wl is not None:
            if isinstance(wl, (list, tuple, np.ndarray)):
                vals = list(np.asarray(wl, dtype=object).ravel())
                if not vals:
                    raise ParameterError(f"{where}.wavelength_nm is an empty list; give >= 1 nm value")
                wl = tuple(
                    check_number(v, f"{where}.wavelength_nm[{i}]", lo=0.0, lo_open=True)
                    for i, v in enumerate(vals)
                )
                if len(set(wl)) != len(wl):
                    raise ParameterError(f"{where}.wavelength_nm lists a wavelength twice")
            else:
                wl = check_number(wl, f"{where}.wavelength_nm", lo=0.0, lo_open=True)
        if self.extrapolate is not None:
            pol = [p for p in extrapolation_policies() if p != "error"]
            if self.extrapolate not in pol:
                names = ", ".join(repr(p) for p in pol)
                raise ParameterError(
                    f"{where}.extrapolate = {self.extrapolate!r} is not valid; choose one of {names}"
                )
        return replace(self, thickness_mm=t, n=n, mu_a_per_mm=mua, mu_s_per_mm=mus,
                       wavelength_nm=wl)

    @property
    def is_glass(self) -> bool:
        """No absorption and no scattering: MCML's glass layer."""
        return self.mu_a_per_mm == 0.0 and self.mu_s_per_mm == 0.0

    def phase_label(self) -> str:
        """The phase as written (strings) or as its repr (objects)."""
        return self.phase if isinstance(self.phase, str) else repr(self.phase)


@dataclass(frozen=True)
class Sample:
    """A validated layer stack with its ambient media, beam and tally choices.

    Parameters
    ----------
    layers : sequence of Layer
        Top to bottom.
    n_above, n_below : float
        Refractive indices of the ambient media.
    incidence_deg : float
        Polar angle of the pencil beam in the medium above, [0, 90).
    angle_bins : int
        Uniform exit-angle bins over [0, 90] degrees (MCML's ``da = pi / (2 na)``).
    angle_edges_deg : sequence of float, optional
        Explicit increasing bin edges in [0, 90] degrees instead (light outside them is in
        the totals only).
    radial_bins : int
        > 0 adds R(r) and T(r) in rings of width ``radial_max_mm / radial_bins``.
    radial_max_mm : float
    grid : Grid, optional
        MCML's tally grid (:class:`phasedb.transport.tallies.Grid`): adds A(r, z), Rd(r,
        alpha), Tt(r, alpha) and the arrays MCML derives from them.
    photons, seed : int, optional
        Defaults from the TOML file; :func:`phasedb.transport.run` arguments override them.
    """

    layers: tuple
    n_above: float = 1.0
    n_below: float = 1.0
    incidence_deg: float = 0.0
    angle_bins: int = DEFAULT_ANGLE_BINS
    angle_edges_deg: tuple | None = None
    radial_bins: int = 0
    radial_max_mm: float = 1.0
    grid: Grid | None = None
    photons: int | None = None
    seed: int | None = None
    text: str = field(default="", compare=False, repr=False)

    def __post_init__(self):
        layers = tuple(self.layers)
        if not layers:
            raise ParameterError("layers is empty; a sample needs at least one [[layers]] table")
        checked = []
        for i, lay in enumerate(layers):
            if not isinstance(lay, Layer):
                raise ParameterError(f"layers[{i}] must be a Layer, got {lay!r}")
            checked.append(lay.checked(f"layers[{i}]"))
        object.__setattr__(self, "layers", tuple(checked))
        for name in ("n_above", "n_below"):
            object.__setattr__(
                self, name, check_number(getattr(self, name), f"ambient.{name}", lo=0.0, lo_open=True)
            )
        inc = check_number(self.incidence_deg, "beam.incidence_deg", lo=0.0)
        if inc >= 90.0:
            raise ParameterError(f"beam.incidence_deg = {inc:g} must be below 90 (grazing light never enters)")
        object.__setattr__(self, "incidence_deg", inc)
        if self.angle_edges_deg is not None:
            edges = [check_number(v, f"tally.angle_edges_deg[{i}]", lo=0.0, hi=90.0)
                     for i, v in enumerate(self.angle_edges_deg)]
            if len(edges) < 2:
                raise ParameterError("tally.angle_edges_deg needs at least 2 edges (1 bin)")
            for i in range(1, len(edges)):
                if not edges[i] > edges[i - 1]:
                    raise ParameterError(
                        f"tally.angle_edges_deg[{i}] = {edges[i]:g} is not above the edge "
                        f"before it ({edges[i - 1]:g}); list increasing edges"
                    )
            object.__setattr__(self, "angle_edges_deg", tuple(edges))
        else:
            na = self.angle_bins
            if isinstance(na, bool) or not isinstance(na, (int, np.integer)) or not 1 <= na <= 100_000:
                raise ParameterError(
                    f"tally.angle_bins = {na!r} must be an integer in [1, 100000]"
                )
            object.__setattr__(self, "angle_bins", int(na))
        nr = self.radial_bins
        if isinstance(nr, bool) or not isinstance(nr, (int, np.integer)) or not 0 <= nr <= 1_000_000:
            raise ParameterError(f"tally.radial_bins = {nr!r} must be an integer in [0, 1000000]")
        object.__setattr__(self, "radial_bins", int(nr))
        object.__setattr__(
            self, "radial_max_mm",
            check_number(self.radial_max_mm, "tally.radial_max_mm", lo=0.0, lo_open=True),
        )
        if self.grid is not None and not isinstance(self.grid, Grid):
            raise ParameterError(f"grid must be a phasedb.transport.tallies.Grid, got {self.grid!r}")
        if self.photons is not None:
            object.__setattr__(self, "photons", check_photons(self.photons, "photons"))
        if self.seed is not None:
            object.__setattr__(self, "seed", check_seed(self.seed, "seed"))
        self.wavelengths_nm  # noqa: B018 - validates that the sweeps agree
        self._check_derived()

    def _check_derived(self) -> None:
        """Refuse a stack whose derived quantities the photon loop cannot represent.

        Each input may be finite while what the loop computes from them is not: mu_a + mu_s
        may overflow (a packet then never moves and never loses weight), a mean free path
        1 / mu_t may overflow, or be too short for a double to move a packet at the depth
        of its layer (it would stall there), a boundary may round onto the one above it,
        a ratio of indices may overflow once squared (Fresnel, critical angles), and a
        packet's number of steps may be beyond counting (see :data:`MAX_STEPS`).
        """
        from .photon_loop import WEIGHT_THRESHOLD

        n_all = [self.n_above, self.n_below] + [lay.n for lay in self.layers]
        if max(n_all) / min(n_all) > MAX_INDEX_RATIO:
            raise ParameterError(
                f"refractive indices from {min(n_all):g} to {max(n_all):g} differ by more than "
                f"a factor {MAX_INDEX_RATIO:g}: their squared ratios overflow in Fresnel's "
                "formulas; give indices of real media"
            )
        z = 0.0
        slowest = 0.0  # the most collisions a packet's weight can last (least absorbing layer)
        tau_total = 0.0
        for i, lay in enumerate(self.layers):
            where = f"layers[{i}]"
            top, z = z, z + lay.thickness_mm
            if not (math.isfinite(z) and z > top):
                raise ParameterError(
                    f"{where}.thickness_mm = {lay.thickness_mm:g} puts its bottom at {z:g} mm, "
                    f"{'beyond the largest double' if not math.isfinite(z) else 'where a double cannot tell it from its top'} "
                    f"({top:g} mm); give a thickness the stack can hold"
                )
            mu_t = lay.mu_a_per_mm + lay.mu_s_per_mm
            if mu_t == 0.0:
                continue  # glass: boundary to boundary
            if not (math.isfinite(mu_t) and math.isfinite(1.0 / mu_t)):
                raise ParameterError(
                    f"{where}: mu_a_per_mm + mu_s_per_mm = {mu_t:g} 1/mm has no finite mean "
                    "free path (1/mu_t); give coefficients whose sum and reciprocal are finite"
                )
            if z * mu_t > MAX_DEPTH_IN_FREE_PATHS:
                raise ParameterError(
                    f"{where}: a mean free path of {1.0 / mu_t:.3g} mm is too short for a double "
                    f"to move a packet at the layer's depth of {z:g} mm ({z * mu_t:.3g} free paths, "
                    f"more than {MAX_DEPTH_IN_FREE_PATHS:.3g}): packets would stall; use a "
                    "thinner layer (a few hundred free paths are already semi-infinite)"
                )
            tau_total += lay.thickness_mm * mu_t
            albedo = lay.mu_s_per_mm / mu_t
            if albedo >= 1.0:
                slowest = math.inf
            elif albedo > 0.0:
                # weight albedo**k falls below the roulette threshold after k collisions
                slowest = max(slowest, math.log(WEIGHT_THRESHOLD) / math.log(albedo))
        # A packet stops when its weight is spent or when it leaves the stack, which a
        # random walk of free paths does after about tau**2 steps.
        steps = min(slowest, tau_total * tau_total + tau_total)
        if steps > MAX_STEPS:
            raise ParameterError(
                f"a packet may take about {steps:.3g} steps in this stack (optical thickness "
                f"{tau_total:.3g} with scarcely any absorption), more than {MAX_STEPS:.0e}: "
                "a single packet could run for hours; use thinner or more absorbing layers"
            )

    # -- derived ---------------------------------------------------------------------------
    @property
    def edges_deg(self) -> np.ndarray:
        """The exit-angle bin edges in degrees, shape (bins + 1,)."""
        if self.angle_edges_deg is not None:
            return np.array(self.angle_edges_deg, dtype=float)
        return np.linspace(0.0, 90.0, self.angle_bins + 1)

    @property
    def wavelengths_nm(self):
        """The sweep's wavelengths (a tuple), or None when no layer gives a list."""
        sweep, first = None, None
        for i, lay in enumerate(self.layers):
            if isinstance(lay.wavelength_nm, tuple):
                if sweep is None:
                    sweep, first = lay.wavelength_nm, i
                elif lay.wavelength_nm != sweep:
                    raise ParameterError(
                        f"layers[{i}].wavelength_nm differs from layers[{first}].wavelength_nm; "
                        "a sweep runs every listing layer at the same wavelengths: give the "
                        "same list (or one number for a fixed wavelength)"
                    )
        return sweep

    def at_wavelength(self, k: int) -> "Sample":
        """The sample of step ``k`` of the sweep: every listed wavelength replaced by its k-th."""
        sweep = self.wavelengths_nm
        if sweep is None:
            return self
        layers = tuple(
            replace(lay, wavelength_nm=lay.wavelength_nm[k])
            if isinstance(lay.wavelength_nm, tuple) else lay
            for lay in self.layers
        )
        return replace(self, layers=layers)

    def to_dict(self) -> dict:
        """A JSON-ready description (recorded in results)."""
        return {
            "ambient": {"n_above": self.n_above, "n_below": self.n_below},
            "beam": {"incidence_deg": self.incidence_deg},
            "layers": [
                {
                    "thickness_mm": lay.thickness_mm,
                    "n": lay.n,
                    "mu_a_per_mm": lay.mu_a_per_mm,
                    "mu_s_per_mm": lay.mu_s_per_mm,
                    "phase": lay.phase_label(),
                    "tissue": lay.tissue,
                    "wavelength_nm": list(lay.wavelength_nm)
                    if isinstance(lay.wavelength_nm, tuple) else lay.wavelength_nm,
                    "extrapolate": lay.extrapolate,
                }
                for lay in self.layers
            ],
            "tally": {
                "angle_edges_deg": self.edges_deg.tolist(),
                "radial_bins": self.radial_bins,
                "radial_max_mm": self.radial_max_mm,
                "grid": None if self.grid is None else self.grid.to_dict(),
            },
        }

    # -- TOML ------------------------------------------------------------------------------
    @classmethod
    def from_file(cls, path) -> "Sample":
        """Read and validate the sample file at ``path`` (errors name the file)."""
        return cls.from_toml(read_toml_file(path, "sample"), source=str(path))

    @classmethod
    def from_toml(cls, text: str, *, source: str = "sample") -> "Sample":
        """Parse and validate sample TOML ``text``; ``source`` names it in messages.

        Raises
        ------
        SceneError
            Invalid TOML, an unknown or missing key, a wrong type or a bad value, each named
            by its key path.
        """
        where = source
        doc = load_toml(text, where, "sample")
        no_unknown_keys(doc, _TOP_KEYS, "", where)
        if "layers" not in doc:
            raise key_error(where, "layers is missing; add one [[layers]] table per layer, top first")
        kw = {}
        for key in ("photons", "seed"):
            if key in doc:
                v = doc[key]
                if isinstance(v, bool) or not isinstance(v, int):
                    raise key_error(where, f"{key} must be an integer, got {type_name(v)} {v!r}")
                kw[key] = v
        amb = table_at(doc.get("ambient", {}), "ambient", where)
        no_unknown_keys(amb, _AMBIENT_KEYS, "ambient.", where)
        for k in _AMBIENT_KEYS:
            if k in amb:
                kw[k] = number_at(amb[k], f"ambient.{k}", where)
        beam = table_at(doc.get("beam", {}), "beam", where)
        no_unknown_keys(beam, _BEAM_KEYS, "beam.", where)
        if "incidence_deg" in beam:
            kw["incidence_deg"] = number_at(beam["incidence_deg"], "beam.incidence_deg", where)
        tally = table_at(doc.get("tally", {}), "tally", where)
        no_unknown_keys(tally, _TALLY_KEYS, "tally.", where)
        if "angle_bins" in tally and "angle_edges_deg" in tally:
            raise key_error(where, "tally.angle_bins and tally.angle_edges_deg are both given; keep one")
        for k in ("angle_bins", "radial_bins"):
            if k in tally:
                v = tally[k]
                if isinstance(v, bool) or not isinstance(v, int):
                    raise key_error(where, f"tally.{k} must be an integer, got {type_name(v)} {v!r}")
                kw[k] = v
        if "angle_edges_deg" in tally:
            e = tally["angle_edges_deg"]
            if not isinstance(e, list):
                raise key_error(where, f"tally.angle_edges_deg must be an array of degrees, got {type_name(e)} {e!r}")
            kw["angle_edges_deg"] = tuple(
                number_at(v, f"tally.angle_edges_deg[{i}]", where) for i, v in enumerate(e)
            )
        if "radial_max_mm" in tally:
            kw["radial_max_mm"] = number_at(tally["radial_max_mm"], "tally.radial_max_mm", where)
        given = [k for k in _GRID_KEYS if k in tally]
        if given:
            missing = [k for k in _GRID_KEYS if k not in tally]
            if missing:
                raise key_error(where, f"tally.{missing[0]} is missing: MCML's grid needs all of "
                                       "dz_mm, nz, dr_mm, nr and na (or none of them)")
            for k in ("nz", "nr", "na"):
                v = tally[k]
                if isinstance(v, bool) or not isinstance(v, int):
                    raise key_error(where, f"tally.{k} must be an integer, got {type_name(v)} {v!r}")
            try:
                kw["grid"] = Grid(dz_mm=number_at(tally["dz_mm"], "tally.dz_mm", where),
                                  nz=tally["nz"], dr_mm=number_at(tally["dr_mm"], "tally.dr_mm", where),
                                  nr=tally["nr"], na=tally["na"])
            except SceneError:
                raise
            except ParameterError as exc:
                raise key_error(where, str(exc)) from None

        raw = doc["layers"]
        if isinstance(raw, dict) or not isinstance(raw, list) or not raw:
            raise key_error(
                where,
                "layers must be an array of tables: write [[layers]] (double brackets) before "
                "each layer, top first",
            )
        layers = []
        for i, m in enumerate(raw):
            key = f"layers[{i}]"
            if not isinstance(m, dict):
                raise key_error(where, f"{key} must be a table, got {type_name(m)} {m!r}")
            no_unknown_keys(m, _LAYER_KEYS, f"{key}.", where)
            for k in ("thickness_mm", "n", "mu_a_per_mm", "mu_s_per_mm"):
                if k not in m:
                    raise key_error(where, f"{key}.{k} is missing")
            vals = {k: number_at(m[k], f"{key}.{k}", where)
                    for k in ("thickness_mm", "n", "mu_a_per_mm", "mu_s_per_mm")}
            phase = string_at(m.get("phase", "isotropic"), f"{key}.phase", where)
            tissue = string_at(m["tissue"], f"{key}.tissue", where) if "tissue" in m else None
            wl = m.get("wavelength_nm")
            if wl is not None:
                if isinstance(wl, list):
                    wl = tuple(number_at(v, f"{key}.wavelength_nm[{j}]", where) for j, v in enumerate(wl))
                else:
                    wl = number_at(wl, f"{key}.wavelength_nm", where)
            pol = None
            if "extrapolate" in m:
                pol = choice_at(m["extrapolate"], f"{key}.extrapolate", extrapolation_policies(), where)
                pol = None if pol == "error" else pol
            layers.append(Layer(phase=phase, tissue=tissue, wavelength_nm=wl, extrapolate=pol, **vals))
        try:
            return cls(layers=tuple(layers), text=text, **kw)
        except SceneError:
            raise
        except ParameterError as exc:
            raise key_error(where, str(exc)) from None


def check_photons(photons, key: str = "photons") -> int:
    """``photons`` as an int >= 1, or a ParameterError naming ``key``."""
    if isinstance(photons, bool) or not isinstance(photons, (int, np.integer)):
        raise ParameterError(f"{key} must be an integer, got {photons!r}")
    if not 1 <= photons <= 2**62:
        raise ParameterError(f"{key} = {photons} must be at least 1 (and below 2**62)")
    return int(photons)


def check_seed(seed, key: str = "seed") -> int:
    """``seed`` as an int >= 0 (numpy SeedSequence entropy), or a ParameterError."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ParameterError(f"{key} must be a non-negative integer, got {seed!r}")
    if seed < 0:
        raise ParameterError(f"{key} = {seed} must be >= 0")
    return int(seed)
