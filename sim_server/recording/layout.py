"""The layout of an aamcm recording (MCAP): channels, schemas, metadata names, key <-> channel mapping.

One MCAP file holds everything a sim published on ``<p>/<sim>/**`` (docs/recording.md#file-layout):

- one **channel per message kind** — ``frame``, ``state``, ``action``, ``actions``, ``applied``,
  ``outcome``, ``events``, ``clock``, ``errors``, ``ctl`` (one per verb), liveliness ``server`` / ``host`` — with
  ``message_encoding = "msgpack"`` (the wire payload, byte for byte) and a ``jsonschema`` schema that
  describes the decoded map. Kinds whose key carries an id (``ac/<acid>/state``,
  ``host/<host>/ac/<acid>/action``, ``host/<host>/actions``) share one channel whose topic is the wildcard
  key (``aamcm/s1/ac/*/state``, ``aamcm/s1/host/*/ac/*/action``); the ids are the payload's own ``host`` /
  ``acid`` fields, so the exact key is rebuilt on reading. A sample
  whose payload does not name the id of its key (or does not decode) goes to a ``raw`` channel whose
  topic is the exact key, so nothing is lost or misattributed.
- **log time** = sim time [ns] of the message (its ``t``; restarts at 0 with every reset, so read in
  file order, which is arrival order), **publish time** = wall-clock time [ns since the Unix epoch]
  when the sample was received (or published, when the server records itself).
- **metadata records**: ``aamcm.recording`` (format, schema version, writer, start time),
  ``aamcm.run`` (the run's config and seed when given up front), and one ``aamcm.reset`` per reset
  event seen (config, seed, day, task, scenario, plugins, software version) — every value a string,
  JSON where it is structured. A recorder that joined after the reset event writes one ``aamcm.reset``
  from the server's ``info`` reply instead, marked ``source: "info"`` with the ``step`` the sim was at.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from typing import Any

from protocol import keys as _keys

FORMAT = "aamcm.recording/1"
"""Value of ``format`` in the ``aamcm.recording`` metadata record."""

READS_SCHEMA_VERSIONS: tuple[int, ...] = (2,)
"""Wire schema versions whose recordings this build reads (``schema_version`` of ``aamcm.recording``). Version 1
recordings used other keys for the hosts' messages; they are refused with a one-line reason."""

MESSAGE_ENCODING = "msgpack"
"""MCAP message encoding of every wire channel (the registry's well-known ``msgpack``)."""

RAW_ENCODING = "application/octet-stream"
"""Message encoding of ``raw`` channels (payloads that may not even be msgpack)."""

SCHEMA_ENCODING = "jsonschema"

META_RECORDING = "aamcm.recording"
META_RUN = "aamcm.run"
META_RESET = "aamcm.reset"
META_SEGMENT = "aamcm.segment"
"""Written by ``aamcm record`` when the server is lost (``event: server_lost``) and when one comes back
(``server_back``): ``index`` (segment number, 1 for the first), ``message`` (index of the next message)."""

RESET_FIELDS = ("config", "seed", "day", "task", "scenario", "plugins", "version", "numerics")
"""Fields of a reset event's ``data`` (and of the ``aamcm.run`` / ``aamcm.reset`` metadata)."""

RESET_INFO_FIELDS = (*RESET_FIELDS, "energy")
"""What a recorder copies from an ``info`` reply into ``aamcm.reset`` when it missed the reset event."""

INFO_SOURCE = "info"
"""``source`` of an ``aamcm.reset`` record made from an ``info`` reply (a recorder that joined late)."""

IDENT_FIELD = {"state": "acid", "action": "host,acid", "actions": "host"}
"""Kinds whose key ids are carried in the payload: one wildcard channel each; the payload fields that fill the
topic's ``*`` in order (comma-separated)."""

