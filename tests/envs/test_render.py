"""``render_mode`` of the envs: Gymnasium's checker with rgb_array, pictures that follow the traffic, refusals."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from agent_client.envs import CMEnv, CMVectorEnv, EnvError, parallel_env
from agent_client.envs import render as R
from sim_server.view.scene import HOST_COLOURS
from tests.envs.envkit import SMALL


def _pixels_of(img: np.ndarray, hex_colour: str, tol: int = 12) -> np.ndarray:
    """(row, col) of the pixels within ``tol`` of a colour."""
    h = hex_colour.lstrip("#")
    rgb = np.array([int(h[i:i + 2], 16) for i in (0, 2, 4)])
    return np.argwhere(np.abs(img.astype(int) - rgb).max(axis=2) <= tol)


def test_check_env_rgb_array() -> None:
    env = CMEnv("T5", overrides=SMALL, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*not having a spec.*")
        check_env(env)
    env.close()


def test_check_env_through_make_rgb_array() -> None:
    env = gym.make("aamcm/CM-T3-v0", overrides=SMALL, render_mode="rgb_array")
    check_env(env.unwrapped)  # with a spec: the checker also makes the env in every declared render mode
    assert env.unwrapped.metadata["render_fps"] == R.RENDER_FPS
    env.close()


def test_picture_follows_the_ownship() -> None:
    env = CMEnv("T3", overrides=SMALL, render_mode="rgb_array")
    env.reset(seed=3)
    a0 = env.render()
    assert a0.shape == (640, 640, 3) and a0.dtype == np.uint8
    np.testing.assert_array_equal(a0, env.render())  # the same state draws the same picture
    own0 = _pixels_of(a0, HOST_COLOURS[0])  # the ownship: first host colour
    assert len(own0) > 0, "the ownship is not drawn"
    for _ in range(12):  # one minute of flight
        _, _, term, trunc, _ = env.step(5)
        assert not (term or trunc)
    a1 = env.render()
    own1 = _pixels_of(a1, HOST_COLOURS[0])
    assert len(own1) > 0
    assert (a0 != a1).any(axis=2).sum() > 50
    moved = np.hypot(*(own1.mean(axis=0) - own0.mean(axis=0)))
    assert moved > 2.0, f"the ownship's pixels moved {moved:.1f} px in a minute"
    # another env in the same state draws the same picture: the picture is a function of the state
    twin = CMEnv("T3", overrides=SMALL, render_mode="rgb_array")
    twin.reset(seed=3)
    for _ in range(12):
        twin.step(5)
    np.testing.assert_array_equal(a1, twin.render())
    env.close()
    twin.close()


def test_parallel_and_vector_render() -> None:
    env = parallel_env("T5", overrides=SMALL, render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(30):
        env.step({a: 5 for a in env.agents})
    by_host = env.render()
    env.view.color_by = "energy"
    by_energy = env.render()
    assert by_host.shape == by_energy.shape == (640, 640, 3)
    assert (by_host != by_energy).any()  # the aircraft change colour, the map does not
    assert env.metadata["render_fps"] > 0 and "rgb_array" in env.metadata["render_modes"]
    env.close()
    vec = CMVectorEnv("T3", num_episodes=2, overrides=SMALL, render_mode="rgb_array")
    r = vec.reset(seed=0)
    first = vec.render()
    for _ in range(10):
        r = vec.step(np.full(len(r.ids), 5))
    assert (vec.render() != first).any()
    vec.view.episode = 1  # another day: other hazards and traffic
    vec.view.reset(vec.sim_seed, vec.episode_days)
    assert vec.render().shape == first.shape
    assert vec.render.__doc__ and CMVectorEnv(num_episodes=1, overrides=SMALL).render() is None
    vec.close()


def test_no_render_mode_renders_nothing() -> None:
    env = CMEnv("T3", overrides=SMALL)
    env.reset(seed=0)
    assert env.render() is None and env.view is None


def test_refusals(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(EnvError, match="render_mode 'ascii' is not supported"):
        CMEnv("T3", overrides=SMALL, render_mode="ascii")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(R.sys, "platform", "linux")
    for make in (lambda: CMEnv("T3", overrides=SMALL, render_mode="human"),
                 lambda: parallel_env("T3", overrides=SMALL, render_mode="human"),
                 lambda: CMVectorEnv("T3", num_episodes=1, overrides=SMALL, render_mode="human")):
        with pytest.raises(EnvError, match="needs a display"):
            make()
    with pytest.raises(EnvError, match="color_by"):
        R.TrafficView(None, "rgb_array", color_by="altitude")
