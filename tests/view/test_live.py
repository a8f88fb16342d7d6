"""The live source over a real zenoh session: latest-frame display, malformed messages counted, not fatal."""

from __future__ import annotations

import time

import pytest

zenoh = pytest.importorskip("zenoh")

from protocol import Event, Keys, encode  # noqa: E402
from protocol.zenoh_config import make_config  # noqa: E402
from sim_server import launch  # noqa: E402
from sim_server.core.simulation import EpisodeSpec, Simulation  # noqa: E402
from sim_server.episode import build_config  # noqa: E402
from sim_server.events import clock, reset_data  # noqa: E402
from sim_server.recording.synthetic import frame_from_sim  # noqa: E402
from sim_server.view.live import LiveSource  # noqa: E402


def _wait(pred, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.02)


def test_latest_frame_wins_and_bad_messages_are_counted() -> None:
    port = launch.free_port()
    sim_id = "lv1"
    k = Keys(sim_id)
    cfg = build_config("T3", window_h=0.25, fleet=10)
    sim = Simulation(cfg, None, [EpisodeSpec(0, 0)])
    with zenoh.open(make_config(mode="peer", listen=[launch.endpoint(port)])) as pub_s:
        pubs = {name: pub_s.declare_publisher(key) for name, key in
                (("frame", k.frame()), ("events", k.events()), ("clock", k.clock()))}
        src = LiveSource(sim_id, lambda: make_config(mode="client", connect=[launch.endpoint(port)]))
        src.start()
        try:
            _wait(lambda: all(p.matching_status.matching for p in pubs.values()))
            pubs["events"].put(encode(Event("reset", 0, 0.0, None, reset_data(sim)), sim_id))
            pubs["events"].put(b"\x93not an event")
            pubs["frame"].put(b"garbage")
            frames = []
            for _ in range(3):  # three frames before the next display tick: only the last is shown
                sim.step(None)
                f = frame_from_sim(sim)
                frames.append(f)
                pubs["frame"].put(encode(f, sim_id, check=False))
            pubs["clock"].put(encode(clock(sim, "lockstep", False), sim_id))
            _wait(lambda: src.frames_seen >= 4 and src._clock[0] >= 1 and len(src._events) >= 2)
            u = src.tick()
            assert u["frame"]["step"] == frames[-1].step and u["frame"]["acid"] == list(frames[-1].acids)
            assert u["clock"]["step"] == sim.k
            assert u["scene"] is not None and len(u["scene"]["hazards"]) == 2
            assert src.feed.rejected == 1  # the bad event (the garbage frame was replaced before the tick)
            pubs["frame"].put(b"\xc1")  # a frame that does not decode is counted, and the display goes on
            _wait(lambda: src.frames_seen >= 5)
            u2 = src.tick()
            assert u2 is None or "frame" not in u2
            assert src.feed.rejected == 2 and src.feed.frame.step == frames[-1].step
            assert src.command({"verb": "launch"})["ok"] is False
            assert "n must be" in src.command({"verb": "step", "n": 0})["error"]
        finally:
            src.close()
            for p in pubs.values():
                p.undeclare()
    assert src._thread is not None and not src._thread.is_alive()  # session closed, thread gone
