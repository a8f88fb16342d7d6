"""The zenoh side of recordings: ``aamcm record`` (subscribe to a sim's whole key space, write every sample)
and ``aamcm replay`` (publish a recording back at its original pace × speed).

zenoh rules of the project hold: multicast scouting off and explicit endpoints (``make_config``),
sessions closed in ``with`` blocks, callbacks that only enqueue. The main thread writes the file, so a
SIGINT / SIGTERM closes the recording cleanly (summary and footer); a SIGKILL leaves a file readable up
to its last flushed chunk (the recorder flushes at least once a second).
"""

from __future__ import annotations

import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import msgpack

from protocol import keys as K

from . import layout
from .reader import Recording, read_recording
from .writer import DEFAULT_CHUNK_SIZE, DEFAULT_MIN_FREE_BYTES, Recorder, RecordingError

END_WHATS = ("window_end", "stopped")
"""``data.what`` of the server's closing ``info`` event: the episode window ended, or the server stopped."""

END_GRACE_S = 0.5
"""How long the recorder keeps listening after the end-of-episode event (trailing clock, events)."""


def is_end_event(payload: bytes) -> bool:
    """True for the server's end-of-episode event (``info`` with ``what`` window_end / stopped)."""
    try:
        m = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception:
        return False
    if not isinstance(m, dict) or m.get("kind") != "event":
        return False
    d = m.get("data")
    if m.get("event") == "info" and isinstance(d, dict):
        return d.get("what") in END_WHATS or d.get("episode_end") is True
    return False


class _Signals:
    """SIGINT/SIGTERM set ``stop`` (main thread only); restores the old handlers on exit."""

    def __init__(self, stop: threading.Event) -> None:
        self.stop = stop
        self.old: dict[int, Any] = {}

    def __enter__(self) -> _Signals:
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self.old[sig] = signal.signal(sig, lambda *_: self.stop.set())
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, h in self.old.items():
            signal.signal(sig, h)


LOST_AFTER_S = 3.0
"""Quiet time [s] after which the recorder asks whether the server's liveliness token is still there."""

LAG_REPORT_S = 1.0
"""The recorder says how far behind it is when the sample it writes arrived more than this long ago [s]."""


