"""The secured deployment of docs/deploy.md with the shipped configs (docker/zenoh/): an ``aamcm router`` with
usrpwd and access control, processes that log in with their own identities, and what each identity cannot do."""

from __future__ import annotations

import json

import pytest

from protocol import ControlRequest, encode, keys
from protocol.zenoh_config import ConnectFailure
from sim_server.control import ControlClient, ControlError
from tests.integration.deploykit import SHORT, Deployment, wait_for

pytestmark = pytest.mark.timeout(150)

GARBAGE = b"\x00\xffnot msgpack"


@pytest.fixture
def dep(tmp_path):
    d = Deployment(tmp_path)
    try:
        yield d
    finally:
        d.close()


def one_line_error(r, *needles: str) -> None:
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr, r.stderr
    for n in needles:
        assert n in r.stderr, r.stderr


def test_no_credentials_or_a_wrong_password_is_refused(dep, tmp_path):
    dep.start_router()
    with pytest.raises(ConnectFailure, match="refused an anonymous session"):
        with dep.session(None, timeout=5):
            pass
    with pytest.raises(ConnectFailure, match="refused user 'viewer'"):
        with dep.session("viewer", password="not-the-password", timeout=5):
            pass
    with dep.session("viewer"):  # the right password opens
        pass
    # the command line says it in one line, exit status 2
    wrong = tmp_path / "wrong_password"
    wrong.write_text("not-the-password\n")
    ctl = ["ctl", "--sim-id", "nyc", *dep.client_args("operator"), "info", "--timeout", "5"]
    one_line_error(dep.cli(ctl, "operator", env={"AAMCM_ZENOH_PASSWORD_FILE": str(wrong)}),
                   "refused user 'operator'", dep.endpoint)
    one_line_error(dep.cli(ctl, None), "names zenoh user 'operator' but no password")
    one_line_error(dep.cli(["ctl", "--sim-id", "nyc", "--connect", dep.endpoint, "info", "--timeout", "5"]),
                   "refused an anonymous session")


def test_each_identity_can_do_its_job_and_nothing_else(dep):
    dep.start_router()
    nyc = dep.sim("nyc", "--window-h", "3", "--fleet", "10", "--wait-hosts", "1")
    lab = dep.sim("lab", "--window-h", "3", "--fleet", "10", "--start-paused")  # another sim on the same router
    h1 = dep.agent("nyc", "h1", "scripted:delay=0.05")
    h1.wait_line("claimed")
    k = keys.Keys("nyc")
    with dep.session("operator") as op, dep.session("viewer") as vw, dep.session("h2") as h2, \
            dep.session("h1") as h1s:
        octl = ControlClient(op, "nyc")
        octl.wait_server(20)
        info = wait_for(lambda: (d := octl.call("info").data)["counters"].get("actions_accepted", 0) > 0 and d,
                        what="h1's actions accepted through the router")
        assert set(info["hosts"]["h1"]) == set(info["aircraft"])
        lab_ctl = ControlClient(op, "lab")
        lab_ctl.wait_server(20)

        # the viewer hears the sim and reads info, but cannot act nor control
        frames = []
        sub = vw.declare_subscriber(k.frame(), lambda s: frames.append(1))
        vctl = ControlClient(vw, "nyc")
        assert vctl.call("info").data["sim"] == "nyc"
        with pytest.raises(ControlError, match="no reply"):
            vctl.request("pause", timeout=2.0)
        vw.put(k.actions("h1"), GARBAGE)
        vw.put(k.actions("viewer"), GARBAGE)
        wait_for(lambda: len(frames) > 3, what="frames delivered to the viewer")
        sub.undeclare()

        # h2 cannot act, claim or release as h1: the router drops it (ACL), the server refuses a payload that
        # names another host than its key
        h2.put(k.actions("h1"), GARBAGE)
        h2.put(k.action("h1", info["aircraft"][0]), GARBAGE)
        h2ctl = ControlClient(h2, "nyc")
        with pytest.raises(ControlError, match="no reply"):
            h2ctl.request("claim", {"host": "h1", "patterns": ["*"]}, timeout=2.0)
        with pytest.raises(ControlError, match="no reply"):
            h2ctl.request("release", {"host": "h1"}, timeout=2.0)
        forged = encode(ControlRequest("claim", {"host": "h1", "patterns": ["*"]}), "nyc")
        replies = list(h2.get(k.claim("h2"), payload=forged, timeout=5.0))
        assert replies and replies[0].ok is not None
        assert b"wrong_kind" in replies[0].ok.payload.to_bytes()
        h2.put(k.actions("h2"), GARBAGE)  # its own key: this one reaches the server

        # an agent of sim nyc cannot act on (or claim in) sim lab
        h1s.put(keys.Keys("lab").actions("h1"), GARBAGE)
        with pytest.raises(ControlError, match="no reply"):
            ControlClient(h1s, "lab").request("claim", {"host": "h1", "patterns": ["*"]}, timeout=2.0)
        h1s.put(k.actions("h1"), GARBAGE)  # its own sim: reaches nyc

        # what reached the server: exactly the messages on the senders' own keys
        info = wait_for(lambda: (d := octl.call("info").data)["errors"].get("garbage", 0) >= 2 and d,
                        what="the allowed garbage counted")
        assert info["errors"] == {"garbage": 2, "wrong_kind": 1}, info["errors"]
        assert info["host_details"]["h2"]["rejected"] == {"garbage": 1, "wrong_kind": 1}  # + the forged claim
        assert info["host_details"]["h1"]["rejected"] == {"garbage": 1}
        assert set(info["hosts"]["h1"]) == set(info["aircraft"])  # h1 still flies every aircraft
        assert info["counters"].get("claims") == 1
        lab_info = lab_ctl.call("info").data
        assert lab_info["errors"] == {} and lab_info["hosts"] == {}

        # the operator can pause and resume
        assert octl.call("pause").data["paused"] is True
        assert octl.call("info").data["paused"] is True
        k0 = octl.call("info").data["step"]
        assert octl.call("resume").data["paused"] is False
        wait_for(lambda: octl.call("info").data["step"] > k0, what="the sim stepping on after resume")
    assert nyc.returncode is None and lab.returncode is None and h1.returncode is None


def test_tls_with_a_certificate_made_here(tmp_path):
    dep = Deployment(tmp_path, tls=True)  # router-tls.json5: TLS only, usrpwd and access control as before
    try:
        dep.start_router()
        assert dep.endpoint.startswith("tls/")
        sim = dep.sim("nyc", *SHORT, "--wait-hosts", "1", "--exit-at-end")
        sim.wait_line("waiting for 1 agent host")
        r = dep.cli(["ctl", "--sim-id", "nyc", *dep.client_args("operator"), "info"], "operator")
        assert r.returncode == 0, r.stderr
        assert json.loads(r.stdout)["sim"] == "nyc"
        # a client that does not trust the router's certificate is refused in one line
        one_line_error(dep.cli(["ctl", "--sim-id", "nyc", *dep.client_args("operator"), "info", "--timeout", "5"],
                               "operator", env={"AAMCM_ZENOH_TLS_ROOT_CA": ""}), "TLS certificate", dep.endpoint)
        h1 = dep.agent("nyc", "h1", "heuristic")
        h1.wait_line("went away at the end of its run", timeout=60)
        assert sim.wait(30) == 0
        assert "steps 72" in sim.output()
    finally:
        dep.close()
