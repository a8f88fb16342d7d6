"""The remote backend against a real ``aamcm sim`` process (lockstep, zenoh on a free loopback port): the same
seed and actions give the same trajectories as the in-process backend, and every failure is a clear EnvError
that names what it waited for.

Equality is **bitwise** (``assert_same``: ``np.testing.assert_array_equal`` on observations, ``==`` on rewards,
flags and infos), not within a tolerance: in lockstep the server is the same core fed the same config, seed
and actions, observations travel as the core's float32 bytes and rewards as float64, so nothing is rounded
on the way.
"""

from __future__ import annotations

import contextlib
import re
import signal
import subprocess
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from agent_client.envs import CMEnv, CMVectorEnv, EnvError, parallel_env
from tests.envs.envkit import assert_same, scripted_action

pytest.importorskip("zenoh")
launch = pytest.importorskip("sim_server.launch")

from protocol import Event, decode, keys  # noqa: E402
from protocol.zenoh_config import make_config  # noqa: E402
from sim_server.control import open_session  # noqa: E402

SIM = "gym-remote"
# what the sim below runs; the server places hazards where the traffic is busiest by default
OV = {"traffic.window_h": 0.25, "traffic.fleet_size": 10, "hazards.placement": "busiest"}
SIM_ARGS = ("--mode", "lockstep", "--task", "T5", "--window-h", "0.25", "--fleet", "10", "--wait-hosts", "1",
            "--lockstep-timeout", "30")
DOC = Path(__file__).resolve().parents[2] / "docs" / "gym.md"


def _start_sim(sim_id: str, log: Path, *args: str) -> tuple[subprocess.Popen, int]:
    port = launch.free_port()
    proc = launch.start_sim(sim_id, port, *args, stdout=log.open("w"), stderr=subprocess.STDOUT)
    return proc, port


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    """One ``aamcm sim`` for the module (T5, 10 aircraft, 180 steps); every test's env resets it."""
    log = tmp_path_factory.mktemp("remote") / "sim.log"
    proc, port = _start_sim(SIM, log, *SIM_ARGS)
    try:
        yield launch.endpoint(port), proc, log
    finally:
        launch.stop(proc)


def remote_env(sim, task: str = "T5", **kw):
    endpoint, proc, log = sim
    assert proc.poll() is None, log.read_text()[-2000:]
    kw.setdefault("overrides", OV)
    return parallel_env(task, backend="remote", connect=endpoint, sim_id=SIM,
                        backend_options={"timeout": 30.0, "step_timeout": 30.0}, **kw)


def trajectory(env, seed: int) -> list:
    """reset(seed), then scripted actions (a function of the flight and the decision step) until the end."""
    obs, infos = env.reset(seed=seed)
    out = [("reset", obs, infos, list(env.agents))]
    while env.agents:
        k = env.decision_step
        out.append(env.step({a: scripted_action(a, k) for a in env.agents}))
    return out


def test_remote_trajectories_equal_local(sim):
    env = remote_env(sim)
    try:
        env.reset(seed=3)  # an episode left half-way: the next reset starts clean
        for _ in range(20):
            env.step({a: scripted_action(a, env.decision_step) for a in env.agents})
        remote = trajectory(env, 11)
        possible = list(env.possible_agents)
        config = env.backend.config
        again = trajectory(env, 11)
    finally:
        env.close()
    local_env = parallel_env("T5", overrides=OV)
    assert local_env.backend.config == config  # the remote backend runs the sim's config: the same one
    local = trajectory(local_env, 11)
    assert len(remote) > 100
    assert_same(remote, local)
    assert_same(again, local)
    assert possible == local_env.possible_agents
    ends = [i for step in remote[1:] for a, i in step[4].items() if i and i["terminal"]]
    assert {"window_end"} < {i["terminal"] for i in ends}  # flights ended in several ways, some truncated


def test_remote_single_env_equals_local(sim):
    endpoint = sim[0]

    def run(env) -> list:
        out = [env.reset(seed=5)]
        rng = np.random.default_rng(0)
        done = False
        while not done:
            step = env.step(int(rng.integers(7)))
            out.append(step)
            done = step[2] or step[3]
        return out

    env = CMEnv("T5", backend="remote", connect=endpoint, sim_id=SIM, overrides=OV,
                backend_options={"timeout": 30.0})
    try:
        remote = run(env)
    finally:
        env.close()
    assert len(remote) > 50
    assert_same(remote, run(CMEnv("T5", overrides=OV)))


