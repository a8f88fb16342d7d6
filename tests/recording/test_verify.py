"""``aamcm verify``: a faithful recording is identical; every kind of tampering is caught where it happened."""

from __future__ import annotations

import numpy as np
import pytest

from protocol.messages import Event
from sim_server.cli import main
from sim_server.recording import RecordingError, read_recording
from sim_server.recording.verify import verify_recording
from tests.recording.reckit import FALLBACKS, STACK, SWAPS, rewrite, synthetic_messages, synthetic_recording, write


@pytest.fixture(scope="module")
def rec_path(tmp_path_factory):
    return synthetic_recording(tmp_path_factory.mktemp("verify"))


def test_faithful_recording_is_identical(rec_path, capsys):
    res = verify_recording(rec_path)
    assert res.identical, res.mismatch and res.mismatch.line()
    assert res.segments == 1 and res.frames == 180 and res.steps == 180
    assert res.stack_commands == sum(len(v) for v in STACK.values())
    assert res.flights > 10 and res.states > 1000
    assert main(["verify", str(rec_path)]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == "identical"


def test_the_synthetic_run_exercises_actions_reroutes_swaps_and_fallbacks(rec_path):
    rec = read_recording(rec_path)
    applied = [m.decode() for m in rec.of_kind("applied")]
    acts = [a for b in applied for a in b.actions]
    assert any(a.reroute is not None for a in acts)
    assert {a.action for a in acts} >= {None, 0, 1, 2, 3, 4, 5, 6}
    events = [m.decode() for m in rec.of_kind("events")]
    kinds = {e.kind for e in events}
    assert {"reset", "spawn", "terminal", "stack", "agent_switch", "fallback", "claim", "info"} <= kinds
    assert len([e for e in events if e.kind == "fallback"]) == len(FALLBACKS)
    assert [e.data["to"] for e in events if e.kind == "agent_switch"] == list(SWAPS.values())
    stack = [e for e in events if e.kind == "stack"]
    assert [e.data["ok"] for e in stack] == [True, False, True, True, True, True]  # NOSUCH fails, recorded so
    frames = [m.decode() for m in rec.of_kind("frame")]
    assert any("X1" in f.acids for f in frames)  # created by the stack, flown, verified


def test_flipped_energy_is_caught_at_its_step_and_aircraft(rec_path, tmp_path, capsys):
    hit = {}

    def edit(kind, msg):
        if kind == "frame" and msg.step == 77 and len(msg.acids) > 3:
            e = msg.energy_kwh.copy()
            e[3] = e[3] + 1e-9
            msg.energy_kwh = e
            hit["acid"] = msg.acids[3]
            return True
        return False

    bad = rewrite(rec_path, tmp_path / "energy.mcap", edit)
    res = verify_recording(bad)
    assert not res.identical
    m = res.mismatch
    assert (m.step, m.acid, m.field) == (77, hit["acid"], "energy_kwh")
    assert m.recorded - m.expected == pytest.approx(1e-9, rel=1e-3)
    assert main(["verify", str(bad)]) == 1
    line = capsys.readouterr().out.splitlines()[0]
    assert line.startswith(f"differs at step 77 (t = 385.0 s), aircraft {hit['acid']}: energy_kwh")
    # within a tolerance it passes
    assert verify_recording(bad, tolerance=1e-6).identical


def test_an_observation_feature_and_an_id_are_checked(rec_path, tmp_path):
    def obs(kind, msg):
        if kind == "frame" and msg.step == 60 and len(msg.acids):
            o = msg.obs.copy()
            o[0, 100] += 1.0
            msg.obs = o
            return True
        return False

    m = verify_recording(rewrite(rec_path, tmp_path / "obs.mcap", obs)).mismatch
    assert m.step == 60 and m.field.startswith("obs[100] ")

    def ids(kind, msg):
        if kind == "frame" and msg.step == 90 and len(msg.acids) > 1:
            msg.flights = [f if i != 1 else f + "x" for i, f in enumerate(msg.flights)]
            return True
        return False

    m = verify_recording(rewrite(rec_path, tmp_path / "ids.mcap", ids)).mismatch
    assert (m.step, m.field) == (90, "flights")


def test_a_changed_applied_action_shows_up_downstream(rec_path, tmp_path):
    target = {}

    def edit(kind, msg):
        if kind == "applied" and msg.step == 50 and msg.actions:
            a = msg.actions[0]
            a.action = 0 if a.action != 0 else 4  # a different hard turn than the one flown
            target["acid"] = a.acid
            return True
        return False

    res = verify_recording(rewrite(rec_path, tmp_path / "applied.mcap", edit))
    assert not res.identical
    assert res.mismatch.step == 51 and res.mismatch.acid == target["acid"]


def test_a_dropped_terminal_event_is_caught(rec_path, tmp_path):
    gone = {}

    def edit(kind, msg):
        if kind == "events" and msg.kind == "terminal" and not gone:
            gone["flight"] = msg.data["flight"]
            return None
        return False

    res = verify_recording(rewrite(rec_path, tmp_path / "terminal.mcap", edit))
    assert not res.identical
    assert res.mismatch.field == "terminal" and gone["flight"] in res.mismatch.detail


def test_truncated_recording_verifies_its_prefix(rec_path, tmp_path):
    data = rec_path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    res = verify_recording(cut)
    assert res.identical and not res.complete_file
    assert 0 < res.frames < 180
    assert any("truncated" in w for w in res.warnings)


def test_two_episodes_in_one_recording(tmp_path):
    msgs = synthetic_messages(2, stack={}, swaps={}, fallbacks={}, max_steps=40)
    msgs += synthetic_messages(3, stack={5: ["HDG AC004,90"]}, swaps={}, fallbacks={}, task="T4")
    res = verify_recording(write(tmp_path / "two.mcap", msgs))
    assert res.identical, res.mismatch and res.mismatch.line()
    assert res.segments == 2 and res.frames == 40 + 180


def test_unverifiable_recordings_exit_2(rec_path, tmp_path, capsys):
    no_reset = rewrite(rec_path, tmp_path / "noreset.mcap",
                       lambda kind, msg: None if isinstance(msg, Event) and msg.kind == "reset" else False)
    with pytest.raises(RecordingError, match="no reset event"):
        verify_recording(no_reset)
    assert main(["verify", str(no_reset)]) == 2
    assert "no reset event" in capsys.readouterr().err
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(np.random.default_rng(0).bytes(1000))
    assert main(["verify", str(junk)]) == 2
    assert main(["verify", str(tmp_path / "absent.mcap")]) == 2


def test_bad_config_in_the_reset_is_a_clear_error(rec_path, tmp_path):
    def edit(kind, msg):
        if isinstance(msg, Event) and msg.kind == "reset":
            msg.data["config"]["no_such_option"] = 1
            return True
        return False

    with pytest.raises(RecordingError, match="config"):
        verify_recording(rewrite(rec_path, tmp_path / "badcfg.mcap", edit))


def test_a_recording_of_the_numpy_core_is_refused_naming_its_version(rec_path, tmp_path, capsys):
    """Recordings made before the compiled kernel carry no ``numerics`` (their core rounded transcendental
    functions differently): exact verification is refused with one line naming the version; with a
    tolerance they are checked."""
    def edit(kind, msg):
        if isinstance(msg, Event) and msg.kind == "reset":
            del msg.data["numerics"]
            msg.data["version"] = "0.1.0"
            return True
        return False

    old = rewrite(rec_path, tmp_path / "numpy_core.mcap", edit)
    assert main(["verify", str(old)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "aamcm 0.1.0" in err[0] and "numerics 1" in err[0], err
    assert main(["verify", "--tolerance", "1e-4", str(old)]) == 0
    assert capsys.readouterr().out.splitlines()[0] == "identical"
