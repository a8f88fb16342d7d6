"""docker/: the compose file promises what docs/deploy.md says (checked by parsing it; no docker engine here), the
image is built the way the docs say, the shipped zenoh configs are the generator's, and the same topology — router,
recorder, sim, two agent hosts, each with its own identity — flies a verified episode on loopback."""

from __future__ import annotations

import re

import pytest

from protocol import access
from sim_server.cli import build_parser
from sim_server.recording.verify import verify_recording
from tests.integration.deploykit import ROOT, SHIPPED, Deployment

yaml = pytest.importorskip("yaml")

DOCKER = ROOT / "docker"
AAMCM_SERVICES = ("recorder", "sim", "h1", "h2", "operator")


@pytest.fixture(scope="module")
def compose() -> dict:
    return yaml.safe_load((DOCKER / "compose.yaml").read_text())


def test_shipped_zenoh_configs_are_the_generators():
    shipped = {p.name: p.read_text() for p in (DOCKER / "zenoh").glob("*.json5")}
    assert shipped == access.shipped_configs(), "run: python -m protocol.access shipped docker/zenoh"


def test_compose_services_healthchecks_volumes_configs_secrets(compose):
    s = compose["services"]
    assert set(s) == {"router", *AAMCM_SERVICES}
    # the router: the official image, its config mounted, its users as a secret, a healthcheck
    r = s["router"]
    assert r["image"].startswith("eclipse/zenoh:")
    assert r["command"] == ["-c", "/etc/zenoh/router.json5"]
    assert {"source": "zenoh_router", "target": "/etc/zenoh/router.json5"} in r["configs"]
    assert r["secrets"] == ["zenoh_users"]
    assert "/run/secrets/zenoh_users" in (DOCKER / "zenoh" / "router.json5").read_text()
    assert r["healthcheck"]["test"]
    # one aamcm image, built once
    built = [n for n, v in s.items() if "build" in v]
    assert built == ["sim"]
    assert s["sim"]["build"] == {"context": "..", "dockerfile": "docker/Dockerfile"}
    assert {s[n]["image"] for n in AAMCM_SERVICES} == {"aamcm:latest"}
    assert all(s[n].get("pull_policy") == "never" for n in AAMCM_SERVICES if n != "sim")
    for name in AAMCM_SERVICES:
        v = s[name]
        # a healthcheck (the operator is a one-shot tool), credentials from a mounted secret, its own config
        hc = v["healthcheck"]
        assert hc.get("disable") is True if name == "operator" else hc["test"][0] == "CMD"
        (secret,) = v["secrets"]
        assert v["environment"]["AAMCM_ZENOH_PASSWORD_FILE"] == f"/run/secrets/{secret}"
        (cfg,) = v["configs"]
        cmd = v["command"]
        assert cmd[cmd.index("--zenoh-config") + 1] == cfg["target"]
        user = cfg["target"].rsplit("/", 1)[-1].removesuffix(".json5")
        assert secret == f"{user}_password"
        assert v["depends_on"]["router"] == {"condition": "service_healthy"}
        assert not any(re.search(r"password|secret", a, re.I) and not a.startswith("/run") for a in cmd), cmd
    # the sim waits for its two hosts, after the recorder subscribed; recordings on a volume
    sim = s["sim"]["command"]
    assert sim[sim.index("--wait-hosts") + 1] == "2" and sim[sim.index("--wait-hosts-timeout") + 1] == "0"
    assert "--exit-at-end" in sim
    assert s["sim"]["depends_on"]["recorder"] == {"condition": "service_healthy"}
    assert "recordings:/recordings" in s["recorder"]["volumes"] and "recordings" in compose["volumes"]
    rec = s["recorder"]["command"]
    assert rec[rec.index("--out") + 1].startswith("/recordings/") and "--until-end" in rec
    # every config and secret is declared, and every config file exists
    used_cfg = {c["source"] for v in s.values() for c in v.get("configs", [])}
    used_sec = {x for v in s.values() for x in v.get("secrets", [])}
    assert used_cfg == set(compose["configs"]) and used_sec == set(compose["secrets"])
    for c in compose["configs"].values():
        assert (DOCKER / c["file"]).is_file(), c
    for name, sec in compose["secrets"].items():
        assert sec["file"] == f"./secrets/{name}"  # what `python -m protocol.access secrets docker/secrets` writes


