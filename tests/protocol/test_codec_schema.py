"""The schema-driven codec gives every defect the reason the first codec gave it (the expected reasons below were
recorded from that codec, aamcm 0.1, on these very payloads), and encodes the same bytes."""

from __future__ import annotations

import math

import msgpack
import pytest

from protocol import Action, ActionBatch, ProtocolError, Reroute, decode, encode
from protocol.conformance import sample_frame, sample_messages, sample_outcome, sample_state
from protocol.messages import SCHEMA_VERSION

SIM = "s1"
DEL = object()

STATE = [
    ("lat", 91.0, "out_of_range"), ("lat", math.nan, "non_finite"), ("lon", -180.5, "out_of_range"),
    ("t", -1.0, "out_of_range"), ("p_casualty", 1.5, "out_of_range"), ("alt_m", math.inf, "non_finite"),
    ("alt_m", 3, "accepted"), ("step", -1, "out_of_range"), ("step", True, "wrong_type"), ("acid", "A/B", "wrong_type"),
    ("mode", "bogus", "out_of_range"), ("owner", "h/1", "wrong_type"), ("owner", 7, "wrong_type"),
    ("flight", 5, "wrong_type"), ("route", [[40.7, True]], "wrong_type"), ("route", [[40.7, math.nan]], "non_finite"),
    ("route", [[95.0, 1.0]], "out_of_range"), ("route", [[40.7, -74.0, 1.0]], "wrong_type"),
    ("route", None, "wrong_type"),
    ("obs", None, "wrong_type"), ("energy_kwh", -1e308 * 10, "non_finite"), ("sim", "a b", "wrong_type"),
    ("sim", 3, "wrong_type"), ("v", True, "wrong_type"), ("v", 2.0, "wrong_type"), ("kind", 5, "wrong_type"),
    ("kind", None, "wrong_type"), ("step", 2**64 - 1, "out_of_range"), ("route", "x", "wrong_type"),
    ("obs", {"dtype": "<f4", "shape": [128], "data": "x"}, "wrong_type"),
    ("obs", {"dtype": "<f4", "shape": [128]}, "missing_field"),
    ("obs", {"dtype": "<f4", "shape": ["128"], "data": b"\0" * 512}, "wrong_type"),
    ("obs", {"dtype": "<f4", "shape": [127], "data": b"\0" * 512}, "wrong_type"),
    ("obs", {"dtype": "<f4", "shape": [4, 32], "data": b"\0" * 512}, "wrong_type"), ("type", None, "wrong_type"),
    ("owner", "", "wrong_type"), ("route", DEL, "missing_field"),
]
FRAME = [
    ("acids", ["AC000", "AC000", "AC002"], "out_of_range"), ("acids", ["AC000", "A B", "AC002"], "wrong_type"),
    ("acids", "x", "wrong_type"), ("acids", [1, 2, 3], "wrong_type"), ("flights", ["a", "b"], "wrong_type"),
    ("modes", ["route", "route", "fly"], "out_of_range"), ("owners", ["h1", "h 2", ""], "wrong_type"),
    ("owners", ["h1", ""], "wrong_type"), ("episode", -1, "out_of_range"), ("route_len", None, "missing_field"),
    ("lat", {"dtype": "<f8", "shape": [2], "data": b"\0" * 16}, "wrong_type"),
    ("lat", {"dtype": "<f8", "shape": [3], "data": b"\0" * 24}, "accepted"),
    ("p_casualty", {"dtype": "<f8", "shape": [3], "data": b"\0" * 16 + b"\0\0\0\0\0\0\xf0\x3f"}, "accepted"),
    ("obs", {"dtype": "<f4", "shape": [3, 127], "data": b"\0" * 4 * 381}, "wrong_type"), ("types", None, "wrong_type"),
    ("t", -0.5, "out_of_range"), ("route_latlon", DEL, "missing_field"),
]
BATCH = [
    ("actions", [{"acid": "AC0", "action": 9}], "out_of_range"), ("actions", [1], "wrong_type"),
    ("actions", [{"action": 1}], "missing_field"), ("actions", None, "wrong_type"), ("host", "h 1", "wrong_type"),
    ("t", math.inf, "non_finite"), ("actions", [{"acid": "AC0", "action": 1, "reroute": 5}], "wrong_type"),
    ("actions", [{"acid": "AC0", "action": 1, "reroute": {"waypoints": []}}], "missing_field"),
    ("actions", [{"acid": "AC0", "action": 1, "reroute": {"vertiport": "VP1", "waypoints": None}}], "accepted"),
    ("actions", DEL, "missing_field"),
]
ACTION = [("host", DEL, "missing_field"), ("host", "", "wrong_type")]
EVENT = [
    ("data", None, "accepted"), ("data", 3, "wrong_type"), ("data", {"x": math.nan}, "non_finite"),
    ("data", {"x": {"y": [[[[[[[[[1]]]]]]]]]}}, "oversized"), ("event", "boom", "out_of_range"),
    ("acid", "a b", "wrong_type"),
]
OUTCOME = [
    ("done", 1, "wrong_type"), ("terminals", ["", "", ""], "wrong_type"), ("episode", None, "wrong_type"),
    ("terms", {"dtype": "<f8", "shape": [3, 5], "data": b"\0" * 120}, "wrong_type"),
]
ERROR = [("reason", "bad", "out_of_range"), ("detail", None, "accepted"), ("count", -1, "out_of_range")]

