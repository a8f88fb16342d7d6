"""Key expressions: builders, parse round trip, id validation, wildcards."""

from __future__ import annotations

import pytest

from protocol import keys
from protocol.keys import Keys, ParsedKey, parse

SIM = "run-7.a_b"


def all_concrete(sim: str, prefix: str = keys.PREFIX) -> list[tuple[str, ParsedKey]]:
    kw = {"prefix": prefix}
    h = "host-1"
    out = [
        (keys.state(sim, "AC001", **kw), ParsedKey(sim, "state", "AC001")),
        (keys.action(sim, h, "AC001", **kw), ParsedKey(sim, "action", "AC001", h)),
        (keys.frame(sim, **kw), ParsedKey(sim, "frame", None)),
        (keys.actions(sim, h, **kw), ParsedKey(sim, "actions", h, h)),
        (keys.events(sim, **kw), ParsedKey(sim, "events", None)),
        (keys.clock(sim, **kw), ParsedKey(sim, "clock", None)),
        (keys.applied(sim, **kw), ParsedKey(sim, "applied", None)),
        (keys.outcome(sim, **kw), ParsedKey(sim, "outcome", None)),
        (keys.errors(sim, **kw), ParsedKey(sim, "errors", None)),
        (keys.host_events(sim, h, **kw), ParsedKey(sim, "host_events", h, h)),
        (keys.host_errors(sim, h, **kw), ParsedKey(sim, "host_errors", h, h)),
        (keys.swap(sim, h, **kw), ParsedKey(sim, "swap", h, h)),
        (keys.claim(sim, h, **kw), ParsedKey(sim, "claim", h, h)),
        (keys.release(sim, h, **kw), ParsedKey(sim, "release", h, h)),
        (keys.host_token(sim, h, **kw), ParsedKey(sim, "host", h, h)),
        (keys.server_token(sim, **kw), ParsedKey(sim, "server", None)),
    ]
    out += [(keys.ctl(sim, v, **kw), ParsedKey(sim, "ctl", v)) for v in keys.VERBS]
    return out


def test_exact_layout():
    assert keys.state("s1", "AC001") == "aamcm/s1/ac/AC001/state"
    assert keys.action("s1", "h1", "AC001") == "aamcm/s1/host/h1/ac/AC001/action"
    assert keys.frame("s1") == "aamcm/s1/frame"
    assert keys.actions("s1", "h1") == "aamcm/s1/host/h1/actions"
    assert keys.events("s1") == "aamcm/s1/events"
    assert keys.clock("s1") == "aamcm/s1/clock"
    assert keys.errors("s1") == "aamcm/s1/errors"
    assert keys.applied("s1") == "aamcm/s1/applied"
    assert keys.outcome("s1") == "aamcm/s1/outcome"
    assert keys.host_events("s1", "h1") == "aamcm/s1/host/h1/events"
    assert keys.host_errors("s1", "h1") == "aamcm/s1/host/h1/errors"
    for v in ("reset", "step", "pause", "resume", "info", "stack"):
        assert keys.ctl("s1", v) == f"aamcm/s1/ctl/{v}"
    assert keys.swap("s1", "h1") == "aamcm/s1/host/h1/ctl/swap"
    assert keys.claim("s1", "h1") == "aamcm/s1/host/h1/ctl/claim"
    assert keys.release("s1", "h1") == "aamcm/s1/host/h1/ctl/release"
    assert keys.host_token("s1", "h1") == "aamcm/s1/host/h1/alive"
    assert keys.server_token("s1") == "aamcm/s1/server"
    assert keys.all_states("s1") == "aamcm/s1/ac/*/state"
    assert keys.all_actions("s1") == "aamcm/s1/host/*/ac/*/action"
    assert keys.all_action_batches("s1") == "aamcm/s1/host/*/actions"
    assert keys.all_host_events("s1") == "aamcm/s1/host/*/events"
    assert keys.all_host_ctl("s1", "claim") == "aamcm/s1/host/*/ctl/claim"
    assert keys.all_hosts("s1") == "aamcm/s1/host/*/alive"
    assert keys.all_ctl("s1") == "aamcm/s1/ctl/*"
    assert keys.everything("s1") == "aamcm/s1/**"


