"""The viewer's HTTP server (stdlib): the page and its files, the stream, the API, and what it refuses."""

from __future__ import annotations

import http.client
import json

import pytest

from sim_server.recording.reader import read_recording
from sim_server.view.player import RecordingPlayer
from sim_server.view.server import ViewServer
from tests.view.viewkit import small_recording


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    rec = read_recording(small_recording(tmp_path_factory.mktemp("rec") / "s.mcap", task="T3"))
    s = ViewServer(RecordingPlayer(rec), port=0)
    s.start()
    try:
        yield s
    finally:
        s.close()


def _req(s: ViewServer, method: str, path: str, body: bytes | None = None, host: str | None = None):
    c = http.client.HTTPConnection("127.0.0.1", s.port, timeout=10)
    headers = {"Host": host or f"127.0.0.1:{s.port}"}
    if body is not None:
        headers["Content-Type"] = "application/json"
    c.request(method, path, body=body, headers=headers)
    r = c.getresponse()
    data = r.read()
    c.close()
    return r.status, r.getheader("Content-Type"), data


def test_page_and_files(server) -> None:
    st, ct, html = _req(server, "GET", "/")
    assert st == 200 and ct.startswith("text/html")
    assert b"/static/view.js" in html and b"http" not in html.replace(b"http-equiv", b"")  # nothing external
    for name, kind in (("view.js", "text/javascript"), ("view.css", "text/css")):
        st, ct, body = _req(server, "GET", f"/static/{name}")
        assert st == 200 and ct.startswith(kind) and body
        assert b"https://" not in body and b"http://" not in body
    assert _req(server, "GET", "/static/../server.py")[0] == 404
    assert _req(server, "GET", "/static/nope.js")[0] == 404
    assert _req(server, "GET", "/nope")[0] == 404


def test_refuses_other_hosts(server) -> None:
    assert _req(server, "GET", "/", host="evil.example:80")[0] == 403
    assert _req(server, "POST", "/api/control", b'{"play": true}', host="evil.example")[0] == 403


def test_state_stream_and_control(server) -> None:
    st, _, body = _req(server, "POST", "/api/control", json.dumps({"seek": 10}).encode())
    assert st == 200 and json.loads(body)["player"]["index"] == 10
    st, _, body = _req(server, "GET", "/api/state")
    snap = json.loads(body)
    assert st == 200 and snap["hello"]["mode"] == "recording" and snap["frame"]["acid"]
    acid = snap["frame"]["acid"][0]
    st, _, body = _req(server, "GET", f"/api/aircraft?acid={acid}")
    assert st == 200 and json.loads(body)["aircraft"]["acid"] == acid
    assert _req(server, "GET", "/api/aircraft?acid=NOPE")[0] == 404
    assert _req(server, "POST", "/api/control", b"not json")[0] == 400
    assert _req(server, "POST", "/api/control", b"[1, 2]")[0] == 400
    assert _req(server, "POST", "/api/control", b'{"speed": -1}')[0] == 409
    # the stream: first event is the whole state
    c = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
    c.request("GET", "/api/stream", headers={"Host": f"127.0.0.1:{server.port}"})
    r = c.getresponse()
    assert r.status == 200 and r.getheader("Content-Type") == "text/event-stream"
    line = r.fp.readline()
    assert line.startswith(b"data: ")
    first = json.loads(line[6:])
    assert first["hello"]["mode"] == "recording" and first["player"]["index"] == 10
    c.close()
