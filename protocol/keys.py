"""Key expressions of the aamcm wire: :class:`Keys` builds every key of one sim, :func:`parse` splits one.

The key space: docs/protocol.md#1-key-expressions.

Layout, with ``<p>`` the prefix (default ``aamcm``; one or more chunks) and ``<sim>`` the sim id::

    <p>/<sim>/ac/<acid>/state               OwnshipState, one aircraft, every step        (server -> agents)
    <p>/<sim>/frame                         Frame: every state of one step                (server -> agents)
    <p>/<sim>/events                        Event                                         (server ->)
    <p>/<sim>/clock                         Clock                                         (server ->)
    <p>/<sim>/applied                       ActionBatch(host="server"): actions applied   (server ->)
    <p>/<sim>/outcome                       Outcome: rewards and ends of one step         (server ->)
    <p>/<sim>/errors                        ErrorReport                                   (server ->)
    <p>/<sim>/ctl/<verb>                    queryable, ControlRequest -> ControlReply     (server)
    <p>/<sim>/server                        liveliness token of the sim server
    <p>/<sim>/host/<host>/actions           ActionBatch: one host's actions of one step   (agent host -> server)
    <p>/<sim>/host/<host>/ac/<acid>/action  Action, one aircraft                          (agent host -> server)
    <p>/<sim>/host/<host>/events            Event (agent_switch)                          (agent host ->)
    <p>/<sim>/host/<host>/errors            ErrorReport                                   (agent host ->)
    <p>/<sim>/host/<host>/ctl/claim         queryable, ControlRequest -> ControlReply     (server)
    <p>/<sim>/host/<host>/ctl/release       queryable, ControlRequest -> ControlReply     (server)
    <p>/<sim>/host/<host>/ctl/swap          queryable, ControlRequest -> ControlReply     (agent host)
    <p>/<sim>/host/<host>/alive             liveliness token of an agent host

Everything an agent host sends, and every request made in its name, lies under ``<p>/<sim>/host/<host>/``:
the host is named by the key, so a zenoh access-control rule on ``<p>/<sim>/host/<host>/**`` binds a
host's actions, claims and presence to that host's credentials (docs/deploy.md). The server takes the
host from the key and rejects a payload that names another.

Ids (sim, aircraft, host) match ``[A-Za-z0-9_.-]+`` (at most 64 characters): never ``/``, ``*``, ``$``,
``?``, ``#`` or an empty chunk, so a key is never accidentally a wildcard.
"""

from __future__ import annotations

import re
from typing import NamedTuple

PREFIX = "aamcm"
"""Default key prefix."""

ID_PATTERN = r"[A-Za-z0-9_.\-]{1,64}"
_ID_RE = re.compile(ID_PATTERN)
_PREFIX_RE = re.compile(rf"{ID_PATTERN}(?:/{ID_PATTERN})*")

VERBS: tuple[str, ...] = ("reset", "step", "pause", "resume", "info", "stack")
"""Verbs of the server's control queryables ``<p>/<sim>/ctl/<verb>`` (the operator's verbs)."""

HOST_VERBS: tuple[str, ...] = ("swap", "claim", "release")
"""Verbs on a host's control keys ``<p>/<sim>/host/<host>/ctl/<verb>``: ``swap`` is answered by the agent host
itself, ``claim`` and ``release`` by the server (made in the name of that host)."""

SERVER_HOST_VERBS: tuple[str, ...] = ("claim", "release")
"""The host verbs the server answers."""

READ_ONLY_VERBS: tuple[str, ...] = ("info",)
"""Server verbs that change nothing (what viewers, recorders and agent hosts may ask)."""

KINDS: tuple[str, ...] = (
    "state",
    "action",
    "frame",
    "actions",
    "events",
    "clock",
    "applied",
    "outcome",
    "errors",
    "ctl",
    "swap",
    "claim",
    "release",
    "host_events",
    "host_errors",
    "host",
    "server",
)
"""Key kinds returned by :func:`parse`."""

KEY_MESSAGE_KINDS: dict[str, tuple[str, ...]] = {
    "state": ("state",),
    "action": ("action",),
    "frame": ("frame",),
    "actions": ("actions",),
    "events": ("event",),
    "clock": ("clock",),
    "applied": ("actions",),
    "outcome": ("outcome",),
    "errors": ("error",),
    "ctl": ("ctl_request", "ctl_reply"),
    "swap": ("ctl_request", "ctl_reply"),
    "claim": ("ctl_request", "ctl_reply"),
    "release": ("ctl_request", "ctl_reply"),
    "host_events": ("event",),
    "host_errors": ("error",),
    "host": (),
    "server": (),
}
"""Key kind -> the message kinds (``kind`` envelope field) that may travel on it (liveliness: none)."""

HOST_KINDS: frozenset[str] = frozenset({"action", "actions", "swap", "claim", "release", "host_events",
                                        "host_errors", "host"})
"""Kinds of the keys under ``<p>/<sim>/host/<host>/`` (``ParsedKey.host`` is set for them)."""


