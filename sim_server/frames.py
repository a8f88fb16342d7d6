"""Turning the core's arrays into wire messages: the batched :class:`~protocol.Frame` of one step, the
per-aircraft :class:`~protocol.OwnshipState` rows and the :class:`~protocol.Outcome` of a step, and actions
from the wire back into core arrays.

The builder caches what rarely changes (flight ids, the geodetic copy of every route) so that one frame of
100 aircraft costs about 0.2 ms to build; only positions are projected every step.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from protocol import Frame, Outcome, OwnshipState
from protocol import Reroute as WireReroute
from sim_server.core.actions import Reroute
from sim_server.core.kernel import jit
from sim_server.core.scenario import Scenario
from sim_server.core.simulation import Simulation, StepResult
from sim_server.core.state import MODE_HEADING
from sim_server.core.terminal import TERMINAL_STATES
from sim_server.core.vehicles import TYPE_NAMES

_TYPE_NAMES = np.array(TYPE_NAMES, dtype=object)
_MODE_NAMES = np.array(["route", "heading", "reroute"], dtype=object)

SNAP_M = 1e-3
"""A reroute waypoint within this distance of a corridor node (or vertiport) is taken as that node [m]."""


class FrameBuilder:
    """Builds the frame of the current step of one :class:`Simulation` (rebuild it after a reset)."""

    def __init__(self, sim: Simulation, *, routes: bool = True) -> None:
        self.sim = sim
        self.routes = routes
        self.vids = sim.scenario.vertiport_ids
        self._vid_names = np.array(self.vids, dtype=object)
        self.proj = sim.scenario.projection
        self._flight_names: dict[int, str] = {}
        self._n = -1
        self._grow()

    def _grow(self) -> None:
        st = self.sim.state
        n, w = st.n, st.route_capacity
        rxy = np.full((n, w, 2), np.nan)
        rll = np.zeros((n, w, 2))
        rn = np.full(n, -1, dtype=np.int64)
        name_row = np.full(n, -2, dtype=np.int64)
        names = [""] * n
        if self._n > 0:
            rxy[: self._n], rll[: self._n], rn[: self._n] = self._rxy, self._rll, self._rn
            name_row[: self._n] = self._name_row
            names[: self._n] = self._names
        self._rxy, self._rll, self._rn, self._n = rxy, rll, rn, n
        self._name_row, self._names = name_row, names

    def flight_name(self, slot: int) -> str:
        """The flight id of ``slot`` now (cached per flight row; an aircraft created by the stack has no
        flight row, -1, and is cached per slot instead)."""
        row = int(self.sim.state.flight[slot])
        key = row if row >= 0 else -2 - int(slot)
        name = self._flight_names.get(key)
        if name is None:
            name = self._flight_names[key] = self.sim.flight_id(slot)
        return name

    def flight_names(self, slots: np.ndarray) -> list[str]:
        """Flight ids of ``slots`` now (what a frame built now would hold)."""
        if self.sim.state.n != self._n:  # the stack created aircraft since the last frame
            self._grow()
        return self._flight_names_of(np.asarray(slots, dtype=np.int64))

    def _flight_names_of(self, s: np.ndarray) -> list[str]:
        rows = self.sim.state.flight[s]
        new = rows != self._name_row[s]
        if new.any():
            for slot in s[new].tolist():
                self._names[slot] = self.flight_name(slot)
            self._name_row[s[new]] = rows[new]
        names = self._names
        return [names[i] for i in s.tolist()]

    def _positions(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """lat, lon of slots ``s``; also refreshes the geodetic copy of the routes that changed since the
        last frame (their waypoints only: one projection call for both)."""
        st = self.sim.state
        n = len(s)
        npts = 0
        if self.routes:
            c = np.empty(len(s), dtype=np.int64)
            c = c[:_routes_changed(st.route_xy, st.route_n, self._rxy, self._rn, s, c)]
            px, py = _waypoints_of(st.route_xy, st.route_n, c)
            npts = len(px)
            x = np.concatenate([st.x[s], px])
            y = np.concatenate([st.y[s], py])
        else:
            x, y = st.x[s], st.y[s]
        lat, lon = self.proj.to_latlon(x, y)
        lat, lon = np.asarray(lat, dtype=np.float64).reshape(-1), np.asarray(lon, dtype=np.float64).reshape(-1)
        if npts:
            _store_routes(st.route_xy, st.route_n, c, lat[n:], lon[n:], self._rxy, self._rn, self._rll)
        return lat[:n], lon[:n]

    def build(self, owners: list[str] | None = None) -> tuple[Frame, np.ndarray]:
        """The frame of the current step (flying aircraft in slot order) and the slots of its rows."""
        sim = self.sim
        st = sim.state
        if st.n != self._n:
            self._grow()
        s = sim.active_slots
        obs = sim.observe()[s]
        lat, lon = self._positions(s)
        h = np.radians(st.hdg[s])
        tas = st.tas[s]
        gs = np.hypot(tas * np.sin(h) + st.wind_x[s], tas * np.cos(h) + st.wind_y[s])
        vids = self._vid_names
        tgt = st.target[s]
        dst = st.destination[s]
        # 0 route, 1 heading, 2 reroute (flying to another vertiport than planned)
        modes = _MODE_NAMES[np.where(st.mode[s] == MODE_HEADING, 1, np.where(tgt != dst, 2, 0))].tolist()
        route_len = route_latlon = None
        if self.routes:
            ri, rn = st.route_i[s], st.route_n[s]
            route_len = (rn - ri).astype(np.int32)
            route_latlon = _remaining(self._rll, ri, rn, s, int(route_len.sum()))
        acids = sim.acids
        frame = Frame(
            step=sim.k,
            t=sim.t,
            acids=list(map(acids.__getitem__, s.tolist())),
            flights=self._flight_names_of(s),
            obs=obs,
            lat=lat,
            lon=lon,
            alt_m=st.alt[s],
            heading_deg=st.hdg[s],
            tas_mps=tas,
            gs_mps=gs,
            energy_kwh=st.energy[s],
            energy_rate_kw=st.power[s],
            p_casualty=st.p_casualty[s],
            types=_TYPE_NAMES[st.vtype[s]].tolist(),
            origins=vids[st.origin[s]].tolist(),
            destinations=vids[dst].tolist(),
            targets=vids[tgt].tolist(),
            modes=modes,
            route_len=route_len,
            route_latlon=route_latlon,
            owners=owners,
        )
        return frame, s


@jit
def _routes_changed(route_xy, route_n, seen_xy, seen_n, slots, out):
    """The slots whose route (its waypoints up to route_n) differs from the copy last projected; how many."""
    m = 0
    for s in slots:
        n = route_n[s]
        diff = n != seen_n[s]
        w = 0
        while not diff and w < n:
            diff = route_xy[s, w, 0] != seen_xy[s, w, 0] or route_xy[s, w, 1] != seen_xy[s, w, 1]
            w += 1
        if diff:
            out[m] = s
            m += 1
    return m


@jit
def _waypoints_of(route_xy, route_n, slots):
    """The waypoints of the routes of ``slots``, one after the other: x, y."""
    total = 0
    for s in slots:
        total += route_n[s]
    x = np.empty(total)
    y = np.empty(total)
    k = 0
    for s in slots:
        for w in range(route_n[s]):
            x[k] = route_xy[s, w, 0]
            y[k] = route_xy[s, w, 1]
            k += 1
    return x, y


@jit
def _store_routes(route_xy, route_n, slots, lat, lon, seen_xy, seen_n, latlon):
    """Keep the projected waypoints (and the plane copy they came from) of the routes of ``slots``."""
    k = 0
    for s in slots:
        n = route_n[s]
        for w in range(n):
            seen_xy[s, w, 0] = route_xy[s, w, 0]
            seen_xy[s, w, 1] = route_xy[s, w, 1]
            latlon[s, w, 0] = lat[k]
            latlon[s, w, 1] = lon[k]
            k += 1
        seen_n[s] = n


@jit
def _remaining(latlon, route_i, route_n, slots, total):
    """The remaining waypoints (route_i .. route_n - 1) of ``slots``, one after the other, (total, 2)."""
    out = np.empty((total, 2))
    k = 0
    for j in range(slots.size):
        s = slots[j]
        for w in range(route_i[j], route_n[j]):
            out[k, 0] = latlon[s, w, 0]
            out[k, 1] = latlon[s, w, 1]
            k += 1
    return out


class BeforeStep(NamedTuple):
    """What the :class:`~protocol.Outcome` of the coming step needs from before it (see :func:`before_step`)."""

    slots: np.ndarray
    names: list[str]
    obs: np.ndarray


def before_step(sim: Simulation, builder: FrameBuilder) -> BeforeStep:
    """Take, just before ``sim.step()``, the flying slots, their flight ids and the observation array (no
    copy: the core builds a new one after the step)."""
    s = sim.active_slots
    return BeforeStep(s, builder.flight_names(s), sim.observe())


def step_outcome(sim: Simulation, res: StepResult, before: BeforeStep, episode: int = 0) -> Outcome:
    """The :class:`~protocol.Outcome` of the step just taken (``res``): one row per aircraft that flew in it,
    in slot order, with the flight id it had during the step; for a flight that ended, its final
    observation (``Simulation.observe_slots``), or, when the slot already flies its next flight (a
    turnaround shorter than a decision interval), its observation before the step, as the in-process
    ``LocalBackend`` does. ``episode``: the server's episode number."""
    acted = np.flatnonzero(res.acted)
    al = acted.tolist()
    name_of = dict(zip(before.slots.tolist(), before.names, strict=True))
    acids = sim.acids
    term = res.terminal[acted]
    ended = np.flatnonzero(term >= 0)
    es = acted[ended]
    final = sim.observe_slots(es)
    if len(es):
        again = res.spawned[es]
        if again.any():
            final[again] = before.obs[es[again]]
    names = TERMINAL_STATES
    return Outcome(step=sim.k - 1, t=sim.t, episode=int(episode), acids=[acids[s] for s in al],
                   flights=[name_of.get(s) or sim.flight_id(s) for s in al], reward=res.reward[acted],
                   terms=res.terms[acted], terminals=[names[c] if c >= 0 else "" for c in term.tolist()],
                   final_obs=final, done=bool(sim.done.all()))


