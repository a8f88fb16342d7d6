"""Bad actions and bad calls raise EnvError (a ValueError) with a message that says what is wrong."""

from __future__ import annotations

import numpy as np
import pytest

from agent_client.envs import CMEnv, CMVectorEnv, EnvError, parallel_env
from sim_server.core.errors import ConfigError
from tests.envs.envkit import SMALL


@pytest.fixture(scope="module")
def par():
    env = parallel_env("T3", overrides=SMALL)
    env.reset(seed=3)
    return env


def test_env_error_is_a_value_error() -> None:
    assert issubclass(EnvError, ValueError)


@pytest.mark.parametrize(("value", "match"), [
    (7, r"in \[0, 6\].*got 7"),
    (-1, r"in \[0, 6\].*got -1"),
    (1.5, "must be an integer.*float"),
    (np.float32(2.0), "must be an integer.*float32"),
    (np.array([1]), "single integer.*shape \\(1,\\)"),
    (np.array([[1, 2]]), "single integer.*shape \\(1, 2\\)"),
    ("3", "must be an integer.*str"),
    (None, "must be an integer.*NoneType"),
    (True, "bool"),
])
def test_parallel_bad_action_values(par, value, match) -> None:
    a = par.agents[0]
    with pytest.raises(EnvError, match=match):
        par.step({a: value})
    with pytest.raises(EnvError, match=match):  # also inside a full dict (the vectorised path)
        par.step({x: (value if x == a else 5) for x in par.agents})


def test_parallel_unknown_and_departed_agents() -> None:
    env = parallel_env("T3", overrides=SMALL)
    env.reset(seed=0)
    with pytest.raises(EnvError, match="does not exist"):
        env.step({"XX000.0": 5})
    later = next(a for a in env.possible_agents if a not in env.agents)
    with pytest.raises(EnvError, match="has not departed yet"):
        env.step({later: 5})
    left = None
    while left is None:
        _, _, term, trunc, _ = env.step({})
        left = next((a for a in term if term[a] or trunc[a]), None)
    assert left not in env.agents
    with pytest.raises(EnvError, match="has left the episode"):
        env.step({left: 5})
    with pytest.raises(EnvError, match="must be a dict"):
        env.step([5] * len(env.agents))


def test_parallel_step_before_reset_and_after_end() -> None:
    env = parallel_env("T1", overrides={**SMALL, "traffic.window_h": 0.05})
    with pytest.raises(EnvError, match="reset"):
        env.step({})
    env.reset(seed=0)
    while env.agents:
        env.step({})
    with pytest.raises(EnvError, match="episode is over"):
        env.step({})


def test_single_bad_actions_and_calls() -> None:
    env = CMEnv("T3", overrides=SMALL)
    with pytest.raises(EnvError, match="call reset"):
        env.step(5)
    env.reset(seed=0)
    for value, match in [(7, "got 7"), (-1, "got -1"), (0.0, "float"), (np.array([1, 2]), "shape \\(2,\\)")]:
        with pytest.raises(EnvError, match=match):
            env.step(value)
    env.step(np.int64(5))
    env.step(np.array(6))  # a 0-d integer array is one action
    done = False
    while not done:
        _, _, term, trunc, _ = env.step(5)
        done = term or trunc
    with pytest.raises(EnvError, match="flight is over"):
        env.step(5)


def test_vector_bad_actions() -> None:
    env = CMVectorEnv("T3", num_episodes=2, overrides=SMALL)
    r = env.reset(seed=0)
    n = len(r.ids)
    for actions, match in [(np.full(n + 1, 5), "shape"), (np.full(n, 5.0), "integers"),
                           (np.full(n, 7), "got 7 at row 0"), (np.full((n, 1), 5), "shape")]:
        with pytest.raises(EnvError, match=match):
            env.step(actions)
    with pytest.raises(EnvError, match="num_episodes"):
        CMVectorEnv("T3", num_episodes=0)


def test_bad_arguments() -> None:
    with pytest.raises(ConfigError, match="unknown agent kind"):
        CMEnv("T3", background="no-such-agent", overrides=SMALL)
    with pytest.raises(ConfigError, match="unknown task"):
        parallel_env("T9")
    with pytest.raises(EnvError, match="unknown backend"):
        parallel_env("T3", backend="carrier-pigeon")
    with pytest.raises(EnvError, match="day"):
        parallel_env("T3", overrides=SMALL).reset(options={"day": -1})
    with pytest.raises(EnvError, match="days"):
        CMEnv("T3", days=0)
    with pytest.raises(EnvError, match="render_mode"):
        CMEnv("T3", render_mode="ascii")