class ParsedKey(NamedTuple):
    """Result of :func:`parse`. ``ident`` is the aircraft id (state, action), the host id (actions, swap, claim,
    release, host_events, host_errors, host), the verb (ctl), or None. ``host`` is the host id of every key
    under ``<p>/<sim>/host/<host>/`` (None elsewhere): the identity the key speaks for."""

    sim: str
    kind: str
    ident: str | None
    host: str | None = None


def is_id(s: object) -> bool:
    """True if ``s`` is a valid sim, aircraft or host id."""
    return isinstance(s, str) and _ID_RE.fullmatch(s) is not None


def check_id(s: object, what: str = "id") -> str:
    """Return ``s`` if it is a valid id, else raise ValueError naming ``what``."""
    if not is_id(s):
        raise ValueError(f"invalid {what} {s!r}: must match {ID_PATTERN} (no '/', '*', '$', '?', '#')")
    return s  # type: ignore[return-value]


def check_prefix(prefix: str) -> str:
    """Return ``prefix`` if it is one or more valid id chunks joined by ``/``, else raise ValueError."""
    if not isinstance(prefix, str) or _PREFIX_RE.fullmatch(prefix) is None:
        raise ValueError(f"invalid key prefix {prefix!r}: chunks must match {ID_PATTERN}")
    return prefix


class Keys:
    """Every key of one sim, bound to its id and prefix: ``Keys("s1").state("AC001")``. The one place the
    key layout of the module doc is written; ids are checked as the keys are built (ValueError)."""

    __slots__ = ("sim", "prefix", "base")

    def __init__(self, sim: str, *, prefix: str = PREFIX) -> None:
        if prefix != PREFIX:
            check_prefix(prefix)
        self.sim = check_id(sim, "sim id")
        self.prefix = prefix
        self.base = f"{prefix}/{sim}"  # <p>/<sim>: the head of every key of this sim

    def _host(self, host: str) -> str:
        return f"{self.base}/host/{check_id(host, 'host id')}"

    def state(self, acid: str) -> str:
        """``<p>/<sim>/ac/<acid>/state``: one aircraft's OwnshipState."""
        return f"{self.base}/ac/{check_id(acid, 'aircraft id')}/state"

    def action(self, host: str, acid: str) -> str:
        """``<p>/<sim>/host/<host>/ac/<acid>/action``: one aircraft's Action from agent host ``host``."""
        return f"{self._host(host)}/ac/{check_id(acid, 'aircraft id')}/action"

    def frame(self) -> str:
        """``<p>/<sim>/frame``: the batched states (Frame) of one step."""
        return f"{self.base}/frame"

    def actions(self, host: str) -> str:
        """``<p>/<sim>/host/<host>/actions``: one agent host's ActionBatch."""
        return f"{self._host(host)}/actions"

    def events(self) -> str:
        """``<p>/<sim>/events``: the server's Event messages."""
        return f"{self.base}/events"

    def clock(self) -> str:
        """``<p>/<sim>/clock``: Clock messages."""
        return f"{self.base}/clock"

    def applied(self) -> str:
        """``<p>/<sim>/applied``: the ActionBatch (host ``server``) the server applied at each step."""
        return f"{self.base}/applied"

    def outcome(self) -> str:
        """``<p>/<sim>/outcome``: the Outcome of each step (rewards, reward terms, terminal states)."""
        return f"{self.base}/outcome"

    def errors(self) -> str:
        """``<p>/<sim>/errors``: the server's ErrorReport messages."""
        return f"{self.base}/errors"

    def host_events(self, host: str) -> str:
        """``<p>/<sim>/host/<host>/events``: Event messages of agent host ``host`` (``agent_switch``)."""
        return f"{self._host(host)}/events"

    def host_errors(self, host: str) -> str:
        """``<p>/<sim>/host/<host>/errors``: ErrorReport messages of agent host ``host``."""
        return f"{self._host(host)}/errors"

    def ctl(self, verb: str) -> str:
        """``<p>/<sim>/ctl/<verb>``: the server's control queryable for ``verb`` (one of VERBS)."""
        if verb not in VERBS:
            hint = f" (a host verb: use host_ctl(host, {verb!r}))" if verb in HOST_VERBS else ""
            raise ValueError(f"unknown control verb {verb!r}; expected one of {', '.join(VERBS)}{hint}")
        return f"{self.base}/ctl/{verb}"

    def host_ctl(self, host: str, verb: str) -> str:
        """``<p>/<sim>/host/<host>/ctl/<verb>``: a request in the name of host ``host`` (one of HOST_VERBS)."""
        return f"{self._host(host)}/ctl/{_host_verb(verb)}"

    def swap(self, host: str) -> str:
        """``<p>/<sim>/host/<host>/ctl/swap``: tell agent host ``host`` to switch its agent kind."""
        return self.host_ctl(host, "swap")

    def claim(self, host: str) -> str:
        """``<p>/<sim>/host/<host>/ctl/claim``: host ``host`` claims aircraft (answered by the server)."""
        return self.host_ctl(host, "claim")

    def release(self, host: str) -> str:
        """``<p>/<sim>/host/<host>/ctl/release``: host ``host`` releases aircraft (answered by the server)."""
        return self.host_ctl(host, "release")

    def host_token(self, host: str) -> str:
        """``<p>/<sim>/host/<host>/alive``: liveliness token an agent host declares while it runs."""
        return f"{self._host(host)}/alive"

    def server_token(self) -> str:
        """``<p>/<sim>/server``: liveliness token the sim server declares while it runs."""
        return f"{self.base}/server"

    # ---- wildcards (for subscribers, queryables and liveliness queries; never for publishing) ----

    def all_states(self) -> str:
        """``<p>/<sim>/ac/*/state``: every aircraft's state."""
        return f"{self.base}/ac/*/state"

    def all_actions(self) -> str:
        """``<p>/<sim>/host/*/ac/*/action``: every per-aircraft action of every host."""
        return f"{self.base}/host/*/ac/*/action"

    def all_action_batches(self) -> str:
        """``<p>/<sim>/host/*/actions``: every host's action batches."""
        return f"{self.base}/host/*/actions"

    def all_host_events(self) -> str:
        """``<p>/<sim>/host/*/events``: every host's events."""
        return f"{self.base}/host/*/events"

    def all_ctl(self) -> str:
        """``<p>/<sim>/ctl/*``: every server control verb (one queryable can serve them all)."""
        return f"{self.base}/ctl/*"

    def all_host_ctl(self, verb: str) -> str:
        """``<p>/<sim>/host/*/ctl/<verb>``: one host verb for every host (the server's claim / release queryables)."""
        return f"{self.base}/host/*/ctl/{_host_verb(verb)}"

    def all_hosts(self) -> str:
        """``<p>/<sim>/host/*/alive``: every agent host's liveliness token."""
        return f"{self.base}/host/*/alive"

    def everything(self) -> str:
        """``<p>/<sim>/**``: the sim's whole key space (what a recorder subscribes to)."""
        return f"{self.base}/**"

    def parse(self, key: str) -> ParsedKey:
        """:func:`parse` with this prefix; also raises if the key belongs to another sim."""
        p = parse(key, prefix=self.prefix)
        if p.sim != self.sim:
            raise ValueError(f"key {key!r} belongs to sim {p.sim!r}, not {self.sim!r}")
        return p

    def __repr__(self) -> str:
        return f"Keys({self.sim!r}, prefix={self.prefix!r})"


