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

from sim_server.core.plugin_api import StackError, jit
from sim_server.core.plugin_api import kernel as K
from sim_server.core.plugin_api import terminal as T

from .ballistic import (
    BallisticConfig,
    BallisticTable,
    above_table,
    casualty_of,
    impact_of_slot,
    log1m,
    person_fraction,
)
from .population import PopulationRaster, cached_synthetic_nyc, load_population, people_at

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
    s = np.ascontiguousarray(s, dtype=np.int64).reshape(-1)
    p_c = np.empty(len(s))
    p_p = _casualties(sim, s, p_c)
    return p_c, np.full(len(s), p_p)


def _casualties(sim, s: np.ndarray, out: np.ndarray, write: bool = False) -> float:
    """P_c of slots ``s`` into ``out`` (and into the state with ``write``) in one compiled pass: ballistic
    impact, people in that bin at this time of day, casualty probability. Returns P_p."""
    d = _data(sim)
    t, r = d["table"], d["raster"]
    a, b = r.weights(hour_of_day(sim))
    p_p = person_fraction(sim.config.ground_risk.casualty_area_m2, r.bin_area_m2)
    _slot_casualty(sim.state.f, s, t.distance, t.t_fall, t._dxdh_top, t._dtdh_top, t.s_step, t.v_step,
                   float(t.config.h_max_m), r.grids, r.x0, r.y0, r.cell_m, a, b, p_p,
                   log1m(p_p), out, write)
    return p_p


@jit
def _slot_casualty(F, slots, distance, t_fall, dxdh_top, dtdh_top, s_step, v_step, h_max, grids, x0, y0, cell_m, a,
                   b, p_p, log1m_p, out, write):
    above_any = above_table(F, slots, h_max)
    for k in range(slots.size):
        s = slots[k]
        ix, iy = impact_of_slot(F, s, distance, t_fall, dxdh_top, dtdh_top, s_step, v_step, h_max, above_any)
        c = casualty_of(np.float64(people_at(grids, x0, y0, cell_m, ix, iy, a, b)), log1m_p)
        out[k] = c
        if write:
            F[K.P_CASUALTY, s] = c
            F[K.P_PEOPLE, s] = p_p


def _set(sim, s: np.ndarray) -> None:
    if len(s):
        s = np.ascontiguousarray(s, dtype=np.int64)
        _casualties(sim, s, np.empty(len(s)), write=True)


def reset(sim) -> None:
    _data(sim)["hour"] = None


def update(sim) -> None:
    _set(sim, sim.active_slots)


def spawn(sim, s: np.ndarray) -> None:
    _set(sim, s)


FALLS = (T.OUT_OF_ENERGY, T.LOSS_OF_CONTROL)
"""The terminal states in which the aircraft falls (its terminal P_c is where it falls)."""


def terminal(sim, s: np.ndarray) -> None:
    c = sim.state.terminal[s]
    _set(sim, s[(c == FALLS[0]) | (c == FALLS[1])])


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
              "reset": reset, "update": update, "spawn": spawn, "terminal": terminal, "terminal_codes": FALLS}
    stackfunctions = {"POPTIME": ("POPTIME hour[h] | POPTIME AUTO", _poptime,
                                  "Fix the time of day of the population raster, or follow the clock")}
    return config, stackfunctions
