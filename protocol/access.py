"""Who may do what on the aamcm wire: zenoh access-control rules built from roles and identities
(docs/deploy.md, "The security model").

zenoh enforces the rules in the router (or peer) whose config holds them: an ``access_control`` section
with ``default_permission: "deny"``, one subject per user name (zenoh's ``usrpwd`` authentication) and,
per subject, the messages it may send (``ingress``) and receive (``egress``) on which key expressions.
The key layout of :mod:`protocol.keys` puts everything an agent host sends under
``<p>/<sim>/host/<host>/``, so the rules of one host's identity name only its own chunk: a host cannot
act, claim, release or declare presence as another, nor in another sim.

Roles (one identity = one zenoh user):

- ``sim``: publishes the server keys (frame, states, events, clock, applied, outcome, errors), serves
  ``ctl/*`` and the hosts' ``claim`` / ``release``, declares the server token; hears the hosts.
- ``agent``: bound to one sim id and one host id; publishes under its own ``host/<host>/``, asks
  ``info``, claims and releases in its own name, serves its ``swap``, declares its own token; hears all.
- ``operator``: every server verb (``ctl/*``) and every host's ``swap``; hears all.
- ``viewer`` / ``recorder``: hear all, ask ``info``; send nothing else.
- ``router``: a meshed router (several machines): everything under the prefix, both ways.

Nothing here imports zenoh: these are plain dicts that :func:`router_config` wraps into a JSON5 config
for ``aamcm router`` or ``zenohd`` (``python -m protocol.access --help``).
"""

from __future__ import annotations

import argparse
import json
import secrets
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from . import keys as K

ROLES: tuple[str, ...] = ("sim", "agent", "operator", "viewer", "recorder", "router")

SERVER_OUTPUTS: tuple[str, ...] = ("frame", "clock", "events", "applied", "outcome", "errors", "ac/*/state")
"""Keys (relative to ``<p>/<sim>``) that only the sim server publishes."""

LIVELINESS_SEEN = ["liveliness_query", "declare_liveliness_subscriber"]


@dataclass(frozen=True)
class Identity:
    """One zenoh user and what it is: ``role`` (one of ROLES), the ``sims`` it works on (``*`` = any sim id)
    and, for an agent, its ``host`` id (its sim is ``sims[0]``)."""

    user: str
    role: str
    sims: tuple[str, ...] = ("*",)
    host: str | None = None
    cert_cn: str | None = None
    """A meshed router that this router connects to: known by the common name of its TLS certificate (the
    router that is connected to authenticates the other by its user name; the one that connects cannot)."""

    def __post_init__(self) -> None:
        if self.role not in ROLES:
            raise ValueError(f"unknown role {self.role!r}; expected one of {', '.join(ROLES)}")
        K.check_id(self.user, "user name")
        if not self.sims:
            raise ValueError(f"identity {self.user!r}: no sim id")
        for s in self.sims:
            if s != "*":
                K.check_id(s, "sim id")
        if self.role == "agent":
            if self.host is None or len(self.sims) != 1 or self.sims[0] == "*":
                raise ValueError(f"agent identity {self.user!r} needs exactly one sim id and a host id")
            K.check_id(self.host, "host id")
        elif self.host is not None:
            raise ValueError(f"identity {self.user!r}: only agents have a host id")
        if self.cert_cn is not None and self.role != "router":
            raise ValueError(f"identity {self.user!r}: only meshed routers are known by a certificate name")


def deployment(sims: Sequence[str] = ("nyc",), hosts: Sequence[str] = ("h1", "h2"), *,
               lab_sims: Sequence[str] = ("*",)) -> list[Identity]:
    """The identities of a lab: users ``sim``, ``operator``, ``viewer`` and ``recorder`` working on
    ``lab_sims`` (``*``: any sim id on this router), and one agent per host id (user = host id), bound to the
    first of ``sims``."""
    lab = tuple(lab_sims)
    out = [Identity("sim", "sim", lab)]
    out += [Identity(h, "agent", (tuple(sims)[0],), h) for h in hosts]
    out += [Identity(r, r, lab) for r in ("operator", "viewer", "recorder")]
    return out


