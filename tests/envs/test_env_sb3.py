"""Stable-Baselines3 trains on the single-aircraft env (a smoke test of the whole loop, not of learning)."""

from __future__ import annotations

import numpy as np
import pytest

from agent_client.envs import CMEnv
from tests.envs.envkit import SMALL

sb3 = pytest.importorskip("stable_baselines3", reason="install the test extra: pip install -e .[test]")


@pytest.fixture(autouse=True)
def _sb3_logs_in_tmp(tmp_path, monkeypatch) -> None:
    """SB3 makes an (empty) log folder per model, in the system temp folder unless SB3_LOGDIR says where."""
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path / "sb3"))


def test_ppo_learns_and_predicts() -> None:
    import torch
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    torch.set_num_threads(1)
    env = CMEnv("T3", overrides={**SMALL, "traffic.fleet_size": 20})
    sb3_check_env(env, warn=True)
    model = sb3.PPO("MlpPolicy", env, n_steps=512, batch_size=128, n_epochs=2, seed=0, device="cpu", verbose=0)
    model.learn(total_timesteps=2048)
    assert model.num_timesteps >= 2048
    assert len(model.ep_info_buffer) > 0  # whole ownship flights were flown (Monitor saw episodes end)
    obs, _ = env.reset(seed=1)
    done, steps = False, 0
    while not done:
        action, _ = model.predict(obs, deterministic=True)
        assert env.action_space.contains(action)
        obs, reward, terminated, truncated, info = env.step(action)
        assert np.isfinite(reward)
        done, steps = terminated or truncated, steps + 1
    assert info["terminal"] is not None and steps > 0


def test_dqn_learns_and_predicts() -> None:
    env = CMEnv("T1", overrides=SMALL)
    model = sb3.DQN("MlpPolicy", env, learning_starts=200, buffer_size=5_000, train_freq=4, seed=0, device="cpu")
    model.learn(total_timesteps=1000)
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert 0 <= int(action) < 7
