"""Population rasters for ground risk: a synthetic NYC model built at load time, and user rasters.

A :class:`PopulationRaster` is a grid of 100 m x 100 m bins (``cell_m``) in the scenario's local
east-north plane (:class:`sim_server.core.geo.Projection`), holding *people per bin* twice: at night
(``residential``) and at the midday peak (``daytime``: residents still home plus workers and visitors).
Row 0 is the southern row, column 0 the western column; bin (row j, column i) covers
``x0 + i*cell_m <= x < x0 + (i+1)*cell_m`` and ``y0 + j*cell_m <= y < y0 + (j+1)*cell_m``.
At time of day ``h`` [hours] the people in a bin are ``residential*(1 - w(h)) + daytime*w(h)`` with the
daytime weight :func:`daytime_weight`:

    w(h) = 0                                  for h < 6 or h >= 20   (night)
         = (1 - cos(pi*(h - 6)/3)) / 2        for 6 <= h < 9          (morning ramp)
         = 1                                  for 9 <= h < 16         (working day, includes 13:00)
         = (1 + cos(pi*(h - 16)/4)) / 2       for 16 <= h < 20        (evening ramp)

(h is taken modulo 24; w is continuous with a continuous first derivative.)

Synthetic NYC model (:func:`synthetic_nyc_raster`, no download; every number below is a public figure
or a stated modelling assumption):

Residential: one 2-D Gaussian per area at its public centroid, scaled so that its integral equals the
area's 2020 census population. The spread is matched to the second moment of the area's land:
an isotropic area of land area A gets sigma = sqrt(A / (4*pi)) (the per-axis standard deviation of a
uniform disc of area A), which makes the Gaussian's peak density twice the area's mean density;
an elongated area of length L and land area A gets sigma_major = L/sqrt(12), sigma_minor = (A/L)/sqrt(12)
(the standard deviations of a uniform L x A/L strip) along a compass bearing.

=================  ==========  ========  ===================  ==============================
area               population  land km²  centroid lat, lon    shape
=================  ==========  ========  ===================  ==============================
Manhattan          1,694,251     59      40.7831, -73.9712    strip L 21.6 km, bearing 29°
Brooklyn           2,736,074    180      40.6782, -73.9442    disc
Queens             2,405,464    281      40.7282, -73.7949    disc
Bronx              1,472,654    109      40.8448, -73.8648    disc
Staten Island        495,747    151      40.5795, -74.1502    disc
Hudson County NJ     724,854    120      40.7300, -74.0700    strip L 21 km, bearing 28°
Newark NJ            311,549     62      40.7357, -74.1724    disc
=================  ==========  ========  ===================  ==============================

Sources: 2020 U.S. census (decennial) populations; land areas as published by the Census Bureau
(rounded); Manhattan's length (21.6 km, 13.4 mi) and its street grid's 29° rotation east of true north;
Hudson County runs about 21 km from Bayonne to North Bergen at roughly the same bearing.
Jersey City is inside Hudson County (not counted twice); Newark is in Essex County.

Daytime: every area keeps ``DAYTIME_RATIO`` of its residents at midday (0.85 for the outer boroughs
and Hudson County, an assumption rounded from the Census commuter-adjusted daytime population
estimates, which put them at roughly 0.8-0.9 of their residents; 1.0 for Manhattan, whose residents
mostly work in Manhattan, and for Newark, itself a job centre). Manhattan's daytime population is
about 3.1 million (Census commuter-adjusted estimate), so its 1,405,749 extra people are added as two
employment Gaussians, 70 % in Midtown and 30 % in Lower Manhattan (an assumption, roughly the ratio of
the two business districts' office employment):

=================  ==========  =====================  ====================================
employment peak    people      centre lat, lon        shape
=================  ==========  =====================  ====================================
Midtown              984,024   40.7549, -73.9840      sigma 1.0 km x 0.8 km, bearing 29°
Lower Manhattan      421,725   40.7075, -74.0100      sigma 0.6 km, isotropic
=================  ==========  =====================  ====================================

Land only (``land_only=True``, the default): every component is multiplied by the land fraction of each
bin, read from the shipped NYC land/water mask (:func:`nyc_land_mask`, ``sim_server/core/data/
nyc_land_mask.npz``: OpenStreetMap land polygons rasterised at 1/2400 degree, about 46 m x 35 m, built by
``tools/build_nyc_land_mask.py``), and then scaled back up so that its mass on the raster is what it was
before: each area keeps its census total, spread over its land only. Nobody lives on the rivers, the
harbour or the sea; points outside the mask's box count as land. Not modelled: parks, airports, lakes and
reservoirs (land to the mask), the real street-level structure, people outside these seven areas (Long
Island, Westchester, the rest of New Jersey), sheltering by buildings.
The raster is centred on ``RASTER_CENTRE_LATLON`` (40.725, -73.975); it is a square of side
``extent_m`` with its corner snapped to the ``cell_m`` grid of the local plane. With the default 40 km
side about 95 % of the modelled people fall inside it; an 80 km side holds practically all of them.

User rasters (:func:`load_raster`): ``.npz`` with ``lat0``, ``lon0`` (lower-left corner [deg]),
``cell_m``, ``residential`` (ny, nx) people per bin (row 0 south) and optionally ``daytime``
(defaults to ``residential``); the grid is placed in the local plane by projecting its corner, an
approximation that ignores the small rotation between the grid and local north away from the
projection centre. GeoTIFF (``.tif``/``.tiff``, read with ``tifffile``, a dependency of the package): a north-up
raster in geographic coordinates (EPSG:4326, e.g. WorldPop "people per pixel"), with the GeoTIFF
ModelPixelScale and ModelTiepoint tags; every pixel's people are put into the 100 m local bin that
holds the pixel centre (counts are conserved, positions are good to about one bin).

Which population a simulation uses (:func:`load_population`, the ``ground_risk.raster`` setting):
``auto`` (the default) takes the scenario folder's own ``population.tif``/``.tiff``/``.npz`` if it has
one, else the synthetic NYC raster; ``synthetic_nyc`` or a file path name one; ``zero`` is the explicit
zero-population raster (nobody on the ground, every P_c 0). A population that does not cover every
vertiport of the scenario is refused with one line (:class:`~sim_server.core.errors.ConfigError`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from functools import cached_property, lru_cache
from importlib import resources
from pathlib import Path

import numpy as np

from sim_server.core.plugin_api import ConfigError, Projection, jit

log = logging.getLogger(__name__)

# ---- time-of-day weight -----------------------------------------------------------------------------
DAY_RAMP_UP_H = (6.0, 9.0)  # [h] the weight rises from 0 to 1 over this interval
DAY_RAMP_DOWN_H = (16.0, 20.0)  # [h] and falls back from 1 to 0 over this one

# ---- synthetic NYC model ----------------------------------------------------------------------------
RASTER_CENTRE_LATLON = (40.725, -73.975)  # [deg] centre of the synthetic raster
DEFAULT_CELL_M = 100.0  # [m] bin side
MANHATTAN_DAYTIME = 3_100_000.0  # [people] Manhattan commuter-adjusted daytime population (~3.1 M)
MIDTOWN_SHARE = 0.7  # share of Manhattan's daytime inflow in Midtown (rest: Lower Manhattan)


@dataclass(frozen=True)
class GaussianArea:
    """One component of the synthetic model: ``people`` spread as a 2-D Gaussian.

    ``sigma_major_m`` lies along compass ``bearing_deg`` (0 = north, clockwise), ``sigma_minor_m``
    across it.
    """

    name: str
    people: float  # [people] integral of the component
    lat: float  # [deg] centre
    lon: float  # [deg]
    sigma_major_m: float
    sigma_minor_m: float
    bearing_deg: float = 0.0


def _disc(name: str, people: float, land_km2: float, lat: float, lon: float) -> GaussianArea:
    s = math.sqrt(land_km2 * 1e6 / (4.0 * math.pi))  # per-axis std of a uniform disc of that area
    return GaussianArea(name, people, lat, lon, s, s, 0.0)


def _strip(
    name: str, people: float, land_km2: float, length_km: float, bearing: float, lat: float, lon: float
) -> GaussianArea:
    width_km = land_km2 / length_km
    k = 1000.0 / math.sqrt(12.0)  # std of a uniform interval of 1 km, in metres
    return GaussianArea(name, people, lat, lon, length_km * k, width_km * k, bearing)


# (area, daytime ratio): residential components
NYC_RESIDENTIAL: tuple[tuple[GaussianArea, float], ...] = (
    (_strip("Manhattan", 1_694_251, 59.0, 21.6, 29.0, 40.7831, -73.9712), 1.0),
    (_disc("Brooklyn", 2_736_074, 180.0, 40.6782, -73.9442), 0.85),
    (_disc("Queens", 2_405_464, 281.0, 40.7282, -73.7949), 0.85),
    (_disc("Bronx", 1_472_654, 109.0, 40.8448, -73.8648), 0.85),
    (_disc("Staten Island", 495_747, 151.0, 40.5795, -74.1502), 0.85),
    (_strip("Hudson County", 724_854, 120.0, 21.0, 28.0, 40.7300, -74.0700), 0.85),
    (_disc("Newark", 311_549, 62.0, 40.7357, -74.1724), 1.0),
)
DAYTIME_RATIO = {area.name: ratio for area, ratio in NYC_RESIDENTIAL}

_MANHATTAN_INFLOW = MANHATTAN_DAYTIME - NYC_RESIDENTIAL[0][0].people * NYC_RESIDENTIAL[0][1]
# daytime-only components (workers and visitors)
NYC_EMPLOYMENT: tuple[GaussianArea, ...] = (
    GaussianArea("Midtown", _MANHATTAN_INFLOW * MIDTOWN_SHARE, 40.7549, -73.9840, 1000.0, 800.0, 29.0),
    GaussianArea("Lower Manhattan", _MANHATTAN_INFLOW * (1 - MIDTOWN_SHARE), 40.7075, -74.0100, 600.0, 600.0),
)

#: modelled totals over the whole plane [people]
MODELLED_RESIDENTIAL_TOTAL = float(sum(a.people for a, _ in NYC_RESIDENTIAL))
MODELLED_DAYTIME_TOTAL = float(
    sum(a.people * r for a, r in NYC_RESIDENTIAL) + sum(a.people for a in NYC_EMPLOYMENT)
)


def daytime_weight(hour: np.ndarray | float) -> np.ndarray:
    """Daytime weight w(h) in [0, 1] at time of day ``hour`` [h] (taken modulo 24); see module doc."""
    h = np.mod(np.asarray(hour, dtype=float), 24.0)
    a0, a1 = DAY_RAMP_UP_H
    b0, b1 = DAY_RAMP_DOWN_H
    up = 0.5 - 0.5 * np.cos(np.pi * np.clip((h - a0) / (a1 - a0), 0.0, 1.0))
    down = 0.5 + 0.5 * np.cos(np.pi * np.clip((h - b0) / (b1 - b0), 0.0, 1.0))
    return np.where(h < b0, up, down)


@dataclass(frozen=True, eq=False)
class PopulationRaster:
    """People per bin on a regular grid of the local east-north plane (see module doc for layout)."""

    x0: float  # [m] east of the lower-left (south-west) corner
    y0: float  # [m] north of the lower-left corner
    cell_m: float  # [m] bin side
    residential: np.ndarray  # (ny, nx) float32 people per bin at night
    daytime: np.ndarray  # (ny, nx) float32 people per bin at the midday peak

    def __post_init__(self) -> None:
        res = np.array(self.residential, dtype=np.float32)
        day = np.array(self.daytime, dtype=np.float32)
        if res.ndim != 2 or res.size == 0:
            raise ValueError(f"residential must be a non-empty 2-D array, got shape {res.shape}")
        if day.shape != res.shape:
            raise ValueError(f"daytime shape {day.shape} differs from residential shape {res.shape}")
        if not (np.isfinite(self.cell_m) and self.cell_m > 0):
            raise ValueError(f"cell_m must be positive, got {self.cell_m}")
        for name, arr in (("residential", res), ("daytime", day)):
            if not np.all(np.isfinite(arr)) or np.any(arr < 0):
                raise ValueError(f"{name} must hold finite non-negative people counts")
            arr.setflags(write=False)
        object.__setattr__(self, "x0", float(self.x0))
        object.__setattr__(self, "y0", float(self.y0))
        object.__setattr__(self, "cell_m", float(self.cell_m))
        object.__setattr__(self, "residential", res)
        object.__setattr__(self, "daytime", day)

    @property
    def shape(self) -> tuple[int, int]:
        return self.residential.shape

    @cached_property
    def grids(self) -> np.ndarray:
        """(ny, nx, 2) float32: each bin's residential and daytime people side by side, so that a lookup
        reads one cache line (what :meth:`people` and the ground-risk kernel read)."""
        g = np.ascontiguousarray(np.stack([self.residential, self.daytime], axis=-1))
        g.setflags(write=False)
        return g

    @property
    def bin_area_m2(self) -> float:
        return self.cell_m * self.cell_m

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) [m]."""
        ny, nx = self.shape
        return (self.x0, self.x0 + nx * self.cell_m, self.y0, self.y0 + ny * self.cell_m)

    def grid(self, hour: float) -> np.ndarray:
        """The whole (ny, nx) raster of people per bin at time of day ``hour``."""
        w = float(daytime_weight(hour))
        return self.residential * np.float32(1.0 - w) + self.daytime * np.float32(w)

    def total(self, hour: float) -> float:
        """People in the whole raster at time of day ``hour``."""
        return float(self.grid(hour).sum(dtype=np.float64))

    def people(self, x: np.ndarray | float, y: np.ndarray | float, hour: np.ndarray | float) -> np.ndarray:
        """People in the bin holding each point (x, y) [m] at time of day ``hour`` [h].

        ``x``, ``y`` and ``hour`` broadcast together; points outside the raster (or NaN) give 0.
        """
        if np.ndim(hour) == 0:  # one time of day for all points (the simulation's case): weight once, float32
            x, y = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float))
            out = np.empty(x.shape, dtype=np.float32)
            a, b = self.weights(float(hour))
            _people_scalar_hour(self.grids, self.x0, self.y0, self.cell_m,
                                np.ascontiguousarray(x).reshape(-1), np.ascontiguousarray(y).reshape(-1), a, b,
                                out.reshape(-1))
            return out
        x, y, h = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(y, dtype=float),
                                      np.asarray(hour, dtype=float))
        out = np.empty(x.shape)
        _people_per_point(self.grids, self.x0, self.y0, self.cell_m,
                          np.ascontiguousarray(x).reshape(-1), np.ascontiguousarray(y).reshape(-1),
                          np.ascontiguousarray(daytime_weight(h), dtype=float).reshape(-1), out.reshape(-1))
        return out

    @staticmethod
    def weights(hour: float) -> tuple[np.float32, np.float32]:
        """The float32 factors (1 - w(h), w(h)) of the residential and daytime grids at one time of day."""
        return _weights(float(hour))


