"""The wire's message types (docs/protocol.md#3-messages-generated): one msgspec Struct per kind, the schema.

Each class is declared once, here: its fields with their types and constraints (``Annotated`` with
``msgspec.Meta``: ranges, patterns, lengths), and the rules that tie fields together (array shapes to the
row count, unique ids, finite numbers, lat/lon ranges) in its ``_validate``. :mod:`protocol.codec` decodes a
payload straight into these classes in one pass (msgspec checks the types and constraints while it parses
and calls ``__post_init__``, hence ``_validate``, on every object it builds) and encodes them back, in the
key order of schema 1. Objects built in Python are not validated (only decoded ones are, and what
``encode(..., check=True)`` produced). Every field is documented with its type and unit here and in
``docs/protocol.md``.

The envelope: ``kind`` is the msgspec tag of each class (``KIND``); the schema version ``v`` and the sim
id ``sim`` are declared as fields of every message so that decoding checks them in the same pass, but
they belong to the payload, not to the message: they stay unset on the objects (decoded ones too;
:func:`protocol.codec.decode_with_sim` returns the sim id, :func:`protocol.codec.encode` writes both).

Arrays: observations are ``float32``; the structured numeric columns of a :class:`Frame` are
``float64`` (lat/lon need the precision). Positions are geodetic WGS84: lat, lon in degrees, altitude in
metres above ground.
"""

from __future__ import annotations

import math
import re
import threading
from typing import Annotated, Any, ClassVar, Literal

import msgspec
import numpy as np
from msgspec import UNSET, Meta, UnsetType

from .features import NAMES as FEATURE_NAMES
from .features import OBS_DIM, is_obs_dim
from .keys import ID_PATTERN
from .reasons import MAX_AIRCRAFT, MAX_DEPTH, MAX_STR, MAX_WAYPOINTS, REASONS, ProtocolError
from .vocabulary import ACTION_NAMES, REWARD_TERMS, TERMINAL_STATES, TURN_DEG

SCHEMA_VERSION = 2
"""Version of the wire schema; every encoded message carries it as ``v``."""

N_ACTIONS = len(ACTION_NAMES)
ACTION_INDEX: dict[str, int] = {n: i for i, n in enumerate(ACTION_NAMES)}
TURN_LEFT_5, TURN_LEFT_1, HOLD_HEADING, TURN_RIGHT_1, TURN_RIGHT_5, NO_ACTION, USE_ROUTE = range(N_ACTIONS)
ACTION_TURN_DEG: tuple[float | None, ...] = (*(float(d) for d in TURN_DEG), None, None)
"""Heading change per decision step [deg] of each action (None: not a turn)."""

FLIGHT_MODES: tuple[str, ...] = ("route", "heading", "reroute")
"""``OwnshipState.mode``: following the planned route, flying a commanded heading, following a reroute."""

SIM_MODES: tuple[str, ...] = ("lockstep", "fast", "realtime")
"""``Clock.mode``: how the server paces its steps (see docs/protocol.md, "Stepping modes")."""

EVENT_KINDS: tuple[str, ...] = (
    "spawn",
    "terminal",
    "agent_switch",
    "fallback",
    "error",
    "reset",
    "claim",
    "release",
    "info",
    "stack",
)
"""``Event.kind``."""

N_REWARD_TERMS = len(REWARD_TERMS)
"""Columns of ``Outcome.terms``: the reward terms of docs/model.md#11-reward in the order of ``REWARD_TERMS`` (energy,
hazard, vertiport, population, step, action)."""

LatLon = tuple[float, float]
"""A waypoint: (lat [deg], lon [deg])."""

_INT_MAX = (1 << 63) - 1
Id = Annotated[str, Meta(pattern=rf"\A{ID_PATTERN}\Z")]
"""An aircraft, host or sim id (also a key chunk)."""
Text = Annotated[str, Meta(max_length=MAX_STR)]
"""Any other string."""
Count = Annotated[int, Meta(ge=0, le=_INT_MAX)]
"""A step number, a count (>= 0)."""
ActionIndex = Annotated[int, Meta(ge=0, le=N_ACTIONS - 1)]
"""An index into ACTION_NAMES."""
Waypoints = Annotated[list[LatLon], Meta(max_length=MAX_WAYPOINTS)]
Column = Annotated[list[Text], Meta(max_length=MAX_AIRCRAFT)]
"""One string per row of a columnar message."""


class _ArrayType(type):
    def __instancecheck__(cls, obj: Any) -> bool:  # what the decoder builds for these fields: plain arrays
        return isinstance(obj, np.ndarray)


