"""Every terminal state (docs/model.md#6-terminal-states) reached by a constructed case; each flight ends in
exactly one; the per-flight metrics (paper §Metrics) carry what the evaluation needs."""

from __future__ import annotations

import numpy as np
import pytest

from sim_server.core import terminal as T
from sim_server.core.actions import Reroute
from sim_server.core.errors import ActionError
from sim_server.core.hazards import LOSS_OF_CONTROL, NOFLY
from sim_server.core.metrics import COLUMNS, flight_records
from sim_server.core.simulation import EpisodeSpec
from sim_server.core.state import MODE_HEADING, MODE_ROUTE
from sim_server.core.terminal import TERMINAL_STATES
from tests.core.simkit import OPEN_XY, make_sim, park, run_until_end, step, toward

FULL = {"energy.initial_kwh": (250.0, 250.0), "battery.life_cycle_factor": (1.0, 1.0)}
SIGMA = 269.023
JRB, JFK, LGA = 0, 3, 4


def ended_as(sim, code: int) -> dict:
    """The one flight record of this one-flight simulation, checked to end as ``code``."""
    recs = flight_records(sim)
    assert len(recs) == 1, recs
    assert recs[0]["terminal"] == TERMINAL_STATES[code]
    return recs[0]


def test_terminal_names() -> None:
    assert TERMINAL_STATES == ("destination", "alternate_vertiport", "departure_vertiport", "loss_of_control",
                               "no_fly", "out_of_energy", "window_end")
    assert T.CODE["no_fly"] == T.NO_FLY


def test_destination() -> None:
    sim = make_sim("T1", seed=2, **FULL)
    sim.state.next_flight[0] = -1
    code, _ = run_until_end(sim)
    assert code == T.DESTINATION
    rec = ended_as(sim, code)
    assert rec["terminal_vertiport"] == rec["destination"]


def test_alternate_by_reroute() -> None:
    sim = make_sim("T1", seed=2, **FULL)
    st = sim.state
    park(sim, x=st.x[0], y=st.y[0], hdg=float(st.hdg[0]), tas=50.0, mode=MODE_ROUTE, energy=250.0)
    alt = next(v for v in (LGA, JFK, JRB) if v not in (st.origin[0], st.destination[0]))
    code, _ = run_until_end(sim, reroutes={0: Reroute(alt, np.zeros((0, 2)))})
    assert code == T.ALTERNATE
    assert ended_as(sim, code)["terminal_vertiport"] == sim.scenario.vertiport_ids[alt]


def test_alternate_by_heading() -> None:
    """Flying headings, an aircraft lands at whichever vertiport it comes within d_goal of."""
    sim = make_sim("T1")
    x, y, h = toward(sim, LGA, 900.0, side_deg=45.0)
    park(sim, x=x, y=y, hdg=h, tas=40.0, origin=JRB, destination=JFK)
    code, _ = run_until_end(sim)
    assert code == T.ALTERNATE
    rec = ended_as(sim, code)
    assert rec["terminal_vertiport"] == "LGA"
    d = np.hypot(*(sim.vp_xy[LGA] - [sim.state.x[0], sim.state.y[0]]))
    assert 500.0 - 40.0 <= d < 500.0  # within d_goal, at the first physics step that got there


def test_route_flight_lands_only_at_its_target() -> None:
    """Following a route, a flight flies straight over another vertiport without landing there."""
    sim = make_sim("T1")
    x, y, _ = toward(sim, LGA, 2000.0, side_deg=180.0)
    over = np.array([[sim.vp_xy[LGA, 0], sim.vp_xy[LGA, 1] + 2000.0]])  # on past LGA, then to JFK
    park(sim, x=x, y=y, hdg=0.0, tas=40.0, origin=JRB, destination=JFK)
    closest = np.inf
    res = [step(sim, -1, {0: Reroute(JFK, over)})]
    while sim.state.active[0]:
        closest = min(closest, float(np.hypot(*(sim.vp_xy[LGA] - [sim.state.x[0], sim.state.y[0]]))))
        res.append(step(sim))
    assert closest < 100.0
    assert res[-1].terminal[0] == T.DESTINATION
    assert ended_as(sim, T.DESTINATION)["terminal_vertiport"] == "JFK"