def record(
    sim_id: str,
    zconfig,
    out: str | Path,
    *,
    prefix: str = K.PREFIX,
    duration: float | None = None,
    until_end: bool = False,
    min_free_bytes: int = DEFAULT_MIN_FREE_BYTES,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
    flush_interval_s: float = 1.0,
    timeout: float | None = None,
    reconnect_timeout: float | None = None,
    connect_timeout: float = 30.0,
    health_file: str | Path | None = None,
    say: Callable[[str], None] = lambda s: print(s, flush=True),
    stop: threading.Event | None = None,
) -> int:
    """Record sim ``sim_id`` into ``out`` until stopped (signal, ``stop`` set, ``duration`` elapsed, or with
    ``until_end`` the server's end-of-episode event). ``zconfig``: a ``zenoh.Config`` or a function that
    makes one (retried for ``connect_timeout`` s while nothing listens at its endpoint).

    Returns 0; 1 when writing failed midway (the file then holds everything up to the failure), when it never
    reached the sim (no server token and no sample of its key space; also after ``timeout`` s without the
    sim), or when a lost server did not come back within ``reconnect_timeout`` s.

    When the server's token appears, the recorder asks it ``info``; if no reset event has been recorded by
    the time the reply arrives (the recorder joined after it), the reply's reset data (config, seed, day,
    task, scenario, plugins, version) and the step the sim is at go into an ``aamcm.reset`` metadata
    record with ``source: "info"``, so that ``aamcm verify`` can still rebuild an episode recorded from
    its step 0.

    A server that goes away without its end-of-episode event (SIGKILL, a crash, a lost link: its token
    goes, or nothing comes and the token does not answer for a few seconds) is *lost*: the recorder says
    so, closes the chunk in progress (nothing written is lost), writes a ``server`` presence record
    (``alive: false``) and an ``aamcm.segment`` metadata record, and records on; when a server with the same
    sim id comes back, its messages form the next segment of the same file (``aamcm verify`` checks each
    segment up to where it was cut). While the writer falls behind the arrivals by more than a second it
    says by how much."""
    import zenoh

    from sim_server.control import open_session

    keys = K.Keys(sim_id, prefix=prefix)
    rec = Recorder(out, sim=sim_id, prefix=prefix, chunk_size=chunk_size, flush_interval_s=flush_interval_s,
                   min_free_bytes=min_free_bytes, writer_name="aamcm record")  # fails before subscribing
    stop = stop or threading.Event()
    inbox: queue.SimpleQueue = queue.SimpleQueue()
    heard = [time.monotonic()]  # last sample of the sim's space (any thread)

    def on_sample(s) -> None:
        try:
            inbox.put(("s", str(s.key_expr), s.payload.to_bytes(), time.time_ns()))
            heard[0] = time.monotonic()
        except Exception:  # never raise into zenoh
            pass

    def on_token(s) -> None:
        try:
            inbox.put(("l", str(s.key_expr), s.kind == zenoh.SampleKind.PUT, time.time_ns()))
        except Exception:
            pass

    make = zconfig if callable(zconfig) else (lambda: zconfig)
    rc = 0
    t0 = time.monotonic()
    end_at: float | None = None
    ended = False  # the server's end-of-episode event was recorded since it appeared
    server_seen = False
    server_alive = False
    lost_at: float | None = None
    gone_at: float | None = None  # the server's token went away then, and no end event has come yet
    segments = 1
    info_asked: threading.Thread | None = None
    max_lag = 0.0
    last_lag_say = 0.0
    health_t = 0.0
    why = "stopped"

    def lost(how: str) -> None:
        nonlocal server_alive, lost_at
        server_alive = False
        lost_at = time.monotonic()
        rec.flush()  # everything so far is on disk
        rec.add_metadata(layout.META_SEGMENT, {"index": segments, "event": "server_lost", "how": how,
                                               "message": rec.messages, "wall_ns": time.time_ns()})
        say(f"aamcm record: lost the sim server {sim_id!r} ({how}); recording on, waiting for it to come back")

    try:
        with _Signals(stop), open_session(make, connect_timeout) as session:
            decl = [session.declare_subscriber(keys.everything(), on_sample),
                    session.liveliness().declare_subscriber(keys.everything(), on_token, history=True)]
            _watch_server(session, keys, heard, inbox, stop)  # ends with `stop`
            try:
                say(f"aamcm record: recording {keys.everything()} to {rec.path}")
                while not stop.is_set():
                    try:
                        item = inbox.get(timeout=0.1)
                    except queue.Empty:
                        item = None
                    n = 0
                    while item is not None:
                        if item[0] == "s":
                            _, key, payload, wall = item
                            rec.write(key, payload, None, wall)
                            lag = time.time() - wall / 1e9
                            max_lag = max(max_lag, lag)
                            if lag > LAG_REPORT_S and time.monotonic() - last_lag_say > 5.0:
                                last_lag_say = time.monotonic()
                                say(f"aamcm record: behind by {lag:.1f} s ({inbox.qsize()} samples waiting)")
                            if key == keys.events() and is_end_event(payload):
                                ended = True
                                if gone_at is not None:  # the token went first: an end all the same
                                    server_alive, gone_at = False, None
                                if until_end and end_at is None:
                                    end_at = time.monotonic()
                        elif item[0] == "i":
                            _reset_from_info(rec, item[1], say)
                        elif item[0] == "quiet":
                            if server_alive:
                                rec.write_presence(keys.server_token(), False, time.time_ns())
                                lost("no sample and no liveliness token for a few seconds")
                        else:
                            _, key, alive, wall = item
                            rec.write_presence(key, alive, wall)
                            if key == keys.server_token():
                                if alive and gone_at is not None:
                                    gone_at = None  # back before it counted as lost
                                elif alive and not server_alive:
                                    server_alive = True
                                    if server_seen:
                                        segments += 1
                                        rec.add_metadata(layout.META_SEGMENT, {
                                            "index": segments, "event": "server_back", "message": rec.messages,
                                            "wall_ns": time.time_ns()})
                                        say(f"aamcm record: the sim server {sim_id!r} is back; recording on "
                                            f"(segment {segments})")
                                    lost_at = None
                                    server_seen = True
                                    ended = False
                                    if info_asked is None:
                                        info_asked = _ask_info(session, sim_id, prefix, inbox, stop)
                                elif not alive and server_alive:
                                    gone_at = time.monotonic()  # lost, unless its end event follows at once
                        n += 1
                        try:
                            item = inbox.get_nowait() if n < 10_000 else None
                        except queue.Empty:
                            item = None
                    now = time.monotonic()
                    if gone_at is not None and now - gone_at >= END_GRACE_S:
                        # the token went and no end-of-episode event came (zenoh may deliver the token's removal
                        # before the last samples; END_GRACE_S tells the two apart)
                        gone_at = None
                        if ended:
                            server_alive = False
                        else:
                            lost("its liveliness token went away")
                    if health_file is not None and now - health_t >= 1.0:
                        health_t = now
                        _touch(health_file)
                    if duration is not None and now - t0 >= duration:
                        why = f"duration {duration:g} s"
                        break
                    if end_at is not None and now - end_at >= END_GRACE_S:
                        why = "end of episode"
                        break
                    if timeout and not server_seen and rec.messages == 0 and now - t0 >= timeout:
                        why = f"no sim within --timeout {timeout:g} s"
                        break
                    if reconnect_timeout and lost_at is not None and now - lost_at >= reconnect_timeout:
                        why = f"the lost server did not come back within {reconnect_timeout:g} s"
                        rc = 1
                        break
                    rec.maybe_flush()
            finally:
                if info_asked is not None:
                    info_asked.join(timeout=1.0)
                for d in reversed(decl):
                    try:
                        d.undeclare()
                    except Exception:
                        pass
                while True:  # what arrived before the undeclare
                    try:
                        item = inbox.get_nowait()
                    except queue.Empty:
                        break
                    if item[0] == "s":
                        rec.write(item[1], item[2], None, item[3])
                    elif item[0] == "i":
                        _reset_from_info(rec, item[1], say)
    except RecordingError as e:
        say(f"aamcm record: error: {e}")
        rc = 1
    finally:
        stop.set()  # ends the watch thread
        try:
            rec.close()
        except RecordingError as e:
            say(f"aamcm record: error closing {rec.path}: {e}")
            rc = 1
    size = rec.path.stat().st_size if rec.path.exists() else 0
    lag = f"; at most {max_lag:.2f} s behind" if max_lag > LAG_REPORT_S else ""
    say(f"aamcm record: {why}; wrote {rec.messages} messages ({size / 1e6:.2f} MB) to {rec.path}"
        + (f" in {segments} segments" if segments > 1 else "") + lag)
    if not server_seen and not rec.sim_samples:
        print(f"aamcm record: warning: never reached sim {sim_id!r}: no server token and no message under "
              f"{keys.everything()} (is the sim running, with this sim id, at the endpoint?)", file=sys.stderr)
        rc = 1
    return rc