class WireArray(metaclass=_ArrayType):
    """Annotation of a numeric array field; on the wire a map ``{dtype, shape, data}`` (``data`` the C-order
    little-endian elements). The subclasses name the element type; a field so annotated holds a
    ``numpy.ndarray`` (decoded ones are read-only)."""

    DTYPE: ClassVar[str] = ""


class F4Array(WireArray):
    DTYPE = "<f4"


class F8Array(WireArray):
    DTYPE = "<f8"


class I4Array(WireArray):
    DTYPE = "<i4"


ARRAY_DTYPES: dict[type, str] = {F4Array: "<f4", F8Array: "<f8", I4Array: "<i4"}

# decoding sets this (protocol.codec): only then do __post_init__ hooks validate
_decoding = threading.local()


def decoding() -> bool:
    """True while :mod:`protocol.codec` decodes in this thread (the ``__post_init__`` hooks validate)."""
    return getattr(_decoding, "on", False)


class _Absent(list):
    """The default of a field that the wire requires but Python may leave out: tells 'absent' from 'sent'."""


class _AbsentStr(str):
    """As :class:`_Absent`, for a string field."""


def _absent_str() -> str:
    return _AbsentStr("")


WIRE_REQUIRED_DEFAULTS = (_Absent, _absent_str)
"""Default factories of fields the wire requires although Python may leave them out."""


class Message(msgspec.Struct, kw_only=True, tag_field="kind"):
    """Base of the message kinds: the envelope fields (the tag ``kind`` is the class's ``KIND``)."""

    v: int | UnsetType = UNSET
    """Schema version, checked while decoding (encode writes SCHEMA_VERSION)."""
    sim: str | UnsetType = UNSET
    """Sim id, checked while decoding (encode writes its ``sim`` argument)."""

    def __post_init__(self) -> None:
        if getattr(_decoding, "on", False):
            self._validate()

    def _validate(self) -> None:  # the rules beyond the field types, raising ProtocolError
        pass


_ID_LIST_RE = re.compile(rf"(?:{ID_PATTERN}\n)*{ID_PATTERN}")
_FLIGHT_MODES = frozenset(FLIGHT_MODES)
_TERMINALS = frozenset(TERMINAL_STATES)


def _number(name: str, v: float, lo: float | None = None, hi: float | None = None) -> None:
    if not math.isfinite(v):
        raise ProtocolError("non_finite", f"field {name!r} is {v}", field=name)
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise ProtocolError("out_of_range", f"field {name!r}={v} outside [{lo}, {hi}]", field=name)


def _numbers(owner: str, names: tuple[str, ...], values: list[float], ranges: dict[str, tuple[float, float]]) -> None:
    """Finite floats (one sum decides the common case: a finite sum has finite terms), then the ranges."""
    if not math.isfinite(sum(values)):
        for name, v in zip(names, values, strict=True):
            _number(f"{owner}.{name}", v)
    for name, (lo, hi) in ranges.items():
        v = values[names.index(name)]
        if not lo <= v <= hi:
            raise ProtocolError("out_of_range", f"{owner}: field {name!r}={v} outside [{lo}, {hi}]", field=name)


def _waypoints(owner: str, name: str, pts: list) -> None:
    """Finite WGS84 points (one comparison each in the common case: NaN and inf fail it too)."""
    for i, (la, lo) in enumerate(pts):
        if not (-90.0 <= la <= 90.0 and -180.0 <= lo <= 180.0):
            if not (math.isfinite(la) and math.isfinite(lo)):
                raise ProtocolError("non_finite", f"{owner}: {name}[{i}] is ({la}, {lo})", field=name)
            raise ProtocolError("out_of_range", f"{owner}: {name}[{i}] ({la}, {lo}) is not a WGS84 point",
                                field=name)


def _shape(owner: str, name: str, arr: np.ndarray, shape: tuple[int, ...]) -> None:
    if arr.shape != shape:
        raise ProtocolError("wrong_type", f"{owner}: array {name!r} shape {list(arr.shape)}, expected {list(shape)}",
                            field=name)


def obs_width(arr: Any, lead: int) -> int:
    """The observation width an array of ``lead`` + 1 dims declares when a scenario can have it (41 + 3 per
    vertiport: 128 on nyc), else OBS_DIM, whose shape check then names the mismatch."""
    sh = arr.shape if isinstance(arr, np.ndarray) else np.shape(arr)
    if len(sh) == lead + 1 and sh[-1] != OBS_DIM and is_obs_dim(int(sh[-1])):
        return int(sh[-1])
    return OBS_DIM


