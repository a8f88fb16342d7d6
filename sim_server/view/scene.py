"""What is drawn under the traffic: vertiports, corridors, hazard fields with their reach, the population raster.

A :class:`Scene` is built from a simulation at the start of an episode (:func:`scene_from_sim`) or from the
reset data a server publishes (config, seed, day: :class:`SceneBuilder`, which re-creates the episode's
hazards with the core's own placement and applies the ``LOC`` / ``NOFLY`` stack commands seen later). It is
pure data in geodetic coordinates; the browser viewer draws it on a canvas (``Scene.as_dict``, JSON) and the
envs' ``render_mode`` draw it with matplotlib (``agent_client.envs.render``). Both use the same map
projection (:func:`plane`) and the same colours (:data:`HOST_COLOURS`, :data:`TERMINAL_COLOURS`).

Reach of a hazard (see docs/model.md and docs/view.md): a loss-of-control field can end a flight anywhere
within ``hazards.radius_m`` (1 km) of its centre, where the draws happen; a no-fly zone ends it where
P_H > ``nofly_beta``, i.e. within σ·sqrt(2·ln(1/β)) (≈483 m). Both also carry the δT_H penalty within
``radius_m``. The population layer is the ground-risk plugin's own raster, summed into coarse bins.
"""

from __future__ import annotations

import base64
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sim_server.core.config import SimConfig
from sim_server.core.hazards import KIND_NAMES, LOSS_OF_CONTROL
from sim_server.core.scenario import Scenario, load_scenario
from sim_server.core.simulation import EpisodeSpec, Simulation
from sim_server.core.terminal import TERMINAL_COLOURS

M_PER_DEG = 111_320.0
"""Metres per degree of latitude in the display plane (:func:`plane`)."""

HOST_COLOURS: tuple[str, ...] = ("#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf",
                                 "#bcbd22", "#d62728", "#7f7f7f")
"""Colour of the i-th agent host (in order of first appearance), cycling."""

UNOWNED_COLOUR = "#555555"
"""Aircraft no host owns (the server's fallback flies them)."""

"""Colour of each terminal state (the same as the report's track map)."""

HAZARD_COLOURS = {"loss_of_control": "#d62728", "nofly": "#9467bd"}

POPULATION_BIN_M = 400.0
"""Side of a bin of the coarse population image [m] (the raster's 100 m bins, summed 4 x 4)."""

POPULATION_FLOOR_PER_KM2 = 100.0
"""Population density below which the image is transparent [people per km²]; shading is logarithmic above."""

ENERGY_FULL_KWH = 250.0
"""Energy shown as full green by the energy colouring [kWh]; ``energy.low_kwh`` (90) is yellow, 0 red."""

P_C_FLOOR = 1e-6
"""P_c shown at the bottom of the logarithmic P_c colouring (1e-6 .. 1e-2)."""


