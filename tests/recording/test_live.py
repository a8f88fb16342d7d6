"""End to end over zenoh on loopback: ``aamcm record`` + ``aamcm sim`` + ``aamcm agent`` (+ a live swap, a host
that stalls and one that dies) as separate processes; the recording holds the swap and the fallbacks, stops by
itself at the end of the episode, verifies as identical, and ``aamcm replay`` publishes it again."""

from __future__ import annotations

import signal
import subprocess
import time
from pathlib import Path

import pytest

from protocol.codec import decode
from protocol.zenoh_config import make_config
from sim_server.control import ControlClient, ControlError, open_session
from sim_server.recording import read_recording
from sim_server.recording.live import start_recorder
from sim_server.recording.verify import verify_recording
from tests.recording.reckit import wait_line

launch = pytest.importorskip("sim_server.launch")
pytest.importorskip("agent_client.host")

SIM = "rec-it"


def _start(args, log: Path):
    return launch.start(args, stdout=log.open("w"), stderr=subprocess.STDOUT)


def _wait_info(ctl, cond, what: str, procs, timeout: float = 60.0) -> dict:
    """Poll the sim's ``info`` until ``cond(info)``; fail when the episode ends first, a process exits or
    ``timeout`` s pass (the sim runs in realtime: waiting on what it reports, not on the wall clock)."""
    deadline = time.monotonic() + timeout
    while True:
        for p in procs:
            if p.poll() is not None:
                raise AssertionError(f"{p.args[3:5]} exited with {p.returncode} while waiting for {what}")
        try:
            info = ctl.call("info", timeout=5.0).data
        except ControlError as e:  # the sim ended (and exited) first
            raise AssertionError(f"{what}: not seen ({e})") from None
        if cond(info):
            return info
        if info["done"] or time.monotonic() > deadline:
            raise AssertionError(f"{what}: not seen by step {info['step']} (done: {info['done']})")
        time.sleep(0.02)


def _accepted(info: dict) -> int:
    return int(info["counters"].get("actions_accepted", 0))


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """One recorded session: returns (recording path, folder with the process logs)."""
    d = tmp_path_factory.mktemp("live")
    out = d / "session.mcap"
    p_rec, p_sim = launch.free_port(), launch.free_port()
    procs: list[subprocess.Popen] = []
    try:
        # the recorder listens and the sim connects to it, so its subscription is in place before the reset event
        rec = start_recorder(SIM, out, p_rec, d / "record.log")  # returns once subscribed
        procs.append(rec)
        sim = _start(["sim", "--sim-id", SIM, "--listen", launch.endpoint(p_sim), "--connect", launch.endpoint(p_rec),
                      "--mode", "realtime", "--speed", "40", "--task", "T3", "--seed", "4", "--window-h", "0.1",
                      "--fleet", "40", "--wait-hosts", "1", "--lockstep-timeout", "0.5", "--exit-at-end"],
                     d / "sim.log")
        procs.append(sim)
        agent = _start(["agent", "--sim-id", SIM, "--connect", launch.endpoint(p_sim), "--kind", "heuristic",
                        "--host-id", "h1"], d / "agent.log")
        procs.append(agent)
        launch.wait_ready(SIM, p_sim, hosts=["h1"], procs=procs, timeout=60)
        cfg = lambda: make_config(mode="client", connect=[launch.endpoint(p_sim)])  # noqa: E731
        with open_session(cfg, 30.0) as zs:
            ctl = ControlClient(zs, SIM)
            _wait_info(ctl, lambda i: i["step"] >= 8, "8 steps flown by the heuristic", procs)
            ctl.call("pause")  # held while the swap process starts (seconds on a loaded machine; 9 s fly the window)
            swap = _start(["agent", "swap", "--sim-id", SIM, "--connect", launch.endpoint(p_sim), "--host-id", "h1",
                           "--kind", "nominal"], d / "swap.log")
            assert swap.wait(60) == 0, (d / "swap.log").read_text()
            k = ctl.call("resume").step
            _wait_info(ctl, lambda i: i["step"] >= k + 3, "3 steps flown by the nominal agent", procs)
            late = ctl.call("info").data["counters"].get("fallback_timeout", 0)
            agent.send_signal(signal.SIGSTOP)  # the host stalls: its aircraft fall back (reason timeout)
            _wait_info(ctl, lambda i: i["counters"].get("fallback_timeout", 0) > late, "a timeout fallback", procs)
            agent.send_signal(signal.SIGCONT)
            n = _accepted(ctl.call("info").data)
            _wait_info(ctl, lambda i: _accepted(i) > n, "the host answering again", procs)
            agent.send_signal(signal.SIGKILL)  # the host dies: its aircraft are released (host_lost)
        agent.wait(10)
        assert sim.wait(90) == 0, (d / "sim.log").read_text()[-3000:]
        assert rec.wait(30) == 0, (d / "record.log").read_text()
    finally:
        for p in reversed(procs):
            launch.stop(p, sig=signal.SIGINT)
    return out, d


