"""The scene under the traffic: the core's own hazards and raster, from a simulation or from reset data."""

from __future__ import annotations

import json
import math

import numpy as np

from sim_server.core.simulation import EpisodeSpec, Simulation
from sim_server.episode import build_config
from sim_server.events import reset_data
from sim_server.recording.synthetic import hazard_list as core_hazards
from sim_server.view.scene import SceneBuilder, plane, scene_from_sim


def _sim(task: str, seed: int = 0, day: int = 3) -> Simulation:
    from sim_server.core.scenario import load_scenario

    cfg = build_config(task, placement="random_node", window_h=0.25, fleet=10)
    return Simulation(cfg, load_scenario(cfg.scenario), [EpisodeSpec(seed, day)])


def test_scene_from_reset_data_places_the_cores_hazards() -> None:
    sim = _sim("T3")
    b = SceneBuilder.from_reset(reset_data(sim))
    s = b.scene()
    got = [(h["kind"], round(h["lat"], 5), round(h["lon"], 5), h["sigma_m"]) for h in s.hazards]
    want = [(h["kind"], round(h["lat"], 5), round(h["lon"], 5), h["sigma_m"]) for h in core_hazards(sim)]
    assert got == want and len(got) == 2
    nofly = next(h for h in s.hazards if h["kind"] == "nofly")
    loc = next(h for h in s.hazards if h["kind"] == "loss_of_control")
    cfg = sim.config.hazards
    # a no-fly zone ends flights where P_H > beta: exp(-r²/2σ²) = beta at the reach
    assert math.isclose(math.exp(-nofly["reach_m"] ** 2 / (2 * cfg.sigma_m**2)), cfg.nofly_beta, rel_tol=1e-3)
    assert loc["reach_m"] == cfg.radius_m == 1000.0
    assert s.population is None  # ground risk is off in T3
    assert len(s.vertiports) == sim.scenario.n_vertiports
    assert s.corridors.shape == (sim.scenario.graph.number_of_edges(), 4)
    json.dumps(s.as_dict(), allow_nan=False)


def test_stack_commands_change_the_scene() -> None:
    sim = _sim("T3")
    b = SceneBuilder.from_reset(reset_data(sim))
    assert b.apply_stack("LOC 40.75,-73.99,300", 60.0)
    assert not b.apply_stack("HDG AC001,90", 60.0)  # not a scene command
    s = b.scene(60.0)
    assert any(h["kind"] == "loss_of_control" and h["sigma_m"] == 300.0 and abs(h["lat"] - 40.75) < 1e-6
               for h in s.hazards)
    assert b.apply_stack("NOFLY POLY 40.70,-74.00,40.71,-74.00,40.71,-73.99", 70.0)
    assert len(b.scene(70.0).polygons) == 1
    # a moving hazard goes on at its velocity
    h = next(h for h in s.hazards if h["sigma_m"] == 300.0)
    assert b.apply_stack(f"LOC VEL {h['index']},10,0", 80.0)
    moved = next(x for x in b.scene(80.0).hazards_at(180.0) if x["index"] == h["index"])
    x0, _ = plane(h["lat"], h["lon"], b.scene().center)
    x1, _ = plane(moved["lat"], moved["lon"], b.scene().center)
    assert abs(float(x1 - x0) - 1000.0) < 5.0  # 10 m/s east for 100 s


def test_population_layer_with_ground_risk() -> None:
    sim = _sim("T5")
    s = scene_from_sim(sim)
    p = s.population
    assert p is not None and p.rgba.dtype == np.uint8 and p.rgba.ndim == 3 and p.rgba.shape[2] == 4
    assert p.hour == sim.config.traffic.window_start_h
    assert p.rgba[..., 3].max() > 0 and p.peak_per_km2 > 10_000  # Manhattan by day
    lat_s, lon_w, lat_n, lon_e = p.bounds
    assert lat_s < 40.71 < lat_n and lon_w < -74.0 < lon_e  # the raster covers lower Manhattan
    d = s.as_dict()
    assert d["population"]["png"].startswith("iVBOR")  # a PNG, base64
    # the image follows the clock by quarter hours
    b = SceneBuilder.from_reset(reset_data(sim))
    assert b.population_key(0.0) == 7.0 and b.population_key(3 * 3600.0) == 10.0
