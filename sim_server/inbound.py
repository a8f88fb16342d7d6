"""What reaches the sim server from outside: action batches and single actions (validated, ownership and
step checked, counted when rejected), agent hosts' liveliness, and events that hosts publish.

Every one of them arrives on a key under ``<p>/<sim>/host/<host>/``: the host is the key's, and a payload
that names another host is rejected (``wrong_kind``), so that zenoh's access control on those keys binds
what a host does to its credentials (docs/deploy.md).

A mixin of :class:`sim_server.server.SimServer`: the methods run on the server's main thread (zenoh
callbacks only queue the samples) and use the server's state directly.
"""

from __future__ import annotations

import logging
from operator import attrgetter

from protocol import N_ACTIONS, Action, ActionBatch, Event, ProtocolError, check_action, decode, is_id
from sim_server import events

log = logging.getLogger("sim_server.server")

_acid = attrgetter("acid")
_reroute = attrgetter("reroute")

_OWNER_FAULTS = frozenset({"out_of_range", "wrong_type", "non_finite", "oversized"})
"""Rejections that can only come from the owner answering the right step (checked after ownership and
step): the aircraft counts as answered, with its fallback (``reason: rejected``)."""


class InboundMessages:
    """Handlers of inbound samples; see docs/protocol.md, "Actions" and "Presence"."""

    def _on_batch(self, key: str, payload: bytes) -> None:
        try:
            batch = decode(payload, ActionBatch, sim=self.sim_id, key=key, prefix=self.opts.prefix)
        except ProtocolError as e:
            self._reject(e, key)
            return
        host = batch.host
        acts = batch.actions
        if batch.step == self._open and self._open is not None:
            acids = list(map(_acid, acts))
            pending = self._pending
            if acids == self.rows_of(host) and not any(map(_reroute, acts)) and pending.keys().isdisjoint(acids):
                # the common case, in bulk: a plain action (the codec checked its range) for every aircraft the
                # host owns this step, in the frame's order; the same as taking them one by one below
                pending.update(zip(acids, acts, strict=True))
                new = self._expect.intersection(acids).difference(self._answered)
                self._answered |= new
                self._missing -= len(new)
                self.counters["actions_received"] += len(acids)
                self.counters["actions_accepted"] += len(acids)
                self._count_host(host, "actions_accepted", len(acids))  # host_details counts them too
                return
            # plain actions of aircraft this host owns this step, one by one; the rest take the checked path
            owner = self._owner_k.get
            pending, expect, answered = self._pending, self._expect, self._answered
            n_ok = 0
            rest = []
            for a in batch.actions:
                acid = a.acid
                if a.reroute is None and owner(acid) == host and acid not in pending:
                    pending[acid] = a
                    n_ok += 1
                    if acid in expect and acid not in answered:
                        answered.add(acid)
                        self._missing -= 1
                else:
                    rest.append(a)
            self.counters["actions_received"] += n_ok
            self.counters["actions_accepted"] += n_ok
            if n_ok:
                self._count_host(host, "actions_accepted", n_ok)
        else:
            rest = batch.actions
        for a in rest:
            self._take(a, host, key)

    def _on_action(self, key: str, payload: bytes) -> None:
        try:
            a = decode(payload, Action, sim=self.sim_id)
            # what decode(key=...) checks, and the host too, without parsing the key
            if key != f"{self._base}/host/{a.host}/ac/{a.acid}/action":
                raise ProtocolError("wrong_kind", f"message names host {a.host!r} and aircraft {a.acid!r} but came "
                                                  f"on {key!r}")
        except ProtocolError as e:
            self._reject(e, key)
            return
        self._take(a, a.host, key)

    def _take(self, a: Action, host: str, key: str) -> None:
        """Check one action against this step and its owner; keep it, or reject it with a reason."""
        self.counters["actions_received"] += 1
        cur = self._open
        step = cur
        if cur is None:  # nothing is being collected (paused before publishing sim.k)
            why = "stale_step" if a.step < self.sim.k else "future_step"
            self._reject(ProtocolError(why, f"{a.acid}: action for step {a.step}, no step is open "
                                            f"(next is {self.sim.k})"), key)
            return
        late = self.mode == "fast" and a.step == cur - 1
        if late:
            step = cur - 1
        try:
            check_action(a, step=step, known_aircraft=self._owner_k, owner_of=self._owner_k, host=host,
                         n_actions=N_ACTIONS, vertiport_ids=self.scenario.vertiport_index)
            if a.reroute is not None and len(a.reroute.waypoints) + 1 > self.sim.state.route_capacity:
                raise ProtocolError("oversized", f"{a.acid}: reroute of {len(a.reroute.waypoints)} waypoints > "
                                                 f"route capacity {self.sim.state.route_capacity - 1}")
        except ProtocolError as e:
            if e.reason == "stale_step" and self.mode == "realtime":  # say which deadline it missed
                e = ProtocolError(e.reason, f"{e.detail} (realtime x{self.opts.speed:g}: each step's actions are "
                                            f"taken until its deadline, {self._deadline_s * 1e3:.0f} ms after "
                                            "its frame)", field=e.field)
            self._reject(e, key)
            if e.reason in _OWNER_FAULTS and a.acid in self._expect and a.acid not in self._answered:
                self._answered.add(a.acid)
                self._rejected_k.append(a.acid)
                self._missing -= 1
            return
        if a.acid in self._pending:
            if not late:
                self.counters["duplicates"] += 1
            return
        self._pending[a.acid] = a
        what = "actions_late" if late else "actions_accepted"
        self.counters[what] += 1
        self._count_host(host, what)
        if a.acid in self._expect and a.acid not in self._answered:
            self._answered.add(a.acid)
            self._missing -= 1

    # ---------------------------------------------------------------- liveliness, remote events
    def _on_liveliness(self, key: str, present: bool) -> None:
        if self._recorder is not None:
            self._recorder.presence(key, present)
        host = self.host_of(key)
        if host is None or key != self.keys.host_token(host):  # not a host token (wildcards, garbage): ignored
            log.debug("liveliness on %s ignored", key)
            return
        if present:
            self.alive.add(host)
            log.info("host %s present", host)
            return
        self.alive.discard(host)
        log.info("host %s gone", host)
        acids = list(dict.fromkeys(self.sim.acids))
        lost = self.ownership.release(host, None, acids)
        self._subscribes.pop(host, None)
        if lost or self.ownership.claim_of(host) is None:
            self._publish_event(events.release_event(self.sim, host, lost, "host_lost"))
        if self._open is not None:  # stop waiting for its aircraft in this step
            gone = [a for a in self._expect if self._owner_k.get(a) == host and a not in self._answered]
            for a in gone:
                self._answered.add(a)
                self._missing -= 1
            if gone:
                self._host_lost_k.extend(gone)

    def _on_remote_event(self, key: str, payload: bytes) -> None:
        """An event of an agent host (``host/<host>/events``): an ``agent_switch`` updates the host's kind and is
        published again on the server's ``events``, where recordings and reports take it from."""
        host = self.host_of(key)
        try:
            ev = decode(payload, Event, sim=self.sim_id, key=key, prefix=self.opts.prefix)
            named = ev.data.get("host", host)
            if host is None or named != host:
                raise ProtocolError("wrong_kind", f"event names host {named!r} but came on {key!r}")
        except ProtocolError as e:
            self._reject(e, key)
            return
        if ev.kind == "agent_switch":
            to = ev.data.get("to")
            if isinstance(to, str) and is_id(host):
                self.ownership.set_kind(host, to)
                self._note_kind(to)
                self.counters["agent_switches"] += 1
                log.info("host %s switched to %s at t=%s", host, to, ev.t)
                # stamped as the host stamped it: the step it switched at
                self._publish_event(events.relayed_event(ev, host))

    def _note_kind(self, kind: str) -> None:
        name = kind.partition(":")[0]  # results name agents by kind, without the checkpoint
        if name and name not in self._kinds_seen:
            self._kinds_seen.append(name)

    # ---------------------------------------------------------------- control
