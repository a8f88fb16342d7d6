"""The recording source of the viewer: plays an MCAP recording (``sim_server.recording.read_recording``) on
the same page, with a playhead the page moves (play / pause, speed, a slider over the frames).

Messages are taken in file order, which is arrival order (sim time restarts at every reset). The playhead
is a frame index; playing advances it by *play time* (the recorded sim time, summed across episodes) at
``speed`` sim seconds per wall second, and hands the events between the old and the new position to the
display state in order. A jump (the slider) rebuilds the state at the new position from the episode's
reset: the scene (with the stack commands since), the terminal counts and the recent ends.
"""

from __future__ import annotations

import bisect
import logging
import threading
import time
from typing import Any

from protocol import ActionBatch, Clock, Event, Frame, ProtocolError, decode
from sim_server.recording.reader import Recording

from .feed import Feed, aircraft_details

log = logging.getLogger("sim_server.view")

SPEEDS = (1.0, 5.0, 10.0, 30.0, 60.0, 120.0, 300.0, 600.0, 1800.0)
"""Play speeds the page offers [sim s per wall s]."""

MAX_STEP_FRAMES = 600
"""A forward move longer than this is a jump (the state is rebuilt instead of replayed event by event)."""


class RecordingPlayer:
    """A recording as a viewer source."""

    mode = "recording"

    def __init__(self, rec: Recording, *, speed: float = 60.0) -> None:
        self.rec = rec
        msgs = rec.messages
        self.frames = [m.index for m in msgs if m.kind == "frame"]
        if not self.frames:
            raise ValueError(f"{rec.path}: the recording holds no frame to show")
        sims = sorted({m.key.split("/")[1] for m in msgs if m.kind == "frame" and m.key.count("/") >= 2})
        self.feed = Feed("recording", sims[0] if sims else None)
        self.events: list[tuple[int, Event]] = []
        bad = 0
        for m in msgs:
            if m.kind == "events":
                try:
                    self.events.append((m.index, decode(m.payload, Event)))
                except ProtocolError:
                    bad += 1
        self.feed.rejected = bad
        self._event_pos = [i for i, _ in self.events]
        self.applied = [m.index for m in msgs if m.kind == "applied"]
        # play time of each frame: recorded sim time, summed over episodes
        self.play_t: list[float] = []
        self.frame_t: list[float] = []
        prev_t, acc = None, 0.0
        dt = 5.0
        for i in self.frames:
            t = msgs[i].sim_time_s
            if prev_t is not None:
                acc += (t - prev_t) if t > prev_t else dt
            prev_t = t
            self.play_t.append(acc)
            self.frame_t.append(t)
        self._lock = threading.Lock()
        self.index = -1
        self.playing = False
        self.speed = float(speed)
        self._play_pos = 0.0
        self._wall: float | None = None
        self._player_dirty = True
        self._seek(0)

    @property
    def count(self) -> int:
        return len(self.frames)

    # -------------------------------------------------------------------------------------- state moves
    def _frame(self, i: int) -> Frame | None:
        try:
            return decode(self.rec.messages[self.frames[i]].payload, Frame)
        except ProtocolError as e:
            self.feed.rejected += 1
            log.debug("frame %d rejected: %s", i, e)
            return None

    def _events_between(self, lo: int, hi: int) -> list[Event]:
        """Events with file index in (lo, hi]."""
        a = bisect.bisect_right(self._event_pos, lo)
        b = bisect.bisect_right(self._event_pos, hi)
        return [e for _, e in self.events[a:b]]

    def _show(self, i: int) -> None:
        f = self._frame(i)
        if f is not None:
            self.feed.on_frame(f)
            self.feed.on_clock(Clock(step=f.step, t=f.t, mode="replay", paused=not self.playing, airborne=len(f),
                                     wall_time=0.0))
        self.index = i
        self._player_dirty = True

    def _advance(self, j: int) -> None:
        """Move forward to frame ``j``, handing over every event on the way."""
        lo = self.frames[self.index]
        for e in self._events_between(lo, self.frames[j]):
            self.feed.on_event(e)
        self._show(j)

    def _seek(self, j: int) -> None:
        """Jump to frame ``j``: rebuild the display state from the start of its episode."""
        j = max(0, min(int(j), self.count - 1))
        mi = self.frames[j]
        # the last reset at or before the frame, else the recorder's reset metadata
        start = -1
        for k in range(bisect.bisect_right(self._event_pos, mi) - 1, -1, -1):
            if self.events[k][1].kind == "reset":
                start = k
                break
        feed = self.feed
        feed.reset_episode()
        feed.log_lines.clear()
        if start >= 0:
            feed.on_event(self.events[start][1])
            first = self._event_pos[start]
        else:
            resets = self.rec.resets()
            if resets:
                feed.set_scene_from(resets[0], "recording metadata")
            first = -1
        for e in self._events_between(first, mi):
            if e.kind == "reset":
                continue
            feed.on_event(e)
        feed.resync()
        self._play_pos = self.play_t[j]
        self._show(j)

    # ------------------------------------------------------------------------------------ source API
    def tick(self) -> dict[str, Any] | None:
        with self._lock:
            now = time.monotonic()
            if self.playing:
                if self._wall is not None:
                    self._play_pos += (now - self._wall) * self.speed
                self._wall = now
                j = bisect.bisect_right(self.play_t, self._play_pos) - 1
                j = max(self.index, min(j, self.count - 1))
                if j >= self.count - 1:
                    j = self.count - 1
                    self.playing = False
                    self._wall = None
                if j != self.index:
                    if j - self.index > MAX_STEP_FRAMES:
                        self._seek(j)
                    else:
                        self._advance(j)
                if not self.playing:
                    self._show(self.index)  # the clock says paused
            extra = {"player": self.player_state()} if self._player_dirty else None
            self._player_dirty = False
            return self.feed.update(extra)

    def player_state(self) -> dict[str, Any]:
        return {"index": self.index, "count": self.count, "playing": self.playing, "speed": self.speed,
                "at_end": self.index == self.count - 1, "speeds": list(SPEEDS),
                "t": self.frame_t[self.index] if self.index >= 0 else 0.0,
                "file": self.rec.path.name, "complete": self.rec.complete}

    def snapshot(self) -> dict[str, Any]:
        with self._lock:
            return self.feed.snapshot({"player": self.player_state()})

    def aircraft(self, acid: str) -> dict[str, Any] | None:
        with self._lock:
            # the actions applied at this frame's step follow the frame in the file: up to the next frame
            mi = self.frames[self.index + 1] if self.index + 1 < self.count else len(self.rec.messages)
            k = bisect.bisect_left(self.applied, mi)
            batches = []
            for i in self.applied[max(0, k - 12):k]:
                try:
                    batches.append(decode(self.rec.messages[i].payload, ActionBatch))
                except ProtocolError:
                    pass
            return aircraft_details(self.feed.frame, acid, batches)

    def command(self, body: dict[str, Any]) -> dict[str, Any]:
        """The player's buttons: ``{"play": bool}``, ``{"speed": X}``, ``{"seek": frame index}``,
        ``{"step": N}`` (N frames forward or back)."""
        with self._lock:
            if "speed" in body:
                s = body["speed"]
                if isinstance(s, bool) or not isinstance(s, int | float) or not 0 < s <= 100_000:
                    return {"ok": False, "error": f"speed must be a number in (0, 100000], not {s!r}"}
                self.speed = float(s)
            if "seek" in body:
                j = body["seek"]
                if isinstance(j, bool) or not isinstance(j, int):
                    return {"ok": False, "error": f"seek needs a frame index, not {j!r}"}
                self._seek(j)
                self._wall = None
            if "step" in body:
                n = body["step"]
                if isinstance(n, bool) or not isinstance(n, int):
                    return {"ok": False, "error": f"step needs an integer, not {n!r}"}
                j = max(0, min(self.index + n, self.count - 1))
                if 0 < j - self.index <= MAX_STEP_FRAMES:
                    self._advance(j)
                elif j != self.index:
                    self._seek(j)
                self._play_pos = self.play_t[self.index]
            if "play" in body:
                play = bool(body["play"])
                if play and self.index >= self.count - 1:
                    self._seek(0)  # play again from the start
                self.playing = play
                self._wall = None
                self._play_pos = self.play_t[self.index]
                self._show(self.index)
            self._player_dirty = True
            return {"ok": True, "player": self.player_state()}

    def start(self) -> None:
        pass

    def close(self) -> None:
        pass
