"""aamcm wire protocol: the one source of truth for what travels over zenoh (docs/protocol.md).

- :mod:`protocol.keys`: key expressions (``aamcm/<sim>/ac/<acid>/state`` ...), builders and ``parse``.
- :mod:`protocol.messages`: the message dataclasses, ``SCHEMA_VERSION``, ``ACTION_NAMES``.
- :mod:`protocol.codec`: ``encode(msg, sim) -> bytes`` and strict ``decode(payload, expect)``.
- :mod:`protocol.validation`: ``ProtocolError`` and its ``REASONS``, the server's semantic checks
  (``check_action``, ``check_batch``, ``check_request``) and ``ErrorCounter``.
- :mod:`protocol.zenoh_config`: ``make_config`` (multicast scouting off, explicit endpoints),
  ``add_zenoh_args``, ``BLOCK``. The only module that imports zenoh; not imported by this package
  (``make_config``, ``add_zenoh_args``, ``config_from_args``, ``BLOCK`` and ``PUBLISHER_QOS`` are
  loaded on first use).
- :mod:`protocol.conformance`: ``python -m protocol.conformance`` checks an implementation.

The wire is documented for implementers in other languages in ``docs/protocol.md``.
"""

from __future__ import annotations

from typing import Any

from . import keys
from .codec import DTYPES, decode, decode_request, decode_with_sim, encode
from .keys import PREFIX, VERBS, Keys, ParsedKey, is_id, parse
from .messages import (
    ACTION_INDEX,
    ACTION_NAMES,
    ACTION_TURN_DEG,
    EVENT_KINDS,
    FEATURE_NAMES,
    FLIGHT_MODES,
    HOLD_HEADING,
    MESSAGE_TYPES,
    N_ACTIONS,
    N_REWARD_TERMS,
    NO_ACTION,
    OBS_DIM,
    REWARD_TERMS,
    SCHEMA_VERSION,
    SIM_MODES,
    TERMINAL_STATES,
    TURN_LEFT_1,
    TURN_LEFT_5,
    TURN_RIGHT_1,
    TURN_RIGHT_5,
    USE_ROUTE,
    Action,
    ActionBatch,
    Clock,
    ControlReply,
    ControlRequest,
    ErrorReport,
    Event,
    Frame,
    LatLon,
    Outcome,
    OwnshipState,
    Reroute,
    same,
)
from .validation import (
    MAX_PAYLOAD,
    REASON_HELP,
    REASONS,
    ErrorCounter,
    ProtocolError,
    check_action,
    check_batch,
    check_latlon,
    check_request,
)

_ZENOH_NAMES = ("make_config", "add_zenoh_args", "config_from_args", "BLOCK", "PUBLISHER_QOS")


def __getattr__(name: str) -> Any:
    if name in _ZENOH_NAMES:
        from . import zenoh_config

        return getattr(zenoh_config, name)
    raise AttributeError(f"module 'protocol' has no attribute {name!r}")


__all__ = [
    "ACTION_INDEX",
    "ACTION_NAMES",
    "ACTION_TURN_DEG",
    "BLOCK",
    "DTYPES",
    "EVENT_KINDS",
    "FEATURE_NAMES",
    "FLIGHT_MODES",
    "HOLD_HEADING",
    "MAX_PAYLOAD",
    "MESSAGE_TYPES",
    "N_ACTIONS",
    "N_REWARD_TERMS",
    "NO_ACTION",
    "OBS_DIM",
    "PREFIX",
    "PUBLISHER_QOS",
    "REASONS",
    "REASON_HELP",
    "REWARD_TERMS",
    "SCHEMA_VERSION",
    "SIM_MODES",
    "TERMINAL_STATES",
    "TURN_LEFT_1",
    "TURN_LEFT_5",
    "TURN_RIGHT_1",
    "TURN_RIGHT_5",
    "USE_ROUTE",
    "VERBS",
    "Action",
    "ActionBatch",
    "Clock",
    "ControlReply",
    "ControlRequest",
    "ErrorCounter",
    "ErrorReport",
    "Event",
    "Frame",
    "Keys",
    "LatLon",
    "Outcome",
    "OwnshipState",
    "ParsedKey",
    "ProtocolError",
    "Reroute",
    "add_zenoh_args",
    "check_action",
    "check_batch",
    "check_latlon",
    "check_request",
    "config_from_args",
    "decode",
    "decode_request",
    "decode_with_sim",
    "encode",
    "is_id",
    "keys",
    "make_config",
    "parse",
    "same",
]