def _ranges(owner: str, name: str, arr: np.ndarray, lo: float, hi: float) -> None:
    if arr.size and not (np.minimum.reduce(arr, axis=None) >= lo and np.maximum.reduce(arr, axis=None) <= hi):
        raise ProtocolError("out_of_range", f"{owner}: {name} outside [{lo}, {hi}]", field=name)


def _column(owner: str, name: str, col: list, n: int) -> None:
    if len(col) != n:
        raise ProtocolError("wrong_type", f"{owner}: {name} has {len(col)} items, acids has {n}", field=name)


def _acids(owner: str, acids: list[str]) -> None:
    """Valid, unique aircraft ids (one regular expression over them all)."""
    if acids:
        if _ID_LIST_RE.fullmatch("\n".join(acids)) is None:
            raise ProtocolError("wrong_type", f"{owner}: acids holds an invalid id", field="acids")
        if len(set(acids)) != len(acids):
            raise ProtocolError("out_of_range", f"{owner}: acids are not unique", field="acids")


def _free(v: Any, ctx: str, depth: int = 0) -> None:
    """A free-form value (Event.data, ControlRequest.args, ControlReply.data): msgpack basics, str keys,
    finite numbers, bounded nesting and sizes."""
    tv = type(v)
    if v is None or tv is bool or tv is int or tv is bytes:
        return
    if tv is str:
        if len(v) > MAX_STR:
            raise ProtocolError("oversized", f"{ctx} holds a string of {len(v)} characters > {MAX_STR}")
        return
    if tv is float:
        if not math.isfinite(v):
            raise ProtocolError("non_finite", f"{ctx} holds {v}")
        return
    if depth >= MAX_DEPTH:
        raise ProtocolError("oversized", f"{ctx} is nested deeper than {MAX_DEPTH}")
    if tv is dict:
        for k, x in v.items():
            if type(k) is not str:
                raise ProtocolError("wrong_type", f"{ctx} has a non-string key {k!r}")
            _free(x, f"{ctx}.{k}", depth + 1)
        return
    if tv is list or tv is tuple:
        for i, x in enumerate(v):
            _free(x, f"{ctx}[{i}]", depth + 1)
        return
    raise ProtocolError("wrong_type", f"{ctx} holds a {tv.__name__}")

__all__ = [
    "ACTION_INDEX",
    "ACTION_NAMES",
    "ACTION_TURN_DEG",
    "EVENT_KINDS",
    "FEATURE_NAMES",
    "FLIGHT_MODES",
    "HOLD_HEADING",
    "MESSAGE_TYPES",
    "N_ACTIONS",
    "NO_ACTION",
    "N_REWARD_TERMS",
    "OBS_DIM",
    "REWARD_TERMS",
    "SCHEMA_VERSION",
    "SIM_MODES",
    "TERMINAL_STATES",
    "TURN_LEFT_1",
    "TURN_LEFT_5",
    "TURN_RIGHT_1",
    "TURN_RIGHT_5",
    "USE_ROUTE",
    "Action",
    "ActionBatch",
    "Clock",
    "ControlReply",
    "ControlRequest",
    "ErrorReport",
    "Event",
    "Frame",
    "LatLon",
    "Outcome",
    "OwnshipState",
    "Reroute",
    "same",
]


