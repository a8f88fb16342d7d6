"""Held-out days: training, validation and evaluation fly disjoint day streams; checkpoints record theirs and
``aamcm eval`` refuses a checkpoint trained on the days it is asked to fly. Also what a run folder records
(provenance, TensorBoard scalars) and how ``aamcm train`` treats a finished run."""

from __future__ import annotations

from pathlib import Path

import pytest

from agent_client.drl.checkpoints import checkpoint_days, checkpoint_turns
from agent_client.drl.train import load_checkpoint_file
from sim_server.cli import main
from sim_server.core.days import TRAINING_START, VALIDATION_START, DayRange, evaluation_days, training_days
from tests.drl.drlkit import TINY_NET

QUICK = ["--episodes", "2", "--eval-days", "1", "--window-h", "0.25", "--fleet", "10", "--no-progress"]
HP = [x for k, v in {**TINY_NET, "num_steps": 16, "minibatch_size": 256}.items() for x in ("--hp", f"{k}={v}")]


def test_day_streams_are_disjoint() -> None:
    train, val = training_days(40, 0), DayRange(0, VALIDATION_START, VALIDATION_START + 10)
    ev = evaluation_days(100, 0)
    assert not train.overlaps(ev) and not val.overlaps(ev) and not train.overlaps(val)
    assert DayRange(0, 0, 40).overlaps(ev)
    assert not DayRange(1, 0, 40).overlaps(ev)  # another traffic seed is another day
    with pytest.raises(ValueError, match="1..1000000 days"):
        training_days(2_000_000, 0)


