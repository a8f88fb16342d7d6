"""An in-process stand-in for the zenoh server: run a core episode and yield the samples it would publish.

``synthetic_episode(cfg, seed=..., day=...)`` yields ``(key, payload, sim_time_s)`` in the order and
shape of ``sim_server.server.SimServer`` — the reset event, the spawn events and a clock at the start,
then for every step k:

1. ``stack`` events of the commands applied at k (scripted with ``stack={k: [...]}``),
2. the ``Frame`` of step k on ``frame`` (built by the server's own ``sim_server.frames.FrameBuilder``,
   rows owned by the synthetic host), per-aircraft states if asked, the ``Clock``,
3. an ``agent_switch`` event when the host switches (``swaps``), the host's ``ActionBatch`` on
   ``actions/<host>``, a ``fallback`` event for the aircraft it failed to answer (``fallbacks``),
4. the ``ActionBatch(host="server")`` of the actions applied to every flying aircraft on ``applied``,
5. the core steps; the ``terminal`` events (the server's data: the whole flight record) and ``spawn``
   events of the step follow,

and at the end of the window a clock and the ``info`` event ``{what: "window_end", ...}``.

Every message is built as the server builds it: frames by ``sim_server.frames``, events, clocks and
``applied`` batches by ``sim_server.events`` (the server's own builders), so the two cannot drift apart.
:func:`frame_builder` and :func:`core_actions` are what ``aamcm verify`` re-simulates with. The tests use this
module to make recordings without zenoh; :class:`SyntheticPolicy` exercises every action kind, reroutes included.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from protocol import keys as K
from protocol.codec import encode
from protocol.messages import Action, ActionBatch, Event, Frame, Reroute
from sim_server import events
from sim_server.core.actions import UNSET
from sim_server.core.actions import Reroute as CoreReroute
from sim_server.core.config import SimConfig
from sim_server.core.simulation import EpisodeSpec, Simulation

EPISODE = 1
"""The episode number of the synthetic episode (a server numbers its episodes from 1)."""
SESSION = "synthetic"
"""The ``server_session`` of the synthetic episode's reset data."""


# ================================================================================ builders (pure)


def frame_builder(sim: Simulation, *, routes: bool = True):
    """The server's own frame builder (:class:`sim_server.frames.FrameBuilder`) for ``sim``."""
    from sim_server.frames import FrameBuilder

    return FrameBuilder(sim, routes=routes)


def frame_from_sim(sim: Simulation, *, owners: Sequence[str] | None = None, routes: bool = True,
                   builder=None) -> Frame:
    """The ``Frame`` of the current step of ``sim`` exactly as the server builds it (pass the same
    ``builder`` from step to step: it caches flight names and geodetic routes, as the server's does)."""
    b = builder if builder is not None else frame_builder(sim, routes=routes)
    frame, _ = b.build(list(owners) if owners is not None else None)
    return frame


def hazard_list(sim: Simulation, episode: int = 0) -> list[dict[str, Any]]:
    """The hazards of ``episode`` now: ``[{kind, lat, lon, sigma_m}]``."""
    from sim_server.core.hazards import KIND_NAMES

    hz = sim.hazards
    out = []
    for h in np.flatnonzero(hz.on[episode]):
        la, lo = sim.scenario.projection.to_latlon(hz.xy[episode, h, 0], hz.xy[episode, h, 1])
        out.append({"kind": KIND_NAMES[int(hz.kind[episode, h])], "lat": float(la), "lon": float(lo),
                    "sigma_m": float(hz.sigma[episode, h])})
    return out


def core_actions(sim: Simulation, batch: ActionBatch) -> tuple[np.ndarray, dict[int, CoreReroute]]:
    """The core's ``step(actions, reroutes)`` arguments for an applied batch, converted as the server
    converts them (:func:`sim_server.frames.core_reroute`). Unknown aircraft or vertiport: KeyError."""
    from sim_server.frames import core_reroute

    actions = np.full(sim.state.n, UNSET, dtype=np.int64)
    reroutes: dict[int, CoreReroute] = {}
    for a in batch.actions:
        s = sim.slot_of(a.acid)
        if a.action is not None:
            actions[s] = int(a.action)
        if a.reroute is not None:
            reroutes[s] = core_reroute(sim.scenario, a.reroute)
    return actions, reroutes


# ================================================================================ synthetic policy


@dataclass
class SyntheticPolicy:
    """A seeded random agent that exercises every action kind: turns, ``use_route``, ``no_action``,
    nothing, and occasional reroutes (to a random vertiport through one network node)."""

    seed: int = 0
    p_turn: float = 0.04
    p_use_route: float = 0.03
    p_no_action: float = 0.3
    p_reroute: float = 0.004
    rng: np.random.Generator = field(init=False)

    def __post_init__(self) -> None:
        self.rng = np.random.default_rng(self.seed)

    def act(self, sim: Simulation, acids: Sequence[str], step: int, host: str) -> list[Action]:
        out = []
        sc = sim.scenario
        for acid in acids:
            u = self.rng.random()
            a: int | None = None
            rr = None
            if u < self.p_turn:
                a = int(self.rng.integers(0, 5))
            elif u < self.p_turn + self.p_use_route:
                a = 6
            elif u < self.p_turn + self.p_use_route + self.p_no_action:
                a = 5
            elif u < self.p_turn + self.p_use_route + self.p_no_action + self.p_reroute:
                vp = sc.vertiport_ids[int(self.rng.integers(0, sc.n_vertiports))]
                node = int(self.rng.integers(0, len(sc.node_ids)))
                la, lo = sc.projection.to_latlon(sc.node_xy[node, 0], sc.node_xy[node, 1])
                rr = Reroute(vp, [(float(la), float(lo))])
            out.append(Action(acid, step, a, rr, host))
        return out


