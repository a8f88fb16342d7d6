"""Wind plugin: a uniform wind per episode (T4+), or a BlueSky-style field of wind points.

Uniform wind: speed and direction drawn per episode from the configured ranges (the direction the
wind blows *from*, meteorological convention). Field: ``WIND lat,lon,dir,spd`` adds a point; the wind
at an aircraft is the inverse-distance-squared mean of the points (BlueSky's windsim does the same in
2-D), refreshed every ``update_interval`` seconds.
"""

from __future__ import annotations

import numpy as np

from sim_server.core.plugin_api import KTS_TO_MPS, STREAM_WIND, StackError

UPDATE_INTERVAL = 5.0  # [s]


def wind_vector(dir_from_deg: np.ndarray | float, speed_mps: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """East and north components [m/s] of a wind blowing from ``dir_from_deg``."""
    r = np.radians(dir_from_deg)
    return -np.asarray(speed_mps) * np.sin(r), -np.asarray(speed_mps) * np.cos(r)


def _data(sim) -> dict:
    return sim.plugin_data.setdefault("wind", {"points": []})


def reset(sim) -> None:
    cfg = sim.config.wind
    _data(sim)["points"] = []
    sim.wind[:] = 0.0
    if cfg.enabled:
        for b, episode in enumerate(sim.episodes):
            rng = episode.rng(STREAM_WIND)
            spd = rng.uniform(*cfg.speed_kn) * KTS_TO_MPS
            dirn = rng.uniform(*cfg.direction_deg)
            sim.wind[b] = wind_vector(dirn, spd)
    _apply(sim, np.arange(sim.state.n))


def _apply(sim, s: np.ndarray) -> None:
    st = sim.state
    pts = _data(sim)["points"]
    if not pts:
        st.wind_x[s] = sim.wind[st.ep[s], 0]
        st.wind_y[s] = sim.wind[st.ep[s], 1]
        sim.wind_changed()
        return
    p = np.asarray(pts)  # (P, 4): x, y, wx, wy
    d2 = (st.x[s, None] - p[None, :, 0]) ** 2 + (st.y[s, None] - p[None, :, 1]) ** 2
    w = 1.0 / np.maximum(d2, 1.0)
    w /= w.sum(axis=1, keepdims=True)
    st.wind_x[s] = w @ p[:, 2]
    st.wind_y[s] = w @ p[:, 3]
    sim.wind_changed()


def update(sim) -> None:
    if _data(sim)["points"]:
        _apply(sim, sim.active_slots)


def spawn(sim, s: np.ndarray) -> None:
    _apply(sim, s)


def _wind(sim, args: list[str]) -> str:
    """WIND dir,spd | WIND lat,lon,dir,spd | WIND CLEAR."""
    if len(args) == 1 and args[0].upper() == "CLEAR":
        _data(sim)["points"] = []
        sim.wind[:] = 0.0
        _apply(sim, np.arange(sim.state.n))
        return "wind cleared"
    try:
        vals = [float(a) for a in args]
    except ValueError:
        raise StackError(f"WIND: arguments must be numbers, got {args}") from None
    if not np.all(np.isfinite(vals)):
        raise StackError(f"WIND: arguments must be finite, got {args}")
    if len(vals) == 2:
        dirn, spd = vals
        if spd < 0:
            raise StackError("WIND: speed must be >= 0 kt")
        sim.wind[:] = wind_vector(dirn, spd * KTS_TO_MPS)
        _apply(sim, np.arange(sim.state.n))
        return f"uniform wind from {dirn:.0f} deg at {spd:.1f} kt"
    if len(vals) == 4:
        lat, lon, dirn, spd = vals
        if not (-90 <= lat <= 90 and -180 <= lon <= 180) or spd < 0:
            raise StackError("WIND: lat/lon out of range or negative speed")
        x, y = sim.scenario.projection.to_xy(lat, lon)
        wx, wy = wind_vector(dirn, spd * KTS_TO_MPS)
        _data(sim)["points"].append((float(x), float(y), float(wx), float(wy)))
        _apply(sim, np.arange(sim.state.n))
        return f"wind point {len(_data(sim)['points'])} added"
    raise StackError("usage: WIND dir[deg],spd[kt] | WIND lat,lon,dir[deg],spd[kt] | WIND CLEAR")


def init_plugin():
    config = {"plugin_name": "WIND", "plugin_type": "sim", "update_interval": UPDATE_INTERVAL,
              "reset": reset, "update": update, "spawn": spawn}
    stackfunctions = {"WIND": ("WIND dir[deg],spd[kt] | WIND lat,lon,dir[deg],spd[kt] | WIND CLEAR", _wind,
                               "Set a uniform wind, add a wind-field point, or clear the wind")}
    return config, stackfunctions
