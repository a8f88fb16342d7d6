"""Lockstep over zenoh (server and agent hosts in separate processes) gives the same per-aircraft terminal
states, metrics and tracks as the same episode flown in-process with ``run_local``."""

from __future__ import annotations

import json

import numpy as np
import pytest

from agent_client.agents import AgentContext, available, make_agent
from agent_client.local import run_local
from sim_server.core.config import SimConfig
from sim_server.core.metrics import flight_records
from sim_server.core.scenario import load_scenario
from sim_server.core.simulation import EpisodeSpec, Simulation

from .conftest import FAST

pytestmark = pytest.mark.timeout(180)  # a hang guard: a loaded machine flies the window in 30-80 s

SEED = 3


def inprocess(config: dict, kind: str) -> list[dict]:
    cfg = SimConfig.from_dict(config)
    sc = load_scenario(cfg.scenario)
    sim = Simulation(cfg, sc, [EpisodeSpec(SEED, 0)])
    run_local(sim, make_agent(kind, AgentContext(sc, cfg.task)))
    return flight_records(sim, with_tracks=True)


def compare(zen: list[dict], loc: list[dict]) -> None:
    assert len(zen) == len(loc) > 0
    for a, b in zip(zen, loc, strict=True):
        assert a.keys() == b.keys()
        for k in a:
            if k == "track":
                assert np.allclose(a[k], b[k], rtol=0, atol=1e-6), a["flight"]
            elif isinstance(b[k], float):
                assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-9), (a["flight"], k)
            else:
                assert a[k] == b[k], (a["flight"], k)


def fly(harness, tmp_path, hosts: list[tuple[str, str, list[str]]]) -> tuple[list[dict], dict]:
    flights = tmp_path / "flights.json"
    res = tmp_path / "results.json"
    sim = harness.sim("--wait-hosts", str(len(hosts)), "--exit-at-end", "--seed", str(SEED), "--flights",
                      str(flights), "--results", str(res), *FAST)
    for i, (kind, host, flags) in enumerate(hosts):
        harness.agent(kind, host, *flags)
        if i + 1 < len(hosts):  # claims in this order (the latest claim wins)
            harness.ready(hosts=[host])
    assert sim.wait(150) == 0, sim.output()
    doc = json.loads(res.read_text())
    assert doc["counters"].get("fallback_timeout", 0) == 0 and not doc["errors"], doc
    return json.loads(flights.read_text()), doc


@pytest.mark.parametrize("kind", ["nominal", "scripted", "heuristic-plus"])
def test_lockstep_over_zenoh_equals_inprocess(harness, tmp_path, kind):
    if kind not in available():
        pytest.skip(f"agent kind {kind} not in this build")
    zen, doc = fly(harness, tmp_path, [(kind, "h1", [])])
    loc = inprocess(doc["config"], kind)  # the config the server flew, as it wrote it in results.json
    compare(zen, loc)
    if kind == "scripted":
        assert sum(f["actions"] for f in loc) > 50  # turns, returns and reroutes were exercised


def test_mixed_batched_and_per_aircraft_hosts_equal_inprocess(harness, tmp_path):
    """Host h1 flies every aircraft on frames; h2 then takes AC003 on its own per-aircraft keys."""
    zen, doc = fly(harness, tmp_path, [("scripted", "h1", []),
                                       ("scripted", "h2", ["--per-aircraft", "--aircraft", "AC003"])])
    loc = inprocess(doc["config"], "scripted")
    compare(zen, loc)
    assert any(f["aircraft"] == "AC003" and f["actions"] for f in zen)
