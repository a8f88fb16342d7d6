"""The message types of the aamcm wire (docs/protocol.md#3-messages-generated): plain dataclasses, one per message kind.

These classes carry no wire details; :mod:`protocol.codec` turns them into msgpack maps and back and
:mod:`protocol.validation` checks them. Every field is documented with its type and unit here and in
``docs/protocol.md``. The sim id, the schema version and the message kind are envelope fields added by
:func:`protocol.codec.encode`; they are not stored on the objects.

Arrays: observations are ``float32``; the structured numeric columns of a :class:`Frame` are
``float64`` (lat/lon need the precision). Positions are geodetic WGS84: lat, lon in degrees, altitude in
metres above ground.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, ClassVar

import numpy as np

# the MDP's vocabulary is declared once, in the core; the wire documents and validates it
from sim_server.core.actions import ACTION_NAMES, TURN_DEG
from sim_server.core.features import NAMES as FEATURE_NAMES
from sim_server.core.features import OBS_DIM
from sim_server.core.reward_terms import REWARD_TERMS
from sim_server.core.terminal import TERMINAL_STATES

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


@dataclass(slots=True, eq=False)
class OwnshipState:
    """The state of one aircraft at one decision step, published on ``<p>/<sim>/ac/<acid>/state``."""

    KIND: ClassVar[str] = "state"

    acid: str
    """Aircraft id (callsign, e.g. ``AC007``); also the key chunk. Pattern ``[A-Za-z0-9_.-]+``."""
    flight: str
    """Flight id: one leg of one aircraft (e.g. ``AC007.3``)."""
    step: int
    """Decision step number k (>= 0) this state belongs to; actions answering it carry the same k."""
    t: float
    """Sim time [s] since the episode window opened."""
    obs: np.ndarray
    """Observation s_t, float32, shape (D,), raw units, order of ``sim_server.core.features.NAMES``: D = 128 on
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
    type: str
    """Vehicle type, ``UAM-A`` .. ``UAM-D``."""
    origin: str
    """Departure vertiport id."""
    destination: str
    """Planned destination vertiport id."""
    target: str
    """Vertiport id the aircraft is flying to now (differs from ``destination`` after a reroute)."""
    mode: str
    """Guidance mode: ``route`` | ``heading`` | ``reroute``."""
    route: list[LatLon] = field(default_factory=list)
    """Remaining waypoints [(lat, lon) deg], the next one first; the last is the target vertiport."""
    owner: str | None = None
    """Id of the agent host that controls the aircraft at this step (its actions are the ones applied), or
    None: no host (the server's fallback flies it)."""


@dataclass(slots=True, eq=False)
class Frame:
    """All aircraft states of one step in one message (the fast path), published on ``<p>/<sim>/frame``.

    Columnar: row i of every column belongs to ``acids[i]``. Decoded arrays are read-only views on the
    payload (copy before writing). Routes are flattened: aircraft i's remaining waypoints are the
    ``route_len[i]`` rows of ``route_latlon`` starting at ``sum(route_len[:i])``; both are None when the
    frame was sent without routes.
    """

    KIND: ClassVar[str] = "frame"

    step: int
    """Decision step number k (>= 0)."""
    t: float
    """Sim time [s]."""
    acids: list[str]
    """Aircraft ids, N of them, unique."""
    flights: list[str]
    """Flight ids, (N,)."""
    obs: np.ndarray
    """Observations, float32, shape (N, D), D = the sim's ``obs_dim`` (128 on nyc)."""
    lat: np.ndarray
    """Latitude [deg], float64 (N,)."""
    lon: np.ndarray
    """Longitude [deg], float64 (N,)."""
    alt_m: np.ndarray
    """Altitude [m] above ground, float64 (N,)."""
    heading_deg: np.ndarray
    """True heading [deg], float64 (N,)."""
    tas_mps: np.ndarray
    """Horizontal true airspeed [m/s], float64 (N,)."""
    gs_mps: np.ndarray
    """Ground speed [m/s], float64 (N,)."""
    energy_kwh: np.ndarray
    """Remaining energy [kWh], float64 (N,)."""
    energy_rate_kw: np.ndarray
    """Energy rate [kW], float64 (N,)."""
    p_casualty: np.ndarray
    """P_c [1], float64 (N,)."""
    types: list[str]
    """Vehicle types, (N,)."""
    origins: list[str]
    """Departure vertiport ids, (N,)."""
    destinations: list[str]
    """Destination vertiport ids, (N,)."""
    targets: list[str]
    """Current target vertiport ids, (N,)."""
    modes: list[str]
    """Guidance modes, (N,)."""
    route_len: np.ndarray | None = None
    """Number of remaining waypoints per aircraft, int32 (N,), or None (routes omitted)."""
    route_latlon: np.ndarray | None = None
    """All remaining waypoints, float64 (sum(route_len), 2) as (lat, lon) [deg], or None."""
    owners: list[str] | None = None
    """Host id controlling each row at this step ("" for none: the fallback flies it), (N,), or None."""
    episode: int | None = None
    """Episode number of the server (1 for its first episode, +1 at every reset), or None. It tells a new
    episode's frames from late ones of the old when both are at step 0 (frames of different keys may be
    delivered out of order with the ``reset`` event)."""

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


