"""Every rejection reason produced by a constructed bad payload, and the server-side semantic checks."""

from __future__ import annotations

import math
import pickle

import msgpack
import numpy as np
import pytest

from protocol import (
    MAX_PAYLOAD,
    OBS_DIM,
    REASONS,
    Action,
    ActionBatch,
    ControlRequest,
    ErrorCounter,
    ErrorReport,
    Event,
    OwnshipState,
    ProtocolError,
    Reroute,
    check_action,
    check_batch,
    check_request,
    decode,
    encode,
)
from protocol.conformance import SIM, bad_payloads, check_all, main, sample_messages, sample_state


def pack(d) -> bytes:
    return msgpack.packb(d, use_bin_type=True)


def good_state_map() -> dict:
    return msgpack.unpackb(encode(sample_state(), SIM), raw=False)


def good_action_map() -> dict:
    return msgpack.unpackb(encode(sample_messages()["action_reroute"], SIM), raw=False)


def reason_of(payload, expect=None, **kw) -> str:
    with pytest.raises(ProtocolError) as ei:
        decode(payload, expect, **kw)
    assert isinstance(ei.value, ValueError)
    assert ei.value.reason in REASONS
    return ei.value.reason


# ---- the structural reasons, one constructed payload each ----


def test_random_garbage_bytes():
    rng = np.random.default_rng(0)
    for _ in range(50):
        payload = b"\xc1" + rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8).tobytes()
        assert reason_of(payload) == "garbage"


def test_garbage_fuzz_never_escapes_as_another_exception():
    rng = np.random.default_rng(1)
    good = encode(sample_state(), SIM)
    for _ in range(300):
        b = bytearray(good)
        for i in rng.integers(0, len(b), 5):
            b[i] = int(rng.integers(0, 256))
        try:
            decode(bytes(b))
        except ProtocolError as e:
            assert e.reason in REASONS


def test_valid_msgpack_of_wrong_type():
    assert reason_of(pack([1, 2, 3])) == "wrong_type"
    assert reason_of(pack("state")) == "wrong_type"
    assert reason_of(pack(None)) == "wrong_type"
    d = good_state_map()
    d["lat"] = "40.7"
    assert reason_of(pack(d)) == "wrong_type"


def test_schema_version_99():
    d = good_state_map()
    d["v"] = 99
    assert reason_of(pack(d)) == "schema_version"
    d["v"] = "1"
    assert reason_of(pack(d)) == "wrong_type"


def test_nan_in_obs():
    st = sample_state()
    st.obs = st.obs.copy()
    st.obs[17] = np.nan
    assert reason_of(encode(st, SIM, check=False)) == "non_finite"
    d = good_state_map()
    obs = np.zeros(OBS_DIM, "<f4")
    obs[3] = -np.inf
    d["obs"]["data"] = obs.tobytes()
    assert reason_of(pack(d)) == "non_finite"


def test_inf_in_waypoint():
    d = good_action_map()
    d["reroute"]["waypoints"][0][1] = math.inf
    assert reason_of(pack(d)) == "non_finite"
    d = good_state_map()
    d["route"][0][0] = float("nan")
    assert reason_of(pack(d)) == "non_finite"


@pytest.mark.parametrize("bad", [7, -1, 100])
def test_action_out_of_range(bad):
    d = good_action_map()
    d["action"] = bad
    assert reason_of(pack(d)) == "out_of_range"
    b = msgpack.unpackb(encode(sample_messages()["actions"], SIM), raw=False)
    b["actions"][1]["action"] = bad
    assert reason_of(pack(b)) == "out_of_range"


def test_oversized_payload():
    payload = encode(Event("info", 0, 0.0, None, {"blob": b"\0" * (MAX_PAYLOAD - 200)}), SIM)
    assert len(payload) <= MAX_PAYLOAD and decode(payload).kind == "info"
    big = pack({"v": 1, "sim": SIM, "kind": "event", "blob": b"\0" * MAX_PAYLOAD})
    assert reason_of(big) == "oversized"
    with pytest.raises(ProtocolError) as ei:
        encode(Event("info", 0, 0.0, None, {"blob": b"\0" * MAX_PAYLOAD}), SIM)
    assert ei.value.reason == "oversized"


