"""Key expressions of the aamcm wire: builders for every key of one sim, and a parser.

The key space: docs/protocol.md#1-key-expressions.

Layout, with ``<p>`` the prefix (default ``aamcm``; one or more chunks) and ``<sim>`` the sim id::

    <p>/<sim>/ac/<acid>/state        OwnshipState, one aircraft, every step        (server -> agents)
    <p>/<sim>/ac/<acid>/action       Action, one aircraft                          (agent -> server)
    <p>/<sim>/frame                  Frame: every state of one step                (server -> agents)
    <p>/<sim>/actions/<host>         ActionBatch: one host's actions of one step   (agent -> server)
    <p>/<sim>/events                 Event                                         (server ->)
    <p>/<sim>/clock                  Clock                                         (server ->)
    <p>/<sim>/applied                ActionBatch(host="server"): actions applied   (server ->)
    <p>/<sim>/outcome                Outcome: rewards and ends of one step         (server ->)
    <p>/<sim>/errors                 ErrorReport                                   (anyone who rejects)
    <p>/<sim>/ctl/<verb>             queryable, ControlRequest -> ControlReply     (server)
    <p>/<sim>/host/<host>/ctl/swap   queryable, ControlRequest -> ControlReply     (agent host)
    <p>/<sim>/hosts/<host>           liveliness token of an agent host
    <p>/<sim>/server                 liveliness token of the sim server

Ids (sim, aircraft, host) match ``[A-Za-z0-9_.-]+`` (at most 64 characters): never ``/``, ``*``, ``$``,
``?``, ``#`` or an empty chunk, so a key is never accidentally a wildcard.
"""

from __future__ import annotations

import re
from typing import NamedTuple

PREFIX = "aamcm"
"""Default key prefix."""

ID_MAX_LEN = 64
ID_PATTERN = r"[A-Za-z0-9_.\-]{1,64}"
_ID_RE = re.compile(ID_PATTERN)
_PREFIX_RE = re.compile(rf"{ID_PATTERN}(?:/{ID_PATTERN})*")

VERBS: tuple[str, ...] = ("reset", "step", "pause", "resume", "info", "stack", "claim", "release")
"""Verbs of the server's control queryables ``<p>/<sim>/ctl/<verb>``."""

HOST_VERBS: tuple[str, ...] = ("swap",)
"""Verbs of an agent host's control queryables ``<p>/<sim>/host/<host>/ctl/<verb>``."""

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
    "host": (),
    "server": (),
}
"""Key kind -> the message kinds (``kind`` envelope field) that may travel on it (liveliness: none)."""


class ParsedKey(NamedTuple):
    """Result of :func:`parse`. ``ident`` is the aircraft id (state, action), the host id (actions,
    swap, host), the verb (ctl), or None."""

    sim: str
    kind: str
    ident: str | None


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


def _base(sim: str, prefix: str) -> str:
    if prefix != PREFIX:
        check_prefix(prefix)
    return f"{prefix}/{check_id(sim, 'sim id')}"


def state(sim: str, acid: str, *, prefix: str = PREFIX) -> str:
    """``<p>/<sim>/ac/<acid>/state``: one aircraft's OwnshipState."""
    return f"{_base(sim, prefix)}/ac/{check_id(acid, 'aircraft id')}/state"


def action(sim: str, acid: str, *, prefix: str = PREFIX) -> str:
    """``<p>/<sim>/ac/<acid>/action``: one aircraft's Action."""
    return f"{_base(sim, prefix)}/ac/{check_id(acid, 'aircraft id')}/action"


def frame(sim: str, *, prefix: str = PREFIX) -> str:
    """``<p>/<sim>/frame``: the batched states (Frame) of one step."""
    return f"{_base(sim, prefix)}/frame"


def actions(sim: str, host: str, *, prefix: str = PREFIX) -> str:
    """``<p>/<sim>/actions/<host>``: one agent host's ActionBatch."""
    return f"{_base(sim, prefix)}/actions/{check_id(host, 'host id')}"


