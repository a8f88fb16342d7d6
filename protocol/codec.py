"""msgpack codec of the aamcm wire: ``encode(msg, sim) -> bytes`` and strict ``decode(payload) -> msg``.

Every payload is one msgpack map (strings are ``str``, bytes are ``bin``) with the envelope fields ``v``
(SCHEMA_VERSION), ``sim`` (sim id) and ``kind`` (message kind), then the fields of the message under their
names in :mod:`protocol.messages` (an Event's kind travels as ``event``). Numeric arrays travel as a map
``{"dtype": "<f4" | "<f8" | "<i4", "shape": [d0, ...], "data": bin}``: ``data`` holds the C-order
little-endian elements, ``len(data) == prod(shape) * itemsize``.

Both directions are driven by the schema, the msgspec Structs of :mod:`protocol.messages`:

- decoding is msgspec's: one pass over the payload builds the message object and checks every field's
  type and constraints on the way, arrays are checked by :func:`_array` (called by msgspec for the array
  fields) and each object's ``_validate`` runs as msgspec builds it. A rejection is a
  :class:`~protocol.validation.ProtocolError` with one of the reasons of ``docs/protocol.md``: the envelope
  decides first (``v``, then ``kind``, then ``sim``, as schema 1 always did), then the first defect msgspec
  met. Unknown fields are ignored (additions within a schema version are optional fields).
- encoding writes the fields in the order of schema 1 (``WIRE`` where a class declares it), converted by
  their declared types (numbers to Python numbers, arrays to the array map of their dtype), and
  ``check=True`` decodes what it produced, so whatever ``encode`` emits, ``decode`` accepts.
"""

from __future__ import annotations

import functools
import re
import typing
from typing import Any

import msgpack
import msgspec
import numpy as np

from . import keys as _keys
from . import messages as _m
from .messages import (
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    Action,
    ActionBatch,
    ControlRequest,
    OwnshipState,
    Reroute,
)
from .validation import MAX_ITEMS, MAX_PAYLOAD, MAX_STR, ProtocolError, check_request

__all__ = ["decode", "decode_request", "decode_with_sim", "encode", "DTYPES"]

DTYPES = ("<f4", "<f8", "<i4")
"""Array element types used on the wire."""

_ID_RE = _keys._ID_RE
_ITEMSIZE = {d: int(d[-1]) for d in DTYPES}
_DTYPE_OF = _m.ARRAY_DTYPES
_isfinite = np.isfinite
_add_reduce = np.add.reduce


# ====================================================================================== decoding


def _array(tp: type, obj: Any) -> np.ndarray:
    """msgspec's hook for the array fields: the ``{dtype, shape, data}`` map as a read-only numpy array of the
    field's element type (the row counts are checked by the message's ``_validate``)."""
    dtype = _DTYPE_OF[tp]
    if type(obj) is not dict:
        raise ProtocolError("wrong_type", f"an array is a map {{dtype, shape, data}}, not {type(obj).__name__}")
    g = obj.get
    dt, sh, data = g("dtype"), g("shape"), g("data")
    if dt is None or sh is None or data is None:
        raise ProtocolError("missing_field", "an array needs dtype, shape and data")
    if dt != dtype:
        raise ProtocolError("wrong_type", f"array dtype {dt!r}, expected {dtype!r}")
    if type(sh) is not list:
        raise ProtocolError("wrong_type", f"array shape {sh!r} is not a list of sizes")
    size = _ITEMSIZE[dtype]
    for d in sh:
        if type(d) is not int or d < 0:
            raise ProtocolError("wrong_type", f"array shape {sh!r} is not a list of sizes")
        size *= d
    if type(data) is not bytes:
        raise ProtocolError("wrong_type", f"array data must be bin, not {type(data).__name__}")
    if len(data) != size:
        raise ProtocolError("wrong_type", f"array has {len(data)} bytes for shape {sh} {dtype}")
    arr = np.frombuffer(data, dtype=dtype)
    # a finite sum means every element is finite; an overflowing one is checked element by element
    if dtype != "<i4" and size and not _isfinite(_add_reduce(arr)) and not _isfinite(arr).all():
        raise ProtocolError("non_finite", "array holds NaN or inf")
    return arr.reshape(sh) if len(sh) != 1 else arr


class _NoKind(_m.Message, tag="\0"):
    """Never on the wire: makes a decoder of one expected class a tagged union, in which ``kind`` is required."""


