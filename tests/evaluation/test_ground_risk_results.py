"""What the results say about ground risk: falls apart from landings, per window and per flight-hour, and a
scenario that no population covers refused, or flown over an explicit zero population that every output names."""

from __future__ import annotations

import json
from argparse import Namespace
from pathlib import Path

import numpy as np
import pytest

from agent_client.cli.eval import evaluate, parse_args
from agent_client.evaluation.report import results_markdown
from sim_server.core.terminal import CODE
from sim_server.summary import results_document, summarize_columns, terminal_table
from tests.clikit import run_cli
from tests.plugins.test_land_and_population_choice import write_city

PNG = b"\x89PNG\r\n\x1a\n"


def _columns() -> dict[str, np.ndarray]:
    # two windows; P_c at the terminal state of each flight
    names = ["loss_of_control", "out_of_energy", "destination", "alternate_vertiport", "loss_of_control",
             "window_end", "departure_vertiport", "no_fly"]
    return {"terminal": np.array([CODE[n] for n in names]),
            "day": np.array([0, 0, 0, 0, 1, 1, 1, 1]),
            "p_casualty": np.array([0.5, 0.25, 0.9, 0.7, 0.0, 0.3, 0.6, 0.8]),
            "actions": np.zeros(8), "time_in_flight_s": np.full(8, 1800.0), "reward": np.zeros(8)}


def test_falls_and_landings_are_reported_apart() -> None:
    a = summarize_columns(_columns(), n_boot=50)
    falls = a["falls"]
    assert falls["count"] == 3 and falls["fraction"] == pytest.approx(3 / 8)
    assert a["p_casualty"] == {"mean": pytest.approx(0.25), "max": pytest.approx(0.5)}  # the headline: falls
    assert falls["expected_casualty_events_per_window"] == pytest.approx(0.75 / 2)
    assert falls["expected_casualty_events_per_flight_hour"] == pytest.approx(0.75 / 4.0)  # 8 flights x 0.5 h
    loc, ooe = falls["by_state"]["loss_of_control"], falls["by_state"]["out_of_energy"]
    assert loc["count"] == 2 and loc["p_casualty_mean"] == pytest.approx(0.25)
    assert ooe["count"] == 1 and ooe["expected_casualty_events_per_window"] == pytest.approx(0.125)
    landed = a["landed"]
    assert landed["count"] == 3  # destination, alternate, departure
    assert landed["p_casualty_if_it_had_fallen_here"] == {"mean": pytest.approx(2.2 / 3), "max": pytest.approx(0.9)}
    # not modelled: every P_c figure is None, the counts stay
    off = summarize_columns(_columns(), n_boot=50, modelled=False)
    assert off["p_casualty"] == {"mean": None, "max": None}
    assert off["falls"]["count"] == 3 and off["falls"]["expected_casualty_events_per_flight_hour"] is None
    assert off["landed"]["p_casualty_if_it_had_fallen_here"]["mean"] is None


def test_the_task_decides_what_is_modelled_when_the_writer_does_not_say() -> None:
    for task, modelled in (("T3", False), ("T4", False), ("T5", True)):
        doc = results_document({"a": _columns()}, task=task, days=2, energy_kwh=(20, 250), seed=0,
                               wall_time_s=1.0, n_boot=20)
        assert doc["ground_risk"]["modelled"] is modelled
        assert (doc["agents"]["a"]["p_casualty"]["mean"] is None) is not modelled
        table = terminal_table(doc)
        assert ("| P_c per fall, mean | — |" in table) is not modelled
        md = results_markdown({**doc, "comparisons": {}})
        assert ("not modelled" in md) is not modelled
    # a server's results carry the config: a zero raster there is named in the table
    doc = results_document({"a": _columns()}, task="T5", days=2, energy_kwh=(20, 250), seed=0, wall_time_s=1.0,
                           n_boot=20, extra={"config": {"plugins": ["ground_risk"], "ground_risk": {"raster": "zero"}}})
    assert doc["ground_risk"]["zero_population"] is True
    assert "ZERO-population" in terminal_table(doc)