# ================================================================================ the episode


def synthetic_episode(
    config: SimConfig,
    *,
    seed: int = 0,
    day: int = 0,
    sim_id: str = "syn",
    prefix: str = K.PREFIX,
    host: str = "synthetic",
    agent_kind: str = "synthetic",
    policy: SyntheticPolicy | None = None,
    stack: Mapping[int, Sequence[str]] | None = None,
    swaps: Mapping[int, str] | None = None,
    fallbacks: Mapping[int, Sequence[str]] | None = None,
    max_steps: int | None = None,
    states: bool = False,
    scenario=None,
) -> Iterator[tuple[str, bytes, float]]:
    """Run one episode of the core and yield ``(key, payload, sim_time_s)`` as the server publishes them.

    ``stack``: step -> stack commands applied at that step (a ``stack`` event each). ``swaps``: step ->
    new agent kind of the host (an ``agent_switch`` event, as the agent host sends it). ``fallbacks``:
    step -> aircraft whose action does not arrive in time at that step (a ``fallback`` event, reason
    ``timeout``; the server's ``no_action`` fallback flies them). ``states``: also publish per-aircraft
    states. ``max_steps``: stop after this many steps (no end-of-window event).
    """
    keys = K.Keys(sim_id, prefix=prefix)
    sim = Simulation(config, scenario, [EpisodeSpec(seed, day)])
    fb = frame_builder(sim)
    policy = policy or SyntheticPolicy(seed)
    stack = stack or {}
    swaps = swaps or {}
    fallbacks = fallbacks or {}
    kind = agent_kind
    n_logged = 0

    def out(e: Event) -> tuple[str, bytes, float]:
        return keys.events(), encode(e, sim_id), e.t

    def clock() -> tuple[str, bytes, float]:
        return keys.clock(), encode(events.clock(sim, "lockstep", False), sim_id), sim.t

    yield out(events.reset_event(sim, episode=EPISODE, server_session=SESSION))
    for e in events.spawn_events(sim, sim.active_slots, fb.flight_name):
        yield out(e)
    yield clock()
    yield out(events.claim_event(sim, host, kind, ["*"], list(dict.fromkeys(sim.acids)), {}))
    horizon = sim.horizon_k if max_steps is None else min(sim.horizon_k, max_steps)
    while not sim.done.all() and sim.k < horizon:
        k = sim.k
        for cmd in stack.get(k, ()):  # commands that arrive before the step is published
            r = sim.stack(cmd)
            yield out(events.stack_event(sim, cmd, r.ok, r.message))
            if r.ok:
                sim.invalidate_observation()
        fr, slots = fb.build()
        fr.owners = [host] * len(fr.acids)
        fr.episode = EPISODE
        yield keys.frame(), encode(fr, sim_id, check=False), fr.t
        if states:
            for i in range(len(fr.acids)):
                yield keys.state(fr.acids[i]), encode(fr.state(i), sim_id, check=False), fr.t
        yield clock()
        if k in swaps:  # the host switches at a step boundary and says so; the server passes it on
            new = swaps[k]
            sw = events.event(sim, "agent_switch", host=host, **{"from": kind, "to": new, "aircraft": list(fr.acids)})
            yield keys.host_events(host), encode(sw, sim_id), sw.t
            yield out(events.relayed_event(sw, host))
            kind = new
        dropped = set(fallbacks.get(k, ())) & set(fr.acids)
        agent = [a for a in policy.act(sim, fr.acids, k, host) if a.acid not in dropped]
        yield keys.actions(host), encode(ActionBatch(host, k, agent, fr.t), sim_id), fr.t
        if dropped:
            yield out(events.fallback_event(sim, "timeout", host, "no_action", sorted(dropped), EPISODE))
        given = {a.acid: a for a in agent}
        flying = [acid for i, acid in enumerate(fr.acids) if sim.state.active[int(slots[i])]]
        chosen = [given.get(acid) for acid in flying]
        batch = events.applied_batch(k, sim.t, flying, [a.action if a else None for a in chosen],
                                     [a.reroute if a else None for a in chosen])
        yield keys.applied(), encode(batch, sim_id, check=False), float(sim.t)
        acts, rr = core_actions(sim, batch)
        res = sim.step(acts, rr)
        for e in events.terminal_events(sim, n_logged):
            yield out(e)
        n_logged = len(sim.log)
        for e in events.spawn_events(sim, np.flatnonzero(res.spawned), fb.flight_name):
            yield out(e)
    if sim.done.all():
        yield clock()
        yield out(events.end_event(sim, "window_end", counters={}, hosts={}))
