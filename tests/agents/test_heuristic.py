"""The heuristic agents on constructed cases: ``heuristic`` (the paper's Algorithm 1 as written), ``heuristic-plus``
(our improved variant) and what distinguishes them, and the hazard estimator they share."""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest

from agent_client.agents import AgentContext, make_agent
from agent_client.agents.estimator import Memory, p_to_distance, ring_fix, trilaterate
from agent_client.agents.heuristic import HeuristicAgent, HeuristicPlusAgent
from agent_client.agents.planner import sample_segments
from agent_client.local import observation_batch, run_local
from sim_server.core.features import INDEX, N_VERTIPORTS
from sim_server.core.scenario import load_scenario
from sim_server.core.simulation import EpisodeSpec, Simulation
from sim_server.core.tasks import task_config
from sim_server.core.terminal import REACHED_VERTIPORT, TERMINAL_STATES

SC = load_scenario("nyc")
SIGMA = 269.023
V = SC.vertiport_ids


def quiet_sim(energy: float = 250.0, window_h: float = 1.0, **more) -> Simulation:
    """T3 without the generated hazards, one fleet aircraft, a fixed energy and no battery failures."""
    cfg = task_config("T3", **{"hazards.loss_of_control": 0, "hazards.nofly": 0, "traffic.fleet_size": 1,
                               "traffic.window_h": window_h, "energy.initial_kwh": (energy, energy),
                               "battery.failure_probability": 0.0, "battery.life_cycle_factor": (1.0, 1.0),
                               **more})
    return Simulation(cfg, SC, [EpisodeSpec(0, 0)])


def create(sim: Simulation, xy, dest: str, hdg: float = 0.0, spd_kt: float = 100.0) -> int:
    lat, lon = SC.projection.to_latlon(float(xy[0]), float(xy[1]))
    r = sim.stack(f"CRE T1,UAM-D,{float(lat):.7f},{float(lon):.7f},{hdg},3000,{spd_kt}")
    assert r.ok, r.message
    r = sim.stack(f"DEST T1,{dest}")
    assert r.ok, r.message
    return sim.slot_of("T1")


def fly(sim: Simulation, kind: str):
    """Run ``sim`` to its end with ``kind``; return (flight columns, reroutes of T1, agent)."""
    agent = make_agent(kind, AgentContext(SC, "T3"))
    got = []
    act = agent.act

    def spy(batch):
        out = act(batch)
        got.extend(r for i, r in out.reroutes.items() if batch.ids[i] == "T1")
        return out

    agent.act = spy
    run_local(sim, agent)
    return sim.log.columns(), got, agent


def terminal_of(cols, slot: int) -> str:
    return TERMINAL_STATES[int(cols["terminal"][cols["slot"] == slot][0])]


def polyline_min_distance(pts: np.ndarray, c: np.ndarray) -> float:
    s, _, _ = sample_segments(pts[:-1], pts[1:], step=10.0)
    return float(np.hypot(s[:, 0] - c[0], s[:, 1] - c[1]).min())


# -- estimator -----------------------------------------------------------------------------------------------


def test_ring_fix_recovers_a_centre_from_the_probes() -> None:
    agent = HeuristicAgent(AgentContext(SC, "T3"))
    rel = agent.probe_rel
    centre = np.array([[612.0, -388.0], [-1100.0, 250.0], [0.0, 0.0]])
    d2 = ((rel[None, :, :] - centre[:, None, :]) ** 2).sum(axis=2)
    p = np.exp(-d2 / (2 * SIGMA**2)).astype(np.float32).astype(float)
    c, ok = ring_fix(rel, p, 1e-3, SIGMA)
    assert ok.all()
    np.testing.assert_allclose(c, centre, atol=2.0)
    # nothing sensed: no fix
    c, ok = ring_fix(rel, np.zeros((1, len(rel))), 1e-3, SIGMA)
    assert not ok.any()


