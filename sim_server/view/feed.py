"""From protocol messages to what the page draws: the display state shared by the live and recording sources.

A source (``live.LiveSource``: zenoh; ``player.RecordingPlayer``: an MCAP file) feeds decoded frames, events
and clocks into a :class:`Feed`; at every display tick (<= 10 Hz) the source asks it for one *update*, a
JSON-ready dict the server pushes to the page as one Server-Sent Event. Keys of an update, each present only
when it changed:

- ``scene``: :meth:`sim_server.view.scene.Scene.as_dict` (a new episode, a hazard stack command, another
  quarter hour of population);
- ``frame``: the latest frame, columnar (:func:`frame_update`): ``step``, ``t``, ``episode``, ``acid``,
  ``lat5``, ``lon5``, ``hdg``, ``e10`` (energy), ``pc9`` (P_c) as scaled integers, ``own`` (index into
  ``owners``, -1 for none), ``owners`` (host ids);
- ``ended``: flights that ended since the last update: ``acid``, ``flight``, ``state``, ``lat``, ``lon``, ``t``;
- ``clock``: ``step``, ``t``, ``mode``, ``paused``, ``airborne``, ``speed`` (realtime factor, when known),
  ``rate`` (sim seconds per wall second, measured);
- ``hosts``: ``[{host, aircraft, alive}]``; ``counts``: flights per terminal state this episode;
- ``log``: short lines about claims, swaps, fallbacks, stack commands, resets;
- ``player`` (recordings): ``index``, ``count``, ``playing``, ``speed``, ``at_end``.
"""

from __future__ import annotations

import logging
import math
import time
from collections import Counter, deque
from collections.abc import Iterable
from typing import Any

import numpy as np

from protocol import ACTION_NAMES, ActionBatch, Clock, Event, Frame

from .scene import SceneBuilder

log = logging.getLogger("sim_server.view")

RECENT_ENDS = 400
"""How many ended flights a page that connects late gets (the markers of the last ones)."""

LOG_LINES = 40
"""Log lines a page that connects late gets."""


def _ints(a: np.ndarray, scale: float) -> list[int]:
    return np.rint(np.asarray(a, dtype=np.float64) * scale).astype(np.int64).tolist()


def frame_update(f: Frame) -> dict[str, Any]:
    """The ``frame`` entry of an update: columnar, in scaled integers (JSON writes them 4x faster than floats):
    ``lat5``/``lon5`` [1e-5 deg, about a metre], ``hdg`` [deg], ``e10`` [0.1 kWh], ``pc9`` [1e-9]."""
    owners = list(f.owners) if f.owners is not None else [""] * len(f.acids)
    names: list[str] = []
    index: dict[str, int] = {}
    own = []
    for o in owners:
        if not o:
            own.append(-1)
            continue
        i = index.get(o)
        if i is None:
            i = index[o] = len(names)
            names.append(o)
        own.append(i)
    return {"step": int(f.step), "t": float(f.t), "episode": f.episode, "acid": list(f.acids),
            "lat5": _ints(f.lat, 1e5), "lon5": _ints(f.lon, 1e5), "hdg": _ints(f.heading_deg, 1.0),
            "e10": _ints(f.energy_kwh, 10.0), "pc9": _ints(f.p_casualty, 1e9), "own": own, "owners": names}


def host_counts(f: Frame | None, alive: Iterable[str] | None = None) -> list[dict[str, Any]]:
    """Aircraft per owning host in frame ``f`` (``""`` = no host), plus live hosts that own none; ``alive``:
    the hosts whose liveliness token is up (None: not known)."""
    counts: dict[str, int] = {}
    if f is not None:
        for o in (f.owners if f.owners is not None else [""] * len(f.acids)):
            counts[o or ""] = counts.get(o or "", 0) + 1
    up = set(alive) if alive is not None else None
    for h in up or ():
        counts.setdefault(h, 0)
    return [{"host": h, "aircraft": n, "alive": (h in up) if (h and up is not None) else None}
            for h, n in sorted(counts.items(), key=lambda kv: (kv[0] == "", kv[0]))]