def events(sim: str, *, prefix: str = PREFIX) -> str:
    """``<p>/<sim>/events``: Event messages."""
    return f"{_base(sim, prefix)}/events"


def clock(sim: str, *, prefix: str = PREFIX) -> str:
    """``<p>/<sim>/clock``: Clock messages."""
    return f"{_base(sim, prefix)}/clock"


def applied(sim: str, *, prefix: str = PREFIX) -> str:
    """``<p>/<sim>/applied``: the ActionBatch (host ``server``) the server applied at each step."""
    return f"{_base(sim, prefix)}/applied"


def outcome(sim: str, *, prefix: str = PREFIX) -> str:
    """``<p>/<sim>/outcome``: the Outcome of each step (rewards, reward terms, terminal states)."""
    return f"{_base(sim, prefix)}/outcome"


def errors(sim: str, *, prefix: str = PREFIX) -> str:
    """``<p>/<sim>/errors``: ErrorReport messages."""
    return f"{_base(sim, prefix)}/errors"


def ctl(sim: str, verb: str, *, prefix: str = PREFIX) -> str:
    """``<p>/<sim>/ctl/<verb>``: the server's control queryable for ``verb`` (one of VERBS)."""
    if verb not in VERBS:
        raise ValueError(f"unknown control verb {verb!r}; expected one of {', '.join(VERBS)}")
    return f"{_base(sim, prefix)}/ctl/{verb}"


def swap(sim: str, host: str, *, prefix: str = PREFIX) -> str:
    """``<p>/<sim>/host/<host>/ctl/swap``: tell agent host ``host`` to switch its agent kind."""
    return f"{_base(sim, prefix)}/host/{check_id(host, 'host id')}/ctl/swap"


def host_token(sim: str, host: str, *, prefix: str = PREFIX) -> str:
    """``<p>/<sim>/hosts/<host>``: liveliness token an agent host declares while it runs."""
    return f"{_base(sim, prefix)}/hosts/{check_id(host, 'host id')}"


def server_token(sim: str, *, prefix: str = PREFIX) -> str:
    """``<p>/<sim>/server``: liveliness token the sim server declares while it runs."""
    return f"{_base(sim, prefix)}/server"


# ---- wildcards (for subscribers, queryables and liveliness queries; never for publishing) ----


def all_states(sim: str, *, prefix: str = PREFIX) -> str:
    """``<p>/<sim>/ac/*/state``: every aircraft's state."""
    return f"{_base(sim, prefix)}/ac/*/state"


def all_actions(sim: str, *, prefix: str = PREFIX) -> str:
    """``<p>/<sim>/ac/*/action``: every per-aircraft action."""
    return f"{_base(sim, prefix)}/ac/*/action"


def all_action_batches(sim: str, *, prefix: str = PREFIX) -> str:
    """``<p>/<sim>/actions/*``: every host's action batches."""
    return f"{_base(sim, prefix)}/actions/*"


def all_ctl(sim: str, *, prefix: str = PREFIX) -> str:
    """``<p>/<sim>/ctl/*``: every server control verb (one queryable can serve them all)."""
    return f"{_base(sim, prefix)}/ctl/*"


def all_hosts(sim: str, *, prefix: str = PREFIX) -> str:
    """``<p>/<sim>/hosts/*``: every agent host's liveliness token."""
    return f"{_base(sim, prefix)}/hosts/*"


def everything(sim: str, *, prefix: str = PREFIX) -> str:
    """``<p>/<sim>/**``: the sim's whole key space (what a recorder subscribes to)."""
    return f"{_base(sim, prefix)}/**"


