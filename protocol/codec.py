"""msgpack codec of the aamcm wire: ``encode(msg, sim) -> bytes`` and strict ``decode(payload) -> msg``.

Every payload is one msgpack map (``use_bin_type=True``: strings are ``str``, bytes are ``bin``) with the
envelope fields ``v`` (SCHEMA_VERSION), ``sim`` (sim id) and ``kind`` (message kind), then the fields of
the message under their dataclass names (an Event's kind travels as ``event``). Numeric arrays travel as
a map ``{"dtype": "<f4" | "<f8" | "<i4", "shape": [d0, ...], "data": bin}``: ``data`` holds the
C-order little-endian elements, ``len(data) == prod(shape) * itemsize``.

Decoding is strict and raises :class:`~protocol.validation.ProtocolError` with a reason (see
``docs/protocol.md``); unknown fields are ignored (additions within a schema version are optional
fields). Encoding runs the same checks on what it produced (``check=True``), so whatever ``encode``
emits, ``decode`` accepts.
"""

from __future__ import annotations

import math
import re
from typing import Any

import msgpack
import numpy as np

from sim_server.core.features import is_obs_dim

from . import keys as _keys
from .messages import EVENT_KINDS as _EVENT_KINDS
from .messages import (
    FLIGHT_MODES,
    MESSAGE_TYPES,
    N_ACTIONS,
    N_REWARD_TERMS,
    OBS_DIM,
    SCHEMA_VERSION,
    SIM_MODES,
    Action,
    ActionBatch,
    Clock,
    ControlReply,
    ControlRequest,
    ErrorReport,
    Event,
    Frame,
    Outcome,
    OwnshipState,
    Reroute,
)
from .messages import TERMINAL_STATES as _TERMINAL_STATES
from .validation import (
    MAX_AIRCRAFT,
    MAX_DEPTH,
    MAX_ITEMS,
    MAX_PAYLOAD,
    MAX_STR,
    MAX_WAYPOINTS,
    REASONS,
    ProtocolError,
    check_request,
)

__all__ = ["decode", "decode_request", "decode_with_sim", "encode", "DTYPES"]

DTYPES = ("<f4", "<f8", "<i4")
"""Array element types used on the wire."""

_INT_MAX = (1 << 63) - 1
_MISSING = object()
_ID_RE = _keys._ID_RE
_ID_LIST_RE = re.compile(rf"(?:{_keys.ID_PATTERN}\n)*{_keys.ID_PATTERN}")
_FLIGHT_MODES = frozenset(FLIGHT_MODES)
_TERMINALS = frozenset(_TERMINAL_STATES)
_FRAME_F8 = ("lat", "lon", "alt_m", "heading_deg", "tas_mps", "gs_mps", "energy_kwh", "energy_rate_kw", "p_casualty")
_FRAME_STR = ("flights", "types", "origins", "destinations", "targets")
_STATE_F = ("alt_m", "heading_deg", "tas_mps", "gs_mps", "energy_kwh", "energy_rate_kw")

_UNPACK_KW: dict[str, Any] = dict(
    raw=False,
    strict_map_key=True,
    use_list=True,
    max_str_len=MAX_STR,
    max_bin_len=MAX_PAYLOAD,
    max_array_len=MAX_ITEMS,
    max_map_len=MAX_ITEMS,
    max_ext_len=MAX_STR,
)


# ====================================================================================== field readers


def _get(m: dict, name: str, ctx: str) -> Any:
    v = m.get(name, _MISSING)
    if v is _MISSING:
        raise ProtocolError("missing_field", f"{ctx}: field {name!r} is missing", field=name)
    return v


def _int(m: dict, name: str, ctx: str, lo: int = 0, hi: int = _INT_MAX, optional: bool = False) -> int | None:
    v = m.get(name, _MISSING)
    if v is _MISSING or v is None:
        if optional:
            return None
        if v is None:
            raise ProtocolError("wrong_type", f"{ctx}: field {name!r} must be an int, not nil", field=name)
        raise ProtocolError("missing_field", f"{ctx}: field {name!r} is missing", field=name)
    if type(v) is not int:
        raise ProtocolError("wrong_type", f"{ctx}: field {name!r} must be an int, not {type(v).__name__}", field=name)
    if not lo <= v <= hi:
        raise ProtocolError("out_of_range", f"{ctx}: field {name!r}={v} outside [{lo}, {hi}]", field=name)
    return v


def _num(
    m: dict, name: str, ctx: str, lo: float | None = None, hi: float | None = None, optional: bool = False
) -> float | None:
    v = m.get(name, _MISSING)
    if v is _MISSING or v is None:
        if optional:
            return None
        if v is None:
            raise ProtocolError("wrong_type", f"{ctx}: field {name!r} must be a number, not nil", field=name)
        raise ProtocolError("missing_field", f"{ctx}: field {name!r} is missing", field=name)
    tv = type(v)
    if tv is not float:
        if tv is not int:
            raise ProtocolError("wrong_type", f"{ctx}: field {name!r} must be a number, not {tv.__name__}", field=name)
        v = float(v)
    if not math.isfinite(v):
        raise ProtocolError("non_finite", f"{ctx}: field {name!r} is {v}", field=name)
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise ProtocolError("out_of_range", f"{ctx}: field {name!r}={v} outside [{lo}, {hi}]", field=name)
    return v


