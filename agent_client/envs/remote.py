"""The remote backend: the envs driven by a running ``aamcm sim --mode lockstep`` over zenoh.

:class:`RemoteBackend` is an agent host inside the env process. It opens a zenoh session to the sim
(client mode, multicast scouting off, explicit endpoint), checks that the sim runs the task and traffic
the env asks for, subscribes to the batched ``frame`` and the per-step ``outcome``, declares its
liveliness token and claims every aircraft (``*``). Then, row for row like the in-process
:class:`~agent_client.envs.backend.LocalBackend`:

- ``reset(seed, day)`` sends the ``reset`` control verb and returns the frame of step 0 of the new
  episode;
- ``step(actions, reroutes)`` publishes one ``ActionBatch`` stamped with the current step (the server
  waits for it in lockstep), then waits for the step's ``Outcome`` (rewards, reward terms, terminal
  states, final observations) and the frame of the next step.

Because the server in lockstep is a function of the seed, the config and the actions only, the same
seed and actions give the same trajectories as the local backend: observations bit for bit (float32 on
the wire as in the core), rewards and reward terms exactly (float64 on the wire).

The sim must run in ``lockstep`` mode, and its ``--lockstep-timeout`` must exceed the longest pause
between two ``step`` calls (a learning update, say): when the env answers late, the server flies the
fallback for that step and the backend raises :class:`~agent_client.envs.errors.EnvError` (on that step,
or at the latest on the next call: the server's ``fallback`` event travels on another key than the
outcome) rather than go on with a trajectory that is not the one asked for.

Samples of different keys reach the session on different threads, in no common order; every frame,
outcome and ``fallback`` event carries the server's episode number, and after a ``reset`` the backend
keeps only those of the episode its ``reset`` reply names.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import zenoh

from protocol import Action, ActionBatch, Event, Frame, Keys, ProtocolError, decode, encode
from protocol import Outcome as WireOutcome
from protocol.keys import check_id
from protocol.zenoh_config import BLOCK, make_config
from sim_server.control import ControlClient, ControlError, open_session
from sim_server.core.actions import Reroute
from sim_server.core.config import SimConfig
from sim_server.core.features import OBS_DIM, observation_layout
from sim_server.core.routes import route_table
from sim_server.core.scenario import Scenario, load_scenario
from sim_server.core.simulation import REWARD_TERMS, STREAM_TRAFFIC, EpisodeSpec
from sim_server.core.terminal import CODE as TERMINAL_CODE
from sim_server.core.traffic import aircraft_id, generate_flights
from sim_server.frames import wire_reroute

from ..wire import batch_from_frame
from .backend import Frame as EnvFrame
from .backend import Outcome
from .errors import EnvError

log = logging.getLogger(__name__)

CHECKED_KEYS = ("task", "scenario", "traffic.fleet_size", "traffic.window_h")
"""Config fields always compared with the sim's (plus every override key the env was given)."""


