"""The simulator process: the pure core (:mod:`sim_server.core`) behind zenoh (docs/protocol.md).

One thread owns the simulation. zenoh callbacks only put ``(what, key, payload)`` on an inbox queue, so
every message, control query and liveliness change is handled in order by the main loop, between or
during steps, and a bad message can only ever be counted and reported, never raise into zenoh or the
core. For each decision step k the loop

1. publishes the events raised while advancing to k, the :class:`~protocol.Frame` of k (always), each
   aircraft's :class:`~protocol.OwnshipState` (only to keys someone subscribes to: publisher matching
   status) and the :class:`~protocol.Clock`; the frame names each row's owner for this step;
2. collects actions stamped k from the owners (``host/<host>/actions`` and ``host/<host>/ac/<acid>/action``:
   the host is the one of the key, never the payload's word alone), per mode:
   ``lockstep`` waits until every aircraft owned by a live host has answered or ``lockstep_timeout``
   passed, ``fast`` takes what has arrived, ``realtime`` takes what arrives until the step's wall-clock
   deadline;
3. fills the gaps with each aircraft's fallback (``no_action`` or an agent kind the server runs itself),
   publishes what it applies on ``applied`` (an ActionBatch of host ``server``), and steps the core;
4. publishes the step's :class:`~protocol.Outcome` (rewards, reward terms, terminal states, final
   observations) on ``outcome``, only while someone subscribes to it (publisher matching status).
"""

from __future__ import annotations

import json
import logging
import math
import queue
import secrets
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from itertools import compress, repeat
from operator import attrgetter
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import zenoh

from protocol import (
    Action,
    ControlReply,
    ErrorCounter,
    Event,
    Keys,
    ProtocolError,
    encode,
    is_id,
)
from protocol.keys import SERVER_HOST_VERBS
from protocol.zenoh_config import BLOCK, make_config
from sim_server import events
from sim_server.control import open_session
from sim_server.control_verbs import ControlVerbs
from sim_server.core.actions import UNSET, Reroute
from sim_server.core.errors import ConfigError
from sim_server.core.metrics import flight_records
from sim_server.core.scenario import Scenario, load_scenario
from sim_server.core.simulation import EpisodeSpec, Simulation
from sim_server.episode import build_config, check_schedule, check_seed_day, scenario_ref
from sim_server.frames import FrameBuilder, before_step, core_reroute, frame_states, step_outcome, wire_reroute
from sim_server.inbound import InboundMessages
from sim_server.ownership import Ownership
from sim_server.summary import results_document, terminal_table

log = logging.getLogger(__name__)

MODES = ("lockstep", "fast", "realtime")
NO_ACTION_FALLBACK = "no_action"


class FallbackAgent(Protocol):
    """An agent the server runs itself for the aircraft that got no action (``--fallback``, a claim's fallback).

    The server knows only this interface; the agents themselves are above it (``agent_client``), and the command
    line that starts the server passes a :data:`FallbackFactory` in (``aamcm sim``)."""

    def reset(self) -> None: ...

    def on_spawn(self, ids: Sequence[str]) -> None: ...

    def fly(self, sim: Simulation, slots: np.ndarray, actions: np.ndarray, reroutes: dict[int, Reroute]) -> None:
        """Write the actions for ``slots`` into the sim-wide ``actions`` and their reroutes into ``reroutes``."""
        ...


FallbackFactory = Callable[[str, Scenario, str], FallbackAgent]
"""``(kind, scenario, task) -> agent``; raises ConfigError for a kind it does not know."""


@dataclass
class ServerOptions:
    """Everything ``aamcm sim`` can set; see ``sim_server.cli.sim`` for the flags."""

    sim_id: str
    listen: list[str] = field(default_factory=list)
    connect: list[str] = field(default_factory=list)
    zenoh_mode: str | None = "peer"
    zenoh_config: str | None = None
    prefix: str = "aamcm"
    mode: str = "lockstep"
    speed: float = 1.0
    task: str = "T3"
    seed: int = 0
    day: int = 0
    energy: tuple[float, float] | None = None
    scenario: str = "nyc"
    placement: str = "busiest"
    window_h: float | None = None
    fleet: int | None = None
    lockstep_timeout: float = 2.0
    fallback: str = NO_ACTION_FALLBACK
    exit_at_end: bool = False
    results: str | None = None
    flights: str | None = None
    start_paused: bool = False
    wait_hosts: int = 0
    wait_hosts_timeout: float = 60.0
    """How long ``wait_hosts`` waits [s]; 0: for ever."""
    per_aircraft: bool = True
    routes: bool = True
    record: str | None = None
    summary: bool = True
    health_file: str | None = None
    """Touched about once a second while the server runs (a container healthcheck reads its age)."""
    connect_timeout: float = 30.0
    """How long to retry an endpoint (a router) that is not up yet [s]."""
    zero_population: bool = False  # T5 over the zero-population raster (docs/ground_risk.md)

    def check(self) -> None:
        if self.mode not in MODES:
            raise ConfigError(f"mode must be one of {', '.join(MODES)}, not {self.mode!r}")
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise ConfigError(f"speed must be a positive number, not {self.speed}")
        if not (math.isfinite(self.lockstep_timeout) and self.lockstep_timeout > 0):
            raise ConfigError(f"lockstep timeout must be > 0 s, not {self.lockstep_timeout}")
        if self.wait_hosts < 0:
            raise ConfigError(f"wait-hosts must be >= 0, not {self.wait_hosts}")
        if not (math.isfinite(self.wait_hosts_timeout) and self.wait_hosts_timeout >= 0):
            raise ConfigError(f"wait-hosts timeout must be >= 0 s (0: for ever), not {self.wait_hosts_timeout}")
        check_seed_day(self.seed, self.day)


