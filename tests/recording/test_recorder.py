"""The MCAP recorder and reader: layout, metadata, CRCs, truncation, a killed recorder, bad paths."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import msgpack
import pytest
from mcap.reader import NonSeekingReader, make_reader

from protocol import keys as K
from protocol.codec import decode, encode
from protocol.messages import Action, ActionBatch, Event, Frame
from sim_server.cli import main
from sim_server.recording import Recorder, RecordingError, layout, read_recording
from tests.recording.reckit import SIM, _cached, synthetic_recording

ROOT = Path(__file__).resolve().parents[2]
KEYS = K.Keys(SIM)


@pytest.fixture(scope="module")
def rec_path(tmp_path_factory) -> Path:
    return synthetic_recording(tmp_path_factory.mktemp("rec"), states=True)


def test_roundtrip_every_message_in_order(rec_path):
    sent = _cached(1, True)
    rec = read_recording(rec_path)
    assert rec.complete and rec.stop_reason is None
    assert len(rec.messages) == len(sent)
    for m, (key, payload, t) in zip(rec.messages, sent, strict=True):
        assert m.key == key
        assert m.payload == payload
        assert m.log_time_ns == round(t * 1e9)
    kinds = {m.kind for m in rec.messages}
    assert {"frame", "state", "clock", "events", "actions", "applied"} <= kinds


def test_one_channel_per_kind_with_schemas(rec_path):
    rec = read_recording(rec_path)
    by_kind: dict[str, list] = {}
    for c in rec.channels.values():
        by_kind.setdefault(c.kind, []).append(c)
    assert all(len(v) == 1 for v in by_kind.values()), by_kind
    assert by_kind["state"][0].topic == f"aamcm/{SIM}/ac/*/state"
    assert by_kind["actions"][0].topic == f"aamcm/{SIM}/host/*/actions"
    assert by_kind["host_events"][0].topic == KEYS.host_events("synthetic")  # the host's own agent_switch
    assert by_kind["applied"][0].topic == KEYS.applied()
    for c in rec.channels.values():
        assert c.message_encoding == "msgpack"
        assert c.schema == f"aamcm.{layout.KIND_SCHEMA[c.kind]}"
    with open(rec_path, "rb") as f:
        summary = make_reader(f).get_summary()
    for s in summary.schemas.values():
        assert s.encoding == "jsonschema"
        doc = json.loads(s.data)
        assert doc["title"] == s.name
    frame_schema = json.loads(next(s for s in summary.schemas.values() if s.name == "aamcm.Frame").data)
    assert {"v", "sim", "kind", "step", "t", "acids", "obs", "energy_kwh"} <= set(frame_schema["required"])


def test_metadata_holds_the_run(rec_path):
    rec = read_recording(rec_path)
    head = rec.meta(layout.META_RECORDING)[0]
    assert head["format"] == layout.FORMAT and head["schema_version"] == 2
    resets = rec.meta(layout.META_RESET)
    assert len(resets) == 1
    r = resets[0]
    assert r["seed"] == 1 and r["day"] == 0 and r["task"] == "T3" and r["scenario"] == "nyc"
    assert r["config"]["traffic"]["fleet_size"] == 20
    assert "loss_of_control" in r["plugins"] and r["version"]
    assert rec.resets()[0]["config"] == r["config"]


def test_mcap_library_reads_it_with_crc_checks(rec_path):
    n = len(read_recording(rec_path).messages)
    with open(rec_path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        stats = reader.get_summary().statistics
        assert stats.message_count == n
        assert sum(1 for _ in reader.iter_messages(log_time_order=False)) == n
        assert {m.name for m in reader.iter_metadata()} == {layout.META_RECORDING, layout.META_RESET}
    with open(rec_path, "rb") as f:
        assert sum(1 for _ in NonSeekingReader(f, validate_crcs=True).iter_messages(log_time_order=False)) == n


def test_a_flipped_byte_is_a_crc_error(tmp_path, rec_path):
    data = bytearray(rec_path.read_bytes())
    rec = read_recording(rec_path)
    c = rec.chunks[len(rec.chunks) // 2]
    data[c.offset + c.length // 2] ^= 0xFF
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    r = read_recording(bad)
    assert not r.complete
    before = sum(ch.messages for ch in rec.chunks[: len(rec.chunks) // 2])
    assert len(r.messages) == before
    assert r.messages == rec.messages[:before]


def test_truncated_file_reads_up_to_its_last_complete_chunk(tmp_path, rec_path):
    full = read_recording(rec_path)
    assert len(full.chunks) >= 5
    data = rec_path.read_bytes()
    cut = int(len(data) * 0.6)
    part = tmp_path / "cut.mcap"
    part.write_bytes(data[:cut])
    r = read_recording(part)
    assert not r.complete and r.truncated
    assert "truncated" in r.stop_reason
    whole = [c for c in full.chunks if c.offset + c.length <= cut]
    expected = sum(c.messages for c in whole)
    assert len(r.messages) == expected > 0
    assert [(m.key, m.payload) for m in r.messages] == [(m.key, m.payload) for m in full.messages[:expected]]
    assert r.meta(layout.META_RESET)  # metadata written before the cut survives


def test_ident_keys_rebuilt_and_misfits_kept_raw(tmp_path):
    st = next(decode(p) for k, p, _ in _cached(1, True) if "/ac/" in k)
    good = encode(st, SIM)
    path = tmp_path / "raw.mcap"
    with Recorder(path) as rec:
        rec.write(KEYS.state(st.acid), good, 5.0, 1)
        rec.write(KEYS.state("AC099"), good, 5.0, 2)  # the payload names another aircraft
        rec.write(KEYS.action("h1", "AC001"), b"\xc1garbage", None, 3)  # not msgpack at all
        rec.write("aamcm/syn/something/new", msgpack.packb({"t": 7.5}), None, 4)
        rec.write_presence(KEYS.host_token("h1"), True, 5)
        act = encode(Action("AC001", 3, 5, host="h1"), SIM)
        rec.write(KEYS.action("h1", "AC001"), act, None, 6)  # both ids of the key in the payload
        rec.write(KEYS.action("h2", "AC001"), act, None, 7)  # the payload names another host than its key
    r = read_recording(path)
    assert [m.key for m in r.messages] == [KEYS.state(st.acid), KEYS.state("AC099"), KEYS.action("h1", "AC001"),
                                           "aamcm/syn/something/new", KEYS.host_token("h1"),
                                           KEYS.action("h1", "AC001"), KEYS.action("h2", "AC001")]
    assert [m.kind for m in r.messages] == ["state", "raw", "raw", "raw", "host", "action", "raw"]
    assert r.messages[3].log_time_ns == 7_500_000_000  # sim time taken from the payload's t
    assert r.messages[2].payload == b"\xc1garbage"
    assert r.messages[4].unpack()["alive"] is True


def test_unwritable_path_and_full_disk_fail_at_start(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(RecordingError, match="cannot"):
        Recorder(blocker / "sub" / "x.mcap")
    with pytest.raises(RecordingError, match="directory"):
        Recorder(tmp_path)
    with pytest.raises(RecordingError, match="free"):
        Recorder(tmp_path / "x.mcap", min_free_bytes=1 << 62)
    assert not (tmp_path / "x.mcap").exists()


def test_record_cli_bad_output_exits_2_before_any_session(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    rc = main(["record", "--sim-id", "s1", "--connect", "tcp/127.0.0.1:9", "--out", str(blocker / "x.mcap")])
    assert rc == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--out" in err and "x.mcap" in err and "cannot create the folder" in err


def test_not_an_mcap_file(tmp_path):
    p = tmp_path / "x.mcap"
    p.write_bytes(b"hello, world")
    with pytest.raises(RecordingError, match="not an MCAP"):
        read_recording(p)
    with pytest.raises(RecordingError, match="no such file"):
        read_recording(tmp_path / "missing.mcap")


_KILLED_WRITER = """
import sys, time
from sim_server.recording import Recorder
from tests.recording.reckit import _cached
msgs = _cached(1, False)
rec = Recorder(sys.argv[1], chunk_size=16 * 1024, flush_interval_s=0.05)
print("ready", flush=True)
i = 0
while True:
    k, p, t = msgs[i % len(msgs)]
    rec.write(k, p, t)
    i += 1
    if i == 300:
        print("written", flush=True)
    time.sleep(0.001)
