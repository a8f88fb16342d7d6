"""BlueSky-style plugins of the core, loaded by name.

A plugin is a module whose ``init_plugin()`` returns ``(config, stackfunctions)`` as in BlueSky:

- ``config``: ``plugin_name``, ``plugin_type`` ("sim"), ``update_interval`` [s sim time; 0 = every
  call], and optional hooks, each called with the :class:`~sim_server.core.simulation.Simulation`:
  ``reset(sim)`` (after the traffic is generated, before flights are loaded: may fill flight columns),
  ``preupdate(sim)`` (before a physics step, at its interval), ``update(sim)`` (at the decision boundary,
  at its interval), ``spawn(sim, slots)`` (flights just departed), ``terminal(sim, slots)`` (flights
  just ended), and ``terminal_codes``: the terminal state codes (``sim_server.core.terminal``) whose
  flights the terminal hook wants to see (default: all). The core ends the other flights inside its
  compiled physics step without calling back, so a hook that only cares about falls costs nothing when
  aircraft land.
- ``stackfunctions``: ``{"NAME": ("NAME usage [units]", function, "help")}``; ``function(sim, args)``
  gets the comma/space-separated arguments as strings, returns a message, raises ``StackError``.

Plugin state lives in ``sim.plugin_data[plugin_name]`` — never in module globals — so every simulation
owns its own. Built-ins are registered below; third-party plugins register a module under the
``aamcm.plugins`` entry-point group and are loaded by the same names.
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from types import ModuleType

from sim_server.core.errors import ConfigError

BUILTIN = {
    "wind": "plugins.wind",
    "nofly": "plugins.nofly",
    "loss_of_control": "plugins.loss_of_control",
    "ground_risk": "plugins.ground_risk",
    "battery": "plugins.battery",
}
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
    return [load_plugin(n) for n in names]
