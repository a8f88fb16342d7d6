"""The core's public surface for plugins: how plugins are found and loaded, and all of the core they may use.

A plugin imports from the core only this module; the :class:`~sim_server.core.simulation.Simulation` it
works on arrives as the first argument of its hooks, and it uses only the members of it that
:data:`SIMULATION_SURFACE` names (a test holds the built-in plugins to both rules). The core in turn never
imports a plugin: it finds plugin modules by name and imports them with importlib, as BlueSky does.

A plugin is a module whose ``init_plugin()`` returns ``(config, stackfunctions)`` as in BlueSky:

- ``config``: ``plugin_name``, ``plugin_type`` ("sim"), ``update_interval`` [s sim time; 0 = every
  call], and optional hooks, each called with the simulation: ``reset(sim)`` (after the traffic is
  generated, before flights are loaded: may fill columns of ``sim.flight_tables``), ``preupdate(sim)``
  (before a physics step, at its interval), ``update(sim)`` (at the decision boundary, at its interval),
  ``spawn(sim, slots)`` (flights just departed), ``terminal(sim, slots)`` (flights just ended), and
  ``terminal_codes``: the terminal state codes (:mod:`terminal`) whose flights the terminal hook wants to
  see (default: all). The core ends the other flights inside its compiled physics step without calling
  back, so a hook that only cares about falls costs nothing when aircraft land.
- ``stackfunctions``: ``{"NAME": ("NAME usage [units]", function, "help")}``; ``function(sim, args)``
  gets the comma/space-separated arguments as strings, returns a message, raises ``StackError``.

Plugin state lives in ``sim.plugin_data[plugin_name]`` — never in module globals — so every simulation
owns its own. The built-ins are named in :data:`BUILTIN`; third-party plugins register a module under the
``aamcm.plugins`` entry-point group and are loaded by the same names. docs/design.md, "The core's public
surface", has an example plugin.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from types import ModuleType

from . import kernel, terminal
from .config import TrafficConfig
from .episodes import STREAM_BATTERY, STREAM_DRAWS, STREAM_HAZARD, STREAM_TRAFFIC, STREAM_WIND, EpisodeSpec
from .errors import ConfigError, StackError
from .geo import KTS_TO_MPS, Projection
from .hazards import KIND_NAMES, LOSS_OF_CONTROL, NOFLY
from .kernel import fmax, fmin, jit
from .traffic import demand_matrix

__all__ = [
    # what a plugin may use of the core
    "kernel", "terminal", "jit", "fmax", "fmin",  # compiled loops over the slot state; terminal codes
    "STREAM_TRAFFIC", "STREAM_HAZARD", "STREAM_WIND", "STREAM_BATTERY", "STREAM_DRAWS", "EpisodeSpec",
    "ConfigError", "StackError", "KTS_TO_MPS", "Projection", "KIND_NAMES", "LOSS_OF_CONTROL", "NOFLY",
    "TrafficConfig", "demand_matrix", "SIMULATION_SURFACE",
    # how plugins are found and loaded
    "BUILTIN", "ENTRY_POINT_GROUP", "Plugin", "available", "load_plugin", "load_plugins",
]

SIMULATION_SURFACE = frozenset({
    # read: the run's inputs
    "config", "scenario", "routes", "episodes", "n_episodes", "fleet",
    # read: the clock and who flies
    "t", "k", "active_slots", "slot_of",
    # read and write: per-slot state arrays, hazards, per-episode wind, the plugin's own data, random streams
    "state", "hazards", "wind", "plugin_data", "draw_rng",
    # the per-episode flight tables of the current reset (a reset hook fills columns of them)
    "flight_tables",
    # calls after writing state arrays, so that what the core derives from them follows
    "terminate", "wind_changed", "energy_changed", "invalidate_observation",
})
"""The members of a Simulation a plugin may use (docs/design.md, "The core's public surface")."""

BUILTIN = {
    "wind": "plugins.wind",
    "nofly": "plugins.nofly",
    "loss_of_control": "plugins.loss_of_control",
    "ground_risk": "plugins.ground_risk",
    "battery": "plugins.battery",
}
"""Name -> module of the built-in plugins (imported by name, like entry-point plugins)."""

ENTRY_POINT_GROUP = "aamcm.plugins"

Hook = Callable[..., None]


@dataclass(frozen=True)
class Plugin:
    """A loaded plugin: its config hooks and stack commands."""

    name: str
    module: ModuleType
    update_interval: float = 0.0
    reset: Hook | None = None
    preupdate: Hook | None = None
    update: Hook | None = None
    spawn: Hook | None = None
    terminal: Hook | None = None
    terminal_codes: frozenset[int] | None = None  # None: every code
    commands: dict[str, tuple[str, Callable, str]] = field(default_factory=dict)

    def due(self, t_prev: float, t_now: float) -> bool:
        """Whether a multiple of the update interval falls in (t_prev, t_now]."""
        iv = self.update_interval
        if iv <= 0:
            return True
        return math.floor(t_now / iv + 1e-9) > math.floor(t_prev / iv + 1e-9)


def available() -> dict[str, str]:
    """Plugin name -> module path, built-ins and entry points."""
    names = dict(BUILTIN)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        names.setdefault(ep.name, ep.value)
    return names


def load_plugin(name: str) -> Plugin:
    """Import plugin ``name`` and call its ``init_plugin()``."""
    mods = available()
    if name not in mods:
        raise ConfigError(f"unknown plugin {name!r}; available: {', '.join(sorted(mods))}")
    module = importlib.import_module(mods[name])
    if not hasattr(module, "init_plugin"):
        raise ConfigError(f"plugin module {mods[name]} has no init_plugin()")
    config, commands = module.init_plugin()
    known = {"plugin_name", "plugin_type", "update_interval", "reset", "preupdate", "update", "spawn", "terminal",
             "terminal_codes"}
    bad = set(config) - known
    if bad:
        raise ConfigError(f"plugin {name}: unknown config keys {sorted(bad)}")
    return Plugin(
        name=config.get("plugin_name", name).lower(),
        module=module,
        update_interval=float(config.get("update_interval", 0.0)),
        reset=config.get("reset"),
        preupdate=config.get("preupdate"),
        update=config.get("update"),
        spawn=config.get("spawn"),
        terminal=config.get("terminal"),
        terminal_codes=frozenset(int(c) for c in config["terminal_codes"]) if "terminal_codes" in config else None,
        commands={k.upper(): tuple(v) for k, v in (commands or {}).items()},
    )


def load_plugins(names: Iterable[str]) -> list[Plugin]:
    """The plugins ``names``, loaded in that order (the order their hooks run in)."""
    return [load_plugin(n) for n in names]
