"""What the sim server says about its episode, built in one place: every :class:`~protocol.Event` it publishes on
``events`` (docs/protocol.md#events), its :class:`~protocol.Clock` and the ``applied`` batch.

Each builder is a pure function of the simulation (and of the few facts only the server knows: the episode
number, its session, who claimed what); it returns the message, the caller publishes it.
:class:`sim_server.server.SimServer` publishes what these return, and :mod:`sim_server.recording.synthetic`
(recordings made without zenoh, for the tests) yields the same, so a recording of the server and a synthetic
one cannot drift apart in what an event holds. An event's ``step`` and ``t`` are the simulation's now.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from itertools import repeat
from typing import Any

import numpy as np

import sim_server
from protocol.messages import Action, ActionBatch, Clock, Event, Reroute
from sim_server.core.kernel import NUMERICS
from sim_server.core.metrics import flight_records
from sim_server.core.simulation import Simulation
from sim_server.core.terminal import TERMINAL_STATES
from sim_server.core.vehicles import TYPE_NAMES

SERVER_HOST = "server"
"""``host`` of the ``applied`` batches: the actions the server applied, whoever chose them."""

END_WHATS = ("window_end", "stopped")
"""``what`` of the ``info`` event that ends an episode (its last event)."""

_AT_VERTIPORT = frozenset(TERMINAL_STATES[:3])
"""Terminal states that end at a vertiport (the event names it)."""


def event(sim: Simulation, kind: str, acid: str | None = None, /, **data: Any) -> Event:
    """An event of ``kind`` stamped with the simulation's step and time (``data`` may hold a ``kind`` of its own)."""
    return Event(kind, int(sim.k), float(sim.t), acid, data)


def reset_data(sim: Simulation, *, scenario: str | None = None, episode: int = 1,
               server_session: str = "") -> dict[str, Any]:
    """``data`` of the ``reset`` event (also ``info``'s reset facts): ``{config, seed, day, task, scenario,
    energy, plugins, version, numerics, episode, server_session}``, everything ``aamcm verify`` needs to
    re-simulate. ``scenario``: the reference the server was given (default: the config's)."""
    cfg = sim.config
    e = sim.episodes[0]
    return {
        "config": cfg.to_dict(),
        "seed": int(e.seed),
        "day": int(e.day),
        "task": cfg.task,
        "scenario": scenario or cfg.scenario,
        "energy": list(cfg.energy.initial_kwh),
        "plugins": [p.name for p in sim.plugins],
        "version": sim_server.__version__,
        "numerics": NUMERICS,
        "episode": int(episode),
        "server_session": server_session,
    }


def reset_event(sim: Simulation, **kw: Any) -> Event:
    """The ``reset`` event that opens an episode (:func:`reset_data` for ``kw``)."""
    return event(sim, "reset", **reset_data(sim, **kw))


def spawn_events(sim: Simulation, slots: Iterable[int], flight_name: Callable[[int], str]) -> list[Event]:
    """``spawn`` events of ``slots`` (flight, type, origin, destination, energy); ``flight_name``: the frame
    builder's (:meth:`sim_server.frames.FrameBuilder.flight_name`), so that events and frames name flights alike."""
    st = sim.state
    vids = sim.scenario.vertiport_ids
    return [event(sim, "spawn", sim.acids[s], flight=flight_name(s), type=TYPE_NAMES[int(st.vtype[s])],
                  origin=vids[int(st.origin[s])], destination=vids[int(st.destination[s])],
                  energy_kwh=float(st.energy[s]))
            for s in np.asarray(slots, dtype=np.int64).tolist()]


def terminal_events(sim: Simulation, start: int) -> list[Event]:
    """``terminal`` events of the flights logged from the ``start``-th on: ``state``, ``vertiport`` (for the
    states that end at one), ``lat``, ``lon`` and the whole flight record (reward, actions, times, P_c, ...)."""
    recs = flight_records(sim, start=start)
    if not recs:
        return []
    st = sim.state
    slots = np.array([sim.slot_of(r["aircraft"]) for r in recs], dtype=np.int64)
    lat, lon = sim.scenario.projection.to_latlon(st.x[slots], st.y[slots])  # one call for all of them
    return [event(sim, "terminal", r["aircraft"], state=r["terminal"],
                  vertiport=r["terminal_vertiport"] if r["terminal"] in _AT_VERTIPORT else None, lat=la, lon=lo, **r)
            for r, la, lo in zip(recs, np.atleast_1d(lat).tolist(), np.atleast_1d(lon).tolist(), strict=True)]