def test_every_compose_command_parses_with_aamcm(compose):
    parser, _ = build_parser()
    for name in AAMCM_SERVICES:
        args = parser.parse_args(compose["services"][name]["command"])
        assert args.command == compose["services"][name]["command"][0]
        assert args.zenoh_config and not args.connect  # the endpoint comes from the role's config


def test_dockerfile_non_root_cpu_torch_layers_and_dockerignore():
    text = (DOCKER / "Dockerfile").read_text()
    lines = [ln for ln in text.splitlines() if ln and not ln.startswith("#")]
    assert any(ln.startswith("USER ") and "root" not in ln for ln in lines)
    assert "download.pytorch.org/whl/cpu" in text
    order = [i for i, ln in enumerate(lines) if ln.startswith("COPY")]
    assert lines[order[0]].startswith("COPY pyproject.toml")  # dependencies before the source
    deps = next(i for i, ln in enumerate(lines) if "requirements.txt" in ln)
    assert order[0] < deps < order[1]
    assert "--no-deps" in text
    ignore = (ROOT / ".dockerignore").read_text().splitlines()
    assert ignore[ignore.index("*")] == "*" and "!sim_server/" in ignore  # an allow-list: no .git, tests, runs


def compose_to_loopback(dep: Deployment, compose: dict, service: str, tmp) -> list[str]:
    """A compose service's command on this machine: shipped configs from docker/zenoh, outputs in ``tmp``,
    the router's loopback endpoint."""
    v = compose["services"][service]
    paths = {c["target"]: str(DOCKER / compose["configs"][c["source"]]["file"]) for c in v["configs"]}
    out = []
    for a in v["command"]:
        a = paths.get(a, a)
        a = a.replace("/recordings/", f"{tmp}/recordings/").replace("/tmp/aamcm.health", f"{tmp}/{service}.health")
        out.append(a)
    return [*out, "--connect", dep.endpoint]


def test_the_compose_topology_flies_a_verified_episode_on_loopback(compose, tmp_path):
    dep = Deployment(tmp_path)
    try:
        dep.start_router()  # in compose: zenohd with the same router.json5
        user = {n: compose["services"][n]["secrets"][0].removesuffix("_password") for n in AAMCM_SERVICES}
        rec = dep.start("recorder", compose_to_loopback(dep, compose, "recorder", tmp_path), user["recorder"])
        rec.wait_line("aamcm record: recording")
        sim = dep.start("sim", [*compose_to_loopback(dep, compose, "sim", tmp_path), "--window-h", "0.1",
                                "--fleet", "10"], user["sim"])
        sim.wait_line("waiting for 2 agent host")
        h1 = dep.start("h1", compose_to_loopback(dep, compose, "h1", tmp_path), user["h1"])
        h2 = dep.start("h2", compose_to_loopback(dep, compose, "h2", tmp_path), user["h2"])
        assert sim.wait(120) == 0, sim.output()
        assert rec.wait(30) == 0, rec.output()
        for h in (h1, h2):
            assert h.wait(30) == 0, h.output()
            assert "claimed AC*" in h.output() and "(5 aircraft)" in h.output()
            assert "went away at the end of its run" in h.output()
        assert "steps 72" in sim.output()
        assert (tmp_path / "recordings" / "results.json").exists()
        assert (tmp_path / "sim.health").exists() and (tmp_path / "h1.health").exists()
        res = verify_recording(tmp_path / "recordings" / "session.mcap")
        assert res.identical and res.frames == 72 and not res.cuts, res.summary()
    finally:
        dep.close()


