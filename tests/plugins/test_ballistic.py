"""Ballistic descent table and casualty probability."""

from __future__ import annotations

import math

import numpy as np
import pytest

from plugins.ballistic import (
    BallisticConfig,
    BallisticTable,
    casualty_probability,
    direct_fall,
    rcc321_casualty_area,
)


@pytest.fixture(scope="module")
def table() -> BallisticTable:
    return BallisticTable(BallisticConfig())


def test_config_defaults():
    cfg = BallisticConfig()
    assert cfg.mass_kg == 2200.0 and cfg.drag_area_m2 == 4.0
    assert cfg.casualty_area_m2 == pytest.approx(rcc321_casualty_area(49.0, 0.36)) == pytest.approx(57.76)
    assert BallisticConfig(casualty_area_m2=10.0).casualty_area_m2 == 10.0
    assert cfg.terminal_speed == pytest.approx(math.sqrt(2 * 2200 * 9.80665 / (1.225 * 4.0)))
    with pytest.raises(ValueError, match="mass_kg"):
        BallisticConfig(mass_kg=0.0)


def test_one_table_serves_every_simulation(monkeypatch):
    """The table is built once per process, when the first ground-risk simulation is constructed, and never
    while stepping: two T5 simulations flown for a few steps build it at most once between them. (How long one
    build takes is measured by ``benchmarks/ballistic_table.py``, docs/performance.md.)"""
    from tests.core.simkit import make_sim

    builds = []
    build = BallisticTable.__init__

    def counting(self, config=None):
        builds.append(config)
        build(self, config)

    monkeypatch.setattr(BallisticTable, "__init__", counting)
    for seed in (0, 1):
        sim = make_sim("T5", fleet=5, seed=seed)
        for _ in range(3):
            sim.step(None)  # no actions: every aircraft flies its plan
        assert np.isfinite(sim.observe()).all()
    assert len(builds) <= 1, builds


@pytest.mark.parametrize(
    ("h", "v0"), [(10.0, 20.0), (37.0, 51.1), (457.2, 89.5), (1524.0, 60.0), (2500.0, 120.0)]
)
def test_no_drag_matches_vacuum(h, v0):
    cfg = BallisticConfig(drag_area_m2=0.0)
    tab = BallisticTable(cfg)
    d, t = tab.lookup(h, v0)
    t_exact = math.sqrt(2 * h / cfg.g)
    assert float(d) == pytest.approx(v0 * t_exact, rel=0.005)
    assert float(t) == pytest.approx(t_exact, rel=0.005)
    assert direct_fall(h, v0, cfg)[0] == pytest.approx(v0 * t_exact, rel=1e-6)


@pytest.mark.parametrize(
    ("h", "v0"), [(3.7, 33.3), (123.4, 77.7), (457.0, 89.5), (1111.0, 13.3), (1999.0, 101.3), (2600.0, 60.0)]
)
def test_table_matches_direct_fall(table, h, v0):
    d, t = table.lookup(h, v0)
    d_ref, t_ref = direct_fall(h, v0, table.config)
    assert float(d) == pytest.approx(d_ref, rel=0.01)
    assert float(t) == pytest.approx(t_ref, rel=0.01)


def test_drag_shortens_travel_and_lengthens_fall():
    h, v0 = 900.0, 70.0
    ds, ts = [], []
    for cda in (0.0, 1.0, 4.0, 20.0):
        d, t = BallisticTable(BallisticConfig(drag_area_m2=cda)).lookup(h, v0)
        ds.append(float(d))
        ts.append(float(t))
    assert all(a > b for a, b in zip(ds, ds[1:], strict=False))
    assert all(a < b for a, b in zip(ts, ts[1:], strict=False))


def test_monotone_in_altitude_and_speed(table):
    assert np.all(np.diff(table.distance, axis=0)[:, 1:] > 0)
    assert np.all(np.diff(table.distance, axis=1)[1:] > 0)
    assert np.all(np.diff(table.t_fall, axis=0) > 0)


def test_fall_from_ground_is_zero(table):
    d, t = table.lookup(np.array([0.0, -5.0]), np.array([50.0, 80.0]))
    assert np.all(d == 0.0) and np.all(t == 0.0)
    assert direct_fall(0.0, 50.0, table.config) == (0.0, 0.0)
    ix, iy, tf = table.impact(100.0, -200.0, 0.0, 40.0, 10.0, 5.0, 5.0)
    assert (float(ix), float(iy), float(tf)) == (100.0, -200.0, 0.0)


def test_impact_direction_and_wind_drift(table):
    alt, vx, vy = 600.0, 30.0, -40.0  # 50 m/s towards the south-south-east
    ix, iy, tf = table.impact(1000.0, 2000.0, alt, vx, vy)
    d, t = table.lookup(alt, 50.0)
    assert float(tf) == pytest.approx(float(t))
    assert float(ix) - 1000.0 == pytest.approx(float(d) * 0.6)
    assert float(iy) - 2000.0 == pytest.approx(float(d) * -0.8)
    wx, wy = 4.0, -3.0
    jx, jy, tf2 = table.impact(1000.0, 2000.0, alt, vx, vy, wx, wy)
    assert float(tf2) == pytest.approx(float(tf))
    assert float(jx - ix) == pytest.approx(wx * float(tf))
    assert float(jy - iy) == pytest.approx(wy * float(tf))
    # hovering: straight down, then only the wind moves it
    hx, hy, ht = table.impact(0.0, 0.0, alt, 0.0, 0.0, wx, wy)
    assert float(hx) == pytest.approx(wx * float(ht)) and float(hy) == pytest.approx(wy * float(ht))


def test_impact_is_vectorised(table):
    rng = np.random.default_rng(1)
    n = 1000
    alt = rng.uniform(0, 1600, n)
    vx = rng.uniform(-60, 60, n)
    vy = rng.uniform(-60, 60, n)
    ix, iy, tf = table.impact(np.zeros(n), np.zeros(n), alt, vx, vy, 2.0, -1.0)
    assert ix.shape == iy.shape == tf.shape == (n,)
    for k in range(0, n, 250):
        one = table.impact(0.0, 0.0, alt[k], vx[k], vy[k], 2.0, -1.0)
        assert float(one[0]) == pytest.approx(ix[k]) and float(one[2]) == pytest.approx(tf[k])


def test_casualty_probability():
    a_c, a_bin = 57.76, 10000.0
    p_c, p_p = casualty_probability(np.array([0.0, 1.0, 2.5, 1e5]), a_c, a_bin)
    assert np.allclose(p_p, a_c / a_bin)
    assert p_c[0] == 0.0
    assert p_c[1] == pytest.approx(a_c / a_bin)
    assert p_c[2] == pytest.approx(1 - (1 - a_c / a_bin) ** 2.5)
    assert p_c[3] == pytest.approx(1.0)
    # casualty area larger than the bin: P_p clipped to 1
    p_c, p_p = casualty_probability(np.array([0.0, 0.3, 3.0]), 2e4, 1e4)
    assert np.all(p_p == 1.0)
    assert p_c[0] == 0.0 and p_c[1] == 1.0 and p_c[2] == 1.0
    # scalars and negative counts
    p_c, p_p = casualty_probability(-3.0, a_c, a_bin)
    assert float(p_c) == 0.0 and np.ndim(p_c) == 0