class OwnshipState(Message, tag="state", eq=False):
    """The state of one aircraft at one decision step, published on ``<p>/<sim>/ac/<acid>/state``."""

    KIND: ClassVar[str] = "state"
    WIRE: ClassVar[tuple[str, ...]] = ("acid", "flight", "step", "t", "obs", "lat", "lon", "p_casualty", "type",
                                       "origin", "destination", "target", "mode", "route", "owner", "alt_m",
                                       "heading_deg", "tas_mps", "gs_mps", "energy_kwh", "energy_rate_kw")
    """The order of the keys on the wire (schema 1's)."""
    OMIT_NONE: ClassVar[bool] = True
    """Optional fields that are None are left out of the payload (schema 1's rule for this kind)."""

    acid: Id
    """Aircraft id (callsign, e.g. ``AC007``); also the key chunk. Pattern ``[A-Za-z0-9_.-]+``."""
    flight: Text
    """Flight id: one leg of one aircraft (e.g. ``AC007.3``)."""
    step: Count
    """Decision step number k (>= 0) this state belongs to; actions answering it carry the same k."""
    t: float
    """Sim time [s] since the episode window opened."""
    obs: F4Array
    """Observation s_t, float32, shape (D,), raw units, order of ``protocol.features.NAMES``: D = 128 on
    nyc, 41 + 3 per vertiport of the sim's scenario (its ``info`` reply gives ``obs_dim``, ``feature_names``)."""
    lat: float
    """Latitude [deg], WGS84, in [-90, 90]."""
    lon: float
    """Longitude [deg], WGS84, in [-180, 180]."""
    alt_m: float
    """Altitude [m] above ground."""
    heading_deg: float
    """True heading [deg], [0, 360)."""
    tas_mps: float
    """Horizontal true airspeed [m/s]."""
    gs_mps: float
    """Ground speed [m/s] (TAS + wind)."""
    energy_kwh: float
    """Remaining battery energy E [kWh] (>= 0)."""
    energy_rate_kw: float
    """Energy rate Ė [kW] (>= 0); E / Ė * 3600 is the remaining flight time [s]."""
    p_casualty: float
    """P_c [1], in [0, 1]: probability of at least one ground casualty if the aircraft fell now."""
    type: Text
    """Vehicle type, ``UAM-A`` .. ``UAM-D``."""
    origin: Text
    """Departure vertiport id."""
    destination: Text
    """Planned destination vertiport id."""
    target: Text
    """Vertiport id the aircraft is flying to now (differs from ``destination`` after a reroute)."""
    mode: Literal["route", "heading", "reroute"]
    """Guidance mode: ``route`` | ``heading`` | ``reroute``."""
    route: Waypoints = msgspec.field(default_factory=_Absent)
    """Remaining waypoints [(lat, lon) deg], the next one first; the last is the target vertiport."""
    owner: Id | None = None
    """Id of the agent host that controls the aircraft at this step (its actions are the ones applied), or
    None: no host (the server's fallback flies it)."""

    _FLOATS: ClassVar[tuple[str, ...]] = ("t", "lat", "lon", "p_casualty", "alt_m", "heading_deg", "tas_mps",
                                          "gs_mps", "energy_kwh", "energy_rate_kw")

    def _validate(self) -> None:
        if type(self.route) is _Absent:
            raise ProtocolError("missing_field", "state: field 'route' is missing", field="route")
        names = self._FLOATS
        _numbers("state", names, [getattr(self, k) for k in names],
                 {"t": (0.0, math.inf), "lat": (-90.0, 90.0), "lon": (-180.0, 180.0), "p_casualty": (0.0, 1.0)})
        _shape("state", "obs", self.obs, (obs_width(self.obs, 0),))
        _waypoints("state", "route", self.route)


