"""Curriculum tasks T1–T5 as named configs: each adds terms and hazards to the one before.

The table of tasks: docs/model.md#1-curriculum-tasks."""

from __future__ import annotations

from typing import Any

from .config import (
    BatteryConfig,
    HazardConfig,
    RewardConfig,
    SimConfig,
    TrafficConfig,
    WindConfig,
    with_overrides,
)
from .errors import ConfigError

TASKS = ("T1", "T2", "T3", "T4", "T5")

def task_config(task: str = "T3", **overrides: Any) -> SimConfig:
    """The :class:`SimConfig` of a curriculum task, with optional dotted overrides."""
    task = task.upper()
    if task not in TASKS:
        raise ConfigError(f"unknown task {task!r}; expected one of {', '.join(TASKS)}")
    level = TASKS.index(task) + 1
    plugins = ["battery", "wind", "loss_of_control", "nofly"]
    if level >= 5:
        plugins.append("ground_risk")
    cfg = SimConfig(
        task=task,
        plugins=tuple(plugins),
        traffic=TrafficConfig(initial_speed_kn=(5.0, 65.0) if level >= 3 else None),
        battery=BatteryConfig(failure_probability=0.02 if level >= 2 else 0.0),
        hazards=HazardConfig(loss_of_control=1 if level >= 3 else 0, nofly=1 if level >= 3 else 0),
        wind=WindConfig(enabled=level >= 4),
        reward=RewardConfig(
            use_energy=level >= 2,
            use_hazard=level >= 3,
            use_population=level >= 5,
        ),
    )
    return with_overrides(cfg, **overrides) if overrides else cfg
