"""Integration harness: real ``aamcm sim`` / ``aamcm agent`` processes on tcp/127.0.0.1 free ports, a raw zenoh
client session to watch and poke them, and clean-up that always runs."""

from __future__ import annotations

import subprocess
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

zenoh = pytest.importorskip("zenoh")

from protocol import Clock, Event, Frame, decode, keys  # noqa: E402
from protocol.zenoh_config import make_config  # noqa: E402
from sim_server import launch  # noqa: E402
from sim_server.control import ControlClient, open_session  # noqa: E402
from tests.integration.prockit import stop_all  # noqa: E402

FAST = ["--window-h", "0.25", "--fleet", "30"]
"""A short window (180 steps) of a small fleet: what most tests fly."""


class Proc:
    """A started process with its output captured to a file (read it with ``.output()``)."""

    def __init__(self, popen: subprocess.Popen, log: Path) -> None:
        self.p = popen
        self.log = log

    def output(self) -> str:
        return self.log.read_text() if self.log.exists() else ""

    def wait(self, timeout: float) -> int:
        return self.p.wait(timeout)

    @property
    def returncode(self) -> int | None:
        return self.p.poll()


class Watch:
    """A raw client session on the sim's key space: events, clocks and frames as they arrive, and ctl."""

    def __init__(self, sim: str, port: int) -> None:
        self.sim = sim
        self.k = keys.Keys(sim)
        self.session = open_session(lambda: make_config(mode="client", connect=[launch.endpoint(port)]), 20.0)
        self.ctl = ControlClient(self.session, sim)
        self._lock = threading.RLock()
        self.events: list[Event] = []
        self.clocks: list[Clock] = []
        self.frames: list[Frame] = []
        self.errors: list = []
        self._subs = [
            self.session.declare_subscriber(self.k.events(), self._add(self.events, Event)),
            self.session.declare_subscriber(self.k.clock(), self._add(self.clocks, Clock)),
            self.session.declare_subscriber(self.k.errors(), self._add(self.errors, None)),
        ]

    def _add(self, into: list, cls) -> Callable:
        def cb(sample) -> None:
            try:
                msg = decode(sample.payload.to_bytes(), cls, sim=self.sim)
            except Exception:
                return
            with self._lock:
                into.append(msg)
        return cb

    def watch_frames(self, keep: int = 50) -> None:
        """Also keep the last ``keep`` frames."""
        def cb(sample) -> None:
            try:
                f = decode(sample.payload.to_bytes(), Frame, sim=self.sim)
            except Exception:
                return
            with self._lock:
                self.frames.append(f)
                del self.frames[:-keep]
        self._subs.append(self.session.declare_subscriber(self.k.frame(), cb))

    def wait_for(self, pred: Callable[[], object], timeout: float = 15.0, what: str = "condition"):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                got = pred()
            if got:
                return got
            time.sleep(0.02)
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def events_of(self, kind: str) -> list[Event]:
        with self._lock:
            return [e for e in self.events if e.kind == kind]

    def step(self) -> int:
        with self._lock:
            return self.clocks[-1].step if self.clocks else -1

    def close(self) -> None:
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:
                pass
        self.session.close()


class Harness:
    """Starts processes and watches; ``close()`` (run by the fixture, always) stops every one of them."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs: list[Proc] = []
        self.watches: list[Watch] = []
        self.port = launch.free_port()
        self.sim_id = f"it{self.port}"

    def _start(self, name: str, fn, *args, **kw) -> Proc:
        log = self.tmp / f"{name}-{len(self.procs)}.log"
        f = open(log, "w")  # noqa: SIM115 - closed with the process
        p = fn(*args, stdout=f, stderr=subprocess.STDOUT, **kw)
        f.close()
        proc = Proc(p, log)
        self.procs.append(proc)
        return proc

    def sim(self, *flags: str) -> Proc:
        return self._start("sim", launch.start_sim, self.sim_id, self.port, *flags)

    def agent(self, kind: str, host_id: str, *flags: str, aircraft: str | None = None) -> Proc:
        return self._start(f"agent-{host_id}", launch.start_agent, self.sim_id, self.port, kind, *flags,
                           host_id=host_id, aircraft=aircraft)

    def cli(self, *args: str, timeout: float = 30.0) -> subprocess.CompletedProcess:
        """Run one short ``aamcm`` command to completion."""
        import sys

        return subprocess.run([sys.executable, "-m", "sim_server.cli", *args], env=launch._env(), capture_output=True,
                              text=True, timeout=timeout)

    def ctl_args(self) -> list[str]:
        return ["--sim-id", self.sim_id, "--connect", launch.endpoint(self.port)]

    def watch(self) -> Watch:
        w = Watch(self.sim_id, self.port)
        self.watches.append(w)
        return w

    def ready(self, hosts=(), timeout: float = 30.0) -> dict:
        return launch.wait_ready(self.sim_id, self.port, timeout=timeout, hosts=hosts, procs=[p.p for p in self.procs])

    def close(self) -> None:
        for w in self.watches:
            try:
                w.close()
            except Exception:
                pass
        stop_all([p.p for p in self.procs])


@pytest.fixture
def harness(tmp_path):
    h = Harness(tmp_path)
    try:
        yield h
    finally:
        h.close()