def _rule(rid: str, messages: Iterable[str], flow: str, key_exprs: Iterable[str]) -> dict[str, Any]:
    return {"id": rid, "messages": list(messages), "flows": [flow], "permission": "allow",
            "key_exprs": list(key_exprs)}


def rules_for(ident: Identity, prefix: str = K.PREFIX) -> list[dict[str, Any]]:
    """The allow-rules of one identity (ids ``<user>-<n>``)."""
    K.check_prefix(prefix)
    bases = [f"{prefix}/{s}" for s in ident.sims]

    def under(*rel: str) -> list[str]:
        return [f"{b}/{r}" for b in bases for r in rel]

    all_keys = under("**")
    spec: list[tuple[list[str], str, list[str]]] = []
    role = ident.role
    if role == "router":
        every = ["put", "delete", "declare_subscriber", "query", "declare_queryable", "reply", "liveliness_token",
                 *LIVELINESS_SEEN]
        spec += [(every, "ingress", all_keys), (every, "egress", all_keys)]
    elif role == "sim":
        host_in = under("host/*/actions", "host/*/ac/*/action", "host/*/events")
        served = under("ctl/*", "host/*/ctl/claim", "host/*/ctl/release")
        spec += [
            (["put"], "ingress", under(*SERVER_OUTPUTS)),
            (["declare_subscriber"], "ingress", host_in),
            (["put"], "egress", host_in),
            (["declare_subscriber"], "egress", all_keys),  # publisher matching: who listens to frames, outcomes
            (["declare_queryable", "reply"], "ingress", served),
            (["query"], "egress", served),
            (["liveliness_token"], "ingress", under("server")),
            (LIVELINESS_SEEN, "ingress", under("host/*/alive")),
            (["liveliness_token"], "egress", under("host/*/alive")),
        ]
    else:
        # everyone else hears the whole sim and sees who is alive
        spec += [
            (["declare_subscriber"], "ingress", all_keys),
            (["put"], "egress", all_keys),
            (LIVELINESS_SEEN, "ingress", all_keys),
            (["liveliness_token"], "egress", all_keys),
        ]
        if role == "agent":
            h = ident.host
            asks = under("ctl/info", f"host/{h}/ctl/claim", f"host/{h}/ctl/release")
            spec += [
                (["put"], "ingress", under(f"host/{h}/actions", f"host/{h}/ac/*/action", f"host/{h}/events",
                                           f"host/{h}/errors")),
                (["declare_subscriber"], "egress", all_keys),  # its publishers learn that the server listens
                (["query"], "ingress", asks),
                (["reply"], "egress", asks),
                (["declare_queryable", "reply"], "ingress", under(f"host/{h}/ctl/swap")),
                (["query"], "egress", under(f"host/{h}/ctl/swap")),
                (["liveliness_token"], "ingress", under(f"host/{h}/alive")),
            ]
        elif role == "operator":
            asks = under("ctl/*", "host/*/ctl/swap")
            spec += [(["query"], "ingress", asks), (["reply"], "egress", asks)]
        else:  # viewer, recorder: read-only verbs only
            asks = under(*(f"ctl/{v}" for v in K.READ_ONLY_VERBS))
            spec += [(["query"], "ingress", asks), (["reply"], "egress", asks)]
    return [_rule(f"{ident.user}-{i}", m, f, k) for i, (m, f, k) in enumerate(spec)]