def test_session_recording_holds_the_swap_and_the_fallbacks(session):
    out, d = session
    assert "end of episode" in (d / "record.log").read_text()  # --until-end stopped it
    rec = read_recording(out)
    assert rec.complete
    kinds = {m.kind for m in rec.messages}
    assert {"frame", "clock", "events", "applied", "actions", "server", "host"} <= kinds
    events = [decode(m.payload) for m in rec.of_kind("events")]
    by_kind: dict[str, list] = {}
    for e in events:
        by_kind.setdefault(e.kind, []).append(e)
    assert by_kind["reset"][0].data["seed"] == 4
    sw = by_kind["agent_switch"]
    assert sw[0].data["host"] == "h1" and sw[0].data["from"].startswith("heuristic") and sw[0].data["to"] == "nominal"
    reasons = {e.data.get("reason") for e in by_kind.get("fallback", [])}
    assert "timeout" in reasons, reasons
    assert any(e.data.get("why") == "host_lost" for e in by_kind.get("release", []))
    assert by_kind["info"][-1].data["what"] == "window_end"
    assert by_kind["info"][-1].data["hosts"]["h1"]["actions_accepted"] > 0  # counted per host too
    presence = [m.unpack() for m in rec.of_kind("host")]
    assert [p["alive"] for p in presence if p["key"].endswith("/host/h1/alive")][-1] is False


def test_session_recording_verifies(session):
    res = verify_recording(session[0])
    assert res.identical, res.mismatch.line()
    assert res.frames == 72 and res.flights > 0


def test_replay_publishes_the_recording_again_and_an_agent_can_fly_it(session, tmp_path):
    out, _ = session
    again = tmp_path / "again.mcap"
    p_rec, p_rp = launch.free_port(), launch.free_port()
    procs = []
    try:
        rec = _start(["record", "--sim-id", "rp", "--listen", launch.endpoint(p_rec), "--out", str(again),
                      "--until-end"], tmp_path / "record.log")
        procs.append(rec)
        wait_line(tmp_path / "record.log", "recording", procs)
        rp = _start(["replay", str(out), "--speed", "4", "--sim-id", "rp", "--listen", launch.endpoint(p_rp),
                     "--connect", launch.endpoint(p_rec), "--wait", "30", "--wait-hosts", "1"],
                    tmp_path / "replay.log")
        procs.append(rp)
        agent = _start(["agent", "--sim-id", "rp", "--connect", launch.endpoint(p_rp), "--kind", "heuristic",
                        "--host-id", "under-test"], tmp_path / "agent.log")
        procs.append(agent)
        assert rp.wait(60) == 0, (tmp_path / "replay.log").read_text()
        assert rec.wait(30) == 0, (tmp_path / "record.log").read_text()
        agent.wait(30)
    finally:
        for p in reversed(procs):
            launch.stop(p)
    src = [decode(m.payload) for m in read_recording(out).of_kind("frame")]
    again_rec = read_recording(again)
    got = [decode(m.payload) for m in again_rec.of_kind("frame")]
    assert [(f.step, f.acids) for f in got] == [(f.step, f.acids) for f in src]
    assert all((a.energy_kwh == b.energy_kwh).all() for a, b in zip(got, src, strict=True))
    assert all(set(f.owners) <= {"under-test"} for f in got)  # the replay hands the aircraft to the claimant
    assert "published" in (tmp_path / "replay.log").read_text()
    # the agent under test answered the replayed frames (open loop: the replay ignores its actions)
    assert any(m.key.endswith("/host/under-test/actions") for m in again_rec.messages)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_record_stops_cleanly_on_a_signal(tmp_path, sig):
    out = tmp_path / "idle.mcap"
    rec = _start(["record", "--sim-id", "nobody", "--listen", launch.endpoint(launch.free_port()), "--out", str(out)],
                 tmp_path / "record.log")
    try:
        wait_line(tmp_path / "record.log", "recording", [rec])
        rec.send_signal(sig)
        assert rec.wait(20) == 1, (tmp_path / "record.log").read_text()  # it never reached a sim: it says so
    finally:
        launch.stop(rec)
    assert "warning: never reached sim 'nobody'" in (tmp_path / "record.log").read_text()
    r = read_recording(out)
    assert r.complete and r.messages == []  # closed cleanly all the same
