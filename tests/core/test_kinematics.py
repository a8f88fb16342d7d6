"""Kinematics on their own: wind drift, route following, the persistent turn actions, use_route, reroutes and
the turn-rate / acceleration limits of the vehicle types."""

from __future__ import annotations

import numpy as np
import pytest

from sim_server.core import terminal as T
from sim_server.core.actions import NO_ACTION, USE_ROUTE, Reroute
from sim_server.core.errors import ActionError
from sim_server.core.geo import KTS_TO_MPS, wrap180
from sim_server.core.metrics import flight_records
from sim_server.core.state import MODE_HEADING, MODE_ROUTE
from sim_server.core.vehicles import ACCEL_MPS2, TURN_RATE_DEG_S, VMAX_MPS, VMIN_MPS
from tests.core.simkit import OPEN_XY, make_sim, park, run_until_end, step

FULL = {"energy.initial_kwh": (250.0, 250.0), "battery.life_cycle_factor": (1.0, 1.0)}


# -- wind ----------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("wdir", "wkt", "hdg"), [(270.0, 10.0, 0.0), (0.0, 8.0, 90.0), (135.0, 5.0, 300.0)])
def test_wind_drift_of_a_straight_flight(wdir: float, wkt: float, hdg: float) -> None:
    """Heading hold in a uniform wind: ground displacement = (air velocity + wind) * t."""
    sim = make_sim("T1")
    assert sim.stack(f"WIND {wdir},{wkt}").ok
    tas = 40.0
    park(sim, hdg=hdg, tas=tas)
    st = sim.state
    # the wind blows FROM wdir: its vector points to wdir + 180
    to = np.radians(wdir + 180.0)
    wx, wy = wkt * KTS_TO_MPS * np.sin(to), wkt * KTS_TO_MPS * np.cos(to)
    assert st.wind_x[0] == pytest.approx(wx) and st.wind_y[0] == pytest.approx(wy)
    n = 12
    for _ in range(n):
        step(sim)
    t = 5.0 * n
    h = np.radians(hdg)
    assert st.hdg[0] == pytest.approx(hdg)  # heading hold does not crab
    assert st.x[0] - OPEN_XY[0] == pytest.approx((tas * np.sin(h) + wx) * t, abs=1e-6)
    assert st.y[0] - OPEN_XY[1] == pytest.approx((tas * np.cos(h) + wy) * t, abs=1e-6)


def test_episode_wind_of_t4() -> None:
    for seed in range(5):
        sim = make_sim("T4", seed=seed, hazards=False)
        w = sim.wind[0]
        speed_kn = np.hypot(*w) / KTS_TO_MPS
        assert 0.0 <= speed_kn <= 10.0
        st = sim.state
        assert st.wind_x[0] == w[0] and st.wind_y[0] == w[1]
    assert np.all(make_sim("T3").wind == 0.0)


def test_route_crabs_into_the_wind_and_arrives() -> None:
    sim = make_sim("T4", hazards=False, **FULL)
    assert sim.stack("WIND 90,10").ok  # a strong cross wind for most routes
    st = sim.state
    st.next_flight[0] = -1
    dest = int(st.destination[0])
    code, _ = run_until_end(sim)
    assert code == T.DESTINATION
    assert flight_records(sim)[-1]["terminal_vertiport"] == sim.scenario.vertiport_ids[dest]


# -- route following -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2, 4])
def test_route_following_reaches_the_destination(seed: int) -> None:
    sim = make_sim("T1", seed=seed, window_h=1.0, **FULL)
    st = sim.state
    st.next_flight[0] = -1
    f = int(st.flight[0])
    o, d = int(sim.flights.origin[f]), int(sim.flights.destination[f])
    route = sim.routes.xy[o, d, : sim.routes.n[o, d]].copy()
    v = float(sim.flights.cruise_tas_mps[f])
    code, _ = run_until_end(sim)
    assert code == T.DESTINATION
    rec = flight_records(sim, with_tracks=True)[-1]
    # flown along the planned route: about its length at cruise speed (T1 starts at cruise speed) ...
    length = float(sim.routes.length[o, d])
    assert (length - 500.0) / v - 5.0 <= rec["time_in_flight_s"] <= length / v * 1.05 + 10.0
    # ... and passing every waypoint (track points every 5 s, so within about one 5 s hop)
    lat, lon = np.array(rec["track"]).T
    tx, ty = sim.scenario.projection.to_xy(lat, lon)
    for wx, wy in route[:-1]:
        assert np.hypot(tx - wx, ty - wy).min() < 5.0 * v
    assert np.hypot(tx[-1] - route[-1, 0], ty[-1] - route[-1, 1]) < 500.0