def _touch(path: str | Path) -> None:
    try:
        Path(path).write_text(f"{time.time():.3f}\n")
    except OSError:
        pass


def _watch_server(session, keys: K.Keys, heard: list[float], inbox: queue.SimpleQueue,
                  stop: threading.Event) -> threading.Thread:
    """A worker that, when nothing has arrived for LOST_AFTER_S seconds, asks whether the server's token is
    still there; two misses in a row put ``("quiet",)`` in ``inbox`` (a server lost without a word)."""

    def work() -> None:
        misses = 0
        while not stop.wait(1.0):
            if time.monotonic() - heard[0] < LOST_AFTER_S:
                misses = 0
                continue
            try:
                alive = any(r.ok is not None for r in session.liveliness().get(keys.server_token(), timeout=1.0))
            except Exception:
                alive = False
            if alive:
                misses = 0
                heard[0] = time.monotonic()
            else:
                misses += 1
                if misses == 2:
                    inbox.put(("quiet",))

    th = threading.Thread(target=work, daemon=True, name="record-watch")
    th.start()
    return th


def _ask_info(session, sim_id: str, prefix: str, inbox: queue.SimpleQueue, stop: threading.Event,
              attempts: int = 3, timeout: float = 3.0) -> threading.Thread:
    """Ask the server ``info`` from a worker thread (the main thread keeps writing); the reply's data lands
    in ``inbox`` as ``("i", data)``."""
    from sim_server.control import ControlClient

    def work() -> None:
        ctl = ControlClient(session, sim_id, prefix=prefix)
        for _ in range(attempts):
            if stop.is_set():
                return
            try:
                rep = ctl.request("info", timeout=timeout)
            except Exception:  # no reply yet (queryable not routed), or the session is closing
                time.sleep(0.2)
                continue
            if rep.ok:
                inbox.put(("i", dict(rep.data, step=rep.data.get("step", rep.step), t=rep.data.get("t", rep.t))))
            return

    th = threading.Thread(target=work, daemon=True, name="record-info")
    th.start()
    return th