def test_departure_by_reroute_after_leaving() -> None:
    sim = make_sim("T1", seed=2, **FULL)
    st = sim.state
    origin = int(st.origin[0])
    st.next_flight[0] = -1
    for _ in range(30):
        step(sim)
    assert st.left_origin[0] and st.active[0]
    code, _ = run_until_end(sim, reroutes={0: Reroute(origin, np.zeros((0, 2)))})
    assert code == T.DEPARTURE
    assert ended_as(sim, code)["terminal_vertiport"] == sim.scenario.vertiport_ids[origin]


def test_departure_by_heading() -> None:
    sim = make_sim("T1")
    x, y, h = toward(sim, JRB, 700.0, side_deg=200.0)
    park(sim, x=x, y=y, hdg=h, tas=40.0, origin=JRB, destination=JFK)
    code, _ = run_until_end(sim)
    assert code == T.DEPARTURE


def test_departure_vertiport_counts_only_after_leaving() -> None:
    """A flight hovering at its departure vertiport (< d_goal) does not end there before it has left it."""
    sim = make_sim("T1", seed=0)
    st = sim.state
    o = int(st.origin[0])
    park(sim, x=sim.vp_xy[o, 0] + 100.0, y=sim.vp_xy[o, 1], hdg=90.0, tas=0.0, origin=o)
    step(sim, 2)
    for _ in range(10):
        r = step(sim)
        assert r.terminal[0] == -1 and st.active[0]
    assert not st.left_origin[0]
    # reroute home at once: still not "returned home" before it left
    step(sim, -1, {0: Reroute(o, np.zeros((0, 2)))})
    assert st.active[0]
    # fly out past d_goal and back: now it counts
    sim.set_heading_cmd(np.array([0]), 90.0)
    st.mode[0] = MODE_HEADING
    st.tas[0] = st.tas_cmd[0] = st.tas_cruise[0] = 40.0
    for _ in range(4):
        step(sim)
    assert st.left_origin[0]
    step(sim, -1, {0: Reroute(o, np.zeros((0, 2)))})
    code, _ = run_until_end(sim)
    assert code == T.DEPARTURE


def test_loss_of_control() -> None:
    sim = make_sim("T3", hazards=False)
    park(sim)  # parked on the centre of a loss-of-control field: P_H = 1 > beta
    sim.hazards.add(0, LOSS_OF_CONTROL, *OPEN_XY, SIGMA)
    r = step(sim)
    assert r.terminal[0] == T.LOSS_OF_CONTROL
    rec = ended_as(sim, T.LOSS_OF_CONTROL)
    assert rec["t_end_s"] == 5.0  # checked at the decision step


def test_no_fly_gaussian_and_polygon() -> None:
    sim = make_sim("T3", hazards=False)
    park(sim)
    sim.hazards.add(0, NOFLY, OPEN_XY[0] + 400.0, OPEN_XY[1], SIGMA)  # P_H = 0.33 > 0.2
    assert step(sim).terminal[0] == T.NO_FLY
    ended_as(sim, T.NO_FLY)
    sim = make_sim("T3", hazards=False)
    park(sim)
    lat, lon = sim.scenario.projection.to_latlon(np.array(OPEN_XY[0]), np.array(OPEN_XY[1]))
    lat, lon = float(lat), float(lon)
    d = 0.01
    assert sim.stack(f"NOFLY POLY {lat - d},{lon - d},{lat - d},{lon + d},{lat + d},{lon + d},{lat + d},{lon - d}").ok
    assert step(sim).terminal[0] == T.NO_FLY


def test_hazards_are_checked_at_decision_steps() -> None:
    """A flight that crosses a no-fly zone between two decision steps is not caught (LOC/no-fly are checked at
    the 5 s decision boundary, at the aircraft's position then)."""
    sim = make_sim("T3", hazards=False)
    park(sim, hdg=90.0, tas=200.0)  # 1 km per decision step
    sim.hazards.add(0, NOFLY, OPEN_XY[0] + 500.0, OPEN_XY[1], 60.0)  # small zone, half-way
    r = step(sim)
    assert r.terminal[0] == -1 and sim.state.active[0]


def test_out_of_energy() -> None:
    sim = make_sim("T2")
    park(sim, tas=40.0, energy=1.0)  # 1 kWh at >= 366 kW: about 10 s
    code, res = run_until_end(sim)
    assert code == T.OUT_OF_ENERGY
    rec = ended_as(sim, code)
    assert rec["energy_end_kwh"] == 0.0
    assert rec["time_in_flight_s"] == np.ceil(1.0 / sim.state.power[0] * 3600.0)


