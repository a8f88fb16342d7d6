"""make_config: multicast scouting off, explicit endpoints; the shared CLI flags; a real loopback session."""

from __future__ import annotations

import argparse
import json
import socket
import time

import pytest

zenoh = pytest.importorskip("zenoh")

from protocol import ControlReply, ControlRequest, decode, decode_request, encode, keys  # noqa: E402
from protocol.zenoh_config import (  # noqa: E402
    BLOCK,
    PUBLISHER_QOS,
    add_zenoh_args,
    config_from_args,
    endpoints,
    make_config,
    zenoh_mode,
)


def get(cfg, key):
    return json.loads(cfg.get_json(key))


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_multicast_disabled_and_endpoints():
    cfg = make_config(listen=["tcp/127.0.0.1:7447"], connect=["tcp/127.0.0.1:7448"])
    assert get(cfg, "scouting/multicast/enabled") is False
    assert get(cfg, "listen/endpoints") == ["tcp/127.0.0.1:7447"]
    assert get(cfg, "connect/endpoints") == ["tcp/127.0.0.1:7448"]
    assert get(cfg, "mode") == "peer"


def test_defaults_are_explicit_loopback():
    peer = make_config()
    assert get(peer, "scouting/multicast/enabled") is False
    assert get(peer, "listen/endpoints") == ["tcp/127.0.0.1:0"]
    assert get(peer, "connect/endpoints") == []
    client = make_config(mode="client", connect="tcp/127.0.0.1:7447,tcp/127.0.0.1:7448")
    assert get(client, "mode") == "client"
    assert get(client, "listen/endpoints") == []
    assert get(client, "connect/endpoints") == ["tcp/127.0.0.1:7447", "tcp/127.0.0.1:7448"]


def test_config_file_cannot_enable_multicast(tmp_path):
    f = tmp_path / "z.json5"
    f.write_text(
        '{ mode: "client", connect: { endpoints: ["tcp/127.0.0.1:7999"] }, scouting: { multicast: { enabled: true } } }'
    )
    cfg = make_config(mode=None, config_file=f)
    assert get(cfg, "scouting/multicast/enabled") is False
    assert get(cfg, "mode") == "client"
    assert get(cfg, "connect/endpoints") == ["tcp/127.0.0.1:7999"]
    cfg = make_config(mode="peer", connect=["tcp/127.0.0.1:7000"], config_file=str(f))
    assert get(cfg, "mode") == "peer"
    assert get(cfg, "connect/endpoints") == ["tcp/127.0.0.1:7000"]
    assert get(cfg, "scouting/multicast/enabled") is False


def test_bad_inputs_raise_value_error(tmp_path):
    with pytest.raises(ValueError):
        make_config(mode="bogus")
    with pytest.raises(ValueError):
        make_config(listen=["not-an-endpoint"])
    with pytest.raises(ValueError):
        make_config(config_file=tmp_path / "missing.json5")
    bad = tmp_path / "bad.json5"
    bad.write_text("{ this is not json5")
    with pytest.raises(ValueError):
        make_config(config_file=bad)


def test_qos_constants():
    assert BLOCK == zenoh.CongestionControl.BLOCK
    assert PUBLISHER_QOS == {"congestion_control": zenoh.CongestionControl.BLOCK}


def test_cli_flags():
    p = argparse.ArgumentParser()
    add_zenoh_args(p)
    a = p.parse_args(["--listen", "tcp/127.0.0.1:7447", "--connect", "tcp/127.0.0.1:1,tcp/127.0.0.1:2",
                      "--connect", "tcp/127.0.0.1:3", "--zenoh-mode", "client", "--prefix", "lab/aamcm"])
    assert a.listen == ["tcp/127.0.0.1:7447"] and a.connect == ["tcp/127.0.0.1:1,tcp/127.0.0.1:2", "tcp/127.0.0.1:3"]
    assert endpoints(a.connect) == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2", "tcp/127.0.0.1:3"]
    assert a.zenoh_mode == "client" and a.zenoh_config is None and a.prefix == "lab/aamcm"
    cfg = config_from_args(a)
    assert get(cfg, "mode") == "client" and get(cfg, "scouting/multicast/enabled") is False
    assert get(cfg, "connect/endpoints") == ["tcp/127.0.0.1:1", "tcp/127.0.0.1:2", "tcp/127.0.0.1:3"]