@lru_cache(maxsize=16)
def _weights(hour: float) -> tuple[np.float32, np.float32]:
    w = float(daytime_weight(hour))
    return np.float32(1.0 - w), np.float32(w)


@jit(inline=True)
def people_at(grids, x0, y0, cell_m, x, y, a, b):
    """People in the bin holding (x, y): residential * a + daytime * b (``grids`` is
    :attr:`PopulationRaster.grids`); 0 outside the raster or for NaN."""
    ny, nx, _ = grids.shape
    fi = (x - x0) / cell_m
    fj = (y - y0) / cell_m
    if not (fi >= 0 and fi < nx and fj >= 0 and fj < ny):
        return grids[0, 0, 0] * 0 + b * 0  # a zero of the type the product below has
    i = min(int(fi), nx - 1)  # guards rounding at the far edge
    j = min(int(fj), ny - 1)
    return grids[j, i, 0] * a + grids[j, i, 1] * b


@jit
def _people_scalar_hour(grids, x0, y0, cell_m, x, y, a, b, out):
    for k in range(x.size):
        out[k] = people_at(grids, x0, y0, cell_m, x[k], y[k], a, b)


@jit
def _people_per_point(grids, x0, y0, cell_m, x, y, w, out):
    for k in range(x.size):
        out[k] = people_at(grids, x0, y0, cell_m, x[k], y[k], 1.0 - w[k], w[k])


