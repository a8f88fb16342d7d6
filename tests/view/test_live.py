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


def test_a_late_viewer_sees_the_hazards_added_before_it_joined(tmp_path) -> None:
    """A real ``aamcm sim``: a loss-of-control field added by a stack command, then the viewer joins; its scene
    (from the ``info`` reply's reset data and ``stack_applied``) holds the added field, and the event of a
    command already replayed is not applied twice."""
    from tests.integration.conftest import Harness

    h = Harness(tmp_path)
    try:
        h.sim("--mode", "lockstep", "--task", "T5", "--fleet", "10", "--window-h", "0.25", "--start-paused")
        h.ready()
        r = h.cli("ctl", *h.ctl_args(), "stack", "LOC 40.75,-73.99,300")
        assert r.returncode == 0, r.stderr
        src = LiveSource(h.sim_id, lambda: make_config(mode="client", connect=[launch.endpoint(h.port)]))
        src.start()
        try:
            _wait(lambda: src.tick() is not None and src.feed.scene is not None, timeout=20.0)
        finally:
            src.close()
        hazards = src.feed.scene["hazards"]
        assert len(hazards) == 3  # the task's field and zone, and the one added before the viewer joined
        added = [z for z in hazards if abs(z["lat"] - 40.75) < 1e-6 and abs(z["lon"] + 73.99) < 1e-6]
        assert len(added) == 1 and added[0]["kind"] == "loss_of_control"
    finally:
        h.close()


def test_the_info_replay_and_the_events_apply_each_command_once() -> None:
    """Feed bookkeeping of a late join: a command both replayed from ``info`` and seen as an event counts once;
    the same command run again at the same step (a paused sim) counts again."""
    from sim_server.view.feed import Feed

    cfg = build_config("T5", window_h=0.25, fleet=10)
    sim = Simulation(cfg, None, [EpisodeSpec(0, 0)])
    info = {**reset_data(sim), "stack_applied": [{"step": 0, "t": 0.0, "command": "LOC 40.75,-73.99,300"}]}
    stack = Event("stack", 0, 0.0, None, {"command": "LOC 40.75,-73.99,300", "ok": True})
    feed = Feed("live", "s")
    feed.on_event(stack)  # before any scene: waits for the info reply
    feed.on_info(info)
    assert len(feed.scene["hazards"]) == 3
    feed.on_event(stack)  # a second run of the command at the same step: a second field
    assert len(feed.scene["hazards"]) == 4
    late = Feed("live", "s")
    late.on_info(info)
    late.on_event(stack)  # the event of the replayed command, after the reply: skipped
    assert len(late.scene["hazards"]) == 3
    late.on_event(stack)
    assert len(late.scene["hazards"]) == 4
