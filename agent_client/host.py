"""The agent host process: runs one agent (any registered kind) for the aircraft it controls, over zenoh.

A host waits for the sim server's liveliness token, asks ``info`` (scenario, task), declares its
subscriptions, its swap queryable and its own liveliness token ``host/<host>/alive``, then claims aircraft by
pattern (``host/<host>/ctl/claim``). From then on, for every step the server publishes, it answers the rows
that the frame names it the owner of with one ``ActionBatch`` on ``host/<host>/actions`` (batched, the
default), or, with ``per_aircraft``, one ``Action`` on ``host/<host>/ac/<acid>/action`` for each
``ac/<acid>/state`` it owns. Everything it sends lies under its own ``host/<host>/`` (docs/deploy.md).
Observations are rebuilt exactly as :mod:`agent_client.local` builds them from the core
(:mod:`agent_client.wire`), so in lockstep the actions are the in-process ones.

``swap`` (a query on ``host/<host>/ctl/swap``) loads another agent kind and switches to it between two
steps; the host publishes an ``agent_switch`` event with the sim time. A new episode (``reset`` event, or
a step number going back) resets the agent.

The server is watched: its liveliness token going away, or no sample and no token for a few seconds,
means it is lost (SIGKILL, a crash, a lost link). The host says so and waits; when a server with the same
sim id is back it claims again and flies on, in the same process and session. After the server's own end
(its ``info`` event ``window_end`` / ``stopped``, then its token going) or SIGINT/SIGTERM the host exits,
releasing its aircraft first. The server's error reports about this host's messages (late actions,
rejected ones) are shown as they come and summed up at the end.
"""

from __future__ import annotations

import fnmatch
import logging
import os
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import compress
from typing import Any

import zenoh

from protocol import (
    ActionBatch,
    ControlReply,
    ErrorCounter,
    ErrorReport,
    Event,
    Frame,
    Keys,
    OwnshipState,
    ProtocolError,
    decode,
    decode_request,
    encode,
    is_id,
)
from protocol.zenoh_config import BLOCK, make_config
from sim_server.control import ControlClient, ControlError, open_session
from sim_server.core.errors import ConfigError
from sim_server.core.scenario import load_scenario

from .agents import AgentContext, make_agent, parse_kind
from .wire import batch_from_frame, batch_from_states, output_actions

log = logging.getLogger(__name__)


@dataclass
class HostOptions:
    """What ``aamcm agent`` can set."""

    sim_id: str
    connect: list[str] = field(default_factory=list)
    kind: str = "nominal"
    patterns: list[str] = field(default_factory=lambda: ["*"])
    host_id: str | None = None
    fallback: str | None = None
    per_aircraft: bool = False
    zenoh_mode: str | None = "client"
    zenoh_config: str | None = None
    listen: list[str] = field(default_factory=list)
    prefix: str = "aamcm"
    server_timeout: float = 30.0
    reconnect_timeout: float = 0.0
    """How long to wait for a lost server to come back [s]; 0: for ever."""
    lost_after: float = 3.0
    """Quiet time [s] (no sample from the server) after which the host asks whether the server's token is there."""
    health_file: str | None = None
    """Touched about once a second while the host flies for a live server (a container healthcheck)."""

    def check(self) -> None:
        parse_kind(self.kind)
        if self.host_id is None:
            self.host_id = f"host-{os.getpid()}"
        if not is_id(self.host_id):
            raise ConfigError(f"invalid host id {self.host_id!r}: use letters, digits, '_', '.', '-'")
        if not self.patterns or not all(isinstance(p, str) and p and "/" not in p for p in self.patterns):
            raise ConfigError(f"invalid aircraft pattern(s) {self.patterns!r}")


def _literal(pattern: str) -> bool:
    return is_id(pattern) and not any(c in pattern for c in "*?[]")


