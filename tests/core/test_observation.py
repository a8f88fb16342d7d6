"""The observation (128 features on nyc, 41 + 3 per vertiport elsewhere) at constructed states."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_server.core.actions import Reroute
from sim_server.core.features import (
    DEST_SLICE,
    FEATURES,
    INDEX,
    N_THETA,
    NAMES,
    OBS_DIM,
    OWN_SLICE,
    SCALES,
    VP_SLICE,
    WPT_SLICE,
    layout_for_dim,
    normalise,
    observation_layout,
)
from sim_server.core.geo import KTS_TO_MPS, bearing_deg, wrap180
from sim_server.core.hazards import LOSS_OF_CONTROL, NOFLY
from sim_server.core.scenario import load_scenario
from sim_server.core.simulation import EpisodeSpec, Simulation
from sim_server.core.state import MODE_ROUTE
from sim_server.core.tasks import task_config
from tests.core.simkit import OPEN_XY, make_sim, park, step
from tests.scenario_example import write_example

SIGMA = 269.023
JFK = 3
RING = [INDEX[f"ring{j:02d}_p_hazard"] for j in range(N_THETA)]


def test_layout() -> None:
    assert OBS_DIM == 128 == len(FEATURES) == len(NAMES)
    assert len(set(NAMES)) == 128
    assert all(INDEX[n] == i for i, n in enumerate(NAMES))
    assert (OWN_SLICE.stop - OWN_SLICE.start, DEST_SLICE.stop - DEST_SLICE.start, VP_SLICE.stop - VP_SLICE.start) == (
        17, 24, 87)
    assert VP_SLICE.stop == 128 and WPT_SLICE == slice(9, 17)
    assert NAMES[:9] == ("heading", "altitude", "accel_h", "tas_h", "energy", "energy_rate", "p_casualty",
                         "wind_north", "wind_east")
    assert NAMES[DEST_SLICE][:3] == ("dest_bearing", "dest_dist", "dest_p_hazard")
    assert NAMES[DEST_SLICE][-1] == "own_p_hazard"
    assert NAMES[VP_SLICE][:3] == ("vp00_dist", "vp00_bearing", "vp00_p_hazard")
    assert np.all(SCALES > 0) and all(f.unit and f.description for f in FEATURES)


def test_layout_follows_the_vertiport_count() -> None:
    nyc = observation_layout()
    assert nyc.names == NAMES and nyc.dim == OBS_DIM and nyc is observation_layout(29) is layout_for_dim(128)
    for n in (1, 3, 40):
        lay = observation_layout(n)
        assert lay.dim == 41 + 3 * n and layout_for_dim(lay.dim) is lay
        assert lay.names[:41] == NAMES[:41] and lay.vp_slice == slice(41, 41 + 3 * n)
        assert lay.names[-3:] == (f"vp{n - 1:02d}_dist", f"vp{n - 1:02d}_bearing", f"vp{n - 1:02d}_p_hazard")
        assert [lay.names[c] for c in lay.vp_p_hazard] == [f"vp{i:02d}_p_hazard" for i in range(n)]
    for bad in (40, 41, 43, 0):
        with pytest.raises(ValueError):
            layout_for_dim(bad)
    x = np.ones((2, 50), np.float32)
    np.testing.assert_array_equal(normalise(x), observation_layout(3).normalise(x))


def test_three_vertiport_scenario_observation(tmp_path) -> None:
    """The docs/scenario.md example: 41 + 9 features, the vertiport block filled for its 3 vertiports."""
    sc = load_scenario(write_example(tmp_path / "my_city"))
    cfg = task_config("T3", **{"traffic.fleet_size": 4, "traffic.window_h": 0.2,
                               "traffic.first_departure_spread_s": 0.0})
    sim = Simulation(cfg, sc, [EpisodeSpec(0, 0)])
    step(sim, 2)
    lay = sim.obs_layout
    assert lay.n_vertiports == 3 and sim.obs_dim == 50
    o = sim.observe()
    assert o.shape == (sim.state.n, 50)
    s = sim.active_slots
    assert len(s)
    st = sim.state
    d = np.hypot(sc.vertiport_xy[None, :, 0] - st.x[s, None], sc.vertiport_xy[None, :, 1] - st.y[s, None])
    np.testing.assert_allclose(o[s][:, lay.vp_dist], d, rtol=1e-5, atol=0.05)
    assert sim.observe_slots(s).shape == (len(s), 50)


def _constructed(task: str = "T3", hdg: float = 30.0):
    sim = make_sim(task, hazards=False)
    park(sim, hdg=hdg, tas=45.0, energy=123.0, power=400.0, destination=JFK)
    sim.state.alt[0] = 600.0
    assert sim.stack("WIND 270,10").ok  # from the west: blows east
    return sim


def test_own_features() -> None:
    sim = _constructed()
    o = sim.observe()[0]
    assert o.dtype == np.float32 and sim.observe().shape == (sim.state.n, 128)
    assert o[INDEX["heading"]] == pytest.approx(30.0)
    assert o[INDEX["altitude"]] == 600.0
    assert o[INDEX["tas_h"]] == 45.0
    assert o[INDEX["accel_h"]] == 0.0
    assert o[INDEX["energy"]] == 123.0
    assert o[INDEX["energy_rate"]] == pytest.approx(400.0 / 3600.0)
    assert o[INDEX["wind_east"]] == pytest.approx(10 * KTS_TO_MPS, rel=1e-6)
    assert o[INDEX["wind_north"]] == pytest.approx(0.0, abs=1e-6)


def test_destination_and_vertiport_features() -> None:
    sim = _constructed()
    o = sim.observe()[0]
    x, y = OPEN_XY
    dx, dy = sim.vp_xy[:, 0] - x, sim.vp_xy[:, 1] - y
    dist = np.hypot(dx, dy)
    rel = wrap180(bearing_deg(dx, dy) - 30.0)
    assert o[INDEX["dest_dist"]] == pytest.approx(dist[JFK], rel=1e-6)
    assert o[INDEX["dest_bearing"]] == pytest.approx(rel[JFK], abs=1e-3)
    for i in range(29):
        assert o[INDEX[f"vp{i:02d}_dist"]] == pytest.approx(dist[i], rel=1e-6)
        assert o[INDEX[f"vp{i:02d}_bearing"]] == pytest.approx(rel[i], abs=1e-3)
        assert o[INDEX[f"vp{i:02d}_p_hazard"]] == 0.0
    bearings = o[VP_SLICE][1::3]
    assert np.all((bearings >= -180) & (bearings <= 180))


def test_relative_bearing_sign() -> None:
    """Relative bearing is clockwise from the heading: a vertiport dead ahead is 0, to the right +90."""
    sim = make_sim("T1")
    vx, vy = sim.vp_xy[JFK]
    park(sim, x=vx - 5000.0, y=vy, hdg=90.0, destination=JFK)  # JFK due east, heading east
    assert sim.observe()[0, INDEX["dest_bearing"]] == pytest.approx(0.0, abs=1e-4)
    park(sim, x=vx - 5000.0, y=vy, hdg=0.0, destination=JFK)  # heading north: JFK on the right
    assert sim.observe()[0, INDEX["dest_bearing"]] == pytest.approx(90.0, abs=1e-4)
    park(sim, x=vx - 5000.0, y=vy, hdg=180.0, destination=JFK)  # heading south: on the left
    assert sim.observe()[0, INDEX["dest_bearing"]] == pytest.approx(-90.0, abs=1e-4)


def test_destination_features_follow_the_current_target() -> None:
    sim = _constructed("T1")
    alt = 4  # LGA
    step(sim, -1, {0: Reroute(alt, np.zeros((0, 2)))})
    st = sim.state
    o = sim.observe()[0]
    assert st.target[0] == alt and st.destination[0] == JFK
    assert o[INDEX["dest_dist"]] == pytest.approx(np.hypot(*(sim.vp_xy[alt] - [st.x[0], st.y[0]])), rel=1e-6)
    assert o[INDEX["dest_dist"]] == o[INDEX["vp04_dist"]]


@pytest.mark.parametrize("bearing_idx", [0, 2, 5, 13, 19])
@pytest.mark.parametrize("hdg", [0.0, 77.0])
def test_ring_peaks_at_the_probe_nearest_a_hazard(bearing_idx: int, hdg: float) -> None:
    """The ring probes sit at absolute bearings 0, 18, ... deg, R_field = 500 m away (not rotated by heading)."""
    sim = _constructed(hdg=hdg)
    b = math.radians(bearing_idx * 18.0 + 4.0)  # 4 deg off the probe
    sim.hazards.add(0, NOFLY, OPEN_XY[0] + 500.0 * math.sin(b), OPEN_XY[1] + 500.0 * math.cos(b), SIGMA)
    sim.invalidate_observation()
    o = sim.observe()[0]
    ring = o[RING]
    assert int(np.argmax(ring)) == bearing_idx
    chord = 2 * 500.0 * math.sin(math.radians(2.0))  # the probe is 4 deg of arc from the centre
    assert ring[bearing_idx] == pytest.approx(math.exp(-(chord**2) / (2 * SIGMA**2)), rel=1e-5)
    assert o[INDEX["own_p_hazard"]] == pytest.approx(math.exp(-(500.0**2) / (2 * SIGMA**2)), rel=1e-5)
    opposite = (bearing_idx + 10) % 20  # about 1000 m from the centre
    assert ring[opposite] == pytest.approx(math.exp(-((1000.0 * math.cos(math.radians(2.0))) ** 2) / (2 * SIGMA**2)),
                                           rel=1e-4)


def test_ring_probe_on_a_hazard_centre_reads_one() -> None:
    sim = _constructed()
    sim.hazards.add(0, LOSS_OF_CONTROL, OPEN_XY[0] + 500.0, OPEN_XY[1], SIGMA)  # due east: probe 5 (90 deg)
    sim.invalidate_observation()
    ring = sim.observe()[0][RING]
    assert int(np.argmax(ring)) == 5 and ring[5] == pytest.approx(1.0)
    chord = 2 * 500.0 * math.sin(math.radians(9.0))  # the neighbours, 18 deg of arc away
    assert ring[4] == ring[6] == pytest.approx(math.exp(-(chord**2) / (2 * SIGMA**2)), rel=1e-5)


def test_waypoint_features() -> None:
    sim = _constructed("T1")
    x, y = OPEN_XY
    pts = np.array([[x + 1000.0, y + 2000.0], [x + 1000.0, y + 6000.0]])
    sim.reroute(0, Reroute(JFK, pts))
    sim.hazards.add(0, LOSS_OF_CONTROL, *pts[0], SIGMA)
    sim.invalidate_observation()
    st = sim.state
    assert st.mode[0] == MODE_ROUTE and st.route_n[0] == 3
    o = sim.observe()[0]
    legs = [np.hypot(*(pts[1] - pts[0])), np.hypot(*(sim.vp_xy[JFK] - pts[1]))]
    assert (o[INDEX["wpt1_dx"]], o[INDEX["wpt1_dy"]]) == (1000.0, 2000.0)
    assert (o[INDEX["wpt2_dx"]], o[INDEX["wpt2_dy"]]) == (1000.0, 6000.0)
    assert o[INDEX["wpt1_p_hazard"]] == pytest.approx(1.0)
    assert o[INDEX["wpt2_p_hazard"]] == pytest.approx(math.exp(-(4000.0**2) / (2 * SIGMA**2)), abs=1e-12)
    assert o[INDEX["wpt1_dist_dest"]] == pytest.approx(legs[0] + legs[1], rel=1e-6)
    assert o[INDEX["wpt2_dist_dest"]] == pytest.approx(legs[1], rel=1e-6)
    # on the last waypoint (the vertiport) both tokens show it: the last one is repeated
    st.route_i[0] = 2
    sim.route_changed(np.array([0]))
    sim.invalidate_observation()
    o = sim.observe()[0]
    assert o[INDEX["wpt1_dx"]] == o[INDEX["wpt2_dx"]] == pytest.approx(sim.vp_xy[JFK, 0] - x, rel=1e-6)
    assert o[INDEX["wpt1_dist_dest"]] == o[INDEX["wpt2_dist_dest"]] == 0.0


def test_hazard_at_the_destination() -> None:
    sim = _constructed()
    sim.hazards.add(0, NOFLY, *sim.vp_xy[JFK], SIGMA)
    sim.invalidate_observation()
    o = sim.observe()[0]
    assert o[INDEX["dest_p_hazard"]] == 1.0
    assert o[INDEX["vp03_p_hazard"]] == 1.0
    assert o[INDEX["vp04_p_hazard"]] == 0.0


def test_idle_rows_are_zero_and_observe_slots() -> None:
    sim = make_sim("T3", fleet=3, depart_now=False, **{"traffic.first_departure_spread_s": 500.0})
    obs = sim.observe()
    idle = ~sim.state.active
    assert idle.any()
    assert np.all(obs[idle] == 0.0)
    act = np.flatnonzero(sim.state.active)
    if len(act):
        np.testing.assert_array_equal(sim.observe_slots(act), obs[act])
    assert sim.observe_slots(np.zeros(0, dtype=int)).shape == (0, 128)


def test_normalised_variant_is_finite_over_an_episode() -> None:
    sim = make_sim("T5", fleet=3, window_h=0.25, seed=5, depart_now=False)
    rows = []
    while not sim.done.all():
        sim.step(np.where(np.arange(sim.state.n) == sim.k % 3, 4, -1) if sim.k % 9 == 0 else None)
        o = sim.observe()
        rows.append(o[sim.state.active])
    raw = np.concatenate(rows)
    assert len(raw) > 50 and np.all(np.isfinite(raw))
    z = normalise(raw)
    assert z.dtype == np.float32 and np.all(np.isfinite(z)) and np.all(np.abs(z) <= 10.0)
    np.testing.assert_allclose(z, np.clip(raw / SCALES, -10, 10), rtol=1e-6)
    # the scales keep typical values near [-1, 1]
    assert np.median(np.abs(z)) < 2.0
    assert normalise(raw[:2][None]).shape == (1, 2, 128)
