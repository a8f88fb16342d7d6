"""Battery plugin: per-flight life-cycle factor (consumption multiplier) and random battery failure.

At reset it fills the flight table: ``life_cycle`` uniform in the configured range, and for a fraction
``failure_probability`` of flights a failure time uniform over the flight's endurance, at which the
remaining energy drops to zero. Draws come from the episode's own battery stream.
"""

from __future__ import annotations

import numpy as np

from sim_server.core.plugin_api import STREAM_BATTERY, StackError


def reset(sim) -> None:
    cfg = sim.config
    for table, episode in zip(sim.flight_tables, sim.episodes, strict=True):
        rng = episode.rng(STREAM_BATTERY)
        n = len(table)
        lo, hi = cfg.battery.life_cycle_factor
        table.life_cycle = rng.uniform(lo, hi, size=n)
        fails = rng.random(n) < cfg.battery.failure_probability
        endurance_s = table.energy_kwh / (cfg.energy.base_power_kw * table.life_cycle) * 3600.0
        at = rng.random(n) * endurance_s
        table.fail_after_s = np.where(fails, at, np.inf)


def _fail(sim, args: list[str]) -> str:
    """BATFAIL acid: the aircraft's battery fails now."""
    if len(args) != 1:
        raise StackError("usage: BATFAIL acid")
    try:
        s = sim.slot_of(args[0])
    except KeyError as e:
        raise StackError(str(e)) from None
    if not sim.state.active[s]:
        raise StackError(f"aircraft {args[0]} is not flying")
    sim.state.fail_t[s] = sim.t
    sim.energy_changed()
    return f"{args[0]}: battery will fail at t={sim.t:.0f} s"


def init_plugin():
    config = {"plugin_name": "BATTERY", "plugin_type": "sim", "update_interval": 0.0, "reset": reset}
    stackfunctions = {"BATFAIL": ("BATFAIL acid", _fail, "Fail the aircraft's battery (energy drops to 0)")}
    return config, stackfunctions