def _str(
    m: dict,
    name: str,
    ctx: str,
    *,
    ident: bool = False,
    choices: tuple[str, ...] | frozenset[str] | None = None,
    optional: bool = False,
) -> str | None:
    v = m.get(name, _MISSING)
    if v is _MISSING or v is None:
        if optional:
            return None
        if v is None:
            raise ProtocolError("wrong_type", f"{ctx}: field {name!r} must be a string, not nil", field=name)
        raise ProtocolError("missing_field", f"{ctx}: field {name!r} is missing", field=name)
    if type(v) is not str:
        raise ProtocolError("wrong_type", f"{ctx}: field {name!r} must be a string, not {type(v).__name__}", field=name)
    if ident and _ID_RE.fullmatch(v) is None:
        raise ProtocolError("wrong_type", f"{ctx}: field {name!r}={v!r} is not a valid id", field=name)
    if choices is not None and v not in choices:
        raise ProtocolError("out_of_range", f"{ctx}: field {name!r}={v!r} not one of {sorted(choices)}", field=name)
    return v


def _bool(m: dict, name: str, ctx: str) -> bool:
    v = _get(m, name, ctx)
    if type(v) is not bool:
        raise ProtocolError("wrong_type", f"{ctx}: field {name!r} must be a bool, not {type(v).__name__}", field=name)
    return v


def _list(m: dict, name: str, ctx: str, maxlen: int) -> list:
    v = _get(m, name, ctx)
    if type(v) is not list and type(v) is not tuple:
        raise ProtocolError("wrong_type", f"{ctx}: field {name!r} must be an array, not {type(v).__name__}", field=name)
    if len(v) > maxlen:
        raise ProtocolError("oversized", f"{ctx}: field {name!r} has {len(v)} items > {maxlen}", field=name)
    return v


def _free(v: Any, ctx: str, depth: int = 0) -> Any:
    """Check a free-form value (Event.data, ControlRequest.args, ControlReply.data)."""
    tv = type(v)
    if v is None or tv is bool or tv is int or tv is str or tv is bytes:
        return v
    if tv is float:
        if not math.isfinite(v):
            raise ProtocolError("non_finite", f"{ctx} holds {v}")
        return v
    if depth >= MAX_DEPTH:
        raise ProtocolError("oversized", f"{ctx} is nested deeper than {MAX_DEPTH}")
    if tv is dict:
        for k, x in v.items():
            if type(k) is not str:
                raise ProtocolError("wrong_type", f"{ctx} has a non-string key {k!r}")
            _free(x, f"{ctx}.{k}", depth + 1)
        return v
    if tv is list or tv is tuple:
        for i, x in enumerate(v):
            _free(x, f"{ctx}[{i}]", depth + 1)
        return v
    raise ProtocolError("wrong_type", f"{ctx} holds a {tv.__name__}")


def _free_map(m: dict, name: str, ctx: str) -> dict:
    v = m.get(name, _MISSING)
    if v is _MISSING or v is None:
        return {}
    if type(v) is not dict:
        raise ProtocolError("wrong_type", f"{ctx}: field {name!r} must be a map, not {type(v).__name__}", field=name)
    _free(v, f"{ctx}.{name}")
    return v


_ITEMSIZE = {d: int(d[-1]) for d in DTYPES}
_add_reduce = np.add.reduce
_isfinite = np.isfinite


def _array(m: dict, name: str, ctx: str, dtype: str, shape: tuple[int, ...]) -> np.ndarray:
    v = m.get(name)
    if type(v) is dict:  # fast path: every check of the full one below, in the common case
        sh = v.get("shape")
        data = v.get("data")
        if (v.get("dtype") == dtype and type(data) is bytes and type(sh) is list and len(sh) == len(shape)
                and all(type(a) is int and a == b for a, b in zip(sh, shape, strict=True))
                and len(data) == math.prod(shape) * _ITEMSIZE[dtype]):
            arr = np.frombuffer(data, dtype=dtype).reshape(shape)
            # a finite sum means every element is finite; an overflowing one is checked element by element
            if dtype[1] != "f" or (arr.size and math.isfinite(_add_reduce(arr.reshape(-1)))) \
                    or _isfinite(arr).all():
                return arr
    v = _get(m, name, ctx)
    if type(v) is not dict:
        raise ProtocolError(
            "wrong_type", f"{ctx}: field {name!r} must be an array map, not {type(v).__name__}", field=name
        )
    dt = v.get("dtype")
    sh = v.get("shape")
    data = v.get("data")
    if dt is None or sh is None or data is None:
        raise ProtocolError("missing_field", f"{ctx}: array {name!r} needs dtype, shape and data", field=name)
    if dt != dtype:
        raise ProtocolError("wrong_type", f"{ctx}: array {name!r} has dtype {dt!r}, expected {dtype!r}", field=name)
    if type(sh) is not list and type(sh) is not tuple or len(sh) != len(shape):
        raise ProtocolError("wrong_type", f"{ctx}: array {name!r} shape {sh!r}, expected {list(shape)}", field=name)
    for a, b in zip(sh, shape, strict=True):
        if type(a) is not int or a != b:
            raise ProtocolError("wrong_type", f"{ctx}: array {name!r} shape {sh!r}, expected {list(shape)}", field=name)
    if type(data) is not bytes:
        raise ProtocolError(
            "wrong_type", f"{ctx}: array {name!r} data must be bin, not {type(data).__name__}", field=name
        )
    size = math.prod(shape)
    if len(data) != size * int(dtype[-1]):
        raise ProtocolError(
            "wrong_type", f"{ctx}: array {name!r} has {len(data)} bytes for shape {list(shape)} {dtype}", field=name
        )
    arr = np.frombuffer(data, dtype=dtype).reshape(shape)
    if dtype[1] == "f" and not np.isfinite(arr).all():
        raise ProtocolError("non_finite", f"{ctx}: array {name!r} holds NaN or inf", field=name)
    return arr


