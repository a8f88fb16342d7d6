"""Round trips of every message kind, the wire layout, and the codec's strictness."""

from __future__ import annotations

import math
import struct

import msgpack
import numpy as np
import pytest

from protocol import (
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
    OwnshipState,
    ProtocolError,
    Reroute,
    decode,
    decode_request,
    decode_with_sim,
    encode,
    keys,
    same,
)
from protocol.conformance import SIM, sample_frame, sample_messages, sample_state

SAMPLES = sample_messages()


def raw(payload: bytes) -> dict:
    return msgpack.unpackb(payload, raw=False)


def pack(d) -> bytes:
    return msgpack.packb(d, use_bin_type=True)


def reason_of(payload: bytes, expect=None, **kw) -> str:
    with pytest.raises(ProtocolError) as ei:
        decode(payload, expect, **kw)
    return ei.value.reason


@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_roundtrip_every_message(name):
    msg = SAMPLES[name]
    payload = encode(msg, SIM)
    back = decode(payload, type(msg), sim=SIM)
    assert type(back) is type(msg)
    assert same(msg, back)
    d = raw(payload)
    assert d["v"] == SCHEMA_VERSION == 2
    assert d["sim"] == SIM
    assert d["kind"] == msg.KIND


def test_every_kind_sampled():
    from protocol import MESSAGE_TYPES

    assert {m.KIND for m in SAMPLES.values()} == set(MESSAGE_TYPES)


def test_step_and_time_in_envelope_where_meaningful():
    for name in ("state", "frame", "action", "actions", "event", "clock", "outcome"):
        d = raw(encode(SAMPLES[name], SIM))
        assert "step" in d and "t" in d, name


def test_decode_with_sim_and_expect_tuple():
    sim, msg = decode_with_sim(encode(SAMPLES["clock"], "lab-1"), (Clock, Event))
    assert sim == "lab-1" and isinstance(msg, Clock)


def test_obs_layout_is_little_endian_float32_bin():
    st = sample_state()
    d = raw(encode(st, SIM))
    assert d["obs"]["dtype"] == "<f4"
    assert d["obs"]["shape"] == [OBS_DIM]
    assert isinstance(d["obs"]["data"], bytes)
    assert d["obs"]["data"] == struct.pack(f"<{OBS_DIM}f", *st.obs.tolist())


def test_decoded_arrays_are_float32_and_read_only():
    f = decode(encode(sample_frame(4), SIM))
    assert f.obs.dtype == np.float32 and f.obs.shape == (4, OBS_DIM)
    assert f.lat.dtype == np.float64
    assert not f.obs.flags.writeable


@pytest.mark.parametrize("dim", [44, 50, 161])
def test_observation_width_follows_the_scenario(dim):
    """41 + 3 per vertiport: a 3-vertiport sim sends 50 features; any other width is refused both ways."""
    import msgspec

    from protocol.validation import ProtocolError

    f = sample_frame(2)
    f3 = msgspec.structs.replace(f, obs=np.arange(2 * dim, dtype=np.float32).reshape(2, dim))
    back = decode(encode(f3, SIM))
    assert back.obs.shape == (2, dim)
    np.testing.assert_array_equal(back.obs, f3.obs)
    st = msgspec.structs.replace(sample_state(), obs=np.ones(dim, np.float32))
    assert decode(encode(st, SIM)).obs.shape == (dim,)
    with pytest.raises(ProtocolError):
        encode(msgspec.structs.replace(f, obs=np.zeros((2, dim - 1), np.float32)), SIM)
    d = raw(encode(f3, SIM))
    d["obs"] = {"dtype": "<f4", "shape": [2, dim + 1], "data": b"\0" * 4 * 2 * (dim + 1)}
    with pytest.raises(ProtocolError, match="shape"):
        decode(msgpack.packb(d, use_bin_type=True))


def test_obs_float64_input_is_converted():
    st = sample_state()
    st.obs = st.obs.astype(np.float64)
    back = decode(encode(st, SIM))
    assert back.obs.dtype == np.float32
    np.testing.assert_array_equal(back.obs, st.obs.astype(np.float32))