class Frame(Message, tag="frame", eq=False):
    """All aircraft states of one step in one message (the fast path), published on ``<p>/<sim>/frame``.

    Columnar: row i of every column belongs to ``acids[i]``. Decoded arrays are read-only views on the
    payload (copy before writing). Routes are flattened: aircraft i's remaining waypoints are the
    ``route_len[i]`` rows of ``route_latlon`` starting at ``sum(route_len[:i])``; both are None when the
    frame was sent without routes.
    """

    KIND: ClassVar[str] = "frame"
    WIRE: ClassVar[tuple[str, ...]] = ("step", "t", "acids", "obs", "modes", "lat", "lon", "alt_m", "heading_deg",
                                       "tas_mps", "gs_mps", "energy_kwh", "energy_rate_kw", "p_casualty",
                                       "flights", "types", "origins", "destinations", "targets", "route_len",
                                       "route_latlon", "owners", "episode")
    """The order of the keys on the wire (schema 1's)."""
    OMIT_NONE: ClassVar[bool] = True
    """Optional fields that are None are left out of the payload (schema 1's rule for this kind)."""

    step: Count
    """Decision step number k (>= 0)."""
    t: float
    """Sim time [s]."""
    acids: Column
    """Aircraft ids, N of them, unique."""
    flights: Column
    """Flight ids, (N,)."""
    obs: F4Array
    """Observations, float32, shape (N, D), D = the sim's ``obs_dim`` (128 on nyc)."""
    lat: F8Array
    """Latitude [deg], float64 (N,)."""
    lon: F8Array
    """Longitude [deg], float64 (N,)."""
    alt_m: F8Array
    """Altitude [m] above ground, float64 (N,)."""
    heading_deg: F8Array
    """True heading [deg], float64 (N,)."""
    tas_mps: F8Array
    """Horizontal true airspeed [m/s], float64 (N,)."""
    gs_mps: F8Array
    """Ground speed [m/s], float64 (N,)."""
    energy_kwh: F8Array
    """Remaining energy [kWh], float64 (N,)."""
    energy_rate_kw: F8Array
    """Energy rate [kW], float64 (N,)."""
    p_casualty: F8Array
    """P_c [1], float64 (N,)."""
    types: Column
    """Vehicle types, (N,)."""
    origins: Column
    """Departure vertiport ids, (N,)."""
    destinations: Column
    """Destination vertiport ids, (N,)."""
    targets: Column
    """Current target vertiport ids, (N,)."""
    modes: Column
    """Guidance modes, (N,)."""
    route_len: I4Array | None = None
    """Number of remaining waypoints per aircraft, int32 (N,), or None (routes omitted)."""
    route_latlon: F8Array | None = None
    """All remaining waypoints, float64 (sum(route_len), 2) as (lat, lon) [deg], or None."""
    owners: Column | None = None
    """Host id controlling each row at this step ("" for none: the fallback flies it), (N,), or None."""
    episode: Count | None = None
    """Episode number of the server (1 for its first episode, +1 at every reset), or None. It tells a new
    episode's frames from late ones of the old when both are at step 0 (frames of different keys may be
    delivered out of order with the ``reset`` event)."""

    _COLUMNS: ClassVar[tuple[str, ...]] = ("lat", "lon", "alt_m", "heading_deg", "tas_mps", "gs_mps", "energy_kwh",
                                            "energy_rate_kw", "p_casualty")
    _STRINGS: ClassVar[tuple[str, ...]] = ("flights", "types", "origins", "destinations", "targets", "modes")

    def _validate(self) -> None:
        c = "frame"
        _acids(c, self.acids)
        n = len(self.acids)
        _number("frame.t", self.t, 0.0)
        for k in self._COLUMNS:
            _shape(c, k, getattr(self, k), (n,))
        _ranges(c, "lat", self.lat, -90.0, 90.0)
        _ranges(c, "lon", self.lon, -180.0, 180.0)
        _ranges(c, "p_casualty", self.p_casualty, 0.0, 1.0)
        for k in self._STRINGS:
            _column(c, k, getattr(self, k), n)
        if not _FLIGHT_MODES.issuperset(self.modes):
            raise ProtocolError("out_of_range", f"{c}: modes must be in {FLIGHT_MODES}", field="modes")
        if (self.route_len is None) != (self.route_latlon is None):
            raise ProtocolError("missing_field", f"{c}: route_len and route_latlon go together", field="route_len")
        if self.route_len is not None:
            rl = self.route_len
            _shape(c, "route_len", rl, (n,))
            if n and rl.min() < 0:
                raise ProtocolError("out_of_range", f"{c}: route_len holds a negative count", field="route_len")
            if n and rl.max() > MAX_WAYPOINTS:
                raise ProtocolError("oversized", f"{c}: a route has more than {MAX_WAYPOINTS} waypoints",
                                    field="route_len")
            total = int(rl.sum(dtype=np.int64))
            _shape(c, "route_latlon", self.route_latlon, (total, 2))
            if total:
                _ranges(c, "route_latlon lat", self.route_latlon[:, 0], -90.0, 90.0)
                _ranges(c, "route_latlon lon", self.route_latlon[:, 1], -180.0, 180.0)
        if self.owners is not None:
            _column(c, "owners", self.owners, n)
            named = [o for o in self.owners if o]
            if named and _ID_LIST_RE.fullmatch("\n".join(named)) is None:
                raise ProtocolError("wrong_type", f"{c}: owners holds an invalid host id", field="owners")
        _shape(c, "obs", self.obs, (n, obs_width(self.obs, 1)))

    def __len__(self) -> int:
        return len(self.acids)

    def index(self, acid: str) -> int:
        """Row of aircraft ``acid`` (ValueError if absent)."""
        return self.acids.index(acid)

    def route(self, i: int) -> list[LatLon]:
        """Remaining waypoints of row ``i`` as a list of (lat, lon); [] when routes were omitted."""
        if self.route_len is None or self.route_latlon is None:
            return []
        start = int(np.sum(self.route_len[:i]))
        pts = self.route_latlon[start : start + int(self.route_len[i])]
        return [(float(a), float(b)) for a, b in pts.tolist()]

    def state(self, i: int) -> OwnshipState:
        """Row ``i`` as an :class:`OwnshipState`."""
        return OwnshipState(
            acid=self.acids[i],
            flight=self.flights[i],
            step=self.step,
            t=self.t,
            obs=self.obs[i],
            lat=float(self.lat[i]),
            lon=float(self.lon[i]),
            alt_m=float(self.alt_m[i]),
            heading_deg=float(self.heading_deg[i]),
            tas_mps=float(self.tas_mps[i]),
            gs_mps=float(self.gs_mps[i]),
            energy_kwh=float(self.energy_kwh[i]),
            energy_rate_kw=float(self.energy_rate_kw[i]),
            p_casualty=float(self.p_casualty[i]),
            type=self.types[i],
            origin=self.origins[i],
            destination=self.destinations[i],
            target=self.targets[i],
            mode=self.modes[i],
            route=self.route(i),
            owner=(self.owners[i] or None) if self.owners is not None else None,
        )

    def states(self) -> list[OwnshipState]:
        """Every row as an :class:`OwnshipState`."""
        return [self.state(i) for i in range(len(self))]

    @classmethod
    def from_states(cls, step: int, t: float, states: list[OwnshipState], *, routes: bool = True) -> Frame:
        """Stack per-aircraft states of one step into a frame (their own step/t are not checked)."""
        n = len(states)

        def col(name: str) -> np.ndarray:
            return np.fromiter((getattr(s, name) for s in states), dtype=np.float64, count=n)

        if n:
            obs = np.stack([np.asarray(s.obs, dtype=np.float32) for s in states])
        else:
            obs = np.zeros((0, OBS_DIM), dtype=np.float32)
        route_len = route_latlon = None
        if routes:
            route_len = np.array([len(s.route) for s in states], dtype=np.int32)
            pts = [p for s in states for p in s.route]
            route_latlon = np.array(pts, dtype=np.float64).reshape(len(pts), 2)
        return cls(
            step=step,
            t=t,
            acids=[s.acid for s in states],
            flights=[s.flight for s in states],
            obs=obs,
            lat=col("lat"),
            lon=col("lon"),
            alt_m=col("alt_m"),
            heading_deg=col("heading_deg"),
            tas_mps=col("tas_mps"),
            gs_mps=col("gs_mps"),
            energy_kwh=col("energy_kwh"),
            energy_rate_kw=col("energy_rate_kw"),
            p_casualty=col("p_casualty"),
            types=[s.type for s in states],
            origins=[s.origin for s in states],
            destinations=[s.destination for s in states],
            targets=[s.target for s in states],
            modes=[s.mode for s in states],
            route_len=route_len,
            route_latlon=route_latlon,
            owners=[s.owner or "" for s in states] if any(s.owner for s in states) else None,
        )