def test_everything_a_host_sends_is_under_its_own_chunk():
    """The access-control rules rest on this: a host's actions, claims, releases, events, errors and presence
    all lie under <p>/<sim>/host/<host>/, and nothing the server publishes does."""
    h = "h7"
    mine = [keys.action("s1", h, "AC001"), keys.actions("s1", h), keys.host_events("s1", h), keys.host_errors("s1", h),
            keys.claim("s1", h), keys.release("s1", h), keys.host_token("s1", h), keys.swap("s1", h)]
    assert all(k.startswith(f"aamcm/s1/host/{h}/") for k in mine)
    assert all(parse(k).host == h for k in mine)
    server = [keys.frame("s1"), keys.state("s1", "AC001"), keys.events("s1"), keys.clock("s1"), keys.applied("s1"),
              keys.outcome("s1"), keys.errors("s1"), keys.server_token("s1")] + [keys.ctl("s1", v) for v in keys.VERBS]
    assert not any("/host/" in k for k in server)
    assert all(parse(k).host is None for k in server)


@pytest.mark.parametrize("prefix", ["aamcm", "lab/aamcm", "x"])
def test_build_parse_roundtrip(prefix):
    built = all_concrete(SIM, prefix)
    assert {p.kind for _, p in built} == set(keys.KINDS)
    for key, expected in built:
        assert parse(key, prefix=prefix) == expected
        sim, kind, ident, host = parse(key, prefix=prefix)  # a plain tuple too
        assert (sim, kind, ident, host) == tuple(expected)


def test_keys_class_matches_functions():
    k = Keys(SIM)
    assert k.state("AC9") == keys.state(SIM, "AC9")
    assert k.action("h", "AC9") == keys.action(SIM, "h", "AC9")
    assert k.claim("h") == keys.claim(SIM, "h")
    assert k.ctl("info") == keys.ctl(SIM, "info")
    assert k.everything() == keys.everything(SIM)
    assert k.parse(k.swap("h")) == ParsedKey(SIM, "swap", "h", "h")
    with pytest.raises(ValueError):
        k.parse(keys.frame("other"))
    k2 = Keys(SIM, prefix="lab/aamcm")
    assert k2.frame() == f"lab/aamcm/{SIM}/frame"
    assert "Keys(" in repr(k2)


@pytest.mark.parametrize("bad", ["a/b", "a*", "*", "**", "$*", "a$b", "a?b", "a#b", "", "a b", "é", "x" * 65, None, 5])
def test_bad_ids_refused(bad):
    assert not keys.is_id(bad)
    with pytest.raises(ValueError):
        keys.state("s1", bad)
    with pytest.raises(ValueError):
        keys.frame(bad)
    with pytest.raises(ValueError):
        keys.actions("s1", bad)
    with pytest.raises(ValueError):
        keys.host_token("s1", bad)


def test_good_ids():
    for good in ("AC001", "a.b-c_d", "0", "x" * 64, "UAM-A"):
        assert keys.is_id(good)
        assert parse(keys.state(good, good)) == ParsedKey(good, "state", good)


def test_unknown_verb_refused():
    with pytest.raises(ValueError):
        keys.ctl("s1", "fly")
    with pytest.raises(ValueError):
        keys.ctl("s1", "swap")  # a host verb, not a server verb
    with pytest.raises(ValueError):
        keys.ctl("s1", "claim")  # claims are made on the host's own key
    with pytest.raises(ValueError):
        keys.host_ctl("s1", "h1", "reset")


def test_bad_prefix_refused():
    for bad in ("", "a//b", "a/*", "/aamcm", "aamcm/"):
        with pytest.raises(ValueError):
            keys.frame("s1", prefix=bad)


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
