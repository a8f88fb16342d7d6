"""Validation of the aamcm wire: the rejection reasons, ``ProtocolError``, semantic checks and counting.

Two layers:

* structural checks, done by :func:`protocol.codec.decode` (and :func:`~protocol.codec.encode`): bytes,
  msgpack, schema version, kind, field presence and types, finiteness, fixed ranges (action 0..6,
  lat/lon), sizes. They need no sim state.
* semantic checks against the receiver's state, done here by :func:`check_action` /
  :func:`check_batch` / :func:`check_request`: unknown aircraft, stale or future step, ownership,
  vertiport ids.

Every failure is a :class:`ProtocolError` whose ``reason`` is one of :data:`REASONS`. A receiver
counts them with :class:`ErrorCounter` and reports them on the ``errors`` key; it never dies of a
message.
"""

from __future__ import annotations

import math
import numbers
from collections import Counter
from collections.abc import Callable, Container, Iterable, Mapping
from typing import Any

from . import messages as _m
from .keys import HOST_VERBS, VERBS, is_id
from .reasons import (  # noqa: F401  (re-exported: validation is the public home of these names)
    MAX_AIRCRAFT,
    MAX_DEPTH,
    MAX_ITEMS,
    MAX_PAYLOAD,
    MAX_STR,
    MAX_WAYPOINTS,
    REASON_HELP,
    REASONS,
    ProtocolError,
    _rebuild,
)

# ---- semantic checks (the receiver's state) ----


def check_latlon(lat: Any, lon: Any, where: str = "waypoint") -> None:
    """Raise ``wrong_type`` / ``non_finite`` / ``out_of_range`` unless (lat, lon) is a finite WGS84 point."""
    for name, v in (("lat", lat), ("lon", lon)):
        if isinstance(v, bool) or not isinstance(v, numbers.Real):
            raise ProtocolError("wrong_type", f"{where} {name} must be a number, not {type(v).__name__}")
        if not math.isfinite(v):
            raise ProtocolError("non_finite", f"{where} {name} is {v}")
    if not -90.0 <= lat <= 90.0:
        raise ProtocolError("out_of_range", f"{where} lat {lat} outside [-90, 90]")
    if not -180.0 <= lon <= 180.0:
        raise ProtocolError("out_of_range", f"{where} lon {lon} outside [-180, 180]")


def _owner(owner_of: Mapping[str, str] | Callable[[str], str | None] | None, acid: str) -> str | None:
    if owner_of is None:
        return None
    if callable(owner_of):
        return owner_of(acid)
    return owner_of.get(acid)


def check_action(
    action: _m.Action,
    *,
    step: int,
    known_aircraft: Container[str],
    owner_of: Mapping[str, str] | Callable[[str], str | None] | None = None,
    host: str | None = None,
    n_actions: int | None = None,
    vertiport_ids: Container[str] | None = None,
) -> None:
    """Semantic checks the server applies to an (already decoded) action before using it.

    - ``action.acid`` not in ``known_aircraft`` -> ``unknown_aircraft``
    - ``action.step`` < ``step`` -> ``stale_step``; > ``step`` -> ``future_step``
    - ``owner_of`` (a mapping or a function acid -> host id or None) given and the owner is not the sender
      (``host``, else ``action.host``) -> ``not_owner`` (an unclaimed aircraft has no owner: not_owner)
    - ``action.action`` not None and outside ``0 .. n_actions-1`` (or not an int) -> ``out_of_range`` /
      ``wrong_type``
    - a reroute to a vertiport not in ``vertiport_ids`` (when given) -> ``out_of_range``; a waypoint
      with NaN/inf -> ``non_finite``; lat/lon outside WGS84 -> ``out_of_range``; too many -> ``oversized``

    Returns None, or raises :class:`ProtocolError`. Also usable in-process (Gym backend) on actions that
    never went through the codec.
    """
    if n_actions is None:
        n_actions = _m.N_ACTIONS
    if not isinstance(action, _m.Action):
        raise ProtocolError("wrong_kind", f"expected an Action, got {type(action).__name__}")
    acid = action.acid
    if not isinstance(acid, str) or not is_id(acid):
        raise ProtocolError("wrong_type", f"invalid aircraft id {acid!r}", field="acid")
    if acid not in known_aircraft:
        raise ProtocolError("unknown_aircraft", f"aircraft {acid} is not flying", field="acid")
    s = action.step
    if isinstance(s, bool) or not isinstance(s, numbers.Integral):
        raise ProtocolError("wrong_type", f"step must be an int, not {type(s).__name__}", field="step")
    if s < step:
        raise ProtocolError("stale_step", f"{acid}: action for step {s}, current step is {step}", field="step")
    if s > step:
        raise ProtocolError("future_step", f"{acid}: action for step {s}, current step is {step}", field="step")
    if owner_of is not None:
        sender = host if host is not None else action.host
        owner = _owner(owner_of, acid)
        if owner is None or owner != sender:
            who = f"host {owner}" if owner is not None else "no host"
            raise ProtocolError("not_owner", f"{acid} is claimed by {who}, not {sender!r}", field="acid")
    a = action.action
    if a is not None:
        if isinstance(a, bool) or not isinstance(a, numbers.Integral):
            raise ProtocolError("wrong_type", f"action must be an int or None, not {type(a).__name__}", field="action")
        if not 0 <= a < n_actions:
            raise ProtocolError("out_of_range", f"{acid}: action {a} outside 0..{n_actions - 1}", field="action")
    r = action.reroute
    if r is not None:
        vp = getattr(r, "vertiport", None)
        wps = getattr(r, "waypoints", None)
        if not isinstance(vp, str) or not isinstance(wps, (list, tuple)):
            raise ProtocolError(
                "wrong_type", "reroute must be a Reroute(vertiport: str, waypoints: list)", field="reroute"
            )
        if vertiport_ids is not None and vp not in vertiport_ids:
            raise ProtocolError("out_of_range", f"{acid}: reroute to unknown vertiport {vp!r}", field="reroute")
        if len(wps) > MAX_WAYPOINTS:
            raise ProtocolError("oversized", f"{acid}: {len(wps)} reroute waypoints > {MAX_WAYPOINTS}", field="reroute")
        for i, p in enumerate(wps):
            if not isinstance(p, (list, tuple)) or len(p) != 2:
                raise ProtocolError(
                    "wrong_type", f"{acid}: reroute waypoint {i} is not a (lat, lon) pair", field="reroute"
                )
            check_latlon(p[0], p[1], f"{acid}: reroute waypoint {i}")


