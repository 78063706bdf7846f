"""The tally registry: every quantity a batch's tally row holds, its name, shape and meaning.

One table (:data:`TALLIES`) says what the photon loop scores; from it come the offsets the
compiled loop writes at (:func:`tally_layout`), the arrays a result estimates
(:meth:`phasedb.transport.TransportResult.estimate`) and what its ``to_dict`` and the
``.mco`` writer report. A tally's shape is named by sizes (:data:`SIZES`) that a run fixes:
the number of layers, of exit-angle bins, of rings of the radial tally and the three sizes
of MCML's grid (:class:`Grid`). A tally whose size is zero (no grid) takes no room.

Two families of exit tallies are kept side by side, both documented in the method document:

- phasedb's own (``r_angle``, ``t_angle``, ``r_radial``, ``t_radial``): the angle tallies
  hold scattered light only (the unscattered parts are scalars of their own), the radial
  ones only what leaves inside their outer ring;
- MCML 1.2.2's (``a_rz``, ``rd_ra``, ``tt_ra`` on :class:`Grid`): every packet that leaves
  is scored, the unscattered beam included (it lands in the first angle bin), and whatever
  lies beyond the grid is collected in its last cell along that axis, as MCML's ``Drop``,
  ``RecordR`` and ``RecordT`` do. Their 1-D arrays (``A_z``, ``Rd_r``, ``Rd_a``, ...) are sums
  of these, made when a result is read (:mod:`phasedb.transport.mcml`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..foundation.errors import ParameterError

__all__ = ["Tally", "TALLIES", "TALLY_ID", "SIZES", "Layout", "tally_layout", "Grid",
           "MCML_PI", "MAX_GRID_SIZE"]

#: MCML 1.2.2's ``PI`` (mcml.h), used for its angle step ``da = 0.5 PI / na`` and in its
#: normalisations; kept so that phasedb's MCML arrays are MCML's to the last digit printed.
MCML_PI = 3.1415926

#: MCML stores nz, nr and na as C ``short``: at most 32767 each.
MAX_GRID_SIZE = 32767


@dataclass(frozen=True)
class Tally:
    """One entry of the registry.

    Attributes
    ----------
    name : str
        The key of :meth:`Layout.slice` and of ``TransportResult.estimate``.
    sizes : tuple of str
        The names (from :data:`SIZES`) of its axes, outermost first; ``()`` for a scalar.
    meaning : str
        What is summed into it (weights of packets, per batch).
    """

    name: str
    sizes: tuple
    meaning: str


#: Every tally of a batch row, in row order (scalars first).
TALLIES = (
    Tally("specular", (), "specular reflection at entry"),
    Tally("diffuse_r", (), "everything leaving the top after entry (MCML's Rd)"),
    Tally("unscattered_r", (), "the part of diffuse_r that never scattered"),
    Tally("total_t", (), "everything leaving the bottom (MCML's Tt)"),
    Tally("unscattered_t", (), "the part of total_t that never scattered"),
    Tally("roulette_gain", (), "weight Russian roulette added to survivors"),
    Tally("roulette_loss", (), "weight of packets roulette ended"),
    Tally("lost", (), "horizontal packets in glass (MCML kills them)"),
    Tally("absorbed_by_layer", ("layers",), "absorbed weight per layer"),
    Tally("r_angle", ("angles",), "scattered light leaving the top, by exit angle"),
    Tally("t_angle", ("angles",), "scattered light leaving the bottom, by exit angle"),
    Tally("r_radial", ("rings",), "light leaving the top, by ring (inside the last ring only)"),
    Tally("t_radial", ("rings",), "light leaving the bottom, by ring (inside the last ring only)"),
    Tally("a_rz", ("grid_r", "grid_z"), "absorbed weight on MCML's grid (MCML's A_rz, unscaled)"),
    Tally("rd_ra", ("grid_r", "grid_a"), "all light leaving the top on MCML's grid (Rd_ra)"),
    Tally("tt_ra", ("grid_r", "grid_a"), "all light leaving the bottom on MCML's grid (Tt_ra)"),
)

#: Tally name -> its position in :data:`TALLIES` (the compiled loop's index of its offset).
TALLY_ID = {t.name: i for i, t in enumerate(TALLIES)}

#: The sizes a tally's shape is made of.
SIZES = ("layers", "angles", "rings", "grid_r", "grid_z", "grid_a")


class Layout:
    """Where each tally lives in a batch row, for given sizes.

    Attributes
    ----------
    sizes : dict
        Size name -> its value.
    offsets : ndarray, shape (len(TALLIES) + 1,), int64
        Tally ``k`` occupies ``row[offsets[k]:offsets[k + 1]]`` (C order for 2-D tallies);
        the compiled loop receives this array.
    size : int
        Length of a row.
    """

    def __init__(self, sizes: dict):
        missing = [s for s in SIZES if s not in sizes]
        if missing:
            raise ValueError(f"tally_layout needs the sizes {missing}")
        self.sizes = {s: int(sizes[s]) for s in SIZES}
        lengths = [math.prod(self.sizes[s] for s in t.sizes) for t in TALLIES]
        self.offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
        self.size = int(self.offsets[-1])

    def shape(self, name: str) -> tuple:
        """The shape of tally ``name`` (``(1,)`` for a scalar)."""
        t = TALLIES[self._id(name)]
        return tuple(self.sizes[s] for s in t.sizes) or (1,)

    def slice(self, name: str) -> slice:
        """The slice of a row that holds tally ``name``."""
        k = self._id(name)
        return slice(int(self.offsets[k]), int(self.offsets[k + 1]))

    def view(self, rows: np.ndarray, name: str) -> np.ndarray:
        """Tally ``name`` of ``rows`` (..., size) as (..., *shape)."""
        return rows[..., self.slice(name)].reshape(rows.shape[:-1] + self.shape(name))

    def names(self):
        """The tallies that take room in this layout."""
        return [t.name for t in TALLIES if self.slice(t.name).stop > self.slice(t.name).start]

    def __getitem__(self, name: str) -> slice:
        """``layout[name]`` is :meth:`slice`."""
        return self.slice(name)

    @staticmethod
    def _id(name):
        try:
            return TALLY_ID[name]
        except KeyError:
            names = ", ".join(TALLY_ID)
            raise ParameterError(f"no tally named {name!r}; the tallies are {names}") from None


def tally_layout(n_layers: int, n_angle: int, n_radial: int, grid: "Grid | None" = None) -> Layout:
    """The :class:`Layout` of a run with ``n_layers`` layers, ``n_angle`` exit-angle bins,
    ``n_radial`` rings and MCML's ``grid`` (None: no grid tallies)."""
    g = grid.shape if grid is not None else (0, 0, 0)
    return Layout(dict(layers=n_layers, angles=n_angle, rings=n_radial,
                       grid_r=g[0], grid_z=g[1], grid_a=g[2]))