@pytest.fixture(scope="module")
def run(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("held_out") / "run"
    rc = main(["train", "--algo", "d2mav-a", "--tasks", "T1,T2", "--iterations", "5,T1=2", "--minutes", "T2=1e-6",
               "--eval-every", "2", "--train-days", "3", "--out", str(out), *QUICK, *HP])
    assert rc == 0
    return out


def test_checkpoint_records_days_command_commit_and_wall_time(run) -> None:
    ck = load_checkpoint_file(run / "T1" / "best.pt")
    prov = ck["provenance"]
    assert prov["training_days"] == {"seed": 0, "start": TRAINING_START, "stop": TRAINING_START + 3}
    assert prov["validation_days"] == {"seed": 0, "start": VALIDATION_START, "stop": VALIDATION_START + 1}
    assert prov["command"].startswith("aamcm train --algo d2mav-a --tasks T1,T2 --iterations 5,T1=2")
    assert prov["commit"] and prov["wall_s"] >= 0
    assert checkpoint_days(ck) == [training_days(3, 0), DayRange(0, VALIDATION_START, VALIDATION_START + 1)]


def test_per_task_iterations_and_wall_budget(run) -> None:
    t1 = load_checkpoint_file(run / "T1" / "last.pt")
    t2 = load_checkpoint_file(run / "T2" / "last.pt")
    assert t1["iteration"] == 2 and t1["finished"]
    # T2 had 5 iterations but a budget far below one iteration: it ends (evaluated, finished) after the first
    assert t2["iteration"] == 1 and t2["finished"] and (run / "T2" / "best.pt").is_file()


def test_tensorboard_scalars_beside_metrics_csv(run) -> None:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    files = list((run / "tb").glob("events.out.tfevents.*"))
    assert files
    acc = EventAccumulator(str(run / "tb"))
    acc.Reload()
    tags = set(acc.Tags()["scalars"])
    assert {"charts/rolling_return", "charts/eval_reached_vertiport", "losses/policy_loss"} <= tags
    assert len(acc.Scalars("charts/sps")) == 3  # one per iteration (2 of T1, 1 of T2)


def test_finished_run_is_reported(run, capsys) -> None:
    assert main(["train", "--resume", str(run), "--no-progress"]) == 0
    assert "finished training run" in capsys.readouterr().out
    assert main(["train", "--algo", "d2mav-a", "--tasks", "T1,T2", "--out", str(run), *QUICK]) == 2
    err = capsys.readouterr().err
    assert "already holds a finished training run" in err and len(err.strip().splitlines()) == 1


def test_eval_accepts_held_out_and_refuses_overlapping_checkpoint(run, tmp_path, capsys) -> None:
    import torch

    # in-process (one worker flies in this process): the refusal is the command's own exit 2 and stderr line
    base = ["eval", "--task", "T1", "--days", "2", "--workers", "1", "--window-h", "0.1", "--no-progress",
            "--no-figures"]
    assert main([*base, "--agents", f"d2mav-a:{run / 'T2' / 'best.pt'}", "--out", str(tmp_path / "ok")]) == 0
    assert (tmp_path / "ok" / "results.json").is_file()
    ck = load_checkpoint_file(run / "T2" / "best.pt")
    ck["provenance"]["training_days"] = {"seed": 0, "start": 1, "stop": 41}  # trained on evaluation days 1..40
    torch.save(ck, tmp_path / "leaky.pt")
    capsys.readouterr()
    assert main([*base, "--agents", f"d2mav-a:{tmp_path / 'leaky.pt'}", "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert "overlaps the evaluation's days 0..1 of seed 0" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "bad" / "results.json").exists()
    # another traffic seed flies other days: accepted
    assert main([*base, "--seed", "1", "--agents", f"d2mav-a:{tmp_path / 'leaky.pt'}",
                 "--out", str(tmp_path / "o")]) == 0
    # a checkpoint from before the day streams trained on days 0..train_days-1: refused too
    del ck["provenance"]
    torch.save(ck, tmp_path / "legacy.pt")
    capsys.readouterr()
    assert main([*base, "--agents", f"d2mav-a:{tmp_path / 'legacy.pt'}", "--out", str(tmp_path / "legacy")]) == 2
    assert "trained on days 0..2 of seed 0" in capsys.readouterr().err


@pytest.mark.parametrize("kind", ["sacd-a", "d2mav-a"])
def test_shipped_policies_load_and_were_trained_on_held_out_days(kind) -> None:
    from agent_client.agents import AgentContext, make_agent
    from agent_client.drl.agents import shipped_policy
    from sim_server.core.scenario import load_scenario

    path = shipped_policy(kind)
    assert path.is_file() and path.stat().st_size < 5 * 2**20
    agent = make_agent(kind, AgentContext(scenario=load_scenario("nyc"), task="T5"))
    assert agent.info["task"] == "T5"
    assert agent.trained_on and not any(r.overlaps(evaluation_days(100, 0)) for r in agent.trained_on)
    prov = load_checkpoint_file(path)["provenance"]
    assert prov["command"].startswith(f"aamcm train --algo {kind}") and prov["commit"] and prov["wall_s"] > 0


def test_shipped_ablation_policy_records_its_turns_and_flies_only_with_them(tmp_path, capsys) -> None:
    from agent_client.drl.agents import SHIPPED_DIR

    path = SHIPPED_DIR / "ablation" / "d2mav-a-turns30.pt"
    for f in (path, SHIPPED_DIR / "ablation" / "d2mav-a-turns30-alt1.pt"):
        ck = load_checkpoint_file(f)
        assert f.stat().st_size < 5 * 2**20 and ck["algo"] == "d2mav-a" and ck["task"] == "T5"
        assert checkpoint_turns(ck) == (-30.0, -5.0, 0.0, 5.0, 30.0)
        assert "--turns=-30,-5,0,5,30" in ck["provenance"]["command"]
        assert not any(r.overlaps(evaluation_days(100, 0)) for r in checkpoint_days(ck))
    assert ck["train_args"]["overrides"]["reward.vertiport_alternate"] == 1.0  # the reward ablation
    base = ["eval", "--task", "T5", "--days", "1", "--workers", "1", "--window-h", "0.1", "--no-progress",
            "--no-figures", "--agents", f"d2mav-a:{path}"]
    capsys.readouterr()
    assert main([*base, "--out", str(tmp_path / "paper")]) == 2
    assert main([*base, "--turns=-30,-5,0,5,30", "--out", str(tmp_path / "ablation")]) == 0


def test_init_fine_tunes_a_checkpoint_and_inherits_its_days(run, tmp_path, capsys) -> None:
    """--init CKPT: the first task starts from CKPT's weights (the transfer is recorded with their digest), the
    days CKPT saw stay the new policy's, and a checkpoint of another algorithm or network is refused at once."""
    import torch

    from agent_client.drl.train import weights_digest

    src = load_checkpoint_file(run / "T2" / "best.pt")
    src["provenance"]["training_days"] = {"seed": 0, "start": 1, "stop": 41}  # it saw evaluation days 1..40
    torch.save(src, tmp_path / "leaky.pt")
    out = tmp_path / "ft"
    assert main(["train", "--algo", "d2mav-a", "--tasks", "T2", "--iterations", "1", "--eval-every", "1",
                 "--init", str(tmp_path / "leaky.pt"), "--out", str(out), *QUICK, *HP]) == 0
    ck = load_checkpoint_file(out / "T2" / "best.pt")
    assert ck["init_from"]["path"] == str(tmp_path / "leaky.pt") and ck["init_from"]["task"] == "T2"
    assert ck["init_from"]["digest"] == weights_digest(src["weights"])  # it started from those weights
    assert weights_digest(ck["weights"]) != weights_digest(src["weights"])  # and trained them
    assert DayRange(0, 1, 41) in checkpoint_days(ck)
    capsys.readouterr()
    base = ["eval", "--task", "T1", "--days", "2", "--workers", "1", "--window-h", "0.1", "--no-progress",
            "--no-figures"]
    assert main([*base, "--agents", f"d2mav-a:{out / 'T2' / 'best.pt'}", "--out", str(tmp_path / "bad")]) == 2
    assert "overlaps the evaluation's days 0..1 of seed 0" in capsys.readouterr().err
    # refused before anything is written: another algorithm, another network, not a checkpoint
    for argv, reason in ((["--algo", "sacd-a"], "is a d2mav-a checkpoint, not sacd-a"),
                         (["--algo", "d2mav-a", "--hp", "hidden_dim=16"], "its network differs from this run's")):
        bad = tmp_path / "refused"
        assert main(["train", *argv, "--init", str(run / "T2" / "best.pt"), "--out", str(bad), *QUICK]) == 2
        err = capsys.readouterr().err
        assert reason in err and len(err.strip().splitlines()) == 1 and not bad.exists()
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    for init, reason in ((tmp_path / "nothing.pt", "no such checkpoint file"), (tmp_path / "junk.pt",
                                                                               "not a training checkpoint")):
        assert main(["train", "--algo", "d2mav-a", "--init", str(init), "--out", str(tmp_path / "r2"), *QUICK]) == 2
        err = capsys.readouterr().err
        assert reason in err and len(err.strip().splitlines()) == 1 and not (tmp_path / "r2").exists()


def test_action_set_ablation_is_recorded_and_flown_only_with_its_turns(run, tmp_path, capsys) -> None:
    """``aamcm train --turns`` records its action set in the checkpoints; ``aamcm eval`` flies that policy only
    with the same ``--turns`` and a paper-turn policy only without (exit 2, one line, nothing written)."""
    out = tmp_path / "fast"
    assert main(["train", "--algo", "d2mav-a", "--tasks", "T1", "--iterations", "1", "--eval-every", "1",
                 "--train-days", "2", "--turns=-30,-5,0,5,30", "--out", str(out), *QUICK, *HP]) == 0
    fast = out / "T1" / "best.pt"
    assert checkpoint_turns(load_checkpoint_file(fast)) == (-30.0, -5.0, 0.0, 5.0, 30.0)
    assert checkpoint_turns(load_checkpoint_file(run / "T1" / "best.pt")) == (-5.0, -1.0, 0.0, 1.0, 5.0)
    base = ["eval", "--task", "T1", "--days", "1", "--workers", "1", "--window-h", "0.1", "--no-progress",
            "--no-figures"]
    capsys.readouterr()
    assert main([*base, "--agents", f"heuristic,d2mav-a:{fast}", "--out", str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert "trained with turns -30,-5,0,5,30 deg, not the -5,-1,0,1,5" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "bad").exists()
    assert main([*base, "--agents", f"d2mav-a:{run / 'T1' / 'best.pt'}", "--turns=-30,-5,0,5,30",
                 "--out", str(tmp_path / "bad2")]) == 2
    assert "evaluate it with --turns=-5,-1,0,1,5" in capsys.readouterr().err
    assert main([*base, "--agents", f"heuristic,d2mav-a:{fast}", "--turns=-30,-5,0,5,30",
                 "--out", str(tmp_path / "ok")]) == 0
    import json

    assert json.loads((tmp_path / "ok" / "results.json").read_text())["turn_deg"] == [-30, -5, 0, 5, 30]
    assert main([*base, "--agents", "nominal", "--turns=1,2,3", "--out", str(tmp_path / "bad3")]) == 2
    # the workers' own entry point (tools/select_policy.py, benchmarks/eval_cost.py use it) refuses too
    from agent_client.cli.eval import run_chunk

    job = {"index": 0, "agent": f"d2mav-a:{fast}", "days": [0], "task": "T1", "energy": None, "seed": 0,
           "scenario": "nyc", "window_h": 0.05}
    with pytest.raises(ValueError, match="trained with turns -30,-5,0,5,30"):
        run_chunk(job, progress=lambda _x: None)
    flown = run_chunk({**job, "turn_deg": (-30, -5, 0, 5, 30)}, progress=lambda _x: None)
    assert flown["agent"] == job["agent"] and len(flown["terminal"]) == len(flown["day"])
    assert "turn_deg must be 5 finite heading changes" in capsys.readouterr().err


def test_set_overrides_the_config_of_every_task_and_is_recorded(tmp_path, capsys) -> None:
    out = tmp_path / "set"
    assert main(["train", "--algo", "d2mav-a", "--tasks", "T1", "--iterations", "1", "--eval-every", "1",
                 "--train-days", "2", "--set", "reward.vertiport_alternate=1.0", "--set", "reward.use_step=false",
                 "--out", str(out), *QUICK, *HP]) == 0
    ta = load_checkpoint_file(out / "T1" / "best.pt")["train_args"]
    assert ta["overrides"] == {"reward.vertiport_alternate": 1.0, "reward.use_step": False}
    from agent_client.drl.train import TrainArgs

    targs = TrainArgs(**{k: v for k, v in ta.items() if k in TrainArgs.__dataclass_fields__})
    cfg = targs.training_config("T1")
    assert cfg.reward.vertiport_alternate == 1.0 and cfg.reward.use_step is False
    capsys.readouterr()
    for bad, says in (("reward.nope=1", "--set expects SECTION.NAME=VALUE"), ("reward=1", "--set expects SECTION.NAME"),
                      ("turn_deg=1", "--set expects SECTION.NAME"),
                      ("reward.vertiport_alternate=high", "is not a float")):
        assert main(["train", "--algo", "d2mav-a", "--tasks", "T1", "--set", bad, "--out", str(tmp_path / "b"),
                     *QUICK]) == 2
        err = capsys.readouterr().err
        assert says in err and len(err.strip().splitlines()) == 1
