"""A deployment on loopback for the tests of docs/deploy.md: an ``aamcm router`` (optionally secured with the
shipped configs of docker/zenoh/ and passwords written for the test), and aamcm processes that connect to it
as clients, each with its own identity. Everything it starts is stopped by ``close()``."""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from protocol import access
from protocol.zenoh_config import make_config
from sim_server import launch
from sim_server.control import ControlClient, open_session
from tests.integration.prockit import stop_all

ROOT = Path(__file__).resolve().parents[2]
SHIPPED = ROOT / "docker" / "zenoh"
USERS = ("sim", "h1", "h2", "operator", "viewer", "recorder")
SHORT = ["--window-h", "0.1", "--fleet", "10"]
"""72 decision steps of 10 aircraft."""


class Proc:
    """A started ``aamcm`` process with its output in a log file."""

    def __init__(self, name: str, popen: subprocess.Popen, log: Path) -> None:
        self.name = name
        self.p = popen
        self.log = log

    def output(self) -> str:
        return self.log.read_text() if self.log.exists() else ""

    def wait_line(self, text: str, timeout: float = 30.0, *, count: int = 1) -> str:
        """Wait until ``text`` appears ``count`` times in the output; AssertionError (with the output) if the
        process exits first or ``timeout`` passes."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            out = self.output()
            if out.count(text) >= count:
                return out
            if self.p.poll() is not None:
                out = self.output()
                if out.count(text) >= count:
                    return out
                raise AssertionError(f"{self.name} exited with {self.p.returncode} before {text!r}:\n{out[-3000:]}")
            time.sleep(0.05)
        raise AssertionError(f"{self.name}: {text!r} not seen within {timeout} s:\n{self.output()[-3000:]}")

    def wait(self, timeout: float) -> int:
        return self.p.wait(timeout)

    @property
    def returncode(self) -> int | None:
        return self.p.poll()


class Deployment:
    """A router on a free loopback port and the processes around it."""

    def __init__(self, tmp: Path, *, secure: bool = True, tls: bool = False) -> None:
        self.tmp = tmp
        tmp.mkdir(parents=True, exist_ok=True)
        self.secure = secure
        self.tls = tls
        self.port = launch.free_port()
        self.endpoint = f"{'tls' if tls else 'tcp'}/127.0.0.1:{self.port}"
        self.procs: list[Proc] = []
        self.secrets = tmp / "secrets"
        self.tls_dir = tmp / "tls"
        if secure:
            access.write_secrets(self.secrets, USERS)
        if tls:
            access.write_tls(self.tls_dir)
        self.router: Proc | None = None

    # ------------------------------------------------------------------ identities
    def password(self, user: str) -> str:
        return (self.secrets / f"{user}_password").read_text().strip()

    def env(self, user: str | None) -> dict[str, str]:
        """The environment of a process that logs in as ``user`` (None: anonymous)."""
        env: dict[str, str] = {}
        if self.secure and user is not None:
            env["AAMCM_ZENOH_PASSWORD_FILE"] = str(self.secrets / f"{user}_password")
        if self.tls:
            env["AAMCM_ZENOH_TLS_ROOT_CA"] = str(self.tls_dir / "ca.pem")
        return env

    def client_args(self, user: str | None) -> list[str]:
        """``--zenoh-config`` (the shipped one of ``user``) and ``--connect`` the router."""
        args = ["--connect", self.endpoint]
        if self.secure and user is not None:
            args = ["--zenoh-config", str(SHIPPED / f"{user}.json5"), *args]
        return args

    # ------------------------------------------------------------------ processes
    def start(self, name: str, args: list[str], user: str | None = None, env: dict[str, str] | None = None) -> Proc:
        log = self.tmp / f"{name}-{len(self.procs)}.log"
        with open(log, "w") as f:
            p = launch.start(args, stdout=f, stderr=subprocess.STDOUT, env={**self.env(user), **(env or {})})
        proc = Proc(name, p, log)
        self.procs.append(proc)
        return proc

    def start_router(self) -> Proc:
        args = ["router", "--listen", self.endpoint]
        env: dict[str, str] = {}
        if self.secure:
            args += ["--zenoh-config", str(SHIPPED / ("router-tls.json5" if self.tls else "router.json5"))]
            env["AAMCM_ZENOH_USERS_FILE"] = str(self.secrets / "zenoh_users")
        if self.tls:
            env.update(AAMCM_ZENOH_TLS_ROOT_CA=str(self.tls_dir / "ca.pem"),
                       AAMCM_ZENOH_TLS_CERT=str(self.tls_dir / "router.pem"),
                       AAMCM_ZENOH_TLS_KEY=str(self.tls_dir / "router-key.pem"))
        self.router = self.start("router", args, env=env)
        self.router.wait_line("aamcm router: listening")
        return self.router

    def sim(self, sim_id: str, *flags: str, user: str = "sim") -> Proc:
        return self.start(f"sim-{sim_id}", ["sim", "--sim-id", sim_id, *self.client_args(user), *flags], user)

    def agent(self, sim_id: str, host: str, kind: str, *flags: str, user: str | None = None) -> Proc:
        user = user or host
        return self.start(f"agent-{host}", ["agent", "--sim-id", sim_id, "--host-id", host, "--kind", kind,
                                            *self.client_args(user), *flags], user)

    def recorder(self, sim_id: str, out: Path, *flags: str, user: str = "recorder") -> Proc:
        return self.start(f"record-{out.stem}", ["record", "--sim-id", sim_id, "--out", str(out),
                                                 *self.client_args(user), *flags], user)

    def cli(self, args: list[str], user: str | None = None, timeout: float = 60.0,
            env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
        """Run one short ``aamcm`` command to completion."""
        return subprocess.run([sys.executable, "-m", "sim_server.cli", *args], capture_output=True, text=True,
                              timeout=timeout, env=launch._env({**self.env(user), **(env or {})}))

    # ------------------------------------------------------------------ in-test sessions
    @contextlib.contextmanager
    def session(self, user: str | None, password: str | None = None, timeout: float = 10.0) -> Iterator:
        """A zenoh session of this test process logged in as ``user`` (its password, or ``password``)."""
        keys = ("AAMCM_ZENOH_PASSWORD", "AAMCM_ZENOH_PASSWORD_FILE", "AAMCM_ZENOH_TLS_ROOT_CA")
        saved = {k: os.environ.pop(k, None) for k in keys}
        try:
            if user is not None and self.secure:
                os.environ["AAMCM_ZENOH_PASSWORD"] = password if password is not None else self.password(user)
            if self.tls:
                os.environ["AAMCM_ZENOH_TLS_ROOT_CA"] = str(self.tls_dir / "ca.pem")
            cfile = SHIPPED / f"{user}.json5" if user is not None and self.secure else None
            cfg = make_config(mode="client", connect=[self.endpoint], config_file=cfile)
        finally:
            for k, v in saved.items():
                os.environ.pop(k, None)
                if v is not None:
                    os.environ[k] = v
        s = open_session(lambda: cfg, timeout)
        try:
            yield s
        finally:
            s.close()

    def ctl(self, session, sim_id: str) -> ControlClient:
        return ControlClient(session, sim_id)

    def close(self) -> None:
        stop_all([p.p for p in self.procs])


def wait_for(pred, timeout: float = 15.0, what: str = "condition", interval: float = 0.05):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = pred()
        if got:
            return got
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")
