"""Faults of a deployment through a router: the sim server killed with SIGKILL and started again (the hosts and
the recorder carry on), recorders killed with SIGKILL at random moments, recordings cut anywhere."""

from __future__ import annotations

import random
import signal
import time

import pytest

from protocol import decode, keys
from sim_server.recording import RecordingError, read_recording
from sim_server.recording.live import is_end_event
from sim_server.recording.verify import verify_recording
from tests.integration.deploykit import Deployment, wait_for

pytestmark = pytest.mark.timeout(180)

EPISODE = ["--window-h", "0.25", "--fleet", "10", "--wait-hosts", "2", "--exit-at-end"]
"""180 decision steps of 10 aircraft, held until both hosts claim."""


@pytest.fixture
def dep(tmp_path):
    d = Deployment(tmp_path, secure=False)
    try:
        yield d
    finally:
        d.close()


def test_sim_killed_and_restarted_hosts_and_recorder_carry_on(dep, tmp_path):
    dep.start_router()
    out = tmp_path / "session.mcap"
    rec = dep.recorder("s1", out, "--until-end")
    rec.wait_line("aamcm record: recording")
    # 30 ms per step: the first server is killed mid-episode
    h1 = dep.agent("s1", "h1", "scripted:delay=0.03", "--aircraft", "AC00[0-4]")
    h2 = dep.agent("s1", "h2", "scripted:delay=0.03", "--aircraft", "AC00[5-9]")
    first = dep.sim("s1", *EPISODE)
    h1.wait_line("claimed")
    h2.wait_line("claimed")
    with dep.session(None) as s:  # a few dozen steps in, SIGKILL: no goodbye, no end-of-episode event
        steps: list[int] = []
        sub = s.declare_subscriber(keys.Keys("s1").clock(), lambda x: steps.append(decode(x.payload.to_bytes()).step))
        wait_for(lambda: steps and steps[-1] >= 30, timeout=30, what="step 30 of the first server")
        sub.undeclare()
    first.p.send_signal(signal.SIGKILL)
    first.wait(10)
    for h in (h1, h2):
        h.wait_line("lost the sim server 's1'", timeout=15)
    rec.wait_line("lost the sim server 's1'", timeout=15)
    # the same sim id comes back: the hosts claim again by themselves and fly the new episode to its end
    second = dep.sim("s1", *EPISODE)
    for h in (h1, h2):
        h.wait_line("is back", timeout=30)
        h.wait_line("claimed", count=2, timeout=10)
    assert second.wait(90) == 0
    assert "steps 180" in second.output()
    assert rec.wait(30) == 0
    for h in (h1, h2):
        h.wait_line("went away at the end of its run", timeout=15)
        assert h.wait(15) == 0
    r = rec.output()
    assert "is back; recording on (segment 2)" in r and "in 2 segments" in r
    # the recording verifies up to the cut and from the restart on
    res = verify_recording(out)
    assert res.identical, res.mismatch.line() if res.mismatch else res
    assert res.segments == 2
    assert len(res.cuts) == 1 and "episode 0 checked up to step" in res.cuts[0] and "server was lost" in res.cuts[0]
    assert res.steps >= 180 + 30


def test_recorders_killed_at_random_moments_never_differ(dep, tmp_path):
    dep.start_router()
    rng = random.Random(20240611)
    n = 10
    recs = []
    for i in range(n):
        r = dep.recorder("s1", tmp_path / f"r{i}.mcap", "--until-end")
        recs.append(r)
    whole = dep.recorder("s1", tmp_path / "whole.mcap", "--until-end")
    for r in [*recs, whole]:
        r.wait_line("aamcm record: recording")
    dep.agent("s1", "h1", "scripted:delay=0.01")
    sim = dep.sim("s1", "--window-h", "0.25", "--fleet", "10", "--wait-hosts", "1", "--exit-at-end")
    sim.wait_line("waiting for 1 agent host")
    t0 = time.monotonic()
    # each recorder is killed at its own random moment of the episode (~2-4 s here)
    kills = sorted((rng.uniform(0.0, 3.0), i) for i in range(n))
    for at, i in kills:
        time.sleep(max(0.0, t0 + at - time.monotonic()))
        recs[i].p.send_signal(signal.SIGKILL)
    assert sim.wait(60) == 0
    assert whole.wait(30) == 0
    verdicts = []
    for i, r in enumerate(recs):
        r.wait(10)
        try:
            res = verify_recording(tmp_path / f"r{i}.mcap")
        except RecordingError as e:  # killed before the reset or the first frame reached the disk
            verdicts.append(f"unverifiable: {e}")
            continue
        assert res.identical, f"recorder {i}: {res.mismatch.line()}"
        verdicts.append("identical")
    assert any(v == "identical" for v in verdicts), verdicts
    # the complete recording, cut at random bytes: every cut verifies up to where it stops
    data = (tmp_path / "whole.mcap").read_bytes()
    full = verify_recording(tmp_path / "whole.mcap")
    assert full.identical and not full.cuts
    cut = tmp_path / "cut.mcap"
    for at in sorted(rng.sample(range(len(data) // 20, len(data) - 1), 12)):
        cut.write_bytes(data[:at])
        try:
            res = verify_recording(cut)
        except RecordingError:
            continue
        assert res.identical, f"cut at {at} of {len(data)} bytes: {res.mismatch.line()}"
        if res.cuts:
            assert "the file is truncated" in res.cuts[-1]
        else:  # cut after the episode's last chunk (in the summary or footer): the episode is whole
            assert any(is_end_event(m.payload) for m in read_recording(cut).of_kind("events"))
