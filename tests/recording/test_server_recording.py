"""A recording made by the real server (``aamcm sim --record``), driven in-process with a stand-in zenoh
session (no network, no threads of zenoh): it must verify as identical, stack commands included."""

from __future__ import annotations

import pytest

from agent_client.local import server_fallback
from protocol import ControlRequest, decode, encode
from protocol import keys as K
from sim_server.recording import read_recording
from sim_server.recording.verify import verify_recording
from tests.recording.reckit import synthetic_messages

server = pytest.importorskip("sim_server.server")


class _Decl:
    class _Matching:
        matching = True

    matching_status = _Matching()

    def __init__(self, key: str = "") -> None:
        self.key_expr = key

    def put(self, payload) -> None:
        pass

    def undeclare(self) -> None:
        pass

    def declare_matching_listener(self, cb):
        return self


class _Liveliness:
    def declare_subscriber(self, *a, **k):
        return _Decl()

    def declare_token(self, *a, **k):
        return _Decl()


class _Session:
    def declare_publisher(self, key, **k):
        return _Decl(str(key))

    def declare_subscriber(self, *a, **k):
        return _Decl()

    def declare_queryable(self, *a, **k):
        return _Decl()

    def liveliness(self):
        return _Liveliness()


class _Payload:
    def __init__(self, b: bytes) -> None:
        self.b = b

    def to_bytes(self) -> bytes:
        return self.b


class _Query:
    def __init__(self, key: str, payload: bytes) -> None:
        self.key_expr = key
        self.payload = _Payload(payload)
        self.replies: list[bytes] = []

    def reply(self, key, payload) -> None:
        self.replies.append(payload)

    def drop(self) -> None:
        pass


def _run_server(path, fallback: str, stack: dict[int, str], seed: int):
    opts = server.ServerOptions(sim_id="rs", mode="fast", task="T3", seed=seed, window_h=0.25, fleet=20,
                                record=str(path), fallback=fallback, exit_at_end=True, summary=False,
                                per_aircraft=False)
    srv = server.SimServer(opts, out=lambda s: None, fallback_agents=server_fallback)  # as `aamcm sim` wires it
    orig = srv._apply_and_step

    def apply_and_step():  # a stack command arriving while step k is open (after its frame)
        cmd = stack.get(srv.sim.k)
        if cmd is not None:
            key = K.Keys("rs").ctl("stack")
            srv._handle(("ctl", key, encode(ControlRequest("stack", {"command": cmd}), "rs"), _Query(key, b"")))
        orig()

    srv._apply_and_step = apply_and_step
    srv._declare(_Session())
    try:
        srv._publish_reset()
        srv._loop()
    finally:
        srv._undeclare()
        srv._recorder.close()


STACK = {5: "LOC 40.72,-74.00", 20: "HDG AC003,200", 40: "CRE Z9,UAM-B,40.75,-73.99,180,2000,70", 41: "BOGUS"}


@pytest.mark.parametrize("fallback, seed", [("no_action", 5), ("heuristic", 3)])
def test_server_recording_verifies(tmp_path, fallback, seed):
    path = tmp_path / f"server-{fallback}.mcap"
    stack = STACK if fallback == "no_action" else {}
    _run_server(path, fallback, stack, seed)
    rec = read_recording(path)
    assert rec.complete
    kinds = {m.kind for m in rec.messages}
    # the stand-in session reports a subscriber everywhere, so the server publishes (and records) outcomes;
    # control queries (and so a ctl channel) only where the run sends stack commands
    want = {"frame", "clock", "events", "applied", "outcome"} | ({"ctl"} if stack else set())
    assert want <= kinds and ("ctl" in kinds) == bool(stack)
    res = verify_recording(rec)
    assert res.identical, res.mismatch.line()
    assert res.frames == 180 and res.stack_commands == len(stack)
    assert res.outcomes == 180 and res.rewards > 0


