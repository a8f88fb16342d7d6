"""Every agent kind, the envs and the observation on a scenario with other than 29 vertiports: the 3-vertiport
example of docs/scenario.md (41 + 3·3 = 50 features)."""

from __future__ import annotations

from pathlib import Path

import pytest

from agent_client.agents import AgentContext, make_agent
from agent_client.local import observation_batch, run_local
from sim_server.core.scenario import load_scenario
from sim_server.core.simulation import EpisodeSpec, Simulation
from sim_server.core.tasks import task_config
from sim_server.core.terminal import TERMINAL_STATES
from tests.scenario_example import write_example

SHORT = {"traffic.fleet_size": 6, "traffic.window_h": 0.25, "traffic.first_departure_spread_s": 0.0,
         "record_tracks": False}


@pytest.fixture(scope="module")
def example(tmp_path_factory):
    return load_scenario(write_example(tmp_path_factory.mktemp("scen") / "my_city"))


def _checkpoint(algo: str, folder: Path) -> str:
    """A tiny untrained policy saved as a real training checkpoint (the learner's own writer)."""
    pytest.importorskip("torch")
    from agent_client.drl.ppo import PPO
    from agent_client.drl.sacd import SACD
    from agent_client.drl.train import TrainArgs, algo_module, best_checkpoint, make_algo_args, save_checkpoint
    from tests.drl.drlkit import TINY_PPO, TINY_SACD

    cls, hp = (SACD, {**TINY_SACD, "buffer_size": 1000}) if algo == "sacd-a" else (PPO, TINY_PPO)
    args = make_algo_args(algo, hp)
    path = folder / f"{algo}.pt"
    save_checkpoint(best_checkpoint(cls(args, seed=0), TrainArgs(algo=algo), args, algo_module(algo), "T3", 0, 0.0),
                    path)
    return f"{algo}:{path}"


KINDS = ["nominal", "heuristic", "heuristic-plus", "heuristic-risk", "scripted", "sacd-a", "d2mav-a"]


@pytest.mark.parametrize("kind", KINDS)
def test_every_agent_flies_the_three_vertiport_example(kind: str, example, tmp_path) -> None:
    task = "T5" if kind == "heuristic-risk" else "T3"
    spec = _checkpoint(kind, tmp_path) if kind in ("sacd-a", "d2mav-a") else kind
    cfg = task_config(task, **SHORT)
    sim = Simulation(cfg, example, [EpisodeSpec(0, 0), EpisodeSpec(0, 1)])
    torch = None if spec == kind else pytest.importorskip("torch")
    threads = torch.get_num_threads() if torch else 0
    if torch:
        torch.set_num_threads(1)  # tiny batches: thread hand-offs cost more than they bring
    agent = make_agent(spec, AgentContext(example, task))
    batch = observation_batch(sim, sim.active_slots)
    assert batch.obs.shape == (len(sim.active_slots), 50)
    out = agent.act(batch)
    assert out.actions.shape == (len(batch.ids),)
    for r in out.reroutes.values():
        assert 0 <= r.vertiport < 3
    try:
        run_local(sim, agent)
    finally:
        if torch:
            torch.set_num_threads(threads)
    cols = sim.log.columns()
    assert len(cols["slot"]) >= 12  # every aircraft of both episodes ended at least one flight
    assert set(cols["terminal"].astype(int).tolist()) <= set(range(len(TERMINAL_STATES)))


def test_envs_take_their_spaces_from_the_scenario(example) -> None:
    pytest.importorskip("gymnasium")
    from agent_client.envs.parallel import CMParallelEnv
    from agent_client.envs.single import CMEnv

    env = CMEnv("T3", scenario=example, overrides=SHORT, background="heuristic")
    try:
        assert env.observation_space.shape == (50,)
        obs, _ = env.reset(seed=0)
        assert obs.shape == (50,) and env.observation_space.contains(obs)
        obs, *_ = env.step(5)
        assert obs.shape == (50,)
    finally:
        env.close()
    penv = CMParallelEnv("T3", scenario=example, overrides=SHORT)
    try:
        obs, _ = penv.reset(seed=0)
        assert obs and all(o.shape == (50,) for o in obs.values())
        assert all(penv.observation_space(a).shape == (50,) for a in obs)
    finally:
        penv.close()