def test_trilateration_and_circles() -> None:
    c = np.array([1000.0, 2000.0])
    pts = np.array([[0.0, 0.0], [1500.0, 2500.0], [300.0, 2600.0]])
    d = np.hypot(*(pts - c).T)
    got, res = trilaterate(pts, d)
    np.testing.assert_allclose(got, c, atol=1e-6)
    assert res < 1e-6
    p = math.exp(-(700.0**2) / (2 * SIGMA**2))
    assert float(p_to_distance(p, SIGMA)) == pytest.approx(700.0)
    m = Memory()
    assert m.add_sample(0.0, 0.0, 800.0)  # a circle: worst case on it
    assert m.field(np.array([800.0]), np.array([0.0]), SIGMA)[0] == pytest.approx(1.0)
    assert m.add_sample(c[0], c[1], 3.0)  # a centre
    m2 = Memory()
    for q, dd in zip(pts, d, strict=True):  # three circles -> the centre
        m2.add_sample(q[0], q[1], dd)
    assert len(m2.centres) == 1 and not m2.circles
    np.testing.assert_allclose(m2.centres[0], c, atol=1.0)


# -- Algorithm 1 ---------------------------------------------------------------------------------------------


def network_distance(xy: np.ndarray, vp: str) -> float:
    """Shortest straight leg + network route from ``xy`` to vertiport ``vp`` over every network node."""
    dist = nx.single_source_dijkstra_path_length(SC.graph, vp, weight="length")
    best = math.inf
    for i in SC.network_node_indices:
        n = SC.node_ids[i]
        best = min(best, math.hypot(*(SC.node_xy[i] - xy)) + dist[n])
    return best


def test_short_of_energy_reroutes_to_the_nearest_reachable_vertiport() -> None:
    # an aircraft near HPN (its origin, 1.3 km away) bound for JFK with energy for a few kilometres
    at = SC.node_xy[SC.node_index[SC.graph.nodes["HPN"]["attach"]]] + np.array([0.0, 300.0])
    energy = 0.1017 * 150.0  # ~150 s at 366 kW: 7.7 km at 51 m/s
    sim = quiet_sim(energy=energy)
    slot = create(sim, at, "JFK", hdg=180.0)
    agent = make_agent("heuristic-plus", AgentContext(SC, "T3"))
    out = agent.act(observation_batch(sim, np.array([slot])))
    assert set(out.reroutes) == {0}
    r = out.reroutes[0]
    assert V[r.vertiport] == "HPN"
    assert np.allclose(r.waypoints_xy[-1], SC.vertiport_xy[V.index("HPN")])
    # it is the vertiport with the shortest route, and the route fits the energy with the margin
    lengths = {v: network_distance(at, v) for v in V}
    assert min(lengths, key=lengths.get) == "HPN"
    route = np.vstack([at, r.waypoints_xy])
    flown = float(np.hypot(*np.diff(route, axis=0).T).sum())
    assert flown * 1.1 / (100 * 0.514444) < energy / 0.1017
    # flown out: the heuristic lands, nominal runs out of energy
    cols, _, _ = fly(sim, "heuristic-plus")
    assert TERMINAL_STATES.index(terminal_of(cols, slot)) in REACHED_VERTIPORT
    sim = quiet_sim(energy=energy)
    slot = create(sim, at, "JFK", hdg=180.0)
    cols, _, _ = fly(sim, "nominal")
    assert terminal_of(cols, slot) == "out_of_energy"