def test_two_meshed_secured_routers_carry_a_session_between_them(tmp_path):
    """Several machines, on loopback: router A (the sim's) and router B (the agent host's and the recorder's),
    each with its own access rules, meshed over TLS: B logs in to A as the user router-b, and knows A by its
    certificate's name. The episode flies across them and verifies."""
    from protocol.access import Identity, deployment, router_config, tls_files, to_json5, write_tls

    a = Deployment(tmp_path / "a")
    b = Deployment(tmp_path / "b", secure=False)
    write_tls(tmp_path / "tls-a", names=["a.lab", "localhost"])
    write_tls(tmp_path / "tls-b", names=["b.lab", "localhost"], ca=tmp_path / "tls-a")
    users = ["sim", "h1", "h2", "operator", "viewer", "recorder", "router-b"]
    access.write_secrets(a.secrets, users, overwrite=True)
    ea = f"tls/127.0.0.1:{a.port}"  # the certificates name 127.0.0.1 too
    lab = deployment(("m1",), ("h1",))
    cfg_a = router_config([*lab, Identity("router-b", "router")], listen=[ea],
                          users_file=str(a.secrets / "zenoh_users"), tls=tls_files(tmp_path / "tls-a"))
    cfg_b = router_config([*lab, Identity("router-a", "router", cert_cn="a.lab")], listen=[b.endpoint],
                          connect=[ea], users_file=str(a.secrets / "zenoh_users"),
                          tls={"root_ca_certificate": str(tmp_path / "tls-b" / "ca.pem")})
    (tmp_path / "a.json5").write_text(to_json5(cfg_a))
    (tmp_path / "b.json5").write_text(to_json5(cfg_b))
    try:
        ra = a.start("router-a", ["router", "--zenoh-config", str(tmp_path / "a.json5")])
        ra.wait_line("aamcm router: listening")
        rb = b.start("router-b", ["router", "--zenoh-config", str(tmp_path / "b.json5")],
                     env={"AAMCM_ZENOH_USER": "router-b",
                          "AAMCM_ZENOH_PASSWORD_FILE": str(a.secrets / "router-b_password")})
        rb.wait_line(f"meshed with {ea}")
        # the sim on machine A (over TLS), the agent host and the recorder on machine B, each with its identity
        ca = {"AAMCM_ZENOH_TLS_ROOT_CA": str(tmp_path / "tls-a" / "ca.pem")}
        sim = a.start("sim", ["sim", "--sim-id", "m1", "--zenoh-config", str(SHIPPED / "sim.json5"), "--connect", ea,
                              "--window-h", "0.1", "--fleet", "10", "--wait-hosts", "1", "--exit-at-end"], "sim", ca)
        out = tmp_path / "mesh.mcap"
        on_b = ["--zenoh-config", "--connect", b.endpoint]
        rec = b.start("rec", ["record", "--sim-id", "m1", "--out", str(out), "--until-end", on_b[0],
                              str(SHIPPED / "recorder.json5"), *on_b[1:]],
                      env={"AAMCM_ZENOH_PASSWORD_FILE": str(a.secrets / "recorder_password")})
        rec.wait_line("aamcm record: recording")
        host = b.start("h1", ["agent", "--sim-id", "m1", "--host-id", "h1", "--kind", "heuristic", on_b[0],
                              str(SHIPPED / "h1.json5"), *on_b[1:]],
                       env={"AAMCM_ZENOH_PASSWORD_FILE": str(a.secrets / "h1_password")})
        assert sim.wait(90) == 0, sim.output()
        assert host.wait(30) == 0 and "claimed * (10 aircraft)" in host.output(), host.output()
        assert rec.wait(30) == 0, rec.output()
        res = verify_recording(out)
        assert res.identical and res.frames == 72, res.summary()
    finally:
        b.close()
        a.close()
