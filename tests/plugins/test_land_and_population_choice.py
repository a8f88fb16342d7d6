"""The NYC land/water mask, the land-only synthetic raster, and which population a scenario flies over."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from plugins import ground_risk
from plugins.population import (
    NYC_RESIDENTIAL,
    RASTER_ZERO,
    _gaussian_grid,
    cached_synthetic_nyc,
    load_population,
    load_raster,
    nyc_land_mask,
    synthetic_nyc_raster,
)
from sim_server.core.errors import ConfigError
from sim_server.core.geo import Projection
from sim_server.core.scenario import load_scenario
from sim_server.core.tasks import task_config
from sim_server.core.terminal import LOSS_OF_CONTROL, OUT_OF_ENERGY
from tests.core.simkit import make_sim, park, step

WATER = {
    "East River at 42nd St": (40.7480, -73.9640),
    "East River at ER03": (40.7060, -73.9760),
    "Hudson at 72nd St": (40.7800, -73.9970),
    "Harlem River": (40.8400, -73.9316),
    "Upper Bay": (40.6700, -74.0500),
    "Hudson at Yonkers (hand-digitised)": (40.9350, -73.9120),
    "Atlantic": (40.5000, -73.8000),
}
LAND = {
    "Central Park": (40.7812, -73.9665),
    "Midtown": (40.7549, -73.9840),
    "Brooklyn": (40.6782, -73.9442),
    "Staten Island": (40.5795, -74.1502),
    "Jersey City": (40.7178, -74.0431),
    "Roosevelt Island": (40.7615, -73.9505),
    "Governors Island": (40.6895, -74.0168),
}
CENTRAL_PARK = LAND["Central Park"]
EAST_RIVER = WATER["East River at 42nd St"]

# 8 vertiports of a city far from New York (Chicago), joined to a ring of network nodes
CITY = [("ORD", 41.9786, -87.9048), ("MDW", 41.7868, -87.7522), ("LOOP", 41.8837, -87.6325),
        ("NAVY", 41.8917, -87.6086), ("HYDE", 41.7943, -87.5907), ("EVAN", 42.0451, -87.6877),
        ("OAKB", 41.8850, -87.7845), ("PULL", 41.6920, -87.6090)]


def write_city(folder: Path) -> Path:
    """A scenario folder of :data:`CITY`: each vertiport joined to a node 500 m off, the nodes joined in a ring
    through a mid-point node between each pair of neighbours (far from any vertiport: room for a hazard)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "vertiports.csv").write_text(
        "id,name,lat,lon,catchment,node\n" + "".join(f"{v},{v},{a},{o},100000,N{v}\n" for v, a, o in CITY))
    ring = []
    for (v, a, o), (_, a2, o2) in zip(CITY, CITY[1:] + CITY[:1], strict=True):
        ring += [(f"N{v}", a + 0.004, o + 0.004), (f"M{v}", (a + a2) / 2, (o + o2) / 2)]
    (folder / "nodes.csv").write_text("id,lat,lon\n" + "".join(f"{n},{a},{o}\n" for n, a, o in ring))
    ids = [n for n, _, _ in ring]
    (folder / "edges.csv").write_text(
        "source,target\n" + "".join(f"{a},{b}\n" for a, b in zip(ids, ids[1:] + ids[:1], strict=True)))
    return folder


def test_mask_has_the_rivers_and_the_land():
    mask = nyc_land_mask()
    for name, (lat, lon) in WATER.items():
        assert not mask.is_land(lat, lon), name
    for name, (lat, lon) in LAND.items():
        assert mask.is_land(lat, lon), name
    lat_min, lat_max, lon_min, lon_max = mask.box
    assert mask.is_land(lat_max + 1.0, lon_min - 1.0)  # outside the mask: it says nothing, counted as land
    assert 0.5 < mask.land.mean() < 0.9
    assert "OpenStreetMap" in mask.source


