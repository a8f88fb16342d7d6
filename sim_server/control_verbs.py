"""The control queryables of the sim server: reset, step N, pause, resume, info and stack on
``<p>/<sim>/ctl/<verb>``; claim and release on the host's own key ``<p>/<sim>/host/<host>/ctl/<verb>``
(the host is the key's: a request whose ``host`` argument names another is refused); the reply plumbing.

A mixin of :class:`sim_server.server.SimServer`: the methods run on the server's main thread (the zenoh
queryable callback only queues the query) and use the server's state directly.
"""

from __future__ import annotations

import logging
import math
import time
from typing import Any

import zenoh

import sim_server
from protocol import (
    ACTION_NAMES,
    N_ACTIONS,
    SCHEMA_VERSION,
    ControlReply,
    ControlRequest,
    ProtocolError,
    decode_request,
    encode,
)
from protocol.keys import SERVER_HOST_VERBS, VERBS
from sim_server import events
from sim_server.core.errors import AamcmError
from sim_server.core.kernel import NUMERICS
from sim_server.core.scenario import load_scenario
from sim_server.episode import build_config, check_seed_day, scenario_ref

log = logging.getLogger("sim_server.server")

STACK_KEPT = 1000
"""Successful stack commands of an episode kept for ``info`` (``stack_applied``); later ones are counted in
``counters["stack_not_kept"]`` and a viewer joining after them may draw an older scene."""