def test_hazard_on_the_route_gives_a_network_detour() -> None:
    # JRB -> JRA runs up the Hudson through HUD02; a loss-of-control field sits on that node
    centre = SC.node_xy[SC.node_index["HUD02"]]

    def setup():
        sim = quiet_sim()
        slot = create(sim, SC.vertiport_xy[V.index("JRB")] + 1.0, "JRA", hdg=0.0)
        assert sim.stack("LOC HUD02").ok
        return sim, slot

    sim, slot = setup()
    cols, reroutes, agent = fly(sim, "heuristic-plus")
    assert reroutes, "the heuristic did not reroute"
    final = reroutes[-1]
    assert len(final.waypoints_xy) >= 2  # through the network, not straight
    nodes = np.asarray(SC.node_xy)
    for w in final.waypoints_xy:  # every waypoint is a node of the corridor network
        assert np.hypot(*(nodes - w).T).min() < 1.0
    assert polyline_min_distance(np.asarray(final.waypoints_xy), centre) > 900.0
    assert TERMINAL_STATES.index(terminal_of(cols, slot)) in REACHED_VERTIPORT
    assert agent.stats["network"] >= 1
    sim, slot = setup()
    cols, reroutes, _ = fly(sim, "nominal")
    assert terminal_of(cols, slot) == "loss_of_control"


def test_no_safe_network_route_gives_a_straight_reroute() -> None:
    agent = HeuristicPlusAgent(AgentContext(SC, "T3"))
    pl = agent.planner
    # an aircraft over open ground; loss-of-control fields on the 6 network nodes nearest to it
    xy = np.array([-2000.0, 20000.0])
    d = np.hypot(pl.net_xy[:, 0] - xy[0], pl.net_xy[:, 1] - xy[1])
    m = Memory()
    for j in np.argsort(d)[:6]:
        m.add_centre(pl.net_xy[j])
    row = np.zeros(len(INDEX))
    vdist = np.hypot(pl.vp_xy[:, 0] - xy[0], pl.vp_xy[:, 1] - xy[1])
    row[[INDEX[f"vp{i:02d}_dist"] for i in range(N_VERTIPORTS)]] = vdist
    plan = agent.plan(m, row, xy, v=50.0, t_rem=1e5, origin=0, destination=1)
    assert plan is not None and not plan.network
    assert len(plan.waypoints) == 1 and np.allclose(plan.waypoints[0], pl.vp_xy[plan.vertiport])
    assert plan.risk <= 0.2
    # the nearest vertiport whose straight path is clear of the known fields
    for k in np.argsort(vdist):
        path = np.stack([xy, pl.vp_xy[k]])
        clear = all(polyline_min_distance(path, c) > 900.0 for c in m.centres)
        if clear:
            assert plan.vertiport == k
            break
    # and with every vertiport's straight path blocked: the least risky one
    for c in pl.vp_xy:
        m.add_centre(xy + 0.5 * (c - xy))
    plan = agent.plan(m, row, xy, v=50.0, t_rem=1e5, origin=0, destination=1)
    assert plan is not None and not plan.network and plan.risk > 0.2
    risks = [agent._to_risk(agent._segments_h(m, xy[None, :], pl.vp_xy[k][None, :], 50.0)[0])
             for k in range(N_VERTIPORTS)]
    assert plan.risk == pytest.approx(min(risks))


# -- what distinguishes heuristic (Algorithm 1 as written) from heuristic-plus -------------------------------


def vertiport_row(xy: np.ndarray) -> np.ndarray:
    row = np.zeros(len(INDEX))
    row[[INDEX[f"vp{i:02d}_dist"] for i in range(N_VERTIPORTS)]] = np.hypot(*(SC.vertiport_xy - xy).T)
    return row