def test_waypoint_switching_advances_route_index() -> None:
    sim = make_sim("T1", seed=0, **FULL)
    st = sim.state
    seen = [int(st.route_i[0])]
    while st.active[0]:
        step(sim)
        seen.append(int(st.route_i[0]))
    assert seen == sorted(seen)  # never goes back
    assert seen[-1] == int(st.route_n[0]) - 1  # ended on the last waypoint, the vertiport


# -- discrete actions ----------------------------------------------------------------------------------------


@pytest.mark.parametrize(("action", "delta"), [(0, -5.0), (1, -1.0), (3, 1.0), (4, 5.0)])
def test_turn_actions_persist(action: int, delta: float) -> None:
    """A turn is re-applied every decision step while the agent gives no new action."""
    sim = make_sim("T1")
    park(sim, hdg=90.0, tas=40.0)
    st = sim.state
    step(sim, action)
    assert st.mode[0] == MODE_HEADING
    assert st.hdg[0] == pytest.approx(90.0 + delta)
    for k in range(2, 7):
        step(sim, NO_ACTION if k % 2 else -1)  # no_action and "nothing received" alike
        assert st.hdg[0] == pytest.approx((90.0 + k * delta) % 360.0)
    assert st.n_actions[0] == 1  # one action chosen; re-applying it is not another


def test_turn_set_is_a_config_value() -> None:
    """``turn_deg`` (the action-set ablation, ``--turns``) sets the heading change of actions 0..4 per decision
    step; the physics still caps the turn at the vehicle's rate (6 deg/s here: 30 deg in 5 s)."""
    sim = make_sim("T1", turn_deg=[-30, -5, 0, 5, 40])  # a list, as from JSON, is kept as a tuple
    assert sim.config.turn_deg == (-30.0, -5.0, 0.0, 5.0, 40.0)
    assert type(sim.config).from_dict(sim.config.to_dict()).turn_deg == sim.config.turn_deg  # a recording's config
    park(sim, hdg=90.0, tas=40.0)
    st = sim.state
    st.turn_rate[0] = 6.0
    sim.set_turn_limits(np.array([0]))
    step(sim, 0)
    assert st.hdg[0] == pytest.approx(60.0)
    step(sim, 1)
    assert st.hdg[0] == pytest.approx(55.0)
    step(sim, 4)  # +40 asked, 30 flown in one decision step at 6 deg/s
    assert st.hdg[0] == pytest.approx(85.0)


@pytest.mark.parametrize("bad", [(1.0, 2.0), (-5, -1, 0, 1, float("nan")), (-5, -1, 0, 1, 181), ("a", 0, 0, 0, 0)])
def test_bad_turn_set_is_refused(bad) -> None:
    from sim_server.core.errors import ConfigError
    from sim_server.core.tasks import task_config

    with pytest.raises(ConfigError, match="turn_deg must be 5 finite heading changes"):
        task_config("T3", turn_deg=bad)


def test_hold_heading_stops_a_turn_and_holds() -> None:
    sim = make_sim("T1")
    park(sim, hdg=10.0, tas=40.0)
    st = sim.state
    step(sim, 4)
    step(sim, -1)
    assert st.hdg[0] == pytest.approx(20.0)
    step(sim, 2)
    for _ in range(5):
        step(sim, -1)
        assert st.hdg[0] == pytest.approx(20.0)
    assert st.n_actions[0] == 2


def test_hold_heading_leaves_the_route() -> None:
    sim = make_sim("T1", seed=0, **FULL)
    st = sim.state
    for _ in range(3):
        step(sim)
    h = float(st.hdg[0])
    i = int(st.route_i[0])
    step(sim, 2)
    assert st.mode[0] == MODE_HEADING
    for _ in range(10):
        step(sim, NO_ACTION)
        assert st.hdg[0] == pytest.approx(h)
    assert st.route_i[0] == i  # no waypoint switching off the route


def test_heading_turn_respects_the_turn_rate() -> None:
    for vt in range(4):
        sim = make_sim("T1")
        park(sim, hdg=0.0, tas=40.0)
        st = sim.state
        st.vtype[0], st.turn_rate[0] = vt, TURN_RATE_DEG_S[vt]
        sim.set_turn_limits(np.array([0]))
        assert sim.stack("HDG AC000,170").ok
        step(sim)
        assert st.hdg[0] == pytest.approx(5.0 * TURN_RATE_DEG_S[vt])  # 5 s at the type's rate, right turn
        for _ in range(10):
            step(sim)
        assert st.hdg[0] == pytest.approx(170.0)
        assert sim.stack("HDG AC000,100").ok  # the short way round: left
        step(sim)
        assert st.hdg[0] == pytest.approx(max(100.0, 170.0 - 5.0 * TURN_RATE_DEG_S[vt]))