def access_control(identities: Sequence[Identity], prefix: str = K.PREFIX) -> dict[str, Any]:
    """zenoh's ``access_control`` section: deny by default, one subject and one policy per identity."""
    users = [i.user for i in identities]
    dup = sorted({u for u in users if users.count(u) > 1})
    if dup:
        raise ValueError(f"user names must be unique: {', '.join(dup)}")
    rules: list[dict[str, Any]] = []
    policies = []
    for ident in identities:
        r = rules_for(ident, prefix)
        rules += r
        policies.append({"rules": [x["id"] for x in r], "subjects": [ident.user]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": [{"id": i.user, "cert_common_names": [i.cert_cn]} if i.cert_cn else
                         {"id": i.user, "usernames": [i.user]} for i in identities], "policies": policies}


def router_config(identities: Sequence[Identity], *, listen: Sequence[str] = ("tcp/0.0.0.0:7447",),
                  connect: Sequence[str] = (), users_file: str = "/run/secrets/zenoh_users",
                  tls: dict[str, str] | None = None, prefix: str = K.PREFIX) -> dict[str, Any]:
    """A router config: ``listen`` / ``connect`` endpoints, multicast scouting off, usrpwd with the
    ``users_file`` dictionary (``user:password`` lines), the access rules, and optionally TLS (``tls``:
    ``root_ca_certificate``, ``listen_certificate``, ``listen_private_key``, ... as zenoh names them)."""
    cfg: dict[str, Any] = {
        "mode": "router",
        "listen": {"endpoints": list(listen)},
        "connect": {"endpoints": list(connect)},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"dictionary_file": users_file}}},
        "access_control": access_control(identities, prefix),
    }
    if tls:
        cfg["transport"]["link"] = {"tls": dict(tls)}
    return cfg


def client_config(user: str, *, connect: Sequence[str] = ("tcp/router:7447",),
                  tls_ca: str | None = None) -> dict[str, Any]:
    """A client config for ``user``: client mode, the router's endpoint, multicast scouting off. The password
    is not in it: it comes from ``AAMCM_ZENOH_PASSWORD`` or the file named by ``AAMCM_ZENOH_PASSWORD_FILE``
    (``protocol.zenoh_config``), or from ``transport/auth/usrpwd/password`` of a copy kept private."""
    cfg: dict[str, Any] = {
        "mode": "client",
        "connect": {"endpoints": list(connect)},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"auth": {"usrpwd": {"user": K.check_id(user, "user name")}}},
    }
    if tls_ca:  # harmless on tcp/ endpoints; what a tls/ endpoint is checked against
        cfg["transport"]["link"] = {"tls": {"root_ca_certificate": tls_ca}}
    return cfg


def to_json5(cfg: dict[str, Any], comment: str = "") -> str:
    """``cfg`` as a JSON5 document (JSON with a ``//`` comment header), as zenoh reads it."""
    head = "".join(f"// {line}\n".replace("//  ", "// ").rstrip(" ") for line in comment.splitlines())
    return head + json.dumps(cfg, indent=2) + "\n"