class ControlVerbs:
    """Handlers of the control verbs; see docs/protocol.md, "Control"."""

    def _reply(self, query, rep: ControlReply) -> None:
        if rep.step is None:
            rep.step, rep.t = self.sim.k, self.sim.t
        try:
            payload = encode(rep, self.sim_id)
        except ProtocolError as e:
            payload = encode(ControlReply(ok=False, error=f"reply not encodable: {e}", step=self.sim.k,
                                          t=self.sim.t), self.sim_id)
        try:
            key = query.key_expr
            query.reply(key, payload)
        except zenoh.ZError as e:  # dropped already, or the caller went away
            log.debug("reply not sent: %s", e)
            return
        finally:
            try:
                query.drop()  # a live Query keeps the caller waiting for its timeout
            except zenoh.ZError:
                pass
        if self._recorder is not None:
            self._recorder(str(key), payload, self.sim.t, time.time())

    def _on_query(self, key: str, payload: bytes, query) -> None:
        try:
            req = decode_request(payload or None, key=key, sim=self.sim_id, prefix=self.opts.prefix)
            if req.verb in SERVER_HOST_VERBS:
                host = self.host_of(key)
                if req.args.get("host", host) != host:
                    raise ProtocolError("wrong_kind", f"{req.verb} for host {req.args.get('host')!r} sent on {key!r}",
                                        field="host")
                req.args["host"] = host
            elif req.verb not in VERBS:  # a host's own verb (swap) is not the server's to answer
                raise ProtocolError("wrong_kind", f"{req.verb!r} is not a server verb", field="verb")
        except ProtocolError as e:
            self._reject(e, key)
            self._reply(query, ControlReply(ok=False, error=f"{e.reason}: {e.detail}"))
            return
        self.counters[f"ctl_{req.verb}"] += 1
        handler = getattr(self, f"_ctl_{req.verb}")
        try:
            rep = handler(req, query)
        except (AamcmError, ValueError, KeyError) as e:
            rep = ControlReply(ok=False, error=f"{req.verb}: {e}")
        if rep is not None:
            self._reply(query, rep)

    def _ctl_info(self, req: ControlRequest, query) -> ControlReply:
        return ControlReply(ok=True, data=self.info())

    def info(self) -> dict[str, Any]:
        sim = self.sim
        flying = [sim.acids[s] for s in sim.active_slots.tolist()]
        sc = self.scenario
        return {
            "sim": self.sim_id,
            "schema_version": SCHEMA_VERSION,
            "version": sim_server.__version__,
            "numerics": NUMERICS,
            "mode": self.mode,
            "speed": self.opts.speed,
            "paused": self.paused,
            "step": sim.k,
            "t": sim.t,
            "episode": self.episode,
            "done": bool(sim.done.all()),
            "horizon_steps": sim.horizon_k,
            "task": sim.config.task,
            "seed": self.seed,
            "day": self.day,
            "energy": list(sim.config.energy.initial_kwh),
            "scenario": self.reset_info()["scenario"],
            "plugins": [p.name for p in sim.plugins],
            "airborne": len(flying),
            "aircraft": flying,
            "hosts": {h: self.ownership.owned_by(h, flying) for h in self.ownership.hosts},
            "host_details": self._host_details(flying),
            "hosts_alive": sorted(self.alive),
            "fallback": self.opts.fallback,
            "publishes": ["frame", "states"] if self.opts.per_aircraft else ["frame"],
            "decision_interval_s": sim.config.decision_dt_s,
            "lockstep_timeout_s": self.opts.lockstep_timeout,
            "n_actions": N_ACTIONS,
            "action_names": list(ACTION_NAMES),
            "obs_dim": sim.obs_dim,  # 128 on nyc: 41 + 3 per vertiport of the scenario
            "feature_names": list(sim.obs_layout.names),
            "vertiports": [{"id": v, "name": n, "lat": float(la), "lon": float(lo)} for v, n, (la, lo) in
                           zip(sc.vertiport_ids, sc.vertiport_names, sc.vertiport_latlon.tolist(), strict=True)],
            "counters": dict(self.counters),
            "errors": self.errors.snapshot(),
            "flights_done": len(sim.log),
            "stack_applied": list(self.stack_applied),  # this episode's, in order (step, t, command)
            "timing": self.timing(),
            "config": sim.config.to_dict(),
        }

    def _host_details(self, flying: list[str]) -> dict[str, Any]:
        """``info``'s ``host_details``: each claim, plus what became of the host's messages (``actions_accepted``,
        ``actions_late``, ``rejected`` by reason), also for hosts that hold no claim any more."""
        out = self.ownership.describe(flying, self.alive)
        for h in set(self.host_counters) | set(self.host_errors):
            d = out.setdefault(h, {"kind": "", "fallback": None, "patterns": [], "alive": h in self.alive,
                                   "aircraft": []})
            c = self.host_counters.get(h, {})
            d["actions_accepted"] = int(c.get("actions_accepted", 0))
            d["actions_late"] = int(c.get("actions_late", 0))
            d["rejected"] = self.host_errors[h].snapshot() if h in self.host_errors else {}
        return out

    def _ctl_pause(self, req, query) -> ControlReply | None:
        self._set_paused(True)
        if self._open is not None:  # the open step finishes first; the reply says where the sim holds
            self._held_queries.append(query)
            return None
        return ControlReply(ok=True, data={"paused": True})

    def _ctl_resume(self, req, query) -> ControlReply:
        self._set_paused(False)
        return ControlReply(ok=True, data={"paused": False})

    def _set_paused(self, paused: bool) -> None:
        self.sim.control["hold"] = paused
        if paused != self.paused:
            self.paused = paused
            self._rt_anchor = None
            self._publish_clock()

    def _ctl_step(self, req, query) -> ControlReply | None:
        n = int(req.args.get("n") or 1)
        if self.sim.done.all():
            return ControlReply(ok=False, error="step: the episode window is over; reset first")
        self._step_requests.append([n, query])
        return None  # replied when the n steps are done

    def _ctl_reset(self, req, query) -> ControlReply:
        a = req.args
        o = self.opts
        task = a.get("task") or self.sim.config.task
        scen_name = scenario_ref(a.get("scenario") or o.scenario)
        scenario = self.scenario if scen_name == o.scenario else load_scenario(scen_name)
        energy = a.get("energy") or self.sim.config.energy.initial_kwh
        config = build_config(task, scenario=scen_name, energy=energy, placement=o.placement,
                              window_h=self.sim.config.traffic.window_h, fleet=self.sim.config.traffic.fleet_size,
                              zero_population=o.zero_population)
        seed = a.get("seed", self.seed)
        day = a.get("day", self.day)
        check_seed_day(self.seed if seed is None else seed, self.day if day is None else day)
        self._abort_step_requests("interrupted by reset")
        old_scenario, self.opts.scenario = self.opts.scenario, scen_name
        try:
            self._new_episode(config, scenario, seed if seed is not None else self.seed,
                              day if day is not None else self.day)
        except AamcmError:
            self.opts.scenario = old_scenario  # the old episode flies on
            raise
        return ControlReply(ok=True, data={"seed": self.seed, "day": self.day, "task": config.task,
                                           "energy": list(config.energy.initial_kwh), "scenario": scen_name,
                                           "episode": self.episode})

    def _ctl_stack(self, req, query) -> ControlReply:
        line = req.args["command"]
        sim = self.sim
        log_before = sim.log
        res = sim.stack(line)
        self.counters["stack_ok" if res.ok else "stack_failed"] += 1
        self._publish_event(events.stack_event(sim, line, res.ok, res.message))
        if res.ok:
            if sim.log is not log_before:  # RESET ran inside the core: start the episode bookkeeping again
                self._abort_step_requests("interrupted by RESET")
                ep = sim.episodes[0]
                self._new_episode(sim.config, self.scenario, ep.seed, ep.day)
            elif len(self.stack_applied) < STACK_KEPT:
                self.stack_applied.append({"step": int(sim.k), "t": float(sim.t), "command": line})
            else:
                self.counters["stack_not_kept"] += 1
            ctl = self.sim.control
            ic = ctl.pop("ic", None)
            if "ff" in ctl:
                secs = float(ctl.pop("ff"))
                self._ff_until = self.sim.t + secs if math.isfinite(secs) else math.inf
            if bool(ctl.get("hold")) != self.paused:
                self._set_paused(bool(ctl.get("hold")))
            if ic is not None:
                rep = self._ctl_reset(ControlRequest("reset", {"scenario": ic}), query)
                if not rep.ok:
                    return rep
        return ControlReply(ok=res.ok, error=None if res.ok else res.message, data={"echo": res.message})

    def _ctl_claim(self, req, query) -> ControlReply:
        a = req.args
        host = a["host"]
        kind = a.get("kind") or ""
        fallback = a.get("fallback")
        if fallback is not None:
            self.fallback_agent(fallback)  # ConfigError for an unknown kind
        if a.get("subscribes") == "states" and not self.opts.per_aircraft:
            return ControlReply(ok=False, error="claim: this server publishes no per-aircraft states "
                                                "(started with --no-per-aircraft); use the frame")
        acids = list(dict.fromkeys(self.sim.acids))
        now, taken = self.ownership.claim(host, list(a["patterns"]), acids, kind=kind, fallback=fallback)
        if isinstance(a.get("subscribes"), str):
            self._subscribes[host] = a["subscribes"]
        self._note_kind(kind)
        for prev, lost in taken.items():
            self._publish_event(events.release_event(self.sim, prev, lost, "claimed_by_other", by=host))
        self._publish_event(events.claim_event(self.sim, host, kind, a["patterns"], now, taken))
        self.counters["claims"] += 1
        log.info("host %s claims %s: %d aircraft (%d taken over)", host, a["patterns"], len(now),
                 sum(len(v) for v in taken.values()))
        return ControlReply(ok=True, data={"aircraft": now, "taken": taken})

    def _ctl_release(self, req, query) -> ControlReply:
        a = req.args
        acids = list(dict.fromkeys(self.sim.acids))
        lost = self.ownership.release(a["host"], a.get("patterns"), acids)
        self._publish_event(events.release_event(self.sim, a["host"], lost, "request"))
        return ControlReply(ok=True, data={"aircraft": lost})

    def _abort_step_requests(self, why: str) -> None:
        for _, q in self._step_requests:
            self._reply(q, ControlReply(ok=False, error=f"step: {why}"))
        self._step_requests.clear()
        for q in self._held_queries:
            self._reply(q, ControlReply(ok=True, data={"paused": self.paused}))
        self._held_queries.clear()

    # ================================================================== the step