def _gaussian_grid(area: GaussianArea, cx: float, cy: float, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """People per bin of one component on the grid of bin centres xs (nx,), ys (ny,) [m]."""
    cell = (xs[1] - xs[0]) if xs.size > 1 else 1.0
    sa, sb = area.sigma_major_m, area.sigma_minor_m
    peak = area.people / (2.0 * math.pi * sa * sb) * cell * cell  # people per bin at the centre
    dx = xs - cx
    dy = ys - cy
    if sa == sb:  # separable
        gx = np.exp(-0.5 * (dx / sa) ** 2)
        gy = np.exp(-0.5 * (dy / sa) ** 2)
        return peak * np.outer(gy, gx)
    b = math.radians(area.bearing_deg)
    ux, uy = math.sin(b), math.cos(b)  # unit vector along the major axis (east, north)
    dxg = dx[None, :]
    dyg = dy[:, None]
    along = dxg * ux + dyg * uy
    across = -dxg * uy + dyg * ux
    return peak * np.exp(-0.5 * ((along / sa) ** 2 + (across / sb) ** 2))


def synthetic_nyc_raster(
    projection: Projection, cell_m: float = DEFAULT_CELL_M, extent_m: float = 40000.0, land_only: bool = True
) -> PopulationRaster:
    """The synthetic NYC population raster (module doc), a square of side ``extent_m`` [m].

    ``land_only`` (default): each component is spread over the land of the shipped NYC mask only, keeping
    its mass on the raster; ``False`` gives the plain Gaussians, which put people on the water too."""
    if not (cell_m > 0 and extent_m >= cell_m):
        raise ValueError(f"need cell_m > 0 and extent_m >= cell_m, got {cell_m}, {extent_m}")
    comps = [a for a, _ in NYC_RESIDENTIAL] + list(NYC_EMPLOYMENT)
    lats = np.array([RASTER_CENTRE_LATLON[0]] + [a.lat for a in comps])
    lons = np.array([RASTER_CENTRE_LATLON[1]] + [a.lon for a in comps])
    px, py = projection.to_xy(lats, lons)
    n = int(round(extent_m / cell_m))
    x0 = math.floor((float(px[0]) - 0.5 * n * cell_m) / cell_m) * cell_m
    y0 = math.floor((float(py[0]) - 0.5 * n * cell_m) / cell_m) * cell_m
    xs = x0 + (np.arange(n) + 0.5) * cell_m
    ys = y0 + (np.arange(n) + 0.5) * cell_m
    land = nyc_land_mask().fraction(projection, x0, y0, cell_m, n, n) if land_only else None

    def spread(area: GaussianArea, k: int) -> np.ndarray:
        g = _gaussian_grid(area, float(px[k]), float(py[k]), xs, ys)
        if land is None:
            return g
        on_land = g * land
        kept = float(on_land.sum())
        return on_land * (float(g.sum()) / kept) if kept > 0 else on_land  # the same mass, on land only

    res = np.zeros((n, n))
    day = np.zeros((n, n))
    for k, (area, ratio) in enumerate(NYC_RESIDENTIAL):
        g = spread(area, k + 1)
        res += g
        day += ratio * g
    off = len(NYC_RESIDENTIAL) + 1
    for k, area in enumerate(NYC_EMPLOYMENT):
        day += spread(area, off + k)
    return PopulationRaster(x0, y0, cell_m, res.astype(np.float32), day.astype(np.float32))


# [m] side of the simulator's synthetic raster: it holds practically all modelled people and every vertiport of
# the shipped nyc scenario (Republic Airport, Farmingdale, lies 47 km east of the projection centre)
SYNTHETIC_EXTENT_M = 100000.0


@lru_cache(maxsize=4)
def cached_synthetic_nyc(lat0: float, lon0: float) -> PopulationRaster:
    """The simulator's synthetic NYC raster (100 km square, land only) in the plane centred on (lat0, lon0),
    built once per process and centre."""
    return synthetic_nyc_raster(Projection(lat0, lon0), extent_m=SYNTHETIC_EXTENT_M)


# ---- land / water -----------------------------------------------------------------------------------
LAND_MASK_FILE = "nyc_land_mask.npz"  # in the package data of sim_server.core (tools/build_nyc_land_mask.py)


@dataclass(frozen=True, eq=False)
class LandMask:
    """A land/water bit per cell of a regular latitude/longitude grid (row 0 south, column 0 west).

    Cell (j, i) spans ``lat_min + j/cells_per_deg`` to ``+1/cells_per_deg`` and the same in longitude.
    Points outside the grid count as land (the mask says nothing there)."""

    lat_min: float
    lon_min: float
    cells_per_deg: float
    land: np.ndarray  # (ny, nx) bool
    source: str = ""

    @property
    def box(self) -> tuple[float, float, float, float]:
        """(lat_min, lat_max, lon_min, lon_max) [deg]."""
        ny, nx = self.land.shape
        return (self.lat_min, self.lat_min + ny / self.cells_per_deg, self.lon_min,
                self.lon_min + nx / self.cells_per_deg)

    def is_land(self, lat: np.ndarray | float, lon: np.ndarray | float) -> np.ndarray:
        """Land (True) or water at each point [deg]; outside the grid: True."""
        lat, lon = np.broadcast_arrays(np.asarray(lat, dtype=float), np.asarray(lon, dtype=float))
        return self._lookup((lon - self.lon_min) * self.cells_per_deg, (lat - self.lat_min) * self.cells_per_deg)

    def _lookup(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Land at mask-cell coordinates (u east, v north) [cells]; outside the grid: land."""
        return self._lookup_in(self.land, u, v, True)

    @staticmethod
    def _lookup_in(grid: np.ndarray, u: np.ndarray, v: np.ndarray, outside: bool) -> np.ndarray:
        ny, nx = grid.shape
        if u.size and u.min() >= 0 and v.min() >= 0 and u.max() < nx and v.max() < ny:  # all inside: no masking
            return np.take(grid.reshape(-1), v.astype(np.intp) * nx + u.astype(np.intp))
        inside = (u >= 0) & (u < nx) & (v >= 0) & (v < ny)
        i = np.where(inside, u, 0).astype(np.intp)
        j = np.where(inside, v, 0).astype(np.intp)
        np.minimum(i, nx - 1, out=i)
        np.minimum(j, ny - 1, out=j)
        return np.where(inside, grid[j, i], outside)

    def fraction(self, projection: Projection, x0: float, y0: float, cell_m: float, nx: int, ny: int,
                 sub: int = 4) -> np.ndarray:
        """(ny, nx) land fraction of the bins of a local grid (corner (x0, y0) [m], side ``cell_m``), from
        ``sub`` x ``sub`` points per bin."""
        u, v = _grid_in_cells(projection, x0, y0, cell_m, nx, ny, self.lon_min, self.lat_min, self.cells_per_deg)
        # d(u, v)/d(x, y) [cells per metre] at the middle of the grid: across 80 km it changes by < 1 %, and it
        # only places the sub-points inside a bin (offsets <= cell_m/2), so a constant one is exact to < 1 m
        jm, im = ny // 2, nx // 2
        i1, j1 = min(im + 1, nx - 1), min(jm + 1, ny - 1)
        dx = max(i1 - im, 1) * cell_m
        dy = max(j1 - jm, 1) * cell_m
        du_dx, dv_dx = (u[jm, i1] - u[jm, im]) / dx, (v[jm, i1] - v[jm, im]) / dx
        du_dy, dv_dy = (u[j1, im] - u[jm, im]) / dy, (v[j1, im] - v[jm, im]) / dy
        centre = self._lookup(u, v)
        frac = centre.astype(np.float32)
        # only bins near a shore can be mixed: there, average sub x sub points (the rest is all land or water)
        near = self._lookup_in(self.near_shore, u, v, False)
        if near.any():
            uu, vv = u[near], v[near]
            acc = np.zeros(uu.shape, dtype=np.float32)
            offs = ((np.arange(sub) + 0.5) / sub - 0.5) * cell_m
            for oy in offs:
                for ox in offs:
                    acc += self._lookup(uu + float(du_dx * ox + du_dy * oy), vv + float(dv_dx * ox + dv_dy * oy))
            frac[near] = acc / np.float32(sub * sub)
        return frac

    @cached_property
    def near_shore(self) -> np.ndarray:
        """(ny, nx) bool: cells within 2 cells (about 70-90 m) of a land/water change, the only places where a
        100 m bin can be part land, part water."""
        land = self.land
        edge = np.zeros_like(land)
        edge[:, 1:] |= land[:, 1:] != land[:, :-1]
        edge[:, :-1] |= land[:, 1:] != land[:, :-1]
        edge[1:, :] |= land[1:, :] != land[:-1, :]
        edge[:-1, :] |= land[1:, :] != land[:-1, :]
        out = edge.copy()
        for r in (1, 2):  # grow by 2 cells along both axes (a 5 x 5 box)
            out[:, r:] |= edge[:, :-r]
            out[:, :-r] |= edge[:, r:]
        grown = out.copy()
        for r in (1, 2):
            grown[r:, :] |= out[:-r, :]
            grown[:-r, :] |= out[r:, :]
        grown.setflags(write=False)
        return grown


def _grid_in_cells(projection: Projection, x0: float, y0: float, cell_m: float, nx: int, ny: int,
                   lon_min: float, lat_min: float, cells_per_deg: float, stride: int = 10
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Mask-cell coordinates (u east, v north) of every bin centre of a local grid: projected exactly every
    ``stride`` bins and interpolated linearly between (the projection bends by < 1 cm over 1 km)."""

    def nodes(n: int) -> np.ndarray:
        return np.unique(np.append(np.arange(0, n, stride), n - 1)).astype(float)

    ci, cj = nodes(nx), nodes(ny)
    cx = x0 + (ci + 0.5) * cell_m
    cy = y0 + (cj + 0.5) * cell_m
    lat, lon = projection.to_latlon(*np.meshgrid(cx, cy))
    cu = (np.asarray(lon) - lon_min) * cells_per_deg  # (len(cj), len(ci))
    cv = (np.asarray(lat) - lat_min) * cells_per_deg
    wx = _interp_matrix(np.arange(nx, dtype=float), ci)  # (nx, len(ci))
    wy = _interp_matrix(np.arange(ny, dtype=float), cj)  # (ny, len(cj))
    return wy @ cu @ wx.T, wy @ cv @ wx.T


def _interp_matrix(fine: np.ndarray, coarse: np.ndarray) -> np.ndarray:
    """(len(fine), len(coarse)) weights of linear interpolation from increasing ``coarse`` positions."""
    w = np.zeros((len(fine), len(coarse)))
    if len(coarse) == 1:
        w[:, 0] = 1.0
        return w
    k = np.clip(np.searchsorted(coarse, fine, side="right") - 1, 0, len(coarse) - 2)
    t = (fine - coarse[k]) / (coarse[k + 1] - coarse[k])
    rows = np.arange(len(fine))
    w[rows, k] = 1.0 - t
    w[rows, k + 1] = t
    return w


@lru_cache(maxsize=1)
def nyc_land_mask() -> LandMask:
    """The shipped NYC land/water mask (docs/ground_risk.md, "Land and water")."""
    ref = resources.files("sim_server.core").joinpath("data", LAND_MASK_FILE)
    with resources.as_file(ref) as path, np.load(path, allow_pickle=False) as z:
        ny, nx = (int(v) for v in z["shape"])
        land = np.unpackbits(z["bits"], count=ny * nx).reshape(ny, nx).astype(bool)
        mask = LandMask(float(z["lat_min"]), float(z["lon_min"]), float(z["cells_per_deg"]), land, str(z["source"]))
    land.setflags(write=False)
    return mask


# ---- user rasters -----------------------------------------------------------------------------------
RASTER_AUTO = "auto"  # the scenario folder's population file, else the synthetic NYC raster
RASTER_SYNTHETIC_NYC = "synthetic_nyc"
RASTER_ZERO = "zero"  # nobody on the ground: asked for explicitly (``--zero-population``)
SCENARIO_POPULATION_FILES = ("population.tif", "population.tiff", "population.npz")


def zero_raster() -> PopulationRaster:
    """The zero-population raster: one empty bin; every point, inside or out, has nobody."""
    return PopulationRaster(0.0, 0.0, DEFAULT_CELL_M, np.zeros((1, 1)), np.zeros((1, 1)))


def load_raster(path: str | Path, projection: Projection) -> PopulationRaster:
    """A user population raster from ``.npz`` or GeoTIFF (module doc); a bad file raises ValueError.

    The setting names are accepted too, for callers that know only a projection: ``zero`` gives
    :func:`zero_raster`, ``synthetic_nyc`` and ``auto`` the synthetic NYC raster (with no scenario folder to
    look in, ``auto`` has nothing else to take); :func:`load_population` is the full rule."""
    if str(path) == RASTER_ZERO:
        return zero_raster()
    if str(path) in (RASTER_AUTO, RASTER_SYNTHETIC_NYC):
        return cached_synthetic_nyc(projection.lat0, projection.lon0)
    p = Path(path)
    suffix = p.suffix.lower()
    if suffix in (".tif", ".tiff"):
        return _load_geotiff(p, projection)
    if suffix != ".npz":
        raise ValueError(f"{p}: unsupported population raster type {p.suffix!r} (use .npz, .tif or .tiff)")
    try:
        with np.load(p, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise ValueError(f"{p}: no such file") from None
    except Exception as e:  # any unreadable file is reported the same way
        raise ValueError(f"{p}: not a readable .npz file ({e})") from None

    for key in ("lat0", "lon0", "cell_m", "residential"):
        if key not in data:
            raise ValueError(f"{p}: missing key {key!r} (have {sorted(data)})")

    def scalar(key: str, lo: float, hi: float) -> float:
        a = data[key]
        if a.size != 1 or not np.issubdtype(a.dtype, np.number):
            raise ValueError(f"{p}: key {key!r} must be a single number, got shape {a.shape} dtype {a.dtype}")
        v = float(a.reshape(()))
        if not (lo <= v <= hi):
            raise ValueError(f"{p}: key {key!r} = {v} out of range [{lo}, {hi}]")
        return v

    lat0 = scalar("lat0", -90.0, 90.0)
    lon0 = scalar("lon0", -180.0, 180.0)
    cell_m = scalar("cell_m", 1e-3, 1e6)
    arrays = {}
    for key in ("residential", "daytime"):
        if key not in data:
            continue
        a = data[key]
        if a.ndim != 2 or a.size == 0 or not np.issubdtype(a.dtype, np.number):
            raise ValueError(
                f"{p}: key {key!r} must be a non-empty 2-D numeric array (ny, nx), got shape {a.shape}"
            )
        if not np.all(np.isfinite(a)) or np.any(a < 0):
            raise ValueError(f"{p}: key {key!r} must hold finite non-negative people counts")
        arrays[key] = a
    res = arrays["residential"]
    day = arrays.get("daytime", res)
    if day.shape != res.shape:
        raise ValueError(f"{p}: key 'daytime' has shape {day.shape}, residential has {res.shape}")
    x0, y0 = projection.to_xy(lat0, lon0)
    return PopulationRaster(float(x0), float(y0), cell_m, res, day)


def _load_geotiff(p: Path, projection: Projection, cell_m: float = DEFAULT_CELL_M) -> PopulationRaster:
    try:
        import tifffile
    except ImportError:
        raise ValueError("reading GeoTIFF needs the tifffile package: pip install tifffile") from None
    try:
        with tifffile.TiffFile(p) as tif:
            page = tif.pages[0]
            img = page.asarray()
            tags = page.tags
            scale = tags.get(33550)  # ModelPixelScaleTag
            tie = tags.get(33922)  # ModelTiepointTag
            scale = None if scale is None else tuple(float(v) for v in scale.value)
            tie = None if tie is None else tuple(float(v) for v in tie.value)
            nodata_tag = tags.get(42113)  # GDAL_NODATA
            nodata = None if nodata_tag is None else float(str(nodata_tag.value).strip("\x00 ") or "nan")
    except FileNotFoundError:
        raise ValueError(f"{p}: no such file") from None
    except Exception as e:
        raise ValueError(f"{p}: not a readable GeoTIFF ({e})") from None
    if scale is None or tie is None or len(tie) < 6 or len(scale) < 2:
        raise ValueError(
            f"{p}: missing GeoTIFF ModelPixelScale/ModelTiepoint tags (need a georeferenced raster)"
        )
    img = np.asarray(img, dtype=float)
    if img.ndim == 3:  # (bands, ny, nx) or (ny, nx, bands): take the first band
        img = img[0] if img.shape[0] < img.shape[-1] else img[..., 0]
    if img.ndim != 2 or img.size == 0:
        raise ValueError(f"{p}: expected a 2-D single-band raster, got shape {img.shape}")
    dlon, dlat = scale[0], scale[1]
    i0, j0, lon_tl, lat_tl = tie[0], tie[1], tie[3], tie[4]
    if not (0 < dlon < 1 and 0 < dlat < 1 and -180 <= lon_tl <= 180 and -90 <= lat_tl <= 90):
        raise ValueError(
            f"{p}: only north-up rasters in geographic coordinates (EPSG:4326, degrees) are supported"
        )
    img = np.where(np.isfinite(img) & (img >= 0), img, 0.0)
    if nodata is not None and np.isfinite(nodata):
        img = np.where(img == nodata, 0.0, img)
    rows, cols = np.nonzero(img > 0)
    if rows.size == 0:
        raise ValueError(f"{p}: raster holds no people")
    lat = lat_tl - (rows + 0.5 - j0) * dlat
    lon = lon_tl + (cols + 0.5 - i0) * dlon
    x, y = projection.to_xy(lat, lon)
    # the local grid spans the file's whole footprint (its corners and edge midpoints), empty pixels included:
    # that is the area the file covers, which the coverage check of the vertiports reads
    h, w = img.shape
    edge_r = np.array([0, 0, 0, h / 2, h / 2, h, h, h]) - j0
    edge_c = np.array([0, w / 2, w, 0, w, 0, w / 2, w]) - i0
    ex, ey = projection.to_xy(lat_tl - edge_r * dlat, lon_tl + edge_c * dlon)
    x0 = math.floor(float(min(ex.min(), x.min())) / cell_m) * cell_m
    y0 = math.floor(float(min(ey.min(), y.min())) / cell_m) * cell_m
    ii = ((x - x0) // cell_m).astype(np.intp)
    jj = ((y - y0) // cell_m).astype(np.intp)
    nx = max(int(ii.max()) + 1, math.ceil((float(ex.max()) - x0) / cell_m))
    ny = max(int(jj.max()) + 1, math.ceil((float(ey.max()) - y0) / cell_m))
    grid = np.bincount(jj * nx + ii, weights=img[rows, cols], minlength=nx * ny).reshape(ny, nx)
    return PopulationRaster(x0, y0, cell_m, grid.astype(np.float32), grid.astype(np.float32))


# ---- which population a scenario flies over -----------------------------------------------------------
@dataclass(frozen=True)
class PopulationChoice:
    """The population a simulation uses and where it came from (reported in results and logs)."""

    raster: PopulationRaster
    kind: str  # "scenario_file", "file", "synthetic_nyc" or "zero"
    source: str  # the file, or a short name of the model

    @property
    def description(self) -> str:
        return {
            "scenario_file": f"the scenario's own population file {self.source}",
            "file": f"the population file {self.source}",
            "synthetic_nyc": "the synthetic NYC raster (land only)",
            "zero": "ZERO population (asked for with --zero-population / ground_risk.raster=zero): nobody on "
                    "the ground, every P_c is 0",
        }[self.kind]

    def as_dict(self) -> dict[str, object]:
        return {"population": self.kind, "source": self.source, "zero_population": self.kind == "zero",
                "description": self.description}


def scenario_population_file(scenario) -> Path | None:
    """The population file in the scenario's folder (``population.tif``, ``.tiff`` or ``.npz``), or None."""
    folder = (getattr(scenario, "notes", None) or {}).get("source")
    if not folder:
        return None
    for name in SCENARIO_POPULATION_FILES:
        f = Path(str(folder)) / name
        if f.is_file():
            return f
    return None


def choose_population(setting: str, scenario) -> tuple[str, str]:
    """(kind, source) of the ``ground_risk.raster`` ``setting`` for ``scenario``, without reading a file."""
    setting = str(setting)
    if setting == RASTER_ZERO:
        return "zero", RASTER_ZERO
    if setting == RASTER_SYNTHETIC_NYC:
        return "synthetic_nyc", RASTER_SYNTHETIC_NYC
    if setting == RASTER_AUTO:
        f = scenario_population_file(scenario)
        return ("scenario_file", str(f)) if f is not None else ("synthetic_nyc", RASTER_SYNTHETIC_NYC)
    return "file", setting


def load_population(setting: str, scenario) -> PopulationChoice:
    """The population raster of ``scenario`` under the ``ground_risk.raster`` ``setting`` (module doc).

    Raises ConfigError, one line, when the raster leaves a vertiport of the scenario uncovered (a scenario
    outside New York with no population of its own), and ValueError for a bad file."""
    kind, source = choose_population(setting, scenario)
    proj = scenario.projection
    if kind == "zero":
        log.warning("ground risk runs with a ZERO-population raster (asked for explicitly): every P_c is 0")
        return PopulationChoice(zero_raster(), kind, source)
    raster = cached_synthetic_nyc(proj.lat0, proj.lon0) if kind == "synthetic_nyc" else load_raster(source, proj)
    choice = PopulationChoice(raster, kind, source)
    x_min, x_max, y_min, y_max = raster.extent
    xy = np.asarray(scenario.vertiport_xy, dtype=float)
    out = [v for v, (x, y) in zip(scenario.vertiport_ids, xy.tolist(), strict=True)
           if not (x_min <= x < x_max and y_min <= y < y_max)]
    if out:
        shown = ", ".join(out[:3]) + (f" and {len(out) - 3} more" if len(out) > 3 else "")
        raise ConfigError(
            f"ground risk is on but no population covers scenario {scenario.name!r}: {len(out)} of "
            f"{len(xy)} vertiports ({shown}) lie outside {choice.description}; put population.tif or "
            "population.npz in the scenario folder, set ground_risk.raster to a file, or pass "
            "--zero-population to fly with nobody on the ground")
    return choice