@dataclass(slots=True, eq=False)
class Outcome:
    """What one decision step did to the aircraft that flew during it, published on ``<p>/<sim>/outcome``
    right after the server advanced from step ``step`` to ``step + 1`` (only while someone subscribes).

    Columnar like a :class:`Frame`: row i of every column belongs to ``acids[i]``. ``final_obs`` has one
    row per aircraft whose flight ended in the step (``terminals[i] != ""``), in row order.
    """

    KIND: ClassVar[str] = "outcome"

    step: int
    """Decision step k that was flown: the actions answering the frame of step k were applied during it."""
    t: float
    """Sim time [s] at the end of the step (the ``t`` of the frame of step k + 1)."""
    episode: int
    """Episode number of the server, as in the frames of the episode (1 for its first episode, +1 at every
    reset)."""
    acids: list[str]
    """Aircraft that flew during step k, N of them, unique, in slot order (the rows of the frame of step k,
    unless a stack command added or deleted aircraft in between)."""
    flights: list[str]
    """Flight id of each row during step k, (N,); a flight that ended in the step keeps its id here."""
    reward: np.ndarray
    """Reward of each row for step k [1], float64 (N,): the sum of its ``terms`` row."""
    terms: np.ndarray
    """Reward terms [1], float64 (N, 6), columns in the order of REWARD_TERMS: energy, hazard, vertiport,
    population, step, action."""
    terminals: list[str]
    """Terminal state each row reached during step k (one of TERMINAL_STATES), or "" (still flying), (N,)."""
    final_obs: np.ndarray
    """Final observation of each row whose flight ended (``terminals[i] != ""``), in row order, float32
    (M, D), raw units: its last state, to bootstrap a truncated return."""
    done: bool
    """True when the episode window closed with this step (no frame of step k + 1 follows)."""

    def __len__(self) -> int:
        return len(self.acids)

    def ended(self) -> list[int]:
        """Rows whose flight ended in the step (the rows of ``final_obs``, in order)."""
        return [i for i, s in enumerate(self.terminals) if s]


@dataclass(slots=True, eq=True)
class Reroute:
    """A reroute order (what the heuristic issues): fly to ``vertiport`` along ``waypoints``."""

    vertiport: str
    """Id of the new target vertiport (must be a vertiport of the scenario)."""
    waypoints: list[LatLon] = field(default_factory=list)
    """Waypoints [(lat, lon) deg] to fly through in order, ending at (or near) the vertiport; may be []
    (fly straight to the vertiport)."""


@dataclass(slots=True, eq=True)
class Action:
    """One aircraft's action for one step, published on ``<p>/<sim>/host/<host>/ac/<acid>/action``
    (or inside an :class:`ActionBatch`)."""

    KIND: ClassVar[str] = "action"

    acid: str
    """Aircraft id the action is for."""
    step: int
    """The step k of the state this action answers; the server applies it to step k only."""
    action: int | None = None
    """Discrete action index 0..6 (see ACTION_NAMES), or None: no discrete action this step."""
    reroute: Reroute | None = None
    """Optional reroute order; applied before ``action`` when both are given."""
    host: str = ""
    """Id of the agent host that sends it: must be the host of the key it travels on (ownership is checked
    against that host's claim)."""
    t: float | None = None
    """Sim time [s] of the state it answers (informational), or None."""