class Outcome(Message, tag="outcome", eq=False):
    """What one decision step did to the aircraft that flew during it, published on ``<p>/<sim>/outcome``
    right after the server advanced from step ``step`` to ``step + 1`` (only while someone subscribes).

    Columnar like a :class:`Frame`: row i of every column belongs to ``acids[i]``. ``final_obs`` has one
    row per aircraft whose flight ended in the step (``terminals[i] != ""``), in row order.
    """

    KIND: ClassVar[str] = "outcome"

    step: Count
    """Decision step k that was flown: the actions answering the frame of step k were applied during it."""
    t: float
    """Sim time [s] at the end of the step (the ``t`` of the frame of step k + 1)."""
    episode: Count
    """Episode number of the server, as in the frames of the episode (1 for its first episode, +1 at every
    reset)."""
    acids: Column
    """Aircraft that flew during step k, N of them, unique, in slot order (the rows of the frame of step k,
    unless a stack command added or deleted aircraft in between)."""
    flights: Column
    """Flight id of each row during step k, (N,); a flight that ended in the step keeps its id here."""
    reward: F8Array
    """Reward of each row for step k [1], float64 (N,): the sum of its ``terms`` row."""
    terms: F8Array
    """Reward terms [1], float64 (N, 6), columns in the order of REWARD_TERMS: energy, hazard, vertiport,
    population, step, action."""
    terminals: Column
    """Terminal state each row reached during step k (one of TERMINAL_STATES), or "" (still flying), (N,)."""
    final_obs: F4Array
    """Final observation of each row whose flight ended (``terminals[i] != ""``), in row order, float32
    (M, D), raw units: its last state, to bootstrap a truncated return."""
    done: bool
    """True when the episode window closed with this step (no frame of step k + 1 follows)."""

    def __len__(self) -> int:
        return len(self.acids)

    def ended(self) -> list[int]:
        """Rows whose flight ended in the step (the rows of ``final_obs``, in order)."""
        return [i for i, s in enumerate(self.terminals) if s]

    def _validate(self) -> None:
        c = "outcome"
        _acids(c, self.acids)
        n = len(self.acids)
        _number("outcome.t", self.t, 0.0)
        _column(c, "flights", self.flights, n)
        _column(c, "terminals", self.terminals, n)
        ended = 0
        for x in self.terminals:
            if x:
                if x not in _TERMINALS:
                    raise ProtocolError("out_of_range", f"{c}: terminal state {x!r} not one of {sorted(_TERMINALS)}",
                                        field="terminals")
                ended += 1
        _shape(c, "reward", self.reward, (n,))
        _shape(c, "terms", self.terms, (n, N_REWARD_TERMS))
        _shape(c, "final_obs", self.final_obs, (ended, obs_width(self.final_obs, 1)))