@dataclass(frozen=True)
class Grid:
    """MCML's tally grid (its input's ``dz dr`` and ``nz nr na``), in millimetres.

    Depth bins ``[iz dz, (iz + 1) dz)``, rings ``[ir dr, (ir + 1) dr)`` and exit-angle bins
    ``[ia da, (ia + 1) da)`` with ``da = 0.5 MCML_PI / na``; what lies beyond the last bin of an
    axis is collected in that bin (MCML's overflow rule).

    Parameters
    ----------
    dz_mm, dr_mm : float
        Bin depth and ring width, > 0 (mm).
    nz, nr, na : int
        Numbers of depth bins, rings and exit-angle bins over [0, 90] degrees, each in
        [1, 32767] (MCML's ``short``).
    """

    dz_mm: float
    nz: int
    dr_mm: float
    nr: int
    na: int

    def __post_init__(self):
        for name in ("dz_mm", "dr_mm"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)) \
                    or not math.isfinite(v) or v <= 0:
                raise ParameterError(f"tally.{name} = {v!r} must be a finite number > 0 (mm)")
            object.__setattr__(self, name, float(v))
        for name in ("nz", "nr", "na"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) \
                    or not 1 <= v <= MAX_GRID_SIZE:
                raise ParameterError(
                    f"tally.{name} = {v!r} must be an integer in [1, {MAX_GRID_SIZE}] "
                    "(MCML keeps grid sizes in a C short)"
                )
            object.__setattr__(self, name, int(v))

    @property
    def shape(self) -> tuple:
        """``(nr, nz, na)``."""
        return self.nr, self.nz, self.na

    @property
    def da_rad(self) -> float:
        """MCML's exit-angle step ``0.5 PI / na`` with its PI = 3.1415926 (rad)."""
        return 0.5 * MCML_PI / self.na

    def z_mm(self) -> np.ndarray:
        """Depth of each bin's centre, ``(iz + 0.5) dz`` (mm), shape (nz,)."""
        return (np.arange(self.nz) + 0.5) * self.dz_mm

    def r_mm(self) -> np.ndarray:
        """Radius of each ring's centre (mm), shape (nr,): the area-weighted mean radius of
        the ring, ``((ir + 0.5) + 1 / (12 (ir + 0.5))) dr`` (MCML's manual), which moves the
        first ring's centre from dr / 2 to 2 dr / 3 and the others by less than dr / 18."""
        h = np.arange(self.nr) + 0.5
        return (h + 1.0 / (12.0 * h)) * self.dr_mm

    def alpha_rad(self) -> np.ndarray:
        """Exit angle of each bin's centre, ``(ia + 0.5) da`` (rad), shape (na,)."""
        return (np.arange(self.na) + 0.5) * self.da_rad

    def to_dict(self) -> dict:
        return {"dz_mm": self.dz_mm, "nz": self.nz, "dr_mm": self.dr_mm, "nr": self.nr,
                "na": self.na}
