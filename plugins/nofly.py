"""No-fly-zone plugin: Gaussian zones (violation when P_H > nofly_beta, ≈483 m) and polygon zones.

Polygons (``NOFLY POLY lat,lon,lat,lon,...``) are violated by entering them; they are checked at each
decision step with matplotlib's point-in-polygon test.
"""

from __future__ import annotations

import numpy as np

from sim_server.core.plugin_api import NOFLY, StackError
from sim_server.core.plugin_api import kernel as K
from sim_server.core.plugin_api import terminal as T

from . import hazard_placement


def _polys(sim) -> list:
    return sim.plugin_data.setdefault("nofly", {"polygons": []})["polygons"]


def reset(sim) -> None:
    _polys(sim).clear()
    hazard_placement.place(sim, NOFLY, sim.config.hazards.nofly)


_NO_DRAWS = np.zeros(0)


def update(sim) -> None:
    st = sim.state
    hz = sim.hazards
    buf = np.empty(st.n, dtype=np.int64)
    n = K.hazard_check(st.f, st.i, st.c, st.b, hz.xy, hz.sigma, hz.on, hz.kind, NOFLY,
                       float(sim.config.hazards.radius_m), _NO_DRAWS, float(sim.config.hazards.nofly_beta), buf)
    hit = buf[:n]
    polys = _polys(sim)
    if polys:
        a = sim.active_slots
        pts = np.stack([st.x[a], st.y[a]], axis=1)
        for path in polys:
            inside = a[path.contains_points(pts)]
            st.hazard_code[inside] = 2
            hit = np.union1d(hit, inside)
    if len(hit):
        sim.terminate(hit, T.NO_FLY)


def _cmd(sim, args: list[str]) -> str:
    if args and args[0].upper() == "POLY":
        from matplotlib.path import Path

        try:
            vals = [float(a) for a in args[1:]]
        except ValueError:
            raise StackError("NOFLY POLY: coordinates must be numbers") from None
        if len(vals) < 6 or len(vals) % 2:
            raise StackError("NOFLY POLY needs at least 3 lat,lon pairs")
        lat, lon = np.array(vals[0::2]), np.array(vals[1::2])
        if not (np.all(np.abs(lat) <= 90) and np.all(np.abs(lon) <= 180)):  # also refuses NaN
            raise StackError("NOFLY POLY: lat/lon out of range")
        x, y = sim.scenario.projection.to_xy(lat, lon)
        _polys(sim).append(Path(np.stack([x, y], axis=1)))
        return f"no-fly polygon {len(_polys(sim))} added"
    if args and args[0].upper() == "CLEARPOLY":
        _polys(sim).clear()
        return "no-fly polygons cleared"
    return hazard_placement.command(sim, NOFLY, args)


def init_plugin():
    config = {"plugin_name": "NOFLY", "plugin_type": "sim", "update_interval": 0.0, "reset": reset,
              "update": update}
    stackfunctions = {"NOFLY": ("NOFLY lat,lon[,sigma[m]] | NOFLY node | NOFLY POLY lat,lon,... | NOFLY DEL [i] | "
                                "NOFLY MOVE i,lat,lon | NOFLY VEL i,vx,vy | NOFLY LIST | NOFLY CLEARPOLY", _cmd,
                                "Add, remove, move or list no-fly zones")}
    return config, stackfunctions