def test_task_or_fleet_mismatch_is_refused(sim):
    with pytest.raises(EnvError, match=r"task: sim 'T5', env 'T3'"):
        remote_env(sim, "T3")
    with pytest.raises(EnvError, match=r"traffic\.fleet_size: sim 10, env 20.*aamcm sim --task T5 --fleet 20"):
        remote_env(sim, overrides={**OV, "traffic.fleet_size": 20})
    with pytest.raises(EnvError, match="num_episodes=1"):
        CMVectorEnv("T5", num_episodes=2, backend="remote", connect=sim[0], sim_id=SIM, overrides=OV)
    with pytest.raises(EnvError, match="connect="):
        parallel_env("T5", backend="remote", sim_id=SIM)


def test_unreachable_sim_is_a_clear_error_after_its_timeout(sim):
    """Both errors name the endpoint and the timeout they waited (the ``timeout`` option, not a default)."""
    dead = launch.endpoint(launch.free_port())  # nothing listens there
    with pytest.raises(EnvError, match=re.escape(f"cannot reach an aamcm sim at {dead} within 2 s")):
        parallel_env("T5", backend="remote", connect=dead, sim_id=SIM, backend_options={"timeout": 2.0})
    # a live endpoint, but no sim of that id
    with pytest.raises(EnvError, match=r"no aamcm sim 'no-such-sim' answered at tcp/127\.0\.0\.1:\d+ within 2 s"):
        parallel_env("T5", backend="remote", connect=sim[0], sim_id="no-such-sim", backend_options={"timeout": 2.0})


@contextlib.contextmanager
def fallback_events(port: int, sim_id: str, host: str) -> Iterator[threading.Event]:
    """An Event set when the sim publishes a ``fallback`` event (reason ``timeout``) for ``host``'s aircraft,
    from a client session of its own that subscribes to the sim's events key for the duration of the block."""
    seen = threading.Event()

    def on_event(sample) -> None:
        try:
            e = decode(sample.payload.to_bytes(), Event, sim=sim_id)
        except Exception:  # never raise into zenoh
            return
        if e.kind == "fallback" and e.data.get("host") == host and e.data.get("reason") == "timeout":
            seen.set()

    session = open_session(lambda: make_config(mode="client", connect=[launch.endpoint(port)]), 20.0)
    try:
        sub = session.declare_subscriber(keys.Keys(sim_id).events(), on_event)
        try:
            yield seen
        finally:
            sub.undeclare()
    finally:
        session.close()


def test_late_answer_and_lost_connection_are_clear_errors(tmp_path):
    args = [*SIM_ARGS[:-1], "2"]  # --lockstep-timeout 2
    proc, port = _start_sim("gym-lost", tmp_path / "sim.log", *args)
    try:
        env = parallel_env("T5", backend="remote", connect=launch.endpoint(port), sim_id="gym-lost", overrides=OV,
                           backend_options={"timeout": 30.0, "step_timeout": 20.0})
        try:
            with fallback_events(port, "gym-lost", env.backend.host) as fell_back:
                env.reset(seed=1)
                assert env.agents
                # no answer: once the sim's lockstep timeout passes it flies its fallback for this step
                assert fell_back.wait(30), "the sim never flew its fallback for the unanswered step"
            with pytest.raises(EnvError, match=r"did not arrive within its lockstep timeout \(2 s\)"):
                env.step({})
            env.reset(seed=1)  # a reset starts a clean episode again
            for _ in range(5):
                env.step({})
            proc.send_signal(signal.SIGKILL)
            proc.wait(10)
            # the first step after the kill reports it (a dead sim answers nothing; its token went away)
            with pytest.raises(EnvError, match="lost the connection to sim 'gym-lost'"):
                env.step({})
        finally:
            env.close()
    finally:
        launch.stop(proc)


def test_gym_doc_remote_example_runs(sim, capsys):
    """docs/gym.md's remote example (not run by the doc test: it needs this server) runs as written."""
    text = DOC.read_text()
    block = re.search(r"<!-- remote-example -->\n```py\n(.*?)```", text, flags=re.S)
    assert block, "docs/gym.md lost its remote example"
    code = block.group(1)
    assert 'connect="tcp/127.0.0.1:7447", sim_id="s1"' in code
    code = code.replace('connect="tcp/127.0.0.1:7447", sim_id="s1"', f'connect="{sim[0]}", sim_id="{SIM}"')
    exec(compile(code, "docs/gym.md[remote example]", "exec"), {"__name__": "__doc_example__"})
    assert "flights" in capsys.readouterr().out
