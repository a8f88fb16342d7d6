"""The traffic generator (docs/model.md#3-traffic, UAMToolKit-like): reproducible days, fleet limits, turnaround,
vehicle types, energy and speed ranges, gravity demand."""

from __future__ import annotations

from collections import defaultdict

import numpy as np
import pytest

from sim_server.core.config import EnergyConfig, TrafficConfig
from sim_server.core.geo import KTS_TO_MPS
from sim_server.core.metrics import flight_records
from sim_server.core.routes import route_table
from sim_server.core.scenario import load_scenario
from sim_server.core.simulation import STREAM_TRAFFIC, EpisodeSpec
from sim_server.core.traffic import demand_matrix, generate_flights
from sim_server.core.vehicles import TYPE_NAMES, VMAX_MPS
from tests.core.simkit import make_sim, step


@pytest.fixture(scope="module")
def nyc():
    sc = load_scenario("nyc")
    return sc, route_table(sc)


def day(nyc, seed: int = 0, d: int = 0, **traffic):
    sc, routes = nyc
    cfg = TrafficConfig(**traffic)
    return generate_flights(sc, routes, cfg, EnergyConfig(), EpisodeSpec(seed, d).rng(STREAM_TRAFFIC)), cfg


COLS = ("aircraft", "leg", "departure_s", "origin", "destination", "vtype", "lane", "energy_kwh", "initial_tas_mps",
        "cruise_tas_mps")


def test_reproducible_by_seed(nyc) -> None:
    a, _ = day(nyc, 3, 1)
    b, _ = day(nyc, 3, 1)
    for k in COLS:
        assert getattr(a, k).tobytes() == getattr(b, k).tobytes(), k
    for other in ((4, 1), (3, 2)):
        c, _ = day(nyc, *other)
        assert not np.array_equal(a.departure_s[:10], c.departure_s[:10])


def test_full_day_shape(nyc) -> None:
    fl, cfg = day(nyc)
    sc, routes = nyc
    assert cfg.fleet_size == 100 and cfg.window_h == 3.0 and cfg.turnaround_s == 60.0
    assert set(np.unique(fl.aircraft)) == set(range(100))
    assert len(fl) > 300  # every aircraft flies leg after leg for the whole window
    # sorted by (aircraft, departure), legs numbered from 0
    order = np.lexsort((fl.departure_s, fl.aircraft))
    np.testing.assert_array_equal(order, np.arange(len(fl)))
    first = np.r_[True, fl.aircraft[1:] != fl.aircraft[:-1]]
    assert np.all(fl.leg[first] == 0)
    assert np.all(fl.leg[~first] == fl.leg[np.flatnonzero(~first) - 1] + 1)
    # first departures within the spread, every departure inside the window
    assert np.all((fl.departure_s[first] >= 0) & (fl.departure_s[first] < cfg.first_departure_spread_s))
    assert np.all(fl.departure_s < cfg.window_h * 3600.0)
    # an aircraft's next leg leaves from where the last one was going, after the nominal flight + turnaround
    nxt = np.flatnonzero(~first)
    np.testing.assert_array_equal(fl.origin[nxt], fl.destination[nxt - 1])
    planned = fl.departure_s[nxt - 1] + routes.length[fl.origin[nxt - 1], fl.destination[nxt - 1]] / \
        fl.cruise_tas_mps[nxt - 1] + cfg.turnaround_s
    np.testing.assert_allclose(fl.departure_s[nxt], planned)
    assert np.all(fl.origin != fl.destination)
    assert set(np.unique(fl.lane)) == set(range(8))


def test_types_uniform(nyc) -> None:
    counts = np.zeros(len(TYPE_NAMES))
    for seed in range(3):
        fl, _ = day(nyc, seed)
        counts += np.bincount(fl.vtype, minlength=4)
    share = counts / counts.sum()
    assert np.all(np.abs(share - 0.25) < 0.04), share
    chi2 = ((counts - counts.mean()) ** 2 / counts.mean()).sum()
    assert chi2 < 16.3  # p > 0.001 at 3 degrees of freedom


def test_energy_and_speed_ranges(nyc) -> None:
    fl, cfg = day(nyc)
    assert fl.energy_kwh.min() >= 20.0 and fl.energy_kwh.max() <= 250.0
    assert fl.energy_kwh.max() - fl.energy_kwh.min() > 200.0  # spans the range
    kn = fl.initial_tas_mps / KTS_TO_MPS
    assert kn.min() >= 5.0 and kn.max() <= 65.0 and kn.max() - kn.min() > 50
    frac = fl.cruise_tas_mps / VMAX_MPS[fl.vtype]
    assert frac.min() >= 0.5 and frac.max() <= 0.9


