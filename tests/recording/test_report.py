"""``aamcm report``: the metrics and figures of docs/recording.md#reports from a recording alone."""

from __future__ import annotations

import json

import pytest

from sim_server.cli import main
from sim_server.core.terminal import TERMINAL_STATES
from sim_server.recording import read_recording
from sim_server.recording.flights import episodes
from tests.recording.reckit import SWAPS, synthetic_recording

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def rec_path(tmp_path_factory):
    return synthetic_recording(tmp_path_factory.mktemp("report"))


def test_report_writes_results_and_figures(rec_path, tmp_path, capsys):
    out = tmp_path / "rep"
    assert main(["report", str(rec_path), "--out", str(out)]) == 0
    assert "| terminal state |" in capsys.readouterr().out
    doc = json.loads((out / "results.json").read_text())
    assert doc["schema"] == "aamcm.results/1" and doc["task"] == "T3" and doc["seed"] == 1
    assert doc["energy_kwh"] == [20.0, 250.0] and doc["days"] == 1
    rec = read_recording(rec_path)
    ended = sum(1 for m in rec.of_kind("events") if m.decode().kind == "terminal")
    assert sum(a["flights"] for a in doc["agents"].values()) == ended
    assert set(doc["agents"]) == {"synthetic", *SWAPS.values()}  # attributed to the kind flying at the end
    for a in doc["agents"].values():
        fr = a["terminal"]
        assert set(fr) == set(TERMINAL_STATES)
        assert sum(v["mean"] for v in fr.values()) == pytest.approx(1.0)
        for v in fr.values():
            assert v["lo"] <= v["mean"] <= v["hi"]
        assert a["reached_vertiport"]["mean"] == pytest.approx(
            fr["destination"]["mean"] + fr["alternate_vertiport"]["mean"] + fr["departure_vertiport"]["mean"])
        assert isinstance(a["reward_per_flight"], float)
        assert a["time_in_flight_s"] > 0 and a["actions_per_flight"] >= 0
        assert a["p_casualty"] == {"mean": None, "max": None}  # T3: ground risk not modelled, so no P_c
    assert doc["ground_risk"]["modelled"] is False
    assert doc["agent_switches"][0]["to"] == SWAPS[40] and doc["agent_switches"][0]["step"] == 40
    assert sum(doc["fallbacks"].values()) == 3 and doc["recording"]["complete"]
    md = (out / "results.md").read_text()
    assert "## Terminal states" in md and "track_map.png" in md and "synthetic → heuristic" in md
    for png in ("track_map.png", "terminal_states.png"):
        assert (out / png).read_bytes()[:8] == PNG


def test_report_by_host_and_the_agent_attribution(rec_path, tmp_path):
    out = tmp_path / "rep"
    assert main(["report", str(rec_path), "--out", str(out), "--by", "host", "--no-figures"]) == 0
    doc = json.loads((out / "results.json").read_text())
    assert list(doc["agents"]) == ["synthetic"] and doc["grouped_by"] == "host"
    assert not (out / "track_map.png").exists()
    eps = episodes(read_recording(rec_path))
    flights = [f for f in eps[0].flights.values() if f.terminal]
    switch_t = 40 * 5.0
    assert all(f.agent == "synthetic" for f in flights if f.t_end_s < switch_t)
    assert all(f.agent == "heuristic" for f in flights if f.t_end_s > switch_t)


def test_hazard_centres_for_the_map_come_from_the_run(rec_path):
    from sim_server.recording.flights import hazards_of

    ep = episodes(read_recording(rec_path))[0]
    hz, _ = hazards_of(ep)
    kinds = [h["kind"] for h in hz]
    assert kinds.count("loss_of_control") == 2 and kinds.count("nofly") == 1  # T3: one each, + LOC from the stack
    added = [h for h in hz if abs(h["lat"] - 40.75) < 1e-6 and abs(h["lon"] + 73.98) < 1e-6]
    assert added and added[0]["kind"] == "loss_of_control"
