"""The simulation core: a batch of independent episodes stepped together in one set of arrays.

Config + seeds in, arrays out; no zenoh, no torch, no file I/O while stepping (the scenario and the
plugins' data are loaded once at construction). One :meth:`Simulation.step` is one decision interval
(``decision_dt_s``, 5 s): the actions are applied, ``substeps`` physics steps run (kinematics with wind,
route following, energy, arrivals), then at the decision boundary the plugins check hazards, rewards are
computed, finished flights are recorded, due flights depart and observations are built.

Episodes never interact: each has its own traffic day, hazards, wind and random streams, so a batch
gives exactly the per-episode results of the same episodes run one at a time.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from . import terminal as T
from .actions import N_ACTIONS, NO_ACTION, TURN_DEG, UNSET, USE_ROUTE, Reroute
from .config import SimConfig
from .errors import ActionError, ConfigError
from .features import N_THETA, N_WPT, observation_layout
from .geo import bearing_deg
from .hazards import HazardSet, straight_path_hazard
from .metrics import FlightLog
from .reward_terms import REWARD_TERMS
from .routes import path_geometry, route_table
from .scenario import Scenario
from .state import MODE_HEADING, MODE_ROUTE, SlotState
from .traffic import FlightTable, aircraft_id, generate_flights
from .vehicles import ACCEL_MPS2, TURN_RATE_DEG_S, VMAX_MPS, VMIN_MPS

log = logging.getLogger(__name__)

# Independent random streams of an episode, so that switching one model on never shifts another's draws.
STREAM_TRAFFIC, STREAM_HAZARD, STREAM_WIND, STREAM_BATTERY, STREAM_DRAWS = range(5)



@dataclass(frozen=True)
class EpisodeSpec:
    """What makes one episode: the run's seed and the traffic day."""

    seed: int = 0
    day: int = 0

    def rng(self, stream: int) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence([int(self.seed), int(self.day), stream]))


@dataclass
class StepResult:
    """What one decision step produced, per slot. Slots that did not fly this step have zeros / -1."""

    reward: np.ndarray  # (S,)
    terms: np.ndarray  # (S, len(REWARD_TERMS))
    acted: np.ndarray  # (S,) bool: flew during this step (and so got a reward)
    terminal: np.ndarray  # (S,) int8 terminal code reached this step, -1 = none
    spawned: np.ndarray  # (S,) bool: a flight departed at the end of this step
    done: np.ndarray  # (B,) bool: episode window over


