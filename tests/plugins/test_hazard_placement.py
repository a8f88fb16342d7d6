"""The evaluation placement of the loss-of-control field (``hazards.placement = busiest``): the busiest network
node with no vertiport within the field's reach (radius + margin)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from plugins.hazard_placement import busiest_node, traffic_load, vertiport_clearance
from sim_server.core.errors import ConfigError
from sim_server.core.hazards import LOSS_OF_CONTROL
from sim_server.core.routes import route_table
from sim_server.core.scenario import load_scenario
from sim_server.core.simulation import EpisodeSpec, Simulation
from sim_server.core.tasks import task_config


def loc_centres(sim: Simulation) -> np.ndarray:
    hz = sim.hazards
    return hz.xy[0][(hz.kind[0] == LOSS_OF_CONTROL) & hz.on[0]]


def nearest_vertiport_m(scenario, xy: np.ndarray) -> float:
    return float(np.hypot(*(np.asarray(scenario.vertiport_xy) - xy).T).min())


def test_nyc_evaluation_field_keeps_every_vertiport_out_of_reach() -> None:
    cfg = task_config("T3", **{"hazards.placement": "busiest", "traffic.fleet_size": 2, "traffic.window_h": 0.1})
    sim = Simulation(cfg, episodes=[EpisodeSpec(0, 0), EpisodeSpec(7, 3)])
    sc = sim.scenario
    reach = cfg.hazards.placement_reach_m
    assert reach == cfg.hazards.radius_m + cfg.hazards.placement_margin_m == 1500.0
    (centre,) = loc_centres(sim)
    assert nearest_vertiport_m(sc, centre) >= reach
    # the same static node in every episode, and it is the busiest of the nodes that qualify
    np.testing.assert_array_equal(sim.hazards.xy[1][(sim.hazards.kind[1] == LOSS_OF_CONTROL) & sim.hazards.on[1]],
                                  [centre])
    load = traffic_load(sc, sim.routes, cfg.traffic.gravity_distance_km)
    clear = vertiport_clearance(sc) >= reach
    node = int(np.flatnonzero(np.all(np.isclose(sc.node_xy, centre), axis=1))[0])
    assert sc.node_ids[node] == "ER04"
    assert load[node] == load[clear].max() > 0.25  # over a quarter of the nominal demand flies over it
    # the busiest node overall (ER03, 811 m from the Brooklyn Navy Yard vertiport) is not it
    assert sc.node_ids[int(load.argmax())] == "ER03" and not clear[int(load.argmax())]


SYNTH_VERTIPORTS = """id,name,lat,lon,catchment,node
A,Alpha,40.7000,-74.0000,1000,N1
B,Bravo,40.7072,-73.9000,1000,H
C,Charlie,40.7000,-73.8500,1000,N3
"""
SYNTH_NODES = """id,lat,lon
N1,40.7000,-73.9900
M,40.7000,-73.9500
H,40.7000,-73.9000
N3,40.7000,-73.8600
"""
SYNTH_EDGES = """source,target
N1,M
M,H
H,N3
"""


def synthetic(tmp_path: Path):
    """A line A - N1 - M - H - N3 - C with B hanging off H, 800 m from it: H carries every route but traps B."""
    for name, text in (("vertiports.csv", SYNTH_VERTIPORTS), ("nodes.csv", SYNTH_NODES), ("edges.csv", SYNTH_EDGES)):
        (tmp_path / name).write_text(text)
    return load_scenario(tmp_path)


def test_synthetic_scenario_picks_the_busiest_clear_node(tmp_path: Path) -> None:
    sc = synthetic(tmp_path)
    cfg = task_config("T3", **{"hazards.placement": "busiest", "traffic.fleet_size": 2, "traffic.window_h": 0.1})
    routes = route_table(sc)
    load = traffic_load(sc, routes, cfg.traffic.gravity_distance_km)
    assert sc.node_ids[int(load.argmax())] == "H"
    sim = Simulation(cfg, sc, [EpisodeSpec(0, 0)])
    (centre,) = loc_centres(sim)
    np.testing.assert_allclose(centre, sc.node_xy[sc.node_ids.index("M")])
    assert nearest_vertiport_m(sc, centre) >= cfg.hazards.placement_reach_m
    # a margin no node can keep: a clear error naming the setting, not a field on a vertiport
    with pytest.raises(ConfigError, match="placement_margin_m"):
        busiest_node(sc, routes, cfg.traffic.gravity_distance_km, 5000.0)


def test_margin_must_not_be_negative() -> None:
    with pytest.raises(ConfigError, match="placement_margin_m"):
        task_config("T3", **{"hazards.placement_margin_m": -1.0})
