"""The recording source: playing to the end, jumps, the aircraft panel, refused commands."""

from __future__ import annotations

import time

import pytest

from protocol import Frame, decode
from sim_server.recording.reader import read_recording
from sim_server.view.feed import frame_update
from sim_server.view.player import RecordingPlayer
from tests.view.viewkit import small_recording


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    return read_recording(small_recording(tmp_path_factory.mktemp("rec") / "s.mcap", task="T3"))


def _terminals_before(rec, index: int) -> dict[str, int]:
    out: dict[str, int] = {}
    for m in rec.messages[: index + 1]:
        if m.kind == "events":
            e = m.unpack()
            if e.get("event") == "terminal":
                out[e["data"]["state"]] = out.get(e["data"]["state"], 0) + 1
    return out


def test_plays_to_the_last_frame(rec) -> None:
    p = RecordingPlayer(rec, speed=1e5)
    first = p.snapshot()
    assert first["hello"]["mode"] == "recording" and first["player"]["count"] == p.count
    assert first["scene"]["hazards"] and first["frame"]["step"] == 0
    assert p.command({"play": True})["ok"]
    seen = []
    deadline = time.monotonic() + 30.0  # the player is paced by the wall clock: tick until it reaches the end
    while time.monotonic() < deadline:
        u = p.tick() or {}
        if "frame" in u:
            seen.append(u["frame"]["step"])
        if p.player_state()["at_end"]:
            break
        time.sleep(0.005)
    st = p.player_state()
    assert st["at_end"] and not st["playing"] and st["index"] == p.count - 1
    frames = [m for m in rec.messages if m.kind == "frame"]
    assert p.feed.frame_msg == frame_update(decode(frames[-1].payload, Frame))
    assert seen == sorted(seen) and seen[-1] == p.feed.frame.step
    assert p.feed.counts == _terminals_before(rec, frames[-1].index)


def test_jumps_rebuild_the_state(rec) -> None:
    p = RecordingPlayer(rec)
    frames = [m for m in rec.messages if m.kind == "frame"]
    for j in (120, 30, 179, 0):
        assert p.command({"seek": j})["ok"]
        assert p.index == j
        assert p.feed.counts == _terminals_before(rec, frames[j].index)
    assert p.command({"step": 5})["player"]["index"] == 5
    assert p.command({"step": -2})["player"]["index"] == 3
    for bad in ({"speed": 0}, {"speed": "fast"}, {"seek": "x"}, {"step": 1.5}):
        assert not p.command(bad)["ok"]


def test_aircraft_panel(rec) -> None:
    p = RecordingPlayer(rec)
    p.command({"seek": 40})
    acid = p.feed.frame.acids[0]
    d = p.aircraft(acid)
    assert d["acid"] == acid and d["step"] == p.feed.frame.step
    assert d["actions"] and d["actions"][-1]["step"] == p.feed.frame.step
    assert {"energy_kwh", "p_casualty", "owner", "route", "endurance_s"} <= set(d)
    assert p.aircraft("NOPE") is None