def test_window_end() -> None:
    sim = make_sim("T1", window_h=0.05)  # 180 s = 36 decision steps
    park(sim, tas=40.0)
    assert sim.horizon_k == 36
    code, res = run_until_end(sim)
    assert code == T.WINDOW_END
    assert len(res) == 36 and res[-1].done.all()
    rec = ended_as(sim, code)
    assert rec["t_end_s"] == 180.0
    with pytest.raises(ActionError, match="over"):
        sim.step()


def test_each_flight_ends_in_exactly_one_state() -> None:
    """A busy, short T5 episode with a scripted policy: every departed flight is recorded once, with one
    terminal state, and nothing is airborne after the window."""
    sim = make_sim("T5", fleet=3, window_h=0.5, seed=2, depart_now=False, **{"energy.initial_kwh": (20.0, 150.0)})
    st = sim.state
    departed = int(st.active.sum())
    codes_seen = []
    while not sim.done.all():
        a = np.full(st.n, -1)
        a[sim.k % 3] = (0, 4, 2, 6, 5)[sim.k % 5] if sim.k % 11 == 0 else -1
        r = step(sim, a)
        ended = np.flatnonzero(r.terminal >= 0)
        codes_seen += r.terminal[ended].tolist()
        assert np.all(~st.active[ended] | r.spawned[ended])  # ended flights are off (or a new leg departed)
        departed += int(r.spawned.sum())
    assert not st.active.any()
    recs = flight_records(sim)
    assert len(recs) == departed == len(codes_seen)
    assert len({r["flight"] for r in recs}) == len(recs)  # one record per flight
    assert all(r["terminal"] in TERMINAL_STATES for r in recs)
    assert [T.CODE[r["terminal"]] for r in recs] == codes_seen
    assert all(r["t_end_s"] >= r["t_spawn_s"] for r in recs)
    assert len({r["terminal"] for r in recs}) >= 4  # a mix: vertiports, hazards, energy, window end


def test_flight_records_carry_the_metrics() -> None:
    sim = make_sim("T5", fleet=1, window_h=1.0, seed=0, hazards=False, **FULL)
    st = sim.state
    st.next_flight[0] = -1
    o = int(st.origin[0])
    res = [step(sim), step(sim, 4), step(sim, 6)]
    code, rest = run_until_end(sim)
    res += rest
    assert code == T.DESTINATION
    recs = flight_records(sim, with_tracks=True)
    assert len(recs) == 1
    rec = recs[0]
    for key in ("episode", "aircraft", "flight", "type", "origin", "destination", "terminal_vertiport", "terminal",
                "t_spawn_s", "t_end_s", "time_in_flight_s", "reward", "actions", "p_casualty", "energy_end_kwh",
                "track"):
        assert key in rec, key
    assert rec["terminal"] == "destination"
    assert rec["aircraft"] == "AC000" and rec["flight"] == "AC000.0"
    assert rec["actions"] == 2  # the turn and the use_route back
    assert rec["time_in_flight_s"] == rec["t_end_s"] - rec["t_spawn_s"]
    assert 0.0 <= rec["p_casualty"] <= 1.0  # the P_c it would have had falling where it landed (a pier: 0)
    assert rec["reward"] == pytest.approx(sum(r.reward[0] for r in res), rel=1e-12)
    cols = sim.log.columns()
    assert set(cols) == set(COLUMNS)
    # the track: one point per decision step flown (from the departure), then the end point
    track = np.array(rec["track"])
    assert track.shape == (int(cols["k_end"][0] - cols["k_spawn"][0]) + 1, 2)
    lat0, lon0 = sim.scenario.vertiport_latlon[o]
    assert abs(track[0, 0] - lat0) < 1e-5 and abs(track[0, 1] - lon0) < 1e-5  # starts at the origin
    d = sim.vertiport_index(rec["destination"])
    ex, ey = sim.scenario.projection.to_xy(track[-1, 0], track[-1, 1])
    assert np.hypot(ex - sim.vp_xy[d, 0], ey - sim.vp_xy[d, 1]) < 500.0  # ends within d_goal of it


def test_metrics_of_several_episodes() -> None:
    sim = make_sim("T1", fleet=2, window_h=0.2, episodes=[EpisodeSpec(0, 0), EpisodeSpec(0, 1)])
    while not sim.done.all():
        step(sim)
    recs = flight_records(sim)
    assert {r["episode"] for r in recs} == {0, 1}
    assert all(r["aircraft"] in ("AC000", "AC001") for r in recs)
