"""Registry of agent kinds: name -> factory, so hosts, evaluation and CLI create agents by name.

Built-ins register here; third-party agents register under the ``aamcm.agents`` entry-point group.
A kind may carry a checkpoint: ``"sacd-a:/path/to/ckpt.pt"``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from importlib.metadata import entry_points

from sim_server.core.errors import ConfigError

from .base import Agent, AgentContext, AgentOutput, NominalAgent, ObservationBatch

# kind -> "module:Class", imported lazily so that the simulator and heuristic paths never import torch
BUILTIN: dict[str, str] = {
    "nominal": "agent_client.agents.base:NominalAgent",
    "heuristic": "agent_client.agents.heuristic:HeuristicAgent",  # the paper's Algorithm 1 as written
    "heuristic-plus": "agent_client.agents.heuristic:HeuristicPlusAgent",  # our improved Algorithm 1
    "heuristic-risk": "agent_client.agents.heuristic:HeuristicRiskAgent",  # heuristic-plus + ground risk
    "sacd-a": "agent_client.drl.agents:SACDAgent",
    "d2mav-a": "agent_client.drl.agents:D2MAVAgent",
    "scripted": "agent_client.agents.scripted:ScriptedAgent",  # deterministic test schedule
}
ENTRY_POINT_GROUP = "aamcm.agents"


def register(kind: str, target: str) -> None:
    """Register agent ``kind`` as ``"module:Class"``."""
    BUILTIN[kind] = target


def available() -> dict[str, str]:
    kinds = dict(BUILTIN)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        kinds.setdefault(ep.name, ep.value)
    return kinds


def parse_kind(spec: str) -> tuple[str, str | None]:
    """``"kind[:checkpoint]"`` -> (kind, checkpoint or None)."""
    kind, _, ckpt = spec.partition(":")
    kind = kind.strip().lower()
    if not kind:
        raise ConfigError("agent kind is empty")
    return kind, (ckpt or None)


def agent_factory(spec: str) -> Callable[[AgentContext], Agent]:
    kind, ckpt = parse_kind(spec)
    kinds = available()
    if kind not in kinds:
        raise ConfigError(f"unknown agent kind {kind!r}; available: {', '.join(sorted(kinds))}")
    module, _, cls = kinds[kind].partition(":")
    klass = getattr(importlib.import_module(module), cls)
    return lambda ctx: klass(ctx, checkpoint=ckpt)


def make_agent(spec: str, context: AgentContext) -> Agent:
    """Create an agent from ``"kind[:checkpoint]"``."""
    return agent_factory(spec)(context)


__all__ = ["Agent", "AgentContext", "AgentOutput", "NominalAgent", "ObservationBatch", "make_agent", "register",
           "available", "parse_kind"]
