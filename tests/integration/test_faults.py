"""Faults: an agent host killed mid-episode, and every kind of bad message sent to the server."""

from __future__ import annotations

import math
import signal

import msgpack
import numpy as np
import pytest

from agent_client.agents import available
from protocol import SCHEMA_VERSION, Action, ActionBatch, Reroute, encode
from protocol.conformance import sample_frame
from protocol.validation import MAX_PAYLOAD, REASONS
from protocol.zenoh_config import BLOCK

pytestmark = pytest.mark.timeout(60)

FALLBACK = "heuristic" if "heuristic" in available() else "nominal"  # the server runs it for lost aircraft


def test_killed_host_fallback_then_restart_reclaims(harness):
    sim = harness.sim("--wait-hosts", "1", "--window-h", "3", "--fleet", "20", "--lockstep-timeout", "0.5",
                      "--fallback", FALLBACK)
    h1 = harness.agent("scripted:delay=0.02", "h1")
    harness.ready(hosts=["h1"])
    w = harness.watch()
    w.wait_for(lambda: w.step() >= 10, what="h1 flying")
    h1.p.send_signal(signal.SIGKILL)
    h1.wait(5)
    # the host is gone: its aircraft are released and the fallback flies them (timeout or host lost)
    lost = w.wait_for(lambda: [e for e in w.events_of("release") if e.data.get("why") == "host_lost"],
                      what="release on liveliness loss")[0]
    assert lost.data["host"] == "h1" and lost.data["aircraft"]
    fb = w.wait_for(lambda: w.events_of("fallback"), what="a fallback event")[0]
    assert fb.data["reason"] in ("timeout", "host_lost") and fb.data["host"] == "h1" and fb.data["aircraft"]
    assert fb.data["agent"] == FALLBACK
    k = w.step()
    w.wait_for(lambda: w.step() > k + 20, what="the sim going on without h1")
    assert w.ctl.call("pause").ok
    info = w.ctl.call("info").data
    assert "h1" not in info["hosts"] and "h1" not in info["hosts_alive"]
    # restarted, the host claims its aircraft again
    harness.agent("scripted:delay=0.02", "h1")
    w.wait_for(lambda: len([e for e in w.events_of("claim") if e.data["host"] == "h1"]) >= 1
               and w.ctl.call("info").data["hosts"].get("h1"), what="h1 reclaiming")
    info = w.ctl.call("info").data
    assert set(info["hosts"]["h1"]) == set(info["aircraft"])
    accepted = info["counters"]["actions_accepted"]
    assert w.ctl.call("resume").ok
    w.wait_for(lambda: w.ctl.call("info").data["counters"]["actions_accepted"] > accepted + 20,
               what="h1's actions accepted again")
    assert sim.returncode is None


def _raw(d: dict) -> bytes:
    return msgpack.packb(d, use_bin_type=True)


def test_every_bad_message_rejected_and_counted(harness):
    sim = harness.sim("--window-h", "3", "--fleet", "20", "--lockstep-timeout", "20")
    harness.ready()
    w = harness.watch()
    s, k, sid = w.session, w.k, harness.sim_id
    # the raw session is a host that claims everything and never answers: each step stays open 20 s
    w.watch_frames()  # before the claim: the first frame naming "raw" is the step that stays open
    token = s.liveliness().declare_token(k.host_token("raw"))
    try:
        assert w.ctl.call("claim", {"host": "raw", "patterns": ["*"]}).ok
        f = w.wait_for(lambda: [x for x in w.frames if "raw" in (x.owners or [])], what="a step waiting for raw")[-1]
        step, a0 = f.step, f.acids[0]
        pa = s.declare_publisher(k.actions("raw"), congestion_control=BLOCK)
        pi = s.declare_publisher(k.actions("intruder"), congestion_control=BLOCK)
        pac = s.declare_publisher(k.action("raw", a0), congestion_control=BLOCK)

        def batch(*acts, host="raw", st=step) -> bytes:
            return encode(ActionBatch(host=host, step=st, actions=list(acts)), sid)

        good = {"v": SCHEMA_VERSION, "sim": sid, "kind": "actions", "host": "raw", "step": step,
                "actions": [{"acid": a0}]}
        sends = [
            (pa, b"\x00\xffnot msgpack at all", "garbage"),
            (pa, _raw({**good, "v": 99}), "schema_version"),
            (pa, encode(sample_frame(1, step), sid), "wrong_kind"),
            (pa, _raw({**good, "step": "seven"}), "wrong_type"),
            (pa, _raw({k_: v for k_, v in good.items() if k_ != "step"}), "missing_field"),
            (pa, _raw({**good, "t": math.nan}), "non_finite"),
            (pa, _raw({**good, "actions": [{"acid": a0, "action": 9}]}), "out_of_range"),
            (pa, b"\x91" + b"\xc4\x00" * (MAX_PAYLOAD // 2 + 1), "oversized"),
            (pa, batch(Action("AC999", step, 5, host="raw")), "unknown_aircraft"),
            (pa, batch(Action(a0, step - 1, 5, host="raw"), st=step - 1), "stale_step"),
            (pa, batch(Action(a0, step + 3, 5, host="raw"), st=step + 3), "future_step"),
            (pi, batch(Action(a0, step, 5, host="intruder"), host="intruder"), "not_owner"),
            (pa, _raw({**good, "sim": "someone-else"}), "wrong_sim"),
            # a reroute with a NaN waypoint, sent per aircraft
            (pac, _raw({"v": SCHEMA_VERSION, "sim": sid, "kind": "action", "acid": a0, "step": step, "host": "raw",
                        "reroute": {"vertiport": "JRB", "waypoints": [[math.nan, -74.0]]}}), "non_finite"),
        ]
        for pub, payload, _ in sends:
            pub.put(payload)
        # a reroute to an unknown vertiport is rejected; a good action after it in the same step is taken
        pa.put(batch(Action(a0, step, 0, reroute=Reroute("NOPE", []), host="raw"), Action("AC998", step, 5,
                                                                                          host="raw")))
        pa.put(batch(Action(a0, step, 6, host="raw")))
        want = {r: sum(1 for *_, x in sends if x == r) for r in REASONS}
        want["out_of_range"] += 1  # the reroute to an unknown vertiport
        want["unknown_aircraft"] += 1  # AC998, beside it in the same batch
        errs = w.wait_for(lambda: (e := w.ctl.call("info").data["errors"]) and all(
            e.get(r, 0) >= n for r, n in want.items()) and e, timeout=10, what="every reason counted")
        assert set(errs) == set(REASONS), errs
        w.wait_for(lambda: {e.reason for e in w.errors} == set(REASONS), timeout=5, what="reports on errors")
        info = w.ctl.call("info").data
        assert info["counters"]["actions_accepted"] >= 1
        for pub in (pa, pi, pac):
            pub.undeclare()
    finally:
        token.undeclare()
    # the server is alive and steps on
    k0 = w.ctl.call("info").data["step"]
    w.wait_for(lambda: w.ctl.call("info").data["step"] > k0, what="the server stepping on")
    assert sim.returncode is None
    assert np.isfinite(w.ctl.call("info").data["t"])