def test_stack_created_aircraft_keep_their_own_flight_ids(tmp_path):
    """Aircraft created by the stack have no flight row (-1); each must keep its own flight id (the frame
    builder used to give every CRE'd aircraft after the first the first one's)."""
    path = tmp_path / "cre.mcap"
    stack = {10: "CRE Z8,UAM-B,40.75,-73.99,180,2000,70", 12: "CRE Z9,UAM-A,40.70,-74.00,90,1500,80"}
    _run_server(path, "no_action", stack, 2)
    rec = read_recording(path)
    seen: dict[str, set[str]] = {"Z8": set(), "Z9": set()}
    for m in rec.of_kind("frame", "outcome"):
        msg = m.decode()
        for acid, flight in zip(msg.acids, msg.flights, strict=True):
            if acid in seen:
                seen[acid].add(flight)
    assert seen == {"Z8": {"Z8"}, "Z9": {"Z9"}}
    ends = {}
    for m in rec.of_kind("events"):
        ev = m.decode()
        if ev.kind == "terminal" and ev.acid in seen:
            ends[ev.acid] = ev.data["flight"]
    assert set(ends) == {"Z8", "Z9"} and len(set(ends.values())) == 2
    res = verify_recording(rec)
    assert res.identical, res.mismatch.line()


def test_verify_finds_a_changed_reward(tmp_path):
    from protocol import Outcome
    from sim_server.recording import Recorder

    src, dst = tmp_path / "a.mcap", tmp_path / "b.mcap"
    _run_server(src, "no_action", {}, 5)
    rec = read_recording(src)
    with Recorder(dst) as w:
        for m in rec.messages:
            payload = m.payload
            if m.kind == "outcome":
                o = decode(payload, Outcome)
                if o.step == 60 and len(o):
                    terms = o.terms.copy()
                    terms[-1, 4] += 1e-4
                    o.terms, o.reward = terms, terms.sum(axis=1)
                    payload = encode(o, "rs")
            w.write(m.key, payload, m.sim_time_s, m.publish_time_ns)
    res = verify_recording(dst)
    assert not res.identical
    mm = res.mismatch
    assert mm.step == 60 and mm.field.startswith("outcome reward"), mm.line()


def test_the_server_and_the_synthetic_episode_publish_events_of_one_shape(tmp_path):
    """Both build their events with sim_server.events: an event kind carries the same fields in a server
    recording and in a synthetic one, and the same episode opens with the same reset data and spawns."""
    path = tmp_path / "server.mcap"
    _run_server(path, "no_action", STACK, 5)
    recorded = [m.decode() for m in read_recording(path).of_kind("events")]
    synthetic = [decode(p) for key, p, _ in synthetic_messages(5, stack={k: [c] for k, c in STACK.items()})
                 if key.endswith("/events")]

    def fields(events) -> dict[str, set[tuple[str, ...]]]:
        out: dict[str, set[tuple[str, ...]]] = {}
        for e in events:
            out.setdefault(e.kind, set()).add(tuple(e.data))
        return out

    rf, sf = fields(recorded), fields(synthetic)
    assert {"reset", "spawn", "stack", "terminal", "info"} <= rf.keys() & sf.keys()
    assert {k: rf[k] for k in rf.keys() & sf.keys()} == {k: sf[k] for k in rf.keys() & sf.keys()}
    reset_r, reset_s = (next(e.data for e in evs if e.kind == "reset") for evs in (recorded, synthetic))
    assert {k: v for k, v in reset_r.items() if k != "server_session"} == \
        {k: v for k, v in reset_s.items() if k != "server_session"}
    # until the first flight ends (the two fly different agents) the traffic is the same
    t_end = min(e.t for e in recorded + synthetic if e.kind == "terminal")
    spawns = [[(e.step, e.acid, e.data) for e in evs if e.kind == "spawn" and e.t < t_end]
              for evs in (recorded, synthetic)]
    assert spawns[0] == spawns[1] and spawns[0]