def _obs_width(m: dict, name: str, lead: int) -> int:
    """The observation width that array ``name`` declares when it is one a scenario can have (41 + 3 per
    vertiport: 128 on nyc), else OBS_DIM, whose shape check then names the mismatch."""
    v = m.get(name)
    if type(v) is dict:
        sh = v.get("shape")
        if (type(sh) is list or type(sh) is tuple) and len(sh) == lead + 1:
            d = sh[-1]
            if type(d) is int and d != OBS_DIM and is_obs_dim(d):
                return d
    return OBS_DIM


def _obs_shape(a: Any, lead: tuple[int, ...]) -> tuple[int, ...]:
    """The shape an outgoing observation array must have: ``lead`` + its own width if a scenario can have it."""
    sh = np.shape(a)
    d = sh[-1] if len(sh) == len(lead) + 1 and sh[-1] != OBS_DIM and is_obs_dim(sh[-1]) else OBS_DIM
    return (*lead, d)


def _latlon_pairs(v: Any, ctx: str, name: str) -> list[tuple[float, float]]:
    if type(v) is not list and type(v) is not tuple:
        raise ProtocolError("wrong_type", f"{ctx}: {name} must be an array of [lat, lon]", field=name)
    if len(v) > MAX_WAYPOINTS:
        raise ProtocolError("oversized", f"{ctx}: {name} has {len(v)} waypoints > {MAX_WAYPOINTS}", field=name)
    out = []
    for i, p in enumerate(v):
        if (type(p) is not list and type(p) is not tuple) or len(p) != 2:
            raise ProtocolError("wrong_type", f"{ctx}: {name}[{i}] must be [lat, lon]", field=name)
        la, lo = p
        if type(la) is not float:
            if type(la) is not int:
                raise ProtocolError("wrong_type", f"{ctx}: {name}[{i}] lat must be a number", field=name)
            la = float(la)
        if type(lo) is not float:
            if type(lo) is not int:
                raise ProtocolError("wrong_type", f"{ctx}: {name}[{i}] lon must be a number", field=name)
            lo = float(lo)
        if not (math.isfinite(la) and math.isfinite(lo)):
            raise ProtocolError("non_finite", f"{ctx}: {name}[{i}] is ({la}, {lo})", field=name)
        if not (-90.0 <= la <= 90.0 and -180.0 <= lo <= 180.0):
            raise ProtocolError("out_of_range", f"{ctx}: {name}[{i}] ({la}, {lo}) is not a WGS84 point", field=name)
        out.append((la, lo))
    return out


def _check_ranges(arr: np.ndarray, lo: float, hi: float, ctx: str, name: str) -> None:
    if arr.size and not (np.minimum.reduce(arr, axis=None) >= lo and np.maximum.reduce(arr, axis=None) <= hi):
        raise ProtocolError("out_of_range", f"{ctx}: {name} outside [{lo}, {hi}]", field=name)


# ====================================================================================== decoders


_STATE_FLOATS = ("t", "lat", "lon", "p_casualty", *_STATE_F)
_STATE_STRS = ("flight", "type", "origin", "destination", "target")