def test_bin_land_fraction_matches_dense_sampling():
    """The fast fraction (sub-sampled only near shores, interpolated projection) equals a brute-force count
    of 4 x 4 exactly projected points per bin, over the East River and Roosevelt Island."""
    proj = Projection(40.7686, -73.9753)
    mask = nyc_land_mask()
    x, y = proj.to_xy(40.745, -73.975)
    x0, y0, cell, n = float(x), float(y), 100.0, 40
    fast = mask.fraction(proj, x0, y0, cell, n, n)
    offs = (np.arange(4) + 0.5) / 4 * cell
    gx = x0 + (np.arange(n)[:, None] * cell + offs[None, :]).ravel()
    gy = y0 + (np.arange(n)[:, None] * cell + offs[None, :]).ravel()
    lat, lon = proj.to_latlon(*np.meshgrid(gx, gy))
    dense = mask.is_land(lat, lon).reshape(n, 4, n, 4).mean(axis=(1, 3))
    assert 0.2 < dense.mean() < 0.9 and ((dense > 0) & (dense < 1)).any()  # the box holds land, water and shores
    assert np.abs(fast - dense).max() <= 1.0 / 16 + 1e-6  # one sub-point at most, from the rounded projection
    assert np.abs(fast - dense).mean() < 0.005


def test_land_only_keeps_every_area_total_and_empties_the_water():
    proj = Projection(40.7686, -73.9753)
    land = synthetic_nyc_raster(proj, extent_m=100000.0)
    plain = synthetic_nyc_raster(proj, extent_m=100000.0, land_only=False)
    for hour in (3.0, 13.0):
        assert land.total(hour) == pytest.approx(plain.total(hour), rel=1e-5)
    # each area's own Gaussian keeps its census total over its land
    n = land.shape[0]
    xs = land.x0 + (np.arange(n) + 0.5) * land.cell_m
    ys = land.y0 + (np.arange(n) + 0.5) * land.cell_m
    frac = nyc_land_mask().fraction(proj, land.x0, land.y0, land.cell_m, n, n)
    for area, _ in NYC_RESIDENTIAL:
        cx, cy = proj.to_xy(area.lat, area.lon)
        g = _gaussian_grid(area, float(cx), float(cy), xs, ys)
        on_land = g * frac * (g.sum() / (g * frac).sum())
        assert on_land.sum() == pytest.approx(area.people, rel=0.01), area.name
    for name, (lat, lon) in WATER.items():
        x, y = proj.to_xy(lat, lon)
        if name == "Harlem River":  # 100-200 m wide: its bins are part shore, with fewer people than before
            assert land.people(x, y, 13.0) < 0.5 * plain.people(x, y, 13.0), name
            continue
        assert land.people(x, y, 13.0) == 0.0, name
        if name.startswith("East River"):
            assert plain.people(x, y, 13.0) > 100.0  # the old model put 100+ people per bin there
    for name, (lat, lon) in LAND.items():
        x, y = proj.to_xy(lat, lon)
        assert land.people(x, y, 13.0) >= plain.people(x, y, 13.0) * 0.999, name


def test_a_fall_on_the_east_river_and_one_in_central_park():
    """Two aircraft run out of energy in a T5 simulation: over the East River nobody is at risk, over Central
    Park the P_c is high."""
    sim = make_sim("T5", fleet=2, hazards=False)
    sim.wind[:] = 0.0
    sim.state.wind_x[:] = 0.0
    sim.state.wind_y[:] = 0.0
    proj = sim.scenario.projection
    for s, (lat, lon) in enumerate((EAST_RIVER, CENTRAL_PARK)):
        x, y = proj.to_xy(lat, lon)
        park(sim, s, x=float(x), y=float(y), hdg=29.0, tas=0.0, energy=1e-4)  # no travel: falls straight down
    r = step(sim)
    assert r.terminal[0] == OUT_OF_ENERGY and r.terminal[1] == OUT_OF_ENERGY
    p_c = sim.state.p_casualty
    assert p_c[0] < 1e-3
    assert p_c[1] > 0.9