def test_frame_states_roundtrip_and_routes():
    states = [sample_state(f"AC{i:03d}", 7, seed=i) for i in range(5)]
    states[2].route = []
    f = Frame.from_states(7, 35.0, states)
    back = decode(encode(f, SIM), Frame)
    assert len(back) == 5 and back.index("AC003") == 3
    for s, b in zip(states, back.states(), strict=True):
        assert same(s, b)
    assert back.route(2) == []
    assert back.route(4) == states[4].route


def test_frame_without_routes():
    f = decode(encode(sample_frame(3, routes=False), SIM))
    assert f.route_len is None and f.route_latlon is None
    assert f.route(1) == []


def test_frame_of_100_aircraft_and_a_100_action_batch_round_trip():
    """Speed is measured by benchmarks/codec_throughput.py; here only that the sizes it times decode intact."""
    states = [sample_state(f"AC{i:03d}", 3, seed=i) for i in range(100)]
    f = Frame.from_states(3, 15.0, states)
    assert same(decode(encode(f, SIM), Frame, sim=SIM), f)
    batch = ActionBatch("h1", 3, [Action(s.acid, 3, i % 7, None, "h1") for i, s in enumerate(states)])
    assert same(decode(encode(batch, SIM), ActionBatch), batch)


def test_batch_fills_step_and_host():
    b = ActionBatch("h7", 42, [Action("AC001", 42, 3), Action("AC002", 42, None, Reroute("VP01", [(40.0, -74.0)]))])
    back = decode(encode(b, SIM))
    assert [a.host for a in back.actions] == ["h7", "h7"]
    assert [a.step for a in back.actions] == [42, 42]
    assert back.actions[1].reroute == Reroute("VP01", [(40.0, -74.0)])
    d = raw(encode(b, SIM))
    assert set(d["actions"][0]) == {"acid", "action", "reroute"}


def test_batch_with_mixed_steps_refused_at_encode():
    b = ActionBatch("h1", 5, [Action("AC001", 4, 1)])
    with pytest.raises(ProtocolError):
        encode(b, SIM)
    b = ActionBatch("h1", 5, [Action("AC001", 5, 1, host="h2")])
    with pytest.raises(ProtocolError):
        encode(b, SIM)


def test_optional_fields_may_be_omitted():
    d = {"v": 2, "sim": SIM, "kind": "action", "acid": "AC001", "step": 3, "host": "h1"}
    a = decode(pack(d))
    assert a == Action("AC001", 3, None, None, "h1", None)
    d = {"v": 2, "sim": SIM, "kind": "ctl_request", "verb": "info"}
    assert decode(pack(d)) == ControlRequest("info", {})
    d = {"v": 2, "sim": SIM, "kind": "ctl_reply", "ok": True}
    assert decode(pack(d)) == ControlReply(True)


def test_unknown_fields_ignored():
    d = raw(encode(SAMPLES["clock"], SIM))
    d["x_new_optional_field"] = [1, 2]
    assert decode(pack(d)) == SAMPLES["clock"]


def test_int_accepted_for_float_but_bool_not_int():
    d = raw(encode(SAMPLES["clock"], SIM))
    d["t"] = 60
    assert decode(pack(d)).t == 60.0
    d["step"] = True
    assert reason_of(pack(d)) == "wrong_type"


def test_float_for_int_rejected():
    d = raw(encode(SAMPLES["action"], SIM))
    d["action"] = 3.0
    assert reason_of(pack(d)) == "wrong_type"


def test_free_form_maps_accept_numpy_and_reject_nan():
    e = Event("info", 1, 5.0, None, {"x": np.float32(1.5), "v": np.arange(3), "nested": {"k": (1, 2)}})
    back = decode(encode(e, SIM))
    assert back.data == {"x": 1.5, "v": [0, 1, 2], "nested": {"k": [1, 2]}}
    with pytest.raises(ProtocolError) as ei:
        encode(Event("info", 1, 5.0, None, {"x": float("nan")}), SIM)
    assert ei.value.reason == "non_finite"
    d = raw(encode(Event("info", 1, 5.0), SIM))
    d["data"] = {"deep": {"x": [1.0, math.inf]}}
    assert reason_of(pack(d)) == "non_finite"


def test_ext_types_rejected():
    d = raw(encode(Event("info", 1, 5.0), SIM))
    d["data"] = {"x": msgpack.ExtType(5, b"abc")}
    assert reason_of(pack(d)) == "wrong_type"