def _flat(d: Mapping[str, Any], head: str = "") -> dict[str, Any]:
    """A nested config dict as ``{"traffic.fleet_size": 10, ...}``, tuples as lists (JSON-normalised)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{head}{k}"
        if isinstance(v, Mapping):
            out.update(_flat(v, key + "."))
        else:
            out[key] = json.loads(json.dumps(v))
    return out


class RemoteBackend:
    """A running ``aamcm sim`` in lockstep, as a :class:`~agent_client.envs.backend.Backend`.

    ``connect``: the sim's endpoint(s), e.g. ``"tcp/127.0.0.1:7447"``; ``sim_id``: its ``--sim-id``.
    ``task`` / ``config`` / ``overrides``: what the env expects; the sim must run that task with that
    fleet and window (and every overridden field; every field when ``config`` is given), else
    :class:`EnvError`. The backend's :attr:`config` is then the sim's own. ``host_id``: the agent-host id
    (default ``gym-<pid>``). ``timeout``: seconds to reach the sim and get its answers;
    ``step_timeout``: longest wait for a step's outcome and next frame. Close it (or the env) when done:
    that releases the aircraft and closes the zenoh session.
    """

    max_episodes = 1
    """A sim runs one episode at a time: ``reset`` takes one traffic day."""

    def __init__(
        self,
        connect: str | Sequence[str],
        sim_id: str,
        *,
        task: str | None = None,
        config: SimConfig | None = None,
        overrides: Mapping[str, Any] | None = None,
        host_id: str | None = None,
        timeout: float = 10.0,
        step_timeout: float = 60.0,
        prefix: str = "aamcm",
        zenoh_mode: str | None = "client",
        zenoh_config: str | None = None,
    ) -> None:
        self.connect = [connect] if isinstance(connect, str) else list(connect)
        self.endpoint = ", ".join(self.connect) or "(zenoh config)"
        self.sim_id = sim_id
        self.host = host_id or f"gym-{os.getpid()}"
        self.timeout = float(timeout)
        self.step_timeout = float(step_timeout)
        try:
            self.keys = Keys(sim_id, prefix=prefix)
            check_id(self.host, "host id")
            cfg = make_config(mode=zenoh_mode, connect=self.connect, config_file=zenoh_config)
        except ValueError as e:
            raise EnvError(f"remote backend: {e}") from None
        self._session: zenoh.Session | None = None
        self._decl: list[Any] = []
        self._inbox: queue.SimpleQueue = queue.SimpleQueue()
        self._claimed = False
        self._frames: dict[int, Frame] = {}
        self._outcomes: dict[int, WireOutcome] = {}
        self._late: list[Event] = []  # fallback events naming this host (it answered too late)
        self._gone = False
        self._episode: int | None = None  # the server's episode number of our last reset (None: none yet)
        self._frame: Frame | None = None  # the wire frame the env acts on now
        self._live_obs = np.zeros((0, OBS_DIM), np.float32)
        self._seed_day: tuple[int, int] | None = None
        self._flight_ids: list[str] | None = None
        self._done = True
        try:
            self._session = open_session(lambda: cfg, self.timeout)
        except zenoh.ZError as e:
            raise EnvError(f"remote backend: cannot reach an aamcm sim at {self.endpoint} within "
                           f"{self.timeout:g} s ({e}); is `aamcm sim --sim-id {sim_id} --listen ENDPOINT` "
                           "running there?") from None
        try:
            self._ctl = ControlClient(self._session, sim_id, prefix=prefix)
            try:
                self._ctl.wait_server(self.timeout)
                info = self._ctl.call("info", timeout=self.timeout).data
            except ControlError as e:
                raise EnvError(f"remote backend: no aamcm sim {sim_id!r} answered at {self.endpoint} within "
                               f"{self.timeout:g} s ({e}); check the sim id and the endpoint") from None
            self.info = info
            self.config = self._check(info, task, config, overrides)
            self.scenario: Scenario = load_scenario(str(info["scenario"]))
            self.obs_dim = observation_layout(self.scenario.n_vertiports).dim  # 128 on nyc
            if int(info.get("obs_dim", self.obs_dim)) != self.obs_dim:
                raise EnvError(f"remote backend: sim {sim_id!r} sends observations of {info.get('obs_dim')} "
                               f"features, but its scenario {info['scenario']!r} has {self.obs_dim}")
            self._live_obs = np.zeros((0, self.obs_dim), np.float32)
            if info.get("mode") != "lockstep":
                raise EnvError(f"remote backend: sim {sim_id!r} at {self.endpoint} runs in {info.get('mode')!r} "
                               "mode; the envs need a sim that waits for their actions: `aamcm sim --mode lockstep`")
            self.lockstep_timeout = float(info.get("lockstep_timeout_s") or 0.0)
            self._declare()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ set-up
    def _check(self, info: dict[str, Any], task: str | None, config: SimConfig | None,
               overrides: Mapping[str, Any] | None) -> SimConfig:
        from ._common import build_config

        where = f"sim {self.sim_id!r} at {self.endpoint}"
        if not isinstance(info.get("config"), dict):
            raise EnvError(f"remote backend: {where} does not report its config in `info` (an older server); "
                           "update it")
        try:
            theirs = SimConfig.from_dict(info["config"])
        except Exception as e:
            raise EnvError(f"remote backend: {where} reports a config this build cannot read: {e}") from None
        if task is None and config is None:
            return theirs
        want = build_config(task or theirs.task, config, overrides)
        a, b = _flat(theirs.to_dict()), _flat(want.to_dict())
        keys = list(b) if config is not None else [*CHECKED_KEYS, *(k for k in (overrides or {}) if k not in
                                                                    CHECKED_KEYS)]
        diff = [k for k in keys if a.get(k, "(absent)") != b.get(k, "(absent)")]
        if diff:
            shown = "; ".join(f"{k}: sim {a.get(k, '(absent)')!r}, env {b.get(k, '(absent)')!r}" for k in diff[:6])
            more = f" (and {len(diff) - 6} more)" if len(diff) > 6 else ""
            flags = f"--task {want.task} --fleet {want.traffic.fleet_size} --window-h {want.traffic.window_h:g}"
            raise EnvError(f"remote backend: {where} runs another simulation than this env asks for: {shown}{more}. "
                           f"Start the sim to match (e.g. `aamcm sim {flags} ...`) or give the env its task and "
                           "overrides")
        return theirs

    def _declare(self) -> None:
        s, k, inbox = self._session, self.keys, self._inbox

        def enqueue(what: str):
            def cb(sample: zenoh.Sample) -> None:
                try:
                    inbox.put((what, sample.payload.to_bytes()))
                except Exception:  # never raise into zenoh
                    pass
            return cb

        def on_server(sample: zenoh.Sample) -> None:
            try:
                inbox.put(("server", sample.kind == zenoh.SampleKind.PUT))
            except Exception:
                pass

        self._decl.append(s.declare_subscriber(k.frame(), enqueue("frame")))
        self._decl.append(s.declare_subscriber(k.outcome(), enqueue("outcome")))
        self._decl.append(s.declare_subscriber(k.events(), enqueue("event")))
        self._decl.append(s.liveliness().declare_subscriber(k.server_token(), on_server, history=True))
        self._pub = s.declare_publisher(k.actions(self.host), congestion_control=BLOCK)
        self._decl.append(self._pub)
        self._decl.append(s.liveliness().declare_token(k.host_token(self.host)))

    def _claim(self) -> None:
        rep = self._call("claim", {"host": self.host, "patterns": ["*"], "kind": "gym", "subscribes": "frame"})
        self._claimed = True
        log.info("host %s claimed %d aircraft of sim %s", self.host, len(rep.data.get("aircraft", [])), self.sim_id)

    def _call(self, verb: str, args: dict[str, Any] | None = None, timeout: float | None = None):
        self._require()
        try:
            return self._ctl.call(verb, args, timeout=timeout or max(self.timeout, 30.0))
        except ControlError as e:
            if self._gone or not self._ctl.server_alive(timeout=1.0):
                raise self._lost() from None
            raise EnvError(f"remote backend: {verb} on sim {self.sim_id!r} at {self.endpoint} failed: {e}") from None

    # ------------------------------------------------------------------ messages
    def _lost(self) -> EnvError:
        self._gone = True
        return EnvError(f"remote backend: lost the connection to sim {self.sim_id!r} at {self.endpoint} (its "
                        "server token went away: the sim stopped, crashed or the network dropped)")

    def _take(self, item: tuple) -> None:
        what = item[0]
        if what == "server":
            log.debug("remote backend: server token %s", "present" if item[1] else "gone")
            if not item[1]:
                self._gone = True
            return
        # messages of different keys reach us on different threads, in no common order: the server's episode
        # number on frames, outcomes and fallback events tells the episode of our last reset from the one before
        ep = self._episode
        if ep is None:
            return
        try:
            if what == "frame":
                f = decode(item[1], Frame, sim=self.sim_id)
                if f.episode is None or f.episode == ep:
                    self._frames[f.step] = f
            elif what == "outcome":
                o = decode(item[1], WireOutcome, sim=self.sim_id)
                if o.episode == ep:
                    self._outcomes[o.step] = o
            elif what == "event":
                e = decode(item[1], Event, sim=self.sim_id)
                if (e.kind == "fallback" and e.data.get("host") == self.host and e.data.get("episode") == ep
                        and e.data.get("reason") in ("timeout", "rejected")):
                    self._late.append(e)
        except ProtocolError as e:
            log.warning("remote backend: rejected a %s message of sim %s: %s", what, self.sim_id, e)

    def _drain(self) -> None:
        while True:
            try:
                self._take(self._inbox.get_nowait())
            except queue.Empty:
                return

    def _wait(self, table: dict, step: int, what: str) -> Any:
        """The ``what`` message (frame / outcome) of ``step``; EnvError on timeout or a lost server."""
        deadline = time.monotonic() + self.step_timeout
        while step not in table:
            self._check_lockstep()
            if self._gone:
                raise self._lost()
            left = deadline - time.monotonic()
            if left <= 0:
                alive = self._ctl.server_alive(timeout=1.0)
                if not alive:
                    raise self._lost()
                raise EnvError(f"remote backend: no {what} of step {step} from sim {self.sim_id!r} at {self.endpoint} "
                               f"within {self.step_timeout:g} s (is the sim paused, or not in lockstep?)")
            try:
                self._take(self._inbox.get(timeout=min(left, 0.5)))
            except queue.Empty:
                pass
        return table.pop(step)

    def _check_lockstep(self) -> None:
        if self._late:
            e = self._late[0]
            self._late.clear()
            n = len(e.data.get("aircraft", []))
            if e.data.get("reason") == "rejected":
                raise EnvError(f"remote backend: sim {self.sim_id!r} rejected this env's actions for {n} aircraft at "
                               f"step {e.step} and flew its fallback instead (see its errors key / log); the "
                               "trajectory is no longer the one asked for; reset")
            raise EnvError(f"remote backend: sim {self.sim_id!r} flew its fallback for {n} "
                           f"aircraft at step {e.step} because this env's actions did not arrive within its lockstep "
                           f"timeout ({self.lockstep_timeout:g} s); the trajectory is no longer the one asked for. "
                           "Start the sim with a larger --lockstep-timeout (longer than any pause between steps), "
                           "then reset")

    # ------------------------------------------------------------------ protocol
    def reset(self, seed: int, day: int | Sequence[int] = 0) -> EnvFrame:
        if not isinstance(day, int | np.integer):
            days = [int(d) for d in day]
            if len(days) != 1:
                raise EnvError(f"a remote sim runs one episode at a time; reset got {len(days)} days (use "
                               "num_episodes=1, or the local backend for batches)")
            day = days[0]
        self._require()
        if not self._claimed:
            self._claim()
        self._episode = None  # what arrives before the reply is of the episode before the reset
        self._drain()
        self._frames.clear()
        self._outcomes.clear()
        self._late.clear()
        rep = self._call("reset", {"seed": int(seed), "day": int(day)})
        if rep.data.get("task") != self.config.task:
            raise EnvError(f"remote backend: sim {self.sim_id!r} reset to task {rep.data.get('task')!r}, expected "
                           f"{self.config.task!r}")
        if type(rep.data.get("episode")) is not int:
            raise EnvError(f"remote backend: sim {self.sim_id!r} does not number its episodes (an older server); "
                           "update it")
        self._episode = rep.data["episode"]
        self._seed_day = (int(seed), int(day))
        self._flight_ids = None
        self._done = False
        frame = self._wait(self._frames, 0, "frame")
        return self._env_frame(frame, None, set())

    def step(self, actions: np.ndarray, reroutes: Mapping[int, Reroute] | None = None) -> EnvFrame:
        f = self._frame
        if f is None:
            raise EnvError("the backend has not been reset (or was closed); call reset() first")
        if self._done:
            raise EnvError("every episode of this backend is over; call reset()")
        a = np.asarray(actions)
        n = len(f.acids)
        if a.shape != (n,):
            raise EnvError(f"expected {n} actions, one per live row of the last frame, got shape {a.shape}")
        self._drain()
        self._check_lockstep()
        if self._gone:
            raise self._lost()
        k = f.step
        if n:
            if any(s > k for s in self._frames):
                raise EnvError(f"remote backend: sim {self.sim_id!r} moved past step {k} before this env answered "
                               f"it (lockstep timeout {self.lockstep_timeout:g} s); start the sim with a larger "
                               "--lockstep-timeout, then reset")
            acts = [Action(acid, k, int(v) if v >= 0 else None, None, self.host, f.t)
                    for acid, v in zip(f.acids, a.tolist(), strict=True)]
            for i, r in (reroutes or {}).items():
                acts[int(i)].reroute = wire_reroute(self.scenario, r)
            self._pub.put(encode(ActionBatch(host=self.host, step=k, actions=acts, t=f.t), self.sim_id, check=False))
        out = self._wait(self._outcomes, k, "outcome")
        nxt = None if out.done else self._wait(self._frames, k + 1, "frame")
        self._drain()
        self._check_lockstep()  # a fallback event of this step may come after its outcome (another key)
        return self._env_frame(nxt, out, set(f.flights))

    def flight_ids(self, episode: int = 0) -> list[str]:
        if self._seed_day is None:
            raise EnvError("the backend has not been reset (or was closed); call reset() first")
        if episode != 0:
            raise EnvError(f"a remote sim runs one episode (episode 0), not episode {episode}")
        if self._flight_ids is None:  # the schedule is a function of the config, the seed and the day
            seed, day = self._seed_day
            cfg = self.config
            ft = generate_flights(self.scenario, route_table(self.scenario), cfg.traffic, cfg.energy,
                                  EpisodeSpec(seed, day).rng(STREAM_TRAFFIC))
            self._flight_ids = [f"{aircraft_id(int(a))}.{int(g)}" for a, g in zip(ft.aircraft, ft.leg, strict=True)]
        return list(self._flight_ids)

    def close(self) -> None:
        s, self._session = self._session, None
        if s is None:
            return
        try:
            if self._claimed and not self._gone:
                try:
                    self._ctl.request("release", {"host": self.host}, timeout=2.0)
                except Exception:
                    pass
            for d in reversed(self._decl):
                try:
                    d.undeclare()
                except Exception:
                    pass
            self._decl.clear()
        finally:
            try:
                s.close()
            except Exception:
                pass
        self._frame = None
        self._done = True

    def __enter__(self) -> RemoteBackend:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:  # an env dropped without close(): do not keep the session (and the process) alive
        try:
            self.close()
        except Exception:
            pass

    # ------------------------------------------------------------------ helpers
    @property
    def n_episodes(self) -> int:
        return 0 if self._seed_day is None else 1

    def _require(self) -> None:
        if self._session is None:
            raise EnvError("the remote backend is closed")

    def _env_frame(self, f: Frame | None, out: WireOutcome | None, before: set[str]) -> EnvFrame:
        """The env's frame of wire frame ``f`` (None: the window closed) with the outcome of the step that led
        to it, rows aligned with the previous frame's (the actions sent)."""
        outcome = None if out is None else self._outcome(out, f)
        if f is None:
            self._done = True
            self._frame = _empty_frame(out.step + 1, out.t, self.obs_dim)
            live = batch_from_frame(self._frame, [], self.scenario)
            self._live_obs = np.zeros((0, self.obs_dim), np.float32)
            return EnvFrame(live=live, episode=np.zeros(0, dtype=np.int64), new=np.zeros(0, dtype=bool),
                            done=np.ones(1, dtype=bool), outcome=outcome)
        if f.owners is not None:
            other = [(a, o) for a, o in zip(f.acids, f.owners, strict=True) if o != self.host]
            if other:
                acid, owner = other[0]
                who = f"host {owner!r}" if owner else "no host (the server's fallback)"
                raise EnvError(f"remote backend: aircraft {acid} of sim {self.sim_id!r} is controlled by {who}, not "
                               f"by this env ({self.host!r}); {len(other)} aircraft in all. The env must own every "
                               "aircraft: stop the other agent hosts")
        n = len(f.acids)
        live = batch_from_frame(f, list(range(n)), self.scenario)
        live.obs = np.array(f.obs, dtype=np.float32)  # writable, independent of the payload
        self._frame = f
        self._live_obs = live.obs
        new = np.fromiter((fl not in before for fl in f.flights), dtype=bool, count=n)
        return EnvFrame(live=live, episode=np.zeros(n, dtype=np.int64), new=new, done=np.zeros(1, dtype=bool),
                        outcome=outcome)

    def _outcome(self, out: WireOutcome, nxt: Frame | None) -> Outcome:
        prev = self._frame
        m = len(prev.acids)
        reward = np.zeros(m)
        terms = np.zeros((m, len(REWARD_TERMS)))
        terminal = np.full(m, -1, dtype=np.int8)
        next_obs = self._live_obs.copy()
        row_of = {a: i for i, a in enumerate(out.acids)}
        ended = {i: j for j, i in enumerate(out.ended())}
        nrow = {a: i for i, a in enumerate(nxt.acids)} if nxt is not None else {}
        for i, acid in enumerate(prev.acids):
            r = row_of.get(acid)
            if r is None:  # removed by a stack command before the step
                log.warning("remote backend: aircraft %s has no outcome at step %d", acid, out.step)
                continue
            reward[i] = out.reward[r]
            terms[i] = out.terms[r]
            name = out.terminals[r]
            if name:
                terminal[i] = TERMINAL_CODE[name]
                next_obs[i] = out.final_obs[ended[r]]
            elif acid in nrow:
                next_obs[i] = nxt.obs[nrow[acid]]
        return Outcome(reward=reward, terms=terms, terminal=terminal, next_obs=next_obs)


def _empty_frame(step: int, t: float, obs_dim: int = OBS_DIM) -> Frame:
    z = np.zeros(0)
    return Frame(step=step, t=t, acids=[], flights=[], obs=np.zeros((0, obs_dim), np.float32), lat=z, lon=z, alt_m=z,
                 heading_deg=z, tas_mps=z, gs_mps=z, energy_kwh=z, energy_rate_kw=z, p_casualty=z, types=[],
                 origins=[], destinations=[], targets=[], modes=[])