def test_cli_mode_defaults():
    """The mode without --zenoh-mode: a config file's own; else the command's default; else peer when it listens,
    client when it only connects."""
    p = argparse.ArgumentParser()
    add_zenoh_args(p)
    assert zenoh_mode(p.parse_args([])) == "client"
    assert zenoh_mode(p.parse_args(["--listen", "tcp/127.0.0.1:7447"])) == "peer"
    assert zenoh_mode(p.parse_args(["--zenoh-config", "x.json5"])) is None
    assert get(config_from_args(p.parse_args(["--listen", "tcp/127.0.0.1:7447"])), "mode") == "peer"
    r = argparse.ArgumentParser()
    add_zenoh_args(r, default_mode="router")
    assert zenoh_mode(r.parse_args([])) == "router" and zenoh_mode(r.parse_args(["--zenoh-mode", "peer"])) == "peer"
    assert "default: router; a --zenoh-config file's mode" in " ".join(r.format_help().split())


def test_cli_flags_options_and_bad_endpoints(capsys):
    p = argparse.ArgumentParser()
    add_zenoh_args(p, listen=False, mode=False, config=False, prefix=False)
    assert vars(p.parse_args([])) == {"connect": []}
    for bad in ("127.0.0.1:7447", "tcp/127.0.0.1:70000", "tcp/127.0.0.1"):
        with pytest.raises(SystemExit) as e:
            p.parse_args(["--connect", bad])
        assert e.value.code == 2
        assert f"invalid endpoint {bad!r}" in capsys.readouterr().err


def test_cli_flags_beside_sim_mode():
    p = argparse.ArgumentParser()
    p.add_argument("--mode", choices=["lockstep", "fast", "realtime"], default="lockstep")
    add_zenoh_args(p)  # must not clash with the simulator's own --mode
    a = p.parse_args(["--mode", "fast", "--zenoh-mode", "client", "--zenoh-config", "x.json5"])
    assert a.mode == "fast" and a.zenoh_mode == "client" and a.zenoh_config == "x.json5"


def test_real_session_pub_sub_and_query():
    """A server peer on tcp/127.0.0.1 and a client: a BLOCK publisher and a ctl queryable work."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    sim = "zt"
    got: list = []
    with zenoh.open(make_config(listen=[ep])) as server:

        def on_query(q):
            req = decode_request(q.payload.to_bytes() if q.payload is not None else None, key=str(q.key_expr), sim=sim)
            q.reply(q.key_expr, encode(ControlReply(True, data={"verb": req.verb}, step=0, t=0.0), sim))

        qbl = server.declare_queryable(keys.Keys(sim).ctl("info"), on_query)
        try:
            with zenoh.open(make_config(mode="client", connect=[ep])) as client:
                sub = client.declare_subscriber(keys.Keys(sim).clock(), lambda s: got.append(s.payload.to_bytes()))
                pub = server.declare_publisher(keys.Keys(sim).clock(), **PUBLISHER_QOS)
                deadline = time.monotonic() + 10  # samples put before the subscription reaches the server are lost
                while not pub.matching_status.matching:
                    assert time.monotonic() < deadline, "the client's subscription never reached the server"
                    time.sleep(0.01)
                from protocol import Clock

                for i in range(3):
                    pub.put(encode(Clock(i, 5.0 * i, "lockstep", False, 0, time.time()), sim))
                replies = list(
                    client.get(keys.Keys(sim).ctl("info"), payload=encode(ControlRequest("info"), sim), timeout=5.0)
                )
                deadline = time.time() + 3
                while len(got) < 3 and time.time() < deadline:
                    time.sleep(0.02)
                pub.undeclare()
                sub.undeclare()
        finally:
            qbl.undeclare()
    assert [decode(b).step for b in got] == [0, 1, 2]
    assert len(replies) == 1 and replies[0].ok is not None
    rep = decode(replies[0].ok.payload.to_bytes(), ControlReply, sim=sim)
    assert rep.ok and rep.data == {"verb": "info"}


def test_conformance_live_watch():
    import threading

    from protocol.conformance import check_live, sample_frame, sample_state

    ep = f"tcp/127.0.0.1:{free_port()}"
    sim = "live"
    stop = threading.Event()
    with zenoh.open(make_config(listen=[ep])) as server:

        def publish():
            while not stop.is_set():
                server.put(keys.Keys(sim).frame(), encode(sample_frame(3), sim), **PUBLISHER_QOS)
                server.put(keys.Keys(sim).state("AC002"), encode(sample_state("AC001"), sim), **PUBLISHER_QOS)
                stop.wait(0.05)

        th = threading.Thread(target=publish)
        th.start()
        try:
            results = check_live(sim, [ep], seconds=0.8)
        finally:
            stop.set()
            th.join()
    by_name = {r.name: r for r in results}
    assert by_name["live frame"].ok
    assert not by_name["live rejected wrong_kind"].ok