def check_batch(
    batch: _m.ActionBatch,
    *,
    step: int,
    known_aircraft: Container[str],
    owner_of: Mapping[str, str] | Callable[[str], str | None] | None = None,
    n_actions: int | None = None,
    vertiport_ids: Container[str] | None = None,
) -> tuple[list[_m.Action], list[ProtocolError]]:
    """Check every action of a batch on its own (the sender is ``batch.host``).

    Returns ``(accepted, rejected)``: one bad action does not drop the others. A batch naming the same
    aircraft twice keeps the first and rejects the rest as ``out_of_range``.
    """
    ok: list[_m.Action] = []
    bad: list[ProtocolError] = []
    seen: set[str] = set()
    for a in batch.actions:
        try:
            check_action(
                a,
                step=step,
                known_aircraft=known_aircraft,
                owner_of=owner_of,
                host=batch.host,
                n_actions=n_actions,
                vertiport_ids=vertiport_ids,
            )
            if a.acid in seen:
                raise ProtocolError("out_of_range", f"{a.acid} appears twice in the batch", field="actions")
        except ProtocolError as e:
            bad.append(e)
            continue
        seen.add(a.acid)
        ok.append(a)
    return ok, bad


# ---- control requests ----

VERB_ARGS: dict[str, dict[str, tuple[tuple[type, ...], bool]]] = {
    # verb: {arg: (accepted python types, required)}
    "reset": {
        "seed": ((int,), False),
        "day": ((int,), False),
        "task": ((str,), False),
        "energy": ((list,), False),
        "scenario": ((str,), False),
    },
    "step": {"n": ((int,), False)},
    "pause": {},
    "resume": {},
    "info": {},
    "stack": {"command": ((str,), True)},
    "claim": {
        "host": ((str,), True),
        "patterns": ((list,), True),
        "kind": ((str,), False),
        "fallback": ((str,), False),
    },
    "release": {"host": ((str,), True), "patterns": ((list,), False)},
    "swap": {"kind": ((str,), True)},
}
"""Known arguments of each verb: name -> (python types, required). Unknown extra args are passed through."""