def _reset_from_info(rec: Recorder, data: dict, say: Callable[[str], None]) -> None:
    """Store the reset data of an ``info`` reply, unless a reset event was recorded (it says more: where)."""
    if rec.resets_written or not isinstance(data.get("config"), dict):
        return
    rec.add_reset_from_info(data)
    say(f"aamcm record: joined sim {data.get('sim')} at step {data.get('step')} after its reset event; reset data "
        "taken from its info reply")


# ---------------------------------------------------------------------------------------------- replay

REPLAY_SKIP = ("ctl", "swap", "host", "server", "raw")
"""Channel kinds not republished: queries and replies, liveliness records, undecodable samples."""


def _rename(key: str, payload: bytes, prefix: str, new_sim: str) -> tuple[str, bytes]:
    head = prefix + "/"
    rest = key[len(head):].split("/", 1)
    key2 = f"{head}{new_sim}/{rest[1]}" if len(rest) == 2 else key
    try:
        m = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception:
        return key2, payload
    if isinstance(m, dict) and "sim" in m:
        m["sim"] = new_sim
        payload = msgpack.packb(m, use_bin_type=True)
    return key2, payload


class _ReplayCtl:
    """Minimal control queryable of a replay: ``info`` describes the recording, ``claim`` / ``release``
    succeed (so an agent host can attach: the frames then name it as the owner of the aircraft it claimed),
    every other verb answers ``ok: false`` (a replay is read-only; the agents' actions change nothing)."""

    def __init__(self, sim: str, rec: Recording) -> None:
        self.sim = sim
        self.rec = rec
        self.lock = threading.Lock()
        self.claims: dict[str, list[str]] = {}  # host -> patterns, latest claim last
        self.step = 0
        self.t = 0.0
        self.acids: list[str] = []
        r = rec.resets()
        self.reset = r[0] if r else {}
        self.vertiports: list[dict[str, Any]] = []
        try:
            from sim_server.core.config import SimConfig
            from sim_server.core.scenario import load_scenario

            name = SimConfig.from_dict(self.reset["config"]).scenario if "config" in self.reset else \
                self.reset.get("scenario", "nyc")
            sc = load_scenario(name)
            self.vertiports = [{"id": v, "name": n, "lat": float(a), "lon": float(b)} for v, n, (a, b) in
                               zip(sc.vertiport_ids, sc.vertiport_names, sc.vertiport_latlon.tolist(), strict=True)]
        except Exception:
            pass

    def owner(self, acid: str) -> str:
        """The host that claimed ``acid`` last ("" for none)."""
        import fnmatch

        with self.lock:
            items = list(self.claims.items())
        for host, pats in reversed(items):
            if any(fnmatch.fnmatchcase(acid, p) for p in pats):
                return host
        return ""

    def with_owners(self, kind: str, payload: bytes) -> bytes:
        """A frame / state payload whose owners are the replay's claimants (unchanged while nobody claims)."""
        if not self.claims or kind not in ("frame", "state"):
            return payload
        try:
            m = msgpack.unpackb(payload, raw=False, strict_map_key=False)
            if kind == "frame":
                m["owners"] = [self.owner(a) for a in m["acids"]]
            else:
                m["owner"] = self.owner(m["acid"]) or None
            return msgpack.packb(m, use_bin_type=True)
        except Exception:
            return payload

    def __call__(self, query) -> None:
        from protocol import ACTION_NAMES, FEATURE_NAMES, N_ACTIONS, OBS_DIM, SCHEMA_VERSION, ControlReply, encode
        from protocol.codec import decode_request
        from protocol.validation import ProtocolError

        try:
            key = str(query.key_expr)
            try:
                p = query.payload
                req = decode_request(p.to_bytes() if p is not None else None, key=key, sim=self.sim)
            except ProtocolError as e:
                rep = ControlReply(ok=False, error=f"{e.reason}: {e.detail}")
            else:
                if req.verb == "info":
                    rep = ControlReply(ok=True, data={
                        "sim": self.sim, "schema_version": SCHEMA_VERSION, "mode": "replay", "replay": True,
                        "source": str(self.rec.path), "paused": False, "step": self.step, "t": self.t,
                        "task": self.reset.get("task"), "seed": self.reset.get("seed"), "day": self.reset.get("day"),
                        "scenario": self.reset.get("scenario"), "airborne": len(self.acids), "aircraft": self.acids,
                        "hosts": {}, "publishes": ["frame", "states"], "n_actions": N_ACTIONS,
                        "action_names": list(ACTION_NAMES), "obs_dim": OBS_DIM, "feature_names": list(FEATURE_NAMES),
                        "decision_interval_s": (self.reset.get("config") or {}).get("decision_dt_s", 5.0),
                        "vertiports": self.vertiports})
                elif req.verb in K.SERVER_HOST_VERBS:
                    host = K.parse(key).host  # the key's host, as the server takes it
                    with self.lock:
                        if req.verb == "claim" and isinstance(host, str):
                            self.claims.pop(host, None)
                            self.claims[host] = [str(p) for p in req.args.get("patterns") or []]
                        elif isinstance(host, str):
                            self.claims.pop(host, None)
                    mine = [a for a in self.acids if self.owner(a) == host]
                    rep = ControlReply(ok=True, data={"aircraft": mine, "taken": {}})
                else:
                    rep = ControlReply(ok=False, error=f"{req.verb}: this is a replay of {self.rec.path.name} "
                                                       "(read-only)")
            rep.step, rep.t = self.step, self.t
            query.reply(query.key_expr, encode(rep, self.sim))
        except Exception:  # never raise into zenoh
            pass
        finally:
            try:
                query.drop()
            except Exception:
                pass