@functools.lru_cache(maxsize=64)
def _decoder(expect: Any) -> msgspec.msgpack.Decoder:
    """The msgspec decoder of the message class(es) ``expect`` (a class, a tuple of them, or None: any)."""
    classes = tuple(MESSAGE_TYPES.values()) if expect is None else (expect if isinstance(expect, tuple) else (expect,))
    if len(classes) == 1:
        classes = (*classes, _NoKind)
    return msgspec.msgpack.Decoder(typing.Union[classes], dec_hook=_array)  # noqa: UP007 (a tuple of classes)


class _Envelope(msgspec.Struct):
    """What a rejection looks at first: the envelope fields, whatever their types (the body is skipped)."""

    v: Any = msgspec.UNSET
    kind: Any = msgspec.UNSET
    sim: Any = msgspec.UNSET


_peek = msgspec.msgpack.Decoder(_Envelope)


def _expected_names(expect: Any) -> str:
    names = (expect,) if not isinstance(expect, tuple) else expect
    return "|".join(getattr(x, "KIND", str(x)) for x in names)


def _envelope_error(env: _Envelope, expect: Any, sim: str | None) -> ProtocolError | None:
    """The envelope's defect, in the order schema 1 checks it: ``v``, then ``kind``, then ``sim``."""
    v = env.v
    if v is msgspec.UNSET:
        return ProtocolError("missing_field", "envelope field 'v' (schema version) is missing", field="v")
    if type(v) is not int:
        return ProtocolError("wrong_type", f"schema version must be an int, not {type(v).__name__}", field="v")
    if v != SCHEMA_VERSION:
        return ProtocolError("schema_version", f"schema version {v}, this side speaks {SCHEMA_VERSION}", field="v")
    kind = env.kind
    if kind is msgspec.UNSET:
        return ProtocolError("missing_field", "envelope: field 'kind' is missing", field="kind")
    if type(kind) is not str:
        return ProtocolError("wrong_type", f"envelope: field 'kind' must be a string, not {type(kind).__name__}",
                             field="kind")
    cls = MESSAGE_TYPES.get(kind)
    if cls is None:
        return ProtocolError("wrong_kind", f"unknown message kind {kind!r}", field="kind")
    if expect is not None and not (cls is expect or (isinstance(expect, tuple) and cls in expect)):
        return ProtocolError("wrong_kind", f"got a {kind!r} message, expected {_expected_names(expect)}",
                             field="kind")
    s = env.sim
    if s is msgspec.UNSET:
        return ProtocolError("missing_field", "envelope: field 'sim' is missing", field="sim")
    if type(s) is not str or _ID_RE.fullmatch(s) is None:
        return ProtocolError("wrong_type", f"envelope: field 'sim'={s!r} is not a valid id", field="sim")
    if sim is not None and s != sim:
        return ProtocolError("wrong_sim", f"message for sim {s!r}, this is sim {sim!r}", field="sim")
    return None


_PATH = re.compile(r" - at `([^`]*)`$")
_FIELD = re.compile(r"\$\.([A-Za-z_]+)")


def _body_error(e: msgspec.ValidationError) -> ProtocolError:
    """The reason of the first defect msgspec met in the body (our own checks raise ProtocolError)."""
    cause = e.__cause__
    text = str(e)
    m = _PATH.search(text)
    where = m.group(1) if m else "$"
    fm = _FIELD.match(where)
    field = fm.group(1) if fm else None
    if isinstance(cause, ProtocolError):
        detail = f"{cause.detail} (at {where})" if m else cause.detail
        return ProtocolError(cause.reason, detail, field=cause.field or field)
    what = text[: m.start()] if m else text
    if what.startswith("Object missing required field"):
        reason = "missing_field"
        fm = re.search(r"`([^`]*)`", what)
        field = fm.group(1) if fm else field
    elif "of length <=" in what:
        reason = "oversized"
    elif what.startswith("Invalid enum value") or re.match(r"Expected `(int|float)[^`]*` [<>]=", what):
        reason = "out_of_range"
    else:  # Expected `T`, got `U`; str not matching the id pattern; [lat, lon] of the wrong length; ...
        reason = "wrong_type"
    return ProtocolError(reason, f"{what} (at {where})", field=field)


_UNPACK_LIMITS: dict[str, Any] = dict(raw=False, strict_map_key=True, max_str_len=MAX_STR, max_bin_len=MAX_PAYLOAD,
                                      max_array_len=MAX_ITEMS, max_map_len=MAX_ITEMS, max_ext_len=MAX_STR)