def test_wrong_sim_id():
    payload = encode(sample_state(), "sim-b")
    assert reason_of(payload, sim="sim-a") == "wrong_sim"
    assert decode(payload, sim="sim-b").acid == "AC001"
    d = good_state_map()
    d["sim"] = "a/b"
    assert reason_of(pack(d)) == "wrong_type"


@pytest.mark.parametrize("field", ["v", "kind", "sim", "acid", "step", "t", "obs", "lat", "route", "mode"])
def test_missing_field(field):
    d = good_state_map()
    del d[field]
    assert reason_of(pack(d)) == "missing_field"


def test_wrong_kind_when_expect_given():
    payload = encode(sample_state(), SIM)
    assert reason_of(payload, Action) == "wrong_kind"
    assert reason_of(payload, (Action, ActionBatch)) == "wrong_kind"
    assert isinstance(decode(payload, (Action, OwnshipState)), OwnshipState)
    d = good_state_map()
    d["kind"] = "telemetry"
    assert reason_of(pack(d)) == "wrong_kind"


def test_out_of_range_fields():
    for field, value in (("lat", 90.5), ("lon", -181.0), ("p_casualty", 1.5), ("step", -1), ("t", -5.0)):
        d = good_state_map()
        d[field] = value
        assert reason_of(pack(d)) == "out_of_range", field


@pytest.mark.parametrize("name,payload,reason,expect", bad_payloads(), ids=[b[0] for b in bad_payloads()])
def test_conformance_bad_payloads(name, payload, reason, expect):
    assert reason_of(payload, expect, sim=SIM) == reason


def test_missing_field_per_message_matches_docs():
    """Removing a field gives missing_field exactly when docs/protocol.md marks it required."""
    from protocol.doc_tables import message_fields, wire_name, wire_optional

    fl = message_fields()
    for name, msg in sample_messages().items():
        if name != msg.KIND:
            continue
        cls = type(msg).__name__
        base = msgpack.unpackb(encode(msg, SIM), raw=False)
        for field, _, _ in fl[cls]:
            wire = wire_name(type(msg), field)
            d = dict(base)
            d.pop(wire)
            if cls == "Frame" and field.startswith("route_"):  # optional as a pair
                d.pop("route_len", None)
                d.pop("route_latlon", None)
            if wire_optional(type(msg), field):
                decode(pack(d))
            else:
                assert reason_of(pack(d)) == "missing_field", (cls, field)


# ---- semantic checks ----

KNOWN = {"AC001", "AC002", "AC003"}
OWNERS = {"AC001": "h1", "AC002": "h2"}
VPS = {"VP00", "VP01"}


def sem(a: Action, **kw) -> str | None:
    args = dict(step=10, known_aircraft=KNOWN, owner_of=OWNERS, vertiport_ids=VPS)
    args.update(kw)
    try:
        check_action(a, **args)
    except ProtocolError as e:
        return e.reason
    return None


def test_check_action_accepts():
    assert sem(Action("AC001", 10, 3, None, "h1")) is None
    assert sem(Action("AC001", 10, None, Reroute("VP01", [(40.7, -74.0)]), "h1")) is None
    assert sem(Action("AC003", 10, 3, None, "h9"), owner_of=None) is None  # no ownership check