def test_speed_changes_respect_the_acceleration_limit() -> None:
    sim = make_sim("T3", hazards=False, seed=0, **FULL)  # T3: initial speed 5-65 kn, below cruise
    st = sim.state
    vt = int(st.vtype[0])
    assert st.tas[0] < st.tas_cmd[0]
    prev = float(st.tas[0])
    for _ in range(4):
        step(sim)
        gain = float(st.tas[0]) - prev
        assert 0 < gain <= 5.0 * ACCEL_MPS2[vt] + 1e-9
        assert abs(st.accel[0]) <= ACCEL_MPS2[vt] + 1e-12
        prev = float(st.tas[0])
    assert sim.stack("SPD AC000,1000").ok
    assert st.tas_cmd[0] == pytest.approx(VMAX_MPS[vt])
    assert sim.stack("SPD AC000,0").ok
    assert st.tas_cmd[0] == pytest.approx(VMIN_MPS[vt])


# -- use_route -----------------------------------------------------------------------------------------------


def _three_leg(sim):
    """Reroute slot 0 along a straight line of waypoints north of OPEN_XY to a far vertiport."""
    x0, y0 = OPEN_XY
    pts = np.array([[x0, y0 + 5000.0], [x0, y0 + 10000.0], [x0, y0 + 15000.0]])
    vp = int(np.argmin(np.hypot(sim.vp_xy[:, 0] - x0, sim.vp_xy[:, 1] - (y0 + 15000.0))))
    return pts, vp


def test_use_route_rejoins_the_nearest_remaining_waypoint() -> None:
    sim = make_sim("T1", **FULL)
    park(sim, hdg=0.0, tas=40.0)
    pts, vp = _three_leg(sim)
    st = sim.state
    step(sim, -1, {0: Reroute(vp, pts)})
    assert st.route_n[0] == 4 and st.target[0] == vp
    step(sim, 2)  # off the route
    # move it next to waypoint 2 (index 1): that is the nearest remaining one
    st.x[0], st.y[0] = pts[1, 0] + 800.0, pts[1, 1] + 100.0
    n0 = int(st.n_actions[0])
    sim.apply_actions(np.array([USE_ROUTE]))
    assert st.mode[0] == MODE_ROUTE
    assert st.route_i[0] == 1
    assert st.n_actions[0] == n0 + 1
    # passed waypoints are not candidates: from index 2 on, waypoint 0 is never chosen even if nearest
    st.mode[0] = MODE_HEADING
    st.route_i[0] = 2
    st.x[0], st.y[0] = pts[0, 0], pts[0, 1]
    sim.apply_actions(np.array([USE_ROUTE]))
    assert st.route_i[0] == 2


def test_use_route_flies_the_route_to_its_end() -> None:
    sim = make_sim("T1", seed=1, **FULL)
    st = sim.state
    dest = int(st.destination[0])
    for _ in range(2):
        step(sim)
    step(sim, 4)
    for _ in range(8):  # a 45 deg turn away from the route
        step(sim)
    step(sim, USE_ROUTE)
    assert st.mode[0] == MODE_ROUTE
    code, _ = run_until_end(sim)
    assert code == T.DESTINATION
    assert st.target[0] == dest


def test_use_route_on_the_route_changes_nothing() -> None:
    sim = make_sim("T1", seed=0, **FULL)
    st = sim.state
    step(sim)
    before = sim.snapshot()
    sim.apply_actions(np.array([USE_ROUTE]))
    after = sim.snapshot()
    for k in before:
        if k != "last_action":
            np.testing.assert_array_equal(before[k], after[k], err_msg=k)
    assert st.n_actions[0] == 0


# -- reroute -------------------------------------------------------------------------------------------------


def test_reroute_goes_to_the_new_vertiport() -> None:
    sim = make_sim("T1", seed=0, **FULL)
    st = sim.state
    step(sim)
    o, d = int(st.origin[0]), int(st.destination[0])
    dist = np.hypot(sim.vp_xy[:, 0] - st.x[0], sim.vp_xy[:, 1] - st.y[0])
    dist[[o, d]] = np.inf
    new = int(np.argmin(dist))
    code, _ = run_until_end(sim, reroutes={0: Reroute(new, np.zeros((0, 2)))})
    assert code == T.ALTERNATE
    rec = flight_records(sim)[-1]
    assert rec["terminal"] == "alternate_vertiport"
    assert rec["terminal_vertiport"] == sim.scenario.vertiport_ids[new]
    assert rec["destination"] == sim.scenario.vertiport_ids[d]
    assert rec["actions"] == 1


