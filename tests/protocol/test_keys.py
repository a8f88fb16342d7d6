"""Key expressions: builders, parse round trip, id validation, wildcards."""

from __future__ import annotations

import pytest

from protocol import keys
from protocol.keys import Keys, ParsedKey, parse

SIM = "run-7.a_b"


def all_concrete(sim: str, prefix: str = keys.PREFIX) -> list[tuple[str, ParsedKey]]:
    k = Keys(sim, prefix=prefix)
    h = "host-1"
    out = [
        (k.state("AC001"), ParsedKey(sim, "state", "AC001")),
        (k.action(h, "AC001"), ParsedKey(sim, "action", "AC001", h)),
        (k.frame(), ParsedKey(sim, "frame", None)),
        (k.actions(h), ParsedKey(sim, "actions", h, h)),
        (k.events(), ParsedKey(sim, "events", None)),
        (k.clock(), ParsedKey(sim, "clock", None)),
        (k.applied(), ParsedKey(sim, "applied", None)),
        (k.outcome(), ParsedKey(sim, "outcome", None)),
        (k.errors(), ParsedKey(sim, "errors", None)),
        (k.host_events(h), ParsedKey(sim, "host_events", h, h)),
        (k.host_errors(h), ParsedKey(sim, "host_errors", h, h)),
        (k.swap(h), ParsedKey(sim, "swap", h, h)),
        (k.claim(h), ParsedKey(sim, "claim", h, h)),
        (k.release(h), ParsedKey(sim, "release", h, h)),
        (k.host_token(h), ParsedKey(sim, "host", h, h)),
        (k.server_token(), ParsedKey(sim, "server", None)),
    ]
    out += [(k.ctl(v), ParsedKey(sim, "ctl", v)) for v in keys.VERBS]
    return out


def test_exact_layout():
    k = Keys("s1")
    assert k.state("AC001") == "aamcm/s1/ac/AC001/state"
    assert k.action("h1", "AC001") == "aamcm/s1/host/h1/ac/AC001/action"
    assert k.frame() == "aamcm/s1/frame"
    assert k.actions("h1") == "aamcm/s1/host/h1/actions"
    assert k.events() == "aamcm/s1/events"
    assert k.clock() == "aamcm/s1/clock"
    assert k.errors() == "aamcm/s1/errors"
    assert k.applied() == "aamcm/s1/applied"
    assert k.outcome() == "aamcm/s1/outcome"
    assert k.host_events("h1") == "aamcm/s1/host/h1/events"
    assert k.host_errors("h1") == "aamcm/s1/host/h1/errors"
    for v in ("reset", "step", "pause", "resume", "info", "stack"):
        assert k.ctl(v) == f"aamcm/s1/ctl/{v}"
    assert k.swap("h1") == "aamcm/s1/host/h1/ctl/swap"
    assert k.claim("h1") == "aamcm/s1/host/h1/ctl/claim"
    assert k.release("h1") == "aamcm/s1/host/h1/ctl/release"
    assert k.host_token("h1") == "aamcm/s1/host/h1/alive"
    assert k.server_token() == "aamcm/s1/server"
    assert k.all_states() == "aamcm/s1/ac/*/state"
    assert k.all_actions() == "aamcm/s1/host/*/ac/*/action"
    assert k.all_action_batches() == "aamcm/s1/host/*/actions"
    assert k.all_host_events() == "aamcm/s1/host/*/events"
    assert k.all_host_ctl("claim") == "aamcm/s1/host/*/ctl/claim"
    assert k.all_hosts() == "aamcm/s1/host/*/alive"
    assert k.all_ctl() == "aamcm/s1/ctl/*"
    assert k.everything() == "aamcm/s1/**"
    assert k.base == "aamcm/s1"


def test_everything_a_host_sends_is_under_its_own_chunk():
    """The access-control rules rest on this: a host's actions, claims, releases, events, errors and presence
    all lie under <p>/<sim>/host/<host>/, and nothing the server publishes does."""
    h = "h7"
    k = Keys("s1")
    mine = [k.action(h, "AC001"), k.actions(h), k.host_events(h), k.host_errors(h), k.claim(h), k.release(h),
            k.host_token(h), k.swap(h)]
    assert all(key.startswith(f"aamcm/s1/host/{h}/") for key in mine)
    assert all(parse(key).host == h for key in mine)
    server = [k.frame(), k.state("AC001"), k.events(), k.clock(), k.applied(), k.outcome(), k.errors(),
              k.server_token()] + [k.ctl(v) for v in keys.VERBS]
    assert not any("/host/" in key for key in server)
    assert all(parse(key).host is None for key in server)