def _dec_state_fast(m: dict) -> OwnshipState | None:
    """The common case of :func:`_dec_state` (every field present with its exact type, floats as floats),
    checked in one pass; None whenever anything is unusual, and the full decoder then finds the reason."""
    g = m.get
    acid, step, mode, owner, route = g("acid"), g("step"), g("mode"), g("owner"), g("route")
    if type(acid) is not str or _ID_RE.fullmatch(acid) is None or type(step) is not int or not 0 <= step <= _INT_MAX:
        return None
    if type(mode) is not str or mode not in _FLIGHT_MODES:
        return None
    if owner is not None and (type(owner) is not str or _ID_RE.fullmatch(owner) is None):
        return None
    strs = [g(k) for k in _STATE_STRS]
    nums = [g(k) for k in _STATE_FLOATS]
    for v in strs:
        if type(v) is not str:
            return None
    for v in nums:
        if type(v) is not float:
            return None
    if not math.isfinite(sum(nums)):  # finite sum: every term finite
        return None
    t, lat, lon, pc = nums[0], nums[1], nums[2], nums[3]
    if not (t >= 0.0 and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and 0.0 <= pc <= 1.0):
        return None
    if type(route) is not list or len(route) > MAX_WAYPOINTS:
        return None
    for p in route:
        if type(p) is not list or len(p) != 2 or type(p[0]) is not float or type(p[1]) is not float:
            return None
    if route:
        a = np.array(route)
        if not (np.isfinite(a).all() and np.abs(a[:, 0]).max() <= 90.0 and np.abs(a[:, 1]).max() <= 180.0):
            return None
    try:
        obs = _array(m, "obs", "state", "<f4", (_obs_width(m, "obs", 0),))
    except ProtocolError:
        return None
    alt, hdg, tas, gs, e, er = nums[4:]
    return OwnshipState(acid=acid, flight=strs[0], step=step, t=t, obs=obs, lat=lat, lon=lon, alt_m=alt,
                        heading_deg=hdg, tas_mps=tas, gs_mps=gs, energy_kwh=e, energy_rate_kw=er, p_casualty=pc,
                        type=strs[1], origin=strs[2], destination=strs[3], target=strs[4], mode=mode,
                        route=[(p[0], p[1]) for p in route], owner=owner)


def _dec_state(m: dict) -> OwnshipState:
    fast = _dec_state_fast(m)
    if fast is not None:
        return fast
    c = "state"
    acid = _str(m, "acid", c, ident=True)
    obs = _array(m, "obs", c, "<f4", (_obs_width(m, "obs", 0),))
    f = {k: _num(m, k, c) for k in _STATE_F}
    route = _latlon_pairs(_get(m, "route", c), c, "route")
    return OwnshipState(
        acid=acid,
        flight=_str(m, "flight", c),
        step=_int(m, "step", c),
        t=_num(m, "t", c, lo=0.0),
        obs=obs,
        lat=_num(m, "lat", c, -90.0, 90.0),
        lon=_num(m, "lon", c, -180.0, 180.0),
        p_casualty=_num(m, "p_casualty", c, 0.0, 1.0),
        type=_str(m, "type", c),
        origin=_str(m, "origin", c),
        destination=_str(m, "destination", c),
        target=_str(m, "target", c),
        mode=_str(m, "mode", c, choices=_FLIGHT_MODES),
        route=route,
        owner=_str(m, "owner", c, ident=True, optional=True),
        **f,
    )


def _str_list(m: dict, name: str, ctx: str, n: int) -> list[str]:
    v = _list(m, name, ctx, MAX_AIRCRAFT)
    if len(v) != n:
        raise ProtocolError("wrong_type", f"{ctx}: {name} has {len(v)} items, acids has {n}", field=name)
    for x in v:
        if type(x) is not str:
            raise ProtocolError("wrong_type", f"{ctx}: {name} items must be strings", field=name)
    return v if type(v) is list else list(v)


def _acid_list(m: dict, c: str) -> list:
    """The ``acids`` column of a frame or an outcome: valid, unique aircraft ids."""
    acids = _list(m, "acids", c, MAX_AIRCRAFT)
    if acids:
        try:
            ok = _ID_LIST_RE.fullmatch("\n".join(acids)) is not None
        except TypeError:
            raise ProtocolError("wrong_type", f"{c}: acids must be strings", field="acids") from None
        if not ok:
            raise ProtocolError("wrong_type", f"{c}: acids holds an invalid id", field="acids")
        if len(set(acids)) != len(acids):
            raise ProtocolError("out_of_range", f"{c}: acids are not unique", field="acids")
    return acids


