"""``aamcm train``: argument checks (exit 2), the curriculum end to end with transfer of weights, resume."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from agent_client.agents import AgentContext, make_agent
from agent_client.drl.train import TrainArgs, load_checkpoint_file, make_algo_args, train, weights_digest
from sim_server.cli import main
from tests.drl.drlkit import TINY_NET, TINY_SACD

ROOT = Path(__file__).resolve().parents[2]
QUICK = ["--episodes", "2", "--eval-days", "1", "--window-h", "0.25", "--fleet", "10", "--no-progress"]
HP = [x for k, v in {**TINY_NET, "num_steps": 16, "minibatch_size": 256}.items() for x in ("--hp", f"{k}={v}")]


@pytest.mark.parametrize(("argv", "reason"), [
    (["--algo", "foo"], "unknown algorithm 'foo'"),
    (["--algo", "sacd-a", "--tasks", "T1,T9"], "unknown task(s) T9"),
    (["--algo", "d2mav-a", "--iterations", "0"], "iterations must be >= 1"),
    (["--algo", "d2mav-a", "--hp", "gamma"], "KEY=VALUE"),
    (["--algo", "d2mav-a", "--train-hazards", "5"], "more than the 8 hazards an episode holds"),
], ids=["algo", "task", "iterations", "hp", "train-hazards"])
def test_bad_arguments_exit_2(argv, reason, tmp_path, capsys) -> None:
    assert main(["train", *argv, "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert reason in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


def test_train_hazards_densify_training_episodes_only() -> None:
    """--train-hazards K: K of each hazard kind in the training episodes of a task with hazards, none where the
    task has none, and the task's own one of each wherever the run evaluates."""
    from sim_server.core.episodes import EpisodeSpec
    from sim_server.core.simulation import Simulation
    from sim_server.core.tasks import task_config

    args = TrainArgs(algo="d2mav-a", train_hazards=3, window_h=0.1, fleet=5)
    assert (args.training_config("T1").hazards.nofly, args.training_config("T1").hazards.loss_of_control) == (0, 0)
    cfg = args.training_config("T5")
    assert (cfg.hazards.nofly, cfg.hazards.loss_of_control) == (3, 3)
    sim = Simulation(args.training_config("T3"), episodes=[EpisodeSpec(seed=0, day=0)])
    kinds = sim.hazards.kind[0][sim.hazards.on[0]]
    assert sorted(kinds.tolist()) == [0, 0, 0, 1, 1, 1]
    one = Simulation(task_config("T3", **args.sim_overrides()), episodes=[EpisodeSpec(seed=0, day=0)])
    assert one.hazards.on[0].sum() == 2
    # the first hazard of each kind is where the one-hazard task puts it
    for k in (0, 1):
        first = sim.hazards.xy[0][sim.hazards.on[0] & (sim.hazards.kind[0] == k)][0]
        np.testing.assert_array_equal(first, one.hazards.xy[0][one.hazards.on[0] & (one.hazards.kind[0] == k)][0])


def test_simulator_and_heuristic_paths_never_import_torch() -> None:
    code = ("import sim_server.core.simulation, agent_client.agents, agent_client.cli.train, sys; "
            "agent_client.agents.available(); assert 'torch' not in sys.modules")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60,
                       env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert r.returncode == 0, r.stderr


def _rows(run: Path) -> list[dict[str, str]]:
    with (run / "metrics.csv").open(newline="") as f:
        return list(csv.DictReader(f))


def test_curriculum_end_to_end_transfer_and_resume(tmp_path, capsys) -> None:
    run = tmp_path / "run"
    rc = main(["train", "--algo", "d2mav-a", "--tasks", "T1,T2", "--iterations", "3", "--eval-every", "2",
               "--out", str(run), *QUICK, *HP])
    assert rc == 0
    assert "T2" in capsys.readouterr().out
    for task in ("T1", "T2"):
        assert (run / task / "best.pt").is_file() and (run / task / "last.pt").is_file()
    assert (run / "learning_curve.png").stat().st_size > 1000
    rows = _rows(run)
    assert [(r["task"], r["iteration"]) for r in rows] == [(t, str(i)) for t in ("T1", "T2") for i in (1, 2, 3)]
    assert {"charts/rolling_return", "charts/eval_reached_vertiport", "losses/policy_loss"} <= set(rows[0])
    assert [bool(r["charts/eval_reached_vertiport"]) for r in rows] == [False, True, True] * 2

    # T2 started from T1's best: the weights the learner held at T2's start are T1/best.pt's
    t1_best = load_checkpoint_file(run / "T1" / "best.pt")
    t2_last = load_checkpoint_file(run / "T2" / "last.pt")
    assert t1_best["task"] == "T1" and t1_best["args"]["hidden_dim"] == TINY_NET["hidden_dim"]
    assert t2_last["init_from"]["path"] == "T1/best.pt"
    assert t2_last["init_from"]["digest"] == weights_digest(t1_best["weights"])
    assert t2_last["finished"] and t2_last["iteration"] == 3

    # the best checkpoint is an agent (a folder holding best.pt is accepted too)
    import numpy as np

    from sim_server.core.scenario import load_scenario
    agent = make_agent(f"d2mav-a:{run / 'T2'}", AgentContext(scenario=load_scenario("nyc"), task="T2"))
    assert agent.info["task"] == "T2"

    # interrupt T2 after its 2nd iteration (as a crash would leave it) and resume
    import torch
    t2_last["finished"], t2_last["iteration"] = False, 2
    torch.save(t2_last, run / "T2" / "last.pt")
    assert main(["train", "--resume", str(run), "--no-progress"]) == 0
    rows = _rows(run)
    assert [(r["task"], r["iteration"]) for r in rows] == [(t, str(i)) for t in ("T1", "T2") for i in (1, 2, 3)]
    resumed = load_checkpoint_file(run / "T2" / "last.pt")
    assert resumed["finished"] and resumed["iteration"] == 3
    assert resumed["learner"]["updates"] > t2_last["learner"]["updates"]
    assert np.isfinite(float(rows[-1]["losses/value_loss"]))

    # everything finished: resume has nothing left to do
    assert main(["train", "--resume", str(run), "--no-progress"]) == 0
    assert len(_rows(run)) == 6
    # and a new run will not overwrite this one
    assert main(["train", "--algo", "d2mav-a", "--tasks", "T1", "--out", str(run), *QUICK]) == 2


def test_sacd_curriculum_keeps_best_checkpoint(tmp_path) -> None:
    run = tmp_path / "sacd"
    args = TrainArgs(algo="sacd-a", tasks=("T1",), out=str(run), iterations=2, episodes=2, eval_every=1,
                     eval_days=1, window_h=0.25, fleet=10, progress=False)
    summary = train(args, make_algo_args("sacd-a", TINY_SACD))
    best = load_checkpoint_file(run / "T1" / "best.pt")
    rows = _rows(run)
    scores = [float(r["charts/eval_reached_vertiport"]) for r in rows]
    assert best["eval_score"] == pytest.approx(max(scores)) == summary["T1"]["best_eval"]
    assert best["iteration"] == 1 + scores.index(max(scores))  # the first evaluation that scored best
    assert {"losses/qf1_loss", "losses/alpha", "charts/buffer_size"} <= set(rows[0])