def test_check_action_reasons():
    assert sem(Action("AC404", 10, 3, None, "h1")) == "unknown_aircraft"
    assert sem(Action("AC001", 9, 3, None, "h1")) == "stale_step"
    assert sem(Action("AC001", 11, 3, None, "h1")) == "future_step"
    assert sem(Action("AC002", 10, 3, None, "h1")) == "not_owner"
    assert sem(Action("AC003", 10, 3, None, "h1")) == "not_owner"  # unclaimed
    assert sem(Action("AC001", 10, 7, None, "h1")) == "out_of_range"
    assert sem(Action("AC001", 10, -1, None, "h1")) == "out_of_range"
    assert sem(Action("AC001", 10, 5, None, "h1"), n_actions=5) == "out_of_range"
    assert sem(Action("AC001", 10, 2.0, None, "h1")) == "wrong_type"
    assert sem(Action("AC001", 10, None, Reroute("VP99", []), "h1")) == "out_of_range"
    assert sem(Action("AC001", 10, None, Reroute("VP00", [(math.inf, 0.0)]), "h1")) == "non_finite"
    assert sem(Action("AC001", 10, None, Reroute("VP00", [(math.nan, 0.0)]), "h1")) == "non_finite"
    assert sem(Action("AC001", 10, None, Reroute("VP00", [(95.0, 0.0)]), "h1")) == "out_of_range"
    assert sem(Action("AC001", 10, None, Reroute("VP00", [(0.0, -180.5)]), "h1")) == "out_of_range"
    assert sem(Action("AC001", 10, None, Reroute("VP00", [(0.0, 0.0)] * 5000), "h1")) == "oversized"


def test_check_action_host_override_and_callable_owner():
    a = Action("AC001", 10, 3, None, "")
    assert sem(a) == "not_owner"
    assert sem(a, host="h1") is None
    assert sem(Action("AC001", 10, 3, None, "h1"), owner_of=lambda acid: "h1") is None
    assert sem(a, owner_of=lambda acid: None, host="h1") == "not_owner"


def test_check_batch_partial():
    b = ActionBatch(
        "h1",
        10,
        [
            Action("AC001", 10, 1, None, "h1"),
            Action("AC002", 10, 1, None, "h1"),
            Action("AC001", 10, 2, None, "h1"),
            Action("AC404", 10, 2, None, "h1"),
        ],
    )
    ok, bad = check_batch(b, step=10, known_aircraft=KNOWN, owner_of=OWNERS)
    assert [a.action for a in ok] == [1]
    assert [e.reason for e in bad] == ["not_owner", "out_of_range", "unknown_aircraft"]


def test_check_request():
    check_request(ControlRequest("info"))
    check_request(ControlRequest("reset", {"seed": 3, "task": "T3", "energy": [20, 90]}), "reset")
    check_request(ControlRequest("claim", {"host": "h1", "patterns": ["AC0*"], "extra": 1}))
    cases = [
        (ControlRequest("info"), "reset", "wrong_kind"),
        (ControlRequest("fly"), None, "wrong_kind"),
        (ControlRequest("stack"), None, "missing_field"),
        (ControlRequest("stack", {"command": 5}), None, "wrong_type"),
        (ControlRequest("step", {"n": True}), None, "wrong_type"),
        (ControlRequest("step", {"n": 0}), None, "out_of_range"),
        (ControlRequest("claim", {"host": "h/1", "patterns": ["*"]}), None, "wrong_type"),
        (ControlRequest("claim", {"host": "h1", "patterns": [""]}), None, "wrong_type"),
        (ControlRequest("claim", {"host": "h1"}), None, "missing_field"),
        (ControlRequest("reset", {"energy": [90, 20]}), None, "out_of_range"),
        (ControlRequest("reset", {"energy": [20]}), None, "wrong_type"),
        (ControlRequest("swap"), None, "missing_field"),
    ]
    for req, verb, reason in cases:
        with pytest.raises(ProtocolError) as ei:
            check_request(req, verb)
        assert ei.value.reason == reason, req


# ---- ProtocolError and ErrorCounter ----


def test_protocol_error():
    e = ProtocolError("stale_step", "step 3 < 4", field="step")
    assert isinstance(e, ValueError) and e.reason == "stale_step" and str(e) == "stale_step: step 3 < 4"
    e2 = pickle.loads(pickle.dumps(e))
    assert (e2.reason, e2.detail, e2.field) == ("stale_step", "step 3 < 4", "step")
    with pytest.raises(ValueError):
        ProtocolError("because")


