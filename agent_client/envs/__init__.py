"""Gym adapters: the single-aircraft Gymnasium env, the multi-aircraft PettingZoo env and the batched env.

Importing this package (``agent_client`` does) registers the Gymnasium ids ``aamcm/CM-T1-v0`` ..
``aamcm/CM-T5-v0`` with string entry points, so nothing heavy is imported until an env is made; the
classes themselves load on first use::

    import gymnasium as gym
    import agent_client  # noqa: F401  (registers the ids)

    env = gym.make("aamcm/CM-T3-v0")                    # one ownship, nominal background traffic
    par = agent_client.envs.parallel_env(task="T3")     # every flight an agent (PettingZoo)
    rem = agent_client.envs.parallel_env(task="T3", backend="remote", connect="tcp/127.0.0.1:7447", sim_id="s1")
    vec = agent_client.envs.CMVectorEnv("T3", num_episodes=16)

See ``docs/gym.md``.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from sim_server.core.tasks import TASKS

if TYPE_CHECKING:
    from .backend import Backend, Frame, LocalBackend, Outcome
    from .errors import EnvError
    from .parallel import CMParallelEnv
    from .remote import RemoteBackend
    from .single import CMEnv
    from .vector import CMVectorEnv, VectorStep

ENV_IDS: tuple[str, ...] = tuple(f"aamcm/CM-{t}-v0" for t in TASKS)
ENTRY_POINT = "agent_client.envs.single:CMEnv"

_LAZY = {
    "CMEnv": ".single",
    "CMParallelEnv": ".parallel",
    "CMVectorEnv": ".vector",
    "VectorStep": ".vector",
    "Backend": ".backend",
    "Frame": ".backend",
    "Outcome": ".backend",
    "LocalBackend": ".backend",
    "RemoteBackend": ".remote",
    "EnvError": ".errors",
}


def register_envs() -> None:
    """Register ``aamcm/CM-T1-v0`` .. ``aamcm/CM-T5-v0`` with Gymnasium (idempotent). Also the target of
    the ``gymnasium.envs`` entry point in ``pyproject.toml``, for Gymnasium versions that load plugins."""
    from gymnasium.envs.registration import register, registry

    for task, env_id in zip(TASKS, ENV_IDS, strict=True):
        if env_id not in registry:
            register(id=env_id, entry_point=ENTRY_POINT, kwargs={"task": task})


def parallel_env(task: str = "T3", backend: str | Backend = "local", **options: Any) -> CMParallelEnv:
    """The multi-aircraft PettingZoo env (every flight an agent); ``options`` go to :class:`CMParallelEnv`
    (with ``backend="remote"``: ``connect="tcp/HOST:PORT"`` and ``sim_id`` of a running ``aamcm sim``)."""
    from .parallel import CMParallelEnv

    return CMParallelEnv(task, backend=backend, **options)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


register_envs()

__all__ = ["ENV_IDS", "register_envs", "parallel_env", "CMEnv", "CMParallelEnv", "CMVectorEnv", "VectorStep", "Backend",
           "Frame", "Outcome", "LocalBackend", "RemoteBackend", "EnvError"]
if set(__all__) != {"ENV_IDS", "register_envs", "parallel_env", *_LAZY}:  # checked in -O runs too
    raise ImportError(f"agent_client.envs: __all__ and the lazy names differ: "
                      f"{sorted(set(__all__) ^ {'ENV_IDS', 'register_envs', 'parallel_env', *_LAZY})}")
