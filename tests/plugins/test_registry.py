"""The plugin registry: BlueSky-shaped modules loaded by name, bad names and bad modules refused."""

from __future__ import annotations

import sys
import types

import pytest

from sim_server.core import plugin_api as plugins
from sim_server.core.errors import ConfigError
from sim_server.core.simulation import Simulation
from sim_server.core.tasks import task_config


def test_builtins_load_with_their_hooks_and_commands() -> None:
    names = {p.name for p in plugins.load_plugins(["wind", "nofly", "loss_of_control", "ground_risk", "battery"])}
    assert names == {"wind", "nofly", "loss_of_control", "ground_risk", "battery"}
    loc = plugins.load_plugin("loss_of_control")
    assert loc.reset is not None and loc.update is not None and "LOC" in loc.commands


def test_builtins_are_also_entry_points_of_the_installed_distribution() -> None:
    assert {"wind", "nofly", "loss_of_control", "ground_risk", "battery"} <= set(plugins.available())


def test_unknown_plugin_is_refused_with_the_list() -> None:
    with pytest.raises(ConfigError, match="unknown plugin 'fog'.*wind"):
        plugins.load_plugin("fog")


def test_a_third_party_module_loads_by_name_and_its_command_reaches_the_stack(monkeypatch) -> None:
    mod = types.ModuleType("aamcm_test_fog")
    calls: list[str] = []

    def reset(sim) -> None:
        sim.plugin_data["fog"] = {"density": 0.0}

    def fog(sim, args):
        sim.plugin_data["fog"]["density"] = float(args[0])
        calls.append(args[0])
        return "fog set"

    mod.init_plugin = lambda: ({"plugin_name": "FOG", "update_interval": 5.0, "reset": reset},
                               {"FOG": ("FOG density", fog, "Set the fog")})
    monkeypatch.setitem(sys.modules, "aamcm_test_fog", mod)
    monkeypatch.setitem(plugins.BUILTIN, "fog", "aamcm_test_fog")
    cfg = task_config("T1", plugins=("battery", "fog"), **{"traffic.fleet_size": 2, "traffic.window_h": 0.05})
    sim = Simulation(cfg)
    assert sim.plugin_data["fog"] == {"density": 0.0}
    res = sim.stack("FOG 0.5")
    assert res.ok and calls == ["0.5"] and sim.plugin_data["fog"]["density"] == 0.5


def test_a_module_without_init_plugin_or_with_unknown_hooks_is_refused(monkeypatch) -> None:
    bare = types.ModuleType("aamcm_test_bare")
    monkeypatch.setitem(sys.modules, "aamcm_test_bare", bare)
    monkeypatch.setitem(plugins.BUILTIN, "bare", "aamcm_test_bare")
    with pytest.raises(ConfigError, match="no init_plugin"):
        plugins.load_plugin("bare")
    odd = types.ModuleType("aamcm_test_odd")
    odd.init_plugin = lambda: ({"plugin_name": "ODD", "on_tuesday": print}, {})
    monkeypatch.setitem(sys.modules, "aamcm_test_odd", odd)
    monkeypatch.setitem(plugins.BUILTIN, "odd", "aamcm_test_odd")
    with pytest.raises(ConfigError, match="on_tuesday"):
        plugins.load_plugin("odd")


def test_a_terminal_hook_hears_of_the_codes_it_asks_for_at_the_moment_the_flight_ends(monkeypatch) -> None:
    """``terminal_codes`` narrows what a terminal hook is called for; without it a hook hears of every end,
    landings included, with the sim clock of the physics step in which the flight ended."""
    from sim_server.core import terminal as T

    heard: dict[str, list[tuple[int, float]]] = {"all": [], "falls": []}

    def module(name: str, codes):
        mod = types.ModuleType(f"aamcm_test_{name}")

        def terminal(sim, s) -> None:
            heard[name].extend((int(sim.state.terminal[x]), sim.t) for x in s)

        cfg = {"plugin_name": name, "terminal": terminal}
        if codes is not None:
            cfg["terminal_codes"] = codes
        mod.init_plugin = lambda: (cfg, {})
        monkeypatch.setitem(sys.modules, mod.__name__, mod)
        monkeypatch.setitem(plugins.BUILTIN, name, mod.__name__)

    module("all", None)
    module("falls", (T.OUT_OF_ENERGY,))
    cfg = task_config("T2", plugins=("battery", "all", "falls"), **{"traffic.fleet_size": 20, "traffic.window_h": 0.5,
                                                                    "energy.initial_kwh": (5.0, 30.0)})
    sim = Simulation(cfg)
    while not sim.done.all():
        sim.step()
    ends = [(int(c), float(t)) for c, t in zip(sim.log.columns()["terminal"], sim.log.columns()["t_end"], strict=True)]
    assert sorted(heard["all"]) == sorted(ends)
    assert sorted(heard["falls"]) == sorted(e for e in ends if e[0] == T.OUT_OF_ENERGY)
    assert any(c == T.DESTINATION for c, _ in ends) and heard["falls"]
    assert any(t % cfg.decision_dt_s for _, t in heard["all"])  # some ended between two decision steps