def test_kinds_and_their_defaults() -> None:
    paper, plus = (make_agent(k, AgentContext(SC, "T3")) for k in ("heuristic", "heuristic-plus"))
    assert type(paper) is HeuristicAgent and type(plus) is HeuristicPlusAgent
    assert (paper.risk_measure, paper.entry_nodes, paper.energy_margin, paper.trigger_distance, paper.speed,
            paper.detour, paper.ahead) == ("sum", 1, 1.0, "dest", "tas", False, False)
    assert (plus.risk_measure, plus.entry_nodes, plus.energy_margin, plus.trigger_distance, plus.speed,
            plus.detour, plus.ahead) == ("loc", 4, 1.1, "route", "ground", True, True)
    assert isinstance(make_agent("heuristic-risk", AgentContext(SC, "T3")), HeuristicPlusAgent)  # builds on plus
    # a kind's defaults are options like any other
    lit = make_agent("heuristic-plus:risk=sum,entry_nodes=1,energy_margin=1,trigger_distance=dest,speed=tas,"
                     "detour=0,ahead=0", AgentContext(SC, "T3"))
    knobs = ("threshold", "p_floor", "risk_measure", "energy_margin", "prefer_destination", "entry_nodes",
             "trigger_distance", "speed", "detour", "ahead", "accel_guard")
    assert [getattr(lit, k) for k in knobs] == [getattr(paper, k) for k in knobs]


@pytest.mark.parametrize("seconds, paper_plans, plus_plans", [(1100.0, False, True), (880.0, True, True)])
def test_energy_trigger_paper_uses_the_straight_distance_without_margin(seconds, paper_plans, plus_plans) -> None:
    # near HPN bound for JFK at 100 kn: 47.2 km straight (918 s), 62.3 km of route still to fly (1,332 s with 10 %)
    at = SC.node_xy[SC.node_index[SC.graph.nodes["HPN"]["attach"]]] + np.array([0.0, 300.0])
    for kind, expect in (("heuristic", paper_plans), ("heuristic-plus", plus_plans)):
        sim = quiet_sim(energy=0.10166667 * seconds)
        slot = create(sim, at, "JFK", hdg=180.0)
        agent = make_agent(kind, AgentContext(SC, "T3"))
        agent.act(observation_batch(sim, np.array([slot])))
        assert (agent.stats["plans"] > 0) == expect, kind


def test_route_risk_paper_accumulates_p_h() -> None:
    """Past a known centre at 700 m: Σ P_H per decision step is 0.09 (accepted); the loss-of-control
    probability of heuristic-plus is 0.68 (refused)."""
    paper, plus = (make_agent(k, AgentContext(SC, "T3")) for k in ("heuristic", "heuristic-plus"))
    m = Memory()
    m.add_centre(np.array([0.0, 0.0]))
    a, b = np.array([[-5000.0, 700.0]]), np.array([[5000.0, 700.0]])
    step = 50.0 * 5.0
    expect = sum(math.exp(-(x * x + 700.0**2) / (2 * SIGMA**2)) for x in np.arange(-5000.0, 5000.0, 1.0)) / step
    assert paper._to_risk(paper._segments_h(m, a, b, 50.0)[0]) == pytest.approx(expect, rel=1e-3)
    assert paper._to_risk(paper._segments_h(m, a, b, 50.0)[0]) < 0.2 < plus._to_risk(plus._segments_h(m, a, b, 50.0)[0])


def test_paper_enters_the_network_at_the_nearest_node_only() -> None:
    """A known field on the node nearest the aircraft: Algorithm 1 (one entry node) finds no network route and
    reroutes straight; heuristic-plus enters the network at another of its 4 nearest nodes."""
    paper, plus = (make_agent(k, AgentContext(SC, "T3")) for k in ("heuristic", "heuristic-plus"))
    pl = paper.planner
    xy = np.array([5000.0, 3000.0])
    near = int(np.argmin(np.hypot(*(pl.net_xy - xy).T)))
    m = Memory()
    m.add_centre(pl.net_xy[near])
    a = paper.plan(m, vertiport_row(xy), xy, v=50.0, t_rem=1e5, origin=0, destination=1)
    b = plus.plan(m, vertiport_row(xy), xy, v=50.0, t_rem=1e5, origin=0, destination=1)
    assert a is not None and not a.network and len(a.waypoints) == 1
    assert b is not None and b.network and np.hypot(*(b.waypoints[0] - pl.net_xy[near])) > 1000.0


