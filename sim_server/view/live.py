"""The live source of the viewer: a zenoh session on a running sim's frames, events, clock and applied actions.

One thread owns the session (opened in ``with``, closed when the viewer stops). Its callbacks do O(1) work:
they keep a reference to the *latest* frame and clock payloads (replacing the previous ones) and append
events and applied-action batches to bounded queues, so the zenoh receive path never waits on the viewer
and a lockstep sim is never slowed by it; intermediate frames are simply not displayed. Decoding (strict,
``protocol.decode``) happens at the display tick, at most 10 times a second. The viewer subscribes to no
key the server publishes only on demand (per-aircraft states, outcomes), so it adds no work to the server.
The control buttons go through :class:`sim_server.control.ControlClient`, the client ``aamcm ctl`` uses.
"""

from __future__ import annotations

import logging
import threading
from collections import deque
from collections.abc import Callable
from typing import Any

from protocol import ActionBatch, Clock, Event, Frame, Keys, ProtocolError, decode

from .feed import Feed, aircraft_details

log = logging.getLogger("sim_server.view")

EVENT_QUEUE = 20_000
"""Events kept between two display ticks; more are dropped (and counted)."""

APPLIED_KEPT = 12
"""Applied-action batches kept for the aircraft panel (its last actions)."""

CONTROL_VERBS = ("pause", "resume", "step", "stack")
"""What the page may ask a live sim (HOLD = pause, OP = resume, FF = stack "FF", step N)."""