class _Recorder:
    """Every message the server publishes and receives, into ``sim_server.recording.Recorder`` (MCAP). A
    failing recording (disk full) is logged and stops; it never stops the server."""

    def __init__(self, path: str, sim: str, prefix: str) -> None:
        try:
            from sim_server.recording import Recorder
        except ImportError:
            raise ConfigError("recording not available in this build") from None
        self._rec = Recorder(path, sim=sim, prefix=prefix)
        self.failed = False

    def __call__(self, key: str, payload: bytes, sim_t: float, wall_t: float) -> None:
        if self.failed:
            return
        try:
            self._rec.write(key, payload, float(sim_t), float(wall_t))
        except Exception as e:
            self.failed = True
            log.error("recording stopped: %s", e)

    def presence(self, key: str, alive: bool) -> None:
        if not self.failed:
            try:
                self._rec.write_presence(key, alive)
            except Exception as e:
                self.failed = True
                log.error("recording stopped: %s", e)

    def close(self) -> None:
        try:
            self._rec.close()
        except Exception as e:
            log.error("closing the recording: %s", e)


class SimServer(InboundMessages, ControlVerbs):
    """The zenoh shell around one :class:`Simulation`. ``run()`` blocks until stopped; returns 0."""

    def __init__(self, opts: ServerOptions, *, out: Callable[[str], None] | None = None,
                 fallback_agents: FallbackFactory | None = None) -> None:
        opts.check()
        opts.scenario = scenario_ref(opts.scenario)
        self.opts = opts
        self.sim_id = opts.sim_id
        self.keys = Keys(opts.sim_id, prefix=opts.prefix)
        self._base = self.keys.base
        self.mode = opts.mode
        self.out = out or (lambda s: print(s, flush=True))
        self.errors = ErrorCounter()
        self.counters: Counter[str] = Counter()
        self.host_errors: dict[str, ErrorCounter] = {}  # rejections of each host's messages, reported to it
        self.host_counters: dict[str, Counter[str]] = {}  # actions accepted / late per host
        self.server_session = secrets.token_hex(8)  # tells a restarted server's episodes from a reset's
        self._deadline_s = opts.lockstep_timeout  # the collection deadline of the open step [s]
        self._late_steps: dict[str, int] = {}  # host -> steps it missed the deadline in (warnings are throttled)
        self._health_t = 0.0
        self.ownership = Ownership()
        self.alive: set[str] = set()
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        self.paused = opts.start_paused
        self._stop = False
        self._make_fallback = fallback_agents  # None: this server runs no agents (only no_action)
        self._fallback_agents: dict[str, FallbackAgent] = {}
        self._step_requests: list[list] = []  # [steps left, query]
        self._held_queries: list = []  # pause requests answered once the open step is done
        self._subscribes: dict[str, str] = {}  # host -> "frame" | "states"
        self._kinds_seen: list[str] = []
        self._recorder = _Recorder(opts.record, opts.sim_id, opts.prefix) if opts.record else None
        self._session: zenoh.Session | None = None
        self._state_pubs: dict[str, Any] = {}
        self._state_matching: set[str] = set()
        self._open: int | None = None  # step whose actions are being collected
        self.episode = 0
        self._owner_k: dict[str, str | None] = {}
        self._owners_key: tuple | None = None  # what the per-slot owner table was computed for
        self._owner_rows = np.zeros(0, dtype=np.int64)
        self._rows_of_host: dict[str, list[str]] = {}
        self._hosts_k: list[str] = []
        self._expect: set[str] = set()
        self._answered: set[str] = set()
        self._pending: dict[str, Action] = {}
        self._missing = 0
        self._deferred: np.ndarray | None = None  # slots spawned by the last step, events not yet published
        self._new_episode(build_config(opts.task, scenario=opts.scenario, energy=opts.energy,
                                       placement=opts.placement, window_h=opts.window_h, fleet=opts.fleet,
                                       zero_population=opts.zero_population),
                          load_scenario(opts.scenario), opts.seed, opts.day, publish=False)
        self.fallback_agent(opts.fallback)  # fail early on a bad --fallback

    # ================================================================== episode
    def _new_episode(self, config, scenario: Scenario, seed: int, day: int, *, publish: bool = True) -> None:
        check_seed_day(seed, day)
        sim = Simulation(config, scenario, [EpisodeSpec(int(seed), int(day))])
        check_schedule(sim, seed=int(seed), day=int(day))  # before anything changes: a bad reset changes nothing
        if self._deferred is not None:
            self._flush_events()
        self._deferred = None
        if self._fallback_agents and (scenario is not self.scenario or config.task != self.config.task):
            self._fallback_agents.clear()  # they know the scenario and task: made again on first use
        self.config, self.scenario, self.seed, self.day = config, scenario, int(seed), int(day)
        self.sim = sim
        self.sim.control["hold"] = self.paused  # a reset keeps the server held (or running)
        self.frames = FrameBuilder(self.sim, routes=self.opts.routes)
        self.episode += 1
        # the episode's successful stack commands, for ``info`` (a viewer that joins later replays them)
        self.stack_applied: list[dict[str, Any]] = []
        self._open = None
        self._n_logged = 0
        self._ended = False
        self._results_written = False
        self._wall0 = time.perf_counter()
        self._rt_anchor: tuple[float, int] | None = None
        self._ff_until: float | None = None
        self._t_first: float | None = None  # wall clock of the first step's frame
        self._t_last: float | None = None  # ... and of the end of the window
        self._prev_open: tuple[int, float] | None = None
        self._timing: dict[str, list[float]] = {"step": [], "exchange": []}
        initial = [self.sim.acids[s] for s in self.sim.active_slots.tolist()]
        for a in self._fallback_agents.values():
            a.reset()
            a.on_spawn(initial)
        if publish:
            self._publish_reset()

    def reset_info(self) -> dict[str, Any]:
        """The ``reset`` event's data of the episode now (:func:`sim_server.events.reset_data`)."""
        return events.reset_data(self.sim, scenario=self.opts.scenario, episode=self.episode,
                                 server_session=self.server_session)

    def _publish_reset(self) -> None:
        self._publish_event(events.event(self.sim, "reset", **self.reset_info()))
        self._spawn_events(self.sim.active_slots)
        self._publish_clock()

    def fallback_agent(self, kind: str) -> FallbackAgent | None:
        """The server's own agent of ``kind`` (None for ``no_action``), created on first use."""
        if kind == NO_ACTION_FALLBACK:
            return None
        a = self._fallback_agents.get(kind)
        if a is None:
            if self._make_fallback is None:
                raise ConfigError(f"fallback {kind!r}: this server was started without agents; only "
                                  f"{NO_ACTION_FALLBACK} is available")
            a = self._make_fallback(kind, self.scenario, self.sim.config.task)
            a.reset()
            a.on_spawn([self.sim.acids[s] for s in self.sim.active_slots.tolist()])
            self._fallback_agents[kind] = a
        return a

    # ================================================================== zenoh plumbing
    def _declare(self, session: zenoh.Session) -> None:
        k = self.keys
        self._session = session
        self._decl: list[Any] = []
        pub = lambda key: session.declare_publisher(key, congestion_control=BLOCK)  # noqa: E731
        self.p_frame = pub(k.frame())
        self.p_clock = pub(k.clock())
        self.p_events = pub(k.events())
        self.p_applied = pub(k.applied())
        self.p_outcome = pub(k.outcome())
        self.p_errors = pub(k.errors())
        self._decl += [self.p_frame, self.p_clock, self.p_events, self.p_applied, self.p_outcome, self.p_errors]

        def enqueue(what: str) -> Callable[[zenoh.Sample], None]:
            def cb(sample: zenoh.Sample) -> None:
                try:
                    self.inbox.put((what, str(sample.key_expr), sample.payload.to_bytes(), time.time()))
                except Exception:  # never raise into zenoh
                    log.exception("inbox")
            return cb

        def on_query(query: zenoh.Query) -> None:
            try:
                p = query.payload
                self.inbox.put(("ctl", str(query.key_expr), p.to_bytes() if p is not None else b"", query))
            except Exception:
                log.exception("query inbox")

        def on_host(sample: zenoh.Sample) -> None:
            try:
                self.inbox.put(("live", str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT, time.time()))
            except Exception:
                log.exception("liveliness inbox")

        self._decl.append(session.declare_subscriber(k.all_action_batches(), enqueue("batch")))
        # per-aircraft actions come in bursts of up to one per aircraft: a worker drains the channel and hands
        # the main loop each burst as one item
        sub = session.declare_subscriber(k.all_actions(), zenoh.handlers.FifoChannel(1 << 16))
        self._decl.append(sub)
        threading.Thread(target=self._drain_actions, args=(sub,), daemon=True, name="actions").start()
        self._decl.append(session.declare_subscriber(k.all_host_events(), enqueue("event")))
        self._decl.append(session.declare_queryable(k.all_ctl(), on_query))
        for verb in SERVER_HOST_VERBS:  # claims and releases are asked on the host's own key
            self._decl.append(session.declare_queryable(k.all_host_ctl(verb), on_query))
        self._decl.append(session.liveliness().declare_subscriber(k.all_hosts(), on_host, history=True))
        self._decl.append(session.liveliness().declare_token(k.server_token()))

    def _drain_actions(self, sub) -> None:
        while True:
            try:
                first = sub.recv()
            except Exception:  # undeclared: the server is stopping
                return
            try:
                burst = [(str(first.key_expr), first.payload.to_bytes())]
                while len(burst) < 4096:
                    nxt = sub.try_recv()
                    if nxt is None:
                        break
                    burst.append((str(nxt.key_expr), nxt.payload.to_bytes()))
                self.inbox.put(("actions", burst, None, time.time()))
            except Exception:
                log.exception("per-aircraft actions")

    def _undeclare(self) -> None:
        for d in reversed(getattr(self, "_decl", [])):
            try:
                d.undeclare()
            except Exception:
                pass
        for pub, listener in self._state_pubs.values():
            for d in (listener, pub):
                try:
                    d.undeclare()
                except Exception:
                    pass
        self._state_pubs.clear()

    def _put(self, pub, payload: bytes) -> None:
        pub.put(payload)
        if self._recorder is not None:
            self._recorder(str(pub.key_expr), payload, self.sim.t, time.time())

    def _state_pub(self, acid: str):
        entry = self._state_pubs.get(acid)
        if entry is None:
            pub = self._session.declare_publisher(self.keys.state(acid), congestion_control=BLOCK)

            def on_match(status: zenoh.MatchingStatus, acid: str = acid) -> None:
                if status.matching:
                    self._state_matching.add(acid)
                else:
                    self._state_matching.discard(acid)

            listener = pub.declare_matching_listener(on_match)
            if pub.matching_status.matching:
                self._state_matching.add(acid)
            entry = self._state_pubs[acid] = (pub, listener)
        return entry[0]

    def _publish_event(self, ev: Event) -> None:
        """Publish an event built by :mod:`sim_server.events` (counted as ``events_<kind>``)."""
        try:
            payload = encode(ev, self.sim_id)
        except ProtocolError as e:
            log.error("event %s not encodable: %s", ev.kind, e)
            return
        self.counters[f"events_{ev.kind}"] += 1
        if self._session is not None:
            self._put(self.p_events, payload)

    def _publish_clock(self) -> None:
        if self._session is None:
            return
        self._put(self.p_clock, encode(events.clock(self.sim, self.mode, self.paused), self.sim_id, check=False))

    def host_of(self, key: str) -> str | None:
        """The host id of a key under ``<p>/<sim>/host/<host>/`` (None for any other key)."""
        head = self._base + "/host/"
        if not key.startswith(head):
            return None
        h = key[len(head):].partition("/")[0]
        return h if is_id(h) else None

    def _reject(self, err: ProtocolError, key: str) -> None:
        """Count a rejected message and report it on ``errors``. A message on a host's key is reported with that
        host's own count of the reason (throttled per host), so each host learns what happened to its own."""
        self.counters["rejected"] += 1
        rep = self.errors.record(err, key, step=self.sim.k, t=self.sim.t)
        host = self.host_of(key)
        if host is not None:
            rep = self.host_errors.setdefault(host, ErrorCounter()).record(err, key, step=self.sim.k, t=self.sim.t)
        log.debug("rejected on %s: %s", key, err)
        if rep is not None and self._session is not None:
            self._put(self.p_errors, encode(rep, self.sim_id))

    def _count_host(self, host: str, what: str, n: int = 1) -> None:
        c = self.host_counters.get(host)
        if c is None:
            c = self.host_counters[host] = Counter()
        c[what] += n

    # ================================================================== inbox
    def _pump(self, timeout: float) -> None:
        """Handle inbox items: wait up to ``timeout`` s for the first, then take whatever else is there."""
        if self.opts.health_file is not None:
            self._touch_health()
        try:
            item = self.inbox.get(timeout=timeout) if timeout > 0 else self.inbox.get_nowait()
        except queue.Empty:
            return
        while True:
            self._handle(item)
            try:
                item = self.inbox.get_nowait()
            except queue.Empty:
                return

    def _handle(self, item: tuple) -> None:
        what = item[0]
        try:
            if what == "stop":
                self._stop = True
            elif what == "live":
                self._on_liveliness(item[1], item[2])
            elif what == "ctl":
                self._record_in(item[1], item[2], time.time())
                self._on_query(item[1], item[2], item[3])
            elif what == "actions":
                for key, payload in item[1]:
                    self._record_in(key, payload, item[3])
                    try:
                        self._on_action(key, payload)
                    except Exception as e:
                        self.counters["internal_errors"] += 1
                        log.exception("handling an action on %s", key)
                        self._internal_error(key, e)
            else:
                self._record_in(item[1], item[2], item[3])
                if what == "batch":
                    self._on_batch(item[1], item[2])
                elif what == "event":
                    self._on_remote_event(item[1], item[2])
        except Exception as e:  # the server never dies of a message
            self.counters["internal_errors"] += 1
            log.exception("handling %s", what)
            self._internal_error(item[1] if len(item) > 1 and isinstance(item[1], str) else "", e)
            if what == "ctl":
                try:
                    self._reply(item[3], ControlReply(ok=False, error="internal error (see the server log)"))
                except Exception:
                    log.exception("replying to a failed query")

    def _touch_health(self) -> None:
        now = time.monotonic()
        if now - self._health_t < 1.0:
            return
        self._health_t = now
        try:
            with open(self.opts.health_file, "w") as f:
                f.write(f"{time.time():.3f} step {self.sim.k}\n")
        except OSError as e:  # a healthcheck that cannot be written must not stop the sim
            log.warning("health file %s: %s", self.opts.health_file, e)
            self.opts.health_file = None

    def _internal_error(self, key: str, e: BaseException) -> None:
        """A server-side failure while handling a message: an ``error`` event (for the recording)."""
        try:
            self._publish_event(events.error_event(self.sim, "internal", key, f"{type(e).__name__}: {e}"))
        except Exception:
            log.exception("error event")

    def _record_in(self, key: str, payload: bytes, wall: float) -> None:
        if self._recorder is not None:
            self._recorder(key, payload, self.sim.t, wall)

    # ---------------------------------------------------------------- actions
    def _slot_owners(self) -> np.ndarray:
        """Per slot, the index of its owner in ``self._hosts_k`` (-1: none); computed again only when the
        claims, the slots or the simulation change."""
        own, sim = self.ownership, self.sim
        key = (own.version, sim.state.n, id(sim))
        if self._owners_key != key:
            hosts = own.hosts
            index = {h: i for i, h in enumerate(hosts)}
            self._owner_of_slot = np.array([index.get(own.owner(a), -1) for a in sim.acids], dtype=np.int64)
            self._hosts_k = hosts
            self._host_names = np.array([*hosts, ""], dtype=object)  # index -1: "" (no owner)
            self._host_values = np.array([*hosts, None], dtype=object)
            self._owners_key = key
        return self._owner_of_slot

    def rows_of(self, host: str) -> list[str]:
        """The aircraft ``host`` owns at the open step, in the order of the frame's rows."""
        rows = self._rows_of_host.get(host)
        if rows is None:
            hosts = self._hosts_k
            if host in hosts:
                rows = list(compress(self._acids_k, (self._owner_rows == hosts.index(host)).tolist()))
            else:
                rows = []
            self._rows_of_host[host] = rows
        return rows

    def _publish_step(self) -> None:
        """Open step k: snapshot the owners, publish the frame, the subscribed states and the clock."""
        sim = self.sim
        frame, slots = self.frames.build()
        acids = frame.acids
        rows = self._slot_owners()[slots]  # owner (host index) of each row, -1 none
        frame.owners = self._host_names[rows].tolist()
        frame.episode = self.episode
        self._owner_k = dict(zip(acids, self._host_values[rows].tolist(), strict=True))
        self._owner_rows = rows
        self._rows_of_host: dict[str, list[str]] = {}
        self._slots_k = slots
        self._acids_k = acids
        alive = np.array([h in self.alive for h in self._hosts_k] + [False])
        self._expect = set(compress(acids, alive[rows].tolist()))
        self._answered: set[str] = set()
        self._missing = len(self._expect)
        self._pending: dict[str, Action] = {}
        self._rejected_k: list[str] = []
        self._host_lost_k: list[str] = []
        self._open = sim.k
        now = time.perf_counter()
        if self._prev_open is not None and self._prev_open[0] == sim.k - 1:
            self._timing["step"].append(now - self._prev_open[1])
        if self._t_first is None:
            self._t_first = now
        self._prev_open = (sim.k, now)
        self._t_open = now
        self._put(self.p_frame, encode(frame, self.sim_id, check=False))
        if self.opts.per_aircraft:
            for acid in set(acids).difference(self._state_pubs):
                self._state_pub(acid)
            matching = self._state_matching
            wanted = list(compress(range(len(acids)), map(matching.__contains__, acids)))
            if wanted:
                pubs = self._state_pubs
                for st in frame_states(frame, wanted):
                    self._put(pubs[st.acid][0], encode(st, self.sim_id, check=False))
        self._publish_clock()
        self._flush_events()

    def _collect(self) -> bool:
        """Wait for this step's actions as the mode says; False if the step was abandoned (reset, stop)."""
        ep = self.episode
        fast_forward = self._ff_until is not None and self.sim.t < self._ff_until
        if self.mode == "fast":
            self._pump(0)
        elif self.mode == "lockstep" or fast_forward:
            deadline = self._t_open + self.opts.lockstep_timeout
            self._deadline_s = self.opts.lockstep_timeout
            while self._missing > 0 and not self._stop and self.episode == ep:
                left = deadline - time.perf_counter()
                if left <= 0:
                    break
                self._pump(left)
            self._pump(0)
        else:  # realtime
            deadline = self._rt_deadline()
            self._deadline_s = self.sim.config.decision_dt_s / self.opts.speed  # one step of wall time
            while not self._stop and self.episode == ep:
                left = deadline - time.perf_counter()
                if left <= 0:
                    break
                self._pump(min(left, 0.1))
        if self._ff_until is not None and self.sim.t >= self._ff_until:
            self._ff_until = None
        return not self._stop and self.episode == ep

    def _rt_deadline(self) -> float:
        dt = self.sim.config.decision_dt_s / self.opts.speed
        now = time.perf_counter()
        if self._rt_anchor is None or now - (self._rt_anchor[0] + (self.sim.k - self._rt_anchor[1]) * dt) > 1.0:
            self._rt_anchor = (self._t_open, self.sim.k)  # (re)start the pacing here (start, resume, lag)
        w0, k0 = self._rt_anchor
        return w0 + (self.sim.k - k0 + 1) * dt

    def _apply_and_step(self) -> None:
        self._timing["exchange"].append(time.perf_counter() - self._t_open)
        sim = self.sim
        st = sim.state
        k = sim.k
        slots = self._slots_k
        acids = self._acids_k
        n = len(acids)
        actions = np.full(st.n, UNSET, dtype=np.int64)
        reroutes: dict[int, Any] = {}
        wire: dict[str, Any] = {}  # acid -> the wire reroute applied
        flying = st.active[slots]  # a row deleted by the stack during the step is skipped
        got = list(map(self._pending.get, acids))  # the Action of each row, or None
        has = np.fromiter(map(bool, got), dtype=bool, count=n) & flying
        if has.any():
            mine = has.tolist()
            taken = list(compress(got, mine))
            vals = np.array(list(map(attrgetter("action"), taken)), dtype=float)  # None -> nan
            actions[slots[has]] = np.where(np.isnan(vals), UNSET, vals).astype(np.int64)
            for acid, r in zip(compress(acids, mine), map(attrgetter("reroute"), taken), strict=True):
                if r is not None:  # rare: one per reroute
                    reroutes[self._slot_of_row(acid)] = core_reroute(self.scenario, r)
                    wire[acid] = r
        missing = ~has & flying
        timeouts: list[str] = []
        if missing.any():
            need = self._fallback_rows(missing)
            if need:
                for fb, s_arr in need.items():
                    own: dict[int, Reroute] = {}
                    self.fallback_agent(fb).fly(sim, s_arr, actions, own)
                    for slot, r in own.items():
                        # apply the recorded (wire) form, so that a re-simulation from `applied` is exact
                        w = wire[sim.acids[slot]] = wire_reroute(self.scenario, r)
                        reroutes[slot] = core_reroute(self.scenario, w)
            late = self._expect.difference(self._answered)
            if late:
                timeouts = [a for a in compress(acids, missing.tolist()) if a in late]
        self._report_fallbacks(timeouts)
        # what is applied, for recorders and the re-simulation check
        ids = list(compress(acids, flying.tolist()))
        a = actions[slots[flying]]
        vals = np.where(a == UNSET, None, a).tolist()
        rr = list(map(wire.get, ids)) if wire else repeat(None)
        self._put(self.p_applied, encode(events.applied_batch(k, sim.t, ids, vals, rr), self.sim_id, check=False))
        self._open = None
        before = before_step(sim, self.frames) if self._outcome_wanted() else None
        res = sim.step(actions, reroutes)
        self.counters["steps"] += 1
        if before is not None:
            self._put(self.p_outcome, encode(step_outcome(sim, res, before, self.episode), self.sim_id, check=False))
        self._after_step(res)

    def _slot_of_row(self, acid: str) -> int:
        return int(self._slots_k[self._acids_k.index(acid)])

    def _fallback_rows(self, missing: np.ndarray) -> dict[str, np.ndarray]:
        """The slots of the rows without an action (``missing``), by the fallback agent each gets (its
        owner's claim, or the server's default); ``no_action`` needs none."""
        default_fb = self.opts.fallback
        need: dict[str, list[np.ndarray]] = {}
        rows = self._owner_rows
        for h in np.unique(rows[missing]).tolist():
            c = self.ownership.claim_of(self._hosts_k[h]) if h >= 0 else None
            fb = c.fallback if c is not None and c.fallback else default_fb
            if fb != NO_ACTION_FALLBACK:
                need.setdefault(fb, []).append(self._slots_k[missing & (rows == h)])
        return {fb: np.sort(np.concatenate(parts)) for fb, parts in need.items()}

    def _outcome_wanted(self) -> bool:
        """Someone subscribes to ``outcome`` (a training env, a recorder): publish the step's Outcome."""
        try:
            return self._session is not None and bool(self.p_outcome.matching_status.matching)
        except Exception:  # pragma: no cover - a session going away
            return False

    def _report_fallbacks(self, timeouts: list[str]) -> None:
        for reason, acids in (("timeout", timeouts), ("rejected", self._rejected_k), ("host_lost", self._host_lost_k)):
            if not acids:
                continue
            self.counters[f"fallback_{reason}"] += len(acids)
            by_host: dict[str, list[str]] = {}
            for a in acids:
                by_host.setdefault(self._owner_k.get(a) or "", []).append(a)
            for host, group in by_host.items():
                c = self.ownership.claim_of(host)
                fb = c.fallback if c is not None and c.fallback else self.opts.fallback
                self._publish_event(events.fallback_event(self.sim, reason, host, fb, group, self.episode))
                if reason == "timeout":
                    n = self._late_steps[host] = self._late_steps.get(host, 0) + 1
                    if not n & (n - 1):  # 1st, 2nd, 4th, 8th, ... time: a slow host does not flood the log
                        log.warning("step %d: no action from host %s for %d aircraft within the %s deadline of %s "
                                    "(%d steps so far): fallback %s", self.sim.k, host, len(group), self.mode,
                                    _fmt_s(self._deadline_s), n, fb)

    def _after_step(self, res) -> None:
        sim = self.sim
        sp = np.flatnonzero(res.spawned)
        if len(sp):
            ids = [sim.acids[s] for s in sp.tolist()]
            for agent in self._fallback_agents.values():
                agent.on_spawn(ids)
        # the step's terminal and spawn events go out right after the next frame, while agents think
        self._deferred = sp if len(sp) or len(sim.log) > self._n_logged else None
        done = []
        for req in self._step_requests:
            req[0] -= 1
            if req[0] <= 0 or sim.done.all():
                done.append(req)
        if done:
            self._flush_events()
        for req in done:
            self._step_requests.remove(req)
            self._reply(req[1], ControlReply(ok=True, data={"done": bool(sim.done.all())}))

    def _flush_events(self) -> None:
        """Publish the terminal and spawn events of the last step (if not yet done)."""
        sp = self._deferred
        if sp is None:
            return
        self._deferred = None
        n = len(self.sim.log)
        if n > self._n_logged:
            for ev in events.terminal_events(self.sim, self._n_logged):
                self._publish_event(ev)
            self._n_logged = n
        if len(sp):
            self._spawn_events(sp)

    def _spawn_events(self, slots: np.ndarray) -> None:
        for ev in events.spawn_events(self.sim, slots, self.frames.flight_name):
            self._publish_event(ev)

    # ================================================================== main loop
    def _wait_for_hosts(self) -> None:
        n = self.opts.wait_hosts
        t_end = time.monotonic() + (self.opts.wait_hosts_timeout or math.inf)
        log.info("waiting for %d agent host(s)", n)
        self.out(f"aamcm sim {self.sim_id}: waiting for {n} agent host(s) to claim aircraft"
                 + (f" (at most {self.opts.wait_hosts_timeout:g} s)" if self.opts.wait_hosts_timeout else ""))
        while not self._stop:
            ready = [h for h in self.alive if self.ownership.claim_of(h) is not None]
            if len(ready) >= n:
                break
            if time.monotonic() > t_end:
                log.warning("only %d of %d agent hosts after %.0f s; starting anyway", len(ready), n,
                            self.opts.wait_hosts_timeout)
                break
            self._pump(0.05)
        # the hosts' subscriptions are declared before their claims; make sure ours see them
        flying = [self.sim.acids[s] for s in self.sim.active_slots.tolist()]
        for acid in flying:
            if self.opts.per_aircraft:
                self._state_pub(acid)
        t_end = time.monotonic() + 5.0
        while not self._stop and time.monotonic() < t_end:
            want_frame = "frame" in self._subscribes.values()
            state_hosts = {h for h, s in self._subscribes.items() if s == "states"}
            ok = not want_frame or self.p_frame.matching_status.matching
            if state_hosts and self.opts.per_aircraft:
                owned = [a for a in flying if self.ownership.owner(a) in state_hosts]
                ok = ok and all(a in self._state_matching for a in owned)
            if ok:
                break
            self._pump(0.02)

    def _loop(self) -> None:
        if self.opts.wait_hosts:
            self._wait_for_hosts()
        while not self._stop:
            sim = self.sim
            if self._deferred is not None and (sim.done.all() or self.paused):
                self._flush_events()
            if sim.done.all():
                if not self._ended:
                    self._end_of_window()
                    if self.opts.exit_at_end:
                        break
                self._pump(0.1)
                continue
            if self.paused and not self._step_requests:
                self._pump(0.1)
                continue
            self._pump(0)
            if self._stop or self.sim is not sim or sim.done.all() or (self.paused and not self._step_requests):
                continue
            self._publish_step()
            if self._collect():
                self._apply_and_step()
            else:
                self._open = None
            for q in self._held_queries:
                self._reply(q, ControlReply(ok=True, data={"paused": self.paused}))
            self._held_queries.clear()

    def run(self) -> int:
        """Open the session, serve until stopped (signal, ``--exit-at-end``), print the summary; 0."""
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, self._on_signal)
        o = self.opts

        def cfg() -> zenoh.Config:
            return make_config(mode=o.zenoh_mode, listen=o.listen, connect=o.connect, config_file=o.zenoh_config)

        t0 = time.perf_counter()
        where = ", ".join([f"listening on {', '.join(o.listen)}"] * bool(o.listen)
                          + [f"connected to {', '.join(o.connect)}"] * bool(o.connect)) or "zenoh config"
        with open_session(cfg, o.connect_timeout) as session:
            try:
                self._declare(session)
                self._publish_reset()
                self.out(f"aamcm sim {self.sim_id}: {self.mode}, task {self.sim.config.task}, seed {self.seed}, "
                         f"day {self.day}, {self.sim.fleet} aircraft, {where}")
                self._loop()
            finally:
                stopped = self._stop
                try:
                    if stopped and not self._ended:
                        self._final("stopped")
                finally:
                    self._abort_step_requests("server stopping")
                    self._drain_queries()
                    self._undeclare()
                    self._session = None
                    if self._recorder is not None:
                        self._recorder.close()
        log.info("server ran %.1f s", time.perf_counter() - t0)
        return 0

    def stop(self) -> None:
        """Ask the loop to stop (thread-safe)."""
        self.inbox.put(("stop",))

    def _on_signal(self, signum, frame) -> None:
        self._stop = True
        self.inbox.put(("stop",))

    def _drain_queries(self) -> None:
        while True:
            try:
                item = self.inbox.get_nowait()
            except queue.Empty:
                return
            if item[0] == "ctl":
                try:
                    self._reply(item[3], ControlReply(ok=False, error="server stopping"))
                except Exception:
                    pass

    # ================================================================== end of an episode
    def results(self, *, complete: bool) -> dict[str, Any]:
        records = flight_records(self.sim)
        for r in records:
            r["day"] = self.day
        label = "+".join(self._kinds_seen) or f"fallback:{self.opts.fallback}"
        return results_document(
            {label: records}, task=self.sim.config.task, days=1, energy_kwh=self.sim.config.energy.initial_kwh,
            seed=self.seed, wall_time_s=time.perf_counter() - self._wall0,
            extra={"mode": f"zenoh-{self.mode}", "scenario": self.reset_info()["scenario"], "sim": self.sim_id,
                   "day": self.day, "complete": complete, "steps": self.sim.k, "timing": self.timing(),
                   "counters": dict(self.counters), "errors": self.errors.snapshot(),
                   "config": self.sim.config.to_dict()})

    def summary(self, doc: dict[str, Any]) -> str:
        c = self.counters
        lines = [terminal_table(doc), "",
                 f"steps {self.sim.k} (t = {self.sim.t:.0f} s), flights {len(self.sim.log)}, "
                 f"airborne {int(self.sim.state.active.sum())}",
                 f"actions accepted {c['actions_accepted']}, late {c['actions_late']}, rejected {c['rejected']}; "
                 f"fallbacks: timeout {c['fallback_timeout']}, rejected {c['fallback_rejected']}, "
                 f"host lost {c['fallback_host_lost']}"]
        errs = self.errors.snapshot()
        lines.append("rejections by reason: " + (", ".join(f"{r} {n}" for r, n in sorted(errs.items())) or "none"))
        return "\n".join(lines)

    def _final(self, why: str) -> None:
        self._flush_events()
        complete = bool(self.sim.done.all())
        doc = self.results(complete=complete)
        if self.opts.summary:
            self.out(f"\n=== aamcm sim {self.sim_id}: {why} at step {self.sim.k} ===\n" + self.summary(doc))
        if not self._results_written:
            records = flight_records(self.sim, with_tracks=True) if self.opts.flights else None
            for path, obj in ((self.opts.results, doc), (self.opts.flights, records)):
                if path:
                    p = Path(path)
                    p.parent.mkdir(parents=True, exist_ok=True)
                    p.write_text(json.dumps(obj, indent=None if obj is records else 1))
                    self.out(f"wrote {p}")
            self._results_written = True
        if self._session is not None:
            per_host = {h: {k: d[k] for k in ("actions_accepted", "actions_late", "rejected") if k in d}
                        for h, d in self._host_details([]).items()}
            self._publish_event(events.end_event(self.sim, why, counters=self.counters, hosts=per_host))

    def timing(self) -> dict[str, Any]:
        """Wall-clock figures of this episode's steps [ms]: ``step`` is the period between two frames,
        ``exchange`` the time from publishing a frame to having the step's actions (waiting included)."""
        out: dict[str, Any] = {}
        for name, v in self._timing.items():
            if v:
                a = np.asarray(v) * 1e3
                out[f"{name}_ms"] = {"median": round(float(np.median(a)), 4), "p99": round(float(np.percentile(a, 99)),
                                                                                             4),
                                     "mean": round(float(a.mean()), 4), "n": len(a)}
        if self._t_first is not None:
            end = self._t_last if self._t_last is not None else time.perf_counter()
            out["episode_wall_s"] = round(end - self._t_first, 4)
        return out

    def _end_of_window(self) -> None:
        self._t_last = time.perf_counter()
        self._ended = True
        self._publish_clock()
        self._final("window_end")


def _fmt_s(seconds: float) -> str:
    """A duration for people: ``10 ms``, ``2.00 s``."""
    return f"{seconds * 1e3:.0f} ms" if seconds < 1 else f"{seconds:.2f} s"


def serve(opts: ServerOptions) -> int:
    """Build and run a server (the body of ``aamcm sim``)."""
    return SimServer(opts).run()


if __name__ == "__main__":  # pragma: no cover
    sys.exit(serve(ServerOptions(sim_id="s1", listen=["tcp/127.0.0.1:7447"])))
