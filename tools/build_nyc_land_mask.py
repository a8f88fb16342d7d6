"""Build ``sim_server/core/data/nyc_land_mask.npz``, the land/water mask of the synthetic NYC population.

Run once, by hand, when the mask is to be rebuilt (nothing reads shoreline data at run time):

    pip install roaring-landmask==0.11.0 shapely
    python tools/build_nyc_land_mask.py            # writes the mask, prints one JSON line of statistics
    python tools/build_nyc_land_mask.py --check    # only compares a rebuild with the shipped file

Source: the OpenStreetMap land polygons that the ``roaring-landmask`` package (MIT; data © OpenStreetMap
contributors, ODbL 1.0) ships inside its wheel, read as WKB with shapely and clipped to the region box.
Those polygons follow the coast, the Hudson up to Spuyten Duyvil (40.882 N), the East and Harlem rivers,
Newark Bay, the Kills and the piers. North of 40.882 N they count the Hudson as land, so one water polygon
is added by hand from its centre line and width (``UPPER_HUDSON`` below: public geography, good to a few
hundred metres; nobody of the synthetic model lives that far north). The GSHHG full-resolution shoreline
shipped in the same wheel is used only as a cross-check (it has the East River but not the Harlem River
nor the Hudson north of about 40.77 N); the agreement is printed.

The mask is a bit per cell of a regular latitude/longitude grid: 1/2400 degree (about 46 m north-south and
35 m east-west at 40.7 N), cell centres tested for inclusion in the land polygons. docs/ground_risk.md
describes the format and the checks.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "sim_server" / "core" / "data" / "nyc_land_mask.npz"

# region box [deg]: holds the 100 km square of the synthetic raster around (40.725 N, 73.975 W) with margin
LAT_MIN, LAT_MAX = 40.24, 41.21
LON_MIN, LON_MAX = -74.64, -73.30
CELLS_PER_DEG = 2400  # 1.5 arc-seconds

# The Hudson north of where the source polygons stop following it: centre line (lat, lon) [deg] and width
# [m], from Inwood/Spuyten Duyvil past Yonkers, Hastings and Piermont to the Tappan Zee and Haverstraw Bay,
# south to north.
UPPER_HUDSON = (
    (40.870, -73.9410, 1350.0),
    (40.882, -73.9370, 1400.0),
    (40.900, -73.9290, 1400.0),
    (40.935, -73.9120, 1450.0),
    (40.970, -73.8990, 1450.0),
    (41.000, -73.8920, 1500.0),
    (41.030, -73.8870, 2200.0),
    (41.060, -73.8930, 4000.0),
    (41.130, -73.8950, 4500.0),
    (41.170, -73.9050, 5000.0),
    (41.230, -73.9300, 5500.0),
)

SOURCE = ("OpenStreetMap land polygons as shipped in roaring-landmask 0.11.0 (data (c) OpenStreetMap "
          "contributors, ODbL 1.0), plus a hand-digitised upper-Hudson water polygon (centre line and width) "
          "north of 40.882 N; built by tools/build_nyc_land_mask.py")
LICENCE = "ODbL-1.0 (derived from OpenStreetMap data, (c) OpenStreetMap contributors)"


def river_polygon(centre: tuple[tuple[float, float, float], ...]):
    """A water polygon from a centre line of (lat, lon, width_m) points: both banks offset square to it."""
    from shapely.geometry import Polygon

    lat = np.array([c[0] for c in centre])
    lon = np.array([c[1] for c in centre])
    half = np.array([c[2] for c in centre]) / 2.0
    m_lat = 111_132.0
    m_lon = 111_320.0 * np.cos(np.radians(lat))
    x, y = lon * m_lon, lat * m_lat
    dx, dy = np.gradient(x), np.gradient(y)
    n = np.hypot(dx, dy)
    nx, ny = -dy / n, dx / n  # left normal
    left = np.column_stack([(x + nx * half) / m_lon, (y + ny * half) / m_lat])
    right = np.column_stack([(x - nx * half) / m_lon, (y - ny * half) / m_lat])
    return Polygon(np.vstack([left, right[::-1]]))


def land_geometries():
    """(OSM land minus the hand-digitised water, GSHHG land) clipped to the region box, as shapely geometries."""
    import shapely
    from roaring_landmask import LandmaskProvider, Shapes
    from shapely.geometry import box

    region = box(LON_MIN, LAT_MIN, LON_MAX, LAT_MAX)
    out = []
    for provider in (LandmaskProvider.Osm, LandmaskProvider.Gshhg):
        parts = shapely.get_parts(shapely.from_wkb(Shapes.wkb(provider)))
        near = parts[shapely.STRtree(parts).query(region)]
        out.append(shapely.intersection(shapely.union_all(near), region))
    osm = shapely.difference(out[0], river_polygon(UPPER_HUDSON))
    return osm, out[1]


def rasterise(geom) -> np.ndarray:
    """(ny, nx) bool: is each cell centre of the region grid inside ``geom``."""
    import shapely

    shapely.prepare(geom)
    ny = round((LAT_MAX - LAT_MIN) * CELLS_PER_DEG)
    nx = round((LON_MAX - LON_MIN) * CELLS_PER_DEG)
    lons = LON_MIN + (np.arange(nx) + 0.5) / CELLS_PER_DEG
    mask = np.zeros((ny, nx), dtype=bool)
    for j in range(ny):
        lat = LAT_MIN + (j + 0.5) / CELLS_PER_DEG
        mask[j] = shapely.contains_xy(geom, lons, np.full(nx, lat))
    return mask


def agreement(a: np.ndarray, b: np.ndarray, lat: tuple[float, float], lon: tuple[float, float]) -> float:
    j0, j1 = (int((v - LAT_MIN) * CELLS_PER_DEG) for v in lat)
    i0, i1 = (int((v - LON_MIN) * CELLS_PER_DEG) for v in lon)
    return float((a[j0:j1, i0:i1] == b[j0:j1, i0:i1]).mean())


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=str(OUT), help="where to write the mask (default: the shipped file)")
    p.add_argument("--check", action="store_true", help="compare a rebuild with --out instead of writing it")
    args = p.parse_args(argv)
    t0 = time.perf_counter()
    osm, gshhg = land_geometries()
    land = rasterise(osm)
    ref = rasterise(gshhg)
    stats = {
        "cells": list(land.shape), "cell_deg": 1.0 / CELLS_PER_DEG,
        "cell_m": [round(111_132.0 / CELLS_PER_DEG, 1),
                   round(111_320.0 * math.cos(math.radians(40.7)) / CELLS_PER_DEG, 1)],
        "land_fraction": round(float(land.mean()), 4),
        "agree_gshhg_all": round(agreement(land, ref, (LAT_MIN, LAT_MAX), (LON_MIN, LON_MAX)), 4),
        # the East River between the Battery and Hell Gate, where both sources have it
        "agree_gshhg_east_river": round(agreement(land, ref, (40.69, 40.78), (-73.99, -73.93)), 4),
        "build_s": None,
    }
    path = Path(args.out)
    if args.check:
        with np.load(path, allow_pickle=False) as z:
            shipped = np.unpackbits(z["bits"], count=land.size).reshape(land.shape).astype(bool)
        stats["identical_to_shipped"] = bool(np.array_equal(shipped, land))
    else:
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(path, bits=np.packbits(land.ravel()), shape=np.array(land.shape, dtype=np.int64),
                            lat_min=np.float64(LAT_MIN), lon_min=np.float64(LON_MIN),
                            cells_per_deg=np.int64(CELLS_PER_DEG), source=np.array(SOURCE),
                            licence=np.array(LICENCE))
        stats["bytes"] = path.stat().st_size
    stats["build_s"] = round(time.perf_counter() - t0, 1)
    print(json.dumps(stats))
    return 0 if stats.get("identical_to_shipped", True) else 1


if __name__ == "__main__":
    sys.exit(main())