def stack_event(sim: Simulation, command: str, ok: bool, message: str) -> Event:
    """A stack command run on the core (after it ran), with its result."""
    return event(sim, "stack", command=command, ok=bool(ok), message=message)


def claim_event(sim: Simulation, host: str, kind: str, patterns: Sequence[str], aircraft: Sequence[str],
                taken: Mapping[str, Sequence[str]]) -> Event:
    """Host ``host`` (agent ``kind``) claimed ``patterns``: it now owns ``aircraft``, ``taken`` from other hosts."""
    return event(sim, "claim", host=host, kind=kind, patterns=list(patterns), aircraft=list(aircraft),
                 taken={h: list(v) for h, v in taken.items()})


def release_event(sim: Simulation, host: str, aircraft: Sequence[str], why: str, by: str | None = None) -> Event:
    """Host ``host`` no longer owns ``aircraft``: ``why`` is ``request``, ``host_lost`` or ``claimed_by_other``
    (``by`` that host)."""
    extra = {"by": by} if by is not None else {}
    return event(sim, "release", host=host, aircraft=list(aircraft), why=why, **extra)


def fallback_event(sim: Simulation, reason: str, host: str, agent: str, aircraft: Sequence[str],
                   episode: int) -> Event:
    """The server flew ``aircraft`` of ``host`` with its fallback ``agent`` this step (``reason``: ``timeout``,
    ``rejected`` or ``host_lost``); ``acid`` is set when it is one aircraft."""
    return event(sim, "fallback", aircraft[0] if len(aircraft) == 1 else None, reason=reason, host=host, agent=agent,
                 aircraft=list(aircraft), episode=int(episode))


def error_event(sim: Simulation, reason: str, key: str, detail: str) -> Event:
    """A server-side failure while handling the message on ``key`` (``detail`` cut to 500 characters)."""
    return event(sim, "error", reason=reason, key=key, detail=detail[:500])


def relayed_event(ev: Event, host: str) -> Event:
    """A host's own event (``agent_switch``) as the server passes it on: ``host`` taken from the key it came on."""
    return Event(kind=ev.kind, step=ev.step, t=ev.t, acid=ev.acid, data=dict(ev.data, host=host))


def end_event(sim: Simulation, what: str, *, counters: Mapping[str, int],
              hosts: Mapping[str, Mapping[str, Any]]) -> Event:
    """The ``info`` event that ends an episode (``what``: one of :data:`END_WHATS`): whether the window is
    complete, the flights ended, the terminal states counted (at ``window_end``), the server's counters and
    what each host's messages became (``hosts``)."""
    counts = Counter(r["terminal"] for r in flight_records(sim)) if what == "window_end" else {}
    return event(sim, "info", what=what, complete=bool(sim.done.all()), flights=len(sim.log), terminal=dict(counts),
                 counters=dict(counters), hosts={h: dict(d) for h, d in hosts.items()})


def clock(sim: Simulation, mode: str, paused: bool) -> Clock:
    """The ``clock`` message now: step, sim time, stepping mode, held or not, aircraft airborne, wall time."""
    return Clock(step=int(sim.k), t=float(sim.t), mode=mode, paused=bool(paused), airborne=int(sim.state.active.sum()),
                 wall_time=time.time())


def applied_batch(step: int, t: float, acids: Sequence[str], actions: Iterable[int | None],
                  reroutes: Iterable[Reroute | None]) -> ActionBatch:
    """The ``applied`` batch of ``step``: per flying aircraft (``acids``, frame order) the action and the wire
    reroute the server applied (None: none), host ``server``."""
    items = list(map(Action, acids, repeat(int(step)), actions, reroutes, repeat(SERVER_HOST)))
    return ActionBatch(host=SERVER_HOST, step=int(step), t=float(t), actions=items)