def _host_verb(verb: str) -> str:
    if verb not in HOST_VERBS:
        raise ValueError(f"unknown host control verb {verb!r}; expected one of {', '.join(HOST_VERBS)}")
    return verb


_TOP = frozenset({"frame", "events", "clock", "applied", "outcome", "errors", "server"})
_HOST_LEAF = {"actions": "actions", "events": "host_events", "errors": "host_errors", "alive": "host"}


def parse(key: str, *, prefix: str = PREFIX) -> ParsedKey:
    """Split a concrete key of the aamcm space into ``(sim, kind, ident, host)``.

    ``kind`` is one of KINDS; ``ident`` is the aircraft id for ``state``/``action``, the host id for the
    other host keys, the verb for ``ctl``, else None; ``host`` is the host id of keys under
    ``<p>/<sim>/host/<host>/``. Raises ValueError for anything outside the space: another prefix, an
    unknown layout or verb, an invalid id, or a wildcard.
    """
    if not isinstance(key, str):
        raise ValueError(f"key must be a str, not {type(key).__name__}")
    if prefix != PREFIX:
        check_prefix(prefix)
    head = prefix + "/"
    if not key.startswith(head):
        raise ValueError(f"key {key!r} is not under prefix {prefix!r}")
    parts = key[len(head) :].split("/")
    for c in parts:
        if not is_id(c):
            raise ValueError(f"key {key!r}: invalid chunk {c!r} (ids match {ID_PATTERN}; no wildcards)")
    sim, rest = parts[0], parts[1:]
    n = len(rest)
    if n == 1 and rest[0] in _TOP:
        return ParsedKey(sim, rest[0], None)
    if n == 2 and rest[0] == "ctl":
        if rest[1] not in VERBS:
            raise ValueError(f"key {key!r}: unknown control verb {rest[1]!r}")
        return ParsedKey(sim, "ctl", rest[1])
    if n == 3 and rest[0] == "ac" and rest[2] == "state":
        return ParsedKey(sim, "state", rest[1])
    if n >= 3 and rest[0] == "host":
        host, leaf = rest[1], rest[2:]
        if len(leaf) == 1 and leaf[0] in _HOST_LEAF:
            return ParsedKey(sim, _HOST_LEAF[leaf[0]], host, host)
        if len(leaf) == 2 and leaf[0] == "ctl":
            if leaf[1] not in HOST_VERBS:
                raise ValueError(f"key {key!r}: unknown host control verb {leaf[1]!r}")
            return ParsedKey(sim, leaf[1], host, host)
        if len(leaf) == 3 and leaf[0] == "ac" and leaf[2] == "action":
            return ParsedKey(sim, "action", leaf[1], host)
    raise ValueError(f"key {key!r} is not an aamcm key")