class Simulation:
    """A batch of ``len(episodes)`` episodes of one config and scenario."""

    def __init__(
        self,
        config: SimConfig,
        scenario: Scenario | None = None,
        episodes: Sequence[EpisodeSpec] | None = None,
    ) -> None:
        from plugins import load_plugins  # plugins import the core, so import them late

        if scenario is None:
            from .scenario import load_scenario

            scenario = load_scenario(config.scenario)
        self.config = config
        self.scenario = scenario
        self.routes = route_table(scenario)
        if self.routes.xy.shape[2] + 4 > config.max_route_len:
            raise ConfigError(f"max_route_len {config.max_route_len} is shorter than the longest route")
        self.plugins = load_plugins(config.plugins)
        self.plugin_data: dict[str, object] = {}
        self.vp_xy = scenario.vertiport_xy
        self._vp_x32 = self.vp_xy[:, 0].astype(np.float32)
        self._vp_y32 = self.vp_xy[:, 1].astype(np.float32)
        # the observation table of this scenario: 41 + 3 features per vertiport (128 on nyc)
        self.obs_layout = observation_layout(scenario.n_vertiports)
        self.obs_dim = self.obs_layout.dim
        ang = np.radians(np.arange(N_THETA) * (360.0 / N_THETA))
        self._ring_sin, self._ring_cos = np.sin(ang)[None, :], np.cos(ang)[None, :]
        self.commands = self._collect_commands()
        self.reset(episodes or [EpisodeSpec()])

    # ------------------------------------------------------------------ set-up
    def _collect_commands(self) -> dict:
        cmds: dict = {}
        for p in self.plugins:
            cmds.update(p.commands)
        return cmds

    def reset(self, episodes: Sequence[EpisodeSpec] | None = None) -> None:
        """Start the episodes again (same ones when ``episodes`` is None)."""
        if episodes is not None:
            self.episodes = [e if isinstance(e, EpisodeSpec) else EpisodeSpec(*e) for e in episodes]
        cfg = self.config
        b = len(self.episodes)
        n = cfg.traffic.fleet_size
        self.n_episodes = b
        self.fleet = n
        self.t = 0.0
        self.k = 0
        self.horizon_k = cfg.decision_steps
        self.state = SlotState(b * n, cfg.max_route_len)
        self.state.ep[:] = np.repeat(np.arange(b), n)
        self.acids: list[str] = [aircraft_id(i) for _ in range(b) for i in range(n)]
        self.hazards = HazardSet(b, cfg.hazards.max_hazards)
        self.wind = np.zeros((b, 2))  # uniform wind per episode (east, north) [m/s]
        self.draw_rng = [e.rng(STREAM_DRAWS) for e in self.episodes]
        self.done = np.zeros(b, dtype=bool)
        self.log = FlightLog()
        self.control: dict[str, object] = {"hold": False}
        self._windy = False
        self._any_heading = False
        self._next_failure = np.inf
        self._next_empty = np.inf
        self._vp_ph_version = -1
        self._obs: np.ndarray | None = None
        self._rerouted = np.zeros(b * n, dtype=bool)  # reroute() may be called before the first step
        # traffic: one table for all episodes, rows of episode b at offsets[b]:offsets[b+1]
        tables = [generate_flights(self.scenario, self.routes, cfg.traffic, cfg.energy, e.rng(STREAM_TRAFFIC))
                  for e in self.episodes]
        self._tables = tables
        for p in self.plugins:
            if p.reset is not None:
                p.reset(self)
        self._build_flights(tables)
        self._track = (np.zeros((self.horizon_k + 1, self.state.n, 2), dtype=np.float32)
                       if cfg.record_tracks else None)
        self._spawn_due()
        self._after_spawn(self.state.active.copy())
        self._record_track()

    def _build_flights(self, tables: list[FlightTable]) -> None:
        offs = np.cumsum([0] + [len(t) for t in tables])
        cat = {k: np.concatenate([getattr(t, k) for t in tables]) for k in FlightTable.__dataclass_fields__}
        self.flights = FlightTable(**cat)
        self.flight_ep = np.repeat(np.arange(len(tables)), [len(t) for t in tables])
        self.flight_offsets = offs
        slot_of = self.flight_ep * self.fleet + self.flights.aircraft
        nxt = np.full(len(slot_of), -1)
        same = slot_of[1:] == slot_of[:-1]
        nxt[:-1][same] = np.arange(1, len(slot_of))[same]
        self.flight_next = nxt
        first = np.full(self.state.n, -1)
        starts = np.ones(len(slot_of), dtype=bool)
        starts[1:] = ~same
        first[slot_of[starts]] = np.flatnonzero(starts)
        self.state.next_flight[:] = first

    # ------------------------------------------------------------------ helpers
    def vertiport_index(self, vid: str) -> int:
        try:
            return self.scenario.vertiport_ids.index(vid)
        except ValueError:
            raise KeyError(f"unknown vertiport {vid!r}") from None

    def slot_of(self, acid: str, episode: int = 0) -> int:
        """The slot of aircraft ``acid`` in ``episode``."""
        n = self.fleet
        if acid.startswith("AC") and acid[2:].isdigit() and int(acid[2:]) < n:
            return episode * n + int(acid[2:])
        for s in range(self.n_episodes * n, self.state.n):
            if self.acids[s] == acid and self.state.ep[s] == episode:
                return s
        raise KeyError(f"unknown aircraft {acid!r}")

    def flight_id(self, slot: int) -> str:
        f = int(self.state.flight[slot])
        return f"{self.acids[slot]}.{int(self.flights.leg[f])}" if f >= 0 else self.acids[slot]

    @property
    def active_slots(self) -> np.ndarray:
        return np.flatnonzero(self.state.active)

    def _set_route(self, s: np.ndarray, xy: np.ndarray, rem: np.ndarray, n: np.ndarray) -> None:
        st = self.state
        st.route_xy[s] = 0.0
        st.route_rem[s] = 0.0
        w = xy.shape[1]
        st.route_xy[s, :w] = xy
        st.route_rem[s, :w] = rem
        st.route_n[s] = n
        st.route_i[s] = 0
        st.leg_from_x[s] = st.x[s]
        st.leg_from_y[s] = st.y[s]
        self._sync_waypoint(s)

    def _sync_waypoint(self, s: np.ndarray) -> None:
        st = self.state
        st.wp_x[s] = st.route_xy[s, st.route_i[s], 0]
        st.wp_y[s] = st.route_xy[s, st.route_i[s], 1]

    def set_target(self, s: np.ndarray, vp: np.ndarray | int) -> None:
        st = self.state
        st.target[s] = vp
        st.tgt_x[s] = self.vp_xy[st.target[s], 0]
        st.tgt_y[s] = self.vp_xy[st.target[s], 1]

    def set_heading(self, s: np.ndarray, deg: np.ndarray | float) -> None:
        """Set the heading [deg] (and its unit vector) of slots ``s``."""
        st = self.state
        st.hdg[s] = np.asarray(deg) % 360.0
        r = np.radians(st.hdg[s])
        st.hx[s] = np.sin(r)
        st.hy[s] = np.cos(r)

    def set_heading_cmd(self, s: np.ndarray, deg: np.ndarray | float) -> None:
        """Set the commanded heading [deg] flown in heading mode."""
        st = self.state
        st.hdg_cmd[s] = np.asarray(deg) % 360.0
        r = np.radians(st.hdg_cmd[s])
        st.cmd_x[s] = np.sin(r)
        st.cmd_y[s] = np.cos(r)

    def set_turn_limits(self, s: np.ndarray) -> None:
        st = self.state
        r = np.radians(st.turn_rate[s] * self.config.dt_s)
        st.turn_cos[s] = np.cos(r)
        st.turn_sin[s] = np.sin(r)

    # ------------------------------------------------------------------ spawning
    def _spawn_due(self) -> np.ndarray:
        st = self.state
        nf = st.next_flight
        if len(self.flights.departure_s) == 0:  # nobody departs within the window: nothing ever spawns
            return np.zeros(0, dtype=np.int64)
        dep = np.where(nf >= 0, self.flights.departure_s[np.maximum(nf, 0)], np.inf)
        due = (~st.active) & (nf >= 0) & (dep <= self.t) & (st.free_at + self.config.traffic.turnaround_s <= self.t)
        due &= ~self.done[st.ep]
        s = np.flatnonzero(due)
        if len(s):
            self._spawn(s, nf[s])
        return s

    def _spawn(self, s: np.ndarray, f: np.ndarray) -> None:
        st, fl, cfg = self.state, self.flights, self.config
        o, d, vt = fl.origin[f], fl.destination[f], fl.vtype[f]
        st.active[s] = True
        st.flight[s] = f
        st.next_flight[s] = self.flight_next[f]
        st.x[s] = self.vp_xy[o, 0]
        st.y[s] = self.vp_xy[o, 1]
        st.alt[s] = self.scenario.lane_alt_m[fl.lane[f]]
        st.tas[s] = fl.initial_tas_mps[f]
        st.tas_cmd[s] = fl.cruise_tas_mps[f]
        st.tas_cruise[s] = fl.cruise_tas_mps[f]
        st.accel[s] = 0.0
        st.vtype[s] = vt
        st.vmax[s] = VMAX_MPS[vt]
        st.vmin[s] = VMIN_MPS[vt]
        st.turn_rate[s] = TURN_RATE_DEG_S[vt]
        st.accel_max[s] = ACCEL_MPS2[vt]
        st.energy[s] = fl.energy_kwh[f]
        st.power[s] = cfg.energy.base_power_kw * fl.life_cycle[f]
        st.fail_t[s] = self.t + fl.fail_after_s[f]
        st.mode[s] = MODE_ROUTE
        st.turn_cmd[s] = 0.0
        st.origin[s] = o
        st.destination[s] = d
        self.set_target(s, d)
        self.set_turn_limits(s)
        st.left_origin[s] = False
        st.t_spawn[s] = self.t
        st.k_spawn[s] = self.k
        st.n_actions[s] = 0
        st.reward_sum[s] = 0.0
        st.p_casualty[s] = 0.0
        st.p_people[s] = 0.0
        st.terminal[s] = -1
        st.hazard_code[s] = 0
        st.last_action[s] = UNSET
        self._set_route(s, self.routes.xy[o, d], self.routes.remaining[o, d], self.routes.n[o, d])
        first = st.route_xy[s, 0]
        self.set_heading(s, bearing_deg(first[:, 0] - st.x[s], first[:, 1] - st.y[s]))
        self.set_heading_cmd(s, st.hdg[s])

    def _update_energy_clock(self) -> None:
        """Earliest battery failure and earliest depletion of the flying aircraft, so that the physics
        step checks energy only when one is due (energy falls linearly, so the time is exact)."""
        st = self.state
        a = st.active
        self._next_failure = float(st.fail_t[a].min(initial=np.inf))
        t_empty = self.t + st.energy[a] / np.maximum(st.power[a], 1e-12) * 3600.0
        # the step that reaches E = 0 is the one at or just after t_empty (float drift: allow 1e-6 s)
        self._next_empty = float(np.floor(t_empty.min(initial=np.inf) / self.config.dt_s - 1e-6) * self.config.dt_s)

    @property
    def windy(self) -> bool:
        return self._windy

    def wind_changed(self) -> None:
        """Plugins call this after writing the per-slot wind arrays."""
        self._windy = bool(np.any(self.state.wind_x) or np.any(self.state.wind_y))

    def _after_spawn(self, mask: np.ndarray) -> None:
        """Flights in ``mask`` just departed: new energy clock, plugins' spawn hooks."""
        s = np.flatnonzero(mask)
        if len(s):
            self._update_energy_clock()
            for p in self.plugins:
                if p.spawn is not None:
                    p.spawn(self, s)

    # ------------------------------------------------------------------ actions
    def apply_actions(self, actions: np.ndarray | None, reroutes: Mapping[int, Reroute] | None = None) -> None:
        """Apply one decision's actions: ``actions`` (S,) ints in -1..6 (-1 = none given = no_action)."""
        st = self.state
        if actions is None:
            actions = np.full(st.n, UNSET, dtype=np.int64)
        a = np.asarray(actions)
        if a.shape != (st.n,):
            raise ActionError(f"actions must have shape ({st.n},), got {a.shape}")
        if not np.issubdtype(a.dtype, np.integer):
            raise ActionError(f"actions must be integers, got dtype {a.dtype}")
        if a.size and (a.min() < UNSET or a.max() >= N_ACTIONS):
            raise ActionError(f"actions must be in [-1, {N_ACTIONS - 1}], got range [{a.min()}, {a.max()}]")
        a = np.where(st.active, a, UNSET)
        st.last_action[:] = a
        turn = (a >= 0) & (a < NO_ACTION)
        if turn.any():
            st.mode[turn] = MODE_HEADING
            st.turn_cmd[turn] = TURN_DEG[a[turn]]
            st.n_actions[turn] += 1
        back = np.flatnonzero((a == USE_ROUTE) & (st.mode == MODE_HEADING))
        if len(back):
            self._rejoin_route(back)
            st.n_actions[back] += 1
        # a turn is re-applied every step until another action; a HDG command or "0 deg" holds its target
        turning = turn | ((st.mode == MODE_HEADING) & (st.turn_cmd != 0.0))
        if turning.any():
            self.set_heading_cmd(turning, st.hdg[turning] + st.turn_cmd[turning])
        self._rerouted = np.zeros(st.n, dtype=bool)
        for s, r in (reroutes or {}).items():
            self.reroute(int(s), r)

    def _rejoin_route(self, s: np.ndarray) -> None:
        """use_route: fly to the nearest remaining waypoint of the route and follow it from there."""
        st = self.state
        w = np.arange(st.route_capacity)
        dx = st.route_xy[s, :, 0] - st.x[s, None]
        dy = st.route_xy[s, :, 1] - st.y[s, None]
        d = np.hypot(dx, dy)
        valid = (w[None, :] >= st.route_i[s, None]) & (w[None, :] < st.route_n[s, None])
        st.route_i[s] = np.where(valid, d, np.inf).argmin(axis=1)
        st.mode[s] = MODE_ROUTE
        st.leg_from_x[s] = st.x[s]
        st.leg_from_y[s] = st.y[s]
        self._sync_waypoint(s)

    def reroute(self, s: int, r: Reroute) -> None:
        """Fly slot ``s`` to vertiport ``r.vertiport`` through ``r.waypoints_xy``."""
        st = self.state
        if not st.active[s]:
            raise ActionError(f"aircraft {self.acids[s]} is not flying")
        if not 0 <= r.vertiport < self.scenario.n_vertiports:
            raise ActionError(f"reroute to unknown vertiport index {r.vertiport}")
        pts = np.asarray(r.waypoints_xy, dtype=float).reshape(-1, 2)
        if not np.all(np.isfinite(pts)):
            raise ActionError("reroute waypoints must be finite")
        vp = self.vp_xy[r.vertiport]
        if len(pts) == 0 or np.hypot(*(pts[-1] - vp)) > 1.0:
            pts = np.vstack([pts, vp])
        if len(pts) > st.route_capacity:
            raise ActionError(f"reroute has {len(pts)} waypoints, capacity is {st.route_capacity}")
        rem, _ = path_geometry(pts)
        idx = np.array([s])
        self._set_route(idx, pts[None], rem[None], np.array([len(pts)]))
        self.set_target(idx, r.vertiport)
        st.mode[s] = MODE_ROUTE
        st.n_actions[s] += 1
        self._rerouted[s] = True

    # ------------------------------------------------------------------ physics
    def _physics(self, dt: float) -> None:
        # Headings are unit vectors: steering towards a direction at a limited turn rate is a rotation
        # by a precomputed angle, so the hot loop has no trigonometry (hdg [deg] is synced per step).
        st = self.state
        act = st.active
        tx, ty = st.wp_x, st.wp_y
        dx = tx - st.x
        dy = ty - st.y
        d2 = dx * dx + dy * dy
        inv = 1.0 / np.sqrt(np.maximum(d2, 1e-12))
        ax = dx * inv
        ay = dy * inv
        if self.windy:  # crab: air heading whose sum with the wind lies along the desired track
            sn = np.clip((st.wind_y * ax - st.wind_x * ay) / np.maximum(st.tas, 0.1), -1.0, 1.0)
            cs = np.sqrt(1.0 - sn * sn)
            ax, ay = cs * ax + sn * ay, cs * ay - sn * ax
        on_route = st.mode == MODE_ROUTE
        ax = np.where(on_route, ax, st.cmd_x)
        ay = np.where(on_route, ay, st.cmd_y)
        hx, hy = st.hx, st.hy
        within = hx * ax + hy * ay >= st.turn_cos  # reachable within one step's turn
        sgn = np.where(hx * ay - hy * ax >= 0.0, st.turn_sin, -st.turn_sin)  # + = counter-clockwise
        st.hx = np.where(within, ax, hx * st.turn_cos - hy * sgn)
        st.hy = np.where(within, ay, hx * sgn + hy * st.turn_cos)
        st.accel = np.minimum(np.maximum((st.tas_cmd - st.tas) * (1.0 / dt), -st.accel_max), st.accel_max) * act
        st.tas += st.accel * dt
        adt = act * dt  # idle slots do not move
        sdt = st.tas * adt
        st.x += sdt * st.hx
        st.y += sdt * st.hy
        if self.windy:
            st.x += st.wind_x * adt
            st.y += st.wind_y * adt
        # waypoint passed: close to it, or beyond it along the leg flown
        beyond = (st.x - tx) * (tx - st.leg_from_x) + (st.y - ty) * (ty - st.leg_from_y) > 0
        reach = np.maximum(2.0 * dt * st.tas, 150.0)
        switch = (beyond | (d2 < reach * reach)) & on_route & act & (st.route_i < st.route_n - 1)
        if switch.any():
            sw = np.flatnonzero(switch)
            st.leg_from_x[sw] = tx[sw]
            st.leg_from_y[sw] = ty[sw]
            st.route_i[sw] += 1
            self._sync_waypoint(sw)
        st.energy -= st.power * (act * (dt / 3600.0))
        self.t += dt
        if self.t >= self._next_failure:
            failed = act & (self.t >= st.fail_t)
            st.energy[failed] = 0.0
            self._next_failure = float(st.fail_t[st.active & ~failed].min(initial=np.inf))
            self._next_empty = self.t  # the failed batteries are empty now
        self._check_arrivals()
        if self.t >= self._next_empty:
            empty = st.active & (st.energy <= 1e-9)
            st.energy[empty] = 0.0
            self.terminate(np.flatnonzero(empty), T.OUT_OF_ENERGY)
            self._update_energy_clock()

    def _approach_speed(self) -> None:
        """On the final leg, slow down just enough that the turn circle reaches the vertiport (no orbiting)."""
        st = self.state
        ex = st.tgt_x - st.x
        ey = st.tgt_y - st.y
        d = np.sqrt(ex * ex + ey * ey)
        sin_b = np.abs(st.hx * ey - st.hy * ex) / np.maximum(d, 1e-9)
        omega = np.radians(st.turn_rate)
        v_capture = self.config.capture_margin * omega * d / np.maximum(2.0 * sin_b, 1e-9)
        final = (st.mode == MODE_ROUTE) & (st.route_i >= st.route_n - 1)
        st.tas_cmd = np.where(final, np.maximum(np.minimum(st.tas_cruise, v_capture), st.vmin), st.tas_cruise)

    def _sync_heading(self) -> None:
        """hdg [deg] from the heading vectors (once per decision step), renormalising float drift."""
        st = self.state
        n = 1.0 / np.sqrt(st.hx * st.hx + st.hy * st.hy)
        st.hx *= n
        st.hy *= n
        st.hdg = np.degrees(np.arctan2(st.hx, st.hy)) % 360.0

    def _check_arrivals(self) -> None:
        st = self.state
        dg = self.config.d_goal_m
        act = st.active
        if not act.any():
            return
        tgt = st.target
        ex = st.x - st.tgt_x
        ey = st.y - st.tgt_y
        near = ex * ex + ey * ey < dg * dg
        reach = act & near & ((tgt != st.origin) | st.left_origin)
        # an aircraft off its route (heading actions) lands at whichever vertiport it comes within d_goal of
        free = np.flatnonzero(act & (st.mode == MODE_HEADING) & ~reach) if self._any_heading else ()
        if len(free):
            vx = st.x[free, None] - self.vp_xy[None, :, 0]
            vy = st.y[free, None] - self.vp_xy[None, :, 1]
            d2 = vx * vx + vy * vy  # squared distances: np.hypot is several times slower
            home = ~st.left_origin[free]
            d2[home, st.origin[free][home]] = np.inf
            near = d2.min(axis=1) < dg * dg
            if near.any():
                hit = free[near]
                tgt = tgt.copy()
                tgt[hit] = d2[near].argmin(axis=1)
                reach[hit] = True
        s = np.flatnonzero(reach)
        if len(s):
            vp = tgt[s]
            code = np.where(vp == st.destination[s], T.DESTINATION,
                            np.where(vp == st.origin[s], T.DEPARTURE, T.ALTERNATE))
            self.set_target(s, vp)
            self.terminate(s, code)

    def _check_left_origin(self) -> None:
        """Mark aircraft more than d_goal from their departure vertiport, at the start of each decision step
        (none can leave the 500 m circle and come back within one 5-s interval)."""
        st = self.state
        lv = np.flatnonzero(st.active & ~st.left_origin)
        if len(lv):
            ex = st.x[lv] - self.vp_xy[st.origin[lv], 0]
            ey = st.y[lv] - self.vp_xy[st.origin[lv], 1]
            st.left_origin[lv[ex * ex + ey * ey > self.config.d_goal_m**2]] = True

    def terminate(self, s: np.ndarray, code: int | np.ndarray) -> None:
        """End the flights in slots ``s`` with terminal ``code`` now (plugins call this for hazards)."""
        st = self.state
        s = np.asarray(s, dtype=np.int64)
        flying = st.active[s]
        codes = np.broadcast_to(np.asarray(code, dtype=np.int8), s.shape)[flying]
        s = s[flying]
        if len(s) == 0:
            return
        st.active[s] = False
        st.terminal[s] = codes
        st.t_end[s] = self.t
        st.tas_cmd[s] = st.tas[s]
        st.tas_cruise[s] = st.tas[s]
        for p in self.plugins:
            if p.terminal is not None:
                p.terminal(self, s)

    # ------------------------------------------------------------------ the step
    def stack(self, line: str):
        """Run one BlueSky-style stack command; returns a :class:`~sim_server.core.stack.StackResult`
        and never raises (an unknown or malformed command changes nothing)."""
        from .stack import execute

        return execute(self, line)

    def step(self, actions: np.ndarray | None = None, reroutes: Mapping[int, Reroute] | None = None) -> StepResult:
        """Advance one decision interval. Returns rewards and terminal states of the interval."""
        cfg = self.config
        if self.done.all():
            raise ActionError("every episode of this simulation is over; call reset()")
        self.apply_actions(actions, reroutes)
        st = self.state
        self._approach_speed()
        self._any_heading = bool((st.mode == MODE_HEADING).any())
        self._check_left_origin()
        acted = st.active.copy()
        for _ in range(cfg.substeps):
            for p in self.plugins:
                if p.preupdate is not None and p.due(self.t, self.t + cfg.dt_s):
                    p.preupdate(self)
            self._physics(cfg.dt_s)
        self._sync_heading()
        self.k += 1
        self.hazards.move(cfg.decision_dt_s)
        for p in self.plugins:
            if p.update is not None and p.due(self.t - cfg.decision_dt_s, self.t):
                p.update(self)
        if self.k >= self.horizon_k:
            self.terminate(self.active_slots, T.WINDOW_END)
            self.done[:] = True
        terms = self._rewards(acted)
        reward = terms.sum(axis=1)
        st.reward_sum += reward
        term = st.terminal.copy()
        ended = np.flatnonzero(term >= 0)
        if len(ended):
            st.free_at[ended] = st.t_end[ended]
            self.log.add(self, ended)
            st.terminal[ended] = -1
            st.flight[ended] = -1
        st.hazard_code[:] = 0
        spawned = np.zeros(st.n, dtype=bool)
        if not self.done.all():
            s = self._spawn_due()
            spawned[s] = True
            self._after_spawn(spawned)
        self._record_track()
        self._obs = None
        return StepResult(reward=reward, terms=terms, acted=acted, terminal=term, spawned=spawned,
                          done=self.done.copy())

    def _record_track(self) -> None:
        if self._track is not None and self.k < len(self._track):
            if self._track.shape[1] < self.state.n:  # aircraft created by the stack
                pad = np.zeros((len(self._track), self.state.n - self._track.shape[1], 2), dtype=np.float32)
                self._track = np.concatenate([self._track, pad], axis=1)
            self._track[self.k, :, 0] = self.state.x
            self._track[self.k, :, 1] = self.state.y

    def track_xy(self, slot: int, k0: int, k1: int) -> np.ndarray:
        """The recorded positions of ``slot`` at decision steps k0..k1 inclusive, (K, 2) [m]."""
        if self._track is None:
            return np.zeros((0, 2), dtype=np.float32)
        return self._track[k0 : k1 + 1, slot].copy()

    # ------------------------------------------------------------------ reward
    def _rewards(self, acted: np.ndarray) -> np.ndarray:
        rc = self.config.reward
        st = self.state
        terms = np.zeros((st.n, len(REWARD_TERMS)))
        if not acted.any():
            return terms
        code = st.terminal
        if rc.use_energy:
            low = acted & (st.energy > 0) & (st.energy < rc.energy_low_kwh)
            terms[:, 0] = np.where(code == T.OUT_OF_ENERGY, rc.energy_depleted, np.where(low, rc.energy_low, 0.0))
        if rc.use_hazard:
            hc = st.hazard_code
            terms[:, 1] = np.where(hc == 2, rc.hazard_triggered, np.where(hc == 1, rc.hazard_near, 0.0)) * acted
        if rc.use_vertiport:
            v = np.where(code == T.DESTINATION, rc.vertiport_destination,
                         np.where(code == T.ALTERNATE, rc.vertiport_alternate, 0.0))
            home = np.flatnonzero(code == T.DEPARTURE)
            if len(home):
                v[home] = self._return_home_reward(home)
            terms[:, 2] = v
        if rc.use_population:
            from plugins.ballistic import population_penalty

            dep = code == T.OUT_OF_ENERGY
            if dep.any():
                terms[dep, 3] = population_penalty(st.p_casualty[dep], st.p_people[dep], rc.population_b)
        if rc.use_population_step:
            terms[:, 3] += rc.delta_p_max * st.p_casualty * (acted & (code < 0))
        if rc.use_step:
            rho = self._dist_to(st.target)
            omega = rc.step * np.exp(-4.0 * np.minimum(rho, rc.d_max_m) / rc.d_max_m)  # = δ_step·e⁻⁴ beyond d_max
            terms[:, 4] = omega * acted
        if rc.use_action:
            pen = ((st.last_action >= 0) & (st.last_action < NO_ACTION)) | self._rerouted
            terms[:, 5] = rc.action_penalty * (pen & acted)
        return terms

    def _return_home_reward(self, s: np.ndarray) -> np.ndarray:
        """δT_vertiport for a return to the departure vertiport (docs/model.md#11-reward)."""
        rc = self.config.reward
        st = self.state
        d = st.destination[s]
        x1, y1 = self.vp_xy[d, 0], self.vp_xy[d, 1]
        rho = np.hypot(x1 - st.x[s], y1 - st.y[s])
        t_straight = rho / np.maximum(st.tas[s], 0.1)
        rate = st.power[s] / 3600.0
        t_left = np.where(rate > 0, st.energy[s] / np.maximum(rate, 1e-12), np.inf)
        risk = straight_path_hazard(self.hazards, st.ep[s], st.x[s], st.y[s], x1, y1)
        could_go_on = (t_left > t_straight) & (risk < rc.hazard_free_eps)
        return np.where(could_go_on, -st.energy[s] / rc.return_home_energy_scale_kwh, rc.vertiport_departure)

    def _dist_to(self, vp: np.ndarray) -> np.ndarray:
        st = self.state
        ex = self.vp_xy[vp, 0] - st.x
        ey = self.vp_xy[vp, 1] - st.y
        return np.sqrt(ex * ex + ey * ey)

    # ------------------------------------------------------------------ observation
    def observe(self) -> np.ndarray:
        """The raw observation (S, obs_dim) float32 of every slot (rows of idle slots are meaningless); obs_dim
        is 128 on nyc, 41 + 3 per vertiport in general (``self.obs_layout``)."""
        if self._obs is None:
            self._obs = self._build_obs()
        return self._obs

    def _vertiport_hazard(self) -> np.ndarray:
        """P_H at every vertiport of every episode, (B, V), cached until the hazards change."""
        if self._vp_ph_version != self.hazards.version:
            b = self.n_episodes
            ep = np.arange(b)
            px = np.broadcast_to(self.vp_xy[:, 0], (b, len(self.vp_xy)))
            py = np.broadcast_to(self.vp_xy[:, 1], (b, len(self.vp_xy)))
            self._vp_ph = self.hazards.field(ep, px, py)
            self._vp_ph_version = self.hazards.version
        return self._vp_ph

    def observe_slots(self, slots: np.ndarray) -> np.ndarray:
        """Raw observation rows (n, obs_dim) of ``slots``, flying or not: for a flight that ended this step,
        the observation of its last state (its final observation, e.g. to bootstrap a truncated return)."""
        s = np.asarray(slots, dtype=np.int64).reshape(-1)
        if len(s) == 0:
            return np.zeros((0, self.obs_dim), dtype=np.float32)
        return self._obs_rows(s)

    def _build_obs(self) -> np.ndarray:
        # Rows of flying slots only (idle rows stay 0)
        out = np.zeros((self.state.n, self.obs_dim), dtype=np.float32)
        s = self.active_slots
        if len(s):
            out[s] = self._obs_rows(s)
        return out

    def _obs_rows(self, s: np.ndarray) -> np.ndarray:
        # In float32: positions within a metro region keep millimetre precision, and the transcendental
        # functions run twice as fast as in float64.
        st = self.state
        n = len(s)
        f32 = np.float32
        x = st.x[s].astype(f32)
        y = st.y[s].astype(f32)
        hdg = st.hdg[s].astype(f32)
        o = np.zeros((n, self.obs_dim), dtype=f32)
        o[:, 0] = hdg
        o[:, 1] = st.alt[s]
        o[:, 2] = st.accel[s]
        o[:, 3] = st.tas[s]
        o[:, 4] = st.energy[s]
        o[:, 5] = st.power[s] * (1.0 / 3600.0)
        o[:, 6] = st.p_casualty[s]
        o[:, 7] = st.wind_y[s]
        o[:, 8] = st.wind_x[s]
        ep = st.ep[s]
        vp_ph = self._vertiport_hazard()[ep]  # (n, V)
        # next N_WPT route waypoints (the last one repeated past the end of the route)
        j = np.minimum(st.route_i[s, None] + np.arange(N_WPT), np.maximum(st.route_n[s] - 1, 0)[:, None])
        wx = st.route_xy[s[:, None], j, 0]
        wy = st.route_xy[s[:, None], j, 1]
        # probes: the waypoints, the ring (absolute bearings 0, 18, ... deg) and ownship, in one evaluation
        r = self.config.r_field_m
        # the ring and ownship probes are evaluated only for aircraft near some hazard (P_H beyond
        # FIELD_CUTOFF_SIGMA standard spreads is below 1e-21 and taken as 0)
        ph = np.zeros((len(s), N_WPT + N_THETA + 1))
        ph[:, :N_WPT] = self.hazards.field(ep, wx, wy)
        near = self.hazards.near_any(ep, st.x[s], st.y[s], r)
        if len(near):
            sn = s[near]
            px = np.concatenate([st.x[sn, None] + r * self._ring_sin, st.x[sn, None]], axis=1)
            py = np.concatenate([st.y[sn, None] + r * self._ring_cos, st.y[sn, None]], axis=1)
            ph[near, N_WPT:] = self.hazards.field(ep[near], px, py)
        w = o[:, 9 : 9 + 4 * N_WPT].reshape(n, N_WPT, 4)  # a view into o
        w[:, :, 0] = wx - st.x[s, None]
        w[:, :, 1] = wy - st.y[s, None]
        w[:, :, 2] = ph[:, :N_WPT]
        w[:, :, 3] = st.route_rem[s[:, None], j]
        o[:, 9 : 9 + 4 * N_WPT] = w.reshape(n, -1)
        dxv = self._vp_x32 - x[:, None]
        dyv = self._vp_y32 - y[:, None]
        dist = np.sqrt(dxv * dxv + dyv * dyv)  # np.hypot is 6x slower
        # bearing relative to the heading, clockwise, straight from the heading vector (no modulo)
        hx = st.hx[s, None].astype(f32)
        hy = st.hy[s, None].astype(f32)
        rel = np.arctan2(hy * dxv - hx * dyv, hx * dxv + hy * dyv) * f32(180.0 / np.pi)
        k = 9 + 4 * N_WPT
        tgt = st.target[s]
        ar = np.arange(n)
        o[:, k] = rel[ar, tgt]
        o[:, k + 1] = dist[ar, tgt]
        o[:, k + 2] = vp_ph[ar, tgt]
        o[:, k + 3 : k + 4 + N_THETA] = ph[:, N_WPT:]
        k += 4 + N_THETA
        o[:, k::3] = dist
        o[:, k + 1 :: 3] = rel
        o[:, k + 2 :: 3] = vp_ph
        return o

    # ------------------------------------------------------------------ results
    def episode_slots(self, b: int) -> np.ndarray:
        return np.flatnonzero(self.state.ep == b)

    def snapshot(self) -> dict[str, np.ndarray]:
        """Every per-slot array (copies), with the clock."""
        snap = self.state.snapshot()
        snap["t"] = np.array(self.t)
        return snap