def aircraft_details(f: Frame | None, acid: str, applied: Iterable[ActionBatch] = ()) -> dict[str, Any] | None:
    """Everything the frame says about one aircraft, and the actions applied to it at the last steps."""
    if f is None or acid not in f.acids:
        return None
    i = f.acids.index(acid)
    rate = float(f.energy_rate_kw[i])
    e = float(f.energy_kwh[i])
    out: dict[str, Any] = {
        "acid": acid, "flight": f.flights[i], "step": int(f.step), "t": float(f.t), "type": f.types[i],
        "origin": f.origins[i], "destination": f.destinations[i], "target": f.targets[i], "mode": f.modes[i],
        "owner": (f.owners[i] or None) if f.owners is not None else None,
        "lat": float(f.lat[i]), "lon": float(f.lon[i]), "alt_m": float(f.alt_m[i]),
        "heading_deg": float(f.heading_deg[i]), "tas_mps": float(f.tas_mps[i]), "gs_mps": float(f.gs_mps[i]),
        "energy_kwh": e, "energy_rate_kw": rate,
        "endurance_s": (e / rate * 3600.0) if rate > 0 else None, "p_casualty": float(f.p_casualty[i]),
    }
    if f.route_len is not None and f.route_latlon is not None:
        start = int(np.sum(f.route_len[:i]))
        n = int(f.route_len[i])
        out["route"] = np.round(f.route_latlon[start:start + n], 5).tolist()
    acts = []
    for b in applied:
        for a in b.actions:
            if a.acid == acid:
                name = ACTION_NAMES[a.action] if a.action is not None and 0 <= a.action < len(ACTION_NAMES) \
                    else "none"
                item: dict[str, Any] = {"step": int(b.step), "action": name}
                if a.reroute is not None:
                    item["reroute"] = a.reroute.vertiport
                acts.append(item)
    acts.sort(key=lambda x: x["step"])
    out["actions"] = acts[-10:]
    return out