KIND_SCHEMA = {
    "state": "OwnshipState",
    "action": "Action",
    "frame": "Frame",
    "actions": "ActionBatch",
    "applied": "ActionBatch",
    "outcome": "Outcome",
    "events": "Event",
    "clock": "Clock",
    "errors": "ErrorReport",
    "ctl": "Control",
    "swap": "Control",
    "claim": "Control",
    "release": "Control",
    "host_events": "Event",
    "host_errors": "ErrorReport",
    "host": "Presence",
    "server": "Presence",
}
"""Channel kind -> schema name (``aamcm.<name>``)."""

PRESENCE_KIND = "presence"
"""``kind`` of the payloads the recorder writes for liveliness changes (not a wire message)."""


@dataclass(frozen=True)
class ChannelSpec:
    """Where a key goes: channel ``kind``, its ``topic`` (exact key, or the wildcard for id-keyed kinds),
    the payload fields holding the ids (comma-separated; ``""`` for none) and their values in the key."""

    kind: str
    topic: str
    ident_field: str = ""
    ident: tuple[str, ...] | None = None


def channel_for_key(key: str, prefix: str = _keys.PREFIX) -> ChannelSpec:
    """The channel a sample on ``key`` is recorded on (``raw`` + exact key for keys outside the layout)."""
    try:
        p = _keys.parse(key, prefix=prefix)
    except ValueError:
        return ChannelSpec("raw", key)
    if p.kind in IDENT_FIELD:
        base = f"{prefix}/{p.sim}"
        if p.kind == "actions":  # <p>/<sim>/host/<host>/actions
            return ChannelSpec(p.kind, f"{base}/host/*/actions", IDENT_FIELD[p.kind], (p.host,))
        if p.kind == "action":  # <p>/<sim>/host/<host>/ac/<acid>/action
            return ChannelSpec(p.kind, f"{base}/host/*/ac/*/action", IDENT_FIELD[p.kind], (p.host, p.ident))
        return ChannelSpec(p.kind, f"{base}/ac/*/state", IDENT_FIELD[p.kind], (p.ident,))  # <p>/<sim>/ac/<acid>/state
    return ChannelSpec(p.kind, key)


def key_from_topic(topic: str, *ident: str) -> str:
    """The exact key of a message on a wildcard channel ``topic`` whose payload names ``ident`` (in order)."""
    for i in ident:
        topic = topic.replace("*", i, 1)
    return topic


def idents_of(body: Any, ident_field: str) -> tuple[str, ...] | None:
    """The payload's values of ``ident_field`` (comma-separated names), or None when one is missing."""
    if not isinstance(body, dict):
        return None
    out = []
    for name in ident_field.split(","):
        v = body.get(name)
        if not isinstance(v, str):
            return None
        out.append(v)
    return tuple(out)


# ---------------------------------------------------------------------------------------------- schemas

_ARRAY = {
    "type": "object",
    "description": "numeric array: little-endian C-order elements in 'data' (msgpack bin)",
    "properties": {
        "dtype": {"enum": ["<f4", "<f8", "<i4"]},
        "shape": {"type": "array", "items": {"type": "integer", "minimum": 0}},
        "data": {"description": "msgpack bin of prod(shape) * itemsize bytes"},
    },
    "required": ["dtype", "shape", "data"],
}
_LATLON = {"type": "array", "items": {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}}
_REROUTE = {
    "type": ["object", "null"],
    "properties": {"vertiport": {"type": "string"}, "waypoints": _LATLON},
    "required": ["vertiport"],
}
_BATCH_ITEM = {
    "type": "object",
    "properties": {"acid": {"type": "string"}, "action": {"type": ["integer", "null"], "minimum": 0, "maximum": 6},
                   "reroute": _REROUTE},
    "required": ["acid"],
}
def _json_type(tp: Any) -> dict[str, Any]:
    """The JSON Schema fragment of a field of declared type ``tp`` (the schema of :mod:`protocol.messages`)."""
    import types
    import typing

    import msgspec

    from protocol.messages import ARRAY_DTYPES

    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        return _json_type(typing.get_args(tp)[0])
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        inner = _json_type(args[0])
        if len(args) == len(typing.get_args(tp)) or inner in (_LATLON, _REROUTE, {"type": "object"}):
            return inner
        if "properties" in inner:
            return {"anyOf": [inner, {"type": "null"}]}
        return {**inner, "type": [inner["type"], "null"]}
    if tp in ARRAY_DTYPES:
        return _ARRAY
    if tp is str or origin is typing.Literal:
        return {"type": "string"}
    if tp is int:
        return {"type": "integer"}
    if tp is float:
        return {"type": "number"}
    if tp is bool:
        return {"type": "boolean"}
    if origin is dict:
        return {"type": "object"}
    if origin is list:
        item = _json_type(typing.get_args(tp)[0])
        if item.get("items") and item.get("minItems") == 2:  # a [lat, lon] pair
            return _LATLON
        return {"type": "array", "items": item}
    if origin is tuple:
        return {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2}
    if isinstance(tp, type) and issubclass(tp, msgspec.Struct):
        return _REROUTE if tp.__name__ == "Reroute" else _BATCH_ITEM
    return {}