def test_encode_refuses_what_decode_would_reject():
    st = sample_state()
    st.obs = st.obs.copy()
    st.obs[0] = np.inf
    with pytest.raises(ProtocolError) as ei:
        encode(st, SIM)
    assert ei.value.reason == "non_finite"
    bad = encode(st, SIM, check=False)
    assert reason_of(bad) == "non_finite"
    with pytest.raises(ProtocolError) as ei:
        encode(Clock(1, 5.0, "turbo", False, 0, 0.0), SIM)
    assert ei.value.reason == "out_of_range"
    with pytest.raises(ProtocolError) as ei:
        encode(Event("explosion", 1, 5.0), SIM)
    assert ei.value.reason == "out_of_range"
    with pytest.raises(ProtocolError) as ei:
        encode(ErrorReport("because", "k", 1), SIM)
    assert ei.value.reason == "out_of_range"
    with pytest.raises(ProtocolError) as ei:
        encode(Action("AC/1", 1, 0, None, "h1"), SIM)
    assert ei.value.reason == "wrong_type"
    with pytest.raises(ProtocolError) as ei:
        encode(SAMPLES["clock"], "bad/sim")
    assert ei.value.reason == "wrong_type"
    with pytest.raises(ProtocolError) as ei:
        encode("not a message", SIM)
    assert ei.value.reason == "wrong_kind"


def test_obs_wrong_shape_refused_at_encode():
    st = sample_state()
    st.obs = np.zeros(127, np.float32)
    with pytest.raises(ProtocolError) as ei:
        encode(st, SIM)
    assert ei.value.reason == "wrong_type"


def test_frame_column_length_mismatch():
    d = raw(encode(sample_frame(3), SIM))
    d["modes"] = d["modes"][:2]
    assert reason_of(pack(d)) == "wrong_type"
    d = raw(encode(sample_frame(3), SIM))
    d["acids"] = ["AC000", "AC000", "AC001"]
    assert reason_of(pack(d)) == "out_of_range"
    d = raw(encode(sample_frame(3), SIM))
    d["lat"]["data"] = d["lat"]["data"][:-1]
    assert reason_of(pack(d)) == "wrong_type"
    d = raw(encode(sample_frame(3), SIM))
    d.pop("route_latlon")
    assert reason_of(pack(d)) == "missing_field"


def test_frame_nan_column_and_bad_route():
    f = sample_frame(3)
    f.energy_kwh = f.energy_kwh.copy()
    f.energy_kwh[1] = np.nan
    assert reason_of(encode(f, SIM, check=False)) == "non_finite"
    f = sample_frame(3)
    f.route_latlon = f.route_latlon.copy()
    f.route_latlon[0, 1] = 190.0
    assert reason_of(encode(f, SIM, check=False)) == "out_of_range"


def test_payload_types():
    payload = encode(SAMPLES["clock"], SIM)
    assert decode(bytearray(payload)) == SAMPLES["clock"]
    assert decode(memoryview(payload)) == SAMPLES["clock"]
    assert reason_of("not bytes") == "wrong_type"


def test_key_agreement():
    k = keys.Keys(SIM)
    st = encode(sample_state("AC001"), SIM)
    assert decode(st, key=k.state("AC001")).acid == "AC001"
    assert reason_of(st, key=k.state("AC002")) == "wrong_kind"
    assert reason_of(st, key=k.frame()) == "wrong_kind"
    assert reason_of(st, key=keys.Keys("other").state("AC001")) == "wrong_sim"
    assert reason_of(st, key="elsewhere/x") == "wrong_kind"
    batch = encode(SAMPLES["actions"], SIM)
    assert decode(batch, key=k.actions("h1")).host == "h1"
    assert reason_of(batch, key=k.actions("h2")) == "wrong_kind"
    req = encode(ControlRequest("pause"), SIM)
    assert decode(req, key=k.ctl("pause")).verb == "pause"
    assert reason_of(req, key=k.ctl("reset")) == "wrong_kind"
    swap = encode(ControlRequest("swap", {"kind": "heuristic"}), SIM)
    assert decode(swap, key=k.swap("h1")).verb == "swap"