def check_request(req: _m.ControlRequest, verb: str | None = None) -> None:
    """Check a control request's verb (against ``verb``, the one of the key, when given) and the types of
    its known arguments (``VERB_ARGS``). Raises ProtocolError (``wrong_kind`` for a verb mismatch or
    unknown verb, ``missing_field``, ``wrong_type``, ``out_of_range``)."""
    if not isinstance(req, _m.ControlRequest):
        raise ProtocolError("wrong_kind", f"expected a ControlRequest, got {type(req).__name__}")
    if verb is not None and req.verb != verb:
        raise ProtocolError("wrong_kind", f"request verb {req.verb!r} sent to the {verb!r} queryable", field="verb")
    spec = VERB_ARGS.get(req.verb)
    if spec is None:
        raise ProtocolError("wrong_kind", f"unknown verb {req.verb!r}", field="verb")
    args = req.args
    if not isinstance(args, dict):
        raise ProtocolError("wrong_type", "args must be a map", field="args")
    for name, (types, required) in spec.items():
        if name not in args or args[name] is None:
            if required:
                raise ProtocolError("missing_field", f"{req.verb}: argument {name!r} is required", field=name)
            continue
        v = args[name]
        if isinstance(v, bool) and bool not in types or not isinstance(v, types):
            want = "/".join(t.__name__ for t in types)
            raise ProtocolError("wrong_type", f"{req.verb}: argument {name!r} must be {want}", field=name)
    if req.verb == "step" and args.get("n") is not None and not 1 <= args["n"] <= 1_000_000:
        raise ProtocolError("out_of_range", f"step: n={args['n']} outside 1..1000000", field="n")
    if req.verb in ("claim", "release"):
        if not is_id(args["host"]):
            raise ProtocolError("wrong_type", f"{req.verb}: invalid host id {args['host']!r}", field="host")
        pats = args.get("patterns") or []
        if not all(isinstance(p, str) and p for p in pats):
            raise ProtocolError("wrong_type", f"{req.verb}: patterns must be non-empty strings", field="patterns")
    if req.verb == "reset" and args.get("energy") is not None:
        e = args["energy"]
        if len(e) != 2 or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in e):
            raise ProtocolError("wrong_type", "reset: energy must be [lo, hi] in kWh", field="energy")
        if not all(math.isfinite(x) for x in e):
            raise ProtocolError("non_finite", "reset: energy bounds must be finite", field="energy")
        if not 0 <= e[0] <= e[1]:
            raise ProtocolError("out_of_range", "reset: energy must satisfy 0 <= lo <= hi", field="energy")


if set(VERB_ARGS) != set(VERBS) | set(HOST_VERBS):  # every verb has its argument checks (also under -O)
    raise ImportError(f"protocol.validation: VERB_ARGS and the verbs differ: "
                      f"{sorted(set(VERB_ARGS) ^ (set(VERBS) | set(HOST_VERBS)))}")


# ---- counting ----


class ErrorCounter:
    """Counts rejections by reason and turns them into :class:`ErrorReport` messages.

    ``record`` always counts; it returns a report to publish for the 1st, 2nd, 4th, 8th, ... rejection
    of each reason (``throttle=True``, the default) or for every one (``throttle=False``), so a flood of
    garbage cannot turn into a flood of error reports.
    """

    def __init__(self, *, throttle: bool = True) -> None:
        self.throttle = throttle
        self.counts: Counter[str] = Counter()
        self.last: dict[str, ProtocolError] = {}

    def add(self, err: ProtocolError | str) -> int:
        """Count one rejection (an error or a reason); return the new count of that reason."""
        reason = err.reason if isinstance(err, ProtocolError) else err
        if reason not in REASONS:
            raise ValueError(f"unknown protocol error reason {reason!r}")
        self.counts[reason] += 1
        if isinstance(err, ProtocolError):
            self.last[reason] = err
        return self.counts[reason]

    def record(
        self, err: ProtocolError, key: str = "", *, step: int | None = None, t: float | None = None
    ) -> _m.ErrorReport | None:
        """Count ``err`` (received on ``key``); return the ErrorReport to publish, or None when throttled."""
        n = self.add(err)
        if self.throttle and n & (n - 1):
            return None
        return _m.ErrorReport(reason=err.reason, key=key, count=n, detail=err.detail[:1000], step=step, t=t)

    @property
    def total(self) -> int:
        """All rejections counted so far."""
        return sum(self.counts.values())

    def __getitem__(self, reason: str) -> int:
        return self.counts[reason]

    def snapshot(self) -> dict[str, int]:
        """Counts of every reason seen so far (a copy)."""
        return dict(self.counts)

    def merge(self, counts: Mapping[str, int] | Iterable[tuple[str, int]]) -> None:
        """Add counts from another counter (e.g. a worker process)."""
        items = counts.items() if isinstance(counts, Mapping) else counts
        for r, n in items:
            if r not in REASONS:
                raise ValueError(f"unknown protocol error reason {r!r}")
            self.counts[r] += int(n)

    def __repr__(self) -> str:
        return f"ErrorCounter({dict(self.counts)!r})"