class Reroute(msgspec.Struct):
    """A reroute order (what the heuristic issues): fly to ``vertiport`` along ``waypoints``."""

    vertiport: Text
    """Id of the new target vertiport (must be a vertiport of the scenario)."""
    waypoints: Waypoints | None = []
    """Waypoints [(lat, lon) deg] to fly through in order, ending at (or near) the vertiport; may be []
    (fly straight to the vertiport)."""

    def __post_init__(self) -> None:
        if getattr(_decoding, "on", False):
            if self.waypoints is None:
                self.waypoints = []
            _waypoints("reroute", "waypoints", self.waypoints)


class Action(Message, tag="action"):
    """One aircraft's action for one step, published on ``<p>/<sim>/host/<host>/ac/<acid>/action``
    (or inside an :class:`ActionBatch`)."""

    KIND: ClassVar[str] = "action"
    WIRE: ClassVar[tuple[str, ...]] = ("acid", "step", "t", "action", "reroute", "host")
    """The order of the keys on the wire (schema 1's)."""

    acid: Id
    """Aircraft id the action is for."""
    step: Count
    """The step k of the state this action answers; the server applies it to step k only."""
    action: ActionIndex | None = None
    """Discrete action index 0..6 (see ACTION_NAMES), or None: no discrete action this step."""
    reroute: Reroute | None = None
    """Optional reroute order; applied before ``action`` when both are given."""
    host: Id = msgspec.field(default_factory=_absent_str)
    """Id of the agent host that sends it: must be the host of the key it travels on (ownership is checked
    against that host's claim)."""
    t: float | None = None
    """Sim time [s] of the state it answers (informational), or None."""

    def _validate(self) -> None:
        if type(self.host) is _AbsentStr:
            raise ProtocolError("missing_field", "action: field 'host' is missing", field="host")
        if self.t is not None:
            _number("action.t", self.t, 0.0)


class BatchItem(msgspec.Struct):
    """One action inside an :class:`ActionBatch` on the wire (the batch carries its step, host and t); the
    decoder turns each into an :class:`Action`."""

    acid: Id
    """Aircraft id the action is for."""
    action: ActionIndex | None = None
    """Discrete action index 0..6, or None."""
    reroute: Reroute | None = None
    """Optional reroute order."""


class ActionBatch(Message, tag="actions"):
    """All actions of one agent host for one step, published on ``<p>/<sim>/host/<host>/actions``.

    Every action in ``actions`` shares the batch's ``step`` and ``host``: the codec writes them once and
    fills them in on decode (encoding an inner action with another step or host is an error). On the wire
    each action is a :class:`BatchItem` map; decoded, each is an :class:`Action`.
    """

    KIND: ClassVar[str] = "actions"
    WIRE: ClassVar[tuple[str, ...]] = ("host", "step", "t", "actions")
    """The order of the keys on the wire (schema 1's)."""

    host: Id
    """Id of the sending agent host: must be the host of the key it travels on."""
    step: Count
    """Step k the actions answer."""
    actions: Annotated[list[BatchItem], Meta(max_length=MAX_AIRCRAFT)] = msgspec.field(default_factory=_Absent)
    """The actions, at most one per aircraft."""
    t: float | None = None
    """Sim time [s] of step k (informational), or None."""

    def _validate(self) -> None:
        if type(self.actions) is _Absent:
            raise ProtocolError("missing_field", "actions: field 'actions' is missing", field="actions")
        t = self.t
        if t is not None:
            _number("actions.t", t, 0.0)
        step, host = self.step, self.host
        _decoding.on = False  # the items are checked already: build the Actions without checking again
        try:
            self.actions = [Action(a.acid, step, a.action, a.reroute, host, t) for a in self.actions]
        finally:
            _decoding.on = True