def _message_schema(cls_name: str) -> dict[str, Any]:
    import msgspec

    from protocol.doc_tables import message_fields, wire_name, wire_optional
    from protocol.messages import MESSAGE_TYPES

    kind = next(k for k, c in MESSAGE_TYPES.items() if c.__name__ == cls_name)
    props: dict[str, Any] = {
        "v": {"type": "integer", "description": "schema version of the wire"},
        "sim": {"type": "string", "description": "sim id"},
        "kind": {"const": kind},
    }
    required = ["v", "sim", "kind"]
    cls = MESSAGE_TYPES[kind]
    types_of = {f.name: f.type for f in msgspec.structs.fields(cls)}
    for name, _ann, doc in message_fields()[cls_name]:
        wire = wire_name(cls, name)
        prop = dict(_json_type(types_of[name]))
        if doc:
            prop["description"] = doc
        props[wire] = prop
        if not wire_optional(cls, name):
            required.append(wire)
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": f"aamcm.{cls_name}",
        "description": f"aamcm wire message of kind {kind!r} (msgpack map; see docs/protocol.md)",
        "type": "object",
        "properties": props,
        "required": required,
    }


@cache
def schema_json(name: str) -> bytes:
    """The JSON Schema (bytes) of schema ``name`` (a value of :data:`KIND_SCHEMA`)."""
    if name == "Control":
        doc: dict[str, Any] = {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": "aamcm.Control",
            "description": "a control request or its reply (see docs/protocol.md, Control queryables)",
            "oneOf": [_message_schema("ControlRequest"), _message_schema("ControlReply")],
        }
    elif name == "Presence":
        doc = {
            "$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": "aamcm.Presence",
            "description": "written by the recorder when a liveliness token appears or disappears",
            "type": "object",
            "properties": {
                "v": {"type": "integer"},
                "sim": {"type": "string"},
                "kind": {"const": PRESENCE_KIND},
                "key": {"type": "string", "description": "the liveliness key"},
                "alive": {"type": "boolean", "description": "true: token declared; false: undeclared"},
                "t": {"type": "number", "description": "last sim time [s] seen by the recorder"},
            },
            "required": ["v", "sim", "kind", "key", "alive"],
        }
    else:
        doc = _message_schema(name)
    return json.dumps(doc, indent=1, sort_keys=False).encode()


def meta_strings(d: dict[str, Any]) -> dict[str, str]:
    """A metadata map (MCAP metadata values are strings): every value JSON-encoded."""
    return {str(k): json.dumps(v, sort_keys=True) for k, v in d.items()}


def meta_values(d: dict[str, str]) -> dict[str, Any]:
    """Inverse of :func:`meta_strings` (a value that is not JSON stays the string it is)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        try:
            out[k] = json.loads(v)
        except (ValueError, TypeError):
            out[k] = v
    return out