def test_speed_per_task() -> None:
    for task in ("T3", "T4", "T5"):
        sim = make_sim(task, fleet=20)
        kn = sim.flights.initial_tas_mps / KTS_TO_MPS
        assert kn.min() >= 5.0 and kn.max() <= 65.0
        st = sim.state
        np.testing.assert_allclose(st.tas[st.active] / KTS_TO_MPS, kn[st.flight[st.active]])
    for task in ("T1", "T2"):  # start at cruise speed
        sim = make_sim(task, fleet=20)
        np.testing.assert_array_equal(sim.flights.initial_tas_mps, sim.flights.cruise_tas_mps)


def test_evaluation_energy_range() -> None:
    sim = make_sim("T3", fleet=30, **{"energy.initial_kwh": (20.0, 90.0)})
    assert sim.flights.energy_kwh.min() >= 20.0 and sim.flights.energy_kwh.max() <= 90.0


def test_gravity_demand(nyc) -> None:
    sc, _ = nyc
    p = demand_matrix(sc, TrafficConfig())
    assert p.shape == (29, 29)
    np.testing.assert_allclose(p.sum(axis=1), 1.0)
    assert np.all(np.diag(p) == 0.0) and np.all(p >= 0)
    # nearer, bigger catchments draw more: within one origin the weight is catchment * exp(-d / 15 km)
    i = 0
    d = np.hypot(*(sc.vertiport_xy - sc.vertiport_xy[i]).T)
    w = sc.vertiport_catchment * np.exp(-d / 15000.0)
    w[i] = 0
    np.testing.assert_allclose(p[i], w / w.sum())
    # and the generated destinations follow it
    counts = np.zeros((29, 29))
    for seed in range(3):
        fl, _ = day(nyc, seed)
        np.add.at(counts, (fl.origin, fl.destination), 1)
    busiest = counts.sum(axis=1).argmax()
    got = counts[busiest] / counts[busiest].sum()
    assert np.abs(got - p[busiest]).sum() < 0.35  # total variation distance of a few hundred draws


def test_airborne_fleet_turnaround_and_quantised_departures() -> None:
    sim = make_sim("T3", fleet=6, window_h=1.0, seed=2, depart_now=False)
    st = sim.state
    fl = sim.flights
    max_air = int(st.active.sum())
    while not sim.done.all():
        r = step(sim)
        max_air = max(max_air, int(st.active.sum()))
        assert st.active.sum() <= 6
        for s in np.flatnonzero(r.spawned):  # departs at the first decision step at or after its slot
            f = int(st.flight[s])
            assert sim.t >= fl.departure_s[f] and sim.t % 5.0 == 0.0
    assert max_air >= 4
    legs = defaultdict(list)
    for rec in flight_records(sim):
        legs[rec["aircraft"]].append(rec)
    assert len(legs) == 6
    for recs in legs.values():
        recs.sort(key=lambda r: r["t_spawn_s"])
        for a, b in zip(recs, recs[1:], strict=False):
            assert b["t_spawn_s"] - a["t_end_s"] >= 60.0  # turnaround on the ground
            assert int(b["flight"].split(".")[1]) == int(a["flight"].split(".")[1]) + 1


def test_departure_waits_for_turnaround_after_a_late_arrival() -> None:
    """A leg that ends late pushes the next departure to end + turnaround (schedule slip), never earlier."""
    sim = make_sim("T1", fleet=1, window_h=1.0, seed=0)
    st = sim.state
    f0 = int(st.flight[0])
    nxt = int(sim.flight_next[f0])
    assert nxt >= 0
    sched = float(sim.flights.departure_s[nxt])
    st.tas_cmd[0] = st.tas_cruise[0] = st.vmin[0]  # fly the first leg slowly: it lands after the next leg's slot
    while st.flight[0] == f0:
        step(sim)
    end = float(sim.log.columns()["t_end"][-1])
    assert end + 60.0 > sched
    while not st.active[0]:
        step(sim)
    assert st.flight[0] == nxt
    assert end + 60.0 <= sim.t < end + 65.0


def test_planned_route_is_the_shortest_corridor_path(nyc) -> None:
    import networkx as nx

    sc, routes = nyc
    rng = np.random.default_rng(0)
    for i, j in rng.integers(0, 29, size=(12, 2)):
        if i == j:
            continue
        want = nx.shortest_path_length(sc.graph, sc.vertiport_ids[i], sc.vertiport_ids[j], weight="length")
        assert routes.length[i, j] == pytest.approx(want, rel=1e-5)  # edge lengths vs the projected polyline
        n = routes.n[i, j]
        np.testing.assert_allclose(routes.xy[i, j, n - 1], sc.vertiport_xy[j])  # ends at the destination
        assert routes.remaining[i, j, 0] == pytest.approx(
            want - np.hypot(*(routes.xy[i, j, 0] - sc.vertiport_xy[i])), rel=1e-5)