def _bytes_error(payload: bytes) -> ProtocolError | None:
    """What is wrong with the bytes themselves, decided first as schema 1 did: not one well-formed msgpack
    value (``garbage``), a string, array or map beyond the limits anywhere (``oversized``), a non-string
    map key (``wrong_type``). Only a rejected payload is looked at this way."""
    try:
        msgpack.unpackb(payload, **_UNPACK_LIMITS)
    except msgpack.ExtraData:
        return ProtocolError("garbage", "extra bytes after the msgpack value")
    except (msgpack.FormatError, msgpack.StackError) as e:
        return ProtocolError("garbage", f"not msgpack ({e})")
    except ValueError as e:  # truncated, limits exceeded, bad utf-8, non-str map keys
        text = str(e)
        if "exceeds max" in text:
            return ProtocolError("oversized", text)
        if "map key" in text:
            return ProtocolError("wrong_type", text)
        return ProtocolError("garbage", f"not msgpack ({text})")
    except Exception as e:  # unhashable keys and anything else the unpacker may raise
        return ProtocolError("garbage", f"not msgpack ({type(e).__name__}: {e})")
    return None


def _unpack_error(payload: bytes, e: Exception, expect: Any, sim: str | None) -> ProtocolError:
    err = _bytes_error(payload)
    if err is not None:
        return err
    try:
        env = _peek.decode(payload)
    except msgspec.ValidationError as pe:  # not a map, or a map with a non-string key
        return ProtocolError("wrong_type", f"a message is a msgpack map with string keys ({pe})")
    except Exception:  # malformed bytes
        env = None
    if env is not None:
        err = _envelope_error(env, expect, sim)
        if err is not None:
            return err
    if isinstance(e, msgspec.ValidationError):
        return _body_error(e)
    return ProtocolError("garbage", f"not msgpack ({e})")


def _decode(payload: Any, expect: Any, sim: str | None, max_payload: int) -> Any:
    if isinstance(payload, memoryview | bytearray):
        payload = bytes(payload)
    elif not isinstance(payload, bytes):
        raise ProtocolError("wrong_type", f"payload must be bytes, not {type(payload).__name__}")
    if len(payload) > max_payload:
        raise ProtocolError("oversized", f"payload of {len(payload)} bytes > {max_payload}")
    if not payload:
        raise ProtocolError("garbage", "empty payload")
    flag = _m._decoding
    flag.on = True
    try:
        msg = _decoder(expect).decode(payload)
    except (msgspec.ValidationError, msgspec.DecodeError) as e:
        raise _unpack_error(payload, e, expect, sim) from None
    except (ValueError, RecursionError) as e:  # nested deeper than msgspec's recursion limit
        raise ProtocolError("garbage", f"not msgpack ({e})") from None
    finally:
        flag.on = False
    msim = msg.sim
    if msg.v is msgspec.UNSET or msg.v != SCHEMA_VERSION or msim is msgspec.UNSET or (
            sim is not None and msim != sim) or _ID_RE.fullmatch(msim) is None:
        err = _envelope_error(_Envelope(msg.v, msg.KIND, msim), expect, sim)
        if err is not None:
            raise err
    msg.v = msg.sim = msgspec.UNSET  # the envelope is the payload's, not the message's (equal to one built here)
    return msim, msg


def _ident_of(msg: Any) -> str | None:
    if isinstance(msg, (OwnshipState, Action)):
        return msg.acid
    if isinstance(msg, ActionBatch):
        return msg.host
    return None


def _check_key(key: str, msim: str, msg: Any, prefix: str) -> None:
    try:
        p = _keys.parse(key, prefix=prefix)
    except ValueError as e:
        raise ProtocolError("wrong_kind", str(e)) from None
    if p.sim != msim:
        raise ProtocolError("wrong_sim", f"message for sim {msim!r} on a key of sim {p.sim!r}", field="sim")
    if msg.KIND not in _keys.KEY_MESSAGE_KINDS[p.kind]:
        raise ProtocolError("wrong_kind", f"a {msg.KIND!r} message does not belong on {key!r}", field="kind")
    if p.kind in ("state", "action", "actions"):
        ident = _ident_of(msg)
        if ident != p.ident:
            what = "host" if p.kind == "actions" else "aircraft"
            raise ProtocolError("wrong_kind", f"message names {what} {ident!r} but came on {key!r}", field="key")
    elif isinstance(msg, ControlRequest):
        verb = p.ident if p.kind == "ctl" else p.kind
        if msg.verb != verb:
            raise ProtocolError("wrong_kind", f"request verb {msg.verb!r} sent to {key!r}", field="verb")