def test_error_counter():
    c = ErrorCounter()
    reports = [c.record(ProtocolError("garbage", "x"), "aamcm/s/ac/A/action", step=4, t=20.0) for _ in range(9)]
    sent = [r for r in reports if r is not None]
    assert [r.count for r in sent] == [1, 2, 4, 8]
    assert all(isinstance(r, ErrorReport) and r.reason == "garbage" and r.step == 4 for r in sent)
    assert decode(encode(sent[0], SIM)) == sent[0]
    c.add("stale_step")
    assert c.total == 10 and c["garbage"] == 9 and c.snapshot() == {"garbage": 9, "stale_step": 1}
    c.merge({"wrong_sim": 2})
    assert c["wrong_sim"] == 2
    with pytest.raises(ValueError):
        c.add("nope")
    every = ErrorCounter(throttle=False)
    assert all(every.record(ProtocolError("oversized")) is not None for _ in range(5))


# ---- the conformance module ----


def test_conformance_self_test_passes():
    results = check_all()
    failed = [r.line() for r in results if not r.ok]
    assert not failed, failed


def test_conformance_main(capsys, tmp_path):
    assert main([]) == 0
    out = capsys.readouterr().out
    assert "FAIL" not in out and "checks passed" in out
    assert main(["--write-vectors", str(tmp_path), "-q"]) == 0
    valid = sorted((tmp_path / "valid").glob("*.msgpack"))
    assert len(valid) == len(sample_messages())
    assert main(["--check", *map(str, valid), "--sim", SIM]) == 0
    assert main(["--check", str(tmp_path / "invalid" / "garbage_random.msgpack")]) == 1
    import json

    manifest = json.loads((tmp_path / "manifest.json").read_text())
    for name, spec in manifest["invalid"].items():
        payload = (tmp_path / "invalid" / f"{name}.msgpack").read_bytes()
        from protocol import MESSAGE_TYPES

        expect = MESSAGE_TYPES[spec["expect"]] if spec["expect"] else None
        assert reason_of(payload, expect, sim=spec["sim"]) == spec["reason"]


def test_conformance_checks_fail_a_wrong_implementation_under_python_O():
    """The checks raise (CheckFailed), they do not assert: under ``python -O`` a wrong encoder and a lax
    decoder still fail them."""
    import subprocess
    import sys
    from pathlib import Path

    code = (
        "import msgpack\n"
        "from protocol.codec import decode, encode\n"
        "from protocol.conformance import check_rejections, check_roundtrip\n"
        "def wrong_sim(msg, sim):\n"
        "    raw = msgpack.unpackb(encode(msg, sim), raw=False)\n"
        "    raw['sim'] = 'other'\n"
        "    return msgpack.packb(raw)\n"
        "def lax(payload, expect=None, sim=None):\n"
        "    return None\n"
        "rt, rj = check_roundtrip(enc=wrong_sim), check_rejections(dec=lax)\n"
        "print(sum(not r.ok for r in rt), len(rt), sum(not r.ok for r in rj), len(rj))\n"
        "print(rt[0].line())\n"
    )
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, "-O", "-c", code], cwd=root, capture_output=True, text=True, check=True,
                         env={"PYTHONPATH": str(root), "PATH": ""}).stdout.splitlines()
    failed_rt, n_rt, failed_rj, n_rj = map(int, out[0].split())
    assert failed_rt == n_rt > 0 and failed_rj == n_rj > 0
    assert out[1].startswith("FAIL") and "sim='other'" in out[1]


def test_check_action_accepts_numpy_scalars_in_process():
    a = Action("AC001", np.int64(10), np.int64(4), Reroute("VP00", [(np.float32(40.5), np.float64(-74.0))]), "h1")
    assert sem(a) is None
    assert sem(Action("AC001", 10, np.int64(7), None, "h1")) == "out_of_range"
    assert sem(Action("AC001", 10, np.bool_(True), None, "h1")) == "wrong_type"


def test_protocol_error_is_an_aamcm_error():
    from sim_server.core.errors import AamcmError

    assert issubclass(ProtocolError, AamcmError) and issubclass(ProtocolError, ValueError)