def _args(tmp: Path, **kw) -> Namespace:
    base = dict(agents="nominal", task="T5", days="1", energy="20-250", workers="1", seed="0", out=str(tmp),
                scenario="nyc", window_h="0.25", chunk=None, no_progress=True, no_figures=False,
                zero_population=False)
    base.update(kw)
    return Namespace(**base)


def test_a_t5_evaluation_separates_falls_from_landings(tmp_path: Path) -> None:
    doc = evaluate(parse_args(_args(tmp_path)), show_progress=False)
    gr = doc["ground_risk"]
    assert gr["modelled"] and gr["population"] == "synthetic_nyc" and not gr["zero_population"]
    a = doc["agents"]["nominal"]
    assert a["falls"]["count"] > 0 and a["landed"]["count"] > 0
    assert a["p_casualty"]["mean"] == a["falls"]["p_casualty_mean"]
    assert a["falls"]["count"] == sum(a["falls"]["by_state"][s]["count"] for s in ("loss_of_control",
                                                                                    "out_of_energy"))
    assert a["landed"]["p_casualty_if_it_had_fallen_here"]["mean"] is not None
    on_disk = json.loads((tmp_path / "results.json").read_text())
    assert on_disk["ground_risk"] == gr and on_disk["agents"]["nominal"]["falls"] == json.loads(json.dumps(a["falls"]))
    md = (tmp_path / "results.md").read_text()
    assert "landed flights: P_c if it had fallen there" in md and "expected casualty events / 0.25-h window" in md
    assert (tmp_path / "ground_risk.png").read_bytes()[:8] == PNG


def test_a_city_outside_new_york_is_refused_or_flown_over_an_explicit_zero_population(tmp_path: Path, capsys) -> None:
    city = write_city(tmp_path / "city")
    common = ("eval", "--task", "T5", "--scenario", str(city), "--agents", "nominal", "--days", "1",
              "--window-h", "0.25", "--workers", "1", "--no-progress")
    p = run_cli(capsys, *common, "--out", str(tmp_path / "refused"))
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("aamcm eval: error: ground risk is on but no population covers")
    assert "--zero-population" in lines[0] and "Traceback" not in p.stderr
    assert not (tmp_path / "refused" / "results.json").exists()
    # the sim server refuses it the same way, at start-up (loopback only)
    from sim_server.launch import free_port

    p = run_cli(capsys, "sim", "--sim-id", "s1", "--task", "T5", "--scenario", str(city), "--listen",
             f"tcp/127.0.0.1:{free_port()}", "--exit-at-end")
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip().splitlines()[-1].startswith("aamcm sim: error: ground risk is on but no population")
    # T3 has no ground risk: the same scenario flies
    p = run_cli(capsys, *common[:2], "T3", *common[3:], "--no-figures", "--out", str(tmp_path / "t3"))
    assert p.returncode == 0, p.stderr
    # asked for explicitly: flown with nobody on the ground, and every output says so
    out = tmp_path / "zero"
    p = run_cli(capsys, *common, "--zero-population", "--out", str(out))
    assert p.returncode == 0, p.stderr
    assert "ZERO-population" in p.stdout  # the table
    assert "ZERO-population" in p.stderr  # the log
    doc = json.loads((out / "results.json").read_text())
    assert doc["ground_risk"]["modelled"] and doc["ground_risk"]["zero_population"] is True
    assert doc["ground_risk"]["population"] == "zero"
    a = doc["agents"]["nominal"]
    assert a["falls"]["count"] > 0 and a["p_casualty"]["mean"] == 0.0  # computed, and 0 by construction
    assert a["falls"]["expected_casualty_events_per_window"] == 0.0
    assert "ZERO-population" in (out / "results.md").read_text()
    assert (out / "ground_risk.png").read_bytes()[:8] == PNG