class Feed:
    """The display state of one sim: scene, latest frame, clock, hosts, terminal counts, recent ends.

    The source calls :meth:`on_event`, :meth:`on_frame`, :meth:`on_clock`, :meth:`on_info` as messages
    come (from one thread), then :meth:`update` once per display tick; :meth:`snapshot` is the whole state
    for a page that connects now."""

    def __init__(self, mode: str, sim: str | None = None) -> None:
        self.mode = mode
        self.sim = sim
        self.scenarios: dict = {}
        self.builder: SceneBuilder | None = None
        # A late joiner's scene replays the ``info`` reply's stack commands; the events of those commands that
        # arrive after the reply are then skipped (absorbed), those that came before it are not waited for.
        self._stack_absorb: Counter[tuple[int, str]] = Counter()
        self._stack_early: Counter[tuple[int, str]] = Counter()  # stack events seen before any scene
        self.scene: dict[str, Any] | None = None
        self._scene_dirty = False
        self._pop_key: float | None = None
        self.frame: Frame | None = None
        self.frame_msg: dict[str, Any] | None = None
        self._frame_dirty = False
        self.clock: dict[str, Any] | None = None
        self._clock_dirty = False
        self.speed: float | None = None
        self.alive: set[str] | None = None  # hosts whose liveliness token is up (None: not known, recordings)
        self._hosts_sig: Any = None
        self.hosts: list[dict[str, Any]] = []
        self.counts: dict[str, int] = {}
        self.recent_ends: deque = deque(maxlen=RECENT_ENDS)
        self._ended: list[dict[str, Any]] = []
        self.log_lines: deque = deque(maxlen=LOG_LINES)
        self._log_new: list[str] = []
        self._log_reset = False
        self._rate_ref: tuple[float, float] | None = None  # (wall, sim t) where the rate is measured from
        self.rate: float | None = None
        self.rejected = 0

    # ---------------------------------------------------------------------------------------- inputs
    def set_scene_from(self, data: dict[str, Any], why: str) -> None:
        """A new episode: the scene from reset data (config, seed, day)."""
        self._stack_absorb.clear()
        try:
            self.builder = SceneBuilder.from_reset(data, self.scenarios)
        except Exception as e:  # a config this build cannot load: show the traffic anyway
            log.warning("no scene for %s: %s", why, e)
            self.builder = None
            self.scene = None
            self._scene_dirty = True
            return
        self._rebuild_scene(0.0)

    def _apply_stack(self, t: float, cmd: str) -> bool:
        """Run a successful stack command on the scene; True when the scene changed."""
        if self.builder is None:
            return False
        try:
            return self.builder.apply_stack(cmd, t)
        except Exception as ex:  # the scene only: the sim already ran it
            log.debug("stack %r not applied to the scene: %s", cmd, ex)
            return False

    def _rebuild_scene(self, t: float) -> None:
        b = self.builder
        if b is None:
            return
        self.scene = b.scene(t).as_dict()
        self._pop_key = b.population_key(t)
        self._scene_dirty = True

    def reset_episode(self) -> None:
        self.counts = {}
        self.recent_ends.clear()
        self._ended.append({"reset": True})
        self._rate_ref = None

    def resync(self) -> None:
        """After a jump: the next update replaces the page's ends and log instead of adding to them."""
        self._ended = [{"reset": True}, *self.recent_ends]
        self._log_new = []
        self._log_reset = True

    def on_info(self, info: dict[str, Any]) -> None:
        """An ``info`` reply (live): the scene when no reset was seen, the realtime speed, the hosts alive."""
        if isinstance(info.get("speed"), int | float):
            self.speed = float(info["speed"])
        if self.builder is None and isinstance(info.get("config"), dict):
            self.set_scene_from(info, "info")
            # the stack commands run before this viewer joined (a live sim's hazards as they are now)
            applied = info.get("stack_applied")
            changed, t_last = False, 0.0
            for item in applied if isinstance(applied, list) else []:
                try:
                    key, t = (int(item["step"]), str(item["command"])), float(item["t"])
                except (TypeError, KeyError, ValueError):
                    continue
                changed |= self._apply_stack(t, key[1])
                t_last = t
                if self._stack_early[key] > 0:  # its event came before the reply: no later one to skip
                    self._stack_early[key] -= 1
                else:
                    self._stack_absorb[key] += 1
            self._stack_early.clear()
            if changed:
                self._rebuild_scene(t_last)
        alive = info.get("hosts_alive")
        if isinstance(alive, list):
            self.alive = {str(h) for h in alive}

    def on_event(self, e: Event) -> None:
        d = e.data or {}
        if e.kind == "terminal":
            state = str(d.get("state") or d.get("terminal") or "")
            item = {"acid": e.acid, "flight": d.get("flight"), "state": state, "lat": d.get("lat"),
                    "lon": d.get("lon"), "t": float(e.t), "step": int(e.step)}
            self.counts[state] = self.counts.get(state, 0) + 1
            self.recent_ends.append(item)
            self._ended.append(item)
        elif e.kind == "reset":
            self.reset_episode()
            self._stack_early.clear()
            self.set_scene_from(d, "reset event")
            self._say(e, f"reset: task {d.get('task')}, seed {d.get('seed')}, day {d.get('day')}")
        elif e.kind == "stack":
            cmd = str(d.get("command", ""))
            self._say(e, f"stack {cmd!r}: {'ok' if d.get('ok') else 'failed'}")
            key = (int(e.step), cmd)
            if d.get("ok"):
                if self.builder is None:
                    self._stack_early[key] += 1
                elif self._stack_absorb[key] > 0:  # already replayed from the info reply
                    self._stack_absorb[key] -= 1
                elif self._apply_stack(float(e.t), cmd):
                    self._rebuild_scene(float(e.t))
        elif e.kind == "claim":
            self._say(e, f"{d.get('host')} claims {len(d.get('aircraft') or [])} aircraft ({d.get('kind') or '?'})")
        elif e.kind == "release":
            self._say(e, f"{d.get('host')} releases {len(d.get('aircraft') or [])} aircraft ({d.get('why')})")
        elif e.kind == "agent_switch":
            self._say(e, f"{d.get('host')} switches {d.get('from')} -> {d.get('to')}")
        elif e.kind == "fallback":
            self._say(e, f"fallback ({d.get('reason')}) for {len(d.get('aircraft') or [])} aircraft of "
                         f"{d.get('host') or '-'}")
        elif e.kind == "info" and d.get("what"):
            self._say(e, f"{d.get('what')}")

    def _say(self, e: Event, text: str) -> None:
        line = f"[{_hms(e.t)} step {e.step}] {text}"
        self.log_lines.append(line)
        self._log_new.append(line)

    def on_frame(self, f: Frame) -> None:
        self.frame = f
        self.frame_msg = frame_update(f)
        self._frame_dirty = True
        b = self.builder
        if b is not None and b.population_key(f.t) != self._pop_key:
            self._rebuild_scene(f.t)

    def on_clock(self, c: Clock, wall: float | None = None) -> None:
        wall = time.monotonic() if wall is None else wall
        ref = self._rate_ref
        if c.paused:
            self.rate = 0.0
            self._rate_ref = None
        elif ref is None or c.t < ref[1]:
            self._rate_ref = (wall, c.t)
        elif wall - ref[0] >= 1.0:
            self.rate = (c.t - ref[1]) / (wall - ref[0])
            self._rate_ref = (wall, c.t)
        self.clock = {"step": int(c.step), "t": float(c.t), "mode": c.mode, "paused": bool(c.paused),
                      "airborne": int(c.airborne), "speed": self.speed, "rate": self.rate}
        self._clock_dirty = True

    # ---------------------------------------------------------------------------------------- outputs
    def _hosts_now(self) -> list[dict[str, Any]]:
        return host_counts(self.frame, self.alive)

    def update(self, extra: dict[str, Any] | None = None) -> dict[str, Any] | None:
        """What changed since the last update (None: nothing)."""
        u: dict[str, Any] = {}
        if self._scene_dirty:
            u["scene"] = self.scene
            self._scene_dirty = False
        if self._ended:
            u["ended"] = self._ended
            u["counts"] = dict(self.counts)
            self._ended = []
        if self._frame_dirty:
            u["frame"] = self.frame_msg
            self._frame_dirty = False
        hosts = self._hosts_now()
        sig = tuple((h["host"], h["aircraft"], h["alive"]) for h in hosts)
        if sig != self._hosts_sig:
            u["hosts"] = hosts
            self._hosts_sig = sig
        if self._clock_dirty:
            u["clock"] = self.clock
            self._clock_dirty = False
        if self._log_reset:
            u["log"] = list(self.log_lines)
            u["log_reset"] = True
            self._log_reset = False
            self._log_new = []
        elif self._log_new:
            u["log"] = self._log_new
            self._log_new = []
        if extra:
            u.update(extra)
        return u or None

    def snapshot(self, extra: dict[str, Any] | None = None) -> dict[str, Any]:
        """The whole display state (a page that connects now)."""
        u: dict[str, Any] = {"hello": {"mode": self.mode, "sim": self.sim}, "scene": self.scene,
                             "ended": [{"reset": True}, *self.recent_ends], "counts": dict(self.counts),
                             "hosts": self._hosts_now(), "log": list(self.log_lines), "log_reset": True}
        if self.frame_msg is not None:
            u["frame"] = self.frame_msg
        if self.clock is not None:
            u["clock"] = self.clock
        if extra:
            u.update(extra)
        return u


def _hms(t: float) -> str:
    t = max(0.0, float(t)) if math.isfinite(t) else 0.0
    return f"{int(t // 3600):02d}:{int(t % 3600 // 60):02d}:{int(t % 60):02d}"