"""


def _wait_readable(path, *, at_least: int, writer: subprocess.Popen, timeout: float = 60.0) -> int:
    """The number of messages readable in the file that ``writer`` is still writing, once it is ``at_least``."""
    deadline = time.monotonic() + timeout
    while True:
        try:
            n = len(read_recording(path, validate_crcs=False).messages)
        except RecordingError:
            n = 0  # not even the header on disk yet
        if n >= at_least:
            return n
        assert writer.poll() is None, "the writer died"
        assert time.monotonic() < deadline, f"only {n} of {at_least} messages reached the disk in {timeout} s"
        time.sleep(0.01)


def test_recorder_killed_with_sigkill_leaves_a_readable_file(tmp_path):
    path = tmp_path / "killed.mcap"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-c", _KILLED_WRITER, str(path)], cwd=ROOT, env=env,
                         stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "ready"
        assert p.stdout.readline().strip() == "written"
        # the writer flushes on its own while it writes (every 50 ms of wall time, or a full 16 KiB chunk):
        # wait until the file on disk holds the 300 messages written so far, then kill it mid-write
        on_disk = _wait_readable(path, at_least=300, writer=p)
    finally:
        p.send_signal(signal.SIGKILL)
        p.wait(10)
    r = read_recording(path)
    assert not r.complete
    assert len(r.messages) >= on_disk >= 300  # the kill loses nothing already flushed, only the open chunk
    assert r.meta(layout.META_RESET)
    first = decode(r.messages[0].payload)
    assert isinstance(first, Event) and first.kind == "reset"
    assert any(isinstance(decode(m.payload), Frame) for m in r.messages)
    assert any(isinstance(decode(m.payload), ActionBatch) for m in r.messages)