def _dec_frame(m: dict) -> Frame:
    c = "frame"
    acids = _acid_list(m, c)
    n = len(acids)
    cols = {k: _array(m, k, c, "<f8", (n,)) for k in _FRAME_F8}
    _check_ranges(cols["lat"], -90.0, 90.0, c, "lat")
    _check_ranges(cols["lon"], -180.0, 180.0, c, "lon")
    _check_ranges(cols["p_casualty"], 0.0, 1.0, c, "p_casualty")
    strs = {k: _str_list(m, k, c, n) for k in _FRAME_STR}
    modes = _str_list(m, "modes", c, n)
    if not _FLIGHT_MODES.issuperset(modes):
        raise ProtocolError("out_of_range", f"{c}: modes must be in {FLIGHT_MODES}", field="modes")
    rl = m.get("route_len")
    rp = m.get("route_latlon")
    route_len = route_latlon = None
    if (rl is None) != (rp is None):
        raise ProtocolError("missing_field", f"{c}: route_len and route_latlon go together", field="route_len")
    if rl is not None:
        route_len = _array(m, "route_len", c, "<i4", (n,))
        if n and route_len.min() < 0:
            raise ProtocolError("out_of_range", f"{c}: route_len holds a negative count", field="route_len")
        total = int(route_len.sum(dtype=np.int64))
        if n and route_len.max() > MAX_WAYPOINTS:
            raise ProtocolError("oversized", f"{c}: a route has more than {MAX_WAYPOINTS} waypoints", field="route_len")
        route_latlon = _array(m, "route_latlon", c, "<f8", (total, 2))
        if total:
            _check_ranges(route_latlon[:, 0], -90.0, 90.0, c, "route_latlon lat")
            _check_ranges(route_latlon[:, 1], -180.0, 180.0, c, "route_latlon lon")
    owners = None
    if m.get("owners") is not None:
        owners = _str_list(m, "owners", c, n)
        for o in owners:
            if o and _ID_RE.fullmatch(o) is None:
                raise ProtocolError("wrong_type", f"{c}: owners holds an invalid host id {o!r}", field="owners")
    return Frame(
        step=_int(m, "step", c),
        t=_num(m, "t", c, lo=0.0),
        acids=acids if type(acids) is list else list(acids),
        obs=_array(m, "obs", c, "<f4", (n, _obs_width(m, "obs", 1))),
        modes=modes,
        route_len=route_len,
        route_latlon=route_latlon,
        owners=owners,
        episode=_int(m, "episode", c, optional=True),
        **cols,
        **strs,
    )


def _dec_outcome(m: dict) -> Outcome:
    c = "outcome"
    acids = _acid_list(m, c)
    n = len(acids)
    flights = _str_list(m, "flights", c, n)
    terminals = _str_list(m, "terminals", c, n)
    ended = 0
    for x in terminals:
        if x:
            if x not in _TERMINALS:
                raise ProtocolError("out_of_range", f"{c}: terminal state {x!r} not one of {sorted(_TERMINALS)}",
                                    field="terminals")
            ended += 1
    return Outcome(
        step=_int(m, "step", c),
        t=_num(m, "t", c, lo=0.0),
        episode=_int(m, "episode", c),
        acids=acids if type(acids) is list else list(acids),
        flights=flights,
        reward=_array(m, "reward", c, "<f8", (n,)),
        terms=_array(m, "terms", c, "<f8", (n, N_REWARD_TERMS)),
        terminals=terminals,
        final_obs=_array(m, "final_obs", c, "<f4", (ended, _obs_width(m, "final_obs", 1))),
        done=_bool(m, "done", c),
    )


def _dec_reroute(v: Any, ctx: str) -> Reroute | None:
    if v is None:
        return None
    if type(v) is not dict:
        raise ProtocolError("wrong_type", f"{ctx}: reroute must be a map or nil", field="reroute")
    vp = _str(v, "vertiport", f"{ctx}.reroute")
    w = v.get("waypoints")
    wps = _latlon_pairs([] if w is None else w, f"{ctx}.reroute", "waypoints")
    return Reroute(vertiport=vp, waypoints=wps)


def _dec_action_body(m: dict, ctx: str, step: int, host: str, t: float | None) -> Action:
    a = m.get("action")
    if a is not None:
        if type(a) is not int:
            raise ProtocolError(
                "wrong_type", f"{ctx}: action must be an int or nil, not {type(a).__name__}", field="action"
            )
        if not 0 <= a < N_ACTIONS:
            raise ProtocolError("out_of_range", f"{ctx}: action {a} outside 0..{N_ACTIONS - 1}", field="action")
    return Action(
        acid=_str(m, "acid", ctx, ident=True),
        step=step,
        action=a,
        reroute=_dec_reroute(m.get("reroute"), ctx),
        host=host,
        t=t,
    )


def _dec_action(m: dict) -> Action:
    c = "action"
    return _dec_action_body(
        m, c, _int(m, "step", c), _str(m, "host", c, ident=True), _num(m, "t", c, lo=0.0, optional=True)
    )


def _dec_actions(m: dict) -> ActionBatch:
    c = "actions"
    step = _int(m, "step", c)
    host = _str(m, "host", c, ident=True)
    t = _num(m, "t", c, lo=0.0, optional=True)
    items = _list(m, "actions", c, MAX_AIRCRAFT)
    out = []
    append = out.append
    match = _ID_RE.fullmatch
    for i, x in enumerate(items):
        if type(x) is not dict:
            raise ProtocolError("wrong_type", f"{c}: actions[{i}] must be a map", field="actions")
        # fast path: a plain discrete action (the common case); anything else takes the checked path
        acid = x.get("acid")
        a = x.get("action")
        if (
            type(acid) is str
            and x.get("reroute") is None
            and (a is None or (type(a) is int and 0 <= a < N_ACTIONS))
            and match(acid) is not None
        ):
            append(Action(acid, step, a, None, host, t))
        else:
            append(_dec_action_body(x, f"{c}[{i}]", step, host, t))
    return ActionBatch(host=host, step=step, actions=out, t=t)