def decode_with_sim(
    payload: bytes,
    expect: type | tuple[type, ...] | None = None,
    *,
    sim: str | None = None,
    key: str | None = None,
    prefix: str = _keys.PREFIX,
    max_payload: int = MAX_PAYLOAD,
) -> tuple[str, Any]:
    """Like :func:`decode`, returning ``(sim id, message)``."""
    msim, msg = _decode(payload, expect, sim, max_payload)
    if key is not None:
        _check_key(key, msim, msg, prefix)
    return msim, msg


def decode(
    payload: bytes,
    expect: type | tuple[type, ...] | None = None,
    *,
    sim: str | None = None,
    key: str | None = None,
    prefix: str = _keys.PREFIX,
    max_payload: int = MAX_PAYLOAD,
) -> Any:
    """Decode and validate one payload; raise :class:`ProtocolError` with a reason on any defect.

    ``expect``: the message class (or classes) acceptable here, else ``wrong_kind``. ``sim``: the sim
    id this receiver serves, else ``wrong_sim``. ``key``: the key expression the payload arrived on; when
    given, the message must belong there (kind, sim, aircraft/host/verb), else ``wrong_kind`` /
    ``wrong_sim``. Decoded arrays are read-only.
    """
    msim, msg = _decode(payload, expect, sim, max_payload)
    if key is not None:
        _check_key(key, msim, msg, prefix)
    return msg


def decode_request(
    payload: bytes | None, *, key: str, sim: str | None = None, prefix: str = _keys.PREFIX
) -> ControlRequest:
    """The ControlRequest of a query on a control key (``ctl/<verb>`` or a host's swap key).

    An empty or absent payload means the verb of the key with no arguments (handy for ``z_get``). The
    request's known arguments are checked (:func:`protocol.validation.check_request`).
    """
    try:
        p = _keys.parse(key, prefix=prefix)
    except ValueError as e:
        raise ProtocolError("wrong_kind", str(e)) from None
    if p.kind not in ("ctl", *_keys.HOST_VERBS):
        raise ProtocolError("wrong_kind", f"{key!r} is not a control key")
    if sim is not None and p.sim != sim:
        raise ProtocolError("wrong_sim", f"query for sim {p.sim!r}, this is sim {sim!r}")
    verb = p.ident if p.kind == "ctl" else p.kind
    if payload is None or len(payload) == 0:
        req = ControlRequest(verb=verb, args={})
    else:
        req = decode(payload, ControlRequest, sim=sim, key=key, prefix=prefix)
    check_request(req, verb)
    return req


# ====================================================================================== encoding


def _fnum(x: Any, name: str) -> float:
    if type(x) is float:
        return x
    if isinstance(x, bool) or not isinstance(x, (float, int, np.floating, np.integer)):
        raise ProtocolError("wrong_type", f"{name} must be a number, not {type(x).__name__}", field=name)
    return float(x)


def _iint(x: Any, name: str) -> int:
    if type(x) is int:
        return x
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)):
        raise ProtocolError("wrong_type", f"{name} must be an int, not {type(x).__name__}", field=name)
    return int(x)


def _bool(x: Any, name: str) -> Any:
    return bool(x) if isinstance(x, (bool, np.bool_)) else x


def _same(x: Any, name: str) -> Any:
    return x


def _list(x: Any, name: str) -> list:
    return x if type(x) is list else list(x)


def _array_of(dtype: str):
    def conv(a: Any, name: str) -> dict:
        try:
            arr = np.ascontiguousarray(a, dtype=dtype)
        except (TypeError, ValueError) as e:
            raise ProtocolError("wrong_type", f"{name}: {e}", field=name) from None
        return {"dtype": dtype, "shape": list(arr.shape), "data": arr.tobytes()}

    return conv


def _pairs(v: Any, name: str) -> list:
    if isinstance(v, np.ndarray):
        v = v.tolist()
    try:
        return [[_fnum(p[0], name), _fnum(p[1], name)] if len(p) == 2 else list(p) for p in v]
    except TypeError:
        raise ProtocolError("wrong_type", f"{name} must be a list of (lat, lon)", field=name) from None


def _reroute(r: Any, name: str) -> dict:
    if not isinstance(r, Reroute):
        raise ProtocolError("wrong_type", f"reroute must be a Reroute, not {type(r).__name__}", field="reroute")
    return {"vertiport": r.vertiport, "waypoints": _pairs(r.waypoints or [], "waypoints")}