class LiveSource:
    """Frames, events and clocks of sim ``sim_id`` over a zenoh session made by ``make_config``."""

    mode = "live"

    def __init__(self, sim_id: str, make_config: Callable[[], Any], *, prefix: str = "aamcm",
                 connect_timeout: float = 20.0) -> None:
        self.sim_id = sim_id
        self.keys = Keys(sim_id, prefix=prefix)
        self.prefix = prefix
        self._make_config = make_config
        self._connect_timeout = connect_timeout
        self.feed = Feed("live", sim_id)
        self._lock = threading.Lock()
        self._frame: tuple[int, Any] = (0, None)  # (count, latest payload): replaced whole, read whole
        self._clock: tuple[int, Any] = (0, None)
        self._frame_done = 0  # count of the frame last decoded
        self._clock_done = 0
        self._events: deque = deque(maxlen=EVENT_QUEUE)
        self._applied: deque = deque(maxlen=APPLIED_KEPT)
        self._alive: set[str] = set()
        self._info: dict[str, Any] | None = None
        self.server_alive = False
        self._want_info = threading.Event()
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._thread: threading.Thread | None = None
        self.ctl = None
        self.frames_seen = 0
        self.events_dropped = 0

    # ------------------------------------------------------------------------------------ session thread
    def start(self) -> None:
        """Open the session (in its own thread) and subscribe; raise if that fails."""
        self._thread = threading.Thread(target=self._run, name="view-zenoh", daemon=True)
        self._thread.start()
        if not self._ready.wait(self._connect_timeout + 5.0):
            raise RuntimeError("zenoh session did not open")
        if self._error is not None:
            raise self._error

    def _run(self) -> None:
        from sim_server.control import ControlClient, open_session

        try:
            session = open_session(self._make_config, self._connect_timeout)
        except BaseException as e:  # reported by start()
            self._error = e
            self._ready.set()
            return
        with session:
            k = self.keys
            decl = []
            try:
                decl = [
                    session.declare_subscriber(k.frame(), self._on_frame),
                    session.declare_subscriber(k.clock(), self._on_clock),
                    session.declare_subscriber(k.events(), self._on_event),
                    session.declare_subscriber(k.applied(), self._on_applied),
                    session.liveliness().declare_subscriber(k.all_hosts(), self._on_host, history=True),
                    session.liveliness().declare_subscriber(k.server_token(), self._on_server, history=True),
                ]
                self.ctl = ControlClient(session, self.sim_id, prefix=self.prefix)
                self._want_info.set()
                self._ready.set()
                while not self._stop.is_set():
                    if self._want_info.wait(0.2) and not self._stop.is_set():
                        self._ask_info()
            except BaseException as e:
                self._error = e
                self._ready.set()
            finally:
                self.ctl = None
                for d in reversed(decl):
                    try:
                        d.undeclare()
                    except Exception:
                        pass

    def _ask_info(self) -> None:
        try:
            rep = self.ctl.request("info", timeout=3.0)
        except Exception as e:  # not up yet: try again
            log.debug("info: %s", e)
            self._stop.wait(0.5)
            return
        if rep.ok and isinstance(rep.data, dict):
            with self._lock:
                self._info = dict(rep.data)
            self._want_info.clear()
        else:
            self._stop.wait(0.5)

    # callbacks: keep references, never block, never raise into zenoh
    def _on_frame(self, sample) -> None:
        try:
            self.frames_seen += 1
            self._frame = (self.frames_seen, sample.payload)
        except Exception:
            pass

    def _on_clock(self, sample) -> None:
        try:
            self._clock = (self._clock[0] + 1, sample.payload)
        except Exception:
            pass

    def _on_event(self, sample) -> None:
        try:
            if len(self._events) >= EVENT_QUEUE:
                self.events_dropped += 1
            self._events.append(sample.payload)
        except Exception:
            pass

    def _on_applied(self, sample) -> None:
        try:
            self._applied.append(sample.payload)
        except Exception:
            pass

    def _on_host(self, sample) -> None:
        try:
            import zenoh

            host = self.keys.parse(str(sample.key_expr)).ident  # <p>/<sim>/host/<host>/alive
            with self._lock:
                if sample.kind == zenoh.SampleKind.PUT:
                    self._alive.add(host)
                else:
                    self._alive.discard(host)
        except Exception:
            pass

    def _on_server(self, sample) -> None:
        try:
            import zenoh

            alive = sample.kind == zenoh.SampleKind.PUT
            if alive and not self.server_alive:
                self._want_info.set()  # a (re)started server: its scene and speed
            self.server_alive = alive
        except Exception:
            pass

    # ------------------------------------------------------------------------------------ display side
    def _decode(self, payload: Any, cls: type) -> Any:
        try:
            return decode(payload.to_bytes(), cls, sim=self.sim_id)
        except ProtocolError as e:
            self.feed.rejected += 1
            log.debug("rejected %s: %s", cls.__name__, e)
        except Exception as e:  # anything else a payload can do: count it, keep going
            self.feed.rejected += 1
            log.debug("undecodable %s: %s", cls.__name__, e)
        return None

    def tick(self) -> dict[str, Any] | None:
        """One display tick: decode what came since the last one; the update for the page (or None)."""
        feed = self.feed
        with self._lock:
            info, self._info = self._info, None
            alive = set(self._alive)
        (fn, frame_p), (cn, clock_p) = self._frame, self._clock
        if fn == self._frame_done:
            frame_p = None
        if cn == self._clock_done:
            clock_p = None
        self._frame_done, self._clock_done = fn, cn
        events = []
        while self._events:
            try:
                events.append(self._events.popleft())
            except IndexError:
                break
        feed.alive = alive
        if info is not None:
            feed.on_info(info)
        for p in events:
            e = self._decode(p, Event)
            if e is not None:
                feed.on_event(e)
        if frame_p is not None:
            f = self._decode(frame_p, Frame)
            if f is not None:
                feed.on_frame(f)
        if clock_p is not None:
            c = self._decode(clock_p, Clock)
            if c is not None:
                feed.on_clock(c)
        return feed.update({"status": self.status()} if not self.server_alive else None)

    def status(self) -> dict[str, Any]:
        return {"server": self.server_alive, "frames_seen": self.frames_seen, "rejected": self.feed.rejected,
                "events_dropped": self.events_dropped}

    def snapshot(self) -> dict[str, Any]:
        return self.feed.snapshot({"status": self.status()})

    def aircraft(self, acid: str) -> dict[str, Any] | None:
        batches = []
        for p in list(self._applied):
            b = self._decode(p, ActionBatch)
            if b is not None:
                batches.append(b)
        return aircraft_details(self.feed.frame, acid, batches)

    def command(self, body: dict[str, Any]) -> dict[str, Any]:
        """A control button: ``{"verb": "pause" | "resume" | "step" | "stack", "n": N, "command": "FF"}``."""
        verb = body.get("verb")
        if verb not in CONTROL_VERBS:
            return {"ok": False, "error": f"unknown verb {verb!r}; expected one of {', '.join(CONTROL_VERBS)}"}
        args: dict[str, Any] = {}
        timeout = 10.0
        if verb == "step":
            n = body.get("n", 1)
            if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 10_000:
                return {"ok": False, "error": f"step n must be an integer in 1..10000, not {n!r}"}
            args["n"] = n
            timeout += 2.5 * n
        elif verb == "stack":
            cmd = body.get("command")
            if not isinstance(cmd, str) or not cmd.strip() or len(cmd) > 200:
                return {"ok": False, "error": "stack needs a command (at most 200 characters)"}
            args["command"] = cmd.strip()
        ctl = self.ctl
        if ctl is None:
            return {"ok": False, "error": "no zenoh session"}
        try:
            rep = ctl.request(verb, args, timeout=timeout)
        except Exception as e:
            return {"ok": False, "error": str(e)}
        return {"ok": bool(rep.ok), "error": rep.error, "step": rep.step, "t": rep.t, "data": rep.data or {}}

    def close(self) -> None:
        self._stop.set()
        self._want_info.set()
        if self._thread is not None:
            self._thread.join(timeout=10.0)
