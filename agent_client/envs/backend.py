"""Where the envs' simulation runs: a small :class:`Backend` protocol and the in-process :class:`LocalBackend`.

A backend speaks in *frames*, the batched fast path of the wire (docs/protocol.md#1-key-expressions): after every reset
or step it returns the flights that must act next (their raw observations and structured fields, one row each) together
with the per-flight results of the step just taken, rows aligned with the actions that were sent. The envs
(single-aircraft, multi-aircraft, batched) are thin shells around any backend, so a run over zenoh in
lockstep (a remote backend) and a run in-process give the same numbers for the same seed.

Row order: ``Frame.live`` rows are the flights to act next; the next :meth:`Backend.step` takes one
action per such row, in the same order, and its :attr:`Frame.outcome` has one row per action sent.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from sim_server.core.actions import UNSET, Reroute
from sim_server.core.config import SimConfig
from sim_server.core.features import OBS_DIM, observation_layout
from sim_server.core.scenario import Scenario, load_scenario
from sim_server.core.simulation import REWARD_TERMS, EpisodeSpec, Simulation
from sim_server.core.traffic import aircraft_id

from ..agents.base import ObservationBatch
from ..local import slot_key
from .errors import EnvError


@dataclass
class Outcome:
    """Per-flight results of one step, one row per action sent (the previous frame's live rows)."""

    reward: np.ndarray  # (m,) float64
    terms: np.ndarray  # (m, len(REWARD_TERMS)) float64, columns named by REWARD_TERMS
    terminal: np.ndarray  # (m,) int8 terminal code reached in the step, -1 = still flying
    next_obs: np.ndarray  # (m, 128) float32 raw: the new observation, or the final one of a flight that ended


@dataclass
class Frame:
    """One decision boundary: the flights to act next and what the step before did."""

    live: ObservationBatch  # flights to act next: ids = aircraft keys, flights = flight ids, raw obs
    episode: np.ndarray  # (n,) int episode index of each live row
    new: np.ndarray  # (n,) bool: this is the flight's first observation (it departed with this frame)
    done: np.ndarray  # (B,) bool: the episode's window is over
    outcome: Outcome | None  # None after a reset

    @property
    def step(self) -> int:
        return self.live.step

    @property
    def t(self) -> float:
        return self.live.t


def empty_outcome(obs_dim: int = OBS_DIM) -> Outcome:
    return Outcome(reward=np.zeros(0), terms=np.zeros((0, len(REWARD_TERMS))), terminal=np.zeros(0, np.int8),
                   next_obs=np.zeros((0, obs_dim), np.float32))


@runtime_checkable
class Backend(Protocol):
    """A simulation the envs can drive in lockstep: in-process, or a running ``aamcm sim`` over zenoh."""

    config: SimConfig
    """The configuration the simulation runs (horizon, task, reward terms)."""
    scenario: Scenario
    """The scenario (vertiports, corridor network), for background agents' :class:`AgentContext`."""

    def reset(self, seed: int, day: int | Sequence[int] = 0) -> Frame:
        """Start episode(s) of traffic day ``day`` (one episode per day of a sequence, where the backend
        batches) under run seed ``seed``; return the first frame (``outcome`` None)."""
        ...

    def step(self, actions: np.ndarray, reroutes: Mapping[int, Reroute] | None = None) -> Frame:
        """Apply one action per live row of the last frame (ints 0..6, -1 = none given = no_action) and
        optional reroutes keyed by live row; advance one decision interval; return the next frame."""
        ...

    def flight_ids(self, episode: int = 0) -> list[str]:
        """Every flight id scheduled in ``episode`` (the PettingZoo ``possible_agents``)."""
        ...

    def close(self) -> None:
        """Release what the backend holds (sessions, processes); safe to call twice."""
        ...


class LocalBackend:
    """The core in-process: one :class:`Simulation` holding every episode of a reset in one set of arrays."""

    def __init__(self, config: SimConfig, scenario: Scenario | None = None) -> None:
        self.config = config
        self.scenario = scenario if scenario is not None else load_scenario(config.scenario)
        self.sim: Simulation | None = None
        self._live = np.zeros(0, dtype=np.int64)  # slots of the last frame's live rows
        self.obs_dim = observation_layout(self.scenario.n_vertiports).dim  # 128 on nyc
        self._last_obs = np.zeros((0, self.obs_dim), np.float32)

    # ------------------------------------------------------------------ protocol
    def reset(self, seed: int, day: int | Sequence[int] = 0) -> Frame:
        days = [int(day)] if isinstance(day, int | np.integer) else [int(d) for d in day]
        if not days:
            raise EnvError("reset needs at least one traffic day")
        episodes = [EpisodeSpec(int(seed), d) for d in days]
        if self.sim is None:
            self.sim = Simulation(self.config, self.scenario, episodes)
        else:
            self.sim.reset(episodes)
        self._slot_key = np.empty(0, dtype=object)
        self._slot_flight = np.empty(0, dtype=object)
        self._sync_slots()
        spawned = self.sim.state.active.copy()
        self._name_flights(np.flatnonzero(spawned))
        return self._frame(None, spawned)

    def step(self, actions: np.ndarray, reroutes: Mapping[int, Reroute] | None = None) -> Frame:
        sim = self._require()
        prev = self._live
        a = np.asarray(actions)
        if a.shape != prev.shape:
            raise EnvError(f"expected {len(prev)} actions, one per live row of the last frame, got shape {a.shape}")
        if sim.done.all():
            raise EnvError("every episode of this backend is over; call reset()")
        full = np.full(sim.state.n, UNSET, dtype=np.int64)
        full[prev] = a
        rr = {int(prev[i]): r for i, r in reroutes.items()} if reroutes else None
        res = sim.step(full, rr)
        self._sync_slots()
        term = res.terminal[prev]
        obs_all = sim.observe()
        next_obs = obs_all[prev]
        ended = np.flatnonzero(term >= 0)
        if len(ended):
            es = prev[ended]
            rows = sim.observe_slots(es)
            # with a turnaround shorter than a decision interval the slot may already fly its next flight:
            # its last observation before the step is the best final observation left
            again = res.spawned[es]
            if again.any():
                rows[again] = self._last_obs[ended[again]]
            next_obs[ended] = rows
        outcome = Outcome(reward=res.reward[prev], terms=res.terms[prev], terminal=term, next_obs=next_obs)
        self._name_flights(np.flatnonzero(res.spawned))
        return self._frame(outcome, res.spawned)

    def flight_ids(self, episode: int = 0) -> list[str]:
        sim = self._require()
        lo, hi = sim.flight_offsets[episode], sim.flight_offsets[episode + 1]
        fl = sim.flights
        return [f"{aircraft_id(int(a))}.{int(g)}" for a, g in zip(fl.aircraft[lo:hi], fl.leg[lo:hi], strict=True)]

    def close(self) -> None:
        self.sim = None

    # ------------------------------------------------------------------ helpers
    @property
    def n_episodes(self) -> int:
        return 0 if self.sim is None else self.sim.n_episodes

    def _require(self) -> Simulation:
        if self.sim is None:
            raise EnvError("the backend has not been reset (or was closed); call reset() first")
        return self.sim

    def _sync_slots(self) -> None:
        """Per-slot id tables, grown when the stack created aircraft."""
        sim = self.sim
        n0, n = len(self._slot_key), sim.state.n
        if n > n0:
            keys = np.array([slot_key(sim, s) for s in range(n0, n)], dtype=object)
            self._slot_key = np.concatenate([self._slot_key, keys])
            self._slot_flight = np.concatenate([self._slot_flight, np.full(n - n0, None, dtype=object)])

    def _name_flights(self, slots: np.ndarray) -> None:
        for s in slots:
            self._slot_flight[s] = self.sim.flight_id(int(s))

    def _frame(self, outcome: Outcome | None, spawned: np.ndarray) -> Frame:
        sim = self.sim
        st = sim.state
        live = sim.active_slots
        obs = sim.observe()[live]
        batch = ObservationBatch(
            step=sim.k,
            t=sim.t,
            ids=self._slot_key[live].tolist(),
            flights=self._slot_flight[live].tolist(),
            obs=obs,
            xy=np.stack([st.x[live], st.y[live]], axis=1),
            destination=st.destination[live],
            origin=st.origin[live],
            target=st.target[live],
        )
        self._live = live
        self._last_obs = obs
        return Frame(live=batch, episode=st.ep[live], new=spawned[live], done=sim.done.copy(), outcome=outcome)