def replay(
    source: str | Path | Recording,
    zconfig,
    *,
    speed: float = 1.0,
    new_sim: str | None = None,
    prefix: str = K.PREFIX,
    kinds: Sequence[str] | None = None,
    wait_s: float = 5.0,
    wait_hosts: int = 0,
    serve_ctl: bool = True,
    say: Callable[[str], None] = lambda s: print(s, flush=True),
    stop: threading.Event | None = None,
) -> int:
    """Publish the recording's messages in file order, paced by their recorded wall-clock times divided by
    ``speed`` (0: as fast as possible). ``new_sim``: publish under another sim id (keys and payloads).
    ``kinds``: only these channel kinds (default: all but ctl, liveliness and raw). Waits up to ``wait_s``
    for a subscriber of the frame key before starting (samples put before a subscription reaches us are
    lost), and ``wait_hosts``: for that many agent hosts to claim aircraft. With ``serve_ctl`` it also
    declares the server liveliness token and answers ``ctl/*``."""
    import zenoh

    from protocol.zenoh_config import BLOCK

    if wait_hosts and not serve_ctl:
        raise ValueError("waiting for agent hosts needs the control queryable (drop --no-ctl)")
    if not (speed >= 0) or speed != speed or speed == float("inf"):
        raise ValueError(f"--speed must be >= 0 (0 = as fast as possible), not {speed}")
    rec = source if isinstance(source, Recording) else read_recording(source)
    if not rec.messages:
        raise RecordingError(f"{rec.path}: no messages to replay")
    if not rec.complete:
        say(f"aamcm replay: warning: {rec.stop_reason}")
    sims = {m.key[len(prefix) + 1:].split("/", 1)[0] for m in rec.messages if m.key.startswith(prefix + "/")}
    if not sims:
        raise RecordingError(f"{rec.path}: no message under prefix {prefix!r}")
    sim = new_sim or sorted(sims)[0]
    K.check_id(sim, "sim id")
    msgs = [m for m in rec.messages if (m.kind in kinds if kinds else m.kind not in REPLAY_SKIP)]
    stop = stop or threading.Event()
    keys = K.Keys(sim, prefix=prefix)
    ctl = _ReplayCtl(sim, rec)
    n = 0
    with _Signals(stop), zenoh.open(zconfig) as session:
        decl: list[Any] = []
        pubs: dict[str, Any] = {}
        try:
            if serve_ctl:
                decl.append(session.declare_queryable(keys.all_ctl(), ctl))
                for verb in K.SERVER_HOST_VERBS:  # claims and releases come on the host's own key
                    decl.append(session.declare_queryable(keys.all_host_ctl(verb), ctl))
                decl.append(session.liveliness().declare_token(keys.server_token()))
            for m in msgs:
                key = m.key if new_sim is None else _rename(m.key, b"", prefix, sim)[0]
                if key not in pubs:
                    pubs[key] = session.declare_publisher(key, congestion_control=BLOCK)
            fk = keys.frame()
            deadline = time.monotonic() + max(0.0, wait_s)
            probe = pubs.get(fk) or next(iter(pubs.values()), None)
            while probe is not None and not stop.is_set() and time.monotonic() < deadline:
                if probe.matching_status.matching and len(ctl.claims) >= wait_hosts:
                    break
                time.sleep(0.02)
            if wait_hosts and len(ctl.claims) < wait_hosts:
                say(f"aamcm replay: warning: {len(ctl.claims)} of {wait_hosts} agent hosts after {wait_s:g} s")
            say(f"aamcm replay: {len(msgs)} messages of {rec.path.name} as sim {sim!r} at "
                f"{'full speed' if speed == 0 else f'{speed:g}x'}")
            w0 = time.monotonic()
            p0 = msgs[0].publish_time_ns if msgs else 0
            for m in msgs:
                if stop.is_set():
                    break
                if speed > 0:
                    due = w0 + (m.publish_time_ns - p0) / 1e9 / speed
                    while not stop.is_set():
                        left = due - time.monotonic()
                        if left <= 0:
                            break
                        time.sleep(min(left, 0.1))
                key, payload = (m.key, m.payload) if new_sim is None else _rename(m.key, m.payload, prefix, sim)
                if serve_ctl:
                    payload = ctl.with_owners(m.kind, payload)
                pubs[key].put(payload)
                n += 1
                if m.kind == "frame":
                    try:
                        body = msgpack.unpackb(payload, raw=False, strict_map_key=False)
                        ctl.step, ctl.t, ctl.acids = int(body["step"]), float(body["t"]), list(body["acids"])
                    except Exception:
                        pass
            time.sleep(0.2)  # let the last samples leave before the session closes
        finally:
            for d in reversed(decl + list(pubs.values())):
                try:
                    d.undeclare()
                except Exception:
                    pass
    say(f"aamcm replay: published {n} of {len(msgs)} messages")
    return 0