@pytest.mark.parametrize("prefix", ["aamcm", "lab/aamcm", "x"])
def test_build_parse_roundtrip(prefix):
    built = all_concrete(SIM, prefix)
    assert {p.kind for _, p in built} == set(keys.KINDS)
    for key, expected in built:
        assert parse(key, prefix=prefix) == expected
        sim, kind, ident, host = parse(key, prefix=prefix)  # a plain tuple too
        assert (sim, kind, ident, host) == tuple(expected)


def test_keys_parse_checks_the_sim():
    k = Keys(SIM)
    assert k.parse(k.swap("h")) == ParsedKey(SIM, "swap", "h", "h")
    with pytest.raises(ValueError, match="belongs to sim 'other'"):
        k.parse(Keys("other").frame())
    k2 = Keys(SIM, prefix="lab/aamcm")
    assert k2.frame() == f"lab/aamcm/{SIM}/frame"
    assert repr(k2) == f"Keys({SIM!r}, prefix='lab/aamcm')"


@pytest.mark.parametrize("bad", ["a/b", "a*", "*", "**", "$*", "a$b", "a?b", "a#b", "", "a b", "é", "x" * 65, None, 5])
def test_bad_ids_refused(bad):
    assert not keys.is_id(bad)
    with pytest.raises(ValueError):
        Keys("s1").state(bad)
    with pytest.raises(ValueError):
        Keys(bad)
    with pytest.raises(ValueError):
        Keys("s1").actions(bad)
    with pytest.raises(ValueError):
        Keys("s1").host_token(bad)


def test_good_ids():
    for good in ("AC001", "a.b-c_d", "0", "x" * 64, "UAM-A"):
        assert keys.is_id(good)
        assert parse(Keys(good).state(good)) == ParsedKey(good, "state", good)


def test_unknown_verb_refused():
    with pytest.raises(ValueError):
        Keys("s1").ctl("fly")
    with pytest.raises(ValueError):
        Keys("s1").ctl("swap")  # a host verb, not a server verb
    with pytest.raises(ValueError):
        Keys("s1").ctl("claim")  # claims are made on the host's own key
    with pytest.raises(ValueError):
        Keys("s1").host_ctl("h1", "reset")
    with pytest.raises(ValueError):
        Keys("s1").all_host_ctl("reset")


def test_bad_prefix_refused():
    for bad in ("", "a//b", "a/*", "/aamcm", "aamcm/"):
        with pytest.raises(ValueError):
            Keys("s1", prefix=bad)


@pytest.mark.parametrize(
    "key",
    [
        "aamcm/s1/ac/*/state",
        "aamcm/s1/**",
        "aamcm/s1/ac/AC1/velocity",
        "aamcm/s1/ac/AC1",
        "aamcm/s1",
        "aamcm",
        "aamcm/s1/ctl/fly",
        "aamcm/s1/host/h1/ctl/reset",
        "aamcm/s1/hosts",
        "aamcm/s1/hosts/h1",
        "aamcm/s1/actions/h1",
        "aamcm/s1/ac/AC1/action",
        "aamcm/s1/ctl/claim",
        "aamcm/s1/host/h1",
        "aamcm/s1/host/*/actions",
        "aamcm/s1/host/h1/ac/AC1/state",
        "aamcm/s1/host/h1/ctl/info",
        "aamcm/s1/frame/extra",
        "other/s1/frame",
        "aamcmx/s1/frame",
        "aamcm//frame",
        "aamcm/s1/frame/",
    ],
)
def test_parse_rejects_outside_space(key):
    with pytest.raises(ValueError):
        parse(key)


def test_parse_rejects_non_str():
    with pytest.raises(ValueError):
        parse(b"aamcm/s1/frame")


def test_parse_with_other_prefix():
    assert parse("lab/aamcm/s1/frame", prefix="lab/aamcm") == ParsedKey("s1", "frame", None)
    with pytest.raises(ValueError):
        parse("aamcm/s1/frame", prefix="lab/aamcm")


def test_key_message_kinds_cover_every_key_kind():
    from protocol import MESSAGE_TYPES

    assert set(keys.KEY_MESSAGE_KINDS) == set(keys.KINDS)
    carried = {k for v in keys.KEY_MESSAGE_KINDS.values() for k in v}
    assert carried == set(MESSAGE_TYPES)
