"""The closed set of rejection reasons, the size limits of the wire and :class:`ProtocolError`.

Everything here is needed by the schema (:mod:`protocol.messages`) as well as by the codec and the
semantic checks (:mod:`protocol.validation`, which re-exports it), so it depends on neither.
"""

from __future__ import annotations

from .errors import AamcmError

REASONS: tuple[str, ...] = (
    "garbage",
    "schema_version",
    "wrong_kind",
    "wrong_type",
    "missing_field",
    "non_finite",
    "out_of_range",
    "oversized",
    "unknown_aircraft",
    "stale_step",
    "future_step",
    "not_owner",
    "wrong_sim",
)
"""The closed set of rejection reasons (see docs/protocol.md, "Validation")."""

REASON_HELP: dict[str, str] = {
    "garbage": "the payload is not one well-formed msgpack value",
    "schema_version": "the 'v' field is not SCHEMA_VERSION",
    "wrong_kind": "the message kind is unknown, not the one expected, or does not belong on this key",
    "wrong_type": "a value (or the top-level value) has the wrong msgpack type, dtype or shape",
    "missing_field": "a required field is absent",
    "non_finite": "a number is NaN or infinite",
    "out_of_range": "a number or name is outside its allowed range or set",
    "oversized": "the payload, a string, an array or a list exceeds its size limit",
    "unknown_aircraft": "the aircraft is not flying in this sim",
    "stale_step": "the message answers an older step than the current one",
    "future_step": "the message answers a step that has not happened yet",
    "not_owner": "the sending host has not claimed this aircraft",
    "wrong_sim": "the message names another sim id",
}

MAX_PAYLOAD = 1 << 20
"""Largest accepted payload [bytes]; larger ones are rejected as ``oversized`` before unpacking."""
MAX_STR = 1 << 16
"""Longest accepted string [characters] (ids are limited to 64 by their pattern)."""
MAX_ITEMS = 1 << 16
"""Longest accepted msgpack array or map [items]."""
MAX_AIRCRAFT = 4096
"""Most rows in a Frame / actions in an ActionBatch."""
MAX_WAYPOINTS = 4096
"""Most waypoints in one route or reroute."""
MAX_DEPTH = 8
"""Deepest nesting of free-form ``data`` / ``args`` maps."""


class ProtocolError(AamcmError, ValueError):
    """A rejected message. ``reason`` is one of REASONS; ``detail`` says what exactly; ``field`` names the
    offending field when there is one."""

    def __init__(self, reason: str, detail: str = "", *, field: str | None = None) -> None:
        if reason not in REASONS:
            raise ValueError(f"unknown protocol error reason {reason!r}")
        self.reason = reason
        self.detail = detail
        self.field = field
        super().__init__(f"{reason}: {detail}" if detail else reason)

    def __reduce__(self):  # picklable across processes
        return (_rebuild, (self.reason, self.detail, self.field))


def _rebuild(reason: str, detail: str, field: str | None) -> ProtocolError:
    return ProtocolError(reason, detail, field=field)