MESSAGES = {"state": sample_state, "frame": lambda: sample_frame(3), "actions": lambda: sample_messages()["actions"],
            "action": lambda: sample_messages()["action"], "event": lambda: sample_messages()["event"],
            "outcome": lambda: sample_outcome(3), "error": lambda: sample_messages()["error"]}
CASES = [(kind, f, v, r) for kind, table in (("state", STATE), ("frame", FRAME), ("actions", BATCH), ("action", ACTION),
                                             ("event", EVENT), ("outcome", OUTCOME), ("error", ERROR))
         for f, v, r in table]


@pytest.mark.parametrize("kind, field, value, reason", CASES, ids=[f"{c[0]}-{c[1]}-{i}" for i, c in enumerate(CASES)])
def test_every_defect_keeps_its_reason(kind, field, value, reason):
    m = msgpack.unpackb(encode(MESSAGES[kind](), SIM), raw=False)
    if value is DEL:
        del m[field]
    else:
        m[field] = value
    payload = msgpack.packb(m, use_bin_type=True)
    if reason == "accepted":
        decode(payload, sim=SIM)
        return
    with pytest.raises(ProtocolError) as e:
        decode(payload, sim=SIM)
    assert e.value.reason == reason, e.value.detail


def test_the_envelope_decides_first():
    """A future schema's message is ``schema_version`` even when its body would not decode either; an unknown
    kind is ``wrong_kind`` before its body is looked at."""
    m = msgpack.unpackb(encode(sample_state(), SIM), raw=False)
    m.update(v=SCHEMA_VERSION + 1, lat="north", step=-1)
    with pytest.raises(ProtocolError) as e:
        decode(msgpack.packb(m, use_bin_type=True))
    assert e.value.reason == "schema_version"
    m.update(v=SCHEMA_VERSION, kind="telemetry")
    with pytest.raises(ProtocolError) as e:
        decode(msgpack.packb(m, use_bin_type=True))
    assert e.value.reason == "wrong_kind"
    del m["kind"]
    with pytest.raises(ProtocolError) as e:
        decode(msgpack.packb(m, use_bin_type=True), OwnshipState_type())
    assert e.value.reason == "missing_field"


def OwnshipState_type():
    from protocol import OwnshipState

    return OwnshipState


def test_a_batch_carries_its_step_and_host_into_every_action():
    b = ActionBatch(host="h1", step=3, t=15.0, actions=[
        Action("AC000", 3, 4, host="h1"), Action("AC001", 3, None, host=""),
        Action("AC002", 3, 6, Reroute("VP01", [(40.7, -74.0)]), host="h1")])
    got = decode(encode(b, SIM))
    assert [(a.acid, a.action, a.reroute, a.host, a.step, a.t) for a in got.actions] == [
        (a.acid, a.action, a.reroute, "h1", 3, 15.0) for a in b.actions]
    with pytest.raises(ProtocolError, match="step"):
        encode(ActionBatch(host="h1", step=3, actions=[Action("AC000", 4, 1, host="h1")]), SIM)
    with pytest.raises(ProtocolError) as e:
        encode(ActionBatch(host="h1", step=3, actions=[Action("AC000", 3, True, host="h1")]), SIM)
    assert e.value.reason == "wrong_type"


def test_the_envelope_is_the_payloads_not_the_messages():
    import msgspec

    from protocol import decode_with_sim

    sim, st = decode_with_sim(encode(sample_state(), SIM))
    assert sim == SIM and st.sim is msgspec.UNSET and st.v is msgspec.UNSET and not st.obs.flags.writeable