def test_paper_routes_are_plain_shortest_paths_from_the_nearest_node() -> None:
    """No risky edge hidden, no risk-weighted pass: the chosen route is the shortest path by length from the
    nearest network node to the chosen vertiport, whose accumulated P_H is within the threshold."""
    paper = make_agent("heuristic", AgentContext(SC, "T3"))
    pl = paper.planner
    m = Memory()
    m.add_centre(SC.node_xy[SC.node_index["HUD02"]])
    for name in ("JRB", "JRA", "6N5"):
        xy = SC.vertiport_xy[V.index(name)] + 1.0
        p = paper.plan(m, vertiport_row(xy), xy, v=50.0, t_rem=1e5, origin=V.index(name), destination=0)
        assert p is not None and p.network and p.risk <= 0.2
        nearest = pl.net_ids[int(np.argmin(np.hypot(*(pl.net_xy - xy).T)))]
        path = nx.dijkstra_path(SC.graph, nearest, V[p.vertiport], weight="length")
        np.testing.assert_array_equal(p.waypoints, pl.route_xy(path))


@pytest.mark.parametrize("kind", ["heuristic", "heuristic-plus"])
def test_nothing_wrong_never_acts(kind: str) -> None:
    """No hazards, energy for any route: over a whole (short) run the heuristic never acts."""
    cfg = task_config("T3", **{"hazards.loss_of_control": 0, "hazards.nofly": 0, "traffic.window_h": 0.5,
                               "energy.initial_kwh": (900.0, 1000.0), "battery.failure_probability": 0.0})
    sim = Simulation(cfg, SC, [EpisodeSpec(3, 1)])
    agent = make_agent(kind, AgentContext(SC, "T3"))
    acted = []
    act = agent.act

    def spy(batch):
        out = act(batch)
        assert (out.actions == 5).all()
        acted.extend(out.reroutes)
        return out

    agent.act = spy
    run_local(sim, agent)
    cols = sim.log.columns()
    assert len(cols["slot"]) > 50
    assert not acted and agent.stats["plans"] == 0
    assert cols["actions"].sum() == 0


def test_heuristic_beats_nominal_on_t3() -> None:
    """One short T3 window with the evaluation's hazard placement: far more flights reach a vertiport."""
    reached = {}
    for kind in ("nominal", "heuristic", "heuristic-plus", "heuristic-risk"):
        cfg = task_config("T3", **{"hazards.placement": "busiest", "traffic.window_h": 0.75, "record_tracks": False})
        sim = Simulation(cfg, SC, [EpisodeSpec(0, 0), EpisodeSpec(0, 1)])
        run_local(sim, make_agent(kind, AgentContext(SC, "T3")))
        term = sim.log.columns()["terminal"].astype(int)
        reached[kind] = np.isin(term, REACHED_VERTIPORT).mean()
    assert reached["heuristic"] > reached["nominal"] + 0.2, reached
    assert reached["heuristic-plus"] > reached["heuristic"], reached
    assert reached["heuristic-risk"] > reached["nominal"] + 0.2, reached


def test_memory_is_cleared_on_spawn_and_options_are_checked() -> None:
    agent = HeuristicAgent(AgentContext(SC, "T3"))
    agent._mem("AC001", "AC001.0").add_centre(np.array([0.0, 0.0]))
    agent.on_spawn(["AC001"])
    assert "AC001" not in agent.memory
    a = make_agent("heuristic-plus:risk=sum,p_floor=1e-4", AgentContext(SC, "T3"))
    assert a.risk_measure == "sum" and a.p_floor == 1e-4
    with pytest.raises(ValueError):
        make_agent("heuristic:bogus=1", AgentContext(SC, "T3"))
    with pytest.raises(ValueError):
        make_agent("heuristic:risk=max", AgentContext(SC, "T3"))
    with pytest.raises(ValueError):
        make_agent("heuristic-plus:speed=fast", AgentContext(SC, "T3"))