def write_tls(folder: str | Path, *, names: Sequence[str] = ("localhost", "router"),
              ips: Sequence[str] = ("127.0.0.1",), days: int = 365, overwrite: bool = False,
              ca: str | Path | None = None) -> list[Path]:
    """A private certificate authority and a router certificate signed by it, for zenoh's TLS links:
    ``ca.pem`` (what clients trust), ``router.pem`` and ``router-key.pem`` (what the router presents), valid
    for the DNS ``names`` (the first is its common name) and ``ips`` and ``days`` days; mode 0600 for the
    keys. ``ca``: a folder written before, whose CA signs this certificate too (the routers of several
    machines). Needs the ``cryptography`` package (or make the same files with openssl)."""
    import datetime
    import ipaddress

    try:
        from cryptography import x509
        from cryptography.hazmat.primitives import hashes, serialization
        from cryptography.hazmat.primitives.asymmetric import ec
        from cryptography.x509.oid import NameOID
    except ImportError:
        raise ValueError("writing TLS certificates needs the 'cryptography' package (pip install cryptography), "
                         "or openssl: see docs/deploy.md") from None
    d = Path(folder)
    d.mkdir(parents=True, exist_ok=True)
    files = [d / "ca.pem", d / "ca-key.pem", d / "router.pem", d / "router-key.pem"]
    existing = [str(f) for f in files if f.exists()]
    if existing and not overwrite:
        raise FileExistsError(f"{existing[0]} exists already (remove it, or pass --overwrite)")
    now = datetime.datetime.now(datetime.UTC)
    start, end = now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=days)
    was_given = ca is not None
    if ca is not None:
        cd = Path(ca)
        ca_cert = x509.load_pem_x509_certificate((cd / "ca.pem").read_bytes())
        ca_key = serialization.load_pem_private_key((cd / "ca-key.pem").read_bytes(), password=None)
        ca_name = ca_cert.subject
    else:
        ca_key = ec.generate_private_key(ec.SECP256R1())
        ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, "aamcm lab CA")])
        ca_cert = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name)
                   .public_key(ca_key.public_key()).serial_number(x509.random_serial_number())
                   .not_valid_before(start).not_valid_after(end)
                   .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
                   .sign(ca_key, hashes.SHA256()))
    ca = ca_cert
    key = ec.generate_private_key(ec.SECP256R1())
    alt = [x509.DNSName(n) for n in names] + [x509.IPAddress(ipaddress.ip_address(i)) for i in ips]
    cert = (x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, names[0] if names else "router")]))
            .issuer_name(ca_name).public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(start).not_valid_after(end)
            .add_extension(x509.SubjectAlternativeName(alt), critical=False)
            .sign(ca_key, hashes.SHA256()))
    pem, pkcs8 = serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8
    out = [(files[0], ca.public_bytes(pem), False),
           (files[1], ca_key.private_bytes(pem, pkcs8, serialization.NoEncryption()), True),
           (files[2], cert.public_bytes(pem), False),
           (files[3], key.private_bytes(pem, pkcs8, serialization.NoEncryption()), True)]
    if was_given:  # the CA's key stays where it is
        out.pop(1)
    for f, data, private in out:
        f.write_bytes(data)
        f.chmod(0o600 if private else 0o644)
    return [f for f, _, _ in out]


def tls_files(folder: str | Path) -> dict[str, str]:
    """The router's TLS settings for the files :func:`write_tls` wrote in ``folder``."""
    d = Path(folder).resolve()
    return {"root_ca_certificate": str(d / "ca.pem"), "listen_certificate": str(d / "router.pem"),
            "listen_private_key": str(d / "router-key.pem")}


def new_password() -> str:
    """A random password (32 url-safe characters, ~190 bits)."""
    return secrets.token_urlsafe(24)


def write_secrets(folder: str | Path, users: Sequence[str], *, overwrite: bool = False) -> list[Path]:
    """Write ``folder/zenoh_users`` (the router's ``user:password`` dictionary) and ``folder/<user>_password``
    (one per user, what its process reads through ``AAMCM_ZENOH_PASSWORD_FILE``), mode 0600. Refuses to
    overwrite existing files unless ``overwrite``. Returns the files written."""
    d = Path(folder)
    d.mkdir(parents=True, exist_ok=True)
    files = [d / "zenoh_users"] + [d / f"{u}_password" for u in users]
    existing = [str(f) for f in files if f.exists()]
    if existing and not overwrite:
        raise FileExistsError(f"{existing[0]} exists already (remove it, or pass --overwrite)")
    pws = {K.check_id(u, "user name"): new_password() for u in users}
    for f, text in [(files[0], "".join(f"{u}:{p}\n" for u, p in pws.items()))] + \
                   [(d / f"{u}_password", p + "\n") for u, p in pws.items()]:
        f.write_text(text)
        f.chmod(0o600)
    return files


TLS_SECRETS = {"root_ca_certificate": "/run/secrets/tls_ca", "listen_certificate": "/run/secrets/tls_router_cert",
               "listen_private_key": "/run/secrets/tls_router_key"}