@dataclass(slots=True, eq=True)
class ActionBatch:
    """All actions of one agent host for one step, published on ``<p>/<sim>/host/<host>/actions``.

    Every action in ``actions`` shares the batch's ``step`` and ``host``: the codec writes them once and
    fills them in on decode (encoding an inner action with another step or host is an error).
    """

    KIND: ClassVar[str] = "actions"

    host: str
    """Id of the sending agent host: must be the host of the key it travels on."""
    step: int
    """Step k the actions answer."""
    actions: list[Action] = field(default_factory=list)
    """The actions, at most one per aircraft."""
    t: float | None = None
    """Sim time [s] of step k (informational), or None."""


@dataclass(slots=True, eq=True)
class Event:
    """Something that happened in the sim, published on ``<p>/<sim>/events`` (by the server) or on
    ``<p>/<sim>/host/<host>/events`` (by an agent host: ``agent_switch``)."""

    KIND: ClassVar[str] = "event"

    kind: str
    """One of EVENT_KINDS (on the wire as ``event``)."""
    step: int
    """Step number when it happened."""
    t: float
    """Sim time [s] when it happened."""
    acid: str | None = None
    """Aircraft concerned, if any."""
    data: dict[str, Any] = field(default_factory=dict)
    """Details (msgpack-able, string keys, finite numbers); see docs/protocol.md for each kind."""


@dataclass(slots=True, eq=True)
class Clock:
    """The server's clock, published on ``<p>/<sim>/clock`` once per step (and on every pause/resume)."""

    KIND: ClassVar[str] = "clock"

    step: int
    """Current step number."""
    t: float
    """Current sim time [s]."""
    mode: str
    """Stepping mode: ``lockstep`` | ``fast`` | ``realtime``."""
    paused: bool
    """True while the server holds (HOLD / ``pause``)."""
    airborne: int
    """Number of aircraft airborne now."""
    wall_time: float
    """Server wall-clock time [s since the Unix epoch] when the message was made."""


@dataclass(slots=True, eq=True)
class ControlRequest:
    """A control query payload, sent with ``get`` to ``<p>/<sim>/ctl/<verb>`` (or a host's swap key)."""

    KIND: ClassVar[str] = "ctl_request"

    verb: str
    """The verb; must equal the last chunk of the key the query is sent to."""
    args: dict[str, Any] = field(default_factory=dict)
    """Arguments of the verb (see docs/protocol.md, "Control queryables")."""


@dataclass(slots=True, eq=True)
class ControlReply:
    """The reply to a :class:`ControlRequest`."""

    KIND: ClassVar[str] = "ctl_reply"

    ok: bool
    """True when the request was carried out."""
    error: str | None = None
    """Why not, when ``ok`` is false (one line)."""
    data: dict[str, Any] = field(default_factory=dict)
    """Result of the verb."""
    step: int | None = None
    """Server step after the request, or None."""
    t: float | None = None
    """Server sim time [s] after the request, or None."""


@dataclass(slots=True, eq=True)
class ErrorReport:
    """A rejected message, published by the receiver on ``<p>/<sim>/errors``."""

    KIND: ClassVar[str] = "error"

    reason: str
    """One of ``protocol.validation.REASONS``."""
    key: str
    """Key expression the rejected message arrived on ("" if unknown)."""
    count: int
    """Rejections with this reason so far (this one included)."""
    detail: str = ""
    """Human-readable detail (one line)."""
    step: int | None = None
    """Receiver's step when it rejected the message, or None."""
    t: float | None = None
    """Receiver's sim time [s] then, or None."""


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
    if hasattr(a, "__dataclass_fields__") and hasattr(b, "__dataclass_fields__"):
        return same(a, b)
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same_value(a[k], b[k]) for k in a)
    return bool(a == b)


def same(a: Any, b: Any) -> bool:
    """Field-by-field equality of two messages (arrays compared by value, tuples equal to lists)."""
    if type(a) is not type(b):
        return False
    return all(_same_value(getattr(a, f.name), getattr(b, f.name)) for f in fields(a))