def test_a_loss_of_control_falls_ahead_into_the_river_or_onto_manhattan():
    """Two aircraft lose control 85 m inside the Manhattan shore at 42nd St, 1,000 ft up at 45 m/s: the one
    heading east comes down about 310 m out, in the East River, nobody at risk; the one heading west comes
    down in Murray Hill."""
    sim = make_sim("T5", fleet=2, hazards=False)
    st = sim.state
    sim.wind[:] = 0.0
    st.wind_x[:] = 0.0
    st.wind_y[:] = 0.0
    x, y = sim.scenario.projection.to_xy(40.7480, -73.9690)
    for s, hdg in ((0, 90.0), (1, 270.0)):
        park(sim, s, x=float(x), y=float(y), hdg=hdg, tas=45.0)
        st.alt[s] = 304.8
    sim.terminate(np.array([0, 1]), LOSS_OF_CONTROL)
    assert st.p_casualty[0] < 1e-3
    assert st.p_casualty[1] > 0.5


def test_population_choice_rules(tmp_path):
    nyc = load_scenario("nyc")
    auto = load_population("auto", nyc)
    assert auto.kind == "synthetic_nyc" and auto.raster is cached_synthetic_nyc(nyc.projection.lat0,
                                                                                   nyc.projection.lon0)
    zero = load_population(RASTER_ZERO, nyc)
    assert zero.kind == "zero" and zero.as_dict()["zero_population"] and zero.raster.total(12.0) == 0.0
    city = load_scenario(write_city(tmp_path / "city"))
    with pytest.raises(ConfigError) as e:
        load_population("auto", city)
    msg = str(e.value)
    assert "no population covers scenario 'city'" in msg and "8 of 8 vertiports" in msg
    assert "--zero-population" in msg and "\n" not in msg
    assert load_population(RASTER_ZERO, city).kind == "zero"
    # the summary the CLI and the results use: None without the plugin, refused where uncovered
    assert ground_risk.population_summary(task_config("T3"), city) is None
    with pytest.raises(ConfigError):
        ground_risk.population_summary(task_config("T5"), city)
    # the old names still work for callers that know only a projection (the heuristic-risk planner)
    assert load_raster("auto", nyc.projection) is auto.raster
    assert load_raster("zero", nyc.projection).total(3.0) == 0.0


def _city_raster(city) -> dict[str, np.ndarray | float]:
    lat = np.array([a for _, a, _ in CITY])
    lon = np.array([o for _, _, o in CITY])
    return {"lat0": float(lat.min()) - 0.05, "lon0": float(lon.min()) - 0.05, "cell_m": 500.0,
            "residential": np.full((90, 70), 400.0)}


def test_a_scenario_folder_carries_its_own_population(tmp_path):
    folder = write_city(tmp_path / "city")
    np.savez(folder / "population.npz", **_city_raster(load_scenario(folder)))
    city = load_scenario(folder)
    choice = load_population("auto", city)
    assert choice.kind == "scenario_file" and choice.source.endswith("population.npz")
    x, y = city.vertiport_xy[2]
    assert choice.raster.people(x, y, 12.0) == pytest.approx(400.0)
    summary = ground_risk.population_summary(task_config("T5"), city)
    assert summary["population"] == "scenario_file" and not summary["zero_population"]


def test_a_scenario_geotiff_is_read_and_covers_its_footprint(tmp_path):
    import tifffile  # a dependency of the package: this test always runs

    folder = write_city(tmp_path / "city")
    # 30 arc-second pixels (about 900 m x 700 m) over the whole city, people only in one corner
    d = 30.0 / 3600.0
    lat_top, lon_left = 42.10, -88.00
    img = np.zeros((60, 60), dtype=np.float32)
    img[50:, 50:] = 3.0
    tifffile.imwrite(folder / "population.tif", img, extratags=[
        (33550, 12, 3, (d, d, 0.0), False), (33922, 12, 6, (0.0, 0.0, 0.0, lon_left, lat_top, 0.0), False)])
    city = load_scenario(folder)
    choice = load_population("auto", city)  # the vertiports lie in the footprint, not only where people are
    assert choice.kind == "scenario_file" and choice.source.endswith("population.tif")
    assert choice.raster.total(3.0) == pytest.approx(float(img.sum()), rel=1e-5)