"""Where the TLS files of the router lie in the compose deployment (docker secrets)."""

SHIPPED_SIM = "nyc"
SHIPPED_HOSTS = ("h1", "h2")


def shipped_configs() -> dict[str, str]:
    """The JSON5 files of ``docker/zenoh/`` (file name -> text): the compose deployment's router (plain TCP and
    TLS) and one client config per identity. ``python -m protocol.access shipped docker/zenoh`` writes them;
    a test checks that the shipped files are these."""
    idents = deployment((SHIPPED_SIM,), SHIPPED_HOSTS)
    roles = ", ".join(f"{i.user} ({i.role})" for i in idents)
    head = ("aamcm: zenoh router of the docker compose deployment (docker/compose.yaml), secured (docs/deploy.md).\n"
            "Read by zenohd (the eclipse/zenoh image) and by `aamcm router --zenoh-config FILE`.\n"
            "usrpwd: users and passwords in the docker secret /run/secrets/zenoh_users (user:password lines;\n"
            "AAMCM_ZENOH_USERS_FILE=FILE overrides it for aamcm router).\n"
            f"Access control: deny by default; identities {roles}.\n"
            "Generated by `python -m protocol.access shipped docker/zenoh`: change the generator, not this file.")
    out = {
        "router.json5": to_json5(router_config(idents), head),
        "router-tls.json5": to_json5(router_config(idents, listen=("tls/0.0.0.0:7447",), tls=TLS_SECRETS),
                                     head + "\nTLS only: clients connect to tls/router:7447 and check the router's "
                                            "certificate against /run/secrets/tls_ca."),
    }
    for i in idents:
        note = (f"aamcm: zenoh client config of user {i.user!r}, role {i.role}"
                + (f" (agent host {i.host} of sim {i.sims[0]})" if i.host else "") + " (docs/deploy.md).\n"
                "Its password is not here: AAMCM_ZENOH_PASSWORD_FILE names the file that holds it (a docker secret).\n"
                "--connect ENDPOINT overrides the endpoint (tls/router:7447 with router-tls.json5).\n"
                "Generated by `python -m protocol.access shipped docker/zenoh`.")
        out[f"{i.user}.json5"] = to_json5(client_config(i.user, tls_ca=TLS_SECRETS["root_ca_certificate"]), note)
    return out