class Keys:
    """Every key of one sim, bound to its id and prefix: ``Keys("s1").state("AC001")``."""

    __slots__ = ("sim", "prefix")

    def __init__(self, sim: str, *, prefix: str = PREFIX) -> None:
        _base(sim, prefix)
        self.sim = sim
        self.prefix = prefix

    def state(self, acid: str) -> str:
        return state(self.sim, acid, prefix=self.prefix)

    def action(self, acid: str) -> str:
        return action(self.sim, acid, prefix=self.prefix)

    def frame(self) -> str:
        return frame(self.sim, prefix=self.prefix)

    def actions(self, host: str) -> str:
        return actions(self.sim, host, prefix=self.prefix)

    def events(self) -> str:
        return events(self.sim, prefix=self.prefix)

    def clock(self) -> str:
        return clock(self.sim, prefix=self.prefix)

    def applied(self) -> str:
        return applied(self.sim, prefix=self.prefix)

    def outcome(self) -> str:
        return outcome(self.sim, prefix=self.prefix)

    def errors(self) -> str:
        return errors(self.sim, prefix=self.prefix)

    def ctl(self, verb: str) -> str:
        return ctl(self.sim, verb, prefix=self.prefix)

    def swap(self, host: str) -> str:
        return swap(self.sim, host, prefix=self.prefix)

    def host_token(self, host: str) -> str:
        return host_token(self.sim, host, prefix=self.prefix)

    def server_token(self) -> str:
        return server_token(self.sim, prefix=self.prefix)

    def all_states(self) -> str:
        return all_states(self.sim, prefix=self.prefix)

    def all_actions(self) -> str:
        return all_actions(self.sim, prefix=self.prefix)

    def all_action_batches(self) -> str:
        return all_action_batches(self.sim, prefix=self.prefix)

    def all_ctl(self) -> str:
        return all_ctl(self.sim, prefix=self.prefix)

    def all_hosts(self) -> str:
        return all_hosts(self.sim, prefix=self.prefix)

    def everything(self) -> str:
        return everything(self.sim, prefix=self.prefix)

    def parse(self, key: str) -> ParsedKey:
        """:func:`parse` with this prefix; also raises if the key belongs to another sim."""
        p = parse(key, prefix=self.prefix)
        if p.sim != self.sim:
            raise ValueError(f"key {key!r} belongs to sim {p.sim!r}, not {self.sim!r}")
        return p

    def __repr__(self) -> str:
        return f"Keys({self.sim!r}, prefix={self.prefix!r})"


def parse(key: str, *, prefix: str = PREFIX) -> ParsedKey:
    """Split a concrete key of the aamcm space into ``(sim, kind, ident)``.

    ``kind`` is one of KINDS; ``ident`` is the aircraft id for ``state``/``action``, the host id for
    ``actions``/``swap``/``host``, the verb for ``ctl``, else None. Raises ValueError for anything
    outside the space: another prefix, an unknown layout or verb, an invalid id, or a wildcard.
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
    if n == 1:
        if rest[0] in ("frame", "events", "clock", "applied", "outcome", "errors", "server"):
            return ParsedKey(sim, rest[0], None)
    elif n == 2:
        if rest[0] == "actions":
            return ParsedKey(sim, "actions", rest[1])
        if rest[0] == "hosts":
            return ParsedKey(sim, "host", rest[1])
        if rest[0] == "ctl":
            if rest[1] not in VERBS:
                raise ValueError(f"key {key!r}: unknown control verb {rest[1]!r}")
            return ParsedKey(sim, "ctl", rest[1])
    elif n == 3:
        if rest[0] == "ac" and rest[2] in ("state", "action"):
            return ParsedKey(sim, rest[2], rest[1])
    elif n == 4:
        if rest[0] == "host" and rest[2] == "ctl":
            if rest[3] not in HOST_VERBS:
                raise ValueError(f"key {key!r}: unknown host control verb {rest[3]!r}")
            return ParsedKey(sim, rest[3], rest[1])
    raise ValueError(f"key {key!r} is not an aamcm key")
