"""Live swap: a second host takes over aircraft (latest claim wins), ``aamcm agent swap`` switches a running
host's agent; no aircraft waits for an action longer than the lockstep timeout."""

from __future__ import annotations

import pytest

from tests.clikit import run_cli

pytestmark = pytest.mark.timeout(60)

SLOW = "scripted:delay=0.02"  # ~50 steps/s in lockstep: the episode outlives the test


def test_takeover_then_swap(harness, capsys):
    sim = harness.sim("--wait-hosts", "1", "--window-h", "3", "--fleet", "20", "--lockstep-timeout", "2")
    harness.agent(SLOW, "h1")
    harness.ready(hosts=["h1"])
    w = harness.watch()
    w.watch_frames()
    w.wait_for(lambda: w.step() >= 5, what="h1 flying")

    # (a) h2 claims AC000..AC009: latest claim wins
    harness.agent(SLOW, "h2", aircraft="AC00[0-9]")
    claim = w.wait_for(lambda: [e for e in w.events_of("claim") if e.data["host"] == "h2"], what="h2's claim")[0]
    assert claim.data["aircraft"] == [f"AC{i:03d}" for i in range(10)] and claim.t >= 0
    rel = w.wait_for(lambda: [e for e in w.events_of("release") if e.data.get("why") == "claimed_by_other"],
                     what="h1's release")[0]
    assert rel.data["host"] == "h1" and rel.data["by"] == "h2" and set(rel.data["aircraft"]) <= set(
        claim.data["aircraft"])
    k_claim = claim.step
    w.wait_for(lambda: w.frames and w.frames[-1].step > k_claim + 5, what="frames after the claim")
    f = w.frames[-1]
    for acid, owner in zip(f.acids, f.owners, strict=True):
        assert owner == ("h2" if acid < "AC010" else "h1"), (acid, owner)
    info = w.ctl.call("info").data
    assert set(info["hosts"]["h2"]) == {a for a in info["aircraft"] if a < "AC010"}
    assert set(info["hosts"]["h1"]) == {a for a in info["aircraft"] if a >= "AC010"}

    # (b) swap h2's agent while it flies
    r = run_cli(capsys, "agent", "swap", *harness.ctl_args(), "--host-id", "h2", "--kind", "nominal")
    assert r.returncode == 0, r.stderr
    assert "h2: scripted:delay=0.02 -> nominal at step" in r.stdout
    sw = w.wait_for(lambda: w.events_of("agent_switch"), what="agent_switch event")[0]
    assert sw.data["host"] == "h2" and sw.data["from"] == SLOW and sw.data["to"] == "nominal" and sw.t > 0
    w.wait_for(lambda: w.ctl.call("info").data["host_details"]["h2"]["kind"] == "nominal", what="kind in info")
    k_sw = w.step()
    w.wait_for(lambda: w.step() > k_sw + 10, what="steps after the swap")

    info = w.ctl.call("info").data
    c, errors = info["counters"], info["errors"]
    assert c.get("fallback_timeout", 0) == 0 and c.get("fallback_host_lost", 0) == 0, c
    assert errors.get("not_owner", 0) == 0, errors  # the old owner stopped acting for the aircraft it lost
    assert errors.get("stale_step", 0) == 0, errors
    # a bad swap is refused and the host keeps flying
    r = run_cli(capsys, "agent", "swap", *harness.ctl_args(), "--host-id", "h2", "--kind", "scripted:bogus=1")
    assert r.returncode == 1 and "unknown option" in r.stderr
    assert sim.returncode is None
