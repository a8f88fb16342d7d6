"""Helpers for the core's model tests: tiny simulations and constructed cases.

A constructed case starts a one-aircraft simulation whose first (and only) flight departs at t = 0,
then overwrites the state arrays of that slot: where it is, which way it points, how fast it flies,
how much energy it has. ``OPEN_XY`` is a point more than 15 km from every vertiport, so a parked or
straight-flying aircraft there meets nothing unless the test puts it there.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sim_server.core.simulation import EpisodeSpec, Simulation, StepResult
from sim_server.core.state import MODE_HEADING, MODE_ROUTE
from sim_server.core.tasks import task_config

OPEN_XY = (-30000.0, -40000.0)  # [m] far from every vertiport and (with hazards cleared) from everything


def make_sim(task: str = "T1", *, fleet: int = 1, window_h: float = 0.5, seed: int = 0, day: int = 0,
             episodes: list[EpisodeSpec] | None = None, depart_now: bool = True, hazards: bool = True,
             **overrides: Any) -> Simulation:
    """A small simulation of ``task``; ``depart_now`` makes every aircraft's first leg depart at t = 0,
    ``hazards=False`` removes the hazards the task placed."""
    o: dict[str, Any] = {"traffic.fleet_size": fleet, "traffic.window_h": window_h}
    if depart_now:
        o["traffic.first_departure_spread_s"] = 0.0
    o.update(overrides)
    sim = Simulation(task_config(task, **o), episodes=episodes or [EpisodeSpec(seed=seed, day=day)])
    if not hazards:
        sim.hazards.clear()
    return sim


def park(sim: Simulation, s: int = 0, *, x: float = OPEN_XY[0], y: float = OPEN_XY[1], hdg: float = 0.0,
         tas: float = 0.0, energy: float = 200.0, power: float | None = None, mode: int = MODE_HEADING,
         last_leg: bool = True, no_failure: bool = True, origin: int | None = None,
         destination: int | None = None) -> None:
    """Put the flying aircraft of slot ``s`` at (x, y) [m], heading ``hdg`` [deg] at ``tas`` [m/s] (held),
    with ``energy`` [kWh]; ``last_leg`` stops it from flying further legs afterwards."""
    st = sim.state
    assert st.active[s], "park() needs a flying aircraft"
    st.x[s], st.y[s] = x, y
    sim.set_heading(np.array([s]), hdg)
    sim.set_heading_cmd(np.array([s]), hdg)
    st.tas[s] = st.tas_cmd[s] = st.tas_cruise[s] = tas
    st.accel[s] = 0.0
    st.turn_cmd[s] = 0.0
    st.mode[s] = mode
    st.energy[s] = energy
    if power is not None:
        st.power[s] = power
    if no_failure:
        st.fail_t[s] = np.inf
    if last_leg:
        st.next_flight[s] = -1
    if origin is not None:
        st.origin[s] = origin
    if destination is not None:
        st.destination[s] = destination
        sim.set_target(np.array([s]), destination)
    st.leg_from_x[s], st.leg_from_y[s] = x, y
    sim.energy_changed()
    sim.invalidate_observation()
    sim._record_track()


def step(sim: Simulation, a: int | np.ndarray = -1, reroutes=None) -> StepResult:
    if np.ndim(a) == 0:
        a = np.full(sim.state.n, int(a), dtype=np.int64)
    return sim.step(a, reroutes)


def run_until_end(sim: Simulation, s: int = 0, max_steps: int = 100_000, first_action: int = -1,
                  reroutes=None) -> tuple[int, list[StepResult]]:
    """Step until the flight in slot ``s`` ends; return its terminal code and the step results."""
    out = []
    a = first_action
    for _ in range(max_steps):
        r = step(sim, a, reroutes)
        reroutes = None
        a = -1
        out.append(r)
        if r.terminal[s] >= 0:
            return int(r.terminal[s]), out
        if r.done.all():
            break
    raise AssertionError(f"flight in slot {s} did not end within {len(out)} steps")


def toward(sim: Simulation, vp: int, dist: float, side_deg: float = 180.0) -> tuple[float, float, float]:
    """A point ``dist`` m from vertiport ``vp`` on bearing ``side_deg`` from it, and the heading back to it."""
    vx, vy = sim.vp_xy[vp]
    r = np.radians(side_deg)
    return float(vx + dist * np.sin(r)), float(vy + dist * np.cos(r)), (side_deg + 180.0) % 360.0


def isolated_vertiports(sim: Simulation, clearance: float = 2000.0) -> list[int]:
    """Vertiports with no other vertiport within ``clearance`` m."""
    xy = sim.vp_xy
    d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    np.fill_diagonal(d, np.inf)
    return [int(i) for i in np.flatnonzero(d.min(axis=1) > clearance)]


__all__ = ["MODE_HEADING", "MODE_ROUTE", "OPEN_XY", "isolated_vertiports", "make_sim", "park", "run_until_end", "step",
           "toward"]