def _dec_event(m: dict) -> Event:
    c = "event"
    return Event(
        kind=_str(m, "event", c, choices=_EVENT_KINDS),
        step=_int(m, "step", c),
        t=_num(m, "t", c, lo=0.0),
        acid=_str(m, "acid", c, ident=True, optional=True),
        data=_free_map(m, "data", c),
    )


def _dec_clock(m: dict) -> Clock:
    c = "clock"
    return Clock(
        step=_int(m, "step", c),
        t=_num(m, "t", c, lo=0.0),
        mode=_str(m, "mode", c, choices=SIM_MODES),
        paused=_bool(m, "paused", c),
        airborne=_int(m, "airborne", c),
        wall_time=_num(m, "wall_time", c, lo=0.0),
    )


def _dec_request(m: dict) -> ControlRequest:
    c = "ctl_request"
    return ControlRequest(verb=_str(m, "verb", c, ident=True), args=_free_map(m, "args", c))


def _dec_reply(m: dict) -> ControlReply:
    c = "ctl_reply"
    return ControlReply(
        ok=_bool(m, "ok", c),
        error=_str(m, "error", c, optional=True),
        data=_free_map(m, "data", c),
        step=_int(m, "step", c, optional=True),
        t=_num(m, "t", c, lo=0.0, optional=True),
    )


def _dec_error(m: dict) -> ErrorReport:
    c = "error"
    return ErrorReport(
        reason=_str(m, "reason", c, choices=REASONS),
        key=_str(m, "key", c),
        count=_int(m, "count", c),
        detail=_str(m, "detail", c, optional=True) or "",
        step=_int(m, "step", c, optional=True),
        t=_num(m, "t", c, lo=0.0, optional=True),
    )


_DECODERS = {
    "state": _dec_state,
    "frame": _dec_frame,
    "action": _dec_action,
    "actions": _dec_actions,
    "event": _dec_event,
    "clock": _dec_clock,
    "ctl_request": _dec_request,
    "ctl_reply": _dec_reply,
    "error": _dec_error,
    "outcome": _dec_outcome,
}
assert set(_DECODERS) == set(MESSAGE_TYPES)


def _unpack(payload: Any, max_payload: int) -> Any:
    if isinstance(payload, memoryview | bytearray):
        payload = bytes(payload)
    elif not isinstance(payload, bytes):
        raise ProtocolError("wrong_type", f"payload must be bytes, not {type(payload).__name__}")
    if len(payload) > max_payload:
        raise ProtocolError("oversized", f"payload of {len(payload)} bytes > {max_payload}")
    if not payload:
        raise ProtocolError("garbage", "empty payload")
    try:
        return msgpack.unpackb(payload, **_UNPACK_KW)
    except msgpack.ExtraData:
        raise ProtocolError("garbage", "extra bytes after the msgpack value") from None
    except (msgpack.FormatError, msgpack.StackError) as e:
        raise ProtocolError("garbage", f"not msgpack ({e})") from None
    except ValueError as e:  # truncated, limits exceeded, bad utf-8, non-str map keys
        text = str(e)
        if "exceeds max" in text:
            raise ProtocolError("oversized", text) from None
        if "map key" in text:
            raise ProtocolError("wrong_type", text) from None
        raise ProtocolError("garbage", f"not msgpack ({text})") from None
    except Exception as e:  # unhashable keys and anything else the unpacker may raise
        raise ProtocolError("garbage", f"not msgpack ({type(e).__name__}: {e})") from None