def _parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    from .zenoh_config import add_zenoh_args  # zenoh is imported only to run the command

    ap = argparse.ArgumentParser(prog="python -m protocol.access", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="what", required=True)
    r = sub.add_parser("router", help="write a secured router config (JSON5)")
    r.add_argument("--sim", action="append", default=None, metavar="ID",
                   help="sim id of the agent hosts (default nyc)")
    r.add_argument("--lab-sim", action="append", default=None, metavar="ID",
                   help="sim ids the sim, operator, viewer and recorder users work on (repeatable; default *: any)")
    r.add_argument("--hosts", default="h1,h2", help="agent host ids of the first --sim, comma-separated")
    add_zenoh_args(r, mode=False, config=False, prefix=False,
                   listen_help="endpoint the router listens on (repeatable; default tcp/0.0.0.0:7447)",
                   connect_help="endpoint of another router to mesh with (repeatable)")
    r.add_argument("--users-file", default="/run/secrets/zenoh_users")
    r.add_argument("--mesh-user", action="append", default=[], metavar="USER",
                   help="user name of a meshed router that connects to this one (role router)")
    r.add_argument("--mesh-cert", action="append", default=[], metavar="CN",
                   help="TLS certificate common name of a meshed router this one connects to (role router)")
    r.add_argument("--tls-dir", default=None, metavar="DIR",
                   help="TLS: ca.pem, router.pem, router-key.pem of `python -m protocol.access tls DIR` (instead "
                        "of --tls)")
    r.add_argument("--tls", action="store_true",
                   help="TLS: the CA, certificate and key of the docker secrets tls_ca, tls_router_cert and "
                        "tls_router_key (give --listen tls/HOST:PORT endpoints)")
    r.add_argument("--out", default="-")
    c = sub.add_parser("client", help="write a client config for one user (JSON5)")
    c.add_argument("user")
    add_zenoh_args(c, listen=False, mode=False, config=False, prefix=False,
                   connect_help="endpoint of the router the client connects to (repeatable; default tcp/router:7447)")
    c.add_argument("--tls-ca", default=None, metavar="FILE")
    c.add_argument("--out", default="-")
    t = sub.add_parser("tls", help="write a private CA and a router certificate: ca.pem, router.pem, router-key.pem")
    t.add_argument("dir")
    t.add_argument("--name", action="append", default=None, metavar="DNS", help="DNS name (default localhost, router)")
    t.add_argument("--ip", action="append", default=None, metavar="IP", help="IP address (default 127.0.0.1)")
    t.add_argument("--days", type=int, default=365)
    t.add_argument("--ca", default=None, metavar="DIR", help="sign with the CA written before in DIR")
    t.add_argument("--overwrite", action="store_true")
    w = sub.add_parser("shipped", help="write the configs of docker/zenoh/ (router, router-tls, one per identity)")
    w.add_argument("dir")
    s = sub.add_parser("secrets", help="write random passwords: DIR/zenoh_users and DIR/<user>_password")
    s.add_argument("dir")
    s.add_argument("--users", default="sim,h1,h2,operator,viewer,recorder")
    s.add_argument("--overwrite", action="store_true")
    return ap.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    from .zenoh_config import endpoints

    a = _parse_args(argv)
    if a.what == "secrets":
        files = write_secrets(a.dir, [u.strip() for u in a.users.split(",") if u.strip()], overwrite=a.overwrite)
        print(f"wrote {', '.join(str(f) for f in files)}")
        return 0
    if a.what == "shipped":
        d = Path(a.dir)
        d.mkdir(parents=True, exist_ok=True)
        for name, text in shipped_configs().items():
            (d / name).write_text(text)
        print(f"wrote {len(shipped_configs())} configs to {d}")
        return 0
    if a.what == "tls":
        files = write_tls(a.dir, names=a.name or ("localhost", "router"), ips=a.ip or ("127.0.0.1",), days=a.days,
                          overwrite=a.overwrite, ca=a.ca)
        print(f"wrote {', '.join(str(f) for f in files)}")
        return 0
    if a.what == "router":
        sims = a.sim or ["nyc"]
        lab = a.lab_sim or ["*"]
        idents = deployment(sims, [h.strip() for h in a.hosts.split(",") if h.strip()], lab_sims=lab)
        idents += [Identity(u, "router", tuple(lab)) for u in a.mesh_user]
        idents += [Identity(f"router-{i}", "router", tuple(lab), cert_cn=cn) for i, cn in enumerate(a.mesh_cert)]
        tls = TLS_SECRETS if a.tls else tls_files(a.tls_dir) if a.tls_dir else None
        cfg = router_config(idents, listen=endpoints(a.listen) or ["tcp/0.0.0.0:7447"], connect=endpoints(a.connect),
                            users_file=a.users_file, tls=tls)
        text = to_json5(cfg, "aamcm: secured zenoh router config (python -m protocol.access router); docs/deploy.md")
    else:
        cfg = client_config(a.user, connect=endpoints(a.connect) or ["tcp/router:7447"], tls_ca=a.tls_ca)
        text = to_json5(cfg, f"aamcm: zenoh client config of user {a.user!r} (password from AAMCM_ZENOH_PASSWORD"
                             "_FILE or AAMCM_ZENOH_PASSWORD); see docs/deploy.md")
    if a.out == "-":
        sys.stdout.write(text)
    else:
        Path(a.out).write_text(text)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