def test_reroute_through_waypoints() -> None:
    sim = make_sim("T1", **FULL)
    park(sim, hdg=0.0, tas=50.0)
    pts, vp = _three_leg(sim)
    st = sim.state
    step(sim, -1, {0: Reroute(vp, pts)})
    np.testing.assert_allclose(st.route_xy[0, :3], pts)
    np.testing.assert_allclose(st.route_xy[0, 3], sim.vp_xy[vp])  # the vertiport is appended
    visited = set()
    while st.active[0]:
        step(sim)
        visited.add(int(st.route_i[0]))
    assert visited >= {1, 2, 3}
    assert sim.log.columns()["target"][-1] == vp


def test_bad_reroutes_are_refused() -> None:
    sim = make_sim("T1", fleet=2, depart_now=False, **{"traffic.first_departure_spread_s": 400.0})
    st = sim.state
    idle = int(np.flatnonzero(~st.active)[0])
    with pytest.raises(ActionError, match="not flying"):
        sim.reroute(idle, Reroute(0, np.zeros((0, 2))))
    sim = make_sim("T1")
    with pytest.raises(ActionError, match="unknown vertiport"):
        sim.reroute(0, Reroute(99, np.zeros((0, 2))))
    with pytest.raises(ActionError, match="finite"):
        sim.reroute(0, Reroute(1, np.array([[np.nan, 0.0]])))
    with pytest.raises(ActionError, match="capacity"):
        sim.reroute(0, Reroute(1, np.zeros((200, 2))))


def test_bad_actions_are_refused() -> None:
    sim = make_sim("T1")
    with pytest.raises(ActionError):
        sim.step(np.array([7]))
    with pytest.raises(ActionError):
        sim.step(np.array([-2]))
    with pytest.raises(ActionError):
        sim.step(np.array([1, 2]))
    with pytest.raises(ActionError):
        sim.step(np.array([0.5]))
    assert sim.k == 0  # refused before anything moved


def test_bearing_convention() -> None:
    """Headings are compass bearings: 0 = north, 90 = east (x east, y north)."""
    sim = make_sim("T1")
    park(sim, hdg=90.0, tas=40.0)
    step(sim)
    assert sim.state.x[0] - OPEN_XY[0] == pytest.approx(200.0)
    assert sim.state.y[0] - OPEN_XY[1] == pytest.approx(0.0, abs=1e-9)
    assert wrap180(370.0) == 10.0


def test_wind_field_follows_the_aircraft() -> None:
    """With BlueSky-style wind points the wind at an aircraft is re-interpolated as it flies (every 5 s)."""
    sim = make_sim("T1")
    proj = sim.scenario.projection
    west = [float(v) for v in proj.to_latlon(np.array(OPEN_XY[0]), np.array(OPEN_XY[1]))]
    east = [float(v) for v in proj.to_latlon(np.array(OPEN_XY[0] + 6000.0), np.array(OPEN_XY[1]))]
    assert sim.stack(f"WIND {west[0]},{west[1]},0,10").ok  # from the north: blows south
    assert sim.stack(f"WIND {east[0]},{east[1]},90,10").ok  # from the east: blows west
    park(sim, hdg=90.0, tas=60.0)
    st = sim.state
    step(sim)  # 300 m from the west point, 5.7 km from the east one
    assert st.wind_y[0] == pytest.approx(-10 * KTS_TO_MPS, rel=0.01) and abs(st.wind_x[0]) < 0.05
    seen = []
    for _ in range(19):
        step(sim)
        seen.append((float(st.wind_x[0]), float(st.wind_y[0])))
    wx, wy = np.array(seen).T
    assert np.all(np.diff(wx) < 0) and np.all(np.diff(wy) > 0)  # turning from "south" towards "west"
    assert wx[-1] == pytest.approx(-10 * KTS_TO_MPS, rel=0.05)


def test_exact_reversal_turns_at_full_rate() -> None:
    """A 180 deg reversal turns at the full rate one way or the other (float rounding picks the side)."""
    sim = make_sim("T1")
    park(sim, hdg=0.0, tas=40.0)
    st = sim.state
    assert sim.stack("HDG AC000,180").ok
    step(sim)
    assert min(abs(st.hdg[0] - 5.0 * st.turn_rate[0]), abs(st.hdg[0] - (360.0 - 5.0 * st.turn_rate[0]))) < 1e-9
