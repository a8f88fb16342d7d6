"""Population rasters: the synthetic NYC model, the time-of-day weight, and user-raster loading."""

from __future__ import annotations

import numpy as np
import pytest

from plugins.population import (
    MODELLED_DAYTIME_TOTAL,
    MODELLED_RESIDENTIAL_TOTAL,
    PopulationRaster,
    daytime_weight,
    load_raster,
    synthetic_nyc_raster,
)
from sim_server.core.geo import Projection

MIDTOWN = (40.7549, -73.9840)
UPPER_WEST_SIDE = (40.7870, -73.9754)
STATEN_ISLAND = (40.5795, -74.1502)


@pytest.fixture(scope="module")
def proj() -> Projection:
    return Projection(40.7128, -74.0060)


@pytest.fixture(scope="module")
def raster(proj) -> PopulationRaster:
    return synthetic_nyc_raster(proj)


def _xy(proj, latlon):
    x, y = proj.to_xy(latlon[0], latlon[1])
    return float(x), float(y)


def test_integral_matches_modelled_total(proj, raster):
    big = synthetic_nyc_raster(proj, extent_m=80000.0)
    assert big.shape == (800, 800)
    assert big.total(3.0) == pytest.approx(MODELLED_RESIDENTIAL_TOTAL, rel=0.01)
    assert big.total(13.0) == pytest.approx(MODELLED_DAYTIME_TOTAL, rel=0.01)
    # the default 40 km square still holds the bulk of NYC
    assert raster.shape == (400, 400)
    assert raster.total(3.0) == pytest.approx(MODELLED_RESIDENTIAL_TOTAL, rel=0.10)
    assert raster.total(13.0) == pytest.approx(MODELLED_DAYTIME_TOTAL, rel=0.10)
    assert 9.5e6 < MODELLED_RESIDENTIAL_TOTAL < 10.5e6


def test_build_is_deterministic(proj):
    a = synthetic_nyc_raster(proj, extent_m=80000.0)
    b = synthetic_nyc_raster(proj, extent_m=80000.0)
    assert np.array_equal(a.residential, b.residential) and np.array_equal(a.daytime, b.daytime)
    assert a.residential.dtype == np.float32 and a.daytime.dtype == np.float32
    assert a.bin_area_m2 == 10000.0


def test_midtown_denser_than_staten_island(proj, raster):
    for hour in (2.0, 13.0, 18.0):
        mid = raster.people(*_xy(proj, MIDTOWN), hour)
        si = raster.people(*_xy(proj, STATEN_ISLAND), hour)
        assert mid > 3 * si > 0


def test_daytime_manhattan_exceeds_night(proj, raster):
    x, y = _xy(proj, MIDTOWN)
    assert raster.people(x, y, 13.0) > 2 * raster.people(x, y, 2.0)
    # over the whole of Manhattan (a box along the island) too
    lat = np.linspace(40.70, 40.87, 60)
    lon = np.linspace(-74.015, -73.93, 60)
    mx, my = proj.to_xy(lat, lon)
    assert raster.people(mx, my, 13.0).sum() > raster.people(mx, my, 2.0).sum()
    # residential areas empty out a little by day
    bx, by = _xy(proj, (40.6782, -73.9442))
    assert raster.people(bx, by, 13.0) < raster.people(bx, by, 2.0)


def test_outside_points_give_zero(raster):
    x_min, x_max, y_min, y_max = raster.extent
    xs = np.array([x_min - 1.0, x_max + 1.0, 0.5 * (x_min + x_max), 0.5 * (x_min + x_max), np.nan, x_max])
    ys = np.array([0.0, 0.0, y_min - 1.0, y_max + 5.0, 0.0, y_max])
    out = raster.people(xs, ys, 13.0)
    assert out.shape == (6,)
    assert np.all(out == 0.0)