def _decode_obj(obj: Any, expect: Any, sim: str | None) -> tuple[str, Any]:
    if type(obj) is not dict:
        raise ProtocolError("wrong_type", f"a message is a msgpack map, not {type(obj).__name__}")
    v = obj.get("v", _MISSING)
    if v is _MISSING:
        raise ProtocolError("missing_field", "envelope field 'v' (schema version) is missing", field="v")
    if type(v) is not int:
        raise ProtocolError("wrong_type", f"schema version must be an int, not {type(v).__name__}", field="v")
    if v != SCHEMA_VERSION:
        raise ProtocolError("schema_version", f"schema version {v}, this side speaks {SCHEMA_VERSION}", field="v")
    kind = _str(obj, "kind", "envelope")
    dec = _DECODERS.get(kind)
    if dec is None:
        raise ProtocolError("wrong_kind", f"unknown message kind {kind!r}", field="kind")
    if expect is not None:
        cls = MESSAGE_TYPES[kind]
        if not (cls is expect or (isinstance(expect, tuple) and cls in expect)):
            names = (expect,) if not isinstance(expect, tuple) else expect
            want = "|".join(getattr(x, "KIND", str(x)) for x in names)
            raise ProtocolError("wrong_kind", f"got a {kind!r} message, expected {want}", field="kind")
    msim = _str(obj, "sim", "envelope", ident=True)
    if sim is not None and msim != sim:
        raise ProtocolError("wrong_sim", f"message for sim {msim!r}, this is sim {sim!r}", field="sim")
    return msim, dec(obj)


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
    msim, msg = _decode_obj(_unpack(payload, max_payload), expect, sim)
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
    ``wrong_sim``. Decoded arrays are read-only views on ``payload``.
    """
    return decode_with_sim(payload, expect, sim=sim, key=key, prefix=prefix, max_payload=max_payload)[1]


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


# ====================================================================================== encoders


def _fnum(x: Any, name: str) -> float:
    if isinstance(x, bool) or not isinstance(x, (float, int, np.floating, np.integer)):
        raise ProtocolError("wrong_type", f"{name} must be a number, not {type(x).__name__}", field=name)
    return float(x)


def _fnum_opt(x: Any, name: str) -> float | None:
    return None if x is None else _fnum(x, name)


def _iint(x: Any, name: str) -> int:
    if isinstance(x, bool) or not isinstance(x, (int, np.integer)):
        raise ProtocolError("wrong_type", f"{name} must be an int, not {type(x).__name__}", field=name)
    return int(x)


def _iint_opt(x: Any, name: str) -> int | None:
    return None if x is None else _iint(x, name)


def _arr_out(a: Any, dtype: str, shape: tuple[int, ...], name: str) -> dict:
    try:
        arr = np.ascontiguousarray(a, dtype=dtype)
    except (TypeError, ValueError) as e:
        raise ProtocolError("wrong_type", f"{name}: {e}", field=name) from None
    if arr.shape != shape:
        raise ProtocolError("wrong_type", f"{name} has shape {arr.shape}, expected {shape}", field=name)
    return {"dtype": dtype, "shape": list(shape), "data": arr.tobytes()}


def _pairs_out(v: Any, name: str) -> list:
    if isinstance(v, np.ndarray):
        v = v.tolist()
    try:
        return [[_fnum(p[0], name), _fnum(p[1], name)] if len(p) == 2 else list(p) for p in v]
    except TypeError:
        raise ProtocolError("wrong_type", f"{name} must be a list of (lat, lon)", field=name) from None


def _enc_state(s: OwnshipState) -> dict:
    d = {
        "acid": s.acid,
        "flight": s.flight,
        "step": _iint(s.step, "step"),
        "t": _fnum(s.t, "t"),
        "obs": _arr_out(s.obs, "<f4", _obs_shape(s.obs, ()), "obs"),
        "lat": _fnum(s.lat, "lat"),
        "lon": _fnum(s.lon, "lon"),
        "p_casualty": _fnum(s.p_casualty, "p_casualty"),
        "type": s.type,
        "origin": s.origin,
        "destination": s.destination,
        "target": s.target,
        "mode": s.mode,
        "route": _pairs_out(s.route, "route"),
    }
    if s.owner is not None:
        d["owner"] = s.owner
    for k in _STATE_F:
        d[k] = _fnum(getattr(s, k), k)
    return d


def _enc_frame(f: Frame) -> dict:
    n = len(f.acids)
    d: dict[str, Any] = {
        "step": _iint(f.step, "step"),
        "t": _fnum(f.t, "t"),
        "acids": list(f.acids),
        "obs": _arr_out(f.obs, "<f4", _obs_shape(f.obs, (n,)), "obs"),
        "modes": list(f.modes),
    }
    for k in _FRAME_F8:
        d[k] = _arr_out(getattr(f, k), "<f8", (n,), k)
    for k in _FRAME_STR:
        d[k] = list(getattr(f, k))
    if f.route_len is not None or f.route_latlon is not None:
        if f.route_len is None or f.route_latlon is None:
            raise ProtocolError("missing_field", "frame: route_len and route_latlon go together", field="route_len")
        rl = _arr_out(f.route_len, "<i4", (n,), "route_len")
        total = int(np.asarray(f.route_len, dtype=np.int64).sum())
        d["route_len"] = rl
        d["route_latlon"] = _arr_out(f.route_latlon, "<f8", (total, 2), "route_latlon")
    if f.owners is not None:
        d["owners"] = list(f.owners)
    if f.episode is not None:
        d["episode"] = _iint(f.episode, "episode")
    return d


def _enc_outcome(o: Outcome) -> dict:
    n = len(o.acids)
    ended = sum(1 for x in o.terminals if x)
    return {
        "step": _iint(o.step, "step"),
        "t": _fnum(o.t, "t"),
        "episode": _iint(o.episode, "episode"),
        "acids": list(o.acids),
        "flights": list(o.flights),
        "reward": _arr_out(o.reward, "<f8", (n,), "reward"),
        "terms": _arr_out(o.terms, "<f8", (n, N_REWARD_TERMS), "terms"),
        "terminals": list(o.terminals),
        "final_obs": _arr_out(o.final_obs, "<f4", _obs_shape(o.final_obs, (ended,)), "final_obs"),
        "done": bool(o.done) if isinstance(o.done, (bool, np.bool_)) else o.done,
    }


def _enc_reroute(r: Reroute | None) -> dict | None:
    if r is None:
        return None
    if not isinstance(r, Reroute):
        raise ProtocolError("wrong_type", f"reroute must be a Reroute, not {type(r).__name__}", field="reroute")
    return {"vertiport": r.vertiport, "waypoints": _pairs_out(r.waypoints, "waypoints")}


def _enc_action(a: Action) -> dict:
    return {
        "acid": a.acid,
        "step": _iint(a.step, "step"),
        "t": _fnum_opt(a.t, "t"),
        "action": _iint_opt(a.action, "action"),
        "reroute": _enc_reroute(a.reroute),
        "host": a.host,
    }


def _enc_actions(b: ActionBatch) -> dict:
    step = _iint(b.step, "step")
    items = []
    append = items.append
    host = b.host
    for a in b.actions:
        # fast path: a plain discrete action (or none) of this batch's step and host
        if type(a) is Action and a.reroute is None and a.step == step and (not a.host or a.host == host):
            v = a.action
            if v is None or type(v) is int:
                append({"acid": a.acid, "action": v, "reroute": None})
                continue
        if not isinstance(a, Action):
            raise ProtocolError("wrong_type", f"actions items must be Action, not {type(a).__name__}", field="actions")
        if a.step != step:
            raise ProtocolError(
                "wrong_type", f"action for {a.acid} has step {a.step}, batch step {step}", field="actions"
            )
        if a.host and a.host != b.host:
            raise ProtocolError(
                "wrong_type", f"action for {a.acid} has host {a.host!r}, batch host {b.host!r}", field="actions"
            )
        append({"acid": a.acid, "action": _iint_opt(a.action, "action"), "reroute": _enc_reroute(a.reroute)})
    return {"host": host, "step": step, "t": _fnum_opt(b.t, "t"), "actions": items}


def _enc_event(e: Event) -> dict:
    return {"event": e.kind, "step": _iint(e.step, "step"), "t": _fnum(e.t, "t"), "acid": e.acid, "data": e.data}


def _enc_clock(c: Clock) -> dict:
    return {
        "step": _iint(c.step, "step"),
        "t": _fnum(c.t, "t"),
        "mode": c.mode,
        "paused": bool(c.paused) if isinstance(c.paused, (bool, np.bool_)) else c.paused,
        "airborne": _iint(c.airborne, "airborne"),
        "wall_time": _fnum(c.wall_time, "wall_time"),
    }


def _enc_request(r: ControlRequest) -> dict:
    return {"verb": r.verb, "args": r.args}


def _enc_reply(r: ControlReply) -> dict:
    return {
        "ok": bool(r.ok) if isinstance(r.ok, (bool, np.bool_)) else r.ok,
        "error": r.error,
        "data": r.data,
        "step": _iint_opt(r.step, "step"),
        "t": _fnum_opt(r.t, "t"),
    }


def _enc_error(r: ErrorReport) -> dict:
    return {
        "reason": r.reason,
        "key": r.key,
        "count": _iint(r.count, "count"),
        "detail": r.detail,
        "step": _iint_opt(r.step, "step"),
        "t": _fnum_opt(r.t, "t"),
    }


_ENCODERS = {
    OwnshipState: _enc_state,
    Frame: _enc_frame,
    Action: _enc_action,
    ActionBatch: _enc_actions,
    Event: _enc_event,
    Clock: _enc_clock,
    ControlRequest: _enc_request,
    ControlReply: _enc_reply,
    ErrorReport: _enc_error,
    Outcome: _enc_outcome,
}


def _normalise_free(v: Any) -> Any:
    """numpy scalars/arrays and tuples inside free-form maps -> plain msgpack-able values."""
    if isinstance(v, dict):
        return {k: _normalise_free(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_normalise_free(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.tolist()
    if isinstance(v, np.generic):
        return v.item()
    return v


def _default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(f"cannot encode a {type(o).__name__}")


def encode(msg: Any, sim: str, *, check: bool = True) -> bytes:
    """Encode a message for sim ``sim`` as one msgpack map with the envelope ``v``, ``sim``, ``kind``.

    Raises :class:`ProtocolError` if the message would not pass :func:`decode` (``check=True``; pass
    ``check=False`` to skip the re-validation on a hot path whose inputs are already trusted).
    Free-form maps (Event.data, ControlRequest.args, ControlReply.data) may hold numpy scalars and
    arrays; they are converted to plain values.
    """
    enc = _ENCODERS.get(type(msg))
    if enc is None:
        raise ProtocolError("wrong_kind", f"not a protocol message: {type(msg).__name__}")
    body = enc(msg)
    for k in ("data", "args"):
        if k in body and body[k] is not None:
            if type(body[k]) is not dict:
                raise ProtocolError("wrong_type", f"{k} must be a dict", field=k)
            body[k] = _normalise_free(body[k])
    d = {"v": SCHEMA_VERSION, "sim": sim, "kind": msg.KIND}
    d.update(body)
    if check:
        _decode_obj(d, None, None)
    try:
        out = msgpack.packb(d, use_bin_type=True, default=_default)
    except (TypeError, ValueError, OverflowError) as e:
        raise ProtocolError("wrong_type", f"cannot encode {msg.KIND}: {e}") from None
    if len(out) > MAX_PAYLOAD:
        raise ProtocolError("oversized", f"{msg.KIND} encodes to {len(out)} bytes > {MAX_PAYLOAD}")
    return out