def plane(lat: np.ndarray | float, lon: np.ndarray | float, center: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """The display plane: metres east and north of ``center`` (lat0, lon0), equirectangular. Within a metro
    region it differs from the core's azimuthal-equidistant plane by well under a pixel."""
    lat0, lon0 = float(center[0]), float(center[1])
    x = (np.asarray(lon, dtype=float) - lon0) * (M_PER_DEG * math.cos(math.radians(lat0)))
    y = (np.asarray(lat, dtype=float) - lat0) * M_PER_DEG
    return x, y


@dataclass
class PopulationLayer:
    """A coarse image of the population raster: RGBA, row 0 the northern row, spanning ``bounds``."""

    rgba: np.ndarray  # (H, W, 4) uint8
    bounds: tuple[float, float, float, float]  # lat_south, lon_west, lat_north, lon_east [deg]
    hour: float  # time of day the people were counted at [h]
    peak_per_km2: float  # people per km² of the densest bin (the darkest colour)

    def png_base64(self) -> str:
        import matplotlib.image

        buf = io.BytesIO()
        matplotlib.image.imsave(buf, self.rgba, format="png")
        return base64.b64encode(buf.getvalue()).decode("ascii")


@dataclass
class Scene:
    """Everything static (or slowly changing) on the map of one episode; geodetic coordinates."""

    scenario: str
    center: tuple[float, float]
    bounds: tuple[float, float, float, float]  # lat_min, lon_min, lat_max, lon_max of the network, padded
    vertiports: list[dict[str, Any]]  # {id, name, lat, lon}
    corridors: np.ndarray  # (E, 4) lat1, lon1, lat2, lon2 of every corridor edge
    hazards: list[dict[str, Any]]  # {kind, lat, lon, sigma_m, reach_m, radius_m, vx, vy} (velocity east/north m/s)
    polygons: list[np.ndarray] = field(default_factory=list)  # no-fly polygons, (K, 2) lat, lon
    population: PopulationLayer | None = None
    task: str = ""
    seed: int | None = None
    day: int | None = None
    window_start_h: float = 0.0
    decision_dt_s: float = 5.0
    t_ref: float = 0.0  # sim time [s] the hazard positions hold at (moving hazards go on at their velocity)
    low_energy_kwh: float = 90.0

    def hazards_at(self, t: float) -> list[dict[str, Any]]:
        """The hazards with moving ones advanced to sim time ``t``."""
        dt = float(t) - self.t_ref
        out = []
        for h in self.hazards:
            if dt and (h["vx"] or h["vy"]):
                h = dict(h, lat=h["lat"] + h["vy"] * dt / M_PER_DEG,
                         lon=h["lon"] + h["vx"] * dt / (M_PER_DEG * math.cos(math.radians(h["lat"]))))
            out.append(h)
        return out

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form (what the page draws); the population image as a base64 PNG."""
        pop = None
        if self.population is not None:
            p = self.population
            pop = {"png": p.png_base64(), "bounds": list(p.bounds), "hour": p.hour, "peak_per_km2": p.peak_per_km2,
                   "bin_m": POPULATION_BIN_M}
        return {
            "scenario": self.scenario,
            "center": list(self.center),
            "bounds": list(self.bounds),
            "vertiports": self.vertiports,
            "corridors": np.round(self.corridors, 6).ravel().tolist(),
            "hazards": self.hazards,
            "polygons": [np.round(p, 6).tolist() for p in self.polygons],
            "population": pop,
            "task": self.task,
            "seed": self.seed,
            "day": self.day,
            "window_start_h": self.window_start_h,
            "decision_dt_s": self.decision_dt_s,
            "t_ref": self.t_ref,
            "low_energy_kwh": self.low_energy_kwh,
            "energy_full_kwh": ENERGY_FULL_KWH,
            "p_c_floor": P_C_FLOOR,
            "colours": {"hosts": list(HOST_COLOURS), "unowned": UNOWNED_COLOUR, "terminal": TERMINAL_COLOURS,
                        "hazards": HAZARD_COLOURS},
        }


# ------------------------------------------------------------------------------------------------ builders


def static_parts(scenario: Scenario) -> tuple[tuple[float, float], tuple[float, float, float, float],
                                              list[dict[str, Any]], np.ndarray]:
    """(center, bounds, vertiports, corridors) of a scenario."""
    g = scenario.graph
    vps = [{"id": v, "name": n, "lat": round(float(la), 6), "lon": round(float(lo), 6)}
           for v, n, (la, lo) in zip(scenario.vertiport_ids, scenario.vertiport_names,
                                     scenario.vertiport_latlon.tolist(), strict=True)]
    edges = np.array([(g.nodes[a]["lat"], g.nodes[a]["lon"], g.nodes[b]["lat"], g.nodes[b]["lon"])
                      for a, b in g.edges], dtype=float).reshape(-1, 4)
    lats = np.array([g.nodes[n]["lat"] for n in g.nodes], dtype=float)
    lons = np.array([g.nodes[n]["lon"] for n in g.nodes], dtype=float)
    pad_lat = max(0.01, 0.05 * float(lats.max() - lats.min()))
    pad_lon = max(0.01, 0.05 * float(lons.max() - lons.min()))
    bounds = (float(lats.min() - pad_lat), float(lons.min() - pad_lon), float(lats.max() + pad_lat),
              float(lons.max() + pad_lon))
    proj = scenario.projection
    return (proj.lat0, proj.lon0), bounds, vps, edges


def hazard_list(sim: Simulation, episode: int = 0) -> list[dict[str, Any]]:
    """The hazards of ``episode`` as they are now, with the radii the page draws."""
    hz = sim.hazards
    cfg = sim.config.hazards
    proj = sim.scenario.projection
    out = []
    for h in np.flatnonzero(hz.on[episode]).tolist():
        la, lo = proj.to_latlon(hz.xy[episode, h, 0], hz.xy[episode, h, 1])
        sigma = float(hz.sigma[episode, h])
        kind = KIND_NAMES[int(hz.kind[episode, h])]
        if int(hz.kind[episode, h]) == LOSS_OF_CONTROL:
            reach = float(cfg.radius_m)
        else:
            reach = sigma * math.sqrt(2.0 * math.log(1.0 / cfg.nofly_beta)) if 0 < cfg.nofly_beta < 1 else sigma
        out.append({"index": h, "kind": kind, "lat": round(float(la), 6), "lon": round(float(lo), 6),
                    "sigma_m": sigma, "reach_m": round(reach, 1), "radius_m": float(cfg.radius_m),
                    "vx": float(hz.velocity[episode, h, 0]), "vy": float(hz.velocity[episode, h, 1])})
    return out


def nofly_polygons(sim: Simulation) -> list[np.ndarray]:
    proj = sim.scenario.projection
    out = []
    for path in (sim.plugin_data.get("nofly") or {}).get("polygons", []):
        lat, lon = proj.to_latlon(path.vertices[:, 0], path.vertices[:, 1])
        out.append(np.stack([np.atleast_1d(lat), np.atleast_1d(lon)], axis=1))
    return out


def ground_risk_on(config: SimConfig) -> bool:
    return "ground_risk" in config.plugins


def population_hour(sim: Simulation, t: float) -> float:
    """The time of day the ground-risk plugin counts people at, at sim time ``t`` (``POPTIME`` honoured)."""
    d = sim.plugin_data.get("ground_risk") or {}
    if d.get("hour") is not None:
        return float(d["hour"])
    return (sim.config.traffic.window_start_h + float(t) / 3600.0) % 24.0


def population_layer(sim: Simulation, hour: float) -> PopulationLayer | None:
    """The ground-risk plugin's raster at time of day ``hour``, as a coarse shaded image; None when the
    plugin is off."""
    d = sim.plugin_data.get("ground_risk")
    if not isinstance(d, dict) or d.get("raster") is None:
        return None
    raster = d["raster"]
    grid = np.asarray(raster.grid(hour), dtype=np.float64)  # (ny, nx) people per bin, row 0 south
    k = max(1, int(round(POPULATION_BIN_M / raster.cell_m)))
    ny, nx = grid.shape
    ny2, nx2 = ny // k, nx // k
    if ny2 == 0 or nx2 == 0:
        ny2, nx2, k = ny, nx, 1
    coarse = grid[: ny2 * k, : nx2 * k].reshape(ny2, k, nx2, k).sum(axis=(1, 3))
    per_km2 = coarse / ((k * raster.cell_m) ** 2 / 1e6)
    peak = float(per_km2.max()) if per_km2.size else 0.0
    level = np.zeros_like(per_km2)
    floor = POPULATION_FLOOR_PER_KM2
    if peak > floor:  # log shading from the floor to the peak
        level = np.clip(np.log10(np.maximum(per_km2, floor) / floor) / math.log10(peak / floor), 0.0, 1.0)
    rgba = np.zeros((ny2, nx2, 4), dtype=np.uint8)
    # ochre, darker and more opaque with density; transparent below the floor
    rgba[..., 0] = (225 - 80 * level).astype(np.uint8)
    rgba[..., 1] = (175 - 100 * level).astype(np.uint8)
    rgba[..., 2] = (90 - 60 * level).astype(np.uint8)
    rgba[..., 3] = (np.where(per_km2 >= floor, 25 + 105 * level, 0)).astype(np.uint8)
    rgba = rgba[::-1].copy()  # row 0 north, as images are drawn
    x0, x1 = raster.x0, raster.x0 + nx2 * k * raster.cell_m
    y0, y1 = raster.y0, raster.y0 + ny2 * k * raster.cell_m
    proj = sim.scenario.projection
    lat, lon = proj.to_latlon(np.array([x0, x1, x0, x1]), np.array([y0, y0, y1, y1]))
    bounds = (float(np.min(lat)), float(np.min(lon)), float(np.max(lat)), float(np.max(lon)))
    return PopulationLayer(rgba=rgba, bounds=bounds, hour=round(float(hour), 3), peak_per_km2=round(peak, 1))


def scene_from_sim(sim: Simulation, episode: int = 0, *, t: float | None = None, with_population: bool = True,
                   seed: int | None = None, day: int | None = None) -> Scene:
    """The scene of ``episode`` of a simulation as it is now (hazards included)."""
    sc = sim.scenario
    center, bounds, vps, edges = static_parts(sc)
    t_now = float(sim.t) if t is None else float(t)
    ep = sim.episodes[episode] if episode < len(sim.episodes) else None
    pop = population_layer(sim, population_hour(sim, t_now)) if with_population and ground_risk_on(sim.config) \
        else None
    return Scene(scenario=sc.name, center=center, bounds=bounds, vertiports=vps, corridors=edges,
                 hazards=hazard_list(sim, episode), polygons=nofly_polygons(sim), population=pop,
                 task=sim.config.task, seed=seed if seed is not None else (int(ep.seed) if ep else None),
                 day=day if day is not None else (int(ep.day) if ep else None),
                 window_start_h=float(sim.config.traffic.window_start_h), decision_dt_s=float(sim.config.decision_dt_s),
                 t_ref=float(sim.t), low_energy_kwh=float(sim.config.reward.energy_low_kwh))


HAZARD_COMMANDS = ("LOC", "NOFLY", "POPTIME")
"""Stack commands that change what the scene shows."""


class SceneBuilder:
    """The scene of an episode known by its reset data (``config`` dict or SimConfig, ``seed``, ``day``).

    Re-creates the episode's simulation (placement of the hazards is part of the core's reset) without
    stepping it, and applies the stack commands that move, add or remove hazards (``LOC``, ``NOFLY``) or
    fix the population clock (``POPTIME``) as the viewer sees them happen."""

    def __init__(self, config: SimConfig | Mapping[str, Any], seed: int = 0, day: int = 0, *,
                 scenario: Scenario | str | None = None, scenarios: dict[str, Scenario] | None = None) -> None:
        cfg = config if isinstance(config, SimConfig) else SimConfig.from_dict(dict(config))
        self.config = cfg
        cache = scenarios if scenarios is not None else {}
        if isinstance(scenario, Scenario):
            sc = scenario
        else:
            name = scenario if isinstance(scenario, str) else cfg.scenario
            if name not in cache:
                cache[name] = load_scenario(name)
            sc = cache[name]
        self.sim = Simulation(cfg, sc, [EpisodeSpec(int(seed), int(day))])
        self.seed, self.day = int(seed), int(day)
        self.t_ref = 0.0
        self._pop_key: float | None = None
        self._pop: PopulationLayer | None = None

    @classmethod
    def from_reset(cls, data: Mapping[str, Any], scenarios: dict[str, Scenario] | None = None) -> SceneBuilder:
        """From the ``data`` of a ``reset`` event or an ``info`` reply (``config``, ``seed``, ``day``)."""
        if not isinstance(data.get("config"), Mapping):
            raise ValueError("reset data without a config")
        return cls(data["config"], int(data.get("seed") or 0), int(data.get("day") or 0), scenarios=scenarios)

    def apply_stack(self, command: str, t: float) -> bool:
        """Run a stack command seen at sim time ``t`` on the scene's simulation when it changes the scene;
        True when it did."""
        word = command.strip().split(maxsplit=1)[0].upper() if command.strip() else ""
        if word not in HAZARD_COMMANDS:
            return False
        dt = float(t) - self.t_ref
        if dt > 0:  # moving hazards go on until the command
            self.sim.hazards.move(dt)
            self.t_ref = float(t)
        res = self.sim.stack(command)
        if word == "POPTIME":
            self._pop_key = None
        return bool(res.ok)

    def population(self, t: float) -> PopulationLayer | None:
        """The population image for sim time ``t`` (recomputed per quarter hour of the day)."""
        if not ground_risk_on(self.config):
            return None
        hour = population_hour(self.sim, t)
        key = round(hour * 4) / 4
        if key != self._pop_key:
            self._pop = population_layer(self.sim, key)
            self._pop_key = key
        return self._pop

    def population_key(self, t: float) -> float | None:
        """Changes when :meth:`population` would give another image."""
        if not ground_risk_on(self.config):
            return None
        return round(population_hour(self.sim, t) * 4) / 4

    def scene(self, t: float = 0.0) -> Scene:
        s = scene_from_sim(self.sim, 0, t=self.t_ref, with_population=False, seed=self.seed, day=self.day)
        s.t_ref = self.t_ref  # the scene's simulation is not stepped: its hazards hold at the last command
        s.population = self.population(t)
        return s
