"""Conformance checks of the aamcm wire, for this implementation and for third-party clients.

Run ``python -m protocol.conformance`` for the self-test: it prints one ``PASS``/``FAIL`` line per
check and exits 0 when all pass. Options for authors of clients in other languages:

``--write-vectors DIR``
    write test vectors: ``DIR/valid/<name>.msgpack`` (one valid payload of every kind, with
    ``<name>.json`` describing the decoded fields) and ``DIR/invalid/<name>.msgpack`` (payloads a
    strict decoder must reject); ``DIR/manifest.json`` lists each with its kind or expected reason.
    Make your decoder reproduce the JSON and reject the invalid ones with the listed reason.
``--check FILE ...``
    decode payload files written by your encoder (one message per file); each must be accepted
    (``--sim ID`` also checks the sim id).
``--sim-id ID --connect ENDPOINT [--seconds S]``
    watch a live sim's whole key space for S seconds and check that every message decodes on the
    key it arrived on; fails on any rejection or when nothing arrived.

The check functions (``check_*``) are importable and return a list of :class:`Result`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgpack
import msgspec
import numpy as np

from . import keys
from .codec import decode, decode_request, encode
from .messages import (
    ACTION_NAMES,
    MESSAGE_TYPES,
    OBS_DIM,
    SCHEMA_VERSION,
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
    fields_of,
    same,
)
from .validation import MAX_PAYLOAD, MAX_STR, REASONS, ErrorCounter, ProtocolError, check_action, check_batch

SIM = "conf"
"""Sim id used by the samples and vectors."""


@dataclass(slots=True)
class Result:
    """Outcome of one check."""

    name: str
    ok: bool
    detail: str = ""

    def line(self) -> str:
        return f"{'PASS' if self.ok else 'FAIL'}  {self.name}" + (f"  ({self.detail})" if self.detail else "")


# ============================================================================ samples


def sample_state(acid: str = "AC001", step: int = 12, *, seed: int = 0) -> OwnshipState:
    """A valid OwnshipState with a deterministic observation."""
    rng = np.random.default_rng(seed)
    return OwnshipState(
        acid=acid,
        flight=f"{acid}.2",
        step=step,
        t=step * 5.0,
        obs=rng.uniform(-100.0, 100.0, OBS_DIM).astype(np.float32),
        lat=40.7061,
        lon=-74.0087,
        alt_m=609.6,
        heading_deg=37.5,
        tas_mps=45.2,
        gs_mps=47.9,
        energy_kwh=88.25,
        energy_rate_kw=366.0,
        p_casualty=0.0123,
        type="UAM-B",
        origin="VP00",
        destination="VP07",
        target="VP07",
        mode="route",
        route=[(40.7101, -74.0112), (40.7211, -74.0153), (40.7402, -74.0080)],
        owner="h1",
    )


def sample_frame(n: int = 3, step: int = 12, *, routes: bool = True) -> Frame:
    """A valid Frame of ``n`` aircraft."""
    states = [sample_state(f"AC{i:03d}", step, seed=i) for i in range(n)]
    for i, s in enumerate(states):
        s.route = s.route[: i % 4]
        s.mode = ("route", "heading", "reroute")[i % 3]
        s.lat += 0.01 * i
        s.owner = ("h1", None, "h2")[i % 3]
    f = Frame.from_states(step, step * 5.0, states, routes=routes)
    f.episode = 2 if routes else None
    return f


def sample_outcome(n: int = 3, step: int = 12, *, ended: tuple[int, ...] = (1,), done: bool = False) -> Outcome:
    """A valid Outcome of ``n`` aircraft, the rows ``ended`` ending in the step (their final observation
    given)."""
    rng = np.random.default_rng(step)
    terms = np.zeros((n, 6))
    terms[:, 4] = -0.0001 * rng.uniform(0.1, 1.0, n)  # the step cost
    states = ("destination", "loss_of_control", "window_end")
    terminals = ["" for _ in range(n)]
    for j, i in enumerate(ended):
        terminals[i] = states[j % len(states)]
        terms[i, 2] = 1.0 if terminals[i] == "destination" else 0.0
    return Outcome(step=step, t=(step + 1) * 5.0, episode=2, acids=[f"AC{i:03d}" for i in range(n)],
                   flights=[f"AC{i:03d}.{i % 3}" for i in range(n)], reward=terms.sum(axis=1), terms=terms,
                   terminals=terminals,
                   final_obs=rng.uniform(-100.0, 100.0, (len(ended), OBS_DIM)).astype(np.float32), done=done)


def sample_messages() -> dict[str, Any]:
    """One valid message of every kind (and the main variants), by name."""
    return {
        "state": sample_state(),
        "frame": sample_frame(3),
        "frame_no_routes": sample_frame(2, routes=False),
        "frame_empty": sample_frame(0),
        "outcome": sample_outcome(3),
        "outcome_empty_done": sample_outcome(0, step=179, ended=(), done=True),
        "action": Action(acid="AC001", step=12, action=ACTION_NAMES.index("turn_right_5"), host="h1", t=60.0),
        "action_none": Action(acid="AC001", step=12, action=None, host="h1"),
        "action_reroute": Action(
            acid="AC001",
            step=12,
            action=ACTION_NAMES.index("no_action"),
            reroute=Reroute(vertiport="VP03", waypoints=[(40.75, -73.99), (40.76, -73.98)]),
            host="h1",
        ),
        "actions": ActionBatch(
            host="h1",
            step=12,
            t=60.0,
            actions=[
                Action(acid="AC000", step=12, action=0, host="h1", t=60.0),
                Action(acid="AC001", step=12, action=6, host="h1", t=60.0),
                Action(acid="AC002", step=12, action=None, reroute=Reroute("VP01", []), host="h1", t=60.0),
            ],
        ),
        "event": Event(
            kind="terminal", step=40, t=200.0, acid="AC001", data={"state": "destination", "vertiport": "VP07"}
        ),
        "event_reset": Event(kind="reset", step=0, t=0.0, data={"seed": 0, "day": 3, "task": "T3"}),
        "clock": Clock(step=12, t=60.0, mode="lockstep", paused=False, airborne=87, wall_time=1_700_000_000.25),
        "ctl_request": ControlRequest(verb="step", args={"n": 10}),
        "ctl_request_claim": ControlRequest(
            verb="claim", args={"host": "h1", "patterns": ["AC0*"], "kind": "heuristic"}
        ),
        "ctl_reply": ControlReply(ok=True, data={"step": 22, "t": 110.0}, step=22, t=110.0),
        "ctl_reply_error": ControlReply(ok=False, error="unknown stack command FOO"),
        "error": ErrorReport(
            reason="stale_step", key="aamcm/conf/ac/AC001/action", count=3, detail="step 11 < 12", step=12, t=60.0
        ),
    }


def _raw(d: dict) -> bytes:
    return msgpack.packb(d, use_bin_type=True)


def _mutate(msg: Any, **changes: Any) -> bytes:
    """Encode ``msg`` without checks, then change envelope/body fields in the raw map."""
    d = msgpack.unpackb(encode(msg, SIM, check=False), raw=False)
    for k, v in changes.items():
        if v is _DELETE:
            d.pop(k, None)
        else:
            d[k] = v
    return _raw(d)


_DELETE = object()


def bad_payloads() -> list[tuple[str, bytes, str, Any]]:
    """Payloads a strict decoder must reject: ``(name, payload, expected reason, expect)``."""
    rng = np.random.default_rng(1234)
    st = sample_state()
    obs_nan = st.obs.copy()
    obs_nan[5] = np.nan
    nan_state = _mutate(st, obs={"dtype": "<f4", "shape": [OBS_DIM], "data": obs_nan.astype("<f4").tobytes()})
    act = sample_messages()["action_reroute"]
    d = msgpack.unpackb(encode(act, SIM), raw=False)
    d["reroute"]["waypoints"][1][0] = math.inf
    inf_wpt = _raw(d)
    out: list[tuple[str, bytes, str, Any]] = [
        ("garbage_random", b"\xc1" + rng.integers(0, 256, 200, dtype=np.uint8).tobytes(), "garbage", None),
        ("garbage_truncated", encode(st, SIM)[:-7], "garbage", None),
        ("garbage_extra_bytes", encode(st, SIM) + b"\x00", "garbage", None),
        ("garbage_empty", b"", "garbage", None),
        ("wrong_type_list", _raw([1, 2, 3]), "wrong_type", None),
        ("wrong_type_int", _raw(7), "wrong_type", None),
        ("wrong_type_step_str", _mutate(st, step="12"), "wrong_type", None),
        (
            "wrong_type_obs_f8",
            _mutate(st, obs={"dtype": "<f8", "shape": [OBS_DIM], "data": b"\0" * 8 * OBS_DIM}),
            "wrong_type",
            None,
        ),
        (
            "wrong_type_obs_shape",
            _mutate(st, obs={"dtype": "<f4", "shape": [64], "data": b"\0" * 4 * 64}),
            "wrong_type",
            None,
        ),
        ("wrong_type_int_map_key", _raw({1: 2, "v": 1}), "wrong_type", None),
        ("schema_version_99", _mutate(st, v=99), "schema_version", None),
        ("missing_field_v", _mutate(st, v=_DELETE), "missing_field", None),
        ("missing_field_lat", _mutate(st, lat=_DELETE), "missing_field", None),
        ("missing_field_step", _mutate(act, step=_DELETE), "missing_field", None),
        ("wrong_kind_unknown", _mutate(st, kind="telemetry"), "wrong_kind", None),
        ("wrong_kind_expect", encode(st, SIM), "wrong_kind", Action),
        ("non_finite_obs_nan", nan_state, "non_finite", None),
        ("non_finite_waypoint_inf", inf_wpt, "non_finite", None),
        ("non_finite_t", _mutate(st, t=math.nan), "non_finite", None),
        ("out_of_range_action_7", _mutate(act, action=7), "out_of_range", None),
        ("out_of_range_action_minus_1", _mutate(act, action=-1), "out_of_range", None),
        ("out_of_range_lat", _mutate(st, lat=91.0), "out_of_range", None),
        ("out_of_range_mode", _mutate(st, mode="hover"), "out_of_range", None),
        ("oversized_payload", _mutate(Event("info", 0, 0.0), data={"blob": b"\0" * MAX_PAYLOAD}), "oversized", None),
        ("oversized_string", _mutate(st, flight="x" * (MAX_STR + 1)), "oversized", None),
        ("wrong_sim", encode(st, "other-sim"), "wrong_sim", None),
        (
            "wrong_type_outcome_final_obs_rows",
            _mutate(sample_outcome(3), final_obs={"dtype": "<f4", "shape": [2, OBS_DIM], "data": b"\0" * 8 * OBS_DIM}),
            "wrong_type",
            None,
        ),
        ("out_of_range_outcome_terminal", _mutate(sample_outcome(3), terminals=["", "crashed", ""]), "out_of_range",
         None),
    ]
    return out


# ============================================================================ JSON view (for vectors)


def to_jsonable(msg: Any) -> dict:
    """A JSON view of a message: its kind and fields; arrays as {dtype, shape, data: list}."""

    def conv(v: Any) -> Any:
        if isinstance(v, np.ndarray):
            return {"dtype": v.dtype.newbyteorder("<").str, "shape": list(v.shape), "data": v.tolist()}
        if isinstance(v, msgspec.Struct):
            return {f: conv(getattr(v, f)) for f in fields_of(v)}
        if isinstance(v, (list, tuple)):
            return [conv(x) for x in v]
        if isinstance(v, dict):
            return {k: conv(x) for k, x in v.items()}
        if isinstance(v, bytes):
            return {"bin_hex": v.hex()}
        return v

    return {"kind": msg.KIND, "fields": conv(msg)}


# ============================================================================ checks


class CheckFailed(Exception):
    """A conformance check found the implementation wrong (the message says how). Raised, not asserted, so the
    checks still run under ``python -O``."""


def require(ok: bool, message: str) -> None:
    """Fail the running check with ``message`` unless ``ok``."""
    if not ok:
        raise CheckFailed(message)


def _run(name: str, fn: Callable[[], str | None]) -> Result:
    try:
        detail = fn()
    except CheckFailed as e:
        return Result(name, False, str(e))
    except Exception as e:  # a check must report, not crash
        return Result(name, False, f"{type(e).__name__}: {e}")
    return Result(name, True, detail or "")


def check_roundtrip(enc: Callable[[Any, str], bytes] = encode, dec: Callable[..., Any] = decode) -> list[Result]:
    """Every sample message survives encode -> decode unchanged, with the envelope fields present."""
    out = []
    for name, msg in sample_messages().items():

        def one(msg: Any = msg) -> str:
            payload = enc(msg, SIM)
            raw = msgpack.unpackb(payload, raw=False)
            require(isinstance(raw, dict), "payload is not a msgpack map")
            require(raw.get("v") == SCHEMA_VERSION, f"v={raw.get('v')!r}")
            require(raw.get("sim") == SIM, f"sim={raw.get('sim')!r}")
            require(raw.get("kind") == msg.KIND, f"kind={raw.get('kind')!r}")
            back = dec(payload, type(msg), sim=SIM)
            require(same(msg, back), "decoded message differs")
            return f"{len(payload)} bytes"

        out.append(_run(f"roundtrip {name}", one))
    return out


def check_rejections(dec: Callable[..., Any] = decode) -> list[Result]:
    """Every bad payload is rejected with its reason; every reason of the structural layer is covered."""
    out = []
    for name, payload, reason, expect in bad_payloads():

        def one(payload: bytes = payload, reason: str = reason, expect: Any = expect) -> str:
            try:
                dec(payload, expect, sim=SIM)
            except ProtocolError as e:
                require(e.reason == reason, f"rejected as {e.reason!r}, expected {reason!r} ({e.detail})")
                return e.reason
            raise CheckFailed(f"accepted; expected rejection as {reason!r}")

        out.append(_run(f"reject {name}", one))
    return out


def check_semantic() -> list[Result]:
    """The server-side checks: unknown aircraft, stale/future step, ownership, vertiport, waypoints."""
    known = {"AC001", "AC002"}
    owners = {"AC001": "h1", "AC002": "h2"}
    vps = {"VP00", "VP03", "VP07"}
    kw = dict(step=12, known_aircraft=known, owner_of=owners, vertiport_ids=vps)
    cases: list[tuple[str, Action, str | None]] = [
        ("accept good action", Action("AC001", 12, 3, None, "h1"), None),
        ("accept reroute", Action("AC001", 12, None, Reroute("VP03", [(40.7, -74.0)]), "h1"), None),
        ("unknown_aircraft", Action("AC999", 12, 3, None, "h1"), "unknown_aircraft"),
        ("stale_step", Action("AC001", 11, 3, None, "h1"), "stale_step"),
        ("future_step", Action("AC001", 13, 3, None, "h1"), "future_step"),
        ("not_owner", Action("AC002", 12, 3, None, "h1"), "not_owner"),
        ("out_of_range action 7", Action("AC001", 12, 7, None, "h1"), "out_of_range"),
        ("out_of_range action -1", Action("AC001", 12, -1, None, "h1"), "out_of_range"),
        ("out_of_range vertiport", Action("AC001", 12, None, Reroute("VP99", []), "h1"), "out_of_range"),
        ("non_finite waypoint", Action("AC001", 12, None, Reroute("VP03", [(math.nan, -74.0)]), "h1"), "non_finite"),
        (
            "out_of_range waypoint lon",
            Action("AC001", 12, None, Reroute("VP03", [(40.0, 200.0)]), "h1"),
            "out_of_range",
        ),
    ]
    out = []
    for name, a, reason in cases:

        def one(a: Action = a, reason: str | None = reason) -> str:
            try:
                check_action(a, **kw)
            except ProtocolError as e:
                require(reason is not None, f"rejected as {e.reason!r}; expected acceptance")
                require(e.reason == reason, f"rejected as {e.reason!r}, expected {reason!r}")
                return e.reason
            require(reason is None, f"accepted; expected {reason!r}")
            return "accepted"

        out.append(_run(f"semantic {name}", one))

    def batch() -> str:
        b = ActionBatch("h1", 12, [Action("AC001", 12, 1, None, "h1"), Action("AC002", 12, 1, None, "h1")])
        ok, bad = check_batch(b, **kw)
        require([a.acid for a in ok] == ["AC001"], f"accepted {[a.acid for a in ok]}, expected ['AC001']")
        require([e.reason for e in bad] == ["not_owner"], f"rejected as {[e.reason for e in bad]}, expected not_owner")
        return "1 accepted, 1 not_owner"

    out.append(_run("semantic batch keeps good actions", batch))

    def counter() -> str:
        c = ErrorCounter()
        reports = [c.record(ProtocolError("garbage", "x"), "k") for _ in range(5)]
        require(c["garbage"] == 5 and c.total == 5, f"counted {c['garbage']} (total {c.total}), expected 5")
        counts = [r.count for r in reports if r is not None]
        require(counts == [1, 2, 4], f"reported at counts {counts}, expected [1, 2, 4]")
        return "counted 5, reported 1, 2, 4"

    out.append(_run("error counter", counter))
    return out


def check_keys() -> list[Result]:
    """Key builders and the parser agree; bad ids are refused."""
    out = []
    k = keys.Keys(SIM)
    cases = [
        (k.state("AC001"), ("state", "AC001", None)),
        (k.action("h1", "AC001"), ("action", "AC001", "h1")),
        (k.frame(), ("frame", None, None)),
        (k.actions("h1"), ("actions", "h1", "h1")),
        (k.events(), ("events", None, None)),
        (k.clock(), ("clock", None, None)),
        (k.applied(), ("applied", None, None)),
        (k.outcome(), ("outcome", None, None)),
        (k.errors(), ("errors", None, None)),
        (k.host_events("h1"), ("host_events", "h1", "h1")),
        (k.host_errors("h1"), ("host_errors", "h1", "h1")),
        (k.swap("h1"), ("swap", "h1", "h1")),
        (k.claim("h1"), ("claim", "h1", "h1")),
        (k.release("h1"), ("release", "h1", "h1")),
        (k.host_token("h1"), ("host", "h1", "h1")),
        (k.server_token(), ("server", None, None)),
        *[(k.ctl(v), ("ctl", v, None)) for v in keys.VERBS],
    ]
    for key, (kind, ident, host) in cases:

        def one(key: str = key, kind: str = kind, ident: str | None = ident, host: str | None = host) -> str:
            p = keys.parse(key)
            require(p == (SIM, kind, ident, host), f"parse({key!r}) = {p}")
            return key

        out.append(_run(f"key {kind} {ident or ''}".rstrip(), one))

    def bad_ids() -> str:
        for bad in ("a/b", "a*", "**", "$x", "a?b", "a#b", "", "a b"):
            try:
                k.state(bad)
            except ValueError:
                continue
            raise CheckFailed(f"id {bad!r} accepted")
        for bad in ("aamcm/conf/ac/*/state", "aamcm/conf/nope", "other/conf/frame", "aamcm/conf/ctl/fly"):
            try:
                keys.parse(bad)
            except ValueError:
                continue
            raise CheckFailed(f"key {bad!r} parsed")
        return "refused"

    out.append(_run("key bad ids and keys refused", bad_ids))

    def on_key() -> str:
        st = sample_state("AC001")
        decode(encode(st, SIM), key=k.state("AC001"))
        try:
            decode(encode(st, SIM), key=k.state("AC002"))
        except ProtocolError as e:
            require(e.reason == "wrong_kind", f"rejected as {e.reason!r}, expected 'wrong_kind'")
        else:
            raise CheckFailed("state of AC001 accepted on AC002's key")
        req = decode_request(b"", key=k.ctl("info"), sim=SIM)
        require(req.verb == "info", f"decoded verb {req.verb!r} on the info key")
        return "key/message agreement enforced"

    out.append(_run("key message agreement", on_key))
    return out


def check_all() -> list[Result]:
    """Every self-test check of this implementation."""
    return check_keys() + check_roundtrip() + check_rejections() + check_semantic() + [_coverage()]


def _coverage() -> Result:
    structural = {r for _, _, r, _ in bad_payloads()}
    semantic = {"unknown_aircraft", "stale_step", "future_step", "not_owner"}
    missing = set(REASONS) - structural - semantic
    missing |= {f"kind {k}" for k in set(MESSAGE_TYPES) - {m.KIND for m in sample_messages().values()}}
    return Result(
        "every reason and kind exercised",
        not missing,
        f"missing {sorted(missing)}" if missing else f"{len(REASONS)} reasons",
    )


# ============================================================================ vectors, files, live


def write_vectors(out_dir: str | Path) -> Path:
    """Write the test vectors (see module doc) under ``out_dir``; return the manifest path."""
    root = Path(out_dir)
    (root / "valid").mkdir(parents=True, exist_ok=True)
    (root / "invalid").mkdir(parents=True, exist_ok=True)
    manifest: dict[str, Any] = {"schema_version": SCHEMA_VERSION, "sim": SIM, "valid": {}, "invalid": {}}
    for name, msg in sample_messages().items():
        (root / "valid" / f"{name}.msgpack").write_bytes(encode(msg, SIM))
        (root / "valid" / f"{name}.json").write_text(json.dumps(to_jsonable(msg), indent=1) + "\n")
        manifest["valid"][name] = msg.KIND
    for name, payload, reason, expect in bad_payloads():
        (root / "invalid" / f"{name}.msgpack").write_bytes(payload)
        manifest["invalid"][name] = {"reason": reason, "expect": expect.KIND if expect else None, "sim": SIM}
    path = root / "manifest.json"
    path.write_text(json.dumps(manifest, indent=1) + "\n")
    return path


def check_files(paths: Iterable[str | Path], sim: str | None = None) -> list[Result]:
    """Each file holds one payload that must decode (a third-party encoder's output)."""
    out = []
    for p in paths:

        def one(p: Path = Path(p)) -> str:
            try:
                msg = decode(p.read_bytes(), sim=sim)
            except ProtocolError as e:
                raise CheckFailed(f"rejected: {e}") from None
            return msg.KIND

        out.append(_run(f"file {p}", one))
    return out


def check_live(sim: str, connect: Sequence[str] = (), seconds: float = 5.0, zenoh_config: str | None = None, *,
               config: Any = None, prefix: str = keys.PREFIX) -> list[Result]:
    """Watch ``<p>/<sim>/**`` for ``seconds`` and check every message on its key. The session: ``config`` (a
    ``zenoh.Config``), else a client connecting to ``connect`` (or the ``zenoh_config`` file's mode)."""
    from .zenoh_config import collect, make_config  # zenoh only here: the rest works without it

    kinds: Counter[str] = Counter()
    errors = ErrorCounter(throttle=False)
    examples: dict[str, str] = {}
    if config is None:
        config = make_config(mode="client" if zenoh_config is None else None, connect=connect,
                             config_file=zenoh_config)
    everything = keys.Keys(sim, prefix=prefix).everything()
    for key, payload in collect(config, everything, seconds):
        try:
            p = keys.parse(key, prefix=prefix)
            if not keys.KEY_MESSAGE_KINDS[p.kind]:
                continue
            msg = decode(payload, sim=sim, key=key, prefix=prefix)
            kinds[msg.KIND] += 1
        except ProtocolError as e:
            errors.add(e)
            examples.setdefault(e.reason, f"{key}: {e.detail}")
        except ValueError as e:
            errors.add("wrong_kind")
            examples.setdefault("wrong_kind", str(e))
    res = [Result(f"live {k}", True, f"{n} messages") for k, n in sorted(kinds.items())]
    for reason, n in sorted(errors.snapshot().items()):
        res.append(Result(f"live rejected {reason}", False, f"{n}x, e.g. {examples.get(reason, '')}"))
    if not kinds and not errors.total:
        res.append(Result("live traffic", False, f"nothing arrived on {everything} in {seconds} s"))
    return res


def main(argv: list[str] | None = None) -> int:
    """``python -m protocol.conformance``: print one line per check; exit 0 when every check passes."""
    from .zenoh_config import add_zenoh_args, check_zenoh_config, config_from_args  # zenoh only to run it

    ap = argparse.ArgumentParser(prog="python -m protocol.conformance", description=__doc__.split("\n")[0])
    ap.add_argument("--write-vectors", metavar="DIR", help="write test vectors for other implementations")
    ap.add_argument("--check", nargs="+", metavar="FILE", help="decode payload files from another encoder")
    ap.add_argument("--sim", default=None, help="with --check: the sim id the files must carry")
    ap.add_argument("--sim-id", default=None, help="live check: the sim to watch")
    add_zenoh_args(ap, listen=False, default_mode="client",
                   connect_help="live check: endpoint of the sim (or a router), e.g. tcp/127.0.0.1:7447 (repeatable)")
    ap.add_argument("--seconds", type=float, default=5.0, help="live check: how long to watch [s]")
    ap.add_argument("-q", "--quiet", action="store_true", help="print failures and the summary only")
    args = ap.parse_args(argv)
    if args.sim_id is not None and not (args.connect or args.zenoh_config):
        print("protocol.conformance: --sim-id needs --connect ENDPOINT or --zenoh-config FILE", file=sys.stderr)
        return 2
    try:
        keys.check_prefix(args.prefix)
        check_zenoh_config(args)
    except ValueError as e:
        print(f"protocol.conformance: {e}", file=sys.stderr)
        return 2
    if args.write_vectors:
        path = write_vectors(args.write_vectors)
        print(f"wrote {path}")
    results: list[Result] = []
    if args.check:
        results += check_files(args.check, args.sim)
    if args.sim_id is not None:
        results += check_live(args.sim_id, seconds=args.seconds, config=config_from_args(args), prefix=args.prefix)
    if not args.check and args.sim_id is None:
        results += check_all()
    for r in results:
        if not (args.quiet and r.ok):
            print(r.line())
    failed = sum(not r.ok for r in results)
    print(f"{len(results) - failed}/{len(results)} checks passed" + (f", {failed} FAILED" if failed else ""))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
