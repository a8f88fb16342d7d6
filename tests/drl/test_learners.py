"""SACD-A and D2MAV-A: a few real training iterations on a tiny config, checkpoints, the loaded agents."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from agent_client.agents import AgentContext, make_agent
from agent_client.drl.agents import greedy_actions
from agent_client.drl.ppo import PPO, flight_gae
from agent_client.drl.sacd import SACD
from agent_client.drl.train import TrainArgs, algo_module, best_checkpoint, make_algo_args, save_checkpoint
from agent_client.local import observation_batch
from sim_server.core.actions import N_ACTIONS
from sim_server.core.errors import ConfigError
from sim_server.core.features import normalise
from tests.drl.drlkit import TINY_PPO, TINY_SACD, stepper

CASES = [("sacd-a", SACD, TINY_SACD), ("d2mav-a", PPO, TINY_PPO)]


def _params(net: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in net.parameters()]


@pytest.mark.parametrize(("algo", "cls", "hp"), CASES, ids=[c[0] for c in CASES])
def test_iterations_learn_checkpoint_and_agent_agree(algo, cls, hp, tmp_path) -> None:
    args = make_algo_args(algo, hp)
    learner = cls(args, seed=0)
    before = _params(learner.policy)
    st = stepper()
    losses: dict[str, float] = {}
    for _ in range(3):
        losses.update({k: v for k, v in learner.iterate(st).items() if k.startswith("losses/")})
    assert losses and all(math.isfinite(v) for v in losses.values()), losses
    assert learner.updates > 0 and learner.env_steps > 0
    changed = [not torch.equal(a, b) for a, b in zip(before, learner.policy.parameters(), strict=True)]
    assert sum(changed) > len(changed) // 2

    path = tmp_path / "best.pt"
    save_checkpoint(best_checkpoint(learner, TrainArgs(algo=algo), args, algo_module(algo), "T1", 3, 0.5), path)
    torch.set_num_threads(2)  # torch's default on this machine; a loaded agent runs its small batches on one
    agent = make_agent(f"{algo}:{path}", AgentContext(scenario=st.sim.scenario, task="T1"))
    assert torch.get_num_threads() == 1
    assert agent.kind == algo and agent.info["eval_score"] == 0.5
    for _ in range(3):  # the same actions as the trained policy, on a few decision steps
        batch = observation_batch(st.sim, st.sim.active_slots)
        want = greedy_actions(learner.policy, normalise(batch.obs))
        np.testing.assert_array_equal(agent.act(batch).actions, want)
        st.step(want)
    other = "d2mav-a" if algo == "sacd-a" else "sacd-a"
    with pytest.raises(ConfigError, match="policy"):
        make_agent(f"{other}:{path}", AgentContext(scenario=st.sim.scenario))


def test_sacd_targets_and_temperature() -> None:
    learner = SACD(make_algo_args("sacd-a", TINY_SACD), seed=1)
    assert learner.target_entropy == pytest.approx(0.98 * math.log(N_ACTIONS))
    alpha0 = learner.alpha
    st = stepper()
    for _ in range(3):
        learner.iterate(st)
    assert learner.alpha != alpha0  # auto-tuned
    for net, tgt in zip(learner.qf.state_dicts(), learner.qf_target.state_dicts(), strict=True):  # Q1, Q2
        p = torch.cat([x.flatten() for x in net.values()])
        q = torch.cat([x.flatten() for x in tgt.values()])
        assert not torch.equal(p, q) and (p - q).abs().max() < 0.1  # Polyak: behind, but close
    assert learner.buffer.size == learner.env_steps  # every aircraft's transition, one shared buffer


def test_gae_is_cut_at_flight_boundaries() -> None:
    # one slot: flight A flies steps 0-1 and ends in a terminal state; flight B flies 3-4, still airborne
    T, g, lam = 5, 0.9, 0.5
    r = np.array([[1.0], [2.0], [0.0], [3.0], [4.0]], dtype=np.float32)
    v = np.array([[0.5], [0.6], [0.0], [0.7], [0.8]], dtype=np.float32)
    valid = np.array([[1], [1], [0], [1], [1]], dtype=bool)
    cont = np.array([[1], [0], [0], [1], [1]], dtype=bool)
    boot = np.zeros((T, 1), dtype=np.float32)
    boot[4] = 10.0  # V(s_T) of flight B
    adv = flight_gae(r, v, valid, cont, boot, g, lam)[:, 0]
    d1 = 2.0 - 0.6  # terminal: no bootstrap
    d0 = 1.0 + g * 0.6 - 0.5
    d4 = 4.0 + g * 10.0 - 0.8
    d3 = 3.0 + g * 0.8 - 0.7
    np.testing.assert_allclose(adv, [d0 + g * lam * d1, d1, 0.0, d3 + g * lam * d4, d4], rtol=1e-6)


def _tiny_checkpoint(algo: str, path, task: str = "T1") -> None:
    """An untrained policy written as ``aamcm train`` writes best.pt (what a shipped policy is)."""
    args = make_algo_args(algo, TINY_SACD if algo == "sacd-a" else TINY_PPO)
    learner = (SACD if algo == "sacd-a" else PPO)(args, seed=0)
    path.parent.mkdir(parents=True, exist_ok=True)
    save_checkpoint(best_checkpoint(learner, TrainArgs(algo=algo), args, algo_module(algo), task, 1, 0.25), path)


@pytest.mark.parametrize("algo", ["sacd-a", "d2mav-a"])
def test_no_path_loads_the_shipped_policy(algo, tmp_path, monkeypatch) -> None:
    import agent_client.drl.agents as drl_agents

    monkeypatch.setattr(drl_agents, "SHIPPED_DIR", tmp_path)
    _tiny_checkpoint(algo, tmp_path / f"{algo}.pt")
    agent = make_agent(algo, AgentContext(scenario=stepper().sim.scenario, task="T1"))
    assert agent.kind == algo and agent.info["eval_score"] == 0.25
    assert agent.checkpoint == str(tmp_path / f"{algo}.pt")


def test_a_missing_shipped_policy_is_one_clear_line(tmp_path, monkeypatch, capsys) -> None:
    import agent_client.drl.agents as drl_agents
    from sim_server.cli import main

    monkeypatch.setattr(drl_agents, "SHIPPED_DIR", tmp_path)
    ctx = AgentContext(scenario=stepper().sim.scenario)
    for algo in ("sacd-a", "d2mav-a"):
        want = rf"{algo}: no shipped policy \({tmp_path / algo}.pt is missing\); train one with `aamcm train"
        with pytest.raises(ConfigError, match=want):
            make_agent(algo, ctx)
    rc = main(["eval", "--agents", "heuristic,d2mav-a", "--task", "T3", "--days", "1", "--out", str(tmp_path / "e")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1 and f"{tmp_path / 'd2mav-a'}.pt is missing" in err, err
    with pytest.raises(ConfigError, match="not found"):
        make_agent("sacd-a:/nonexistent/best.pt", ctx)


def test_a_run_folder_loads_its_last_task(tmp_path) -> None:
    run = tmp_path / "run"
    for task in ("T1", "T2", "T3"):
        _tiny_checkpoint("sacd-a", run / task / "best.pt", task)
    ctx = AgentContext(scenario=stepper().sim.scenario, task="T3")
    assert make_agent(f"sacd-a:{run}", ctx).info["task"] == "T3"  # no train.json: the last by name
    (run / "train.json").write_text('{"train_args": {"tasks": ["T3", "T2", "T1"]}}')
    assert make_agent(f"sacd-a:{run}", ctx).info["task"] == "T1"  # the curriculum's order
    assert make_agent(f"sacd-a:{run / 'T2'}", ctx).info["task"] == "T2"  # a task folder
    with pytest.raises(ConfigError, match="not found"):
        make_agent(f"sacd-a:{tmp_path}", ctx)
