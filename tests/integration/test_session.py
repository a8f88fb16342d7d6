"""A sim server and an agent host as separate processes: the clock runs, ctl verbs work, Ctrl-C summarises."""

from __future__ import annotations

import json
import signal

import pytest

from tests.clikit import run_cli

from .conftest import FAST

pytestmark = pytest.mark.timeout(60)


def test_sim_and_agent_clock_advances(harness):
    sim = harness.sim("--mode", "realtime", "--speed", "100", *FAST)
    harness.agent("nominal", "h1")
    info = harness.ready(hosts=["h1"])
    assert info["mode"] == "realtime" and info["scenario"] == "nyc" and info["task"] == "T3"
    w = harness.watch()
    first = w.wait_for(lambda: w.clocks and w.clocks[-1].step, what="a clock")
    w.wait_for(lambda: w.clocks[-1].step >= first + 10, what="10 more steps")
    c = w.clocks[-1]
    assert c.mode == "realtime" and not c.paused and c.t == pytest.approx(c.step * 5.0)
    info = w.ctl.call("info").data
    assert info["hosts"]["h1"], "h1 controls aircraft"
    assert set(info["hosts"]["h1"]) <= set(info["aircraft"])
    assert info["host_details"]["h1"]["kind"] == "nominal" and info["host_details"]["h1"]["alive"]
    assert info["counters"]["actions_accepted"] > 0
    assert sim.returncode is None


def test_ctl_verbs(harness, capsys):
    # the ctl commands run in this process (their own zenoh session each) against the server process
    sim = harness.sim("--start-paused", "--mode", "realtime", "--speed", "50", *FAST)
    harness.ready()
    args = harness.ctl_args()
    r = run_cli(capsys, "ctl", *args, "info")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert info["paused"] and info["step"] == 0 and info["sim"] == harness.sim_id and info["obs_dim"] == 128
    assert len(info["vertiports"]) == 29 and info["plugins"]

    r = run_cli(capsys, "ctl", *args, "step", "7")
    assert r.returncode == 0, r.stderr
    assert "step 7" in r.stdout
    w = harness.watch()
    assert w.ctl.call("info").data["step"] == 7  # still paused: exactly 7 steps

    assert run_cli(capsys, "ctl", *args, "resume").returncode == 0
    w.wait_for(lambda: w.clocks and w.clocks[-1].step > 7 and not w.clocks[-1].paused, what="running")
    assert run_cli(capsys, "ctl", *args, "pause").returncode == 0
    k = w.ctl.call("info").data["step"]
    rep = w.ctl.call("info")
    assert rep.data["paused"] and rep.data["step"] == k

    flying = rep.data["aircraft"]
    r = run_cli(capsys, "ctl", *args, "stack", f"HDG {flying[0]},270")
    assert r.returncode == 0 and "heading 270" in r.stdout, (r.stdout, r.stderr)
    r = run_cli(capsys, "ctl", *args, "stack", "NOSUCH 1")
    assert r.returncode == 1 and "unknown command" in r.stderr
    w.wait_for(lambda: len(w.events_of("stack")) >= 2, what="stack events")
    ev = w.events_of("stack")
    assert ev[0].data["ok"] is True and ev[0].data["command"] == f"HDG {flying[0]},270" and ev[0].step == k
    assert ev[1].data["ok"] is False

    r = run_cli(capsys, "ctl", *args, "reset", "--seed", "5", "--day", "2", "--energy", "20-90")
    assert r.returncode == 0, r.stderr
    info = w.ctl.call("info").data
    assert (info["step"], info["seed"], info["day"], info["energy"]) == (0, 5, 2, [20.0, 90.0])
    w.wait_for(lambda: w.events_of("reset"), what="reset event")
    reset = w.events_of("reset")[-1].data
    assert reset["seed"] == 5 and reset["config"]["energy"]["initial_kwh"] == [20.0, 90.0]
    assert {"config", "seed", "day", "task", "scenario", "plugins", "version"} <= set(reset)

    # HOLD / OP through the stack
    assert run_cli(capsys, "ctl", *args, "stack", "OP").returncode == 0
    w.wait_for(lambda: w.ctl.call("info").data["step"] > 0, what="OP runs the sim")
    assert run_cli(capsys, "ctl", *args, "stack", "HOLD").returncode == 0
    assert w.ctl.call("info").data["paused"]
    # RESET through the stack restarts the episode and keeps the sim held
    assert w.ctl.call("stack", {"command": "RESET 7"}).ok
    info = w.ctl.call("info").data
    assert (info["step"], info["seed"], info["paused"]) == (0, 7, True)
    assert sim.returncode is None


def test_sigint_prints_summary_and_exits_0(harness):
    sim = harness.sim("--mode", "realtime", "--speed", "50", *FAST)
    harness.agent("nominal", "h1")
    harness.ready(hosts=["h1"])
    w = harness.watch()
    w.wait_for(lambda: w.step() >= 5, what="a few steps")
    sim.p.send_signal(signal.SIGINT)
    assert sim.wait(15) == 0
    out = sim.output()
    assert "stopped at step" in out
    assert "| terminal state | nominal |" in out and "| **reached a vertiport** |" in out
    assert "actions accepted" in out and "rejections by reason" in out


def test_window_end_exit_and_results(harness, tmp_path):
    res = tmp_path / "results.json"
    sim = harness.sim("--wait-hosts", "1", "--exit-at-end", "--results", str(res), *FAST)
    harness.agent("nominal", "h1")
    assert sim.wait(40) == 0
    doc = json.loads(res.read_text())
    assert doc["schema"] == "aamcm.results/1" and doc["mode"] == "zenoh-lockstep" and doc["complete"]
    assert doc["agents"]["nominal"]["flights"] > 0 and doc["steps"] == 180
    assert "window_end at step 180" in sim.output()


@pytest.mark.parametrize(
    "flags, needle",
    [
        (["--energy", "90-20"], "energy"),
        (["--task", "T9"], "T9"),
        (["--listen", "foo"], "endpoint"),
        (["--speed", "0"], "speed"),
        (["--fallback", "nosuchagent"], "nosuchagent"),
    ],
)
def test_bad_flags_exit_2(flags, needle, capsys):
    # in-process: each flag is refused before any session opens (a refusal that went missing would listen on
    # the loopback port 1 and run until the test's timeout)
    args = ["sim", "--sim-id", "bad", *(["--listen", "tcp/127.0.0.1:1"] if "--listen" not in flags else []), *flags]
    r = run_cli(capsys, *args)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert len(r.stderr.strip().splitlines()) == 1 and needle in r.stderr
