"""The core's public surface (docs/design.md, "The core's public surface"), checked on the source: outside
the core (and in its stack, a user like the plugins) nobody touches a private member of a Simulation, the
plugins import the core only through ``sim_server.core.plugin_api`` and use only the Simulation members it
names. (That the core imports no plugin is the ``core-pure`` import contract, tests/test_layers.py.)"""

from __future__ import annotations

import ast
import sys
import types
from pathlib import Path

import numpy as np

from sim_server.core.plugin_api import SIMULATION_SURFACE

ROOT = Path(__file__).resolve().parents[2]
CORE = ROOT / "sim_server" / "core"
USERS = [ROOT / "plugins", ROOT / "sim_server", ROOT / "agent_client"]  # sim_server outside core/, see _users
STACK = CORE / "stack.py"  # inside the core, but a user of the Simulation's surface like the plugins
SIM_NAMES = {"sim", "simulation", "_sim"}  # what a Simulation is called in this code base (sim, self.sim, seg.sim)


def _modules(roots: list[Path]) -> list[Path]:
    return sorted(p for r in roots for p in r.rglob("*.py") if "__pycache__" not in p.parts)


def _users() -> list[Path]:
    return [p for p in _modules(USERS) if CORE not in p.parents or p == STACK]


def _simulation_members() -> tuple[set[str], set[str]]:
    """(private, public) members of class Simulation: its methods and properties and the ``self.x``
    attributes it assigns."""
    tree = ast.parse((CORE / "simulation.py").read_text())
    cls = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "Simulation")
    names = {n.name for n in cls.body if isinstance(n, ast.FunctionDef)}
    for node in ast.walk(cls):
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "self" \
                and isinstance(node.ctx, ast.Store):
            names.add(node.attr)
    private = {n for n in names if n.startswith("_") and not n.startswith("__")}
    return private, names - private


def _receiver_name(node: ast.expr) -> str | None:
    """The last name of an attribute's receiver: ``sim`` of ``sim._x``, ``sim`` of ``seg.sim._x``."""
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        return node.attr
    return None


def private_uses(source: str, private_members: set[str]) -> list[tuple[int, str]]:
    """(line, text) of each use of a private member of a Simulation in ``source``: ``<sim>._x`` for a
    receiver named like a simulation, ``<anything but self/cls>._x`` for a private name Simulation has,
    and getattr/setattr/delattr of such a name."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__"):
            recv = _receiver_name(node.value)
            if recv in SIM_NAMES or (node.attr in private_members and recv not in ("self", "cls")):
                found.append((node.lineno, f"{recv}.{node.attr}"))
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                and node.func.id in ("getattr", "setattr", "delattr") and len(node.args) >= 2:
            name = node.args[1]
            if isinstance(name, ast.Constant) and isinstance(name.value, str) and name.value.startswith("_") \
                    and _receiver_name(node.args[0]) in SIM_NAMES:
                found.append((node.lineno, f"{node.func.id}(..., {name.value!r})"))
    return sorted(found)


def test_the_scan_finds_private_access_and_leaves_self_alone() -> None:
    private, _ = _simulation_members()
    assert {"_obs", "_tables", "_clock", "_record_track"} <= private
    src = ("sim._obs = None\nself.sim._update_energy_clock()\nseg.sim._tables\nrunner._clock\n"
           "setattr(sim, '_obs', None)\nself._obs = 1\nself._clock = 2\nsim.invalidate_observation()\nx._y\n")
    assert sorted(line for line, _ in private_uses(src, private)) == [1, 2, 3, 4, 5]


def test_no_module_outside_the_core_touches_a_private_member_of_simulation() -> None:
    private, _ = _simulation_members()
    users = _users()
    assert STACK in users and any(p.parent.name == "plugins" for p in users)
    assert any("recording" in p.parts for p in users) and any("agent_client" in p.parts for p in users)
    bad = [f"{p.relative_to(ROOT)}:{line}: {text}"
           for p in users for line, text in private_uses(p.read_text(), private)]
    assert not bad, "private Simulation members used outside the core (use its public API):\n" + "\n".join(bad)


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of each import in ``path``, relative imports as written (leading dots)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            mod = "." * node.level + (node.module or "")
            out += [(node.lineno, f"{mod}.{a.name}" if node.module == "sim_server.core" else mod) for a in node.names]
    return out


def test_plugins_import_the_core_only_through_its_plugin_api() -> None:
    bad = [f"{p.relative_to(ROOT)}:{line}: {mod}" for p in _modules([ROOT / "plugins"])
           for line, mod in _imports(p)
           if mod.split(".")[0] in ("sim_server", "agent_client") and mod != "sim_server.core.plugin_api"]
    assert not bad, "plugins import from the core only sim_server.core.plugin_api:\n" + "\n".join(bad)


def test_plugins_use_only_the_simulation_surface_and_it_exists() -> None:
    _, public = _simulation_members()
    missing = SIMULATION_SURFACE - public
    assert not missing, f"SIMULATION_SURFACE names members Simulation does not have: {sorted(missing)}"
    used = []
    for p in _modules([ROOT / "plugins"]):
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "sim":
                used.append((p, node.lineno, node.attr))
    assert {a for _, _, a in used} >= {"state", "terminate", "flight_tables", "energy_changed"}
    bad = [f"{p.relative_to(ROOT)}:{line}: sim.{a}" for p, line, a in used if a not in SIMULATION_SURFACE]
    assert not bad, "plugins use Simulation members outside plugin_api.SIMULATION_SURFACE:\n" + "\n".join(bad)


def test_every_surface_member_is_documented() -> None:
    text = (ROOT / "docs" / "design.md").read_text()
    assert "## The core's public surface" in text
    section = text.split("## The core's public surface", 1)[1].split("\n## ", 1)[0]
    missing = sorted(n for n in SIMULATION_SURFACE if f"`{n}" not in section)
    assert not missing, f"docs/design.md, 'The core's public surface', does not name {missing}"


def test_the_example_plugin_of_the_design_page_runs(monkeypatch) -> None:
    from sim_server.core import plugin_api
    from sim_server.core.features import INDEX
    from sim_server.core.simulation import Simulation
    from sim_server.core.tasks import task_config

    section = (ROOT / "docs" / "design.md").read_text().split("## The core's public surface", 1)[1]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    mod = types.ModuleType("aamcm_test_gust")
    exec(compile(code, "docs/design.md", "exec"), mod.__dict__)
    monkeypatch.setitem(sys.modules, mod.__name__, mod)
    monkeypatch.setitem(plugin_api.BUILTIN, "gust", mod.__name__)
    cfg = task_config("T1", plugins=("battery", "gust"),
                      **{"traffic.fleet_size": 2, "traffic.window_h": 0.05, "traffic.first_departure_spread_s": 0.0})
    sim = Simulation(cfg)
    s = sim.active_slots
    assert len(s) and sim.observe()[s[0], INDEX["wind_east"]] == 0.0
    assert not sim.stack("GUST fast").ok
    res = sim.stack("GUST 20")
    assert res.ok and res.message == "gust of 20 kt" and sim.windy
    assert sim.observe()[s[0], INDEX["wind_east"]] == np.float32(20 * plugin_api.KTS_TO_MPS)
