"""Ground-risk plugin (T5): P_c, the probability of at least one casualty if the aircraft fell now.

Each decision step, for every flying aircraft: project the ballistic impact point from its altitude,
air velocity and the wind (``ballistic.BallisticTable``), read the people in that 100 m bin at the
window's time of day (``population.PopulationRaster``) and set P_p = A_c / A_bin and
P_c = 1 − (1 − P_p)^N. The same is done at the moment a flight ends (out of energy, loss of control),
which gives the terminal P_c and the δT_population penalty. ``POPTIME hour`` overrides the clock.

The population is chosen and read once, when the simulation is built (``population.load_population``: the
scenario folder's own file, the synthetic NYC raster, a named file, or the explicit zero raster); a
scenario that no population covers is refused there with one line. :func:`population_summary` says which
one a config and scenario get, for the results and the logs.
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

import numpy as np

from sim_server.core.errors import StackError

from .ballistic import BallisticConfig, BallisticTable, casualty_probability
from .population import PopulationRaster, cached_synthetic_nyc, load_population

UPDATE_INTERVAL = 5.0  # [s], the decision interval
PLUGIN_NAME = "ground_risk"


def _synthetic(lat0: float, lon0: float) -> PopulationRaster:
    """The synthetic NYC raster in the plane centred on (lat0, lon0) (kept for the agents that hold it)."""
    return cached_synthetic_nyc(lat0, lon0)


def population_summary(config, scenario) -> dict[str, Any] | None:
    """None when ``config`` has no ground risk; else which population ``scenario`` is flown over (the
    ``ground_risk`` block of results.json). Raises ConfigError when no population covers the scenario."""
    if PLUGIN_NAME not in config.plugins:
        return None
    return load_population(config.ground_risk.raster, scenario).as_dict()


@lru_cache(maxsize=2)
def _table(config: BallisticConfig) -> BallisticTable:
    return BallisticTable(config)


def _data(sim) -> dict:
    d = sim.plugin_data.get("ground_risk")
    if d is None:
        choice = load_population(sim.config.ground_risk.raster, sim.scenario)  # once, at construction
        d = {"raster": choice.raster, "population": choice, "table": _table(BallisticConfig()), "hour": None}
        sim.plugin_data["ground_risk"] = d
    return d


def hour_of_day(sim) -> float:
    d = _data(sim)
    if d["hour"] is not None:
        return float(d["hour"])
    return (sim.config.traffic.window_start_h + sim.t / 3600.0) % 24.0


def casualty_at(sim, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(P_c, P_p) of slots ``s`` if they fell from where they are now."""
    st = sim.state
    d = _data(sim)
    # BallisticTable.impact with the air velocity along the heading unit vector (hx, hy): same point, fewer ops
    dist, t_fall = d["table"].lookup(st.alt[s], st.tas[s])
    ix = st.x[s] + dist * st.hx[s] + st.wind_x[s] * t_fall
    iy = st.y[s] + dist * st.hy[s] + st.wind_y[s] * t_fall
    people = d["raster"].people(ix, iy, hour_of_day(sim))
    return casualty_probability(people, sim.config.ground_risk.casualty_area_m2, d["raster"].bin_area_m2)


def _set(sim, s: np.ndarray) -> None:
    if len(s):
        p_c, p_p = casualty_at(sim, s)
        sim.state.p_casualty[s] = p_c
        sim.state.p_people[s] = p_p


def reset(sim) -> None:
    _data(sim)["hour"] = None


def update(sim) -> None:
    _set(sim, sim.active_slots)


def spawn(sim, s: np.ndarray) -> None:
    _set(sim, s)


def terminal(sim, s: np.ndarray) -> None:
    from sim_server.core import terminal as T

    falls = s[np.isin(sim.state.terminal[s], (T.OUT_OF_ENERGY, T.LOSS_OF_CONTROL))]
    _set(sim, falls)


def _poptime(sim, args: list[str]) -> str:
    if len(args) != 1:
        raise StackError("usage: POPTIME hour[h] | POPTIME AUTO")
    if args[0].upper() == "AUTO":
        _data(sim)["hour"] = None
        return "population time of day follows the sim clock"
    try:
        hour = float(args[0])
    except ValueError:
        raise StackError(f"POPTIME: not a number: {args[0]!r}") from None
    if not 0 <= hour < 24:
        raise StackError("POPTIME: hour must be in [0, 24)")
    _data(sim)["hour"] = hour
    return f"population time of day fixed at {hour:.2f} h"


def init_plugin():
    config = {"plugin_name": "GROUND_RISK", "plugin_type": "sim", "update_interval": UPDATE_INTERVAL,
              "reset": reset, "update": update, "spawn": spawn, "terminal": terminal}
    stackfunctions = {"POPTIME": ("POPTIME hour[h] | POPTIME AUTO", _poptime,
                                  "Fix the time of day of the population raster, or follow the clock")}
    return config, stackfunctions
