"""Shared by the loss_of_control and nofly plugins: where hazards go at reset, and their stack commands
(the per-step check is the core's compiled ``kernel.hazard_check``)."""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from sim_server.core.plugin_api import (
    KIND_NAMES,
    STREAM_HAZARD,
    ConfigError,
    StackError,
    TrafficConfig,
    demand_matrix,
)


@lru_cache(maxsize=8)
def traffic_load(scenario, routes, demand_key: float) -> np.ndarray:
    """Per scenario node, the share of nominal flights whose planned route passes over it: each vertiport
    pair's route weighted by its gravity-model demand (weights sum to 1); vertiports themselves get -1."""
    p = demand_matrix(scenario, TrafficConfig(gravity_distance_km=demand_key))
    w = p * (scenario.vertiport_catchment / scenario.vertiport_catchment.sum())[:, None]
    load = np.zeros(len(scenario.node_ids))
    vps = set(scenario.vertiport_ids)
    for i, row in enumerate(routes.nodes):
        for j, path in enumerate(row):
            if i != j:
                for n in path[1:-1]:
                    load[n] += w[i, j]
    for k, nid in enumerate(scenario.node_ids):
        if nid in vps:
            load[k] = -1.0
    load.setflags(write=False)
    return load


def vertiport_clearance(scenario) -> np.ndarray:
    """Per scenario node, the distance to the nearest vertiport [m]."""
    xy = np.asarray(scenario.node_xy, dtype=float)
    vp = np.asarray(scenario.vertiport_xy, dtype=float)
    return np.hypot(xy[:, None, 0] - vp[None, :, 0], xy[:, None, 1] - vp[None, :, 1]).min(axis=1)


@lru_cache(maxsize=8)
def busiest_node(scenario, routes, demand_key: float, reach_m: float) -> int:
    """The evaluation field's node: among the network nodes with no vertiport closer than ``reach_m``
    (the hazard radius plus a margin), the one that the most nominal traffic flies over — where the
    paper's evaluation put the hazard, without trapping a vertiport inside it (docs/model.md,
    "Evaluation hazard placement")."""
    load = traffic_load(scenario, routes, demand_key)
    clear = vertiport_clearance(scenario) >= reach_m
    network = load >= 0.0
    if not (clear & network).any():
        raise ConfigError(f"hazards.placement = busiest: no network node of scenario {scenario.name!r} lies "
                          f"{reach_m:.0f} m or more from every vertiport (lower hazards.placement_margin_m)")
    return int(np.where(clear & network, load, -np.inf).argmax())


def network_nodes(scenario) -> np.ndarray:
    vps = set(scenario.vertiport_ids)
    return np.array([k for k, nid in enumerate(scenario.node_ids) if nid not in vps])


def place(sim, kind: int, count: int) -> None:
    """Put ``count`` hazards of ``kind`` in every episode, per the configured placement."""
    cfg = sim.config.hazards
    nodes = network_nodes(sim.scenario)
    for b, episode in enumerate(sim.episodes):
        # one stream per kind, so that switching no-fly zones on never moves the loss-of-control field
        rng = np.random.default_rng(np.random.SeedSequence([episode.seed, episode.day, STREAM_HAZARD, kind]))
        for _ in range(count):
            if cfg.placement == "busiest" and kind == 0:
                node = busiest_node(sim.scenario, sim.routes, sim.config.traffic.gravity_distance_km,
                                    cfg.placement_reach_m)
            else:
                node = int(rng.choice(nodes))
            x, y = sim.scenario.node_xy[node]
            sim.hazards.add(b, kind, float(x), float(y), cfg.sigma_m)


def command(sim, kind: int, args: list[str]) -> str:
    """NAME lat,lon[,sigma] | NAME node_id | NAME DEL [i] | NAME MOVE i,lat,lon | NAME VEL i,vx,vy | NAME LIST."""
    name = KIND_NAMES[kind]
    hz = sim.hazards
    mine = np.flatnonzero(hz.on[0] & (hz.kind[0] == kind))
    sub = args[0].upper() if args else "LIST"
    try:
        if sub == "LIST":
            lat, lon = sim.scenario.projection.to_latlon(hz.xy[0, mine, 0], hz.xy[0, mine, 1])
            items = [f"{h}: {la:.5f},{lo:.5f}" for h, la, lo in zip(mine, np.atleast_1d(lat), np.atleast_1d(lon),
                                                                   strict=True)]
            return f"{name}: " + ("; ".join(items) if items else "none")
        if sub == "DEL":
            which = [int(args[1])] if len(args) > 1 else list(mine)
            for h in which:
                if h not in mine:
                    raise StackError(f"no {name} hazard {h}")
            for b in range(sim.n_episodes):
                for h in which:
                    hz.remove(b, h)
            return f"{name}: removed {len(which)}"
        if sub in ("MOVE", "VEL"):
            h, a, c = int(args[1]), float(args[2]), float(args[3])
            if h not in mine:
                raise StackError(f"no {name} hazard {h}")
            if not (np.isfinite(a) and np.isfinite(c)):
                raise StackError(f"{name} {sub}: values must be finite, got {a}, {c}")
            if sub == "MOVE" and not (-90 <= a <= 90 and -180 <= c <= 180):
                raise StackError(f"lat/lon out of range: {a}, {c}")
            if sub == "MOVE":
                x, y = sim.scenario.projection.to_xy(a, c)
                hz.xy[:, h] = (float(x), float(y))
            else:
                hz.velocity[:, h] = (a, c)
            hz.version += 1
            return f"{name} {h}: {sub.lower()} set"
        if len(args) == 1:
            if args[0] not in sim.scenario.node_ids:
                raise StackError(f"unknown network node {args[0]!r}")
            x, y = sim.scenario.node_xy[sim.scenario.node_ids.index(args[0])]
        else:
            lat, lon = float(args[0]), float(args[1])
            if not (-90 <= lat <= 90 and -180 <= lon <= 180):
                raise StackError(f"lat/lon out of range: {lat}, {lon}")
            x, y = sim.scenario.projection.to_xy(lat, lon)
        sigma = float(args[2]) if len(args) > 2 else sim.config.hazards.sigma_m
        if not (np.isfinite(sigma) and sigma > 0):
            raise StackError(f"sigma must be a finite number > 0 m, got {sigma}")
        hs = [hz.add(b, kind, float(x), float(y), sigma) for b in range(sim.n_episodes)]
        return f"{name} hazard {hs[0]} added"
    except (IndexError, ValueError) as e:
        if isinstance(e, StackError):
            raise
        raise StackError(f"{name}: bad arguments {args}: usage NAME lat,lon[,sigma] | node | DEL [i] | "
                         f"MOVE i,lat,lon | VEL i,vx[m/s],vy[m/s] | LIST") from None