class Event(Message, tag="event"):
    """Something that happened in the sim, published on ``<p>/<sim>/events`` (by the server) or on
    ``<p>/<sim>/host/<host>/events`` (by an agent host: ``agent_switch``)."""

    KIND: ClassVar[str] = "event"

    kind: Literal[EVENT_KINDS] = msgspec.field(name="event")
    """One of EVENT_KINDS (on the wire as ``event``)."""
    step: Count
    """Step number when it happened."""
    t: float
    """Sim time [s] when it happened."""
    acid: Id | None = None
    """Aircraft concerned, if any."""
    data: dict[str, Any] | None = {}
    """Details (msgpack-able, string keys, finite numbers); see docs/protocol.md for each kind."""

    def _validate(self) -> None:
        _number("event.t", self.t, 0.0)
        if self.data is None:
            self.data = {}
        _free(self.data, "event.data")


class Clock(Message, tag="clock"):
    """The server's clock, published on ``<p>/<sim>/clock`` once per step (and on every pause/resume)."""

    KIND: ClassVar[str] = "clock"

    step: Count
    """Current step number."""
    t: float
    """Current sim time [s]."""
    mode: Literal[SIM_MODES]
    """Stepping mode: ``lockstep`` | ``fast`` | ``realtime``."""
    paused: bool
    """True while the server holds (HOLD / ``pause``)."""
    airborne: Count
    """Number of aircraft airborne now."""
    wall_time: float
    """Server wall-clock time [s since the Unix epoch] when the message was made."""

    def _validate(self) -> None:
        _number("clock.t", self.t, 0.0)
        _number("clock.wall_time", self.wall_time, 0.0)


class ControlRequest(Message, tag="ctl_request"):
    """A control query payload, sent with ``get`` to ``<p>/<sim>/ctl/<verb>`` (or a host's swap key)."""

    KIND: ClassVar[str] = "ctl_request"

    verb: Id
    """The verb; must equal the last chunk of the key the query is sent to."""
    args: dict[str, Any] | None = {}
    """Arguments of the verb (see docs/protocol.md, "Control queryables")."""

    def _validate(self) -> None:
        if self.args is None:
            self.args = {}
        _free(self.args, "ctl_request.args")


class ControlReply(Message, tag="ctl_reply"):
    """The reply to a :class:`ControlRequest`."""

    KIND: ClassVar[str] = "ctl_reply"

    ok: bool
    """True when the request was carried out."""
    error: Text | None = None
    """Why not, when ``ok`` is false (one line)."""
    data: dict[str, Any] | None = {}
    """Result of the verb."""
    step: Count | None = None
    """Server step after the request, or None."""
    t: float | None = None
    """Server sim time [s] after the request, or None."""

    def _validate(self) -> None:
        if self.data is None:
            self.data = {}
        _free(self.data, "ctl_reply.data")
        if self.t is not None:
            _number("ctl_reply.t", self.t, 0.0)


class ErrorReport(Message, tag="error"):
    """A rejected message, published by the receiver on ``<p>/<sim>/errors``."""

    KIND: ClassVar[str] = "error"

    reason: Literal[REASONS]
    """One of ``protocol.validation.REASONS``."""
    key: Text
    """Key expression the rejected message arrived on ("" if unknown)."""
    count: Count
    """Rejections with this reason so far (this one included)."""
    detail: Text | None = ""
    """Human-readable detail (one line)."""
    step: Count | None = None
    """Receiver's step when it rejected the message, or None."""
    t: float | None = None
    """Receiver's sim time [s] then, or None."""

    def _validate(self) -> None:
        if self.detail is None:
            self.detail = ""
        if self.t is not None:
            _number("error.t", self.t, 0.0)


MESSAGE_TYPES: dict[str, type] = {
    c.KIND: c
    for c in (OwnshipState, Frame, Action, ActionBatch, Event, Clock, ControlRequest, ControlReply, ErrorReport,
              Outcome)
}
"""Wire ``kind`` string -> message class."""


def _same_value(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        if a is None or b is None:
            return a is b
        a, b = np.asarray(a), np.asarray(b)
        return a.shape == b.shape and bool(np.array_equal(a, b))
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same_value(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, msgspec.Struct) and isinstance(b, msgspec.Struct):
        return same(a, b)
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same_value(a[k], b[k]) for k in a)
    return bool(a == b)


def fields_of(msg: Any) -> tuple[str, ...]:
    """The fields of a message (or Reroute) object, without the envelope (``v``, ``sim``)."""
    return tuple(f for f in type(msg).__struct_fields__ if f not in ("v", "sim"))


def same(a: Any, b: Any) -> bool:
    """Field-by-field equality of two messages (arrays compared by value, tuples equal to lists; the envelope
    fields ``v`` and ``sim`` are not compared)."""
    if type(a) is not type(b):
        return False
    return all(_same_value(getattr(a, f), getattr(b, f)) for f in fields_of(a))