def test_people_broadcasts_and_reads_the_right_bin(proj, raster):
    x, y = _xy(proj, UPPER_WEST_SIDE)
    hours = np.array([0.0, 7.5, 13.0, 18.0, 24.0])
    out = raster.people(x, y, hours)
    assert out.shape == (5,)
    i = int((x - raster.x0) // raster.cell_m)
    j = int((y - raster.y0) // raster.cell_m)
    assert out[0] == pytest.approx(raster.residential[j, i])
    assert out[2] == pytest.approx(raster.daytime[j, i])
    assert out[4] == pytest.approx(out[0])
    xs = np.full((3, 4), x)
    assert raster.people(xs, y, 12.0).shape == (3, 4)


def test_daytime_weight():
    assert daytime_weight(3.0) == 0.0
    assert daytime_weight(13.0) == 1.0
    assert daytime_weight(22.0) == 0.0
    assert daytime_weight(37.0) == 1.0  # 13:00 the next day
    assert 0.0 < daytime_weight(7.5) < 1.0 and 0.0 < daytime_weight(18.0) < 1.0
    up = daytime_weight(np.linspace(6.0, 9.0, 50))
    down = daytime_weight(np.linspace(16.0, 20.0, 50))
    assert np.all(np.diff(up) > 0) and np.all(np.diff(down) < 0)
    w = daytime_weight(np.linspace(0.0, 24.0, 1000))
    assert np.all((w >= 0) & (w <= 1))


def _save(path, raster, proj, with_daytime=True, **override):
    lat0, lon0 = proj.to_latlon(raster.x0, raster.y0)
    data = {
        "lat0": float(lat0),
        "lon0": float(lon0),
        "cell_m": raster.cell_m,
        "residential": raster.residential,
    }
    if with_daytime:
        data["daytime"] = raster.daytime
    data.update(override)
    data = {k: v for k, v in data.items() if v is not None}
    np.savez(path, **data)


def test_npz_round_trip(tmp_path, proj, raster):
    path = tmp_path / "pop.npz"
    _save(path, raster, proj)
    back = load_raster(path, proj)
    assert back.x0 == pytest.approx(raster.x0, abs=1e-3)
    assert back.y0 == pytest.approx(raster.y0, abs=1e-3)
    assert back.cell_m == raster.cell_m
    assert np.array_equal(back.residential, raster.residential)
    assert np.array_equal(back.daytime, raster.daytime)
    x, y = _xy(proj, MIDTOWN)
    assert back.people(x, y, 13.0) == pytest.approx(raster.people(x, y, 13.0))


def test_npz_without_daytime_uses_residential(tmp_path, proj):
    path = tmp_path / "small.npz"
    res = np.arange(12, dtype=float).reshape(3, 4)
    np.savez(path, lat0=40.7, lon0=-74.0, cell_m=50.0, residential=res)
    r = load_raster(str(path), proj)
    assert r.shape == (3, 4) and r.cell_m == 50.0 and r.bin_area_m2 == 2500.0
    assert np.array_equal(r.daytime, r.residential)
    # bin (row 1, col 2) lies 2.5 cells east and 1.5 cells north of the corner
    assert r.people(r.x0 + 125.0, r.y0 + 75.0, 3.0) == pytest.approx(6.0)


@pytest.mark.parametrize(
    ("override", "needle"),
    [
        ({"residential": None}, "'residential'"),
        ({"lat0": None}, "'lat0'"),
        ({"cell_m": None}, "'cell_m'"),
        ({"residential": np.ones(10)}, "'residential'"),
        ({"daytime": np.ones((2, 2))}, "'daytime'"),
        ({"residential": -np.ones((3, 3)), "daytime": None}, "'residential'"),
        ({"cell_m": np.array([1.0, 2.0])}, "'cell_m'"),
        ({"lat0": 123.0}, "'lat0'"),
    ],
)
def test_bad_npz_names_file_and_key(tmp_path, proj, raster, override, needle):
    path = tmp_path / "bad_pop.npz"
    small = PopulationRaster(raster.x0, raster.y0, 100.0, np.ones((3, 3)), np.ones((3, 3)))
    _save(path, small, proj, **override)
    with pytest.raises(ValueError) as ei:
        load_raster(path, proj)
    msg = str(ei.value)
    assert "bad_pop.npz" in msg and needle in msg


def test_unreadable_files(tmp_path, proj):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="junk.npz"):
        load_raster(junk, proj)
    with pytest.raises(ValueError, match="missing.npz"):
        load_raster(tmp_path / "missing.npz", proj)
    with pytest.raises(ValueError, match="unsupported"):
        load_raster(tmp_path / "pop.csv", proj)


def test_geotiff_without_tifffile(tmp_path, proj, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "tifffile", None)  # makes `import tifffile` raise ImportError
    with pytest.raises(ValueError, match="reading GeoTIFF needs the tifffile package: pip install tifffile"):
        load_raster(tmp_path / "pop.tif", proj)


def test_geotiff_geographic(tmp_path, proj):
    import tifffile  # a dependency of the package: this test always runs
    # 3 arc-second pixels (~90 m x 70 m) over lower Manhattan, north-up
    ny, nx = 20, 30
    img = np.full((ny, nx), 2.0, dtype=np.float32)
    img[0, 0] = 50.0  # the north-west pixel
    d = 3.0 / 3600.0
    lat_top, lon_left = 40.72, -74.02
    path = tmp_path / "pop.tif"
    tifffile.imwrite(
        path,
        img,
        extratags=[
            (33550, 12, 3, (d, d, 0.0), False),
            (33922, 12, 6, (0.0, 0.0, 0.0, lon_left, lat_top, 0.0), False),
        ],
    )
    r = load_raster(path, proj)
    assert r.total(3.0) == pytest.approx(float(img.sum()), rel=1e-5)
    x, y = proj.to_xy(lat_top - 0.5 * d, lon_left + 0.5 * d)
    assert r.people(x, y, 3.0) >= 50.0
    bad = tmp_path / "plain.tif"
    tifffile.imwrite(bad, img)
    with pytest.raises(ValueError, match="plain.tif"):
        load_raster(bad, proj)