def _free(v: Any) -> Any:
    """numpy scalars/arrays and tuples inside free-form maps -> plain msgpack-able values."""
    if isinstance(v, dict):
        return {k: _free(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_free(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v


def _free_map(v: Any, name: str) -> dict:
    if type(v) is not dict:
        raise ProtocolError("wrong_type", f"{name} must be a dict", field=name)
    return _free(v)


def _batch_items(b: ActionBatch) -> list:
    """The batch's actions as the wire's items: every one of the batch's step and host."""
    step, host = b.step, b.host
    items = []
    append = items.append
    for a in b.actions:
        if not isinstance(a, Action):
            raise ProtocolError("wrong_type", f"actions items must be Action, not {type(a).__name__}", field="actions")
        if a.step != step:
            raise ProtocolError("wrong_type", f"action for {a.acid} has step {a.step}, batch step {step}",
                                field="actions")
        if a.host and a.host != host:
            raise ProtocolError("wrong_type", f"action for {a.acid} has host {a.host!r}, batch host {host!r}",
                                field="actions")
        v = a.action
        append({"acid": a.acid, "action": v if v is None or type(v) is int else _iint(v, "action"),
                "reroute": None if a.reroute is None else _reroute(a.reroute, "reroute")})
    return items


def _converter(tp: Any):
    """How a field of declared type ``tp`` is written."""
    origin = typing.get_origin(tp)
    if origin is typing.Annotated:
        return _converter(typing.get_args(tp)[0])
    if origin in (typing.Union, getattr(__import__("types"), "UnionType", None)):
        inner = [t for t in typing.get_args(tp) if t is not type(None) and t is not msgspec.UnsetType]
        return _converter(inner[0]) if len(inner) == 1 else _same
    if tp in _m.ARRAY_DTYPES:
        return _array_of(_m.ARRAY_DTYPES[tp])
    if tp is int:
        return _iint
    if tp is float:
        return _fnum
    if tp is bool:
        return _bool
    if tp is Reroute:
        return _reroute
    if origin is list:
        (item,) = typing.get_args(tp)
        if typing.get_origin(item) is tuple:
            return _pairs
        return _list
    if origin is dict:
        return _free_map
    return _same  # str, Literal


@functools.cache
def _plan(cls: type) -> tuple[tuple[str, str, Any, bool], ...]:
    """(wire name, attribute, converter, omitted when None) of each field of ``cls``, in wire order."""
    infos = {f.name: f for f in msgspec.structs.fields(cls) if f.name not in ("v", "sim")}
    order = getattr(cls, "WIRE", None) or tuple(infos)
    omit = getattr(cls, "OMIT_NONE", False)
    plan = []
    for name in order:
        f = infos[name]
        conv = _batch_items if (cls is ActionBatch and name == "actions") else _converter(f.type)
        plan.append((f.encode_name, name, conv, omit and f.default is None))
    return tuple(plan)


_encoder = msgspec.msgpack.Encoder()


def encode(msg: Any, sim: str, *, check: bool = True) -> bytes:
    """Encode a message for sim ``sim`` as one msgpack map with the envelope ``v``, ``sim``, ``kind``.

    Raises :class:`ProtocolError` if the message would not pass :func:`decode` (``check=True``; pass
    ``check=False`` to skip the re-validation on a hot path whose inputs are already trusted).
    Free-form maps (Event.data, ControlRequest.args, ControlReply.data) may hold numpy scalars and
    arrays; they are converted to plain values.
    """
    cls = type(msg)
    kind = getattr(cls, "KIND", None)
    if kind is None or MESSAGE_TYPES.get(kind) is not cls:
        raise ProtocolError("wrong_kind", f"not a protocol message: {cls.__name__}")
    d: dict[str, Any] = {"v": SCHEMA_VERSION, "sim": sim, "kind": kind}
    for wire, name, conv, omit_none in _plan(cls):
        val = getattr(msg, name)
        if val is None:
            if not omit_none:
                d[wire] = None
        elif conv is _batch_items:
            d[wire] = _batch_items(msg)
        else:
            d[wire] = conv(val, name)
    try:
        out = _encoder.encode(d)
    except (TypeError, ValueError, OverflowError) as e:
        raise ProtocolError("wrong_type", f"cannot encode {kind}: {e}") from None
    if len(out) > MAX_PAYLOAD:
        raise ProtocolError("oversized", f"{kind} encodes to {len(out)} bytes > {MAX_PAYLOAD}")
    if check:
        _decode(out, None, None, MAX_PAYLOAD)
    return out

