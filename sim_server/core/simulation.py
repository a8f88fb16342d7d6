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

from . import kernel as K
from . import terminal as T
from .actions import N_ACTIONS, UNSET, Reroute
from .config import SimConfig
from .episodes import STREAM_BATTERY, STREAM_DRAWS, STREAM_HAZARD, STREAM_TRAFFIC, STREAM_WIND, EpisodeSpec
from .errors import ActionError, ConfigError
from .features import N_THETA, observation_layout
from .hazards import FIELD_CUTOFF_SIGMA, HazardSet, straight_path_hazard
from .metrics import FlightLog
from .plugin_api import load_plugins
from .reward_terms import REWARD_TERMS
from .rewards import population_penalty
from .routes import path_geometry, route_table
from .scenario import Scenario
from .state import MODE_ROUTE, SlotState
from .traffic import FlightTable, aircraft_id, generate_flights
from .vehicles import ACCEL_MPS2, TURN_RATE_DEG_S, VMAX_MPS, VMIN_MPS

log = logging.getLogger(__name__)

# EpisodeSpec and the random streams live in .episodes (plugins draw from them too); re-exported here
__all__ = ["Simulation", "StepResult", "EpisodeSpec", "STREAM_TRAFFIC", "STREAM_HAZARD", "STREAM_WIND",
           "STREAM_BATTERY", "STREAM_DRAWS"]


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
        if scenario is None:
            from .scenario import load_scenario

            scenario = load_scenario(config.scenario)
        self.config = config
        self.scenario = scenario
        self.routes = route_table(scenario)
        if self.routes.xy.shape[2] + 4 > config.max_route_len:
            raise ConfigError(f"max_route_len {config.max_route_len} is shorter than the longest route")
        self.plugins = load_plugins(config.plugins)
        # the hooks each plugin has, looked up once (a decision step calls them in plugin order)
        self._preupdates = [p for p in self.plugins if p.preupdate is not None]
        self._updates = [p for p in self.plugins if p.update is not None]
        self._spawn_hooks = [p for p in self.plugins if p.spawn is not None]
        self._terminal_hooks = [p for p in self.plugins if p.terminal is not None]
        # the terminal codes some hook wants to hear of: the physics ends the other flights without calling back
        self._hook_codes = []  # per terminal hook: a mask over the codes, or None for all of them
        for p in self._terminal_hooks:
            mask = None
            if p.terminal_codes is not None:
                mask = np.zeros(len(T.TERMINAL_STATES), dtype=bool)
                mask[list(p.terminal_codes)] = True
            self._hook_codes.append(mask)
        self._notify = np.zeros(len(T.TERMINAL_STATES), dtype=bool)
        for mask in self._hook_codes:
            self._notify |= True if mask is None else mask
        self.plugin_data: dict[str, object] = {}
        self.vp_xy = np.ascontiguousarray(scenario.vertiport_xy, dtype=np.float64)
        # float32 vertiport positions for the observation, padded to whole SIMD vectors (16 lanes)
        pad = -len(self.vp_xy) % 16
        self._vp_x32 = np.concatenate([self.vp_xy[:, 0], np.repeat(self.vp_xy[-1:, 0], pad)]).astype(np.float32)
        self._vp_y32 = np.concatenate([self.vp_xy[:, 1], np.repeat(self.vp_xy[-1:, 1], pad)]).astype(np.float32)
        # the observation table of this scenario: 41 + 3 features per vertiport (128 on nyc)
        self.obs_layout = observation_layout(scenario.n_vertiports)
        self.obs_dim = self.obs_layout.dim
        ang = np.radians(np.arange(N_THETA) * (360.0 / N_THETA))
        self._ring_sin, self._ring_cos = np.sin(ang), np.cos(ang)
        rc = config.reward
        self._reward_values = np.array([getattr(rc, name) for name in K.REWARD_VALUES])
        self._reward_use = np.array([getattr(rc, name) for name in K.REWARD_SWITCHES])
        self._turn_deg = np.array(config.turn_deg, dtype=np.float64)  # actions 0..4 [deg per decision step]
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
        # sim time, next battery failure, next depletion, any slot in heading mode (the kernel's clock)
        self._clock = np.array([0.0, np.inf, np.inf, 0.0])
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
        self._vp_ph_version = -1
        self._obs: np.ndarray | None = None
        self._buffers(b * n)
        # traffic: one table for all episodes, rows of episode b at offsets[b]:offsets[b+1]
        tables = [generate_flights(self.scenario, self.routes, cfg.traffic, cfg.energy, e.rng(STREAM_TRAFFIC))
                  for e in self.episodes]
        self._tables = tuple(tables)
        for p in self.plugins:
            if p.reset is not None:
                p.reset(self)
        self._build_flights(tables)
        self._track = (np.zeros((self.horizon_k + 1, self.state.n, 2), dtype=np.float32)
                       if cfg.record_tracks else None)
        self._spawn_due()
        self._spawned(np.flatnonzero(self.state.active))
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
    @property
    def t(self) -> float:
        """Sim time [s] since the episode window opened."""
        return float(self._clock[K.CLOCK_T])

    @t.setter
    def t(self, value: float) -> None:
        self._clock[K.CLOCK_T] = value

    def _buffers(self, n: int) -> None:
        """Work arrays of the kernels, one entry per slot (made again when the stack adds aircraft)."""
        self._nbuf = n
        self._rerouted = np.zeros(n, dtype=bool)  # reroute() may be called before the first step
        self._ev_slot = np.zeros(n, dtype=np.int64)
        self._ev_code = np.zeros(n, dtype=np.int8)
        self._zeros = np.zeros(n)
        self._unset = np.full(n, UNSET, dtype=np.int64)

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

    def set_route(self, s: int, waypoints_xy: np.ndarray) -> None:
        """Fly slot ``s`` along ``waypoints_xy`` (K, 2) [m] from where it is now: the route arrays are
        replaced and the first waypoint becomes the one flown to (target vertiport and mode are left as
        they are). Raises ValueError when the route holds more than ``state.route_capacity`` points."""
        st = self.state
        pts = np.asarray(waypoints_xy, dtype=float).reshape(-1, 2)
        if len(pts) > st.route_capacity:
            raise ValueError(f"route of {len(pts)} waypoints exceeds capacity {st.route_capacity}")
        rem, _ = path_geometry(pts)
        idx = np.array([s])
        st.route_xy[idx] = 0.0
        st.route_rem[idx] = 0.0
        st.route_xy[idx, :len(pts)] = pts[None]
        st.route_rem[idx, :len(pts)] = rem[None]
        st.route_n[idx] = np.array([len(pts)])
        st.route_i[idx] = 0
        st.leg_from_x[idx] = st.x[idx]
        st.leg_from_y[idx] = st.y[idx]
        self.route_changed(idx)

    def route_changed(self, s: np.ndarray | int) -> None:
        """Call after writing the route arrays (``route_xy``, ``route_n``, ``route_i``) of slots ``s``
        (indices or a mask): the waypoint being flown to is taken from them again."""
        st = self.state
        K.sync_waypoint(st.f, st.i, st.route_xy, _slots(s))

    def set_target(self, s: np.ndarray, vp: np.ndarray | int) -> None:
        st = self.state
        st.target[s] = vp
        st.tgt_x[s] = self.vp_xy[st.target[s], 0]
        st.tgt_y[s] = self.vp_xy[st.target[s], 1]

    def set_heading(self, s: np.ndarray | int, deg: np.ndarray | float) -> None:
        """Set the heading [deg] (and its unit vector) of slots ``s`` (indices or a mask)."""
        idx = _slots(s)
        K.set_heading(self.state.f, idx, _per_slot(deg, idx), K.HDG, K.HX, K.HY)

    def set_heading_cmd(self, s: np.ndarray | int, deg: np.ndarray | float) -> None:
        """Set the commanded heading [deg] flown in heading mode."""
        idx = _slots(s)
        K.set_heading(self.state.f, idx, _per_slot(deg, idx), K.HDG_CMD, K.CMD_X, K.CMD_Y)

    def set_turn_limits(self, s: np.ndarray | int) -> None:
        K.set_turn_limits(self.state.f, _slots(s), float(self.config.dt_s))

    # ------------------------------------------------------------------ spawning
    def _spawn_due(self) -> np.ndarray:
        st = self.state
        if len(self.flights.departure_s) == 0:  # nobody departs within the window: nothing ever spawns
            return np.zeros(0, dtype=np.int64)
        n = K.spawn_due(st.f, st.i, st.b, self.flights.departure_s, self.done, self.t,
                        float(self.config.traffic.turnaround_s), self._ev_slot)
        s = self._ev_slot[:n].copy()
        if n:
            self._spawn(s, st.next_flight[s])
        return s

    def _spawn(self, s: np.ndarray, f: np.ndarray) -> None:
        st, fl, r = self.state, self.flights, self.routes
        K.spawn(st.f, st.i, st.c, st.b, st.route_xy, st.route_rem, s, f, self.flight_next, fl.origin, fl.destination,
                fl.vtype, fl.lane, fl.initial_tas_mps, fl.cruise_tas_mps, fl.energy_kwh, fl.life_cycle,
                fl.fail_after_s, self.vp_xy, self.scenario.lane_alt_m, VMAX_MPS, VMIN_MPS, TURN_RATE_DEG_S, ACCEL_MPS2,
                r.xy, r.remaining, r.n, self.t, self.k, float(self.config.dt_s),
                float(self.config.energy.base_power_kw))

    def energy_changed(self) -> None:
        """Call after writing ``energy``, ``power`` or ``fail_t`` of flying slots outside the step (a
        plugin's command, a test). The core keeps the earliest battery failure and the earliest depletion
        of the flying aircraft, so that the physics step checks energy only when one is due (energy falls
        linearly, so the time is exact); this computes them again."""
        st = self.state
        K.energy_clock(st.f, st.b, self._clock, float(self.config.dt_s))

    @property
    def flight_tables(self) -> tuple[FlightTable, ...]:
        """The per-episode flight tables of the current reset, before they are joined into ``flights``.
        A plugin's reset hook may fill columns of them (the battery plugin draws ``life_cycle`` and
        ``fail_after_s``); written after the reset hooks ran, they change nothing."""
        return self._tables

    @property
    def windy(self) -> bool:
        return self._windy

    def wind_changed(self) -> None:
        """Plugins call this after writing the per-slot wind arrays."""
        self._windy = bool(np.any(self.state.wind_x) or np.any(self.state.wind_y))

    def aircraft_created(self, s: np.ndarray | int) -> None:
        """Slots ``s`` (indices or a mask) began flying outside the traffic day (the stack's CRE, after
        writing their state): the energy clock, the plugins' spawn hooks and the slots' first track point
        follow, as for a departure inside the step. The caller also calls :meth:`invalidate_observation`."""
        self._spawned(_slots(s))
        self._record_track()

    def _spawned(self, s: np.ndarray) -> None:
        """Flights in slots ``s`` just departed: new energy clock, plugins' spawn hooks."""
        if len(s):
            self.energy_changed()
            for p in self._spawn_hooks:
                p.spawn(self, s)

    # ------------------------------------------------------------------ actions
    def apply_actions(self, actions: np.ndarray | None, reroutes: Mapping[int, Reroute] | None = None) -> None:
        """Apply one decision's actions: ``actions`` (S,) ints in -1..6 (-1 = none given = no_action)."""
        st = self.state
        if st.n != self._nbuf:  # the stack created aircraft
            self._buffers(st.n)
        if actions is None:
            a = self._unset
        else:
            a = np.asarray(actions)
            if a.shape != (st.n,):
                raise ActionError(f"actions must have shape ({st.n},), got {a.shape}")
            if not np.issubdtype(a.dtype, np.integer):
                raise ActionError(f"actions must be integers, got dtype {a.dtype}")
            if a.dtype != np.int64 or not a.flags.c_contiguous:
                if a.size and (a.min() < UNSET or a.max() >= N_ACTIONS):
                    raise ActionError(f"actions must be in [-1, {N_ACTIONS - 1}], got range [{a.min()}, {a.max()}]")
                a = np.ascontiguousarray(a, dtype=np.int64)
            elif not K.actions_in_range(a):
                raise ActionError(f"actions must be in [-1, {N_ACTIONS - 1}], got range [{a.min()}, {a.max()}]")
        K.apply_actions(st.f, st.i, st.c, st.b, st.route_xy, a, self._turn_deg)
        self._rerouted.fill(False)
        for s, r in (reroutes or {}).items():
            self.reroute(int(s), r)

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
        self.set_route(s, pts)
        idx = np.array([s])
        self.set_target(idx, r.vertiport)
        st.mode[s] = MODE_ROUTE
        st.n_actions[s] += 1
        self._rerouted[s] = True

    # ------------------------------------------------------------------ physics
    def _substeps(self, flown: np.ndarray) -> None:
        """The physics substeps of one decision step (sim_server.core.kernel.advance), with the plugins'
        preupdate hooks before each substep when a plugin has one."""
        n_sub = self.config.substeps
        if not self._preupdates:
            self._advance(flown, 0, n_sub, n_sub)
            return
        dt = self.config.dt_s
        for j in range(n_sub):
            for p in self._preupdates:
                if p.due(self.t, self.t + dt):
                    p.preupdate(self)
            self._advance(flown, j, j + 1, n_sub)

    def _advance(self, flown: np.ndarray, j: int, j_end: int, n_sub: int) -> None:
        st = self.state
        cfg = self.config
        dt, dg = float(cfg.dt_s), float(cfg.d_goal_m)
        resume = False
        while True:
            status, j, n = K.advance(st.f, st.i, st.c, st.b, st.route_xy, self.vp_xy, flown, self._clock, j, j_end,
                                     n_sub, resume, dt, self._windy, dg, self._notify, self._ev_slot, self._ev_code)
            if status == K.DONE:
                return
            # flights ended inside the substep: terminate them now (plugins' hooks see that moment)
            self.terminate(self._ev_slot[:n].copy(), self._ev_code[:n].copy())
            if status == K.ARRIVED:
                resume = True  # the rest of substep j: the energy check
            else:
                self.energy_changed()
                resume = False
                j += 1

    def terminate(self, s: np.ndarray, code: int | np.ndarray) -> None:
        """End the flights in slots ``s`` with terminal ``code`` now (plugins call this for hazards)."""
        st = self.state
        s = np.array(s, dtype=np.int64).reshape(-1)  # a copy: the kernel compacts it
        codes = np.array(np.broadcast_to(np.asarray(code, dtype=np.int8), s.shape))
        n = K.terminate(st.f, st.c, st.b, s, codes, self.t)
        if n == 0 or not self._terminal_hooks:
            return
        s, codes = s[:n], codes[:n]
        for p, mask in zip(self._terminal_hooks, self._hook_codes, strict=True):
            if mask is None:
                p.terminal(self, s)
            else:
                mine = s[mask[codes]]
                if len(mine):
                    p.terminal(self, mine)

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
        K.prepare(st.f, st.i, st.c, st.b, self.vp_xy, self._clock, float(cfg.capture_margin), float(cfg.d_goal_m))
        acted = st.active.copy()
        self._substeps(acted)
        self.k += 1
        self.hazards.move(cfg.decision_dt_s)
        t = self.t
        for p in self._updates:
            if p.due(t - cfg.decision_dt_s, t):
                p.update(self)
        if self.k >= self.horizon_k:
            self.terminate(self.active_slots, T.WINDOW_END)
            self.done[:] = True
        term = st.terminal.copy()
        ended = np.flatnonzero(term >= 0)
        terms, reward = self._rewards(acted, term, ended)
        if len(ended):
            st.free_at[ended] = st.t_end[ended]
            self.log.add(self, ended)
            st.terminal[ended] = -1
            st.flight[ended] = -1
        st.hazard_code.fill(0)
        spawned = np.zeros(st.n, dtype=bool)
        if not self.done.all():
            s = self._spawn_due()
            if len(s):
                spawned[s] = True
                self._spawned(s)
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
    def _rewards(self, acted: np.ndarray, term: np.ndarray, ended: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The reward terms (S, len(REWARD_TERMS)) of the step and their sums (S,), added to each slot's return.
        ``term``: the terminal codes of the step, ``ended``: the slots that have one."""
        rc = self.config.reward
        st = self.state
        n = st.n
        home_value = fall_value = self._zeros
        if len(ended) and acted.any():  # the two terms of rare rows, computed for those rows only
            codes = term[ended]
            home = ended[codes == T.DEPARTURE] if rc.use_vertiport else ended[:0]
            if len(home):
                home_value = np.zeros(n)
                home_value[home] = self._return_home_reward(home)
            dep = ended[codes == T.OUT_OF_ENERGY] if rc.use_population else ended[:0]
            if len(dep):
                fall_value = np.zeros(n)
                fall_value[dep] = population_penalty(st.p_casualty[dep], st.p_people[dep], rc.population_b)
        terms = np.empty((n, len(REWARD_TERMS)))
        reward = np.empty(n)
        K.reward_terms(st.f, st.i, st.c, st.b, acted, self._rerouted, self.vp_xy, self._reward_values,
                       self._reward_use, home_value, fall_value, terms, reward)
        return terms, reward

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
    def invalidate_observation(self) -> None:
        """The state changed outside :meth:`step` (a stack command, a recorder replaying one): the next
        :meth:`observe` builds the observation again instead of returning the one cached since the step."""
        self._obs = None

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
            px = np.broadcast_to(self.vp_xy[:, 0], (b, len(self.vp_xy)))
            py = np.broadcast_to(self.vp_xy[:, 1], (b, len(self.vp_xy)))
            self._vp_ph = self.hazards.field(np.arange(b), px, py)
            self._vp_ph_version = self.hazards.version
        return self._vp_ph

    def observe_slots(self, slots: np.ndarray) -> np.ndarray:
        """Raw observation rows (n, obs_dim) of ``slots``, flying or not: for a flight that ended this step,
        the observation of its last state (its final observation, e.g. to bootstrap a truncated return)."""
        s = np.asarray(slots, dtype=np.int64).reshape(-1)
        out = np.zeros((len(s), self.obs_dim), dtype=np.float32)
        if len(s):
            self._observe_into(s, np.arange(len(s)), out)
        return out

    def _build_obs(self) -> np.ndarray:
        # Rows of flying slots only (idle rows are 0)
        st = self.state
        out = np.empty((st.n, self.obs_dim), dtype=np.float32)
        K.zero_idle_rows(st.b, out)
        s = self.active_slots
        if len(s):
            self._observe_into(s, s, out)
        return out

    def _observe_into(self, slots: np.ndarray, rows: np.ndarray, out: np.ndarray) -> None:
        st = self.state
        hz = self.hazards
        K.observe_rows(st.f, st.i, st.b, st.route_xy, st.route_rem, slots, rows, self._vp_x32, self._vp_y32,
                       self._vertiport_hazard(), hz.xy, hz.sigma, hz.on, hz.kind, float(self.config.r_field_m),
                       FIELD_CUTOFF_SIGMA, self._ring_sin, self._ring_cos, out)

    # ------------------------------------------------------------------ results
    def episode_slots(self, b: int) -> np.ndarray:
        return np.flatnonzero(self.state.ep == b)

    def snapshot(self) -> dict[str, np.ndarray]:
        """Every per-slot array (copies), with the clock."""
        snap = self.state.snapshot()
        snap["t"] = np.array(self.t)
        return snap


def _slots(s: np.ndarray | int) -> np.ndarray:
    """Slot indices (int64, contiguous) from an index, indices or a mask."""
    a = np.asarray(s)
    if a.dtype == np.bool_:
        return np.flatnonzero(a)
    return np.ascontiguousarray(a, dtype=np.int64).reshape(-1)


def _per_slot(v: np.ndarray | float, idx: np.ndarray) -> np.ndarray:
    """``v`` (a number, or one per slot of ``idx``) as a contiguous float64 array of idx's length."""
    return np.ascontiguousarray(np.broadcast_to(np.asarray(v, dtype=np.float64), idx.shape))
