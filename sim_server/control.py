"""Client side of the control queryables: wait for a sim server, send a verb, decode the reply.

Used by ``aamcm ctl``, the agent host, ``aamcm agent swap``, the launcher, tests and benchmarks. Only the
protocol package decides what travels; this module adds the zenoh ``get`` and the liveliness wait.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import zenoh

from protocol import ControlReply, ControlRequest, Keys, ProtocolError, decode, encode
from protocol.keys import SERVER_HOST_VERBS
from protocol.zenoh_config import ConnectFailure, config_endpoints, explain_open_failure, reachable


class ControlError(RuntimeError):
    """No reply (server absent, timeout) or a reply that could not be decoded."""


REFUSED_TRIES = 3
REFUSED_AFTER_S = 2.0
"""zenoh open attempts (and seconds) against an endpoint that accepts TCP connections before the session counts
as refused (a router that is still starting, or a slow TLS handshake on a loaded machine, gets that long)."""


def open_session(make: Callable[[], zenoh.Config], timeout: float = 30.0) -> zenoh.Session:
    """``zenoh.open(make())``, retried for up to ``timeout`` s while nothing listens at the endpoint (a client
    started before its server or router). Raises :class:`~protocol.zenoh_config.ConnectFailure` (one line,
    naming the endpoint) when it is still unreachable after ``timeout`` s, at once when a router answers but
    refuses the session (credentials), and for any other zenoh error."""
    t0 = time.monotonic()
    deadline = t0 + timeout
    refused = 0
    while True:
        cfg = make()
        try:
            return zenoh.open(cfg)
        except zenoh.ZError as e:
            if "Unable to connect" not in str(e):
                raise ConnectFailure(f"zenoh: {str(e).split(' at /', 1)[0].strip()}") from None
            if any(reachable(ep, 0.5)[0] for ep in config_endpoints(cfg)):
                refused += 1  # something listens there, and zenoh still failed: credentials, TLS
                if refused >= REFUSED_TRIES and time.monotonic() - t0 >= REFUSED_AFTER_S:
                    raise ConnectFailure(explain_open_failure(cfg, e)) from None
            if time.monotonic() >= deadline:
                raise ConnectFailure(explain_open_failure(cfg, e, waited=time.monotonic() - t0)) from None
            time.sleep(0.3 if refused else 0.1)


class ControlClient:
    """Control requests to one sim (and its agent hosts) over an open session."""

    def __init__(self, session: zenoh.Session, sim: str, *, prefix: str = "aamcm") -> None:
        self.session = session
        self.sim = sim
        self.keys = Keys(sim, prefix=prefix)

    def server_alive(self, timeout: float = 1.0) -> bool:
        """True when the server's liveliness token answers a liveliness query within ``timeout``."""
        replies = self.session.liveliness().get(self.keys.server_token(), timeout=timeout)
        alive = False
        for r in replies:
            if r.ok is not None:
                alive = True
        return alive

    def wait_server(self, timeout: float = 10.0) -> None:
        """Block until the server token is present; ControlError after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if self.server_alive(timeout=max(0.2, min(1.0, left))):
                return
            if time.monotonic() >= deadline:
                raise ControlError(f"no sim server {self.sim!r} answered within {timeout:g} s")
            time.sleep(0.05)

    def hosts_alive(self, timeout: float = 1.0) -> list[str]:
        """Ids of the agent hosts whose liveliness tokens are present."""
        out = []
        for r in self.session.liveliness().get(self.keys.all_hosts(), timeout=timeout):
            if r.ok is not None:
                out.append(str(r.ok.key_expr).rsplit("/", 1)[-1])
        return sorted(out)

    def _get(self, key: str, req: ControlRequest, timeout: float) -> ControlReply:
        replies = self.session.get(key, payload=encode(req, self.sim), timeout=timeout)
        for r in replies:
            if r.ok is None:
                raise ControlError(f"{req.verb}: error reply from {key}: {r.err.payload.to_string()}")
            try:
                return decode(r.ok.payload.to_bytes(), ControlReply, sim=self.sim)
            except ProtocolError as e:
                raise ControlError(f"{req.verb}: undecodable reply: {e}") from None
        raise ControlError(f"{req.verb}: no reply from {key} within {timeout:g} s")

    def request(self, verb: str, args: dict[str, Any] | None = None, *, timeout: float = 10.0) -> ControlReply:
        """Send ``verb`` with ``args`` to the server; return its reply (``ok`` may be false). ``claim`` and
        ``release`` go to the key of the host they name (``args["host"]``): ``host/<host>/ctl/<verb>``."""
        args = dict(args or {})
        if verb in SERVER_HOST_VERBS:
            key = self.keys.host_ctl(str(args.get("host")), verb)
        else:
            key = self.keys.ctl(verb)
        return self._get(key, ControlRequest(verb=verb, args=args), timeout)

    def call(self, verb: str, args: dict[str, Any] | None = None, *, timeout: float = 10.0) -> ControlReply:
        """Like :meth:`request`, raising ControlError when the reply is not ``ok``."""
        rep = self.request(verb, args, timeout=timeout)
        if not rep.ok:
            raise ControlError(f"{verb}: {rep.error}")
        return rep

    def swap(self, host: str, kind: str, *, timeout: float = 30.0) -> ControlReply:
        """Ask agent host ``host`` to switch its agent to ``kind`` (``NAME[:CHECKPOINT]``)."""
        return self._get(self.keys.swap(host), ControlRequest(verb="swap", args={"kind": kind}), timeout)