class AgentHost:
    """One agent host; ``run()`` blocks until stopped and returns 0."""

    def __init__(self, opts: HostOptions, *, out: Callable[[str], None] | None = None) -> None:
        opts.check()
        self.opts = opts
        self.host = opts.host_id
        self.sim_id = opts.sim_id
        self.keys = Keys(opts.sim_id, prefix=opts.prefix)
        self._base = f"{opts.prefix}/{opts.sim_id}"
        self.out = out or (lambda s: print(s, flush=True))
        self.kind = opts.kind
        self.errors = ErrorCounter()
        self.counters: dict[str, int] = {"steps": 0, "actions": 0}
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._server_gone = threading.Event()
        self._server_back = threading.Event()
        self._server_ended = False  # the server's own end-of-episode / stop event was seen
        self._last_heard = time.monotonic()
        self.server_rejected: dict[str, int] = {}  # reason -> the server's count of this host's rejected messages
        self.server_rejected_exact = False
        self.server_late = 0
        self._health_t = 0.0
        self._seen: dict[str, str] = {}  # acid -> flight id the agent was told about (on_spawn)
        self._last_step = -1
        self._last_t = 0.0
        self._owned: list[str] = []
        self._action_pubs: dict[str, Any] = {}
        self.agent = None
        self.scenario = None
        self._scenario_name: str | None = None
        self.task = None
        self._session = None

    # ------------------------------------------------------------------ agent
    def _context(self, scenario_name: str, task: str) -> AgentContext:
        if self.scenario is None or self._scenario_name != scenario_name:
            self.scenario = load_scenario(scenario_name)
            self._scenario_name = scenario_name
        self.task = task
        return AgentContext(self.scenario, task)

    def _new_agent(self, kind: str):
        a = make_agent(kind, AgentContext(self.scenario, self.task))
        a.reset()
        return a

    def _reset_agent(self) -> None:
        self.agent.reset()
        self._seen.clear()

    # ------------------------------------------------------------------ messages
    def _reject(self, err: ProtocolError, key: str) -> None:
        rep = self.errors.record(err, key, step=self._last_step if self._last_step >= 0 else None)
        log.debug("host %s rejected a message on %s: %s", self.host, key, err)
        if rep is not None and self._session is not None:
            try:
                self._p_errors.put(encode(rep, self.sim_id))
            except Exception:
                log.exception("error report")

    def _new_step(self, step: int, t: float) -> None:
        if step < self._last_step:  # the server started a new episode
            self._reset_agent()
        self._last_step, self._last_t = step, t

    def _tell_spawns(self, ids: list[str], flights: list[str]) -> None:
        known = list(map(self._seen.get, ids))
        if known == flights:  # the common step: nobody new
            return
        new = [a for a, f, k in zip(ids, flights, known, strict=True) if k != f]
        self.agent.on_spawn(new)
        self._seen.update(zip(ids, flights, strict=True))

    def _mine(self, acid: str, owner: str | None, have_owner: bool) -> bool:
        if have_owner:
            return owner == self.host
        return any(fnmatch.fnmatchcase(acid, p) for p in self.opts.patterns)

    def on_frame(self, key: str, payload: bytes) -> None:
        self._last_heard = time.monotonic()
        try:
            frame = decode(payload, Frame, sim=self.sim_id, key=key, prefix=self.opts.prefix)
        except ProtocolError as e:
            self._reject(e, key)
            return
        with self._lock:
            if self._session is None:  # stopping: the publishers are going away
                return
            self._new_step(frame.step, frame.t)
            owners = frame.owners
            acids = frame.acids
            if owners is not None:
                mine = list(map(self.host.__eq__, owners))
            else:
                mine = [self._mine(a, None, False) for a in acids]
            rows = list(compress(range(len(acids)), mine))
            self._owned = acids if len(rows) == len(acids) else list(compress(acids, mine))
            if not rows:
                return
            try:
                batch = batch_from_frame(frame, rows, self.scenario)
            except ProtocolError as e:
                self._reject(e, key)
                return
            self._tell_spawns(batch.ids, batch.flights)
            actions = output_actions(self.agent.act(batch), batch, self.host, self.scenario)
            payload = encode(ActionBatch(host=self.host, step=frame.step, actions=actions, t=frame.t), self.sim_id,
                             check=False)
            self._p_actions.put(payload)
            self.counters["steps"] += 1
            self.counters["actions"] += len(actions)

    def on_state(self, key: str, payload: bytes) -> None:
        """One ``ac/<acid>/state`` sample (see :meth:`on_states`)."""
        self.on_states([(key, payload)])

    def on_states(self, samples: list[tuple[str, bytes]]) -> None:
        """Per-aircraft states that have arrived, in order: each owned aircraft gets its ``Action`` on
        ``ac/<acid>/action``. The states of one step are acted on together (one ``act`` per step and burst)."""
        self._last_heard = time.monotonic()
        good: list[tuple[str, OwnshipState]] = []
        for key, payload in samples:
            try:
                st = decode(payload, OwnshipState, sim=self.sim_id)
                if key != f"{self._base}/ac/{st.acid}/state":  # what decode(key=...) checks, without parsing it
                    raise ProtocolError("wrong_kind", f"message names aircraft {st.acid!r} but came on {key!r}")
            except ProtocolError as e:
                self._reject(e, key)
                continue
            good.append((key, st))
        with self._lock:
            i = 0
            while i < len(good):
                step = good[i][1].step
                j = i
                while j < len(good) and good[j][1].step == step:
                    j += 1
                self._act_states(good[i:j])
                i = j

    def _act_states(self, group: list[tuple[str, OwnshipState]]) -> None:
        if self._session is None:  # stopping
            return
        st0 = group[0][1]
        if st0.step != self._last_step:
            self._new_step(st0.step, st0.t)
            self.counters["steps"] += 1
            self._owned = []
        # an OwnshipState without an owner comes from a server that does not send owners
        mine = [(k, s) for k, s in group if self._mine(s.acid, s.owner, s.owner is not None)]
        if not mine:
            return
        try:
            batch = batch_from_states([s for _, s in mine], self.scenario)
        except ProtocolError as e:
            self._reject(e, mine[0][0])
            return
        self._owned += batch.ids
        self._tell_spawns(batch.ids, batch.flights)
        for a in output_actions(self.agent.act(batch), batch, self.host, self.scenario):
            pub = self._action_pubs.get(a.acid)
            if pub is None:
                pub = self._action_pubs[a.acid] = self._session.declare_publisher(
                    self.keys.action(self.host, a.acid), congestion_control=BLOCK)
            pub.put(encode(a, self.sim_id, check=False))
            self.counters["actions"] += 1

    def _drain_states(self, sub) -> None:
        """Worker of the per-aircraft subscription: take every state that has arrived, act, repeat."""
        while True:
            try:
                first = sub.recv()
            except Exception:  # undeclared: the host is stopping
                return
            samples = [first]
            while len(samples) < 4096:
                nxt = sub.try_recv()
                if nxt is None:
                    break
                samples.append(nxt)
            try:
                self.on_states([(str(x.key_expr), x.payload.to_bytes()) for x in samples])
            except Exception:
                log.exception("host %s: handling states", self.host)

    def on_event(self, key: str, payload: bytes) -> None:
        self._last_heard = time.monotonic()
        try:
            ev = decode(payload, Event, sim=self.sim_id, key=key, prefix=self.opts.prefix)
        except ProtocolError as e:
            self._reject(e, key)
            return
        if ev.kind == "info" and ev.data.get("what") in ("window_end", "stopped"):
            self._server_ended = True  # its token going away next is the server's own exit, not a loss
            mine = (ev.data.get("hosts") or {}).get(self.host)
            if isinstance(mine, dict):
                self._take_counts(mine)
            return
        if ev.kind != "reset":
            return
        self._server_ended = False
        with self._lock:
            scen, task = ev.data.get("scenario"), ev.data.get("task")
            if isinstance(scen, str) and isinstance(task, str) and (scen != self._scenario_name or task != self.task):
                self._context(scen, task)
                self.agent = self._new_agent(self.kind)
            self._reset_agent()
            self._last_step = -1

    def on_server_error(self, key: str, payload: bytes) -> None:
        """An ErrorReport of the server: those about this host's messages are shown and counted."""
        try:
            rep = decode(payload, ErrorReport, sim=self.sim_id, key=key, prefix=self.opts.prefix)
        except ProtocolError as e:
            self._reject(e, key)
            return
        if not rep.key.startswith(f"{self._base}/host/{self.host}/") or self._session is None:
            return
        with self._lock:
            if rep.count <= self.server_rejected.get(rep.reason, 0):
                return
            self.server_rejected[rep.reason] = rep.count
        self.out(f"host {self.host}: the server rejected {rep.count} of this host's messages as {rep.reason} so far "
                 f"(latest at step {rep.step}: {rep.detail})")

    def swap(self, kind: str) -> dict[str, Any]:
        """Load agent ``kind`` and switch to it before the next step; returns the reply data."""
        parse_kind(kind)
        agent = self._new_agent(kind)  # may take a while (checkpoints): outside the lock
        with self._lock:
            previous = self.kind
            self.agent, self.kind = agent, kind
            self._seen.clear()
            step, t = max(self._last_step, 0), self._last_t
            ev = Event(kind="agent_switch", step=step, t=t,
                       data={"host": self.host, "from": previous, "to": kind, "aircraft": list(self._owned),
                             "effective_step": self._last_step + 1})
            self._p_events.put(encode(ev, self.sim_id))
        self.out(f"host {self.host}: switched {previous} -> {kind} at step {step} (t = {t:.0f} s)")
        return {"previous": previous, "kind": kind, "step": step, "t": t}

    def on_swap_query(self, query: zenoh.Query) -> None:
        key = str(query.key_expr)
        try:
            p = query.payload
            req = decode_request(p.to_bytes() if p is not None else None, key=key, sim=self.sim_id,
                                 prefix=self.opts.prefix)
            rep = ControlReply(ok=True, data=self.swap(req.args["kind"]))
        except ProtocolError as e:
            self._reject(e, key)
            rep = ControlReply(ok=False, error=f"{e.reason}: {e.detail}")
        except Exception as e:  # unknown kind, bad checkpoint: tell the caller, keep flying the old agent
            rep = ControlReply(ok=False, error=f"swap: {e}")
        rep.step, rep.t = max(self._last_step, 0), self._last_t
        try:
            query.reply(query.key_expr, encode(rep, self.sim_id))
        except Exception as e:  # the caller went away: nothing to tell
            log.debug("swap reply not sent: %s", e)
        finally:
            try:
                query.drop()  # a live Query keeps the caller waiting for its timeout
            except Exception:
                pass

    # ------------------------------------------------------------------ process
    def _guard(self, fn: Callable[[str, bytes], None]) -> Callable[[zenoh.Sample], None]:
        def cb(sample: zenoh.Sample) -> None:
            try:
                fn(str(sample.key_expr), sample.payload.to_bytes())
            except Exception:  # never raise into zenoh; the server's fallback covers the step
                log.exception("host %s: handling %s", self.host, sample.key_expr)
        return cb

    def run(self) -> int:
        """Fly until stopped (signal), until the server ends its run, or until a lost server has not come back
        within ``reconnect_timeout``; returns 0 (1 when it gave up on a lost server)."""
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: self._stop.set())
        o = self.opts
        self._session = None
        t0 = time.monotonic()
        rc = 0
        with open_session(lambda: make_config(mode=o.zenoh_mode, connect=o.connect, listen=o.listen,
                                              config_file=o.zenoh_config), o.server_timeout) as session:
            decl: list[Any] = []
            ctl = ControlClient(session, self.sim_id, prefix=o.prefix)
            try:
                ctl.wait_server(max(1.0, o.server_timeout - (time.monotonic() - t0)))
                info = ctl.call("info").data
                self._context(str(info["scenario"]), str(info["task"]))
                self.agent = self._new_agent(self.kind)
                self._declare(session, decl)
                while not self._stop.is_set():
                    self._join(ctl, info)
                    why = self._fly(ctl)
                    if why != "lost":
                        break
                    self.out(f"host {self.host}: lost the sim server {self.sim_id!r} (no liveliness token); waiting "
                             "for it to come back" + (f" for {o.reconnect_timeout:g} s" if o.reconnect_timeout else ""))
                    info = self._wait_back(ctl)
                    if info is None:
                        if not self._stop.is_set():
                            self.out(f"host {self.host}: the sim server did not come back within "
                                     f"{o.reconnect_timeout:g} s; giving up")
                            rc = 1
                        break
                    self.out(f"host {self.host}: the sim server {self.sim_id!r} is back (step {info.get('step')}, "
                             f"episode {info.get('episode')}); claiming again")
                if self._stop.is_set() and not self._server_gone.is_set():
                    self._final_counts(ctl)
                    try:
                        ctl.request("release", {"host": self.host}, timeout=2.0)
                    except Exception:
                        pass
            finally:
                with self._lock:
                    self._session = None
                for d in reversed(decl + list(self._action_pubs.values())):
                    try:
                        d.undeclare()
                    except Exception:
                        pass
        self.out(self.summary_line())
        return rc

    def summary_line(self) -> str:
        """What this host did, and what the server said about it."""
        rej = sum(self.server_rejected.values())
        by = ", ".join(f"{r} {n}" for r, n in sorted(self.server_rejected.items()))
        exact = "" if self.server_rejected_exact or not rej else "at least "
        server = f"the server rejected {exact}{rej} of them" + (f" ({by})" if by else "")
        if self.server_late:
            server += f" and applied {self.server_late} a step late"
        return (f"host {self.host}: answered {self.counters['steps']} steps, {self.counters['actions']} actions; "
                f"{server}; this host rejected {self.errors.total} messages")

    def _declare(self, session, decl: list[Any]) -> None:
        """Publishers, subscriptions, the swap queryable, the server watch and the host's token (once per run;
        they outlive a lost server)."""
        o, k = self.opts, self.keys
        self._session = session
        self._p_actions = session.declare_publisher(k.actions(self.host), congestion_control=BLOCK)
        self._p_events = session.declare_publisher(k.host_events(self.host), congestion_control=BLOCK)
        self._p_errors = session.declare_publisher(k.host_errors(self.host), congestion_control=BLOCK)
        decl += [self._p_actions, self._p_events, self._p_errors]
        if o.per_aircraft:
            pats = o.patterns
            keys = [k.state(p) for p in pats] if all(_literal(p) for p in pats) else [k.all_states()]
            for key in keys:  # a channel drained by a worker: bursts of states are acted on together
                sub = session.declare_subscriber(key, zenoh.handlers.FifoChannel(1 << 16))
                decl.append(sub)
                threading.Thread(target=self._drain_states, args=(sub,), daemon=True, name=f"states-{key}").start()
        else:
            decl.append(session.declare_subscriber(k.frame(), self._guard(self.on_frame)))
        decl.append(session.declare_subscriber(k.events(), self._guard(self.on_event)))
        decl.append(session.declare_subscriber(k.errors(), self._guard(self.on_server_error)))
        decl.append(session.declare_subscriber(k.clock(), self._guard(lambda key, p: self._heard())))
        decl.append(session.declare_queryable(k.swap(self.host), self.on_swap_query))

        def on_server(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.DELETE:
                self._server_gone.set()
            else:
                self._heard()
                self._server_back.set()

        decl.append(session.liveliness().declare_subscriber(k.server_token(), on_server))
        decl.append(session.liveliness().declare_token(k.host_token(self.host)))

    def _heard(self) -> None:
        self._last_heard = time.monotonic()

    def _join(self, ctl: ControlClient, info: dict[str, Any]) -> None:
        """Claim this host's aircraft on the server (at start, and again after the server came back)."""
        o = self.opts
        with self._lock:
            scen, task = str(info["scenario"]), str(info["task"])
            if scen != self._scenario_name or task != self.task:
                self._context(scen, task)
                self.agent = self._new_agent(self.kind)
            self._reset_agent()
            self._last_step = -1
            self._owned = []
        self._server_gone.clear()
        self._server_back.clear()
        self._server_ended = False
        self._heard()
        args: dict[str, Any] = {"host": self.host, "patterns": list(o.patterns), "kind": self.kind,
                                "subscribes": "states" if o.per_aircraft else "frame"}
        if o.fallback:
            args["fallback"] = o.fallback
        rep = ctl.call("claim", args)
        n = len(rep.data.get("aircraft", []))
        self.out(f"host {self.host}: agent {self.kind}, claimed {','.join(o.patterns)} ({n} aircraft) on sim "
                 f"{self.sim_id}, {'per-aircraft keys' if o.per_aircraft else 'batched frames'}")

    def _fly(self, ctl: ControlClient) -> str:
        """Serve until ``stop`` (a signal), ``ended`` (the server's own exit) or ``lost`` (the server vanished)."""
        o = self.opts
        misses = 0
        while not self._stop.is_set():
            self._stop.wait(0.2)
            self._touch_health()
            if self._server_gone.is_set():
                self._server_gone.clear()
                # zenoh may deliver the token's removal before the server's last events: give them a moment
                t_end = time.monotonic() + 0.5
                while not self._server_ended and time.monotonic() < t_end:
                    time.sleep(0.05)
                if self._server_ended:
                    self.out(f"host {self.host}: the sim server went away at the end of its run; stopping")
                    self._server_gone.set()
                    return "ended"
                return "lost"
            if time.monotonic() - self._last_heard > o.lost_after:
                # quiet (paused, or a link that died without a word): is the server's token still there?
                try:
                    alive = ctl.server_alive(timeout=1.0)
                except Exception:
                    alive = False
                misses = 0 if alive else misses + 1
                if alive:
                    self._heard()
                elif misses >= 2:
                    return "lost"
        return "stop"

    def _wait_back(self, ctl: ControlClient) -> dict[str, Any] | None:
        """Wait until a server with this sim id answers ``info`` again; its info, or None (stop, timeout)."""
        o = self.opts
        deadline = time.monotonic() + o.reconnect_timeout if o.reconnect_timeout else None
        with self._lock:
            self._owned = []
        while not self._stop.is_set():
            if deadline is not None and time.monotonic() >= deadline:
                return None
            self._server_back.wait(0.5)
            if not self._server_back.is_set() and not ctl.server_alive(timeout=0.5):
                continue
            try:
                return ctl.call("info", timeout=5.0).data
            except ControlError:  # the token is there, the queryable not routed yet
                self._server_back.clear()
                time.sleep(0.2)
        return None

    def _final_counts(self, ctl: ControlClient) -> None:
        """The server's exact counts of this host's rejected and late actions (``info``), when it still answers."""
        try:
            d = ctl.request("info", timeout=1.5).data.get("host_details", {}).get(self.host)
        except Exception:
            return
        if isinstance(d, dict):
            self._take_counts(d)

    def _take_counts(self, d: dict[str, Any]) -> None:
        rej = d.get("rejected")
        with self._lock:
            if isinstance(rej, dict):
                self.server_rejected = {str(r): int(n) for r, n in rej.items() if isinstance(n, int)}
                self.server_rejected_exact = True
            if isinstance(d.get("actions_late"), int):
                self.server_late = int(d["actions_late"])

    def _touch_health(self) -> None:
        f = self.opts.health_file
        now = time.monotonic()
        if f is None or now - self._health_t < 1.0:
            return
        self._health_t = now
        try:
            with open(f, "w") as fh:
                fh.write(f"{time.time():.3f} step {self._last_step}\n")
        except OSError as e:
            log.warning("health file %s: %s", f, e)
            self.opts.health_file = None


def swap_host(sim_id: str, connect: list[str], host: str, kind: str, *, zenoh_mode: str | None = "client",
              zenoh_config: str | None = None, prefix: str = "aamcm", timeout: float = 30.0) -> ControlReply:
    """Ask a running host to switch its agent (``aamcm agent swap``)."""
    with open_session(lambda: make_config(mode=zenoh_mode, connect=connect, config_file=zenoh_config),
                      timeout) as session:
        ctl = ControlClient(session, sim_id, prefix=prefix)
        deadline = time.monotonic() + timeout
        while True:  # the host's queryable may not be routed yet right after connecting
            try:
                return ctl.swap(host, kind, timeout=max(1.0, min(10.0, deadline - time.monotonic())))
            except Exception:
                if time.monotonic() >= deadline:
                    raise
                time.sleep(0.2)