def frame_states(frame: Frame, rows: list[int] | None = None) -> list[OwnshipState]:
    """Rows of ``frame`` as :class:`OwnshipState` (like ``Frame.state`` for each row, in one pass; routes stay
    (k, 2) array views, which the codec writes as lists of [lat, lon])."""
    rows = range(len(frame.acids)) if rows is None else rows
    if frame.route_len is not None:
        ends = np.cumsum(frame.route_len)
        starts = (ends - frame.route_len).tolist()
        ends = ends.tolist()
    f = frame
    cols = [f.lat.tolist(), f.lon.tolist(), f.alt_m.tolist(), f.heading_deg.tolist(), f.tas_mps.tolist(),
            f.gs_mps.tolist(), f.energy_kwh.tolist(), f.energy_rate_kw.tolist(), f.p_casualty.tolist()]
    lat, lon, alt, hdg, tas, gs, e, er, pc = cols
    owners = f.owners
    out = []
    for i in rows:
        out.append(OwnshipState(
            acid=f.acids[i], flight=f.flights[i], step=f.step, t=f.t, obs=f.obs[i], lat=lat[i], lon=lon[i],
            alt_m=alt[i], heading_deg=hdg[i], tas_mps=tas[i], gs_mps=gs[i], energy_kwh=e[i], energy_rate_kw=er[i],
            p_casualty=pc[i], type=f.types[i], origin=f.origins[i], destination=f.destinations[i],
            target=f.targets[i], mode=f.modes[i],
            route=f.route_latlon[starts[i]:ends[i]] if f.route_len is not None else [],
            owner=(owners[i] or None) if owners is not None else None))
    return out


