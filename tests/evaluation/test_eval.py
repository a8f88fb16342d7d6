"""``aamcm eval``: bootstrap coverage, reproducibility, outputs, bad arguments."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from argparse import Namespace
from pathlib import Path

import numpy as np
import pytest

from agent_client.cli.eval import chunk_days, evaluate, parse_args, run_chunk, split_agents
from sim_server.core.terminal import TERMINAL_STATES
from sim_server.summary import bootstrap_difference, bootstrap_interval
from tests.clikit import run_cli

ROOT = Path(__file__).resolve().parents[2]


def test_bootstrap_interval_covers_the_true_mean() -> None:
    """Bernoulli(0.3) flights in 30 groups of 10–30: the ±2σ interval covers 0.3 in about 95 % of runs."""
    rng = np.random.default_rng(12345)
    hits = 0
    reps = 200
    for r in range(reps):
        sizes = rng.integers(10, 31, size=30)
        groups = np.repeat(np.arange(30), sizes)
        values = rng.random(len(groups)) < 0.3
        iv = bootstrap_interval(values, groups, n_boot=1000, seed=r)
        hits += iv["lo"] <= 0.3 <= iv["hi"]
    assert 0.88 * reps <= hits <= 0.99 * reps, hits


def test_paired_difference_of_identical_agents_is_zero() -> None:
    rng = np.random.default_rng(1)
    g = np.repeat(np.arange(20), 15)
    v = rng.random(len(g)) < 0.4
    iv = bootstrap_difference(v, g, v, g)
    assert iv["mean"] == 0.0 and iv["lo"] == pytest.approx(0.0) and iv["hi"] == pytest.approx(0.0)
    iv = bootstrap_difference(np.ones(len(g)), g, v, g)
    assert iv["lo"] > 0.5


def _args(tmp: Path, **kw) -> Namespace:
    base = dict(agents="nominal,heuristic", task="T3", days="2", energy="20-250", workers="1", seed="0",
                out=str(tmp), scenario="nyc", window_h="0.25", chunk=None, no_progress=True, no_figures=False)
    base.update(kw)
    return Namespace(**base)


def _strip(doc: dict) -> dict:
    return {k: v for k, v in doc.items() if k not in ("wall_time_s", "workers", "chunk_days")}


def test_eval_is_reproducible_and_writes_its_files(tmp_path: Path) -> None:
    a = evaluate(parse_args(_args(tmp_path / "a")), show_progress=False)
    b = evaluate(parse_args(_args(tmp_path / "b", chunk="1", no_figures=True)), show_progress=False,
                 figures=False)
    assert _strip(a) == _strip(b)  # same seed, other chunking: the same numbers
    # and through the command line, in 2 spawned worker processes
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    p = subprocess.run([sys.executable, "-m", "sim_server.cli", "eval", "--agents", "nominal,heuristic", "--days", "2",
                        "--window-h", "0.25", "--workers", "2", "--chunk", "1", "--no-figures", "--no-progress",
                        "--out", str(tmp_path / "c")], capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)
    assert p.returncode == 0, p.stderr
    c = json.loads((tmp_path / "c" / "results.json").read_text())
    assert c["agents"] == json.loads(json.dumps(a["agents"]))
    assert a["schema"] == "aamcm.results/1" and a["days"] == 2 and a["energy_kwh"] == [20.0, 250.0]
    for agent in ("nominal", "heuristic"):
        block = a["agents"][agent]
        assert block["flights"] > 100
        assert set(block["terminal"]) == set(TERMINAL_STATES)
        total = sum(block["terminal"][s]["mean"] for s in TERMINAL_STATES)
        assert total == pytest.approx(1.0)
        for iv in [*block["terminal"].values(), block["reached_vertiport"]]:
            assert iv["lo"] <= iv["mean"] <= iv["hi"]
    assert a["agents"]["heuristic"]["reached_vertiport"]["mean"] > a["agents"]["nominal"]["reached_vertiport"]["mean"]
    assert a["agents"]["nominal"]["actions_per_flight"] == 0.0
    # paired differences are taken against the paper's heuristic when it is flown, for reached and LOC
    assert a["baseline"] == "heuristic" and list(a["comparisons"]) == ["nominal − heuristic"]
    diff = a["comparisons"]["nominal − heuristic"]
    assert diff["lo"] <= diff["mean"] <= diff["hi"] and diff["mean"] < 0
    assert list(a["comparisons_loss_of_control"]) == ["nominal − heuristic"]
    out = tmp_path / "a"
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["agents"] == a["agents"]
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert len(rows) == 2 * (len(TERMINAL_STATES) + 1)
    assert {r["agent"] for r in rows} == {"nominal", "heuristic"}
    md = (out / "results.md").read_text()
    assert "reached a vertiport" in md and "heuristic" in md
    for png in ("terminal_states.png", "tracks_day0.png"):
        data = (out / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
    # T3 models no ground risk: no P_c anywhere, null in results.json, a dash in the tables, no P_c figure
    assert on_disk["ground_risk"]["modelled"] is False
    for block in on_disk["agents"].values():
        assert block["p_casualty"] == {"mean": None, "max": None}
        assert block["falls"]["expected_casualty_events_per_window"] is None
        assert block["falls"]["count"] > 0  # flights still fell: only their P_c is not modelled
    assert "| P_c per fall, mean / max | — / — | — / — |" in md and "not modelled in T3" in md
    assert not (out / "ground_risk.png").exists()


def test_nominal_fast_path_matches_run_local() -> None:
    """eval steps the core without observations for the nominal agent: the same flights as run_local."""
    from agent_client.agents import AgentContext, NominalAgent
    from agent_client.local import run_local
    from sim_server.core.scenario import load_scenario
    from sim_server.core.simulation import EpisodeSpec, Simulation
    from sim_server.episode import build_config

    job = {"index": 0, "agent": "nominal", "days": [0, 1], "task": "T3", "energy": (20.0, 250.0), "seed": 0,
           "scenario": "nyc", "window_h": 0.25}
    fast = run_chunk(job, progress=lambda x: None)
    sc = load_scenario("nyc")
    sim = Simulation(build_config("T3", window_h=0.25, overrides={"record_tracks": False}), sc,
                     [EpisodeSpec(0, 0), EpisodeSpec(0, 1)])
    run_local(sim, NominalAgent(AgentContext(sc, "T3")))
    c = sim.log.columns()
    np.testing.assert_array_equal(fast["terminal"], c["terminal"])
    np.testing.assert_allclose(fast["reward"], c["reward"])
    assert len(fast["tracks"]) == int((c["episode"] == 0).sum())


def test_argument_helpers() -> None:
    assert split_agents("nominal,heuristic:risk=sum,p_floor=1e-4, heuristic-risk") == [
        "nominal", "heuristic:risk=sum,p_floor=1e-4", "heuristic-risk"]
    assert chunk_days(100, 2, 2) == 25
    assert chunk_days(3, 2, 16) == 1
    assert chunk_days(10, 1, 1, chunk=4) == 4


@pytest.mark.parametrize(("argv", "needle"), [
    (["--agents", "nominal,bogus"], "unknown agent kind 'bogus'"),
    (["--energy", "abc"], "energy range"),
    (["--energy", "90-20"], "0 < LO <= HI"),
    (["--days", "0"], "--days must be >= 1"),
    (["--workers", "0"], "--workers must be >= 1"),
    (["--task", "T9"], "unknown task 'T9'"),
    (["--agents", "nominal,heuristic", "--baseline", "heuristic-plus"], "--baseline 'heuristic-plus' is not one of"),
])
def test_bad_arguments_exit_2_with_a_reason(tmp_path: Path, argv: list[str], needle: str, capsys) -> None:
    p = run_cli(capsys, "eval", "--days", "1", "--out", str(tmp_path), *argv)
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert needle in p.stderr, p.stderr
    assert p.stderr.startswith("aamcm eval: error:")
    assert not (tmp_path / "results.json").exists()