def test_decode_request():
    k = keys.Keys(SIM)
    assert decode_request(None, key=k.ctl("info"), sim=SIM) == ControlRequest("info", {})
    assert decode_request(b"", key=k.ctl("resume")) == ControlRequest("resume", {})
    r = decode_request(encode(ControlRequest("step", {"n": 5}), SIM), key=k.ctl("step"), sim=SIM)
    assert r.args == {"n": 5}
    with pytest.raises(ProtocolError) as ei:
        decode_request(b"", key=k.ctl("stack"))  # stack needs a command
    assert ei.value.reason == "missing_field"
    with pytest.raises(ProtocolError) as ei:
        decode_request(encode(ControlRequest("step", {"n": "5"}), SIM), key=k.ctl("step"))
    assert ei.value.reason == "wrong_type"
    with pytest.raises(ProtocolError) as ei:
        decode_request(b"", key=k.frame())
    assert ei.value.reason == "wrong_kind"
    with pytest.raises(ProtocolError) as ei:
        decode_request(b"", key=keys.Keys("other").ctl("info"), sim=SIM)
    assert ei.value.reason == "wrong_sim"


def test_msgpack_limits_are_oversized():
    d = raw(encode(sample_state(), SIM))
    d["route"] = [[40.0, -74.0]] * 5000
    assert reason_of(pack(d)) == "oversized"
    assert reason_of(pack({"v": 1, "big": list(range(70000))})) == "oversized"


def test_reroute_waypoints_nil_means_none():
    d = raw(encode(SAMPLES["action_reroute"], SIM))
    d["reroute"]["waypoints"] = None
    assert decode(pack(d)).reroute == Reroute("VP03", [])


def test_ownship_state_fields_documented_types():
    st = decode(encode(sample_state(), SIM), OwnshipState)
    assert isinstance(st.route[0], tuple) and isinstance(st.lat, float) and isinstance(st.step, int)


def test_outcome_layout_and_strictness():
    from protocol import REWARD_TERMS, Outcome
    from protocol.conformance import sample_outcome
    from sim_server.core.simulation import REWARD_TERMS as CORE_TERMS

    assert REWARD_TERMS == CORE_TERMS and len(REWARD_TERMS) == 6
    o = sample_outcome(4, ended=(0, 3))
    d = raw(encode(o, SIM))
    assert d["kind"] == "outcome" and d["step"] == 12 and d["t"] == 65.0 and d["done"] is False
    assert d["terms"]["dtype"] == "<f8" and d["terms"]["shape"] == [4, 6]
    assert d["final_obs"]["dtype"] == "<f4" and d["final_obs"]["shape"] == [2, OBS_DIM]
    back = decode(encode(o, SIM), Outcome, sim=SIM, key=keys.Keys(SIM).outcome())
    assert same(o, back) and back.ended() == [0, 3] and len(back) == 4

    def bad(**changes):
        return pack({**d, **changes})

    assert reason_of(bad(terminals=["", "", "", ""])) == "wrong_type"  # final_obs has 2 rows for 0 ended
    assert reason_of(bad(terminals=["destination", "", "", "landed"])) == "out_of_range"
    assert reason_of(bad(acids=["AC000", "AC000", "AC002", "AC003"])) == "out_of_range"
    assert reason_of(bad(flights=["a", "b"])) == "wrong_type"
    assert reason_of(bad(done=1)) == "wrong_type"
    assert reason_of(bad(terms={"dtype": "<f8", "shape": [4, 5], "data": b"\0" * 160})) == "wrong_type"
    nan = np.array(o.reward)
    nan[1] = np.nan
    assert reason_of(bad(reward={"dtype": "<f8", "shape": [4], "data": nan.tobytes()})) == "non_finite"
    assert reason_of(encode(o, SIM), key=keys.Keys(SIM).frame()) == "wrong_kind"  # an outcome on the frame key
    with pytest.raises(ProtocolError):
        encode(Outcome(step=12, t=60.0, episode=1, acids=["AC001"], flights=["AC001.1"], reward=np.zeros(1),
                       terms=np.zeros((1, 6)), terminals=["window_end"], final_obs=np.zeros((0, OBS_DIM), np.float32),
                       done=True), SIM)  # the ended row has no final obs
