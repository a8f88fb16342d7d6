"""Driving agents in-process: build observation batches from the core, turn agent outputs into actions.

Used by the evaluation harness, the Gym adapter's background traffic, the sim server's fallback agents
(:func:`server_fallback`, passed in by ``aamcm sim``) and the equivalence tests; the agent host does the same
from zenoh messages, so both paths give the same actions for the same state.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Sequence

import numpy as np

from sim_server.core.actions import UNSET, Reroute
from sim_server.core.scenario import Scenario
from sim_server.core.simulation import Simulation

from .agents import make_agent
from .agents.base import Agent, AgentContext, AgentOutput, ObservationBatch


def slot_key(sim: Simulation, s: int) -> str:
    """A unique aircraft key: the aircraft id, suffixed with the episode in a batch."""
    return sim.acids[s] if sim.n_episodes == 1 else f"{sim.acids[s]}@{int(sim.state.ep[s])}"


# Per simulation: the slot keys and the flight id of every flight row, built once (the same strings as
# slot_key / Simulation.flight_id; rebuilt when the stack adds aircraft or a reset makes new flights).
_NAMES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _names(sim: Simulation) -> tuple[list[str], list[str]]:
    tag = (len(sim.acids), id(sim.flights), sim.n_episodes)
    hit = _NAMES.get(sim)
    if hit is None or hit[0] != tag:
        keys = [slot_key(sim, s) for s in range(len(sim.acids))]
        fl = sim.flights
        slot_of_row = (sim.flight_ep * sim.fleet + fl.aircraft).tolist()
        rows = [f"{sim.acids[s]}.{leg}" for s, leg in zip(slot_of_row, fl.leg.tolist(), strict=True)]
        hit = (tag, keys, rows)
        _NAMES[sim] = hit
    return hit[1], hit[2]


def observation_batch(sim: Simulation, slots: np.ndarray) -> ObservationBatch:
    st = sim.state
    keys, rows = _names(sim)
    acids = sim.acids
    slot_list = slots.tolist()
    return ObservationBatch(
        step=sim.k,
        t=sim.t,
        ids=[keys[s] for s in slot_list],
        flights=[rows[f] if f >= 0 else acids[s] for s, f in zip(slot_list, st.flight[slots].tolist(), strict=True)],
        obs=sim.observe()[slots],
        xy=np.stack([st.x[slots], st.y[slots]], axis=1),
        destination=st.destination[slots].copy(),
        origin=st.origin[slots].copy(),
        target=st.target[slots].copy(),
    )


def merge_output(actions: np.ndarray, reroutes: dict[int, Reroute], slots: np.ndarray, out: AgentOutput) -> None:
    """Write an agent's output for ``slots`` into the sim-wide ``actions`` / ``reroutes``."""
    a = np.asarray(out.actions)
    if a.shape != (len(slots),):
        raise ValueError(f"agent returned {a.shape} actions for {len(slots)} aircraft")
    actions[slots] = a
    for i, r in out.reroutes.items():
        reroutes[int(slots[i])] = r


class InProcessAgent:
    """An agent flying aircraft of a simulation in this process: the sim server's ``FallbackAgent``."""

    def __init__(self, agent: Agent) -> None:
        self.agent = agent

    def reset(self) -> None:
        self.agent.reset()

    def on_spawn(self, ids: Sequence[str]) -> None:
        self.agent.on_spawn(ids)

    def fly(self, sim: Simulation, slots: np.ndarray, actions: np.ndarray, reroutes: dict[int, Reroute]) -> None:
        """Write the agent's actions for ``slots`` into the sim-wide ``actions`` and its reroutes into ``reroutes``."""
        merge_output(actions, reroutes, slots, self.agent.act(observation_batch(sim, slots)))


def server_fallback(kind: str, scenario: Scenario, task: str) -> InProcessAgent:
    """The sim server's fallback agent of ``kind[:checkpoint]`` (``sim_server.server.FallbackFactory``);
    ConfigError for an unknown kind."""
    return InProcessAgent(make_agent(kind, AgentContext(scenario, task)))


def run_local(sim: Simulation, agent: Agent, on_step: Callable[[Simulation], None] | None = None) -> None:
    """Fly every episode of ``sim`` to the end of its window with ``agent`` controlling every aircraft."""
    agent.reset()
    spawned = sim.state.active.copy()
    while not sim.done.all():
        st = sim.state
        if spawned.any():
            agent.on_spawn([slot_key(sim, int(s)) for s in np.flatnonzero(spawned)])
        actions = np.full(st.n, UNSET, dtype=np.int64)
        reroutes: dict[int, Reroute] = {}
        slots = sim.active_slots
        if len(slots):
            merge_output(actions, reroutes, slots, agent.act(observation_batch(sim, slots)))
        res = sim.step(actions, reroutes)
        spawned = res.spawned
        if on_step is not None:
            on_step(sim)
