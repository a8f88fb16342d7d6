"""Starting and stopping the processes of a session on one machine: a zenoh router, the sim server, agent hosts
and a recorder, each a fresh ``python -m sim_server.cli ...`` (never a fork of a process holding a zenoh
session). Used by ``aamcm demo``, the integration tests and the benchmarks. ``env`` adds environment
variables to one process (credentials: ``AAMCM_ZENOH_USER``, ``AAMCM_ZENOH_PASSWORD_FILE``, ...).

    port = free_port()
    sim = start_sim("s1", port, "--wait-hosts", "1", "--exit-at-end")
    agent = start_agent("s1", port, "nominal", host_id="h1")
    wait_ready("s1", port)
    ...
    stop(agent); stop(sim)
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO

ROOT = Path(__file__).resolve().parents[1]


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now (bind to port 0, read it, close it)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def _env(extra: dict[str, str] | None = None) -> dict[str, str]:
    env = dict(os.environ)
    env.update(extra or {})
    pp = env.get("PYTHONPATH", "")
    if str(ROOT) not in pp.split(os.pathsep):
        env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + ([pp] if pp else []))
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


def start(args: Sequence[str], *, stdout: IO | int | None = None, stderr: IO | int | None = None,
          cwd: str | os.PathLike | None = None, env: dict[str, str] | None = None) -> subprocess.Popen:
    """``python -m sim_server.cli ARGS...`` as a new process (text mode)."""
    return subprocess.Popen([sys.executable, "-m", "sim_server.cli", *map(str, args)], env=_env(env), cwd=cwd,
                            stdout=stdout, stderr=stderr, text=True, start_new_session=False)


def start_router(port: int, *extra: str, **kw) -> subprocess.Popen:
    """``aamcm router`` listening on ``tcp/127.0.0.1:<port>``; ``extra``: more flags (``--zenoh-config FILE``)."""
    return start(["router", "--listen", endpoint(port), *extra], **kw)


def start_sim(sim_id: str, port: int, *extra: str, **kw) -> subprocess.Popen:
    """The sim server, listening on ``tcp/127.0.0.1:<port>`` (peer mode); ``extra``: more ``aamcm sim`` flags."""
    return start(["sim", "--sim-id", sim_id, "--listen", endpoint(port), *extra], **kw)


def start_agent(sim_id: str, port: int, kind: str, *extra: str, host_id: str | None = None,
                aircraft: str | None = None, **kw) -> subprocess.Popen:
    """An agent host connected (client mode) to the server on ``port``."""
    args = ["agent", "--sim-id", sim_id, "--connect", endpoint(port), "--kind", kind]
    if host_id:
        args += ["--host-id", host_id]
    if aircraft:
        args += ["--aircraft", aircraft]
    return start([*args, *extra], **kw)


def wait_ready(sim_id: str, port: int, *, timeout: float = 30.0, hosts: Sequence[str] = (),
               procs: Sequence[subprocess.Popen] = ()) -> dict:
    """Wait until the server answers ``info`` and the agent hosts ``hosts`` have claimed; return the info.

    Raises RuntimeError if one of ``procs`` exits first, TimeoutError after ``timeout`` s."""
    from protocol.zenoh_config import make_config
    from sim_server.control import ControlClient, ControlError, open_session

    deadline = time.monotonic() + timeout
    with open_session(lambda: make_config(mode="client", connect=[endpoint(port)]), timeout) as session:
        ctl = ControlClient(session, sim_id)
        while True:
            for p in procs:
                if p.poll() is not None:
                    raise RuntimeError(f"process {p.args[3:5]} exited with {p.returncode} before the sim was ready")
            try:
                if ctl.server_alive(timeout=0.5):
                    info = ctl.call("info", timeout=5.0).data
                    if all(h in info["hosts"] for h in hosts):
                        return info
            except ControlError:
                pass
            if time.monotonic() > deadline:
                raise TimeoutError(f"sim {sim_id!r} on port {port} not ready within {timeout:g} s")
            time.sleep(0.1)


def stop(proc: subprocess.Popen | None, *, timeout: float = 5.0, sig: int = signal.SIGINT) -> int | None:
    """Stop a process cleanly (``sig``, default SIGINT), then terminate, then kill; return its exit status."""
    if proc is None:
        return None
    if proc.poll() is None:
        try:
            proc.send_signal(sig)
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.terminate()
            try:
                proc.wait(timeout)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout)
    return proc.returncode