def start_recorder(sim_id: str, out: str | Path, port: int, log: str | Path, *, until_end: bool = True,
                   extra: Sequence[str] = (), timeout: float = 30.0):
    """Start ``aamcm record`` as its own process, listening on ``tcp/127.0.0.1:<port>``, and return it once it
    is subscribed (its ``recording`` line is in ``log``). Connect the sim to that endpoint
    (``aamcm sim ... --connect tcp/127.0.0.1:<port>``) so that the recorder sees the first reset event.
    Stop it with ``sim_server.launch.stop`` (SIGINT: a clean close), or let ``until_end`` end it."""
    import subprocess

    from sim_server.launch import endpoint, start

    log = Path(log)
    args = ["record", "--sim-id", sim_id, "--listen", endpoint(port), "--out", str(out), *extra]
    if until_end:
        args.append("--until-end")
    with open(log, "w") as f:
        proc = start(args, stdout=f, stderr=subprocess.STDOUT)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if "aamcm record: recording" in log.read_text():
            return proc
        if proc.poll() is not None:
            raise RecordingError(f"aamcm record exited with {proc.returncode}: {log.read_text().strip()[-500:]}")
        time.sleep(0.05)
    proc.kill()
    proc.wait(5)
    raise RecordingError(f"aamcm record not ready within {timeout:g} s (see {log})")
