"""Failing well (docs/deploy.md): every bad input is refused before the run starts with one line naming the flag
or file (exit status 2, no traceback); an unreachable endpoint is named within --timeout; a recorder that never
reached a sim says so; late actions are reported to the host that sent them, with the real deadline."""

from __future__ import annotations

import subprocess
import sys

import pytest

from sim_server import launch
from sim_server.cli import main

pytestmark = pytest.mark.timeout(120)

DEAD = launch.endpoint(launch.free_port())  # nothing listens there
SIM = ["sim", "--sim-id", "s1", "--listen", launch.endpoint(launch.free_port())]


def run(argv: list[str], capsys) -> tuple[int, str]:
    """``aamcm ARGV`` in this process: (exit status, stderr)."""
    try:
        rc = main(argv)
    except SystemExit as e:  # argparse
        rc = e.code
    return rc, capsys.readouterr().err


@pytest.mark.parametrize("argv, needle", [
    (SIM + ["--window-h", "0.001"], "--window-h 0.001 is shorter than one decision interval"),
    (SIM + ["--fleet", "1", "--window-h", "0.01"], "--window-h 0.01 with --fleet 1: no flight departs"),
    (SIM + ["--day", str(2**70)], "argument --day: must be in 0..9223372036854775807"),
    (SIM + ["--seed", str(2**64)], "argument --seed: must be in 0..9223372036854775807"),
    (SIM + ["--seed", "-1"], "argument --seed"),
    (SIM + ["--results", "/proc/nope/x"], "--results /proc/nope/x: cannot create the folder /proc/nope"),
    (SIM + ["--flights", "/proc/nope/f.json"], "--flights /proc/nope/f.json"),
    (SIM + ["--record", "/proc/nope/s.mcap"], "--record /proc/nope/s.mcap"),
    (SIM + ["--scenario", "/nope"], "--scenario /nope: no such shipped scenario"),
    (SIM + ["--zenoh-config", "/nope.json5"], "--zenoh-config /nope.json5: no such file"),
    (["demo", "--seed", str(2**64)], "argument --seed"),
    (["ctl", "--sim-id", "s1", "--connect", DEAD, "reset", "--seed", str(2**64)], "argument --seed"),
    (["agent", "--sim-id", "s1", "--connect", DEAD, "--kind", "nominal", "--timeout", "1"], f"cannot reach {DEAD}"),
    (["ctl", "--sim-id", "s1", "--connect", DEAD, "info", "--timeout", "1"], f"cannot reach {DEAD}"),
    (["record", "--sim-id", "s1", "--connect", DEAD, "--out", "/tmp/never.mcap", "--timeout", "1"],
     f"cannot reach {DEAD}"),
    (["record", "--sim-id", "s1", "--connect", DEAD, "--out", "/proc/nope/s.mcap"], "--out /proc/nope/s.mcap"),
])
def test_bad_input_is_one_line_and_exit_2(argv, needle, capsys):
    rc, err = run(argv, capsys)
    assert rc == 2, err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert needle in err, err


def test_demo_with_a_missing_scenario_stops_before_starting_anything(tmp_path, capsys):
    rc, err = run(["demo", "--scenario", "/nope", "--out", str(tmp_path / "demo")], capsys)
    assert rc == 2 and err.count("\n") == 1
    assert "--scenario /nope: no such shipped scenario" in err
    assert not (tmp_path / "demo" / "sim.log").exists()  # no process was started


def test_the_console_script_too():
    """The same through a real process: the exit status and the one line on stderr."""
    for argv, needle in ((SIM + ["--window-h", "0.001"], "--window-h 0.001"),
                         (["agent", "--sim-id", "s1", "--connect", DEAD, "--kind", "nominal", "--timeout", "1"],
                          f"cannot reach {DEAD}")):
        r = subprocess.run([sys.executable, "-m", "sim_server.cli", *argv], capture_output=True, text=True,
                           timeout=60, env=launch._env())
        assert r.returncode == 2 and r.stderr.count("\n") == 1 and needle in r.stderr, r.stderr


def test_record_that_never_reached_a_sim_warns_and_exits_1(tmp_path, capsys):
    out = tmp_path / "nothing.mcap"
    rc = main(["record", "--sim-id", "s1", "--listen", launch.endpoint(launch.free_port()), "--out", str(out),
               "--duration", "1"])
    err = capsys.readouterr().err
    assert rc == 1
    assert "warning: never reached sim 's1'" in err and err.count("\n") == 1


def test_late_actions_are_reported_to_their_host_with_the_real_deadline(harness):
    # 10 ms per step (x500) and a host that answers after 60 ms: every action it sends is late
    sim = harness.sim("--mode", "realtime", "--speed", "500", "--window-h", "0.1", "--fleet", "10", "--wait-hosts",
                      "1", "--exit-at-end")
    host = harness.agent("scripted:delay=0.06", "h1")
    assert sim.wait(60) == 0, sim.output()
    assert host.wait(30) == 0, host.output()
    out = host.output()
    assert "the server rejected 1 of this host's messages as stale_step so far" in out
    summary = [ln for ln in out.splitlines() if ln.startswith("host h1: answered")][-1]
    assert summary.startswith("host h1: answered") and "the server rejected " in summary, summary
    n = int(summary.split("the server rejected ")[1].split()[0])  # the server's exact count, from its last word
    by = dict(x.rsplit(" ", 1) for x in summary.split("(", 1)[1].split(")", 1)[0].split(", "))
    assert n > 0 and int(by["stale_step"]) > 0 and sum(map(int, by.values())) == n, summary
    warnings = [ln for ln in sim.output().splitlines() if "no action from host h1" in ln]
    assert warnings and all("within the realtime deadline of 10 ms" in w for w in warnings)
    assert len(warnings) <= 8  # throttled: the 1st, 2nd, 4th, ... step