def wire_reroute(scenario: Scenario, r: Reroute) -> WireReroute:
    """A core reroute (vertiport index, local xy) as its wire form (vertiport id, lat/lon)."""
    pts = np.asarray(r.waypoints_xy, dtype=float).reshape(-1, 2)
    if len(pts):
        lat, lon = scenario.projection.to_latlon(pts[:, 0], pts[:, 1])
        wps = [(float(a), float(b)) for a, b in zip(np.atleast_1d(lat), np.atleast_1d(lon), strict=True)]
    else:
        wps = []
    return WireReroute(vertiport=scenario.vertiport_ids[int(r.vertiport)], waypoints=wps)


def core_reroute(scenario: Scenario, r: WireReroute) -> Reroute:
    """A wire reroute as the core's (the vertiport id must exist: checked by validation first)."""
    vp = scenario.vertiport_index[r.vertiport]
    if r.waypoints:
        a = np.asarray(r.waypoints, dtype=float)
        x, y = scenario.projection.to_xy(a[:, 0], a[:, 1])
        xy = np.stack([np.atleast_1d(x), np.atleast_1d(y)], axis=1)
        # a waypoint on a corridor node or a vertiport comes back as that point exactly: the WGS84 round
        # trip moves it by ~1e-9 m, which is enough to flip an exactly-balanced comparison downstream
        d = np.hypot(xy[:, None, 0] - scenario.node_xy[None, :, 0], xy[:, None, 1] - scenario.node_xy[None, :, 1])
        j = d.argmin(axis=1)
        snap = d[np.arange(len(xy)), j] < SNAP_M
        xy[snap] = scenario.node_xy[j[snap]]
    else:
        xy = np.zeros((0, 2))
    return Reroute(vertiport=vp, waypoints_xy=xy)
